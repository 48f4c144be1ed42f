"""The rigid-body recovery ratio of a run: its tilt rate at the first free state over the rigid limit.

A closed-loop run's log (the control-rate arrays of :class:`toolbox.experiments.runner.RunResult`:
``t``, ``b``, ``c``, ``yaw``, ``psi``, ``psi_dot``, ``tilt_axis``; the plant's truth) is read at its
**free state**: the first control sample at which the push no longer drives the base. That is the
first sample k at or after the push end (the first sample with ``t ≥`` the push end; or the lift-off,
if later) at which the true tilt rate no longer rises, ``ψ̇[k] < ψ̇[k − 1]``. On the PyBullet body the
base's tilt rate keeps rising for up to ~0.2 s after a short push: the KneePitch joint that the push
bent straightens under its motor and turns the base (``Tibia``, whose tilt ψ is) faster than the rest
of the body, until the knee reaches its target and the base's rate drops within one sample (380 N
for 0.05 s from behind, `paper.yaml`: ψ̇ 0.88 rad/s at the push end, 1.94 at the peak 0.19 s later,
0.74 one sample after it). The peak is not a state of the rigid body (the base turns relative to the
upper body there); the first sample with a falling rate is: the knee is back at its target, the push
is over, and only gravity and the controller's motion act, which is the situation the viability
problem starts from. The state there — ψ, ψ̇, the base bar velocity and acceleration and the upper-body offset
``c̄ − b̄`` with its rate, all along the tilt direction of the tilt axis (world frame, the axis normal
rotated by the yaw) — is the initial state of :func:`~toolbox.viability.ocp.max_recoverable_rate` with
``model='rigid'``; the **rigid-body recovery ratio** is ``ψ̇ / ψ̇_max`` at that state (1: the
controller recovered from the largest tilt rate any admissible control recovers on the rigid body).

The base velocity and acceleration and the offset are clipped into the limits (the finite-difference
truth may exceed them by a little); the clipping is reported.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from toolbox.exceptions import ConfigError
from toolbox.model.config import AXIS_NAMES
from toolbox.model.rigid_tilt import RigidBodyParameters
from toolbox.model.robot import Robot
from toolbox.viability.limits import ViabilityLimits
from toolbox.viability.ocp import ViabilityResult, max_recoverable_rate


@dataclass(frozen=True)
class FreeState:
    """The state of a run at its free state (module docstring), along the tilt direction (SI).

    Attributes:
        index: control sample of the log; t: its time, s; push_end: the push's end time, s.
        axis: the tilt axis.
        psi, psi_dot: tilt (rad) and rate (rad/s).
        base_velocity, base_acceleration: base bar velocity (m/s) and acceleration (m/s²).
        offset, offset_velocity: ``c̄ − b̄`` (m) and its rate (m/s).
        clipped: names of the quantities clipped into the limits.
    """

    index: int
    t: float
    push_end: float
    axis: str
    psi: float
    psi_dot: float
    base_velocity: float
    base_acceleration: float
    offset: float
    offset_velocity: float
    clipped: tuple[str, ...] = ()


def free_state_index(log: Mapping[str, np.ndarray], push_end: float) -> int:
    """Index of the free state of ``log`` for a push ending at ``push_end`` s (module docstring).

    A robot still on three wheels at the push end is followed for up to 0.3 s to its lift-off.
    Raises ConfigError if the robot is not tilting at that sample or the log ends before it.
    """
    t = np.asarray(log["t"], float)
    psi_dot = np.asarray(log["psi_dot"], float)
    axis = np.asarray(log["tilt_axis"], int)
    start = int(np.searchsorted(t, push_end - 1e-9))
    if start >= len(t):
        raise ConfigError(f"push_end {push_end} s is after the log's end ({t[-1]:.3f} s)")
    k = start
    while k + 1 < len(t) and axis[k] < 0 and t[k] < push_end + 0.3:  # lift-off after the push end
        k += 1
    k = max(k, 1)
    if axis[k] >= 0 and axis[k - 1] != axis[k]:  # the lift-off sample: no tilt rate before it
        k += 1
    while k < len(t) and axis[k] == axis[k - 1] >= 0 and psi_dot[k] >= psi_dot[k - 1]:
        k += 1
    if k >= len(t) or axis[k] < 0 or axis[k] != axis[k - 1]:
        where = f"t = {t[min(k, len(t) - 1)]:.3f} s"
        raise ConfigError(f"no free state: the robot stops tilting (or the log ends) at {where}")
    return k


def free_state(
    log: Mapping[str, np.ndarray], robot: Robot, push_end: float, limits: ViabilityLimits | None = None
) -> FreeState:
    """The :class:`FreeState` of ``log`` (see :func:`free_state_index`); with ``limits``, base
    velocity, acceleration and the offset are clipped into them."""
    k = free_state_index(log, push_end)
    axis = AXIS_NAMES[int(log["tilt_axis"][k])]
    yaw = float(log["yaw"][k])
    nb = np.asarray(robot.axis(axis).normal, float)
    c, s = math.cos(yaw), math.sin(yaw)
    n = np.array([c * nb[0] - s * nb[1], s * nb[0] + c * nb[1]])
    b, cc = np.asarray(log["b"][k], float), np.asarray(log["c"][k], float)  # (2, 3): rows x, y
    values = {
        "base_velocity": float(n @ b[:, 1]),
        "base_acceleration": float(n @ b[:, 2]),
        "offset": float(n @ (cc[:, 0] - b[:, 0])),
        "offset_velocity": float(n @ (cc[:, 1] - b[:, 1])),
    }
    clipped: list[str] = []
    if limits is not None:
        bounds = {
            "base_velocity": (-limits.base_velocity, limits.base_velocity),
            "base_acceleration": (-limits.base_acceleration, limits.base_acceleration),
            "offset": limits.reach,
        }
        for name, (lo, hi) in bounds.items():
            v = min(max(values[name], lo), hi)
            if v != values[name]:
                clipped.append(name)
                values[name] = v
    return FreeState(
        index=k,
        t=float(log["t"][k]),
        push_end=float(push_end),
        axis=axis,
        psi=float(log["psi"][k]),
        psi_dot=float(log["psi_dot"][k]),
        clipped=tuple(clipped),
        **values,
    )


@dataclass(frozen=True)
class RigidRatio:
    """The rigid-body recovery ratio of one run.

    Attributes:
        state: the free state.
        limit: the rigid model's :class:`~toolbox.viability.ocp.ViabilityResult` from it.
        ratio: ``state.psi_dot / limit.psi_dot_max`` (NaN when the limit failed).
    """

    state: FreeState
    limit: ViabilityResult
    ratio: float


def rigid_recovery_ratio(
    log: Mapping[str, np.ndarray],
    robot: Robot,
    push_end: float,
    limits_for_axis,
    *,
    rigid: RigidBodyParameters | None = None,
    intervals: int = 100,
    touchdown_time_bounds: tuple[float, float] = (0.3, 2.0),
) -> RigidRatio:
    """ψ̇ at the free state of ``log`` over the rigid model's ψ̇_max at that state.

    Args:
        log: a run's control-rate log (truth).
        robot: the robot.
        push_end: end of the push, s.
        limits_for_axis: callable ``axis -> ViabilityLimits`` (e.g. ``ViabilityLimits.from_configs``
            with the robot and controller configs).
        rigid: the rigid-body parameters (default: the robot's link table, per axis).
        intervals, touchdown_time_bounds: of the optimal control problem (defaults: N = 100, T ≤ 2 s;
            a longer bound changes the limit by < 1e-3 rad/s at rest, see the README). A failed solve
            is tried once more with N = 150, T ≤ 3 s.
    """
    k = free_state_index(log, push_end)
    axis = AXIS_NAMES[int(log["tilt_axis"][k])]
    limits = limits_for_axis(axis)
    st = free_state(log, robot, push_end, limits)
    kw = dict(
        base_velocity=st.base_velocity,
        base_acceleration=st.base_acceleration,
        upper_body_offset=st.offset,
        upper_body_velocity=st.offset_velocity,
        model="rigid",
        rigid=rigid,
    )
    res = max_recoverable_rate(
        robot, st.axis, limits, st.psi, intervals=intervals, touchdown_time_bounds=touchdown_time_bounds, **kw
    )
    if not res.ok:  # once more, finer and longer (another initial guess)
        res = max_recoverable_rate(
            robot, st.axis, limits, st.psi, intervals=150, touchdown_time_bounds=(0.3, 3.0), **kw
        )
    ratio = st.psi_dot / res.psi_dot_max if res.ok and res.psi_dot_max > 0.0 else math.nan
    return RigidRatio(st, res, ratio)
