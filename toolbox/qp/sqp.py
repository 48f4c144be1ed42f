"""The SQP engine of the nonlinear MPCs: one iteration as a composed CasADi Function, and the loop.

:func:`sqp_functions` builds, for an :class:`Nlp` (a multiple-shooting problem whose only nonlinear
rows are the ``continuity`` group), the Function of one SQP iteration (the constraints linearised at
the iterate, the QP solved by a CasADi conic plugin, the full step) and the Function of its KKT
quantities. :class:`Sqp` is the loop around them (``sqpmethod``'s rules with full steps) and its
acceptance of an iterate; the exported C runs the same loop around the same Functions, generated
(``toolbox/export/templates/nonlinear.c.in``). Used by :mod:`toolbox.mpc.tilt_nonlinear`.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from toolbox.model.config import SolverConfig
from toolbox.qp.casadi_conic import DAQP_EXIT, conic_options, silenced_c_output

_ACCEPTED = {"Solve_Succeeded", "Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small"}

CONTINUITY_ACCEPTANCE = 0.05
"""Largest continuity residual (rad, rad/s) of an accepted SQP iterate: the step of a linearisation
far from the nonlinear solution leaves residuals of order 1, while a real-time iteration from a
shifted solution leaves second-order ones (≈ 1e-5 in the closed loops measured)."""


@dataclass
class Nlp:
    """One NLP for the SQP: its expressions, numeric bounds and derivative Functions.

    ``groups`` names row slices of ``g``; the ``continuity`` group holds the multiple-shooting gaps
    (nonlinear), every other group is linear in ``x``.

    ``jac_fg`` is ``(x, p) → (f, ∇f, g, ∂g/∂x)``; ``hess_gn`` is the objective's (Gauss–Newton)
    Hessian, ``hess_exact`` the Lagrangian's (both ``(x, p, λ_f, λ_g) → H``).
    """

    name: str
    x: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    jac_fg: ca.Function
    hess_gn: ca.Function
    hess_exact: ca.Function | None  # built only for ``hessian: exact``
    groups: dict[str, slice] = field(default_factory=dict)  # row slices of g

    @property
    def n_x(self) -> int:
        return int(self.x.numel())

    @property
    def n_g(self) -> int:
        return int(self.g.numel())


MIN_STEP_SIZE = 1e-14
"""∞-norm of a step below which the SQP stops (as ``sqpmethod``'s ``min_step_size``)."""

SMALL_STEP_INFEASIBILITY = 1e-6
"""A stop on a too small step is accepted only if the primal infeasibility is below this."""

KKT_OUTPUTS: tuple[str, ...] = ("primal", "dual", "linear", "continuity")
"""The entries of the ``kkt`` output of :func:`sqp_functions`: the largest violation of the
constraints and bounds, the ∞-norm of the Lagrangian's gradient, the largest violation of the linear
constraints and the bounds, the largest |continuity residual|."""


def sqp_functions(
    nlp: Nlp, backend: str, solver: SolverConfig, hessian: str = "gauss_newton", hessian_margin: float = 0.0
) -> tuple[ca.Function, ca.Function]:
    """The two CasADi Functions of one SQP iteration on ``nlp``, evaluated by Python and generated in C.

    ``check``: ``(x, λ_x, λ_g, p) → (g, kkt)`` at the iterate, ``kkt`` = :data:`KKT_OUTPUTS`.

    ``iteration``: ``(x, λ_x, λ_g, p) → (x⁺, λ_x⁺, λ_g⁺, g, kkt)``: ``check`` at the iterate, and the
    full step of its QP: the continuity constraints linearised at ``x`` (Jacobian ``nlp.jac_fg``),
    the linear constraints and the bounds as they are, the Hessian ``nlp.hess_gn`` (or the
    Lagrangian's, ``hess_exact``, for ``hessian='exact'``, shifted by ``margin − λ_min`` on its diagonal
    when its Gershgorin lower bound ``λ_min`` is below ``margin = hessian_margin``: CasADi's
    'regularize'); the QP's multipliers are the new ones (``sqpmethod``'s full step). The QP is solved
    by the conic plugin ``backend`` with the options of ``solver``. A QP that did not succeed (DAQP's
    exit flag not EXIT_OPTIMAL) shows in the statistics in Python (``success`` False, the flag in
    ``return_status``; the evaluation returns 0) and as a non-zero return in the generated C (the flag
    in the conic's memory).
    """
    n_x, n_g, n_p = nlp.n_x, nlp.n_g, int(nlp.p.numel())
    x, lam_x = ca.MX.sym("x", n_x), ca.MX.sym("lam_x", n_x)
    lam_g, p = ca.MX.sym("lam_g", n_g), ca.MX.sym("p", n_p)
    _, grad_f, g, J = nlp.jac_fg(x, p)
    lbx, ubx, lbg, ubg = (ca.DM(v) for v in (nlp.lbx, nlp.ubx, nlp.lbg, nlp.ubg))

    def violation(lo, hi, v):
        return ca.vertcat(ca.fmax(lo - v, 0), ca.fmax(v - hi, 0))

    bounds = violation(lbx, ubx, x)
    primal = ca.mmax(ca.vertcat(violation(lbg, ubg, g), bounds, 0))
    dual = ca.norm_inf(grad_f + ca.mtimes(J.T, lam_g) + lam_x)
    linear_parts = [bounds]
    for name, sl in nlp.groups.items():
        if name != "continuity":
            linear_parts.append(violation(lbg[sl], ubg[sl], g[sl]))
    linear = ca.mmax(ca.vertcat(*linear_parts, 0))
    continuity = ca.norm_inf(g[nlp.groups["continuity"]])
    kkt = ca.vertcat(primal, dual, linear, continuity)
    check = ca.Function(
        f"{nlp.name}_sqp_check", [x, lam_x, lam_g, p], [g, kkt], ["x", "lam_x", "lam_g", "p"], ["g", "kkt"]
    )
    if hessian == "gauss_newton":
        H = nlp.hess_gn(x, p, 1.0, lam_g)
    else:
        H = ca.densify(nlp.hess_exact(x, p, 1.0, lam_g))
        d = ca.diag(H)
        radius = ca.sum1(ca.fabs(H)).T - ca.fabs(d)
        lb_eig = ca.mmin(d - radius)
        reg = ca.fmax(hessian_margin - lb_eig, 0)
        H = H + reg * ca.MX.eye(n_x)
    qp_opts = conic_options(backend, solver)
    qp_opts["print_time"] = False
    qp = ca.conic(f"{nlp.name}_qp", backend, {"h": H.sparsity(), "a": J.sparsity()}, qp_opts)
    sol = qp(
        h=H, g=grad_f, a=J, lba=lbg - g, uba=ubg - g, lbx=lbx - x, ubx=ubx - x, lam_x0=lam_x, lam_a0=lam_g
    )
    iteration = ca.Function(
        f"{nlp.name}_sqp_iteration",
        [x, lam_x, lam_g, p],
        [x + sol["x"], sol["lam_x"], sol["lam_a"], g, kkt],
        ["x", "lam_x", "lam_g", "p"],
        ["x_next", "lam_x_next", "lam_g_next", "g", "kkt"],
    )
    return iteration, check


@dataclass
class SqpStats:
    """What the SQP did in the last solve of one NLP.

    Attributes:
        return_status: 'Solve_Succeeded' (converged), 'Maximum_Iterations_Exceeded' (the iteration
            budget spent: the real-time iteration), 'Search_Direction_Becomes_Too_Small',
            'QP_Failed' (a QP not solved: its status in :attr:`qp_status`), or an exception's text.
        iterations: SQP iterations (QP steps) taken.
        qp_status: the status of the last QP (:data:`~toolbox.qp.backend.STATUSES`).
        primal_infeasibility: largest violation of the NLP's constraints and bounds at the returned
            iterate (rad and rad/s for the continuity rows).
        step_norm: ∞-norm of the change of the primal variables over the solve.
        time_s: wall time of the SQP, s.
    """

    return_status: str = ""
    iterations: int = 0
    qp_status: str = ""
    primal_infeasibility: float = float("nan")
    step_norm: float = float("nan")
    time_s: float = 0.0


class Sqp:
    """The SQP loop on one NLP for a number of iterations, around the Functions of
    :func:`sqp_functions` (evaluated through CasADi's buffer interface). The exported C runs the same
    loop (``templates/nonlinear.c.in``) around the same Functions, generated.

    Args:
        nlp: the NLP; backend: the conic plugin of the Functions ('daqp' or 'qpoases');
        iterations: the iteration budget; functions: ``(iteration, check)`` of :func:`sqp_functions`;
        tolerance: primal and dual infeasibility of convergence; feasibility_check: largest accepted
            violation of the linear constraints and bounds.
    """

    def __init__(
        self,
        nlp: Nlp,
        backend: str,
        iterations: int,
        functions: tuple[ca.Function, ca.Function],
        tolerance: float,
        feasibility_check: float,
    ):
        self.nlp = nlp
        self.backend = backend
        self.iterations = int(iterations)
        self._tolerance = tolerance
        self._feasibility = feasibility_check
        self._quiet = silenced_c_output if backend == "qpoases" else contextlib.nullcontext
        self.iteration_function, self.check_function = functions
        n_x, n_g, n_p = nlp.n_x, nlp.n_g, int(nlp.p.numel())
        self._in = {k: np.zeros(n) for k, n in (("x", n_x), ("lam_x", n_x), ("lam_g", n_g), ("p", n_p))}
        self._next = {k: np.zeros(n) for k, n in (("x", n_x), ("lam_x", n_x), ("lam_g", n_g))}
        self._g, self._kkt = np.zeros(n_g), np.zeros(len(KKT_OUTPUTS))
        ins = [self._in[k] for k in ("x", "lam_x", "lam_g", "p")]
        self._it_buffer, self._evaluate = self.iteration_function.buffer()
        for i, a in enumerate(ins):
            self._it_buffer.set_arg(i, memoryview(a))
        outs = [self._next["x"], self._next["lam_x"], self._next["lam_g"], self._g, self._kkt]
        for i, a in enumerate(outs):
            self._it_buffer.set_res(i, memoryview(a))
        self._check_buffer, self._check = self.check_function.buffer()
        for i, a in enumerate(ins):
            self._check_buffer.set_arg(i, memoryview(a))
        self._check_buffer.set_res(0, memoryview(self._g))
        self._check_buffer.set_res(1, memoryview(self._kkt))
        self._out = {"x": np.zeros(n_x), "lam_x": np.zeros(n_x), "lam_g": np.zeros(n_g), "g": self._g}
        self.stats = SqpStats()

    def _qp_failed(self) -> tuple[bool, str]:
        """Whether the QP of the last iteration failed, and its status, from the conic's statistics:
        CasADi's Python runtime returns 0 for a failed QP (``error_on_fail`` off) and reports it in
        ``success``; the generated C returns non-zero (the C side tests that)."""
        try:
            stats = self._it_buffer.stats()
        except RuntimeError:
            stats = {}
        if self._it_buffer.ret() == 0 and stats.get("success", False):
            return False, "optimal"
        code = stats.get("return_status", 0)
        if self.backend == "daqp":
            status = DAQP_EXIT.get(int(code), "failed") if isinstance(code, int | float) else "failed"
        else:
            low = str(code).lower()
            status = "infeasible" if "infeasib" in low else "max_iterations" if "nwsr" in low else "failed"
        return True, "failed" if status == "optimal" else status

    def solve(
        self, p: np.ndarray, x0: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray
    ) -> tuple[bool, str]:
        """Run the SQP from ``(x0, λ)``; returns (accepted, status).

        The loop (``sqpmethod``'s, with full steps): at iterate k, stop if the primal and dual
        infeasibilities are below ``tolerance`` ('Solve_Succeeded'), if k = ``iterations``
        ('Maximum_Iterations_Exceeded'), if k ≥ 1 and the last step was below
        :data:`MIN_STEP_SIZE` ('Search_Direction_Becomes_Too_Small'), or if the QP failed
        ('QP_Failed'); else take the full step. ``iteration`` gives the KKT quantities at the iterate
        and the step, ``check`` the KKT quantities alone (at the last iterate, or when the QP failed).
        """
        t0 = time.perf_counter()
        inp, nxt = self._in, self._next
        inp["p"][:] = p
        inp["x"][:] = x0
        inp["lam_x"][:] = lam_x0
        inp["lam_g"][:] = lam_g0
        tol = self._tolerance
        k, last_step, qp_status, message = 0, math.inf, "", ""
        try:
            with self._quiet():
                while True:
                    qp_failed = False
                    if k < self.iterations:
                        self._evaluate()
                        qp_failed, qp_status = self._qp_failed()
                        if qp_failed:
                            self._check()
                    else:
                        self._check()
                    primal, dual = self._kkt[0], self._kkt[1]
                    if primal < tol and dual < tol:
                        message = "Solve_Succeeded"
                    elif k >= self.iterations:
                        message = "Maximum_Iterations_Exceeded"
                    elif k >= 1 and last_step <= MIN_STEP_SIZE:
                        message = "Search_Direction_Becomes_Too_Small"
                    elif qp_failed:
                        message = "QP_Failed"
                    if message:
                        break
                    last_step = float(np.max(np.abs(nxt["x"] - inp["x"]), initial=0.0))
                    for key in ("x", "lam_x", "lam_g"):
                        inp[key][:] = nxt[key]
                    k += 1
        except RuntimeError as exc:  # a Function raising (not expected with DAQP): a failure
            text = str(exc).strip()
            message = text.splitlines()[-1] if text else "error"
        out = self._out
        out["x"][:], out["lam_x"][:], out["lam_g"][:] = inp["x"], inp["lam_x"], inp["lam_g"]
        x, g = out["x"], self._g
        self.stats = SqpStats(
            return_status=message, iterations=k, qp_status=qp_status, time_s=time.perf_counter() - t0
        )
        if message not in _ACCEPTED and message != "QP_Failed":
            return False, _status(message)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(g))):
            return False, "numerical_error"
        self.stats.primal_infeasibility = float(self._kkt[0])
        self.stats.step_norm = float(np.max(np.abs(x - x0), initial=0.0))
        if message == "QP_Failed":
            return False, qp_status
        if message == "Search_Direction_Becomes_Too_Small" and self._kkt[0] > SMALL_STEP_INFEASIBILITY:
            return False, "failed"  # a zero step away from a solution
        if self._kkt[2] > self._feasibility:
            return False, "constraint_violation"
        if self._kkt[3] > CONTINUITY_ACCEPTANCE:
            return False, "failed"
        return True, "optimal"

    def linear_violation(self) -> float:
        """Largest violation of the linear constraints and the bounds by the returned iterate: (25),
        (26) or its soft rows, the jerk bound, (27) as a bound."""
        return float(self._kkt[2])

    @property
    def x(self) -> np.ndarray:
        return self._out["x"]

    @property
    def g(self) -> np.ndarray:
        return self._out["g"]

    @property
    def lam_x(self) -> np.ndarray:
        return self._out["lam_x"]

    @property
    def lam_g(self) -> np.ndarray:
        return self._out["lam_g"]


