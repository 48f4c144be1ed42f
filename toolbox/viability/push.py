"""The push-inclusive recovery limit: the largest push of a given shape that *some* admissible control
survives, from rest (or driving) on three wheels.

The ratio ψ̇(push end) / ψ̇_max(push-end state) of the recovery maps judges a controller by the state a
push leaves *open loop*; a controller that acts during the push moves that state, so for long pushes the
ratio can exceed 1. This module measures the push itself: maximise the push force F over every control
(base and upper-body jerk within the limits of :class:`~toolbox.viability.ViabilityLimits`) on the same
exact two-mass model the viability problem and the reduced plant use (:mod:`toolbox.viability.ocp`).

Problem (along the tilt direction x of one axis, SI units; state and inputs as
:mod:`toolbox.viability.ocp`: ``x = (ψ, ψ̇, b̄, b̄̇, b̄̈, k, k̇, k̈)``, ``u = (b̄⃛, k⃛)``), three phases of one
multiple-shooting chain:

0. **three wheels**, ``[0, t_l]`` (N0 intervals of ``t_l / N0``): ψ = ψ̇ = 0, the push acting; the CoP
   of (1) with the push moment (:func:`~toolbox.model.equations.cop_general_with_push`, constant
   heights, as the reduced plant's three-wheel phase) stays in ``[−e_back, d]`` along x at the nodes
   (``e_back``: the support triangle's extent behind the base centre, opposite the edge). The lift-off
   time ``t_l ∈ [0, D]`` is a decision variable (the base may delay lift-off by accelerating);
1. **tilted, pushed**, ``[t_l, D]`` (N1 intervals): ψ̈ from
   :func:`~toolbox.model.equations.tilt_dynamics_exact`
   with the push force and its height moment on the tilting body line — the reduced plant's two-wheel
   dynamics restricted to motion along the tilt direction;
2. **recovery**, ``[D, D + T]`` (N2 intervals of a free length): no push, the constraints of the
   viability problem (ψ ≥ 0 at the nodes, vertical contact force ≥ 0, touchdown ``ψ(T) = 0`` with
   ``−ψ̇_lim ≤ ψ̇(T) ≤ 0``). ``T`` may be 0: a robot back on three wheels (or never lifted) at the push
   end has recovered, as a touchdown ends the viability problem.

The push at time t is ``F · s(t) · û`` with û the push direction, s the profile (constant 1, ramp t/D,
half-sine sin(πt/D)); only its component ``F s(t) (n·û)`` along the tilt direction n moves ψ (a force
along the axis has no moment about it). Path constraints on every phase: base velocity (nodes and
mid-interval), acceleration, jerk, reach box, upper-body jerk. Objective ``−F + tiny jerk regularisation``.

Restrictions (each makes F_lim a lower bound of the true limit): one lift-off and one touchdown (a robot
that touches down during the push and lifts off again is not represented); motion along the tilt
direction only (the base does not move along the axis, no yaw); the CoP along the axis in phase 0 is not
constrained (the push along the axis and a triangle corner are ignored).

Starts. The NLP is posed for the force along the tilt direction (parameter gain 1; F_lim = F_along /
(n·û)): a diagonal push is the push from behind scaled, the same problem, solved the same way. IPOPT
finds a local optimum of this non-convex problem, a lower bound of the limit: ``force_scales`` gives one
start per scale of the impulse guess and ``warm_start`` one more from a solved problem of the same shape
(the recovery maps' driving cells start from the same push standing, its base motion shifted to the
initial velocity); the largest certified force of the starts is the result. Measured (driving at
0.5 m/s, 0.05 s push from the side about the left edge, initial velocity −0.256 m/s along its normal):
the impulse guess stopped at 360 N, a push the controller beats by 24 %, the standing optimum (480 N)
as warm start gives 490.6 N in 59 iterations (13 s).

Each optimum is certified: its inputs, lift-off time and interval lengths are re-simulated through the
same phases by RK4 with :data:`~toolbox.viability.ocp.CERTIFY_STEPS` sub-steps per interval (residual: the
largest |ψ| difference at the nodes; the largest phase-0 CoP excess); a residual above
:data:`~toolbox.viability.ocp.CERTIFY_TOLERANCE` marks it 'failed'. The replay on the reduced plant (its
own lift-off and touchdown logic, 3-D dynamics) is
:func:`toolbox.experiments.viability_check.certify_push_on_plant`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from toolbox.exceptions import ConfigError
from toolbox.model.config import AXIS_NAMES
from toolbox.model.equations import TwoMassParameters, cop_general_with_push, tilt_dynamics_exact
from toolbox.model.rigid_tilt import RigidBodyParameters, rigid_tilt_dynamics_exact
from toolbox.model.robot import Robot
from toolbox.viability.limits import ViabilityLimits
from toolbox.viability.ocp import (
    _IPOPT_OPTIONS,
    CERTIFY_STEPS,
    CERTIFY_TOLERANCE,
    H_SCALE,
    INPUT_NAMES,
    JERK_SCALE,
    REGULARISATION,
    RK4_STEPS,
    STATE_NAMES,
    U_SCALE,
    actuation_bounds,
    max_recoverable_rate,
    rigid_parameters,
)

PROFILES: tuple[str, ...] = ("constant", "ramp", "half_sine")
"""Push time profiles (as :class:`toolbox.plants.base.Push`)."""

F_SCALE = 100.0
"""N per unit of the force decision variable."""

PHASES: tuple[str, ...] = ("ground", "pushed", "recovery")

MODELS: tuple[str, ...] = ("exact", "rigid")
"""Tilt models of the push limit: 'exact' (the two-mass rotation (3) about the ground edge) or 'rigid'
(about the wheel axle line, with the bodies' rotational inertias: :mod:`toolbox.model.rigid_tilt`, the
PyBullet body's tilt). The linear relation (7) has no push term."""


# --------------------------------------------------------------------------------------------------
# Dynamics of the phases (CasADi Functions, cached)
# --------------------------------------------------------------------------------------------------


def _profile(profile: str, t, duration):
    if profile == "constant":
        return 1.0 + 0.0 * t
    if profile == "ramp":
        return t / duration
    return ca.sin(math.pi * t / duration)


@lru_cache(maxsize=16)
def push_dynamics(P: TwoMassParameters, d: float, rigid: RigidBodyParameters | None = None) -> ca.Function:
    """``f(x, u, f_x, g_x) -> (ẋ_tilted, normal_force, ẋ_ground, cop_x)`` with a push.

    ``f_x`` (N): the push force along the tilt direction; ``g_x`` (N·m): its height moment (height × f_x).
    Tilted: ψ̈ of :func:`~toolbox.model.equations.tilt_dynamics_exact` (motion along x only, θ = 0), or
    with ``rigid`` of :func:`~toolbox.model.rigid_tilt.rigid_tilt_dynamics_exact` (pivot at the axle line,
    the bodies' inertias; the push line turns about the axle too), the vertical contact force (N).
    Ground (three wheels): ψ̈ = ψ̇ = 0, and the CoP along x relative to the base centre b̄ (m) from
    :func:`~toolbox.model.equations.cop_general_with_push` at the bar heights (the same for both models:
    nothing turns). With ``f_x = g_x = 0`` the tilted part equals :func:`toolbox.viability.ocp.dynamics`.
    """
    x, u = ca.SX.sym("x", 8), ca.SX.sym("u", 2)
    fx, gx = ca.SX.sym("f_x"), ca.SX.sym("g_x")
    psi, psi_dot, b, bd, bdd, k, kd, kdd = (x[i] for i in range(8))
    zero = 0.0 * psi
    F = ca.vertcat(fx, 0, 0)
    G = ca.vertcat(gx, 0, 0)
    q = ca.vertcat(b, zero, k, zero, zero, psi)
    q_dot = ca.vertcat(bd, zero, kd, zero, zero, psi_dot)
    q_dd = ca.vertcat(bdd, zero, kdd, zero, zero)
    if rigid is None:
        psi_dd, _, normal = tilt_dynamics_exact(P, d, q, q_dot, q_dd, F, G)
    else:
        psi_dd, _, normal = rigid_tilt_dynamics_exact(P, d, rigid, q, q_dot, q_dd, F, G)
    tilted = ca.vertcat(psi_dot, psi_dd, bd, bdd, u[0], kd, kdd, u[1])
    ground = ca.vertcat(0, 0, bd, bdd, u[0], kd, kdd, u[1])
    cop = cop_general_with_push(
        P,
        ca.vertcat(b, 0, P.l),
        ca.vertcat(b + k, 0, P.h),
        ca.vertcat(bdd, 0, 0),
        ca.vertcat(bdd + kdd, 0, 0),
        ca.DM.zeros(3),
        ca.vertcat(b, 0, 0),
        ca.DM([0, 0, 1]),
        F,
        G,
    )
    return ca.Function(
        "push_dynamics",
        [x, u, fx, gx],
        [tilted, normal, ground, cop[0] - b],
        ["x", "u", "f_x", "g_x"],
        ["xdot", "normal_force", "xdot_ground", "cop_x"],
    )


@lru_cache(maxsize=64)
def push_rk4(
    P: TwoMassParameters,
    d: float,
    phase: str,
    profile: str,
    steps: int,
    rigid: RigidBodyParameters | None = None,
) -> ca.Function:
    """``F(x, u, h, t0, F, height_gain, D) -> x(h)``: RK4 over one interval of ``phase`` starting at push
    time ``t0`` (s), the push ``F · profile(t)`` (N) of duration D (s) entering as force ``gain·F·s(t)``
    and height moment ``height·gain·F·s(t)`` (``height_gain = (height, gain)``); 'recovery' ignores it.
    The force is sampled at the start, middle and end of each sub-step, as the reduced plant does.
    ``rigid``: the tilt of :func:`push_dynamics` with the rigid-body parameters (None: 'exact')."""
    f = push_dynamics(P, d, rigid)
    x, u, h, t0 = ca.SX.sym("x", 8), ca.SX.sym("u", 2), ca.SX.sym("h"), ca.SX.sym("t0")
    Fm, hg, D = ca.SX.sym("F"), ca.SX.sym("hg", 2), ca.SX.sym("D")
    out = 2 if phase == "ground" else 0

    def rhs(xk, t):
        if phase == "recovery":
            return f(xk, u, 0.0, 0.0)[out]
        fx = hg[1] * Fm * _profile(profile, t, D)
        return f(xk, u, fx, hg[0] * fx)[out]

    dt = h / steps
    xk = x
    for i in range(steps):
        t = t0 + i * dt
        k1 = rhs(xk, t)
        k2 = rhs(xk + dt / 2 * k1, t + dt / 2)
        k3 = rhs(xk + dt / 2 * k2, t + dt / 2)
        k4 = rhs(xk + dt * k3, t + dt)
        xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(f"push_rk4_{phase}_{profile}_{steps}", [x, u, h, t0, Fm, hg, D], [xk])


# --------------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PushLimitResult:
    """The largest push of one shape some admissible control survives, with its optimal recovery.

    Attributes:
        force_max: F_lim, the push's peak force magnitude, N (meaningful unless ``status`` is 'failed').
        force_along: its component along the tilt direction, ``gain × force_max``, N.
        status: 'optimal', 'acceptable' (IPOPT's acceptable level) or 'failed' (no convergence, or a
            certification residual above :data:`~toolbox.viability.ocp.CERTIFY_TOLERANCE`).
        axis, duration (s), height (m), profile, gain (n·û), base_velocity (initial, along the tilt
            direction, m/s): the problem; model: its tilt model (:data:`MODELS`).
        liftoff_time: t_l, s after the push start (= duration: never lifted during the push).
        push_end: the state at the push end, ``{name: value}`` over
            :data:`~toolbox.viability.ocp.STATE_NAMES` (rad, rad/s, m, m/s, m/s²).
        touchdown_time: time of the touchdown after the push end, s (0: on three wheels at the push end).
        touchdown_rate: ψ̇ at the touchdown, rad/s.
        certification_residual: max |ψ_fine − ψ_ocp| at the nodes, rad.
        cop_excess: largest phase-0 CoP excess beyond ``[−e_back, d]`` in the fine re-simulation, m
            (≤ 0 when the robot stays on three wheels as planned; reported, not part of the status;
            None without a three-wheel phase).
        trajectory: ``t`` (s from the push start) and the states at the N + 1 nodes, ``phase`` index
            (0, 1, 2) of each interval and the jerks over the N intervals, ``normal_force`` (N) and
            ``cop_x`` (m, phase 0 only meaningful) at the nodes.
        solve_time_s, iterations, ipopt_status: of the IPOPT solve (build excluded).
    """

    force_max: float
    force_along: float
    status: str
    axis: str
    duration: float
    height: float
    profile: str
    gain: float
    base_velocity: float
    liftoff_time: float
    push_end: dict[str, float]
    touchdown_time: float
    touchdown_rate: float
    certification_residual: float
    cop_excess: float | None
    trajectory: dict[str, np.ndarray] = field(repr=False)
    solve_time_s: float = 0.0
    iterations: int = 0
    ipopt_status: str = ""
    starts: tuple[dict[str, Any], ...] = ()
    model: str = "exact"

    @property
    def ok(self) -> bool:
        """True unless the status is 'failed'."""
        return self.status != "failed"

    def to_dict(self, trajectory: bool = False) -> dict[str, Any]:
        """JSON-ready dict (the trajectory as lists, optional)."""
        out: dict[str, Any] = {
            k: getattr(self, k)
            for k in (
                "force_max",
                "force_along",
                "status",
                "axis",
                "duration",
                "height",
                "profile",
                "gain",
                "base_velocity",
                "liftoff_time",
                "touchdown_time",
                "touchdown_rate",
                "certification_residual",
                "cop_excess",
                "solve_time_s",
                "iterations",
                "ipopt_status",
                "model",
            )
        }
        out["push_end"] = dict(self.push_end)
        out["starts"] = [dict(st) for st in self.starts]
        if trajectory:
            out["trajectory"] = {k: np.asarray(v, float).tolist() for k, v in self.trajectory.items()}
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PushLimitResult:
        """The result of :meth:`to_dict` (``trajectory=True``: the trajectory as arrays; without it the
        trajectory is empty and the result cannot seed a warm start)."""
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in data.items() if k in names and k not in ("trajectory", "starts")}
        kw["trajectory"] = {k: np.asarray(v, float) for k, v in (data.get("trajectory") or {}).items()}
        kw["starts"] = tuple(dict(st) for st in data.get("starts") or ())
        kw["push_end"] = dict(data.get("push_end") or {})
        return cls(**kw)


