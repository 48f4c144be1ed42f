"""The export's split of each linear MPC's QP around DAQP (:mod:`toolbox.export.daqp_split`): its QP data
Function, DAQP with the conic's settings and its post-solve Function reproduce the composed Function the
Python backend evaluates, bit for bit (the C library calls DAQP directly between the two generated
Functions)."""

from __future__ import annotations

import numpy as np

from toolbox.export.daqp_split import solve_split, split_qp


def test_split_qp_reproduces_the_composed_function_bit_for_bit(paper_mpcs, controller):
    rng = np.random.default_rng(14)
    n_optimal = n_failed = 0
    for mpc in paper_mpcs.values():
        for backend in mpc.backends:
            split = split_qp(backend.qp, controller.solver)
            assert split.settings == {
                "primal_tol": controller.solver.primal_tolerance,
                "dual_tol": controller.solver.dual_tolerance,
                "iter_limit": controller.solver.max_iterations,
            }
            for _ in range(6):
                p = rng.normal(size=backend.qp.n_p) * 0.05
                ref = backend.solve(p)  # the composed Function p -> (x, traj, violation)
                x, traj, viol, stats = solve_split(split, p)
                # a failed solve: Python's runtime still fills x (status not optimal), the generated
                # composed Function and the split return no solution; Mpc.solve uses neither
                assert (ref.status == "optimal") == (x is not None), backend.qp.name
                if x is None:
                    n_failed += 1
                    continue
                n_optimal += 1
                assert np.array_equal(ref.x, x) and np.array_equal(ref.traj, traj), backend.qp.name
                assert ref.violation == viol and ref.iterations == stats["iter_count"]
    assert n_optimal > 40 and n_failed > 0  # both outcomes were compared