@dataclass
class SqpResult:
    """The outcome of one SQP run (:meth:`toolbox.mpc.tilt_nonlinear.NonlinearTiltMpc.run_sqp`): the
    primal-dual iterate, whether it would be accepted as a plan, the status and the statistics."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    accepted: bool
    status: str
    stats: SqpStats


def _status(message: str) -> str:
    """The plan status of an SQP stop message that is neither accepted nor a QP failure."""
    low = message.lower()
    if "infeasib" in low:
        return "infeasible"
    if "nan" in low or "regular" in low:
        return "numerical_error"
    if "maximum" in low and "iteration" in low:
        return "max_iterations"
    return "failed"


def kkt_residuals(
    nlp: Nlp, p: np.ndarray, x: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray
) -> tuple[float, float]:
    """(primal, dual) infeasibility of ``(x, λ)`` for ``nlp``: the largest violation of its constraints
    and bounds, and the ∞-norm of the gradient of its Lagrangian ``∇f + (∂g/∂x)ᵀ λ_g + λ_x``."""
    _, grad_f, g, J = nlp.jac_fg(x, p)
    g = g.full().ravel()
    grad = grad_f.full().ravel() + J.full().T @ lam_g + lam_x
    primal = max(
        float(np.max(nlp.lbg - g, initial=0.0)),
        float(np.max(g - nlp.ubg, initial=0.0)),
        float(np.max(nlp.lbx - x, initial=0.0)),
        float(np.max(x - nlp.ubx, initial=0.0)),
    )
    return primal, float(np.max(np.abs(grad), initial=0.0))