# --------------------------------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------------------------------


def back_extent(robot: Robot, axis: str) -> float:
    """``e_back``: how far the support triangle reaches behind the base centre, opposite the edge of
    ``axis`` (max over the wheels of ``−n·w``), m. Bounds the three-wheel CoP along −n."""
    n = np.asarray(robot.axis(axis).normal, float)
    return float(max(-(n @ np.asarray(w, float)) for w in _wheel_points(robot)))


def _wheel_points(robot: Robot) -> list[np.ndarray]:
    wp = robot.wheel_positions
    return [np.asarray(v, float) for v in (wp.values() if isinstance(wp, dict) else wp)]


def liftoff_axis(robot: Robot, azimuth: float) -> tuple[str, float]:
    """(axis, gain): the edge a horizontal push of azimuth ``azimuth`` (rad, base frame) lifts the robot
    about first when it stands still (largest ``(n·û) / d``: the CoP of a static push moves along û), and
    ``gain = n·û`` of that edge."""
    u = np.array([math.cos(azimuth), math.sin(azimuth)])
    best = max(AXIS_NAMES, key=lambda a: float(robot.axis(a).normal @ u) / robot.axis(a).d)
    return best, float(robot.axis(best).normal @ u)


# --------------------------------------------------------------------------------------------------
# The problem
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _PushProblem:
    solver: ca.Function
    N0: int
    N1: int
    N2: int
    nx: int


