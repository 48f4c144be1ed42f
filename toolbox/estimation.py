"""Tilt state from the base IMU, as in section VI of the paper, and a model of the IMU itself.

* :class:`ImuNoise` / :class:`ImuModel`: turn the true angular velocity and specific force of the
  sensor into gyrometer and accelerometer samples (white noise, constant bias, sample-and-hold at the
  sensor rate), deterministically from a seed.
* :class:`TiltEstimator`: the paper's observer. The tilt angle ψ comes from Madgwick's filter [18]
  (:mod:`toolbox.madgwick`), the tilt rate ψ̇ directly from the gyrometers, and ψ̈ from a numerical
  derivative of the gyrometer rate behind a first-order low-pass filter. The tilt axis is the edge of
  the support triangle selected by :func:`toolbox.tilt_axis.select_tilt_axis` on the filter's up
  direction. The CoMs are not estimated here (direct kinematics, in the simulation backend).

Frames: the sensor frame is taken aligned with the **base frame** (x forward, y left, z up when
standing on three wheels); the world frame has z up. Units SI (rad, rad/s, m/s², s, Hz). Nothing
here depends on a simulator: a backend feeds :meth:`TiltEstimator.update` with its IMU samples.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from .madgwick import MadgwickFilter
from .robot import Robot
from .tilt_axis import select_tilt_axis, tilt_axis_direction

DEFAULT_PSI_DDOT_CUTOFF_HZ = 10.0
"""Cutoff of the first-order low-pass filter on the differentiated gyrometer rate, Hz.

Its time constant τ = 1/(2π·10 Hz) ≈ 16 ms delays ψ̈ by about τ + Δt/2 (21 ms at 100 Hz), about
one 20 ms control period, and leaves a 1.5 Hz tilt's ψ̈ amplitude at 99 %. With the default
:class:`ImuNoise` at 100 Hz the raw difference has a noise of √2·σ_gyro/Δt ≈ 0.25 rad/s² (std), the
filtered one σ_gyro·α/Δt·√(2/(2 − α)) ≈ 0.075 rad/s² (α = Δt/(τ + Δt)), to compare with the few
rad/s² of a tilt."""

DEFAULT_ANGLE_TOLERANCE = 0.01
"""Tilt angle below which the base is taken as flat by the axis selection, rad (0.57°).

Above the estimator's floor on a flat base: the horizontal accelerometer bias over g (≈ 0.005 rad
for the default :class:`ImuNoise`) plus the filter's 2β·Δt chatter."""


def _real(value: object, name: str, allowed: str, ok) -> float:
    if not (isinstance(value, numbers.Real) and math.isfinite(float(value)) and ok(float(value))):
        raise ValueError(f"{name} must be a finite number {allowed}, got {value!r}")
    return float(value)


