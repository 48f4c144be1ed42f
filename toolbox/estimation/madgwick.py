"""Madgwick's IMU orientation filter (gyrometers + accelerometers, no magnetometer), quaternion form.

S. O. H. Madgwick, "An efficient orientation filter for inertial and inertial/magnetic sensor arrays",
2010 (reference [18] of the paper). The estimate ``q = [w, x, y, z]`` is the orientation of the
**sensor frame in the world frame** (``v_world = q ⊗ (0, v_sensor) ⊗ q*``; world z up). It follows

    q̇ = ½ q ⊗ (0, ω) − β ∇f / ‖∇f‖,     f(q, a) = q* ⊗ (0, ẑ) ⊗ q − a / ‖a‖,

with ω the gyrometer rate (rad/s, sensor frame), a the accelerometer's specific force (m/s², sensor
frame; ``+g ẑ`` expressed in the sensor frame at rest) and ∇f = Jᵀ f the gradient of ½‖f‖² (report,
eqs. 25, 26, 33, 34). The normalised gradient step moves the estimate toward the accelerometer's up
direction at a fixed rate: a quaternion speed β is a rotation rate of **2β rad/s** of the estimated
up vector, whatever the accelerometer error. Hence, at period Δt:

* at rest it converges at 2β rad/s and then chatters within ≈ 2β·Δt rad of the measured up;
* a non-gravitational acceleration (a lever arm during a tilt) can pull the up estimate away from
  the truth by at most 2β rad/s;
* yaw (rotation about the world vertical) is unobservable and only integrated from the gyrometer.

Discretisation (one step per sample): the ODE is split, gyro flow first, then the gradient step.
The gyro part is integrated exactly for a rate constant over the period, ``q⁻ = q ⊗ exp(½ ω Δt)``;
the gradient is then evaluated at ``q⁻`` with the accelerometer sample of the same instant and an
explicit Euler step ``q = (q⁻ − β Δt ∇f/‖∇f‖) / ‖·‖`` is taken. The report's explicit Euler step
evaluates the gradient at the previous estimate ``q_{k−1}`` against the new sample ``a_k``; while
rotating at ω this biases the estimate ahead by about ω·Δt (0.01 rad at 1 rad/s and 100 Hz), which
the split scheme avoids. Both are identical at rest.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

DEFAULT_BETA = 0.033
"""Gain β suggested by Madgwick's report for an IMU (gyrometer and accelerometer only), rad/s."""


