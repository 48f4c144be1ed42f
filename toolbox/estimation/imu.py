"""A model of the robot's IMU: noise and bias of the gyrometers and accelerometers, and the sample.

:class:`ImuNoise` / :class:`ImuModel` turn the true angular velocity and specific force of the sensor
into gyrometer and accelerometer samples (:class:`ImuSample`: white noise, constant bias,
sample-and-hold at the sensor rate), deterministically from a seed. Sensor frame = base frame axes,
SI units. The argument checks shared with :mod:`toolbox.estimation.estimator` live here too.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np


def _real(value: object, name: str, allowed: str, ok) -> float:
    if type(value) is float and math.isfinite(value) and ok(value):  # the common case, fast
        return value
    if not (isinstance(value, numbers.Real) and math.isfinite(float(value)) and ok(float(value))):
        raise ValueError(f"{name} must be a finite number {allowed}, got {value!r}")
    return float(value)


def _vector3(value: object, name: str, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,):
        raise ValueError(f"{name} must be a finite 3-vector ({what}), got {value!r}")
    x, y, z = v.tolist()  # plain floats: math.isfinite is ~10x cheaper than np.all(np.isfinite(v))
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be a finite 3-vector ({what}), got {value!r}")
    return v


def _floats3(value: object, name: str, what: str) -> list[float]:
    """:func:`_vector3` as a list of plain floats."""
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,):
        raise ValueError(f"{name} must be a finite 3-vector ({what}), got {value!r}")
    out = v.tolist()
    x, y, z = out
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be a finite 3-vector ({what}), got {value!r}")
    return out



@dataclass(frozen=True)
class ImuNoise:
    """Errors of a MEMS IMU (white noise and a constant bias per axis), sensor frame.

    The defaults are those of a consumer-grade MEMS IMU of the MPU-6500 class after a turn-on
    calibration (Pepper's own sensor is not documented):

    Attributes:
        gyro_noise_density: gyrometer white-noise density, rad/s/√Hz (default 1.75e-4 = 0.01 °/s/√Hz).
        gyro_bias: residual gyrometer bias, rad/s, 3-vector (default ≈ 0.1 °/s per axis).
        accel_noise_density: accelerometer white-noise density, m/s²/√Hz (default 2.9e-3 = 300 µg/√Hz).
        accel_bias: residual accelerometer bias, m/s², 3-vector (default ≤ 5 mg per axis; a horizontal
            bias b tilts the estimated up by ≈ b/g rad, 0.005 rad here).
        sample_rate: sensor output rate, Hz (default 100 Hz, a 10 ms device cycle).

    A sample's noise is the density over the sampling interval, ``σ = density · √(sample_rate)``
    (continuous white noise averaged over 1/sample_rate): :attr:`gyro_noise_std`,
    :attr:`accel_noise_std`.
    """

    gyro_noise_density: float = 1.75e-4
    gyro_bias: tuple[float, float, float] = (1.5e-3, -1.0e-3, 2.0e-3)
    accel_noise_density: float = 2.9e-3
    accel_bias: tuple[float, float, float] = (0.04, -0.03, 0.05)
    sample_rate: float = 100.0

    def __post_init__(self) -> None:
        for name in ("gyro_noise_density", "accel_noise_density"):
            unit = "rad/s/sqrt(Hz)" if name.startswith("gyro") else "m/s^2/sqrt(Hz)"
            _real(getattr(self, name), name, f">= 0 {unit}", lambda v: v >= 0.0)
        _real(self.sample_rate, "sample_rate", "> 0 Hz", lambda v: v > 0.0)
        for name, unit in (("gyro_bias", "rad/s"), ("accel_bias", "m/s^2")):
            bias = _vector3(getattr(self, name), name, f"{unit}, sensor frame")
            object.__setattr__(self, name, tuple(float(b) for b in bias))

    @property
    def gyro_noise_std(self) -> float:
        """Standard deviation of the gyrometer noise of one sample, rad/s."""
        return self.gyro_noise_density * math.sqrt(self.sample_rate)

    @property
    def accel_noise_std(self) -> float:
        """Standard deviation of the accelerometer noise of one sample, m/s²."""
        return self.accel_noise_density * math.sqrt(self.sample_rate)

    @property
    def sample_period(self) -> float:
        """Time between two sensor samples, s."""
        return 1.0 / self.sample_rate


@dataclass(frozen=True)
class ImuSample:
    """One reading of the IMU (of :class:`ImuModel`, with noise; or the plant's true sensor values,
    :meth:`toolbox.plants.pybullet.plant.PybulletPlant.imu_sample`), in the sensor frame (the axes of
    the base frame).

    Attributes:
        t: time the reading was taken, s.
        gyro: angular velocity, rad/s (3,).
        accel: specific force, m/s² (3,): acceleration of the sensor point minus gravity (+g up when
            standing still).
        fresh: True if the sensor produced this reading at this call, False if it is the previous one
            held because no sensor tick has passed since (always True for the plant's true values).
    """

    t: float
    gyro: np.ndarray
    accel: np.ndarray
    fresh: bool = True


class ImuModel:
    """A gyrometer and accelerometer triad sampled at ``noise.sample_rate``.

    Each sensor tick draws white noise (``noise.gyro_noise_std``, ``noise.accel_noise_std``) from a
    generator seeded with ``seed`` and adds the constant biases, so the sequence of readings depends
    only on the seed and the true inputs. Ticks are every 1/sample_rate from the first call; a call
    before the next tick returns the last reading again (``fresh=False``). A caller stepping slower
    than the sensor gets one reading per call.

    Args:
        noise: the sensor's errors and rate.
        seed: seed of the noise generator (any non-negative integer).
    """

    def __init__(self, noise: ImuNoise | None = None, seed: int = 0):
        if not isinstance(noise, (ImuNoise, type(None))):
            raise ValueError(f"noise must be an ImuNoise or None, got {noise!r}")
        if not (isinstance(seed, numbers.Integral) and seed >= 0):
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.noise = noise if noise is not None else ImuNoise()
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        """Restart the noise sequence and the tick clock."""
        self._rng = np.random.default_rng(self.seed)
        self._noise: list[float] = []  # standard normals drawn ahead: gyro x, y, z then accel x, y, z
        self._noise_next = 0
        self._t0: float | None = None
        self._t_last: float | None = None
        self._next_tick = 0
        self._last: tuple | None = None  # (t, gyro, accel) of the last sensor tick
        n = self.noise
        self._gyro_bias, self._accel_bias = n.gyro_bias, n.accel_bias
        self._gyro_std, self._accel_std, self._period = n.gyro_noise_std, n.accel_noise_std, n.sample_period

    def measure(self, t: float, angular_velocity: np.ndarray, specific_force: np.ndarray) -> ImuSample:
        """The reading at time ``t`` (s, non-decreasing between calls) for the true angular velocity
        (rad/s) and specific force (acceleration minus gravity, m/s²), both in the sensor frame."""
        t = _real(t, "t", "(s)", lambda v: True)
        w = _floats3(angular_velocity, "angular_velocity", "rad/s, sensor frame")
        f = _floats3(specific_force, "specific_force", "m/s^2, sensor frame")
        t_sample, gyro, accel, fresh = self._measure(t, w, f)
        return ImuSample(t_sample, np.array(gyro), np.array(accel), fresh=fresh)

    def _measure(self, t: float, w: list[float], f: list[float]) -> tuple[float, tuple, tuple, bool]:
        """:meth:`measure` on plain floats, inputs already checked: (sample time, gyro, accel, fresh)."""
        if self._t_last is not None and t < self._t_last:
            raise ValueError(f"t must not decrease between calls (s), got {t!r} after {self._t_last!r}")
        self._t_last = t
        if self._t0 is None:
            self._t0 = t
        period = self._period
        if self._last is not None and t < self._t0 + (self._next_tick - 1e-9) * period:
            return (*self._last, False)
        k = self._noise_next
        if k + 6 > len(self._noise):  # the generator's sequence, drawn in blocks (the same numbers)
            self._noise, k = self._noise[k:] + self._rng.standard_normal(6 * 128).tolist(), 0
        self._noise_next = k + 6
        n0, n1, n2, m0, m1, m2 = self._noise[k : k + 6]
        (b0, b1, b2), s = self._gyro_bias, self._gyro_std
        gyro = (w[0] + b0 + s * n0, w[1] + b1 + s * n1, w[2] + b2 + s * n2)
        (b0, b1, b2), s = self._accel_bias, self._accel_std
        accel = (f[0] + b0 + s * m0, f[1] + b1 + s * m1, f[2] + b2 + s * m2)
        self._next_tick = math.floor((t - self._t0) / period + 1e-9) + 1
        self._last = (t, gyro, accel)
        return t, gyro, accel, True