def _vector3(value: object, name: str, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite 3-vector ({what}), got {value!r}")
    return v


def _low_pass_gain(cutoff_hz: float, dt: float) -> float:
    """Gain α of the first-order low-pass ``y += α (x − y)`` (backward-Euler discretisation of
    1/(τs + 1), τ = 1/(2π f_c)): α = Δt/(τ + Δt). Its delay at low frequency is τ exactly."""
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt / (tau + dt)


# --------------------------------------------------------------------------------------------------
# IMU model
# --------------------------------------------------------------------------------------------------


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
    """One reading of the IMU.

    Attributes:
        t: time the reading was taken, s.
        gyro: measured angular velocity, sensor frame, rad/s.
        accel: measured specific force, sensor frame, m/s².
        fresh: True if the sensor produced this reading at this call, False if it is the previous one
            held because no sensor tick has passed since.
    """

    t: float
    gyro: np.ndarray
    accel: np.ndarray
    fresh: bool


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
        self._t0: float | None = None
        self._t_last: float | None = None
        self._next_tick = 0
        self._last: ImuSample | None = None

    def measure(self, t: float, angular_velocity: np.ndarray, specific_force: np.ndarray) -> ImuSample:
        """The reading at time ``t`` (s, non-decreasing between calls) for the true angular velocity
        (rad/s) and specific force (acceleration minus gravity, m/s²), both in the sensor frame."""
        t = _real(t, "t", "(s)", lambda v: True)
        if self._t_last is not None and t < self._t_last:
            raise ValueError(f"t must not decrease between calls (s), got {t!r} after {self._t_last!r}")
        w = _vector3(angular_velocity, "angular_velocity", "rad/s, sensor frame")
        f = _vector3(specific_force, "specific_force", "m/s^2, sensor frame")
        self._t_last = t
        if self._t0 is None:
            self._t0 = t
        period = self.noise.sample_period
        if self._last is not None and t < self._t0 + (self._next_tick - 1e-9) * period:
            held = self._last
            return ImuSample(held.t, held.gyro.copy(), held.accel.copy(), fresh=False)
        n = self.noise
        gyro = w + np.asarray(n.gyro_bias) + n.gyro_noise_std * self._rng.standard_normal(3)
        accel = f + np.asarray(n.accel_bias) + n.accel_noise_std * self._rng.standard_normal(3)
        self._next_tick = math.floor((t - self._t0) / period + 1e-9) + 1
        self._last = ImuSample(t, gyro, accel, fresh=True)
        return ImuSample(t, gyro.copy(), accel.copy(), fresh=True)


# --------------------------------------------------------------------------------------------------
# Tilt estimator
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TiltEstimate:
    """The observed tilt state at one IMU sample.

    Attributes:
        axis: 'front', 'left', 'right', or None when the base is flat and not starting to tilt.
        psi: tilt angle about ``axis``, rad (≥ 0; 0.0 when ``axis`` is None or the base is flat).
        psi_dot: tilt rate about ``axis`` from the gyrometer, rad/s (0.0 when ``axis`` is None).
        psi_ddot: tilt acceleration about ``axis``, rad/s² (0.0 when ``axis`` is None).
        quaternion: Madgwick estimate ``[w, x, y, z]`` of the base (sensor) frame in the world frame.
        up_in_base: estimated world up (unit vector) in the base frame.
    """

    axis: str | None
    psi: float
    psi_dot: float
    psi_ddot: float
    quaternion: np.ndarray
    up_in_base: np.ndarray


class TiltEstimator:
    """Tilt axis, ψ, ψ̇ and ψ̈ from base-IMU samples (the observer of section VI).

    Per sample: Madgwick's filter gives the world up in the base frame, and
    :func:`~toolbox.tilt_axis.select_tilt_axis` the edge and ψ from it. ψ̇ = ω·u is the measured
    angular velocity ω (optionally low-passed) along the edge direction u of
    :func:`~toolbox.tilt_axis.tilt_axis_direction`. ψ̈ = ω̇·u, with ω̇ the backward difference of the
    raw gyrometer vector low-passed at ``psi_ddot_cutoff_hz``: differentiating the vector, fixed in the
    base frame like u, keeps the filter state continuous when the selected edge changes.

    Args:
        robot: the robot (tilt axes in the base frame).
        beta: Madgwick gain β, rad/s (≥ 0); :data:`toolbox.madgwick.DEFAULT_BETA` = 0.033 suggested.
        sample_period: nominal IMU period, s (> 0), the filter's default step; each step uses the
            difference of the times given to :meth:`update`.
        rate_filter_cutoff_hz: cutoff of a first-order low-pass filter on ω for ψ̇, Hz (> 0), or None
            (default) for the raw gyrometer, as in the paper (ψ̇ "directly measured").
        psi_ddot_cutoff_hz: cutoff of the low-pass filter on the differentiated rate, Hz (> 0);
            see :data:`DEFAULT_PSI_DDOT_CUTOFF_HZ`.
        angle_tolerance: ψ below which the base is taken as flat, rad (≥ 0); see
            :data:`DEFAULT_ANGLE_TOLERANCE` and :func:`~toolbox.tilt_axis.select_tilt_axis`.
        initial_quaternion: orientation ``[w, x, y, z]`` of the base in the world at the first sample;
            None (default) aligns the filter on the first accelerometer sample (robot at rest).

    Call :meth:`update` once per fresh IMU sample (``ImuSample.fresh``): a held sample repeated at a
    faster loop rate would read as a zero-then-jump rate in the derivative.
    """

    def __init__(
        self,
        robot: Robot,
        beta: float,
        sample_period: float,
        rate_filter_cutoff_hz: float | None = None,
        *,
        psi_ddot_cutoff_hz: float = DEFAULT_PSI_DDOT_CUTOFF_HZ,
        angle_tolerance: float = DEFAULT_ANGLE_TOLERANCE,
        initial_quaternion: np.ndarray | None = None,
    ):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot must be a toolbox.robot.Robot, got {type(robot).__name__}")
        self.robot = robot
        self.filter = MadgwickFilter(beta, sample_period, initial_quaternion)
        self.sample_period = self.filter.sample_period
        if rate_filter_cutoff_hz is not None:
            _real(rate_filter_cutoff_hz, "rate_filter_cutoff_hz", "> 0 Hz (or None)", lambda v: v > 0.0)
        self.rate_filter_cutoff_hz = None if rate_filter_cutoff_hz is None else float(rate_filter_cutoff_hz)
        self.psi_ddot_cutoff_hz = _real(psi_ddot_cutoff_hz, "psi_ddot_cutoff_hz", "> 0 Hz", lambda v: v > 0.0)
        self.angle_tolerance = _real(angle_tolerance, "angle_tolerance", ">= 0 rad", lambda v: v >= 0.0)
        self._initial_quaternion = None if initial_quaternion is None else self.filter.quaternion
        self._directions = {name: tilt_axis_direction(robot, name) for name in robot.tilt_axes}
        self.reset()

    def reset(self) -> None:
        """Forget the past samples (the filter goes back to its initial orientation or re-aligns)."""
        self.filter.reset(self._initial_quaternion)
        self._t: float | None = None
        self._gyro_prev: np.ndarray | None = None
        self._rate = np.zeros(3)
        self._rate_dot = np.zeros(3)

    def update(self, t: float, gyro: np.ndarray, accel: np.ndarray) -> TiltEstimate:
        """Process the IMU sample taken at time ``t`` (s, increasing between calls).

        Args:
            t: sample time, s.
            gyro: measured angular velocity of the base, base frame, rad/s.
            accel: measured specific force, base frame, m/s².
        """
        t = _real(t, "t", "(s)", lambda v: True)
        w = _vector3(gyro, "gyro", "rad/s, base frame")
        a = _vector3(accel, "accel", "m/s^2, base frame")
        if self._t is None:
            # The initial orientation is the one at the first sample: nothing to integrate yet.
            if self._initial_quaternion is None and np.linalg.norm(a) > 0.0:
                self.filter.align(a)
            self._rate = w.copy()
        else:
            dt = t - self._t
            if not dt > 0.0:
                raise ValueError(f"t must increase between updates (s), got {t!r} after {self._t!r}")
            self.filter.update(w, a, dt)
            if self.rate_filter_cutoff_hz is None:
                self._rate = w.copy()
            else:
                self._rate = self._rate + _low_pass_gain(self.rate_filter_cutoff_hz, dt) * (w - self._rate)
            raw_dot = (w - self._gyro_prev) / dt
            self._rate_dot = self._rate_dot + _low_pass_gain(self.psi_ddot_cutoff_hz, dt) * (
                raw_dot - self._rate_dot
            )
        self._t = t
        self._gyro_prev = w.copy()
        up = self.filter.up_in_sensor_frame()
        sel = select_tilt_axis(self.robot, up, self._rate, self.angle_tolerance)
        if sel.axis is None:
            psi_dot = psi_ddot = 0.0
        else:
            u = self._directions[sel.axis]
            psi_dot = float(self._rate @ u)
            psi_ddot = float(self._rate_dot @ u)
        return TiltEstimate(sel.axis, sel.psi, psi_dot, psi_ddot, self.filter.quaternion, up)