@lru_cache(maxsize=8)
def _push_problem(
    P: TwoMassParameters,
    d: float,
    e_back: float,
    profile: str,
    N0: int,
    N1: int,
    N2: int,
    rigid: RigidBodyParameters | None = None,
):
    """The NLP, built once per (parameters, edge, profile, interval counts).

    Variables ``w = (X (8(N+1)), U / U_SCALE (2N), F / F_SCALE, λ = t_l / D, h2 / H_SCALE)``; parameters
    ``p = (D, height, gain)``. Constraints ``g = (gaps (8N), λ·(cop − d) and λ·(−e_back − cop) at the
    phase-0 nodes (2(N0+1), ≤ 0), normal force at the tilted nodes (N1 + N2, ≥ 0), base velocity at
    mid-interval (N))``. The CoP constraints are scaled by λ: with no three-wheel phase (λ = 0) they are
    void (the robot lifts off at once however hard it is pushed). ``rigid``: the rigid-body tilt (None:
    'exact').
    """
    N = N0 + N1 + N2
    nx = 8 * (N + 1)
    w = ca.SX.sym("w", nx + 2 * N + 3)
    p = ca.SX.sym("p", 3)
    D, height, gain = p[0], p[1], p[2]
    hg = ca.vertcat(height, gain)
    X = ca.reshape(w[:nx], 8, N + 1)
    U = U_SCALE * ca.reshape(w[nx : nx + 2 * N], 2, N)
    Fm = F_SCALE * w[nx + 2 * N]
    lam = w[nx + 2 * N + 1]
    h2 = H_SCALE * w[nx + 2 * N + 2]
    h0, h1 = lam * D / N0, (1 - lam) * D / N1
    f = push_dynamics(P, d, rigid)
    hs, t0s = [], []
    for i in range(N):
        if i < N0:
            ph, h, t0 = "ground", h0, i * h0
        elif i < N0 + N1:
            ph, h, t0 = "pushed", h1, lam * D + (i - N0) * h1
        else:
            ph, h, t0 = "recovery", h2, 0.0
        hs.append(h)
        t0s.append(t0)
    # one map per phase (the interval lengths and start times as inputs)
    H = ca.horzcat(*hs)
    T0 = ca.horzcat(*t0s)
    pieces = []
    for ph, a, b in (("ground", 0, N0), ("pushed", N0, N0 + N1), ("recovery", N0 + N1, N)):
        Fk = push_rk4(P, d, ph, profile, RK4_STEPS, rigid).map(b - a)
        pieces.append(X[:, a + 1 : b + 1] - Fk(X[:, a:b], U[:, a:b], H[:, a:b], T0[:, a:b], Fm, hg, D))
    gaps = ca.horzcat(*pieces)
    # phase-0 CoP at the nodes 0..N0 (force at the node times)
    t_nodes = ca.horzcat(*[i * h0 for i in range(N0 + 1)])
    fx = gain * Fm * _profile(profile, t_nodes, D)
    cop = f.map(N0 + 1)(X[:, : N0 + 1], ca.DM.zeros(2, N0 + 1), fx, height * fx)[3]
    g_cop = ca.vertcat(lam * (cop - d), lam * (-e_back - cop))
    # vertical contact force at the tilted nodes N0..N-1 (push acting in phase 1)
    t1 = ca.horzcat(*[lam * D + j * h1 for j in range(N1)])
    fx1 = ca.horzcat(gain * Fm * _profile(profile, t1, D), ca.DM.zeros(1, N2))
    normal = f.map(N1 + N2)(X[:, N0:N], U[:, N0:N], fx1, height * fx1)[1]
    half = H / 2
    v_mid = X[3, :-1] + X[4, :-1] * half + U[0, :] * half**2 / 2
    g = ca.vertcat(ca.vec(gaps), ca.vec(g_cop), ca.vec(normal), ca.vec(v_mid))
    J = -Fm / F_SCALE + REGULARISATION * ca.sum2(H * ca.sum1((U / JERK_SCALE) ** 2))
    solver = ca.nlpsol("push_limit", "ipopt", {"x": w, "p": p, "f": J, "g": g}, dict(_IPOPT_OPTIONS))
    return _PushProblem(solver, N0, N1, N2, nx)