def _finite_vector(value: object, size: int, name: str, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (size,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite {size}-vector ({what}), got {value!r}")
    return v


def _positive(value: float, name: str, unit: str) -> float:
    if not (isinstance(value, numbers.Real) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0 {unit}, got {value!r}")
    return float(value)


def quaternion_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` of quaternions ``[w, x, y, z]``."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def up_from_quaternion(q: np.ndarray) -> np.ndarray:
    """World up ẑ expressed in the sensor frame, ``Rᵀ ẑ``, for the sensor orientation ``q = [w, x, y, z]``
    (unit quaternion, sensor frame in the world frame): the third row of the rotation matrix."""
    w, x, y, z = q
    return np.array([2.0 * (x * z - w * y), 2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)])


def quaternion_from_up(up_in_sensor: np.ndarray) -> np.ndarray:
    """The sensor orientation ``[w, x, y, z]`` with the given world-up direction in the sensor frame and
    the smallest rotation from the level pose (yaw is unobservable and chosen by that rule).

    ``up_in_sensor`` (any non-zero 3-vector, e.g. an accelerometer sample at rest, m/s²) is
    normalised. The rotation takes it onto ẑ; when it points down, a half turn about the sensor x axis.
    """
    a = _finite_vector(up_in_sensor, 3, "up_in_sensor", "sensor frame")
    norm = float(np.linalg.norm(a))
    if norm < 1e-9:
        raise ValueError(f"up_in_sensor must be a non-zero 3-vector (sensor frame), got {up_in_sensor!r}")
    a = a / norm
    # q such that R(q) a = ẑ: half-way quaternion [1 + a·ẑ, a × ẑ], normalised.
    w = 1.0 + a[2]
    if w < 1e-9:
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([w, a[1], -a[0], 0.0])
    return q / np.linalg.norm(q)


class MadgwickFilter:
    """Madgwick's gradient-descent IMU orientation filter (see the module docstring).

    Args:
        beta: gain β, rad/s (≥ 0; 0 integrates the gyrometer only). Madgwick suggests
            :data:`DEFAULT_BETA` = 0.033; larger values converge faster (2β rad/s) but follow
            accelerometer disturbances and noise more.
        sample_period: nominal period between samples, s (> 0); :meth:`update` can override it.
        initial_quaternion: initial orientation ``[w, x, y, z]`` of the sensor frame in the world
            frame (normalised here); None for the identity (sensor level, yaw 0). Use
            :meth:`align` to start from an accelerometer sample instead.
    """

    def __init__(self, beta: float, sample_period: float, initial_quaternion: np.ndarray | None = None):
        if not (isinstance(beta, numbers.Real) and math.isfinite(beta) and beta >= 0.0):
            raise ValueError(f"beta must be a finite number >= 0 rad/s, got {beta!r}")
        self.beta = float(beta)
        self.sample_period = _positive(sample_period, "sample_period", "s")
        self._q = np.array([1.0, 0.0, 0.0, 0.0])
        self.reset(initial_quaternion)

    def reset(self, quaternion: np.ndarray | None = None) -> None:
        """Set the orientation ``[w, x, y, z]`` (normalised here; None: the identity)."""
        if quaternion is None:
            self._q = np.array([1.0, 0.0, 0.0, 0.0])
            return
        q = _finite_vector(quaternion, 4, "initial_quaternion", "[w, x, y, z]")
        norm = float(np.linalg.norm(q))
        if norm < 1e-9:
            raise ValueError(
                f"initial_quaternion must be a non-zero [w, x, y, z] quaternion, got {quaternion!r}"
            )
        self._q = q / norm

    def align(self, accel_m_s2: np.ndarray) -> np.ndarray:
        """Set the orientation from one accelerometer sample (sensor frame, m/s², taken at rest): the
        roll and pitch that make it the world up, yaw by :func:`quaternion_from_up`. Returns ``q``."""
        self._q = quaternion_from_up(_finite_vector(accel_m_s2, 3, "accel_m_s2", "m/s^2, sensor frame"))
        return self.quaternion

    @property
    def quaternion(self) -> np.ndarray:
        """Current estimate ``[w, x, y, z]``, sensor frame in the world frame (a copy)."""
        return self._q.copy()

    def up_in_sensor_frame(self) -> np.ndarray:
        """World up (unit vector, opposite to gravity) expressed in the sensor frame."""
        return up_from_quaternion(self._q)

    def rotation_matrix(self) -> np.ndarray:
        """Rotation matrix R (3×3) of the estimate: ``v_world = R @ v_sensor``."""
        w, x, y, z = self._q
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )

    def update(self, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray, dt: float | None = None) -> np.ndarray:
        """Process one sample and return the new estimate ``[w, x, y, z]``.

        Args:
            gyro_rad_s: angular velocity of the sensor, sensor frame, rad/s.
            accel_m_s2: specific force (acceleration minus gravity), sensor frame, m/s². A zero vector
                (free fall) skips the correction.
            dt: time since the previous sample, s (> 0); None for ``sample_period``.
        """
        w = _finite_vector(gyro_rad_s, 3, "gyro_rad_s", "rad/s, sensor frame")
        a = _finite_vector(accel_m_s2, 3, "accel_m_s2", "m/s^2, sensor frame")
        h = self.sample_period if dt is None else _positive(dt, "dt", "s")
        # Plain floats: this runs at the IMU rate inside simulation loops.
        qw, qx, qy, qz = (float(c) for c in self._q)
        wx, wy, wz = (float(c) for c in w)
        # Gyro flow, exact for a rate constant over the period: q ⊗ exp(½ ω h).
        rate = math.sqrt(wx * wx + wy * wy + wz * wz)
        if rate > 0.0:
            c, s = math.cos(0.5 * rate * h), math.sin(0.5 * rate * h) / rate
            ex, ey, ez = s * wx, s * wy, s * wz
            qw, qx, qy, qz = (
                qw * c - qx * ex - qy * ey - qz * ez,
                qw * ex + qx * c + qy * ez - qz * ey,
                qw * ey - qx * ez + qy * c + qz * ex,
                qw * ez + qx * ey - qy * ex + qz * c,
            )
        # Gradient step toward the accelerometer's up direction (report eqs. 25, 26, 34, 33):
        # f = Rᵀẑ − â, ∇f = Jᵀ f with J the Jacobian of Rᵀẑ with respect to [w, x, y, z].
        ax, ay, az = (float(c) for c in a)
        a_norm = math.sqrt(ax * ax + ay * ay + az * az)
        if self.beta > 0.0 and a_norm > 0.0:
            ax, ay, az = ax / a_norm, ay / a_norm, az / a_norm
            f1 = 2.0 * (qx * qz - qw * qy) - ax
            f2 = 2.0 * (qw * qx + qy * qz) - ay
            f3 = 1.0 - 2.0 * (qx * qx + qy * qy) - az
            gw = -2.0 * qy * f1 + 2.0 * qx * f2
            gx = 2.0 * qz * f1 + 2.0 * qw * f2 - 4.0 * qx * f3
            gy = -2.0 * qw * f1 + 2.0 * qz * f2 - 4.0 * qy * f3
            gz = 2.0 * qx * f1 + 2.0 * qy * f2
            g_norm = math.sqrt(gw * gw + gx * gx + gy * gy + gz * gz)
            if g_norm > 0.0:
                k = self.beta * h / g_norm
                qw, qx, qy, qz = qw - k * gw, qx - k * gx, qy - k * gy, qz - k * gz
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self._q = np.array([qw / n, qx / n, qy / n, qz / n])
        return self.quaternion
