"""Sensors of the PyBullet plant: the base IMU (true values), joint encoders, wheel speeds, contact
forces, and the interface of an estimator fed with them.

:class:`PlantSensors` is a part of :class:`~toolbox.plants.pybullet.plant.PybulletPlant` (it reads the
plant's cached pose and velocities). Frames: the IMU's axes are the base frame's; world z up; SI units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from toolbox.control.types import PlantState
from toolbox.estimation.imu import ImuSample


class StateEstimator(Protocol):
    """What the plant needs of an estimator to answer :meth:`PybulletPlant.observe` with it.

    ``update`` is called every ``estimator_period`` during :meth:`PybulletPlant.step` (and at reset).
    Optional methods, called when the estimator has them:

    * ``attach(plant)``: once, by the plant's constructor before its first reset (the estimator takes
      the plant's geometry, kinematics and ``estimator_period``);
    * ``reset()``: by :meth:`PybulletPlant.reset`, first;
    * ``initialize(state)``: by :meth:`PybulletPlant.reset` after ``reset()``, with the true state at
      t = 0 (the known starting pose an odometry integrates from).

    :class:`toolbox.estimation.estimator.PepperStateEstimator` is the estimator from the robot's sensors.
    """

    def update(
        self,
        t: float,
        imu_sample: ImuSample,
        joint_positions: dict[str, float],
        wheel_velocities: dict[str, float],
    ) -> PlantState: ...



@dataclass(frozen=True)
class ContactForces:
    """Contact forces at the current time.

    Attributes:
        wheel_normal_forces: normal force of each wheel, N.
        wheel_traction_forces: traction force of each wheel along its rolling direction, N (as applied
            during the last physics step).
        body_normal_force: normal force on the ground of every other part of the robot, N.
    """

    wheel_normal_forces: dict[str, float]
    wheel_traction_forces: dict[str, float]
    body_normal_force: float



class PlantSensors:
    """The sensors of :class:`~toolbox.plants.pybullet.plant.PybulletPlant` (a part of that class)."""

    @property
    def wheel_normal_forces(self) -> dict[str, float]:
        """Normal force of each wheel, N (from the contact points of the last physics step)."""
        return {w.name: w.normal_force for w in self._wheels}

    def contact_forces(self) -> ContactForces:
        """Wheel normal and traction forces and the other parts' normal force (N)."""
        return ContactForces(
            wheel_normal_forces=self.wheel_normal_forces,
            wheel_traction_forces={w.name: w.traction for w in self._wheels},
            body_normal_force=self._body_force,
        )

    def imu_sample(self) -> ImuSample:
        """True gyrometer and accelerometer of the base IMU (frame axes = base frame; the accelerometer
        at the URDF's position (0.0147, −0.0017, −0.263) m from the ``Tibia`` frame).

        ``a = a_O + α × r + ω × (ω × r)`` at the lever arm ``r`` from the base's inertial origin O (its
        acceleration a_O and α by finite differences over the last physics step), minus gravity, turned
        into the base frame."""
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self._R
        wx, wy, wz = self._ang
        (ax, ay, az), (bx, by, bz) = self._step_accelerations()
        x, y, z = self._imu_local_t
        rx, ry, rz = r00 * x + r01 * y + r02 * z, r10 * x + r11 * y + r12 * z, r20 * x + r21 * y + r22 * z
        # ω × r, then a_O + α × r + ω × (ω × r) − g
        ux, uy, uz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
        gx, gy, gz = self._gravity
        fx = ax + by * rz - bz * ry + wy * uz - wz * uy - gx
        fy = ay + bz * rx - bx * rz + wz * ux - wx * uz - gy
        fz = az + bx * ry - by * rx + wx * uy - wy * ux - gz
        return ImuSample(
            t=self._t,
            gyro=self._to_base_frame(wx, wy, wz),
            accel=self._to_base_frame(fx, fy, fz),
        )

    def _step_accelerations(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Linear and angular accelerations of the base inertial frame over the last physics step
        (finite differences, world; zeros right after a reset)."""
        if self._vel_before is None:
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        (l0, l1, l2), (a0, a1, a2) = self._vel_before
        (m0, m1, m2), (b0, b1, b2) = self._lin, self._ang
        dt = self._dt
        return (
            ((m0 - l0) / dt, (m1 - l1) / dt, (m2 - l2) / dt),
            ((b0 - a0) / dt, (b1 - a1) / dt, (b2 - a2) / dt),
        )

    def _to_base_frame(self, x: float, y: float, z: float) -> np.ndarray:
        """A world vector in the base (``Tibia``) frame, from the cached pose."""
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self._R
        # inertial frame first (Rᵀ v), then the base axes (columns of _base_rot_local)
        ix, iy, iz = r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z, r02 * x + r12 * y + r22 * z
        return np.array([ex * ix + ey * iy + ez * iz for ex, ey, ez in self._base_axes_local])

    def joint_positions(self) -> dict[str, float]:
        """Positions of the simulated joints (rad): the legs, and the arms/head (posture if rigid)."""
        states = self._p.getJointStates(self._body, self._motor_idx, physicsClientId=self._cid)
        out = dict(self._posture_joints)
        for n, st in zip(self._motor_names, states, strict=True):
            out[n] = float(st[0])
        return out

    def wheel_velocities(self) -> dict[str, float]:
        """Wheel speeds, rad/s: the contact point's speed along the rolling direction over the radius
        (positive: driving the base along ``ẑ × axle``); for a wheel off the ground, its set-point."""
        r = self.geometry.wheel_radius
        down = set(self._wheels_down())
        return {w.name: (w.speed if w.name in down else w.setpoint) / r for w in self._wheels}

    def _update_estimator(self) -> None:
        self._estimate = self.estimator.update(
            self._t, self.imu_sample(), self.joint_positions(), self.wheel_velocities()
        )
