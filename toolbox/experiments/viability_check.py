"""Second certification of a viability optimum: its recovery replayed open loop on the reduced plant.

The optimal base and upper-body motions (:class:`~toolbox.viability.ViabilityResult` trajectory) are
turned into the plant's commands with its actuator lags compensated (first-order loops: a velocity
set-point ``v + τ_b b̄̈`` for the wheels, an upper-body velocity ``k̇ + τ_c k̈`` for the joints), sampled
at the middle of ``substeps`` pieces of each interval. The plant starts tilted at (ψ, ψ̇_max) with the
problem's initial base velocity, and is stepped until the optimum's touchdown time (plus a margin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolbox.model.robot import Robot
from toolbox.plants.base import Command
from toolbox.plants.reduced import ReducedPlant, ReducedPlantConfig
from toolbox.viability import ViabilityResult


@dataclass(frozen=True)
class PlantCertificate:
    """Outcome of the replay on the reduced plant.

    Attributes:
        psi_residual: max |ψ_plant − ψ_ocp| at the nodes before the plant's touchdown, rad.
        touched_down: the plant came back to three wheels.
        touchdown_time: plant time of the first touchdown, s (nan if none).
        touchdown_rate: plant tilt rate just before it, rad/s (nan if none).
        fallen: the plant fell.
    """

    psi_residual: float
    touched_down: bool
    touchdown_time: float
    touchdown_rate: float
    fallen: bool


def certify_on_plant(
    robot: Robot,
    axis: str,
    result: ViabilityResult,
    *,
    psi_dot: float | None = None,
    config: ReducedPlantConfig | None = None,
    substeps: int = 16,
) -> PlantCertificate:
    """Replay ``result``'s optimal inputs on :class:`ReducedPlant` from ψ̇(0) = ``psi_dot`` (default
    the optimum's ψ̇_max) and compare ψ with the optimum (see the module docstring)."""
    plant = ReducedPlant(robot, config)
    cfg = plant.config
    tau_b, tau_c = cfg.base_velocity_time_constant, cfg.upper_body_time_constant
    tr = result.trajectory
    t = np.asarray(tr["t"], float)
    h = float(t[1] - t[0])
    n = np.asarray(robot.axis(axis).normal, float)
    rate0 = result.psi_dot_max if psi_dot is None else float(psi_dot)
    plant.reset(base_velocity=n * float(tr["b_vel"][0]), tilt_axis=axis, psi=result.psi, psi_dot=rate0)
    N = len(t) - 1
    residual = 0.0
    touched = False
    for k in range(N):
        for s in range(substeps):
            tau = (s + 0.5) * h / substeps  # time into the interval
            jb, jk = float(tr["jerk_b"][k]), float(tr["jerk_offset"][k])
            a = tr["b_acc"][k] + jb * tau
            v = tr["b_vel"][k] + tr["b_acc"][k] * tau + 0.5 * jb * tau**2
            kdd = tr["offset_acc"][k] + jk * tau
            kd = tr["offset_vel"][k] + tr["offset_acc"][k] * tau + 0.5 * jk * tau**2
            cmd = Command(base_velocity=n * (v + tau_b * a), upper_body_velocity=n * (kd + tau_c * kdd))
            state = plant.step(cmd, h / substeps, [])
            if plant.events and any(e.kind == "touchdown" for e in plant.events):
                touched = True
                break
            if state.fallen:
                break
        if touched or state.fallen:
            break
        residual = max(residual, abs(state.psi - float(tr["psi"][k + 1])))
    if not touched and not state.fallen:  # a little beyond the optimum's touchdown
        for _ in range(int(0.2 / h) + 1):
            state = plant.step(Command(base_velocity=n * float(tr["b_vel"][-1])), h, [])
            if any(e.kind == "touchdown" for e in plant.events) or state.fallen:
                break
    td = [e for e in plant.events if e.kind == "touchdown"]
    return PlantCertificate(
        psi_residual=float(residual),
        touched_down=bool(td),
        touchdown_time=td[0].t if td else math.nan,
        touchdown_rate=float(td[0].psi_dot) if td else math.nan,
        fallen=bool(state.fallen),
    )


