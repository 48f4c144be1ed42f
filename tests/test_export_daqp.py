"""The export's split of each linear MPC's QP around DAQP (:mod:`toolbox.export.daqp_split`): its QP data
Function, DAQP with the conic's settings and its post-solve Function reproduce the composed Function the
Python backend evaluates, bit for bit (the C library calls DAQP directly between the two generated
Functions)."""

from __future__ import annotations

import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from toolbox.export.cgen import _MTIMES_DENSE_FAST, _MTIMES_DENSE_LOOP
from toolbox.export.daqp_split import solve_split, split_qp
from toolbox.mpc.state import PARAMETER_LAYOUT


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


def test_a_and_rest_functions_reproduce_the_qp_data_and_a_depends_on_its_key_only(paper_mpcs, controller):
    """The C evaluates A (``a_data``) only when a parameter of ``a_params`` changes, and the other data
    (``rest``) every step: together they must equal ``qp_data`` bit for bit, A must not change when any
    other parameter does, and must change with each of its own (else the key is wrong)."""
    rng = np.random.default_rng(140)
    keys = {}
    for mpc in paper_mpcs.values():
        for backend in mpc.backends:
            qp = backend.qp
            split = split_qp(qp, controller.solver)
            keys[qp.name] = split.a_params
            for _ in range(4):
                p = rng.normal(size=qp.n_p)
                full = [np.asarray(v.nonzeros()) for v in split.data(p)]
                a = np.asarray(split.a_data(p).nonzeros())
                rest = [np.asarray(v.nonzeros()) for v in split.rest(p)]
                assert np.array_equal(a, full[1]), qp.name
                for got, ref in zip(rest, [full[0], *full[2:]], strict=True):
                    assert np.array_equal(got, ref), qp.name
                for i in range(qp.n_p):
                    q = p.copy()
                    q[i] += 0.1 + rng.random()
                    changed = not np.array_equal(np.asarray(split.a_data(q).nonzeros()), a)
                    assert changed == (i in split.a_params), (qp.name, i)
    # the three-wheel MPCs' rows are rotated by the yaw over the horizon, the tilt MPCs' are constant
    names = list(PARAMETER_LAYOUT)
    offset = sum(PARAMETER_LAYOUT[k] for k in names[: names.index("yaw")])
    yaw = (offset, offset + 1)  # yaw and yaw_rate, one entry each
    assert {k for k, v in keys.items() if v == yaw} and all(v in ((), yaw) for v in keys.values())
    assert any(v == () for v in keys.values())


def test_faster_mtimes_dense_loop_gives_the_same_bits_as_casadis(tmp_path):
    """The export's loop order of casadi_mtimes_dense (cgen._MTIMES_DENSE_FAST) against CasADi's own
    body, compiled side by side (-O2, no contraction) on random matrices, the sizes the QPs use and
    non-square ones with several columns of y: every output bit for bit equal."""
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    # CasADi's helper as this CasADi generates it (the body the export replaces)
    x, y = ca.MX.sym("x", 5, 4), ca.MX.sym("y", 4, 2)
    cg = ca.CodeGenerator("probe")
    cg.add(ca.Function("g", [x, y], [ca.mtimes(x, y)]))
    cg.generate(str(tmp_path) + "/")
    body = (tmp_path / "probe.c").read_text()
    start = body.index("void casadi_mtimes_dense(")
    helper = body[start : body.index("\n}\n", start) + 3]
    assert _MTIMES_DENSE_LOOP in helper
    fast = helper.replace(_MTIMES_DENSE_LOOP, _MTIMES_DENSE_FAST).replace("casadi_mtimes_dense", "fast")
    src = tmp_path / "cmp.c"
    src.write_text(
        "#include <stdio.h>\n#include <stdlib.h>\n#include <string.h>\ntypedef double casadi_real;\n"
        "typedef long long casadi_int;\n"
        + helper.replace("void casadi_mtimes_dense", "static void casadi_mtimes_dense")
        + fast.replace("void fast", "static void fast")
        + r"""
static double rnd(void) { return (double)rand() / RAND_MAX * 2.0 - 1.0 + (rand() % 7 == 0 ? 1e8 : 0.0); }
int main(void) {
    static const int sizes[][3] = {{64, 64, 1}, {144, 144, 1}, {64, 32, 1}, {7, 5, 3}, {1, 9, 4}};
    static double x[144 * 144], y[144 * 4], z1[144 * 4], z2[144 * 4];
    int s, t, i, bad = 0;
    srand(14);
    for (s = 0; s < 5; ++s) for (t = 0; t < 50; ++t) {
        int nr = sizes[s][0], nc = sizes[s][1], ny = sizes[s][2];
        for (i = 0; i < nr * nc; ++i) x[i] = rnd();
        for (i = 0; i < nc * ny; ++i) y[i] = rnd();
        for (i = 0; i < nr * ny; ++i) z1[i] = z2[i] = rnd();
        casadi_mtimes_dense(x, nr, nc, y, ny, z1, 0);
        fast(x, nr, nc, y, ny, z2, 0);
        bad += memcmp(z1, z2, sizeof(double) * (size_t)(nr * ny)) != 0;
    }
    printf("%d\n", bad);
    return 0;
}
"""
    )
    exe = tmp_path / "cmp"
    subprocess.run(["cc", "-O2", "-ffp-contract=off", str(src), "-o", str(exe)], check=True)
    assert subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.strip() == "0"