def _intervals(duration: float, push_intervals: int | None) -> int:
    if push_intervals is not None:
        return push_intervals
    return int(min(max(10, math.ceil(duration / 0.01)), 60))


def _check(
    robot: Robot,
    axis: str,
    limits: ViabilityLimits,
    duration: float,
    height: float,
    profile: str,
    gain: float,
    base_velocity: float,
    model: str,
) -> None:
    if axis not in AXIS_NAMES:
        raise ConfigError(f"axis must be one of {list(AXIS_NAMES)}, got {axis!r}")
    if not isinstance(limits, ViabilityLimits):
        raise ConfigError(f"limits must be a ViabilityLimits, got {type(limits).__name__}")
    if model not in MODELS:
        raise ConfigError(
            f"model must be one of {list(MODELS)} for the push limit (relation (7) has no push), "
            f"got {model!r}"
        )
    if profile not in PROFILES:
        raise ConfigError(f"push profile must be one of {list(PROFILES)}, got {profile!r}")
    if not (math.isfinite(duration) and 0.005 <= duration <= 2.0):
        raise ConfigError(f"push duration must be in [0.005, 2] s, got {duration!r}")
    if not (math.isfinite(height) and 0.0 < height <= 3.0):
        raise ConfigError(f"push height must be in (0, 3] m, got {height!r}")
    if not (math.isfinite(gain) and 0.05 <= gain <= 1.0):
        raise ConfigError(
            "gain (the push direction's component along the tilt direction) must be in [0.05, 1], "
            f"got {gain!r}"
        )
    if not (math.isfinite(base_velocity) and abs(base_velocity) <= limits.base_velocity):
        raise ConfigError(
            f"base_velocity must be within ±{limits.base_velocity} m/s (limits.base_velocity), "
            f"got {base_velocity!r}"
        )


