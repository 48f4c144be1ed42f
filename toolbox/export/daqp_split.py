"""A linear MPC's QP for the C export, split around DAQP: the QP data Function, DAQP's problem and
settings, and the Function after the solve.

The Python backend (:func:`toolbox.qp.casadi_conic.composed_solve_function`) evaluates one composed
CasADi Function ``p → (x, traj, violation)``: ``qp_data(p)``, CasADi's DAQP conic, then the change of
variables, the outputs and the feasibility check. The conic's generated code re-runs DAQP's set-up
(``setup_daqp``: 16 ``malloc``/``free``) at every call. The export generates the two CasADi parts on
either side of the conic (:func:`split_qp`) and calls DAQP itself on a persistent, statically allocated
workspace (``templates/daqp.c.in``), with the settings and the data layout that CasADi's DAQP interface
uses, so that the numbers are the same.

The QP data Function is generated a second time as two Functions of the same expressions (so the same
floating-point operations): ``a_data``, the nonzeros of A, and ``rest``, the other data. A depends on
few parameters (:attr:`SplitQp.a_params`: the yaw and the yaw rate of the three-wheel MPCs, none of the
tilt MPCs'), and the C recomputes it, and DAQP's LDP matrix built from it, only when one of those changes
bit for bit (``a_data`` is ~75 % of the QP data's operations in the no-tilt and landing QPs).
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
REST_OUTPUTS = ("g", "lba", "uba", "lbx", "ubx")
"""The outputs of :attr:`SplitQp.rest`: the QP data without A."""


@dataclass
class SplitQp:
    """One QP of a linear MPC around DAQP.

    Attributes:
        name: the QP's name in Python (``CondensedQp.name``).
        data: ``p → (g, a, lba, uba, lbx, ubx)``: the QP's own data Function (``CondensedQp.qp_data``,
            the very object the composed Function calls);
            ``a`` holds the nonzeros of A (column-major, :attr:`a_sparsity`).
        a_data: ``p → a``: the nonzeros of A, the same expressions as ``data``'s ``a`` output.
        rest: ``p → (g, lba, uba, lbx, ubx)``: ``data``'s other outputs, the same expressions.
        a_params: the indices of the parameters A depends on (structurally), increasing; A is a
            constant when empty.
        post: ``(z, p, a, lba, uba, lbx, ubx) → (x, traj, violation)``: what the composed Function does
            with DAQP's solution z (x = x_from_z z, the outputs, the largest bound violation).
        H: the constant dense Hessian (n_x × n_x).
        a_sparsity: the sparsity of A (n_a × n_x).
        settings: DAQP's settings that the conic sets (``primal_tol``, ``dual_tol``, ``iter_limit``);
            the others keep DAQP's defaults, as in CasADi's interface.
    """

    name: str
    data: ca.Function
    a_data: ca.Function
    rest: ca.Function
    a_params: tuple[int, ...]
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
    a_data, rest, a_params = _split_data(data, base)
    return SplitQp(qp.name, data, a_data, rest, a_params, post, H, a_sp, settings)


def _split_data(data: ca.Function, base: str) -> tuple[ca.Function, ca.Function, tuple[int, ...]]:
    """``data`` as two Functions of its own expressions: ``p → a`` and ``p → (g, lba, uba, lbx, ubx)``,
    and the parameters ``a`` depends on. The expressions are ``data``'s, evaluated symbolically on an
    SX parameter (``data`` is an SX Function of the condensed QP: its operations are kept one for one)."""
    if not data.is_a("SXFunction"):
        raise RuntimeError(f"{data.name()}: the QP data Function is not an SX Function")
    ps = ca.SX.sym("p", data.sparsity_in(0))
    out = data(ps)
    a = out[1]
    a_params = tuple(i for i in range(ps.numel()) if ca.depends_on(a, ps[i]))
    a_data = ca.Function(f"{base}_qp_a", [ps], [a], ["p"], ["a"])
    rest = ca.Function(f"{base}_qp_rest", [ps], [out[0], *out[2:]], ["p"], list(REST_OUTPUTS))
    return a_data, rest, a_params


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
