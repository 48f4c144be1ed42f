"""The nonlinear tilt MPC: section IV's controller with the exact tilt dynamics, solved by SQP.

**Model.** What changes against the linear tilt MPC (:mod:`toolbox.mpc.tilt`) is only the model that
predicts ψ: instead of the linearised rotation (4) and relation (7), the exact rotation (3) of both
point masses about the axis, their heights changing with ψ, the pivot moving with the base, and
equation (1) without the paper's simplifications (:func:`toolbox.models.tilt_dynamics_along_direction`,
i.e. :func:`toolbox.models.tilt_dynamics_exact` for a motion along the tilt direction, no second copy
of the physics). The masses are points, as in the robot config and the reduced-model plant: the
angular momentum about the pivot is that of their motion (their rotational inertia about the axis
``Σ m ((x̄ − p)² + z̄²)`` included, of which (7) keeps only ``Σ m z̄²``); no body inertia about a CoM is
added because the robot config has none and the plant has none. The objectives (22)–(24), the
constraints (25)–(27), the decision variables (the 2N jerks ``[B⃛; C⃛]`` along the tilt direction,
m/s³), N, T, the frame (x along the outward normal of the axis, world angle ``yaw + normal_angle``;
the motion along the axis is held still by the controller; the heading is constant over the horizon,
θ̇ = 0, as in the linear MPC) and the parameter vector (:data:`~toolbox.mpc.state.PARAMETER_LAYOUT`)
are those of the linear MPC.

**Initial tilt acceleration.** The linear MPC's ψ is a jerk-integrated cubic starting from the
measured ψ̈₀ and meeting (7) at sample 1, so the measured ψ̈₀ (which contains what the model misses:
actuator lags, estimation) feeds its first sample. With ``initial_acceleration: measured`` (default)
this MPC does the same: the difference ``δ = ψ̈₀ − ψ̈_model(state)`` is added to the model's ψ̈ over the
first sample, fading linearly to zero (``δ (1 − t/T)``); ``model`` ignores ψ̈₀. (Without it, the
medium push of Fig. 6 peaks at ψ = 0.187 rad instead of 0.163 and lands at −0.86 rad/s.)

**Transcription: multiple shooting.** The CoMs follow the jerk integrator (8) exactly (linear in the
jerks, :class:`~toolbox.mpc.horizon.AxisMotion`); ψ and ψ̇ at samples 1..N are lifted into the NLP,
and each sample is integrated by ``integration_steps`` classical RK4 steps of the exact dynamics with
the CoM jerks constant over the sample (the CoM motion inside it is the exact cubic), giving the 2N
continuity constraints ``(ψ, ψ̇)_{k+1} = Φ((ψ, ψ̇)_k, CoM motion of sample k)`` with ``(ψ, ψ̇)_0`` the
measured state. NLP variables ``[B⃛; C⃛; Ψ; Ψ̇]`` (4N). With the lifted states the objective is a
quadratic with a constant diagonal Hessian, (27) Ψ ≥ 0 is a simple bound, (25)–(26) stay linear, and
the only nonlinearity is in the continuity constraints, whose Jacobian is formed sample by sample
(the local 2×10 Jacobian of Φ chained with the constant maps from the jerks to the CoM states:
≈ 0.3 ms per evaluation instead of 2–4 ms for CasADi's Jacobian of the condensed graph).

**SQP.** CasADi's ``sqpmethod`` with DAQP (or qpOASES) for its QPs through CasADi's conic interface,
full steps (``max_iter_ls: 0``; the real-time iteration is defined by the full step). Hessian
``gauss_newton`` (default): the objective's constant diagonal Hessian — the Gauss–Newton Hessian of
this least-squares objective, on which DAQP takes its cheap diagonal path; or ``exact``: the
Lagrangian Hessian, regularised (``convexify_strategy: regularize``; 'eigen-clip' raises inside
CasADi 3.8) where it is not positive definite (≈ 3 ms per iteration). ``sqp_iterations: 1`` is the
**real-time iteration**: one QP per control period, from the previous primal-dual solution shifted by
the control period (``resolve_period / T`` of a sample, by linear interpolation; last states held, last
jerks zero), the measured state entering as ``(ψ, ψ̇)₀``. Without a previous solution (after a reset,
or when the warm-started iterate is rejected) the SQP starts cold from zero jerks and ``Ψ = Ψ̇ = 0``
(the target) with ``cold_start_iterations`` iterations (3 reach a continuity residual ≈ 1e-11 on the
states met). Larger ``sqp_iterations`` iterate until the primal and dual infeasibilities are below
``tolerance``.

**Acceptance.** CasADi 3.8's ``sqpmethod`` takes the step of a QP that DAQP failed to solve
(infeasible or non-convex) without reporting it. An iterate is therefore accepted only if it is
finite, ``sqpmethod`` ended by convergence or by its iteration budget, it satisfies the linear
constraints and bounds ((25), (26), (27) on the lifted states, the jerk bound) to
``solver.feasibility_check``, and its continuity residual is below :data:`CONTINUITY_ACCEPTANCE`.

**Plans** have the keys of the linear tilt MPC. ``psi``, ``psi_dot`` are a forward simulation (the
same RK4) of the model driven by the returned jerks from the measured state, ``psi_ddot`` the model's
ψ̈ at the samples: a plan is consistent whatever the number of SQP iterations (after one iteration the
lifted states satisfy the continuity only to first order). ``violation`` is that of (25)–(27) by this
simulated plan.

**Fallbacks and statuses** as in :class:`~toolbox.mpc.solve_mpc.Mpc`. Attempts, until one is
accepted: the hard NLP warm-started, the hard NLP cold, then the same for the soft NLP (slacks on (26)
and (27), cost ``w (½ s² + s)``, ``fallback = 'soft'``); then the previous plan shifted by one sample
(``previous_plan``), then zero jerks (``zero_jerk``). ``status`` is what the SQP said of the hard NLP:
``optimal`` when an attempt was accepted (converged, or a real-time iterate), else ``infeasible``,
``constraint_violation`` (a failed QP's step), ``max_iterations``, ``numerical_error`` or ``failed``.
Never raises for a solver failure, never returns a non-finite number. SI units throughout.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..config import ControllerConfig
from ..models import tilt_dynamics_along_direction
from ..prediction import check_sampling_period, prediction_matrices
from ..robot import Robot
from ..solvers.casadi_conic import _silenced_c_output, conic_options
from .horizon import AxisMotion, rotate_to_frame, tilt_reach_bounds
from .plan import Plan
from .state import MpcState, References, pack_parameters, parameter_symbols

QP_BACKENDS: tuple[str, ...] = ("daqp", "qpoases")
"""QP solvers the SQP can use (CasADi conic plugins)."""

OUTPUT_KEYS: tuple[str, ...] = (
    "jerk_b",
    "jerk_c",
    "b_pos",
    "b_vel",
    "b_acc",
    "c_pos",
    "c_vel",
    "c_acc",
    "psi",
    "psi_dot",
    "psi_ddot",
)

_ACCEPTED = {"Solve_Succeeded", "Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small"}

CONTINUITY_ACCEPTANCE = 0.05
"""Largest continuity residual (rad, rad/s) of an accepted SQP iterate. CasADi 3.8's ``sqpmethod``
takes the step of a QP that DAQP could not solve (infeasible, non-convex) without reporting it; such
steps leave residuals of order 1, while a real-time iteration from a shifted solution leaves
second-order ones (≈ 1e-5 in the closed loops measured)."""


# --------------------------------------------------------------------------------------------------
# The model over one sample and over the horizon
# --------------------------------------------------------------------------------------------------


def tilt_acceleration_function(robot: Robot, axis: str) -> ca.Function:
    """``(b̄, b̄̇, b̄̈, o, ȯ, ö, ψ, ψ̇) → ψ̈`` of the exact model along the tilt direction of ``axis``.

    ``o = c̄ − b̄`` (m); units m, m/s, m/s², rad, rad/s → rad/s².
    """
    s = ca.SX.sym("s", 8)
    psi_dd, _ = tilt_dynamics_along_direction(robot.params, robot.axis(axis).d, *(s[i] for i in range(8)))
    return ca.Function("tilt_acceleration", [s], [psi_dd], ["s"], ["psi_dd"])


def sample_step_function(robot: Robot, axis: str, T: float, steps: int) -> ca.Function:
    """One sampling period of the exact tilt dynamics by ``steps`` RK4 steps: ``(z, b, c, jb, jc, δ) → z⁺``.

    ``z = (ψ, ψ̇)`` (rad, rad/s) at the start of the sample; ``b``, ``c`` the (pos, vel, acc) of the bar
    CoMs along the tilt direction at its start (m, m/s, m/s²); ``jb``, ``jc`` their constant jerks over
    it (m/s³). Inside the sample the CoM motion is the exact cubic of (8). ``δ`` (rad/s²) is an extra
    tilt acceleration fading linearly to zero over the sample, ``δ (1 − τ/T)`` (0: the model alone).
    """
    acc = tilt_acceleration_function(robot, axis)
    z, b, c = ca.SX.sym("z", 2), ca.SX.sym("b", 3), ca.SX.sym("c", 3)
    jb, jc, delta = ca.SX.sym("jb"), ca.SX.sym("jc"), ca.SX.sym("delta")

    def com(x0, j, tau):
        return (
            x0[0] + x0[1] * tau + x0[2] * tau**2 / 2 + j * tau**3 / 6,
            x0[1] + x0[2] * tau + j * tau**2 / 2,
            x0[2] + j * tau,
        )

    def rhs(tau, zz):
        bp, bv, ba = com(b, jb, tau)
        cp, cv, ca_ = com(c, jc, tau)
        psi_dd = acc(ca.vertcat(bp, bv, ba, cp - bp, cv - bv, ca_ - ba, zz[0], zz[1]))
        return ca.vertcat(zz[1], psi_dd + delta * (1 - tau / T))

    h = T / steps
    zk = z
    for i in range(steps):
        t0 = i * h
        k1 = rhs(t0, zk)
        k2 = rhs(t0 + h / 2, zk + h / 2 * k1)
        k3 = rhs(t0 + h / 2, zk + h / 2 * k2)
        k4 = rhs(t0 + h, zk + h * k3)
        zk = zk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(
        "tilt_sample_step", [z, b, c, jb, jc, delta], [zk], ["z", "b", "c", "jb", "jc", "delta"], ["z_next"]
    )


@dataclass
class _Horizon:
    """Symbolic quantities of the horizon shared by the NLPs and the output Function."""

    p: ca.SX
    jb: ca.SX
    jc: ca.SX
    b: AxisMotion
    c: AxisMotion
    z0: ca.SX
    b_states: list[ca.SX]  # (pos, vel, acc) at the start of each sample 0..N-1
    c_states: list[ca.SX]
    deltas: list[ca.SX]  # the fading extra tilt acceleration δ of each sample (only sample 0's is not 0)


def _horizon(robot: Robot, ctrl: ControllerConfig, axis: str) -> _Horizon:
    geom = robot.axis(axis)
    N, T = ctrl.horizon, ctrl.sampling_period
    pm = prediction_matrices(N, T)
    p, par = parameter_symbols()
    jb, jc = ca.SX.sym("jerk_b", N), ca.SX.sym("jerk_c", N)
    phi = par["yaw"] + geom.normal_angle
    b0 = rotate_to_frame(phi, par["b"][0:3], par["b"][3:6])[0]  # (pos, vel, acc) along the tilt direction
    c0 = rotate_to_frame(phi, par["c"][0:3], par["c"][3:6])[0]
    b = AxisMotion.predict(pm, jb, b0)
    c = AxisMotion.predict(pm, jc, c0)

    def states(m: AxisMotion, x0: ca.SX) -> list[ca.SX]:
        return [x0] + [ca.vertcat(m.pos[k], m.vel[k], m.acc[k]) for k in range(N - 1)]

    psi0 = par["psi"]
    deltas = [ca.SX(0.0) for _ in range(N)]
    if ctrl.tilt.nonlinear.initial_acceleration == "measured":
        # the prediction starts from the measured ψ̈₀, which fades into the model's over the first
        # sample, as in the linear MPC (its ψ is a cubic from ψ̈₀ meeting (7) at sample 1)
        model = tilt_acceleration_function(robot, axis)(ca.vertcat(b0, c0 - b0, psi0[0], psi0[1]))
        deltas[0] = psi0[2] - model
    return _Horizon(p, jb, jc, b, c, psi0[0:2], states(b, b0), states(c, c0), deltas)


# --------------------------------------------------------------------------------------------------
# The NLPs
# --------------------------------------------------------------------------------------------------


@dataclass
class _Nlp:
    """One NLP (hard or soft): its expressions, numeric bounds and derivative Functions.

    ``jac_fg`` is ``(x, p) → (f, ∇f, g, ∂g/∂x)`` with the continuity rows differentiated sample by
    sample (the local Jacobian of one sample's RK4 map, chained with the constant maps from the jerks
    to the CoM states): CasADi's automatic Jacobian of the condensed graph costs 6–12× more.
    ``hess_gn`` is the objective's constant diagonal Hessian, ``hess_exact`` the Lagrangian's.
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