def _guess(
    robot: Robot,
    axis: str,
    limits: ViabilityLimits,
    prob: _PushProblem,
    x0: np.ndarray,
    duration: float,
    height: float,
    gain: float,
    profile: str,
    recovery_guess,
    force_scale: float = 1.0,
    rigid: RigidBodyParameters | None = None,
) -> tuple[np.ndarray, float]:
    """Initial guess: ``force_scale`` × the push of the rest-start limit's impulse (F D h ≈ I ψ̇_max,
    λ = 0) simulated with zero jerk through phase 1, then the rest-start optimum's recovery
    (``recovery_guess``: a :class:`~toolbox.viability.ViabilityResult` or None for a straight line down in
    1 s)."""
    N0, N1, N2 = prob.N0, prob.N1, prob.N2
    N = N0 + N1 + N2
    d = robot.axis(axis).d
    P = robot.params
    from toolbox.viability.limits import rigid_pendulum

    inertia = rigid_pendulum(robot, axis).inertia
    mean = {"constant": 1.0, "ramp": 0.5, "half_sine": 2.0 / math.pi}[profile]
    rate = recovery_guess.psi_dot_max if recovery_guess is not None and recovery_guess.ok else 1.0
    F0 = (inertia * 0.8 * rate + P.total_mass * P.g * d * duration) / (mean * duration * height * gain)
    F0 *= force_scale
    X = np.tile(x0, (N + 1, 1))
    Fk = push_rk4(P, d, "pushed", profile, 4, rigid)
    h1 = duration / N1
    for j in range(N1):
        X[N0 + j + 1] = np.asarray(
            Fk(X[N0 + j], [0.0, 0.0], h1, j * h1, F0, [height, gain], duration)
        ).ravel()
    X[N0 + 1 :, 0] = np.maximum(X[N0 + 1 :, 0], 0.0)
    xe = X[N0 + N1].copy()
    U = np.zeros((N, 2))
    if recovery_guess is not None and recovery_guess.ok and recovery_guess.trajectory:
        tr = recovery_guess.trajectory
        t = np.asarray(tr["t"], float)
        s_old, s_new = t / t[-1], np.linspace(0.0, 1.0, N2 + 1)
        rec = np.column_stack([np.interp(s_new, s_old, tr[name]) for name in STATE_NAMES])
        rec[:, 0] = np.maximum(rec[:, 0] + xe[0] * (1 - s_new), 0.0)
        rec[:, 2] += xe[2]
        X[N0 + N1 :] = rec
        X[N0 + N1, :] = xe
        sm_old = 0.5 * (s_old[1:] + s_old[:-1])
        sm_new = 0.5 * (s_new[1:] + s_new[:-1])
        U[N0 + N1 :] = np.column_stack([np.interp(sm_new, sm_old, tr[name]) for name in INPUT_NAMES])
        h2 = float(t[-1]) / N2
    else:
        T = 1.0
        X[N0 + N1 :, 0] = np.linspace(xe[0], 0.0, N2 + 1)
        X[N0 + N1 :, 1] = -xe[0] / T
        h2 = T / N2
    X[-1, 0] = 0.0
    w0 = np.r_[X.ravel(), (U / U_SCALE).ravel(), F0 / F_SCALE, 0.0, h2 / H_SCALE]
    return w0, F0


