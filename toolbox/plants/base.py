"""The interface every simulation backend answers (the reduced-model plant, later PyBullet).

A scenario runs on any backend by changing one word: the runner only calls :meth:`PlantBackend.reset`,
:meth:`PlantBackend.step`, :meth:`PlantBackend.observe` and :meth:`PlantBackend.truth`.

Frames and units: world frame, x/y horizontal, z up, SI units. ``b`` and ``c`` are the base and
upper-body CoMs as **"bar" positions** (where they would be if the base were not tilted: the ground
motion of the base, and the upper body relative to it), as the MPCs use them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

PushProfile = Literal["constant", "ramp", "half_sine"]


@dataclass(frozen=True)
class Push:
    """An external force on the upper body.

    Attributes:
        force: peak force vector (fx, fy, fz) in the world frame, N.
        height: height of the application point above the ground (on the robot's vertical line
            through the base CoM when not tilted), m.
        start: start time, s.
        duration: duration, s (> 0).
        profile: 'constant' (a box), 'ramp' (linear from 0 to the peak at the end) or 'half_sine'.
    """

    force: tuple[float, float, float]
    height: float
    start: float
    duration: float
    profile: PushProfile = "constant"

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


@dataclass
class Command:
    """What the controller sends each control period.

    Attributes:
        base_velocity: (vx, vy) of the base, world frame, m/s (the wheels' velocity set-point).
        yaw_rate: base yaw rate, rad/s.
        upper_body_velocity: (vx, vy) of the upper-body CoM *relative to the base CoM*, world frame,
            m/s (turned into joint positions by the plant's actuation).
    """

    base_velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    yaw_rate: float = 0.0
    upper_body_velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))


@dataclass
class PlantState:
    """State of the robot as a backend reports it (true state, or an estimate from ``observe``).

    Attributes:
        t: time, s.
        b, c: (2, 3) arrays, rows x, y; columns position, velocity, acceleration of the base and
            upper-body CoMs ("bar" positions), world frame.
        yaw, yaw_rate: base heading, rad and rad/s.
        tilt_axis: 'front', 'left', 'right' while tilting about that edge, else None.
        psi, psi_dot, psi_ddot: tilt angle about ``tilt_axis`` (≥ 0), rate and acceleration; zeros
            when not tilting.
        wheels_in_contact: names of the wheels on the ground.
        cop: centre of pressure on the ground, world frame (x, y), m.
        push_force: external force applied at this time, world frame, N.
        fallen: True once the robot has fallen over (tilt beyond recovery, lying on the ground).
    """

    t: float
    b: np.ndarray
    c: np.ndarray
    yaw: float = 0.0
    yaw_rate: float = 0.0
    tilt_axis: str | None = None
    psi: float = 0.0
    psi_dot: float = 0.0
    psi_ddot: float = 0.0
    wheels_in_contact: tuple[str, ...] = ()
    cop: np.ndarray = field(default_factory=lambda: np.zeros(2))
    push_force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    fallen: bool = False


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
