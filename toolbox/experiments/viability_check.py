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