def _warm_guess(prob: _PushProblem, warm: PushLimitResult, x0: np.ndarray) -> np.ndarray | None:
    """Initial guess from another solved push limit of the same interval counts (``warm``), its base
    motion shifted to the initial velocity of ``x0`` (b̄̇ + Δv, b̄ + Δv t: the tilt dynamics do not
    depend on the base velocity, only its bound does); None if the counts differ or it failed."""
    tr = warm.trajectory
    N = prob.N0 + prob.N1 + prob.N2
    if not warm.ok or not tr or len(tr["t"]) != N + 1:
        return None
    t = np.asarray(tr["t"], float)
    X = np.column_stack([np.asarray(tr[name], float) for name in STATE_NAMES])
    U = np.column_stack([np.asarray(tr[name], float) for name in INPUT_NAMES])
    dv = float(x0[3]) - float(X[0, 3])
    X[:, 3] += dv
    X[:, 2] += dv * t
    X[0] = x0
    lam = warm.liftoff_time / warm.duration
    h2 = warm.touchdown_time / prob.N2
    return np.r_[X.ravel(), (U / U_SCALE).ravel(), warm.force_along / F_SCALE, lam, h2 / H_SCALE]


def replay(
    robot: Robot,
    axis: str,
    result: PushLimitResult,
    *,
    force: float | None = None,
    steps: int = CERTIFY_STEPS,
    rigid: RigidBodyParameters | None = None,
) -> np.ndarray:
    """States (N + 1, 8) at the nodes of ``result``'s phases, re-simulated from its initial state with its
    inputs, lift-off time and interval lengths (open loop, RK4 with ``steps`` sub-steps per interval),
    under the push ``force`` (N; default the optimum's F_lim). The phase sequence is the optimum's, so
    this certifies the discretisation, not the lift-off logic (the reduced-plant replay does that).
    The tilt model is the result's (``result.model``; 'rigid': ``rigid``, default
    :func:`~toolbox.model.rigid_tilt.rigid_body_parameters`)."""
    P, d = robot.params, robot.axis(axis).d
    rigid = rigid_parameters(robot, axis, result.model, rigid)
    tr = result.trajectory
    F = result.force_max if force is None else float(force)
    t = np.asarray(tr["t"], float)
    phase = np.asarray(tr["phase"], int)
    U = np.column_stack([tr[name] for name in INPUT_NAMES])
    X = np.empty((len(t), 8))
    X[0] = [tr[name][0] for name in STATE_NAMES]
    fns = {i: push_rk4(P, d, ph, result.profile, int(steps), rigid) for i, ph in enumerate(PHASES)}
    hg = [result.height, result.gain]
    for i in range(len(t) - 1):
        fn = fns[int(phase[i])]
        X[i + 1] = np.asarray(fn(X[i], U[i], t[i + 1] - t[i], t[i], F, hg, result.duration)).ravel()
    return X


