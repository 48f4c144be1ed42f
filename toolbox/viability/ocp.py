"""The largest recoverable tilt rate: free-final-time optimal control on the tilt model, by IPOPT.

Problem (along the tilt direction x of one axis, SI units). State ``x = (ψ, ψ̇, b̄, b̄̇, b̄̈, k, k̇, k̈)``
with ``k = c̄ − b̄`` the upper body's bar offset; input ``u = (b̄⃛, k⃛)``, piecewise constant over N
intervals of a common free length h (so the touchdown time is ``T = N h``). Dynamics: ψ̈ from
:func:`toolbox.model.equations.tilt_dynamics_along_direction` (``model='exact'``: exact rotation (3),
both point masses, heights changing with ψ) or from the linear relation (7)
(:func:`~toolbox.model.equations.tilt_relation_residual`, ``model='linear'``) or from the rigid-body
tilt of :func:`toolbox.model.rigid_tilt.rigid_tilt_dynamics_along_direction` (``model='rigid'``: the
exact rotation about the wheel axle line at the wheel radius, plus both bodies' rotational inertia about
their CoMs from the link table; the PyBullet plant's body); the rest is a chain of integrators.
Direct multiple shooting with RK4 (2 sub-steps per interval).

* fixed ψ(0) and base / upper-body state at t = 0 (the base acceleration is free at t = 0 when the base
  jerk is unbounded: it can jump); ψ̇(0) free and **maximised**;
* path, at the nodes: ``0 ≤ ψ ≤ π/2``, ``|b̄̇| ≤ v`` (also at mid-interval), ``|b̄̈| ≤ a``,
  ``|b̄⃛| ≤ j``, ``|k⃛| ≤ j_k`` (if bounded), ``reach_min ≤ k ≤ reach_max``, vertical contact force ≥ 0;
* touchdown: ``ψ(T) = 0``, ``ψ̇(T) ≥ −ψ̇_lim``;
* ``T = N h`` within ``touchdown_time_bounds`` (default [0.3, 3] s; keep ``T_max / N`` ≲ 0.02 s so that
  RK4 with 2 sub-steps stays accurate — the certification marks coarser optima 'failed');
* objective ``−ψ̇(0) + 1e-7 Σ h ((b̄⃛/50)² + (k⃛/50)²)`` (the tiny term keeps the Hessian regular).

Each optimum is *certified*: its inputs are re-simulated from its initial state by RK4 with 40 sub-steps
per interval of the same equations, and the largest |ψ| difference at the nodes is reported.
What happens after touchdown (stopping the base on three wheels) is not part of the problem.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from toolbox.exceptions import ConfigError
from toolbox.model.config import AXIS_NAMES
from toolbox.model.equations import (
    TwoMassParameters,
    tilt_dynamics_along_direction,
    tilt_relation_residual,
)
from toolbox.model.rigid_tilt import (
    RigidBodyParameters,
    rigid_body_parameters,
    rigid_tilt_dynamics_along_direction,
)
from toolbox.model.robot import Robot
from toolbox.viability.limits import ViabilityLimits, passive_limit, rigid_pendulum

MODELS: tuple[str, ...] = ("exact", "linear", "rigid")
"""Tilt models of the problem: 'exact' (rotation (3)), 'linear' (relation (7)) or 'rigid' (rotation (3)
about the wheel axle line with the bodies' rotational inertia, :mod:`toolbox.model.rigid_tilt`)."""

STATE_NAMES: tuple[str, ...] = (
    "psi",
    "psi_dot",
    "b_pos",
    "b_vel",
    "b_acc",
    "offset",
    "offset_vel",
    "offset_acc",
)
INPUT_NAMES: tuple[str, ...] = ("jerk_b", "jerk_offset")

RK4_STEPS = 2
"""RK4 sub-steps per interval in the optimal control problem."""
CERTIFY_STEPS = 40
"""RK4 sub-steps per interval of the certifying re-simulation."""
CERTIFY_TOLERANCE = 1e-2
"""rad: a certification residual above this marks the result 'failed' (the discretisation is off)."""
JERK_SCALE = 50.0
"""m/s³: scale of the jerks in the regularisation."""
REGULARISATION = 1e-7


@dataclass(frozen=True)
class ViabilityResult:
    """The largest recoverable initial tilt rate from one state, with its optimal recovery.

    Attributes:
        psi: initial tilt ψ(0), rad.
        psi_dot_max: largest ψ̇(0) from which the robot can touch down within the limits, rad/s
            (never NaN; meaningful when ``status`` is not 'failed').
        status: 'optimal' (IPOPT converged), 'acceptable' (IPOPT's acceptable level) or 'failed'
            (no convergence, or a certification residual above :data:`CERTIFY_TOLERANCE`).
        touchdown_time: T, s.
        touchdown_rate: ψ̇(T), rad/s (≤ 0).
        certification_residual: max |ψ_fine − ψ_ocp| over the nodes, rad (fine RK4 re-simulation).
        trajectory: arrays at the N + 1 nodes (``t`` s and :data:`STATE_NAMES`, plus
            ``normal_force`` N) and over the N intervals (``jerk_b``, ``jerk_offset`` m/s³).
        solve_time_s: wall time of the solve (build excluded), s.
        iterations: IPOPT iterations.
        ipopt_status: IPOPT's return status.
    """

    psi: float
    psi_dot_max: float
    status: str
    touchdown_time: float
    touchdown_rate: float
    certification_residual: float
    trajectory: dict[str, np.ndarray] = field(repr=False)
    solve_time_s: float
    iterations: int = 0
    ipopt_status: str = ""

    @property
    def ok(self) -> bool:
        """True unless the status is 'failed'."""
        return self.status != "failed"

    def to_dict(self, trajectory: bool = True) -> dict:
        """JSON-ready dict (the trajectory as lists, optional)."""
        d = {
            "psi": self.psi,
            "psi_dot_max": self.psi_dot_max,
            "status": self.status,
            "touchdown_time": self.touchdown_time,
            "touchdown_rate": self.touchdown_rate,
            "certification_residual": self.certification_residual,
            "solve_time_s": self.solve_time_s,
            "iterations": self.iterations,
            "ipopt_status": self.ipopt_status,
        }
        if trajectory:
            d["trajectory"] = {k: np.asarray(v, float).tolist() for k, v in self.trajectory.items()}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ViabilityResult:
        """Inverse of :meth:`to_dict`."""
        traj = {k: np.asarray(v, float) for k, v in d.get("trajectory", {}).items()}
        return cls(
            psi=float(d["psi"]),
            psi_dot_max=float(d["psi_dot_max"]),
            status=str(d["status"]),
            touchdown_time=float(d["touchdown_time"]),
            touchdown_rate=float(d["touchdown_rate"]),
            certification_residual=float(d["certification_residual"]),
            trajectory=traj,
            solve_time_s=float(d["solve_time_s"]),
            iterations=int(d.get("iterations", 0)),
            ipopt_status=str(d.get("ipopt_status", "")),
        )


# --------------------------------------------------------------------------------------------------
# Dynamics and integrators (CasADi Functions, cached per parameters)
# --------------------------------------------------------------------------------------------------


def _psi_dd_linear(P: TwoMassParameters, d: float, b, bdd, k, kdd, psi):
    """ψ̈ solved from the linear relation (7) (affine in ψ̈), with ``c̄ = b̄ + k``."""
    s = ca.SX.sym("psi_dd")
    r = tilt_relation_residual(P, d, b, b + k, bdd, bdd + kdd, psi, s)
    return ca.substitute(-r / ca.jacobian(r, s), s, 0.0)


@lru_cache(maxsize=16)
def dynamics(
    P: TwoMassParameters, d: float, model: str, rigid: RigidBodyParameters | None = None
) -> ca.Function:
    """``f(x, u) -> (ẋ, normal_force)`` of the problem's state (see the module docstring); ``rigid``
    (required with ``model='rigid'``, else ignored) holds the pivot height and the inertias."""
    x, u = ca.SX.sym("x", 8), ca.SX.sym("u", 2)
    psi, psi_dot, b, bd, bdd, k, kd, kdd = (x[i] for i in range(8))
    if model == "rigid":
        if rigid is None:
            raise ConfigError("model 'rigid' needs its RigidBodyParameters (rigid=...)")
        exact_dd, normal = rigid_tilt_dynamics_along_direction(
            P, d, rigid, b, bd, bdd, k, kd, kdd, psi, psi_dot
        )
    else:
        exact_dd, normal = tilt_dynamics_along_direction(P, d, b, bd, bdd, k, kd, kdd, psi, psi_dot)
    psi_dd = _psi_dd_linear(P, d, b, bdd, k, kdd, psi) if model == "linear" else exact_dd
    xdot = ca.vertcat(psi_dot, psi_dd, bd, bdd, u[0], kd, kdd, u[1])
    return ca.Function("viability_dynamics", [x, u], [xdot, normal])


@lru_cache(maxsize=32)
def rk4(
    P: TwoMassParameters, d: float, model: str, steps: int, rigid: RigidBodyParameters | None = None
) -> ca.Function:
    """``F(x, u, h) -> x(h)``: ``steps`` RK4 sub-steps of :func:`dynamics` over one interval h."""
    f = dynamics(P, d, model, rigid)
    x, u, h = ca.SX.sym("x", 8), ca.SX.sym("u", 2), ca.SX.sym("h")
    dt = h / steps
    xk = x
    for _ in range(steps):
        k1 = f(xk, u)[0]
        k2 = f(xk + dt / 2 * k1, u)[0]
        k3 = f(xk + dt / 2 * k2, u)[0]
        k4 = f(xk + dt * k3, u)[0]
        xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(f"rk4_{steps}", [x, u, h], [xk])


def rigid_parameters(
    robot: Robot, axis: str, model: str, rigid: RigidBodyParameters | None = None
) -> RigidBodyParameters | None:
    """The rigid-body parameters a problem of ``model`` about ``axis`` uses: for 'rigid', ``rigid`` or,
    if None, :func:`rigid_body_parameters` (the link table's); for the other models None."""
    if model != "rigid":
        return None
    return rigid_body_parameters(robot, axis) if rigid is None else rigid


def simulate(
    robot: Robot,
    axis: str,
    x0: np.ndarray,
    jerks: np.ndarray,
    h: float,
    *,
    model: str = "exact",
    steps: int = CERTIFY_STEPS,
    rigid: RigidBodyParameters | None = None,
) -> np.ndarray:
    """States (N + 1, 8) at the nodes from ``x0`` (8,) under piecewise-constant ``jerks`` (N, 2), each
    held for ``h`` s, integrated by RK4 with ``steps`` sub-steps per interval (open loop). With
    ``model='rigid'`` and no ``rigid``, the parameters of :func:`rigid_body_parameters`."""
    rigid = rigid_parameters(robot, axis, model, rigid)
    F = rk4(robot.params, robot.axis(axis).d, model, int(steps), rigid)
    jerks = np.asarray(jerks, float).reshape(-1, 2)
    N = jerks.shape[0]
    out = np.empty((N + 1, 8))
    out[0] = np.asarray(x0, float)
    Fm = F.mapaccum(N)
    X = np.asarray(Fm(out[0], jerks.T, h)).T
    out[1:] = X
    return out


# --------------------------------------------------------------------------------------------------
# The problem
# --------------------------------------------------------------------------------------------------


def _check_args(
    robot: Robot,
    axis: str,
    limits: ViabilityLimits,
    psi: float,
    model: str,
    intervals: int,
    base_velocity: float,
    base_acceleration: float,
    offset: float,
    offset_vel: float,
) -> None:
    if axis not in AXIS_NAMES:
        raise ConfigError(f"axis must be one of {list(AXIS_NAMES)}, got {axis!r}")
    if model not in MODELS:
        raise ConfigError(f"model must be one of {list(MODELS)}, got {model!r}")
    if not isinstance(limits, ViabilityLimits):
        raise ConfigError(f"limits must be a ViabilityLimits, got {type(limits).__name__}")
    if not (isinstance(intervals, int) and 10 <= intervals <= 2000):
        raise ConfigError(f"intervals must be an integer in [10, 2000], got {intervals!r}")
    if not (math.isfinite(psi) and 0.0 <= psi < math.pi / 2):
        raise ConfigError(f"psi must be in [0, pi/2) rad, got {psi!r}")
    for name, v in (
        ("base_velocity", base_velocity),
        ("base_acceleration", base_acceleration),
        ("upper_body_offset", offset),
        ("upper_body_velocity", offset_vel),
    ):
        if not math.isfinite(v):
            raise ConfigError(f"{name} must be finite, got {v!r}")
    if abs(base_velocity) > limits.base_velocity:
        raise ConfigError(
            f"base_velocity must be within ±{limits.base_velocity} m/s (limits.base_velocity), "
            f"got {base_velocity}"
        )
    if abs(base_acceleration) > limits.base_acceleration:
        raise ConfigError(
            f"base_acceleration must be within ±{limits.base_acceleration} m/s² (limits.base_acceleration), "
            f"got {base_acceleration}"
        )
    lo, hi = limits.reach
    if not lo <= offset <= hi:
        raise ConfigError(f"upper_body_offset must be in [{lo}, {hi}] m (limits.reach), got {offset}")


def _initial_guess(
    robot: Robot,
    axis: str,
    x0: np.ndarray,
    N: int,
    model: str,
    h_bounds: tuple[float, float],
    rigid: RigidBodyParameters | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """A passive (zero-jerk, base acceleration and upper-body motion zeroed) simulation until touchdown,
    started at 80 % of the passive limit (or at ψ̇ = 0 beyond the top); states (N+1, 8), jerks, h."""
    psi0 = float(x0[0])
    pend = rigid_pendulum(robot, axis)
    start = x0.copy()
    start[4] = start[6] = start[7] = 0.0
    start[1] = 0.8 * passive_limit(robot, axis, psi0) if psi0 < pend.top_angle else 0.0
    dt = 0.005
    F = rk4(robot.params, robot.axis(axis).d, model, 1, rigid)
    xs = [start]
    t_td = None
    for i in range(int(6.0 / dt)):
        xn = np.asarray(F(xs[-1], [0.0, 0.0], dt)).ravel()
        xs.append(xn)
        if xn[0] <= 0.0:
            t_td = (i + 1) * dt
            break
    if t_td is None:  # does not come back passively: a straight line down in 1 s
        T = float(np.clip(1.0, N * h_bounds[0], N * h_bounds[1]))
        X = np.tile(start, (N + 1, 1))
        X[:, 0] = np.linspace(psi0, 0.0, N + 1)
        X[:, 1] = -psi0 / T
        return X, np.zeros((N, 2)), T / N
    T = float(np.clip(t_td, N * h_bounds[0], N * h_bounds[1]))
    ts = np.arange(len(xs)) * dt
    arr = np.array(xs)
    tn = np.linspace(0.0, min(T, ts[-1]), N + 1)
    X = np.column_stack([np.interp(tn, ts, arr[:, i]) for i in range(8)])
    X[:, 0] = np.maximum(X[:, 0], 0.0)
    X[-1, 0] = 0.0
    return X, np.zeros((N, 2)), T / N


def _guess_from(result: ViabilityResult, N: int) -> tuple[np.ndarray, np.ndarray, float]:
    tr = result.trajectory
    t = np.asarray(tr["t"], float)
    s_old = t / t[-1]
    s_new = np.linspace(0.0, 1.0, N + 1)
    X = np.column_stack([np.interp(s_new, s_old, tr[name]) for name in STATE_NAMES])
    sm_old = 0.5 * (s_old[1:] + s_old[:-1])
    sm_new = 0.5 * (s_new[1:] + s_new[:-1])
    U = np.column_stack([np.interp(sm_new, sm_old, tr[name]) for name in INPUT_NAMES])
    return X, U, float(t[-1]) / N


_IPOPT_OPTIONS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-9,
    "ipopt.acceptable_tol": 1e-6,
    "ipopt.acceptable_iter": 10,
    "ipopt.max_iter": 3000,
    "print_time": False,
}

U_SCALE = 100.0
"""m/s³ per unit of the jerk decision variables."""
H_SCALE = 0.01
"""s per unit of the interval-length decision variable."""


@dataclass(frozen=True)
class _Problem:
    solver: ca.Function
    N: int
    nx: int  # number of state variables 8 (N + 1)


@lru_cache(maxsize=8)
def _problem(
    P: TwoMassParameters, d: float, model: str, N: int, rigid: RigidBodyParameters | None = None
) -> _Problem:
    """The NLP for N intervals, built once per (parameters, axis distance, model, N).

    Variables ``w = (X, U / U_SCALE, h / H_SCALE)`` (X node-major); the limits, the initial state and
    the touchdown bound are variable bounds set per solve, so one build serves every solve.
    Constraints ``g = (shooting gaps (8N), vertical contact force at nodes 0..N-1 (N), base velocity at
    mid-interval (N))``.
    """
    F = rk4(P, d, model, RK4_STEPS, rigid)
    f = dynamics(P, d, model, rigid)
    nx = 8 * (N + 1)
    w = ca.SX.sym("w", nx + 2 * N + 1)
    X = ca.reshape(w[:nx], 8, N + 1)
    U = U_SCALE * ca.reshape(w[nx : nx + 2 * N], 2, N)
    h = H_SCALE * w[-1]
    gaps = X[:, 1:] - F.map(N)(X[:, :-1], U, ca.repmat(h, 1, N))
    normal = f.map(N)(X[:, :-1], U)[1]  # vertical contact force at the nodes 0..N-1, N
    # base velocity at mid-interval (exact under constant jerk): between the nodes the velocity is
    # quadratic and an acceleration alternating ±a at the velocity limit would exceed it there
    half = h / 2
    v_mid = X[3, :-1] + X[4, :-1] * half + U[0, :] * half**2 / 2
    g = ca.vertcat(ca.vec(gaps), ca.vec(normal), ca.vec(v_mid))
    J = -X[1, 0] + REGULARISATION * h * ca.sumsqr(U / JERK_SCALE)
    solver = ca.nlpsol("viability", "ipopt", {"x": w, "f": J, "g": g}, dict(_IPOPT_OPTIONS))
    return _Problem(solver, N, nx)


def actuation_bounds(lbx: np.ndarray, ubx: np.ndarray, limits: ViabilityLimits, N: int) -> None:
    """Set, in place, the bounds the limits put on the decision vector ``[X (N+1 × 8); U (N × 2); …]``:
    base velocity, acceleration and the reach box from the second sample on, the base and upper-body
    jerks (scaled by ``U_SCALE``) where bounded. With an unbounded base jerk the base acceleration can
    jump at t = 0: it is free there (within its bound), otherwise the first interval would be spent
    ramping it and the limit would converge as O(h)."""
    nx = 8 * (N + 1)
    Xl, Xu = lbx[:nx].reshape(N + 1, 8), ubx[:nx].reshape(N + 1, 8)  # views
    if limits.base_jerk is None:
        Xl[0, 4], Xu[0, 4] = -limits.base_acceleration, limits.base_acceleration
    Xl[1:, 3], Xu[1:, 3] = -limits.base_velocity, limits.base_velocity
    Xl[1:, 4], Xu[1:, 4] = -limits.base_acceleration, limits.base_acceleration
    Xl[1:, 5], Xu[1:, 5] = limits.reach
    if limits.base_jerk is not None:
        jb = limits.base_jerk / U_SCALE
        lbx[nx : nx + 2 * N : 2], ubx[nx : nx + 2 * N : 2] = -jb, jb
    if limits.upper_body_jerk is not None:
        jk = limits.upper_body_jerk / U_SCALE
        lbx[nx + 1 : nx + 2 * N : 2], ubx[nx + 1 : nx + 2 * N : 2] = -jk, jk


def max_recoverable_rate(
    robot: Robot,
    axis: str,
    limits: ViabilityLimits,
    psi: float,
    *,
    base_velocity: float = 0.0,
    base_acceleration: float = 0.0,
    upper_body_offset: float = 0.0,
    upper_body_velocity: float = 0.0,
    model: str = "exact",
    intervals: int = 150,
    warm_start: ViabilityResult | None = None,
    touchdown_time_bounds: tuple[float, float] = (0.3, 3.0),
    rigid: RigidBodyParameters | None = None,
) -> ViabilityResult:
    """Largest ψ̇(0) from which the robot can touch down about ``axis`` within ``limits``.

    Args:
        robot: the robot (masses, heights, axis distance d).
        axis: 'front', 'left' or 'right'.
        limits: actuation limits along the tilt direction and the touchdown bound.
        psi: initial tilt ψ(0), rad, in [0, π/2).
        base_velocity, base_acceleration: initial b̄̇ (m/s) and b̄̈ (m/s²) along the tilt direction.
        upper_body_offset, upper_body_velocity: initial ``c̄ − b̄`` (m) and its rate (m/s) along the tilt
            direction; its acceleration starts at 0.
        model: 'exact' (rotation (3)), 'linear' (relation (7)) or 'rigid' (the rigid body,
            :mod:`toolbox.model.rigid_tilt`).
        intervals: N, shooting intervals.
        warm_start: a previous result (e.g. the neighbouring grid point) used as initial guess.
        touchdown_time_bounds: ``(min, max)`` of the free touchdown time T = N h, s. A result with T at the
            upper bound is a lower bound of the limit (a longer recovery was not allowed).
        rigid: with ``model='rigid'``, the pivot height and inertias; default
            :func:`~toolbox.model.rigid_tilt.rigid_body_parameters` of ``robot`` about ``axis`` (the
            shipped link table in StandInit). Refused with the other models.

    Returns:
        :class:`ViabilityResult`; a solver failure is ``status='failed'``, never an exception.
        Bad arguments raise :class:`~toolbox.exceptions.ConfigError`.
    """
    psi = float(psi)
    _check_args(
        robot,
        axis,
        limits,
        psi,
        model,
        intervals,
        base_velocity,
        base_acceleration,
        upper_body_offset,
        upper_body_velocity,
    )
    t_lo, t_hi = (float(v) for v in touchdown_time_bounds)
    if not (0.0 < t_lo <= t_hi <= 60.0):
        raise ConfigError(
            f"touchdown_time_bounds must satisfy 0 < min <= max <= 60 s, got {touchdown_time_bounds}"
        )
    if model != "rigid" and rigid is not None:
        raise ConfigError(f"rigid applies to model 'rigid' only, got model {model!r}")
    rigid = rigid_parameters(robot, axis, model, rigid)
    if rigid is not None and not isinstance(rigid, RigidBodyParameters):
        raise ConfigError(f"rigid must be a RigidBodyParameters, got {type(rigid).__name__}")
    N = intervals
    min_interval, max_interval = t_lo / N, t_hi / N
    d = robot.axis(axis).d
    P = robot.params
    x0 = np.array(
        [psi, 0.0, 0.0, base_velocity, base_acceleration, upper_body_offset, upper_body_velocity, 0.0]
    )
    prob = _problem(P, d, model, N, rigid)
    f = dynamics(P, d, model, rigid)
    nx = prob.nx
    inf = np.inf
    lbx = np.full(nx + 2 * N + 1, -inf)
    ubx = np.full(nx + 2 * N + 1, inf)
    Xl, Xu = lbx[:nx].reshape(N + 1, 8), ubx[:nx].reshape(N + 1, 8)  # views
    Xl[0], Xu[0] = x0, x0
    Xl[0, 1], Xu[0, 1] = -inf, inf  # ψ̇(0): free, maximised
    actuation_bounds(lbx, ubx, limits, N)
    Xl[1:N, 0], Xu[1:N, 0] = 0.0, math.pi / 2
    Xl[N, 0] = Xu[N, 0] = 0.0
    Xl[N, 1] = -limits.psi_dot_impact_limit
    lbx[-1], ubx[-1] = min_interval / H_SCALE, max_interval / H_SCALE
    vmax = limits.base_velocity
    lbg = np.r_[np.zeros(9 * N), np.full(N, -vmax)]
    ubg = np.r_[np.zeros(8 * N), np.full(N, inf), np.full(N, vmax)]

    h_bounds = (min_interval, max_interval)
    if warm_start is not None and warm_start.trajectory:
        Xg, Ug, hg = _guess_from(warm_start, N)
        Xg[0] = x0
        Xg[0, 1] = warm_start.psi_dot_max
    else:
        Xg, Ug, hg = _initial_guess(robot, axis, x0, N, model, h_bounds, rigid)
    w0 = np.r_[Xg.ravel(), (Ug / U_SCALE).ravel(), np.clip(hg, min_interval, max_interval) / H_SCALE]
    w0 = np.clip(w0, lbx, ubx)

    t0 = time.perf_counter()
    sol = prob.solver(x0=w0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    solve_time = time.perf_counter() - t0
    stats = prob.solver.stats()
    ipopt_status = str(stats.get("return_status", "unknown"))
    iterations = int(stats.get("iter_count", 0))
    wopt = np.asarray(sol["x"], float).ravel()
    Xs = wopt[:nx].reshape(N + 1, 8)
    Us = U_SCALE * wopt[nx : nx + 2 * N].reshape(N, 2)
    hs = H_SCALE * float(wopt[-1])
    if ipopt_status == "Solve_Succeeded":
        status = "optimal"
    elif ipopt_status == "Solved_To_Acceptable_Level":
        status = "acceptable"
    else:
        status = "failed"
    finite = bool(np.all(np.isfinite(Xs)) and np.all(np.isfinite(Us)) and math.isfinite(hs))
    if finite:
        fine = simulate(robot, axis, Xs[0], Us, hs, model=model, steps=CERTIFY_STEPS, rigid=rigid)
        residual = float(np.max(np.abs(fine[:, 0] - Xs[:, 0])))
        nf = np.asarray(f.map(N + 1)(Xs.T, np.vstack([Us, Us[-1:]]).T)[1]).ravel()
    else:
        residual, nf = math.inf, np.full(N + 1, math.nan)
        Xs = np.nan_to_num(Xs)
        Us = np.nan_to_num(Us)
        hs = hs if math.isfinite(hs) else 0.0
    if not math.isfinite(residual) or residual > CERTIFY_TOLERANCE:
        status = "failed"
    traj = {"t": np.arange(N + 1) * hs}
    for i, name in enumerate(STATE_NAMES):
        traj[name] = Xs[:, i]
    for i, name in enumerate(INPUT_NAMES):
        traj[name] = Us[:, i]
    traj["normal_force"] = nf
    return ViabilityResult(
        psi=psi,
        psi_dot_max=float(Xs[0, 1]),
        status=status,
        touchdown_time=N * hs,
        touchdown_rate=float(Xs[N, 1]),
        certification_residual=residual if math.isfinite(residual) else 1e300,
        trajectory=traj,
        solve_time_s=solve_time,
        iterations=iterations,
        ipopt_status=ipopt_status,
    )
