"""The push measured open loop: the same push on the plant with the controller off.

The closed-loop ψ̇_d of the paper's Fig. 8 depends on the controller (the harder it works during the
push, the stronger the push that gives the same ψ̇_d). To compare controllers on the same pushes, the
push is also measured with the **controller off**: the plant holds the command it had before the
push for the whole measure, i.e. the wheels' velocity set-point stays at the scenario's initial base
velocity (0 standing, v0 driving), the yaw rate at 0 and the upper-body offset where it is (zero
upper-body velocity command). Nothing reacts to the tilt.

:func:`open_loop_push` returns the true state at the end of the pushes (sampled like the runner's
``psi_dot_d``: the first control instant at or after the last push end) and the peak of ψ̇ in a short
window after it (on the rigid body the tilt rate keeps rising for ~0.2 s after a short push, so the
state at the push end is not the free initial state there).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from toolbox.exceptions import ConfigError
from toolbox.experiments.scenario import Scenario
from toolbox.model.robot import Robot
from toolbox.plants.base import Command, PlantState

DEFAULT_PEAK_WINDOW = 0.2  # s after the push end in which the peak of ψ̇ is searched


def holding_command(scenario: Scenario) -> Command:
    """The controller-off command: the initial base velocity held, no yaw rate, upper body held."""
    return Command(
        base_velocity=np.array(scenario.spec.initial.base_velocity, float),
        yaw_rate=0.0,
        upper_body_velocity=np.zeros(2),
    )


def tilt_direction(robot: Robot, axis: str, yaw: float) -> np.ndarray:
    """Unit vector (world frame, horizontal) from the base centre across edge ``axis``: the direction
    the robot falls in when tilting about it."""
    angle = yaw + robot.axis(axis).normal_angle
    return np.array([math.cos(angle), math.sin(angle)])


def state_along_axis(robot: Robot, state: PlantState, axis: str) -> dict[str, float]:
    """Base and upper-body motion of ``state`` projected on the tilt direction of ``axis`` (m, m/s,
    m/s²; positive towards the pivot, i.e. the direction the robot falls in)."""
    n = tilt_direction(robot, axis, state.yaw)
    return {
        "base_velocity": float(n @ state.b[:, 1]),
        "base_acceleration": float(n @ state.b[:, 2]),
        "upper_body_offset": float(n @ (state.c[:, 0] - state.b[:, 0])),
        "upper_body_velocity": float(n @ (state.c[:, 1] - state.b[:, 1])),
    }


def open_loop_push(
    scenario: Scenario,
    backend: str | None = None,
    *,
    peak_window: float = DEFAULT_PEAK_WINDOW,
    plant_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Simulate the scenario's pushes with the controller off (see the module docstring).

    The plant is stepped at the controller's ``resolve_period`` from t = 0 with
    :func:`holding_command`, until the push end plus ``peak_window`` s (earlier if the robot lies on
    the ground or is back on three wheels after the push).

    Returns (SI units, true state):
        ``psi_dot_end``, ``psi_end``, ``axis_end`` (None when not tilting), ``t_end``; the motion along
        the tilt direction at the push end (``base_velocity``, ``base_acceleration``,
        ``upper_body_offset``, ``upper_body_velocity``, see :func:`state_along_axis`; zeros when not
        tilting) and ``base_speed_end`` (|ḃ|, m/s); ``psi_dot_peak``, ``psi_at_peak``, ``t_peak``,
        ``axis_peak`` and the motion along the tilt direction at the peak (``peak_state``): the
        largest ψ̇ in [push end, push end + peak_window] while tilting; ``fell``: the robot fell in
        that time; ``peak_window``.
    """
    from toolbox.experiments.runner import make_plant

    if not (math.isfinite(peak_window) and 0.0 <= peak_window <= 5.0):
        raise ConfigError(f"peak_window must be in [0, 5] s, got {peak_window!r}")
    spec = scenario.spec
    if not spec.pushes:
        raise ConfigError(f"{scenario.path}: the open-loop push measure needs at least one push")
    from toolbox.experiments.runner import plant_robot, scenario_plant_options

    backend = backend or spec.backend
    robot = plant_robot(scenario)  # the same plant as the closed-loop run (plant section included)
    plant = make_plant(backend, robot, **scenario_plant_options(scenario, backend, plant_options))
    pushes = list(spec.pushes)
    push_end = max(p.start + p.duration for p in spec.pushes)
    dt = scenario.controller_config.resolve_period
    command = holding_command(scenario)
    plant.reset(base_velocity=np.array(spec.initial.base_velocity, float), yaw=spec.initial.yaw)
    # the same sampling as the runner's psi_dot_d: the first control instant t_k >= push_end
    k_end = int(math.ceil(push_end / dt - 1e-9))
    k_stop = k_end + int(math.ceil(peak_window / dt - 1e-9))
    state = plant.truth()
    for _ in range(k_end):
        state = plant.step(command, dt, pushes)
    end = state
    peak = end if end.tilt_axis is not None else None
    fell = bool(end.fallen)
    for _ in range(k_end, k_stop):
        if state.fallen or (state.tilt_axis is None and peak is not None):
            break
        state = plant.step(command, dt, pushes)
        fell = fell or bool(state.fallen)
        if (
            state.tilt_axis is not None
            and not state.fallen
            and (peak is None or state.psi_dot > peak.psi_dot)
        ):
            peak = state
    zeros = {
        "base_velocity": 0.0,
        "base_acceleration": 0.0,
        "upper_body_offset": 0.0,
        "upper_body_velocity": 0.0,
    }
    along_end = state_along_axis(robot, end, end.tilt_axis) if end.tilt_axis is not None else zeros
    return {
        "t_end": float(end.t),
        "psi_end": float(end.psi),
        "psi_dot_end": float(end.psi_dot),
        "axis_end": end.tilt_axis,
        **along_end,
        "base_speed_end": float(np.linalg.norm(end.b[:, 1])),
        "psi_dot_peak": None if peak is None else float(peak.psi_dot),
        "psi_at_peak": None if peak is None else float(peak.psi),
        "t_peak": None if peak is None else float(peak.t),
        "axis_peak": None if peak is None else peak.tilt_axis,
        "peak_state": None if peak is None else state_along_axis(robot, peak, peak.tilt_axis),
        "fell": fell,
        "peak_window": float(peak_window),
    }
