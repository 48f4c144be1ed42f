"""Estimate of the external moment about the tilt axis (the push), for the tilt MPC's prediction.

The linear tilt relation (7), ``a ψ − β ψ̈ = κ + k_b b̄ + k_c c̄ + k_bdd b̄̈ + k_cdd c̄̈``, holds on the model's
trajectories when nothing pushes the robot. A push of force F at height z about the tilt axis adds
``−F z / g`` to its right side (kg·m); so does any moment the model leaves out. The observer computes
the residual of (7) at the measured state,

    δ = a ψ − β ψ̈ − (κ + k_b b̄ + k_c c̄ + k_bdd b̄̈ + k_cdd c̄̈),

(:func:`~toolbox.model.equations.tilt_relation_residual` written with the constants of
:class:`ResidualCoefficients`, the bars along the axis's tilt direction),
low-pass filters it (``tilt.disturbance.filter_time_constant``) and scales it (``gain``); the tilt MPC
(:mod:`toolbox.mpc.tilt`) adds it to the right side of (7) over ``tilt.disturbance.hold``. The
estimate is 0 while the robot is on its wheels (no tilt: the ground takes the push), and restarts from
the raw residual on the first period of a tilt about a new axis.

Accelerations of the bodies: ``tilt.disturbance.accelerations`` — ``'reference'`` (default) those of
the controller's reference motion (what the MPC's own state holds), ``'measured'`` the plant's (or
estimator's) reported accelerations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolbox.model.config import AXIS_NAMES, ControllerConfig
from toolbox.model.robot import Robot


@dataclass(frozen=True)
class ResidualCoefficients:
    """Constants of the residual of (7) about one axis, as the observer evaluates it (and the C export):

    ``δ = (A ψ − B ψ̈) − (K − m_c (c̄ − b̄) + k_b b̄̈ + k_c c̄̈)``, with ``A = m_b l + m_c h`` (kg·m),
    ``B = m_b l²/g + m_c h²/g`` (kg·s²·m), ``K = (m_b + m_c) d`` (kg·m), ``k_b = m_b l / g``,
    ``k_c = m_c h / g`` (kg·s²), ``normal_angle`` the tilt direction in the base frame (rad), and
    ``max_acceleration`` the robot's base acceleration limit (m/s²), to which the accelerations along the
    tilt direction are clipped: a fallback plan (soft QP) can put the reference's accelerations far
    beyond anything the robot realises (measured on PyBullet: 71 m/s² of the upper body), and through
    the residual the next plan would be made against that.
    """

    A: float
    B: float
    K: float
    m_c: float
    k_b: float
    k_c: float
    normal_angle: float
    max_acceleration: float


def residual_coefficients(robot: Robot, axis: str) -> ResidualCoefficients:
    """The constants of the residual of (7) about ``axis`` (also written into the C export)."""
    P = robot.params
    return ResidualCoefficients(
        A=P.m_b * P.l + P.m_c * P.h,
        B=P.m_b * P.l**2 / P.g + P.m_c * P.h**2 / P.g,
        K=(P.m_b + P.m_c) * robot.axis(axis).d,
        m_c=P.m_c,
        k_b=P.m_b * P.l / P.g,
        k_c=P.m_c * P.h / P.g,
        normal_angle=robot.axis(axis).normal_angle,
        max_acceleration=robot.limits.base_acceleration,
    )


class TiltDisturbanceObserver:
    """Residual of the tilt relation (7) at the measured state, filtered (kg·m); see the module docstring.

    Args:
        robot: the robot model (two-mass parameters, tilt axes' distances and normals).
        config: the controller config; ``config.tilt.disturbance`` must be set.
    """

    def __init__(self, robot: Robot, config: ControllerConfig):
        dist = config.tilt.disturbance
        if dist is None:
            raise ValueError("TiltDisturbanceObserver needs tilt.disturbance in the controller config")
        self.cfg = dist
        self.coefficients = {axis: residual_coefficients(robot, axis) for axis in AXIS_NAMES}
        self._axis: str | None = None
        self._value = 0.0

    @property
    def value(self) -> float:
        """The current (filtered, scaled) estimate δ, kg·m."""
        return self.cfg.gain * self._value

    def reset(self) -> None:
        """Forget the filter state."""
        self._axis = None
        self._value = 0.0

    def residual(
        self, axis: str, yaw: float, b: np.ndarray, c: np.ndarray, psi: float, psi_ddot: float
    ) -> float:
        """The raw residual of (7) about ``axis`` (kg·m); arguments as :meth:`update`."""
        k = self.coefficients[axis]
        phi = yaw + k.normal_angle
        u0, u1 = math.cos(phi), math.sin(phi)
        b_pos, c_pos = u0 * b[0][0] + u1 * b[1][0], u0 * c[0][0] + u1 * c[1][0]  # along u, m
        b_acc, c_acc = u0 * b[0][2] + u1 * b[1][2], u0 * c[0][2] + u1 * c[1][2]  # along u, m/s²
        amax = k.max_acceleration
        b_acc, c_acc = min(max(b_acc, -amax), amax), min(max(c_acc, -amax), amax)
        lhs = k.A * psi - k.B * psi_ddot
        rhs = k.K - k.m_c * (c_pos - b_pos) + k.k_b * b_acc + k.k_c * c_acc
        return float(lhs - rhs)

    def update(
        self,
        axis: str | None,
        yaw: float,
        b: np.ndarray,
        c: np.ndarray,
        psi: float,
        psi_ddot: float,
        dt: float,
    ) -> float:
        """One control period; returns the estimate δ (kg·m) to give the tilt MPC.

        Args:
            axis: the tilt axis the MPC plans about, or None (not tilting: the estimate is 0).
            yaw: base heading, rad.
            b, c: (2, 3) world positions, velocities, accelerations of the base and upper-body CoMs
                ("bar" positions), m, m/s, m/s².
            psi, psi_ddot: measured tilt angle (rad) and acceleration (rad/s²) about ``axis``.
            dt: control period, s.
        """
        if axis is None:
            self.reset()
            return 0.0
        raw = self.residual(axis, yaw, b, c, psi, psi_ddot)
        if not math.isfinite(raw) or abs(raw) > self.cfg.max_abs:
            raw = 0.0
        if self.cfg.tipping_only:
            raw = min(raw, 0.0)
        tau = self.cfg.filter_time_constant
        if axis != self._axis or tau <= 0.0:
            self._value = raw
        else:
            alpha = dt / (tau + dt)
            self._value += alpha * (raw - self._value)
        self._axis = axis
        return self.value