def _nlp(
    robot: Robot, ctrl: ControllerConfig, axis: str, hz: _Horizon, step: ca.Function, soft: bool
) -> _Nlp:
    N = ctrl.horizon
    w = ctrl.tilt.weights
    psi, psi_dot = ca.SX.sym("psi", N), ca.SX.sym("psi_dot", N)
    jerks = ca.vertcat(hz.jb, hz.jc)
    parts = [jerks, psi, psi_dot]
    inf = np.inf
    vmax, amax = robot.limits.base_velocity, robot.limits.base_acceleration
    reach_lo, reach_hi = tilt_reach_bounds(robot, ctrl, axis)
    reach = hz.c.pos - hz.b.pos
    linear_rows: list[tuple[str, ca.SX, float, float]] = [
        ("base_velocity", hz.b.vel, -vmax, vmax),
        ("base_acceleration", hz.b.acc, -amax, amax),
    ]
    jmax = robot.limits.base_jerk
    jlb = np.concatenate([np.full(N, -jmax if jmax is not None else -inf), np.full(N, -inf)])
    lbx = [jlb, np.zeros(N), np.full(N, -inf)]  # (27): Ψ ≥ 0 as a bound of the lifted states
    ubx = [-jlb, np.full(N, inf), np.full(N, inf)]
    diag = [np.full(2 * N, w.jerk), np.full(N, w.tilt_angle), np.full(N, w.tilt_rate)]
    linear_cost = [np.zeros(4 * N)]
    if not soft:
        linear_rows.append(("reach", reach, reach_lo, reach_hi))
    else:
        # slacks on (26) and (27) as in the soft variant of the linear MPC: lb − s ≤ e ≤ ub + s, s ≥ 0
        s_reach, s_psi = ca.SX.sym("slack_reach", N), ca.SX.sym("slack_psi", N)
        parts += [s_reach, s_psi]
        linear_rows += [
            ("reach_lb", reach + s_reach, reach_lo, inf),
            ("reach_ub", reach - s_reach, -inf, reach_hi),
            ("psi_nonnegative", psi + s_psi, 0.0, inf),
        ]
        lbx[1] = np.full(N, -inf)
        lbx += [np.zeros(2 * N)]
        ubx += [np.full(2 * N, inf)]
        ws = ctrl.solver.soft_constraint_weight
        diag += [np.full(2 * N, ws)]
        linear_cost += [np.full(2 * N, ws)]
    x = ca.vertcat(*parts)
    n_x = int(x.numel())
    H = np.concatenate(diag)
    c_lin = np.concatenate(linear_cost)
    # the objective ½ xᵀ diag(H) x + cᵀ x: (22)–(24) weighted, plus the slack penalty of the soft NLP
    f = 0.5 * ca.dot(ca.DM(H), x * x) + ca.dot(ca.DM(c_lin), x)
    grad_f = ca.DM(H) * x + ca.DM(c_lin)
    # continuity of the lifted (ψ, ψ̇) over each sample, differentiated sample by sample
    u, dl = ca.SX.sym("u", 10), ca.SX.sym("delta")  # (z, b, c, jb, jc) of one sample, and its δ
    phi = ca.cse(step(u[0:2], u[2:5], u[5:8], u[8], u[9], dl))
    local = ca.Function("tilt_sample_jacobian", [u, dl], [phi, ca.cse(ca.jacobian(phi, u))])
    mu = ca.SX.sym("mu", 2)
    local_hess = ca.Function("tilt_sample_hessian", [u, dl, mu], [ca.hessian(ca.dot(mu, phi), u)[0]])
    zero_p = ca.DM.zeros(hz.p.numel())
    gaps, gap_jac, u_maps, u_exprs = [], [], [], []
    zk = hz.z0
    for k in range(N):
        uk = ca.vertcat(zk, hz.b_states[k], hz.c_states[k], hz.jb[k], hz.jc[k])
        Mk = ca.evalf(ca.substitute(ca.jacobian(uk, x), hz.p, zero_p))  # constant: uk is affine in x
        phik, Jk = local(uk, hz.deltas[k])
        zk = ca.vertcat(psi[k], psi_dot[k])
        Ek = ca.evalf(ca.jacobian(zk, x))
        gaps.append(zk - phik)
        gap_jac.append(Ek - ca.mtimes(Jk, Mk))
        u_maps.append(Mk)
        u_exprs.append(uk)
    groups, g_parts, jac_parts, lbg, ubg, r = {}, [], [], [], [], 0
    rows = [("continuity", ca.vertcat(*gaps), 0.0, 0.0)] + linear_rows
    for name, e, lo, hi in rows:
        n = int(e.numel())
        groups[name] = slice(r, r + n)
        r += n
        g_parts.append(e)
        if name == "continuity":
            jac_parts.append(ca.vertcat(*gap_jac))
        else:
            J = ca.jacobian(e, x)
            if ca.depends_on(J, x) or ca.depends_on(J, hz.p):
                raise ValueError(f"constraint group '{name}' of the tilt NLP must be linear")
            jac_parts.append(ca.SX(ca.evalf(J)))
        lbg.append(np.full(n, lo))
        ubg.append(np.full(n, hi))
    g = ca.vertcat(*g_parts)
    jac_g = ca.vertcat(*jac_parts)
    name = f"tilt_nonlinear_{axis}" + ("_soft" if soft else "")
    jac_fg = ca.Function(
        f"{name}_jac_fg", [x, hz.p], [f, grad_f, g, jac_g], ["x", "p"], ["f", "grad_f", "g", "jac_g"]
    )
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", r)
    hess_args, hess_names = [x, hz.p, lam_f, lam_g], ["x", "p", "lam_f", "lam_g"]
    H_gn = lam_f * ca.SX(ca.DM(ca.Sparsity.diag(n_x), H))
    hess_gn = ca.Function(f"{name}_hess_gn", hess_args, [H_gn], hess_names, ["hess"])
    hess_exact = None
    if ctrl.tilt.nonlinear.hessian == "exact":
        # objective + Σ_k M_kᵀ ∇²(λ_kᵀ (z_{k+1} − Φ_k)) M_k, the gap rows of sample k being 2k, 2k + 1
        H_ex = ca.densify(H_gn)
        for k in range(N):
            Hk = local_hess(u_exprs[k], hz.deltas[k], lam_g[2 * k : 2 * k + 2])
            H_ex = H_ex - ca.mtimes(u_maps[k].T, ca.mtimes(Hk, u_maps[k]))
        hess_exact = ca.Function(f"{name}_hess_exact", hess_args, [H_ex], hess_names, ["hess"])
    return _Nlp(
        name=name,
        x=x,
        p=hz.p,
        f=f,
        g=g,
        lbx=np.concatenate(lbx),
        ubx=np.concatenate(ubx),
        lbg=np.concatenate(lbg),
        ubg=np.concatenate(ubg),
        jac_fg=jac_fg,
        hess_gn=hess_gn,
        hess_exact=hess_exact,
        groups=groups,
    )