def push_limit(
    robot: Robot,
    axis: str,
    limits: ViabilityLimits,
    duration: float,
    height: float,
    *,
    profile: str = "constant",
    gain: float = 1.0,
    base_velocity: float = 0.0,
    model: str = "exact",
    liftoff_intervals: int = 10,
    push_intervals: int | None = None,
    intervals: int = 120,
    recovery_time_max: float = 3.0,
    recovery_guess=None,
    force_scales: tuple[float, ...] = (1.0,),
    warm_start: PushLimitResult | None = None,
    rigid: RigidBodyParameters | None = None,
) -> PushLimitResult:
    """F_lim: the largest push (peak force, N) of this shape that some admissible control survives.

    Args:
        robot: the robot (masses, heights, axis distance d).
        axis: the tilt axis the push lifts the robot about ('front', 'left', 'right'; see
            :func:`liftoff_axis`).
        limits: actuation limits along the tilt direction and the touchdown bound.
        duration: push duration D, s, in [0.005, 2].
        height: height of the push's application point above the ground, m.
        profile: 'constant', 'ramp' or 'half_sine' (``force`` is the peak).
        gain: n·û, the push direction's component along the tilt direction, in [0.05, 1].
        base_velocity: initial base (and upper-body) velocity along the tilt direction, m/s.
        model: 'exact' (the two-mass rotation about the ground edge) or 'rigid' (the axle pivot and the
            bodies' inertias, :mod:`toolbox.model.rigid_tilt`); the linear relation (7) has no push term.
        liftoff_intervals, push_intervals, intervals: N0, N1 (default ``D / 0.01`` within [10, 60]), N2.
        recovery_time_max: upper bound of the recovery after the push end, s (``T_max / N2`` ≲ 0.025 s
            keeps RK4 accurate, see :mod:`toolbox.viability.ocp`).
        recovery_guess: a :class:`~toolbox.viability.ViabilityResult` whose recovery seeds the initial
            guess; default: the rest-start limit ψ̇_max(ψ = 0) at ``base_velocity`` (one more solve).
        force_scales: one IPOPT start per entry, its guess's push force that many times the impulse
            estimate of :func:`_guess` (each in [0.1, 10]); the result is the largest certified force
            of the starts (a local optimum of one start is a lower bound only), its ``starts`` lists
            every start's force and status, ``solve_time_s`` is their sum.
        warm_start: a solved push limit of the same push shape and interval counts (e.g. the same push
            from standing) whose solution, its base motion shifted to ``base_velocity``, is one more
            start (``force_scale`` None in ``starts``).
        rigid: with ``model='rigid'``, its parameters (default: the robot's link table's, see
            :func:`~toolbox.viability.ocp.rigid_parameters`); ignored otherwise.

    Returns:
        :class:`PushLimitResult`; a solver failure is ``status='failed'``, never an exception. Bad
        arguments raise :class:`~toolbox.exceptions.ConfigError` naming the argument.
    """
    duration, height, gain = float(duration), float(height), float(gain)
    base_velocity = float(base_velocity)
    _check(robot, axis, limits, duration, height, profile, gain, base_velocity, model)
    for name, n, lo in (("liftoff_intervals", liftoff_intervals, 2), ("intervals", intervals, 10)):
        if not (isinstance(n, int) and lo <= n <= 2000):
            raise ConfigError(f"{name} must be an integer in [{lo}, 2000], got {n!r}")
    N1 = _intervals(duration, push_intervals)
    if not (isinstance(N1, int) and 2 <= N1 <= 2000):
        raise ConfigError(f"push_intervals must be an integer in [2, 2000], got {push_intervals!r}")
    if not (math.isfinite(recovery_time_max) and 0.1 <= recovery_time_max <= 60.0):
        raise ConfigError(f"recovery_time_max must be in [0.1, 60] s, got {recovery_time_max!r}")
    scales = tuple(force_scales)
    if not all(isinstance(k, int | float) and 0.1 <= k <= 10.0 for k in scales):
        raise ConfigError(f"force_scales must be numbers in [0.1, 10], got {scales!r}")
    if not scales and warm_start is None:
        raise ConfigError("force_scales must not be empty without a warm_start (no start to solve)")
    force_scales = tuple(float(k) for k in scales)
    N0, N2 = liftoff_intervals, intervals
    N = N0 + N1 + N2
    d = robot.axis(axis).d
    e_back = back_extent(robot, axis)
    P = robot.params
    rigid = rigid_parameters(robot, axis, model, rigid)
    prob = _push_problem(P, d, e_back, profile, N0, N1, N2, rigid)
    nx = prob.nx
    x0 = np.array([0.0, 0.0, 0.0, base_velocity, 0.0, 0.0, 0.0, 0.0])

    inf = np.inf
    nw = nx + 2 * N + 3
    lbx, ubx = np.full(nw, -inf), np.full(nw, inf)
    Xl, Xu = lbx[:nx].reshape(N + 1, 8), ubx[:nx].reshape(N + 1, 8)
    Xl[0], Xu[0] = x0, x0
    actuation_bounds(lbx, ubx, limits, N)
    Xl[N0 + 1 : N, 0], Xu[N0 + 1 : N, 0] = 0.0, math.pi / 2
    Xl[N, 0] = Xu[N, 0] = 0.0
    Xl[N, 1], Xu[N, 1] = -limits.psi_dot_impact_limit, 0.0
    lbx[nx + 2 * N], ubx[nx + 2 * N] = 0.0, 1e5 / F_SCALE
    lbx[nx + 2 * N + 1], ubx[nx + 2 * N + 1] = 0.0, 1.0
    lbx[-1], ubx[-1] = 0.0, recovery_time_max / N2 / H_SCALE
    vmax = limits.base_velocity
    n_cop = 2 * (N0 + 1)
    lbg = np.r_[np.zeros(8 * N), np.full(n_cop, -inf), np.zeros(N1 + N2), np.full(N, -vmax)]
    ubg = np.r_[np.zeros(8 * N), np.zeros(n_cop), np.full(N1 + N2, inf), np.full(N, vmax)]

    if recovery_guess is None and (force_scales or warm_start is None or not warm_start.ok):
        recovery_guess = max_recoverable_rate(
            robot,
            axis,
            limits,
            0.0,
            base_velocity=base_velocity,
            intervals=N2,
            touchdown_time_bounds=(0.3, recovery_time_max),
            model=model,
            rigid=rigid,
        )
    common = (robot, axis, prob, x0, duration, height, gain, profile, lbx, ubx, lbg, ubg)

    def guess(k: float) -> np.ndarray:
        return _guess(
            robot, axis, limits, prob, x0, duration, height, 1.0, profile, recovery_guess, k, rigid
        )[0]

    guesses: list[tuple[float | None, np.ndarray]] = [(k, guess(k)) for k in force_scales]
    warm = None if warm_start is None else _warm_guess(prob, warm_start, x0)
    if warm is not None:
        guesses.append((None, warm))
    elif not guesses:  # the warm start is unusable: the default start instead
        guesses.append((1.0, guess(1.0)))
    results = [_solve_start(*common, w0, model=model, rigid=rigid) for _, w0 in guesses]
    good = [r for r in results if r.ok]
    best = max(good, key=lambda r: r.force_max) if good else results[0]
    starts = tuple(
        {"force_scale": k, "force": r.force_max, "status": r.status, "iterations": r.iterations}
        for (k, _), r in zip(guesses, results, strict=True)
    )
    return _replace(best, starts=starts, solve_time_s=sum(r.solve_time_s for r in results))


