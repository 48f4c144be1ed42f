"""QP backends through CasADi's conic interface: DAQP (the fast default) and qpOASES (a cross-check).

The QP data evaluation and the solver are composed into **one** CasADi Function
``solve(p) → (x, traj, violation)``, so a control step is one call with no matrix crossing the
Python boundary (passing a 64×64 Hessian as numpy costs about 1.4 ms per call; the composed Function
about 60 µs over the solve). The same Function is what the C export generates code for.
"""

from __future__ import annotations

import contextlib
import os
import sys

import casadi as ca
import numpy as np

from toolbox.model.config import SolverConfig
from toolbox.qp.backend import QpResult
from toolbox.qp.definition import CondensedQp

_DAQP_EXIT = {  # DAQP's own exit flags (CasADi reports most of them as SOLVER_RET_UNKNOWN)
    1: "optimal",
    2: "optimal",  # soft optimal
    -1: "infeasible",
    -2: "numerical_error",  # cycling
    -3: "numerical_error",  # unbounded
    -4: "max_iterations",
    -5: "numerical_error",  # non-convex
    -6: "numerical_error",  # overdetermined initial active set
}
DAQP_EXIT: dict[int, str] = _DAQP_EXIT
"""DAQP's exit flags → :data:`~toolbox.qp.backend.STATUSES` (public: the C export writes the same table)."""

_UNIFIED = {
    "SOLVER_RET_SUCCESS": "optimal",
    "SOLVER_RET_INFEASIBLE": "infeasible",
    "SOLVER_RET_LIMITED": "max_iterations",
    "SOLVER_RET_NAN": "numerical_error",
}


def conic_options(plugin: str, cfg: SolverConfig) -> dict:
    """Options of the CasADi conic plugin built from the solver config."""
    if plugin == "daqp":
        return {
            "error_on_fail": False,
            "daqp": {
                "primal_tol": cfg.primal_tolerance,
                "dual_tol": cfg.dual_tolerance,
                "iter_limit": cfg.max_iterations,
            },
        }
    if plugin == "qpoases":
        return {
            "error_on_fail": False,
            "printLevel": "none",
            "sparse": False,
            "hessian_type": "posdef",
            "nWSR": cfg.max_iterations,
            "terminationTolerance": cfg.primal_tolerance,
            "boundTolerance": cfg.primal_tolerance,
            "enableRegularisation": False,
        }
    raise ValueError(f"solver.backend must be 'daqp' or 'qpoases' for the CasADi backend, got {plugin!r}")


def composed_solve_function(qp: CondensedQp, plugin: str, cfg: SolverConfig) -> ca.Function:
    """The Function ``p → (x, traj, violation)``: QP data, conic solve, outputs and a feasibility check."""
    p = ca.MX.sym("p", qp.n_p)
    q, A, lba, uba, lbx, ubx = qp.qp_data(p)
    H = ca.DM(ca.Sparsity.dense(qp.n_x, qp.n_x), ca.DM(qp.H.ravel(order="F")))  # dense, zeros kept
    solver = ca.conic(
        f"{qp.name}_{plugin}", plugin, {"h": H.sparsity(), "a": qp.A_sparsity}, conic_options(plugin, cfg)
    )
    sol = solver(h=H, g=q, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
    z = sol["x"]
    Az = ca.mtimes(A, z)
    viol = ca.mmax(
        ca.vertcat(ca.fmax(lba - Az, 0), ca.fmax(Az - uba, 0), ca.fmax(lbx - z, 0), ca.fmax(z - ubx, 0), 0)
    )
    x = z if qp.x_from_z is None else ca.mtimes(ca.DM(qp.x_from_z), z)
    traj = qp.outputs(x[: qp.n_decision], p)
    return ca.Function(f"{qp.name}_solve_{plugin}", [p], [x, traj, viol], ["p"], ["x", "traj", "violation"])


@contextlib.contextmanager
def silenced_c_output():
    """Silence what C code prints on stdout/stderr (qpOASES prints a banner and its errors whatever its
    print level); Python's own streams are left as they are."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


class CasadiConicBackend:
    """DAQP or qpOASES through one composed CasADi Function per problem."""

    def __init__(self, qp: CondensedQp, plugin: str, cfg: SolverConfig):
        self.name = plugin
        self.qp = qp
        self._quiet = silenced_c_output if plugin == "qpoases" else contextlib.nullcontext
        with self._quiet():
            self.function = composed_solve_function(qp, plugin, cfg)
        # evaluate through CasADi's buffer interface: numpy arrays in and out, no DM conversion
        # (saves ~80 µs per step against Function.__call__ + DM.full())
        f = self.function
        self._p, self._x = np.zeros(f.nnz_in(0)), np.zeros(f.nnz_out(0))
        self._traj, self._viol = np.zeros(f.nnz_out(1)), np.zeros(1)
        self._buffer, self._evaluate = f.buffer()
        self._buffer.set_arg(0, memoryview(self._p))
        for i, out in enumerate((self._x, self._traj, self._viol)):
            self._buffer.set_res(i, memoryview(out))

    def solve(self, p: np.ndarray) -> QpResult:
        self._p[:] = p
        try:
            with self._quiet():
                self._evaluate()
        except RuntimeError:  # qpOASES raises on infeasibility even with error_on_fail off
            return QpResult(None, None, self._status(self._stats()), np.inf)
        stats = self._stats()
        if self._buffer.ret() != 0:  # the evaluation itself failed: nothing usable in the buffers
            return QpResult(None, None, self._status(stats), np.inf)
        return QpResult(
            self._x.copy(),
            self._traj.copy(),
            self._status(stats),
            float(self._viol[0]),
            int(stats.get("iter_count", -1)),
        )

    def _stats(self) -> dict:
        """Statistics of the last buffered evaluation (the Function's own stats are not updated by it)."""
        try:
            return self._buffer.stats()
        except RuntimeError:
            return {}

    def _status(self, stats: dict) -> str:
        """One of :data:`~toolbox.qp.backend.STATUSES` from the conic's statistics."""
        if stats.get("success", False):
            return "optimal"
        status = _UNIFIED.get(str(stats.get("unified_return_status", "")), "failed")
        code = stats.get("return_status", 0)
        if self.name == "daqp":
            status = _DAQP_EXIT.get(int(code), status)
        elif isinstance(code, str):  # qpOASES reports a sentence
            low = code.lower()
            if "infeasib" in low:
                status = "infeasible"
            elif "nwsr" in low or "maximum" in low or "iteration" in low:
                status = "max_iterations"
        return "failed" if status == "optimal" else status