@dataclass
class SqpStats:
    """What the SQP did in the last solve of one NLP.

    Attributes:
        return_status: CasADi's ``sqpmethod`` return status (or the exception text).
        iterations: SQP iterations done.
        primal_infeasibility: largest violation of the NLP's constraints and bounds at the returned
            iterate (rad and rad/s for the continuity rows).
        step_norm: ∞-norm of the change of the primal variables over the solve.
        time_s: wall time of the SQP, s.
    """

    return_status: str = ""
    iterations: int = 0
    primal_infeasibility: float = float("nan")
    step_norm: float = float("nan")
    time_s: float = 0.0


class _Sqp:
    """``sqpmethod`` on one NLP for a number of iterations, evaluated through CasADi's buffer
    interface."""

    def __init__(self, nlp: _Nlp, ctrl: ControllerConfig, backend: str, iterations: int):
        opts = ctrl.tilt.nonlinear
        self.nlp = nlp
        self._feasibility = ctrl.solver.feasibility_check
        self._quiet = _silenced_c_output if backend == "qpoases" else contextlib.nullcontext
        qp_opts = conic_options(backend, ctrl.solver)
        qp_opts["print_time"] = False
        sqp_opts: dict = {
            "qpsol": backend,
            "qpsol_options": qp_opts,
            "max_iter": iterations,
            "max_iter_ls": 0,  # full steps
            "tol_pr": opts.tolerance,
            "tol_du": opts.tolerance,
            "min_step_size": 1e-14,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
            "calc_lam_p": False,
            "hessian_approximation": "exact",
            "jac_fg": nlp.jac_fg,
        }
        if opts.hessian == "gauss_newton":
            sqp_opts["hess_lag"] = nlp.hess_gn
        else:
            sqp_opts["hess_lag"] = nlp.hess_exact
            # 'eigen-clip' and 'eigen-reflect' raise "basic_string: construction from null is not
            # valid" in CasADi 3.8's sqpmethod; 'regularize' shifts the spectrum when it is needed
            sqp_opts["convexify_strategy"] = "regularize"
            sqp_opts["convexify_margin"] = 0.5 * ctrl.tilt.weights.jerk
        with self._quiet():
            self.solver = ca.nlpsol(
                f"{nlp.name}_sqp{iterations}",
                "sqpmethod",
                {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g},
                sqp_opts,
            )
        f = self.solver
        self._in = {name: np.zeros(f.nnz_in(name)) for name in f.name_in()}
        self._out = {name: np.zeros(f.nnz_out(name)) for name in f.name_out()}
        self._in["lbx"][:], self._in["ubx"][:] = nlp.lbx, nlp.ubx
        self._in["lbg"][:], self._in["ubg"][:] = nlp.lbg, nlp.ubg
        self._buffer, self._evaluate = f.buffer()
        for i, name in enumerate(f.name_in()):
            self._buffer.set_arg(i, memoryview(self._in[name]))
        for i, name in enumerate(f.name_out()):
            self._buffer.set_res(i, memoryview(self._out[name]))
        self.stats = SqpStats()

    def solve(
        self, p: np.ndarray, x0: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray
    ) -> tuple[bool, str]:
        """Run the SQP from ``(x0, λ)``; returns (accepted, status)."""
        t0 = time.perf_counter()
        self._in["p"][:] = p
        self._in["x0"][:] = x0
        self._in["lam_x0"][:] = lam_x0
        self._in["lam_g0"][:] = lam_g0
        try:
            with self._quiet():
                self._evaluate()
            ret = self._buffer.ret()
            stats = self._buffer.stats()
            message = str(stats.get("return_status", ""))
        except RuntimeError as exc:  # sqpmethod raises when a QP fails for another reason than infeasibility
            text = str(exc).strip()
            ret, stats, message = 1, {}, text.splitlines()[-1] if text else "error"
        x, g = self._out["x"], self._out["g"]
        self.stats = SqpStats(
            return_status=message,
            iterations=int(stats.get("iter_count", 0)) if stats else 0,
            time_s=time.perf_counter() - t0,
        )
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(g))):
            return False, "numerical_error"
        nlp = self.nlp
        self.stats.primal_infeasibility = max(
            float(np.max(nlp.lbg - g, initial=0.0)),
            float(np.max(g - nlp.ubg, initial=0.0)),
            float(np.max(nlp.lbx - x, initial=0.0)),
            float(np.max(x - nlp.ubx, initial=0.0)),
        )
        self.stats.step_norm = float(np.max(np.abs(x - x0), initial=0.0))
        if ret != 0 or message not in _ACCEPTED:
            return False, _status(message, stats)
        if message == "Search_Direction_Becomes_Too_Small" and self.stats.primal_infeasibility > 1e-6:
            return False, "failed"  # a zero step away from a solution: a QP failed
        if self.linear_violation() > self._feasibility:
            return False, "constraint_violation"
        continuity = nlp.groups["continuity"]
        if float(np.max(np.abs(g[continuity]))) > CONTINUITY_ACCEPTANCE:
            return False, "failed"
        return True, "optimal"

    def linear_violation(self) -> float:
        """Largest violation of the linear constraints and the bounds by the returned iterate: (25),
        (26) or its soft rows, the jerk bound, (27) as a bound (they hold after any solved QP step)."""
        nlp, g, x = self.nlp, self._out["g"], self._out["x"]
        v = max(float(np.max(nlp.lbx - x, initial=0.0)), float(np.max(x - nlp.ubx, initial=0.0)))
        for name, sl in nlp.groups.items():
            if name != "continuity":
                v = max(v, float(np.max(nlp.lbg[sl] - g[sl])), float(np.max(g[sl] - nlp.ubg[sl])))
        return v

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
    """The outcome of :meth:`NonlinearTiltMpc.run_sqp`: the primal-dual iterate, whether it would be
    accepted as a plan, the status and the statistics."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    accepted: bool
    status: str
    stats: SqpStats


def _status(message: str, stats: dict) -> str:
    low = message.lower()
    if "infeasib" in low or str(stats.get("unified_return_status", "")) == "SOLVER_RET_INFEASIBLE":
        return "infeasible"
    if "nan" in low or "regular" in low:
        return "numerical_error"
    if "maximum" in low and "iteration" in low:
        return "max_iterations"
    return "failed"


def kkt_residuals(
    nlp: _Nlp, p: np.ndarray, x: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray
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


# --------------------------------------------------------------------------------------------------
# The MPC
# --------------------------------------------------------------------------------------------------


class NonlinearTiltMpc:
    """The nonlinear tilt MPC about ``axis``, with the interface of :class:`~toolbox.mpc.solve_mpc.Mpc`.

    Args:
        robot: the robot model.
        ctrl: the controller config (``ctrl.tilt.nonlinear`` for the SQP).
        axis: 'front', 'left' or 'right'.
        backend: QP solver of the SQP, 'daqp' (default) or 'qpoases'.
        sqp_iterations: overrides ``ctrl.tilt.nonlinear.sqp_iterations`` (e.g. for comparisons).

    Attributes:
        mode: 'tilt'; axis, backend_name, N, T as in :class:`~toolbox.mpc.solve_mpc.Mpc`.
        stats: :class:`SqpStats` of the last SQP run (hard NLP, or soft when it was used).
    """

    mode = "tilt"

    def __init__(
        self,
        robot: Robot,
        ctrl: ControllerConfig,
        axis: str,
        backend: str = "daqp",
        sqp_iterations: int | None = None,
    ):
        if backend not in QP_BACKENDS:
            raise ValueError(
                f"the nonlinear tilt MPC's QPs are solved by one of {list(QP_BACKENDS)}, got {backend!r}"
            )
        geom = robot.axis(axis)
        check_sampling_period(robot.params, ctrl.sampling_period)
        opts = ctrl.tilt.nonlinear
        self.robot, self.ctrl, self.axis = robot, ctrl, axis
        self.backend_name = backend
        self.N, self.T = ctrl.horizon, ctrl.sampling_period
        self.frame_angle_offset = geom.normal_angle
        self.sqp_iterations = int(sqp_iterations or opts.sqp_iterations)
        self.cold_start_iterations = max(self.sqp_iterations, opts.cold_start_iterations)
        self._shift_fraction = min(1.0, ctrl.resolve_period / ctrl.sampling_period)
        N = self.N
        hz = _horizon(robot, ctrl, axis)
        self.step_function = sample_step_function(robot, axis, self.T, opts.integration_steps)
        self.acceleration_function = tilt_acceleration_function(robot, axis)
        self.hard_nlp = _nlp(robot, ctrl, axis, hz, self.step_function, soft=False)
        self.soft_nlp = _nlp(robot, ctrl, axis, hz, self.step_function, soft=True)
        self._solvers: dict[tuple[str, int], _Sqp] = {}
        for kind in ("hard", "soft"):
            for n in (self.sqp_iterations, self.cold_start_iterations):
                self._solver(kind, n)
        self._outputs, self._output_slices = self._output_function(hz)
        f = self._outputs
        self._o_in = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._o_out = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self._o_buffer, self._o_eval = f.buffer()
        for i, a in enumerate(self._o_in):
            self._o_buffer.set_arg(i, memoryview(a))
        for i, a in enumerate(self._o_out):
            self._o_buffer.set_res(i, memoryview(a))
        self._p = np.empty(int(hz.p.numel()))
        self.n_decision = 2 * N
        self.stats = SqpStats()
        self.attempts: list[tuple[str, str, str]] = []
        self.reset()

    # ----------------------------------------------------------------------------------------------

    def _output_function(self, hz: _Horizon) -> tuple[ca.Function, dict[str, slice]]:
        """``(jerks, p) → (traj, violation)``: the plan's trajectories by forward simulation, and the
        largest violation of (25)–(27) by them."""
        N = self.N
        zk = hz.z0
        psi, psi_dot, psi_ddot = [], [], []
        for k in range(N):
            zk = self.step_function(zk, hz.b_states[k], hz.c_states[k], hz.jb[k], hz.jc[k], hz.deltas[k])
            psi.append(zk[0])
            psi_dot.append(zk[1])
            bk = ca.vertcat(hz.b.pos[k], hz.b.vel[k], hz.b.acc[k])
            ck = ca.vertcat(hz.c.pos[k], hz.c.vel[k], hz.c.acc[k])
            psi_ddot.append(self.acceleration_function(ca.vertcat(bk, ck - bk, zk[0], zk[1])))
        outs = {
            "jerk_b": hz.jb,
            "jerk_c": hz.jc,
            "b_pos": hz.b.pos,
            "b_vel": hz.b.vel,
            "b_acc": hz.b.acc,
            "c_pos": hz.c.pos,
            "c_vel": hz.c.vel,
            "c_acc": hz.c.acc,
            "psi": ca.vertcat(*psi),
            "psi_dot": ca.vertcat(*psi_dot),
            "psi_ddot": ca.vertcat(*psi_ddot),
        }
        slices, k = {}, 0
        for name in OUTPUT_KEYS:
            slices[name] = slice(k, k + N)
            k += N
        vmax, amax = self.robot.limits.base_velocity, self.robot.limits.base_acceleration
        reach_lo, reach_hi = tilt_reach_bounds(self.robot, self.ctrl, self.axis)
        reach = hz.c.pos - hz.b.pos
        terms = [
            ca.fabs(hz.b.vel) - vmax,
            ca.fabs(hz.b.acc) - amax,
            reach - reach_hi,
            reach_lo - reach,
            -outs["psi"],
        ]
        jmax = self.robot.limits.base_jerk
        if jmax is not None:
            terms.append(ca.fabs(hz.jb) - jmax)
        viol = ca.fmax(ca.mmax(ca.vertcat(*terms)), 0)
        jerks = ca.vertcat(hz.jb, hz.jc)
        f = ca.Function(
            f"tilt_nonlinear_{self.axis}_outputs",
            [jerks, hz.p],
            [ca.vertcat(*(outs[n] for n in OUTPUT_KEYS)), viol],
            ["jerks", "p"],
            ["traj", "violation"],
        )
        return f, slices

    def simulate(self, jerks: np.ndarray, p: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
        """The trajectories of the plan with ``jerks`` (2N, m/s³) from the packed parameters ``p``, and
        the largest violation of (25)–(27) by them."""
        self._o_in[0][:] = jerks
        self._o_in[1][:] = p
        self._o_eval()
        traj = self._o_out[0]
        return {name: traj[sl].copy() for name, sl in self._output_slices.items()}, float(self._o_out[1][0])

    def _solver(self, kind: str, iterations: int) -> _Sqp:
        """The SQP of the NLP ``kind`` ('hard' or 'soft') with ``iterations`` iterations (built once)."""
        key = (kind, int(iterations))
        if key not in self._solvers:
            nlp = self.hard_nlp if kind == "hard" else self.soft_nlp
            self._solvers[key] = _Sqp(nlp, self.ctrl, self.backend_name, int(iterations))
        return self._solvers[key]

    def run_sqp(
        self,
        p: np.ndarray,
        iterations: int,
        x0: np.ndarray | None = None,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
        soft: bool = False,
    ) -> SqpResult:
        """Low-level: ``iterations`` SQP iterations on the hard (or soft) NLP for the packed parameters
        ``p`` from ``(x0, λ)`` (default: the cold start, zeros). No fallback, no warm-start update.

        The NLP's variables are ``[B⃛; C⃛; Ψ; Ψ̇]`` (m/s³, rad, rad/s; the soft NLP appends the slacks of
        (26) and (27)); see :attr:`hard_nlp` / :attr:`soft_nlp` for bounds and constraint rows.
        """
        nlp = self.soft_nlp if soft else self.hard_nlp
        sqp = self._solver("soft" if soft else "hard", iterations)
        x0 = np.zeros(nlp.n_x) if x0 is None else np.asarray(x0, float)
        lam_x0 = np.zeros(nlp.n_x) if lam_x0 is None else np.asarray(lam_x0, float)
        lam_g0 = np.zeros(nlp.n_g) if lam_g0 is None else np.asarray(lam_g0, float)
        ok, status = sqp.solve(p, x0, lam_x0, lam_g0)
        return SqpResult(sqp.x.copy(), sqp.lam_x.copy(), sqp.lam_g.copy(), ok, status, sqp.stats)

    def reset(self) -> None:
        """Forget the previous solution (warm start) and the previous plan (fallback)."""
        self._warm: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray] | None] = {"hard": None, "soft": None}
        self._previous: np.ndarray | None = None

    # ----------------------------------------------------------------------------------------------

    def _shifted(self, v: np.ndarray, hold: np.ndarray) -> np.ndarray:
        """Shift each length-N block of ``v`` by the control period (``resolve_period / T`` of a sample,
        linear interpolation); a block's last value is held (``hold``) or faded to zero."""
        a = self._shift_fraction
        blocks = v.reshape(-1, self.N)
        last = np.where(hold, blocks[:, -1], 0.0)[:, None]
        nxt = np.hstack([blocks[:, 1:], last])
        return ((1 - a) * blocks + a * nxt).ravel()

    def _attempt(self, kind: str, p: np.ndarray, warm: bool) -> tuple[_Sqp, bool, str]:
        """One SQP run on the NLP ``kind`` ('hard' or 'soft'), warm-started from its previous solution
        shifted (``sqp_iterations``) or cold from zero jerks and Ψ = Ψ̇ = 0 (``cold_start_iterations``)."""
        nlp = self.hard_nlp if kind == "hard" else self.soft_nlp
        if warm:
            x, lx, lg = self._warm[kind]
            hold = np.arange(nlp.n_x // self.N) >= 2  # jerks fade to zero, states and slacks are held
            x0, lx0, lg0 = self._shifted(x, hold), self._shifted(lx, hold), lg
            sqp = self._solver(kind, self.sqp_iterations)
        else:
            x0, lx0, lg0 = np.zeros(nlp.n_x), np.zeros(nlp.n_x), np.zeros(nlp.n_g)
            sqp = self._solver(kind, self.cold_start_iterations)
        ok, status = sqp.solve(p, x0, lx0, lg0)
        self.stats = sqp.stats
        self.attempts.append((kind, "warm" if warm else "cold", status))
        return sqp, ok, status

    def solve(self, state: MpcState, refs: References | None = None) -> Plan:
        """Solve for ``state`` (``refs`` are unused by the tilt MPC, as in the linear one).

        Attempts, until one is accepted: the hard NLP warm-started (if a previous solution exists),
        the hard NLP cold, the same two for the soft NLP; then the previous plan shifted by one sample,
        then zero jerks. :attr:`attempts` lists them as ``(nlp, start, status)``.
        """
        t0 = time.perf_counter()
        p = pack_parameters(state, refs, self._p)
        N = self.N
        status, fallback = "failed", "zero_jerk"
        x: np.ndarray | None = None
        self.attempts: list[tuple[str, str, str]] = []
        for kind in ("hard", "soft"):
            for warm in (True, False):
                if warm and self._warm[kind] is None:
                    continue
                sqp, ok, st = self._attempt(kind, p, warm)
                if kind == "hard":
                    status = st
                if ok:
                    x = sqp.x[: 2 * N].copy()
                    fallback = "none" if kind == "hard" else "soft"
                    self._warm[kind] = (sqp.x.copy(), sqp.lam_x.copy(), sqp.lam_g.copy())
                    break
                self._warm[kind] = None
            if x is not None:
                break
        if x is None:
            if self._previous is not None:
                seqs = self._previous.reshape(2, N)
                x, fallback = np.hstack([seqs[:, 1:], np.zeros((2, 1))]).ravel(), "previous_plan"
            else:
                x, fallback = np.zeros(2 * N), "zero_jerk"
        traj, viol = self.simulate(x, p)
        if not all(np.all(np.isfinite(v)) for v in traj.values()):
            # the model itself diverged (far outside its validity): never hand out a NaN
            x, fallback = np.zeros(2 * N), "zero_jerk"
            traj, viol = self.simulate(x, p)
            for v in traj.values():
                np.nan_to_num(v, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
            viol = viol if np.isfinite(viol) else float("inf")
        self._previous = x.copy()
        return Plan(
            mode=self.mode,
            axis=self.axis,
            frame_angle=float(state.yaw + self.frame_angle_offset),
            status=status,
            fallback=fallback,
            solver=f"sqp_{self.backend_name}",
            solve_time_s=time.perf_counter() - t0,
            decision=x,
            trajectories=traj,
            violation=float(viol) if np.isfinite(viol) else float(np.finfo(float).max),
            sampling_period=self.T,
        )


def build_nonlinear_tilt_mpc(
    robot: Robot, ctrl: ControllerConfig, axis: str, backend: str | None = None
) -> NonlinearTiltMpc:
    """The nonlinear tilt MPC about ``axis``; ``backend`` (default: the config's) solves its QPs."""
    backend = backend or ctrl.solver.backend
    if backend not in QP_BACKENDS:
        raise ValueError(
            f"tilt.model 'nonlinear' solves its QPs with one of {list(QP_BACKENDS)} (CasADi's sqpmethod), "
            f"got backend {backend!r}"
        )
    return NonlinearTiltMpc(robot, ctrl, axis, backend)