# --------------------------------------------------------------------------------------------------
# The push-inclusive limit (toolbox.viability.push) replayed on the reduced plant
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PushPlantCertificate:
    """Outcome of the replay of a push-limit optimum on the reduced plant (push included).

    Attributes:
        force: the push's peak force magnitude replayed, N.
        recovered: the plant did not fall, ended on three wheels, and every touchdown was at
            ψ̇ ≥ −ψ̇_lim.
        psi_residual: max |ψ_plant − ψ_ocp| at the optimum's nodes before the plant's first touchdown,
            rad (the plant's own lift-off and touchdown logic, 3-D dynamics; the recovery is open-loop
            unstable, so the residual grows along it).
        psi_max: largest ψ of the replay, rad.
        liftoff_time: first lift-off, s after the push start (nan: never lifted).
        touchdown_rate: ψ̇ just before the last touchdown, rad/s (nan: none).
        fallen: the plant fell.
    """

    force: float
    recovered: bool
    psi_residual: float
    psi_max: float
    liftoff_time: float
    touchdown_rate: float
    fallen: bool


def certify_push_on_plant(
    robot: Robot,
    result,
    limits,
    *,
    azimuth: float | None = None,
    force: float | None = None,
    config: ReducedPlantConfig | None = None,
    max_step: float = 0.001,
    settle: float = 0.5,
) -> PushPlantCertificate:
    """Replay a :class:`~toolbox.viability.push.PushLimitResult`'s base and upper-body motion open loop on
    :class:`ReducedPlant` under the push itself (force ``force``, default F_lim, direction ``azimuth`` rad
    in the base frame, default the tilt direction; height, duration and profile of the result), from
    standing at the result's initial base velocity. Commands are lag-compensated as
    :func:`certify_on_plant`, in pieces of at most ``max_step`` s; after the optimum's end the final
    base velocity is held up to ``settle`` s until the plant is back on three wheels.
    ``limits.psi_dot_impact_limit`` judges the touchdowns."""
    from toolbox.plants.base import Push

    plant = ReducedPlant(robot, config)
    cfg = plant.config
    tau_b, tau_c = cfg.base_velocity_time_constant, cfg.upper_body_time_constant
    tr = result.trajectory
    t = np.asarray(tr["t"], float)
    n = np.asarray(robot.axis(result.axis).normal, float)
    az = math.atan2(n[1], n[0]) if azimuth is None else float(azimuth)
    F = result.force_max if force is None else float(force)
    push = Push(
        force=(F * math.cos(az), F * math.sin(az), 0.0),
        height=result.height,
        start=0.0,
        duration=result.duration,
        profile=result.profile,
    )
    plant.reset(base_velocity=n * float(tr["b_vel"][0]))
    residual, psi_max = 0.0, 0.0
    state = plant.truth()
    for k in range(len(t) - 1):
        h = float(t[k + 1] - t[k])
        if h <= 1e-12:
            continue
        m = max(1, int(math.ceil(h / max_step)))
        jb, jk = float(tr["jerk_b"][k]), float(tr["jerk_offset"][k])
        for s in range(m):
            tau = (s + 0.5) * h / m
            a = tr["b_acc"][k] + jb * tau
            v = tr["b_vel"][k] + tr["b_acc"][k] * tau + 0.5 * jb * tau**2
            kdd = tr["offset_acc"][k] + jk * tau
            kd = tr["offset_vel"][k] + tr["offset_acc"][k] * tau + 0.5 * jk * tau**2
            cmd = Command(base_velocity=n * (v + tau_b * a), upper_body_velocity=n * (kd + tau_c * kdd))
            state = plant.step(cmd, h / m, [push])
            psi_max = max(psi_max, state.psi)
            if state.fallen:
                break
        if state.fallen:
            break
        if not any(e.kind == "touchdown" for e in plant.events):
            residual = max(residual, abs(state.psi - float(tr["psi"][k + 1])))
    hold = Command(base_velocity=n * float(tr["b_vel"][-1]))
    waited = 0.0
    while not state.fallen and state.tilt_axis is not None and waited < settle:
        state = plant.step(hold, max_step, [push])
        psi_max = max(psi_max, state.psi)
        waited += max_step
    lift = [e.t for e in plant.events if e.kind == "liftoff"]
    td = [float(e.psi_dot) for e in plant.events if e.kind == "touchdown"]
    soft = all(r >= -limits.psi_dot_impact_limit for r in td)
    return PushPlantCertificate(
        force=F,
        recovered=bool(not state.fallen and state.tilt_axis is None and soft),
        psi_residual=float(residual),
        psi_max=float(psi_max),
        liftoff_time=lift[0] if lift else math.nan,
        touchdown_rate=td[-1] if td else math.nan,
        fallen=bool(state.fallen),
    )
