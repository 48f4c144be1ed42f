"""Types the controller and the plants share: the command sent each control period and the robot state.

Frames and units: world frame, x/y horizontal, z up, SI units. ``b`` and ``c`` are the base and
upper-body CoMs as **"bar" positions** (where they would be if the base were not tilted: the ground
motion of the base, and the upper body relative to it), as the MPCs use them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
