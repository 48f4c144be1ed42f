"""A linear MPC's QP for the C export, split around DAQP: the QP data Function, DAQP's problem and
settings, and the Function after the solve.

The Python backend (:func:`toolbox.qp.casadi_conic.composed_solve_function`) evaluates one composed
CasADi Function ``p → (x, traj, violation)``: ``qp_data(p)``, CasADi's DAQP conic, then the change of
variables, the outputs and the feasibility check. The conic's generated code re-runs DAQP's set-up
(``setup_daqp``: 16 ``malloc``/``free``) at every call. The export generates the two CasADi parts on
either side of the conic (:func:`split_qp`) and calls DAQP itself on a persistent, statically allocated
workspace (``templates/daqp.c.in``), with the settings and the data layout that CasADi's DAQP interface
uses, so that the numbers are the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.model.config import SolverConfig
from toolbox.qp.casadi_conic import conic_options
from toolbox.qp.definition import CondensedQp

DATA_OUTPUTS = ("g", "a", "lba", "uba", "lbx", "ubx")
"""The outputs of the QP data Function, in the order of CasADi's ``conic`` inputs used here."""


@dataclass
class SplitQp:
    """One QP of a linear MPC around DAQP.

    Attributes:
        name: the QP's name in Python (``CondensedQp.name``).
        data: ``p → (g, a, lba, uba, lbx, ubx)``: the QP's own data Function (``CondensedQp.qp_data``,
            the very object the composed Function calls);
            ``a`` holds the nonzeros of A (column-major, :attr:`a_sparsity`).
        post: ``(z, p, a, lba, uba, lbx, ubx) → (x, traj, violation)``: what the composed Function does
            with DAQP's solution z (x = x_from_z z, the outputs, the largest bound violation).
        H: the constant dense Hessian (n_x × n_x).
        a_sparsity: the sparsity of A (n_a × n_x).
        settings: DAQP's settings that the conic sets (``primal_tol``, ``dual_tol``, ``iter_limit``);
            the others keep DAQP's defaults, as in CasADi's interface.
    """

    name: str
    data: ca.Function
    post: ca.Function
    H: np.ndarray
    a_sparsity: ca.Sparsity
    settings: dict[str, float]

    @property
    def n_x(self) -> int:
        return self.a_sparsity.size2()

    @property
    def n_a(self) -> int:
        return self.a_sparsity.size1()


def split_qp(qp: CondensedQp, cfg: SolverConfig, name: str | None = None) -> SplitQp:
    """The parts of ``composed_solve_function(qp, 'daqp', cfg)`` on either side of the DAQP call.

    ``post`` repeats the composed Function's expressions after the conic, on symbols of the data
    Function's output sparsities, so that its generated code does the same operations. ``name`` (default
    the QP's) prefixes the two Functions' names.
    """
    base = name or qp.name
    data = qp.qp_data
    if data.n_in() != 1 or data.n_out() != len(DATA_OUTPUTS):
        raise RuntimeError(f"{qp.name}: qp_data is not p -> (q, A, lba, uba, lbx, ubx)")
    a_sp = data.sparsity_out(1)
    if a_sp != qp.A_sparsity:
        raise RuntimeError(f"{qp.name}: qp_data's A sparsity differs from CondensedQp.A_sparsity")
    p = ca.MX.sym("p", data.sparsity_in(0))
    z = ca.MX.sym("z", qp.n_x)
    A = ca.MX.sym("a", a_sp)
    lba, uba, lbx, ubx = (ca.MX.sym(nm, data.sparsity_out(i)) for i, nm in enumerate(DATA_OUTPUTS[2:], 2))
    # the composed Function after `sol = solver(...)`, z = sol["x"] (toolbox.qp.casadi_conic)
    Az = ca.mtimes(A, z)
    viol = ca.mmax(
        ca.vertcat(ca.fmax(lba - Az, 0), ca.fmax(Az - uba, 0), ca.fmax(lbx - z, 0), ca.fmax(z - ubx, 0), 0)
    )
    x = z if qp.x_from_z is None else ca.mtimes(ca.DM(qp.x_from_z), z)
    traj = qp.outputs(x[: qp.n_decision], p)
    post = ca.Function(
        f"{base}_post_daqp",
        [z, p, A, lba, uba, lbx, ubx],
        [x, traj, viol],
        ["z", "p", *DATA_OUTPUTS[1:]],
        ["x", "traj", "violation"],
    )
    H = np.asarray(qp.H, dtype=float).reshape(qp.n_x, qp.n_x)
    settings = dict(conic_options("daqp", cfg)["daqp"])
    return SplitQp(qp.name, data, post, H, a_sp, settings)


def solve_split(split: SplitQp, p: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None, float, dict]:
    """Evaluate ``split`` in Python with CasADi's DAQP conic (its options as the backend's): data → conic →
    post. For tests: the result must equal the composed Function's bit for bit. Returns (x, traj,
    violation, the conic's stats); x and traj are None when the conic did not succeed."""
    out = split.data(p)
    g, a, lba, uba, lbx, ubx = out
    H = ca.DM(ca.Sparsity.dense(split.n_x, split.n_x), ca.DM(split.H.ravel(order="F")))
    opts = {"error_on_fail": False, "daqp": dict(split.settings)}
    solver = ca.conic("split_check", "daqp", {"h": H.sparsity(), "a": split.a_sparsity}, opts)
    sol = solver(h=H, g=g, a=a, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
    stats = solver.stats()
    if not stats.get("success", False):
        return None, None, float("inf"), stats
    x, traj, viol = split.post(sol["x"], p, a, lba, uba, lbx, ubx)
    return np.asarray(x).ravel(), np.asarray(traj).ravel(), float(viol), stats
