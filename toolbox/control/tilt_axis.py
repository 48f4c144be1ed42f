"""Which edge of the support triangle is the base tilting about, by how much, and how fast?

Inputs are what an IMU and its attitude filter give, expressed in the **base frame** (x forward,
y left, z up when standing on three wheels):

* ``up_in_base``: the world's up direction (minus the gravity direction), a unit 3-vector;
* ``angular_velocity_in_base``: the base angular velocity (gyrometers), rad/s.

Convention (Fig. 3 of the paper): tilting about an edge with outward unit normal ``n`` (base frame,
horizontal) by ψ ≥ 0 rotates the base about the edge direction ``u = ẑ × n = (−n_y, n_x, 0)``, which
moves the base's z axis toward ``n`` (the lifted wheel goes up, the body leans outward). The world up
seen from the base is then ``R(u, ψ)ᵀ ẑ = (−sin ψ · n_x, −sin ψ · n_y, cos ψ)``, and the tilt rate is
``ψ̇ = ω · u`` (ψ̇ > 0: tilting further toward ``n``). The axis ``u`` is fixed in the base frame and in
the world during such a rotation, so base-frame and world-frame components of ω along it coincide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolbox.exceptions import StateError
from toolbox.model.robot import Robot


@dataclass(frozen=True)
class TiltAxisEstimate:
    """The selected tilt axis and the tilt angle about it.

    Attributes:
        axis: 'front', 'left', 'right', or None when the base is not tilted (ψ ≈ 0, see
            :func:`select_tilt_axis`).
        psi: tilt angle about ``axis``, rad (≥ 0; 0.0 when ``axis`` is None).
    """

    axis: str | None
    psi: float


def _vector3(value: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise StateError(f"{name} must be a finite 3-vector in the base frame, got {value!r}")
    return v


def tilt_axis_direction(robot: Robot, axis: str) -> np.ndarray:
    """Unit direction ``u = ẑ × n`` of the edge ``axis`` in the base frame: a positive rotation about it
    tilts the base toward the edge's outward normal ``n`` (ψ increases)."""
    n = robot.axis(axis).normal
    return np.array([-float(n[1]), float(n[0]), 0.0])


def tilt_angle_about(robot: Robot, axis: str, up_in_base: np.ndarray) -> float:
    """Signed tilt angle about the edge ``axis``, rad: the rotation about ``u`` that takes ẑ (base) to
    the world up, ``atan2(−up·n, up·ẑ)`` (the up vector projected on the plane normal to ``u``).

    Positive when the base leans toward the outward normal; ``up_in_base`` is normalised first.
    """
    up = _vector3(up_in_base, "up_in_base")
    norm = float(np.linalg.norm(up))
    if norm < 1e-9:
        raise StateError("up_in_base must be a non-zero vector")
    up = up / norm
    n = robot.axis(axis).normal
    return math.atan2(-(float(n[0]) * up[0] + float(n[1]) * up[1]), float(up[2]))


def tilt_rate_about(robot: Robot, axis: str, angular_velocity_in_base: np.ndarray) -> float:
    """Tilt rate ψ̇ about the edge ``axis``, rad/s: ``ω · (ẑ × n)`` with ω the base angular velocity in
    the base frame (rad/s). ψ̇ > 0 tilts further toward the outward normal ``n``."""
    w = _vector3(angular_velocity_in_base, "angular_velocity_in_base")
    return float(w @ tilt_axis_direction(robot, axis))


def select_tilt_axis(
    robot: Robot,
    up_in_base: np.ndarray,
    angular_velocity_in_base: np.ndarray | None = None,
    angle_tolerance: float = 1e-6,
) -> TiltAxisEstimate:
    """The edge the base is tilting about and the tilt angle ψ about it.

    The horizontal tilt direction is ``−up_xy`` (the base leans away from where the world up appears);
    the chosen edge is the one whose outward normal has the largest component along it (the largest
    signed tilt angle :func:`tilt_angle_about`), and ψ is the angle about that edge. For a pure rotation
    about an edge, that edge and its exact angle are returned.

    When ψ ≤ ``angle_tolerance`` (rad) the base is considered flat (the lean direction is meaningless):

    * without ``angular_velocity_in_base``: ``TiltAxisEstimate(None, 0.0)``;
    * with it (rad/s, base frame): the edge with the largest positive tilt rate
      :func:`tilt_rate_about` (the edge the base starts to tilt about, e.g. at the start of a push),
      with ψ = 0.0; None if no edge has a positive rate.

    Tiny negative angles (impossible for the best edge of a triangle around the origin, but possible
    through rounding) are clamped to 0. Raise ``angle_tolerance`` to the attitude filter's noise level
    so that a noisy flat base does not select a random edge from its angle.
    """
    if not (math.isfinite(angle_tolerance) and angle_tolerance >= 0.0):
        raise ValueError(f"angle_tolerance must be a finite number >= 0 rad, got {angle_tolerance!r}")
    angles = {name: tilt_angle_about(robot, name, up_in_base) for name in robot.tilt_axes}
    best = max(angles, key=angles.__getitem__)
    psi = max(angles[best], 0.0)
    if psi > angle_tolerance:
        return TiltAxisEstimate(axis=best, psi=psi)
    if angular_velocity_in_base is not None:
        rates = {name: tilt_rate_about(robot, name, angular_velocity_in_base) for name in robot.tilt_axes}
        fastest = max(rates, key=rates.__getitem__)
        if rates[fastest] > 0.0:
            return TiltAxisEstimate(axis=fastest, psi=0.0)
    return TiltAxisEstimate(axis=None, psi=0.0)
