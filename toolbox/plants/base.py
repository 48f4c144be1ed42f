"""The interface every simulation backend answers (the reduced-model plant, later PyBullet).

A scenario runs on any backend by changing one word: the runner only calls :meth:`PlantBackend.reset`,
:meth:`PlantBackend.step`, :meth:`PlantBackend.observe` and :meth:`PlantBackend.truth`, then
:meth:`PlantBackend.close`. The backends are made by name by :mod:`toolbox.plants.registry`.

Frames and units: world frame, x/y horizontal, z up, SI units. ``b`` and ``c`` are the base and
upper-body CoMs as **"bar" positions** (where they would be if the base were not tilted: the ground
motion of the base, and the upper body relative to it), as the MPCs use them.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Protocol

import numpy as np
from pydantic import Field

from toolbox.control.types import Command, PlantState
from toolbox.model.strict import Strict

PushProfile = Literal["constant", "ramp", "half_sine"]


Force = Annotated[float, Field(ge=-1e4, le=1e4)]
"""A force component, N: finite and at most 10 kN in magnitude."""


class Push(Strict):
    """An external force on the upper body (also the ``pushes`` entries of a scenario file).

    Attributes:
        force: peak force vector (fx, fy, fz) in the world frame, N.
        height: height of the application point above the ground (on the robot's vertical line
            through the base CoM when not tilted), m, in (0, 3].
        start: start time, s (>= 0).
        duration: duration, s, in (0, 60].
        profile: 'constant' (a box), 'ramp' (linear from 0 to the peak at the end) or 'half_sine'.
    """

    force: tuple[Force, Force, Force] = Field(
        description="Peak force (fx, fy, fz), world frame, N; each component in [-1e4, 1e4]."
    )
    height: float = Field(gt=0.0, le=3.0, description="Height of the application point above the ground, m.")
    start: float = Field(ge=0.0, le=600.0, description="Start time, s.")
    duration: float = Field(gt=0.0, le=60.0, description="Duration, s (> 0).")
    profile: PushProfile = Field(default="constant", description="Time profile.")

    def force_at(self, t: float) -> np.ndarray:
        """Force vector at time ``t``, N (zero outside [start, start + duration))."""
        s = (t - self.start) / self.duration
        if s < 0.0 or s >= 1.0:
            return np.zeros(3)
        if self.profile == "constant":
            k = 1.0
        elif self.profile == "ramp":
            k = s
        else:
            k = math.sin(math.pi * s)
        return k * np.asarray(self.force, float)


class PlantBackend(Protocol):
    """A simulated robot."""

    name: str

    def reset(self, base_velocity: np.ndarray | None = None, yaw: float = 0.0) -> PlantState:
        """Start standing on three wheels at the origin, optionally already moving at
        ``base_velocity`` (world frame, m/s, upper body moving with the base)."""
        ...

    def step(self, command: Command, duration: float, pushes: list[Push]) -> PlantState:
        """Apply ``command`` for ``duration`` seconds (internal sub-steps), with the pushes active
        in that interval; return the true state at the end."""
        ...

    def observe(self) -> PlantState:
        """What the controller's estimator gives (the true state for the reduced plant)."""
        ...

    def truth(self) -> PlantState:
        """The true state."""
        ...

    def close(self) -> None:
        """Release what the backend holds (a simulator connection); the plant is unusable afterwards.
        Idempotent; the runner calls it when a run ends, however it ends."""
        ...