def _solve_start(
    robot: Robot,
    axis: str,
    prob: _PushProblem,
    x0: np.ndarray,
    duration: float,
    height: float,
    gain: float,
    profile: str,
    lbx: np.ndarray,
    ubx: np.ndarray,
    lbg: np.ndarray,
    ubg: np.ndarray,
    w0: np.ndarray,
    *,
    model: str = "exact",
    rigid: RigidBodyParameters | None = None,
) -> PushLimitResult:
    """One IPOPT solve of the push-limit NLP from the initial point ``w0`` (:func:`_guess` or
    :func:`_warm_guess`), and its certification (tilt ``model``, with ``rigid`` for 'rigid'). The NLP is
    posed for the force along the tilt direction (its parameter ``gain`` is 1): a push of gain g < 1 is
    the same problem, F_lim = F_along / g."""
    N0, N1, N2 = prob.N0, prob.N1, prob.N2
    N, nx = N0 + N1 + N2, prob.nx
    d = robot.axis(axis).d
    e_back = back_extent(robot, axis)
    P = robot.params
    w0 = np.clip(w0, lbx, ubx)
    p = [duration, height, 1.0]
    t0 = time.perf_counter()
    sol = prob.solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    solve_time = time.perf_counter() - t0
    stats = prob.solver.stats()
    ipopt_status = str(stats.get("return_status", "unknown"))
    status = {"Solve_Succeeded": "optimal", "Solved_To_Acceptable_Level": "acceptable"}.get(
        ipopt_status, "failed"
    )
    w = np.asarray(sol["x"], float).ravel()
    finite = bool(np.all(np.isfinite(w)))
    w = np.nan_to_num(w)
    Xs = w[:nx].reshape(N + 1, 8)
    Us = U_SCALE * w[nx : nx + 2 * N].reshape(N, 2)
    F_along = F_SCALE * float(w[nx + 2 * N])
    F = F_along / gain
    lam = float(w[nx + 2 * N + 1])
    h2 = H_SCALE * float(w[-1])
    h0, h1 = lam * duration / N0, (1 - lam) * duration / N1
    t = np.r_[np.arange(N0 + 1) * h0, lam * duration + np.arange(1, N1 + 1) * h1]
    t = np.r_[t, duration + np.arange(1, N2 + 1) * h2]
    phase = np.r_[np.zeros(N0), np.ones(N1), np.full(N2, 2)].astype(int)
    f = push_dynamics(P, d, rigid)
    fx = np.zeros(N + 1)
    in_push = np.arange(N + 1) <= N0 + N1
    prof = {
        "constant": lambda s: np.ones_like(s),
        "ramp": lambda s: s,
        "half_sine": lambda s: np.sin(np.pi * s),
    }
    fx[in_push] = F_along * prof[profile](np.clip(t[in_push] / duration, 0.0, 1.0))
    Uext = np.vstack([Us, Us[-1:]])
    dyn = f.map(N + 1)(Xs.T, Uext.T, fx[None, :], height * fx[None, :])
    normal = np.asarray(dyn[1]).ravel()
    cop = np.asarray(dyn[3]).ravel()
    traj: dict[str, np.ndarray] = {"t": t, "phase": phase.astype(float)}
    for i, name in enumerate(STATE_NAMES):
        traj[name] = Xs[:, i]
    for i, name in enumerate(INPUT_NAMES):
        traj[name] = Us[:, i]
    traj["normal_force"] = normal
    traj["cop_x"] = cop
    traj["push_force_along"] = fx
    ie = N0 + N1
    result = PushLimitResult(
        force_max=F,
        force_along=F_along,
        status=status,
        axis=axis,
        duration=duration,
        height=height,
        profile=profile,
        gain=gain,
        base_velocity=float(x0[3]),
        liftoff_time=lam * duration,
        push_end={name: float(Xs[ie, i]) for i, name in enumerate(STATE_NAMES)},
        touchdown_time=N2 * h2,
        touchdown_rate=float(Xs[N, 1]),
        certification_residual=0.0,
        cop_excess=0.0,
        trajectory=traj,
        solve_time_s=solve_time,
        iterations=int(stats.get("iter_count", 0)),
        ipopt_status=ipopt_status,
        model=model,
    )
    if finite:
        fine = replay(robot, axis, result, rigid=rigid)
        residual = float(np.max(np.abs(fine[:, 0] - Xs[:, 0])))
        fx_fine = fx[: N0 + 1]
        cop_fine = np.asarray(
            f.map(N0 + 1)(
                fine[: N0 + 1].T, np.zeros((2, N0 + 1)), fx_fine[None, :], height * fx_fine[None, :]
            )[3]
        ).ravel()
        excess = float(np.max(np.r_[cop_fine - d, -e_back - cop_fine])) if lam > 1e-6 else None
    else:
        residual, excess = math.inf, math.inf
    if not (math.isfinite(residual) and residual <= CERTIFY_TOLERANCE):
        status = "failed"
    return _replace(result, status=status, certification_residual=min(residual, 1e300), cop_excess=excess)


def _replace(result: PushLimitResult, **kw) -> PushLimitResult:
    from dataclasses import replace

    return replace(result, **kw)
