"""State estimation from the robot's sensors, as in section VI of the paper, and a model of the IMU.

* :class:`~toolbox.estimation.imu.ImuNoise` / :class:`~toolbox.estimation.imu.ImuModel` (in
  :mod:`toolbox.estimation.imu`): the true angular velocity and specific force of the sensor turned
  into gyrometer and accelerometer samples, deterministically from a seed.
* :class:`TiltEstimator`: the paper's observer. The tilt angle ψ comes from Madgwick's filter [18]
  (:mod:`toolbox.estimation.madgwick`), the tilt rate ψ̇ directly from the gyrometers, and ψ̈ from a numerical
  derivative of the gyrometer rate behind a first-order low-pass filter. The tilt axis is the edge of
  the support triangle selected by :func:`toolbox.control.tilt_axis.select_tilt_axis` on the filter's up
  direction (:class:`AxisSelector`: the same rule on plain floats).
* :class:`PepperStateEstimator`: the whole state the controller sees on the PyBullet backend
  (:class:`~toolbox.plants.pybullet.plant.PybulletPlant`'s estimator): the tilt from the IMU through
  :class:`ImuModel` and :class:`TiltEstimator`, the base motion by wheel odometry, the upper body by
  direct kinematics of the joint encoders. Options in :class:`PepperEstimatorConfig`.

Frames: the sensor frame is taken aligned with the **base frame** (x forward, y left, z up when
standing on three wheels); the world frame has z up. Units SI (rad, rad/s, m/s², s, Hz). Only
:meth:`PepperStateEstimator.attach` looks at a simulated plant (its geometry and kinematics); the
filters take samples.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from toolbox.control.tilt_axis import tilt_axis_direction
from toolbox.control.types import PlantState
from toolbox.estimation.imu import (  # noqa: F401  (ImuNoise, ImuModel, ImuSample: re-exported)
    ImuModel,
    ImuNoise,
    ImuSample,
    _floats3,
    _real,
    _vector3,
)
from toolbox.estimation.madgwick import DEFAULT_BETA, MadgwickFilter, up_from_quaternion
from toolbox.exceptions import ConfigError
from toolbox.model.robot import Robot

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


def _low_pass_gain(cutoff_hz: float, dt: float) -> float:
    """Gain α of the first-order low-pass ``y += α (x − y)`` (backward-Euler discretisation of
    1/(τs + 1), τ = 1/(2π f_c)): α = Δt/(τ + Δt). Its delay at low frequency is τ exactly."""
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt / (tau + dt)


class AxisSelector:
    """:func:`~toolbox.control.tilt_axis.select_tilt_axis` on plain floats, for loops at the sensor or control
    rate (the same rule; the public function's input checks cost ~50 µs a call).

    Args:
        robot: the robot (its tilt axes' outward normals, base frame).
    """

    def __init__(self, robot: Robot):
        self.normals = {name: tuple(float(v) for v in robot.axis(name).normal) for name in robot.tilt_axes}

    def angle_about(self, axis: str, up: tuple[float, float, float]) -> float:
        """:func:`~toolbox.control.tilt_axis.tilt_angle_about` for a unit ``up`` (base frame)."""
        nx, ny = self.normals[axis]
        return math.atan2(-(nx * up[0] + ny * up[1]), up[2])

    def select(
        self, up: tuple[float, float, float], rate: tuple[float, float, float] | None, tolerance: float
    ) -> tuple[str | None, float]:
        """(axis, ψ) of ``select_tilt_axis(robot, up, rate, tolerance)``; ``up`` non-zero (normalised
        here), ``rate`` the angular velocity (rad/s, base frame) or None."""
        ux, uy, uz = up
        norm = math.sqrt(ux * ux + uy * uy + uz * uz)
        ux, uy, uz = ux / norm, uy / norm, uz / norm
        best, best_angle = None, -math.inf
        for name, (nx, ny) in self.normals.items():  # tilt_angle_about: atan2(−up·n, up·ẑ)
            angle = math.atan2(-(nx * ux + ny * uy), uz)
            if angle > best_angle:
                best, best_angle = name, angle
        psi = max(best_angle, 0.0)
        if psi > tolerance:
            return best, psi
        if rate is None:
            return None, 0.0
        wx, wy = rate[0], rate[1]
        fastest, fastest_rate = None, -math.inf
        for name, (nx, ny) in self.normals.items():  # tilt_rate_about: ω · (ẑ × n)
            value = -ny * wx + nx * wy
            if value > fastest_rate:
                fastest, fastest_rate = name, value
        return (fastest, 0.0) if fastest_rate > 0.0 else (None, 0.0)


# --------------------------------------------------------------------------------------------------
# IMU model
# --------------------------------------------------------------------------------------------------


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
    :func:`~toolbox.control.tilt_axis.select_tilt_axis` the edge and ψ from it. ψ̇ = ω·u is the measured
    angular velocity ω (optionally low-passed) along the edge direction u of
    :func:`~toolbox.control.tilt_axis.tilt_axis_direction`. ψ̈ = ω̇·u, with ω̇ the backward difference of the
    raw gyrometer vector low-passed at ``psi_ddot_cutoff_hz``: differentiating the vector, fixed in the
    base frame like u, keeps the filter state continuous when the selected edge changes.

    Args:
        robot: the robot (tilt axes in the base frame).
        beta: Madgwick gain β, rad/s (≥ 0); :data:`toolbox.estimation.madgwick.DEFAULT_BETA` = 0.033
        suggested.
        sample_period: nominal IMU period, s (> 0), the filter's default step; each step uses the
            difference of the times given to :meth:`update`.
        rate_filter_cutoff_hz: cutoff of a first-order low-pass filter on ω for ψ̇, Hz (> 0), or None
            (default) for the raw gyrometer, as in the paper (ψ̇ "directly measured").
        psi_ddot_cutoff_hz: cutoff of the low-pass filter on the differentiated rate, Hz (> 0);
            see :data:`DEFAULT_PSI_DDOT_CUTOFF_HZ`.
        angle_tolerance: ψ below which the base is taken as flat, rad (≥ 0); see
            :data:`DEFAULT_ANGLE_TOLERANCE` and :func:`~toolbox.control.tilt_axis.select_tilt_axis`.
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
            raise ValueError(f"robot must be a toolbox.model.robot.Robot, got {type(robot).__name__}")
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
        self._selector = AxisSelector(robot)
        self._directions_t = {name: tuple(u.tolist()) for name, u in self._directions.items()}
        self.reset()

    def reset(self) -> None:
        """Forget the past samples (the filter goes back to its initial orientation or re-aligns)."""
        self.filter.reset(self._initial_quaternion)
        self._t: float | None = None
        self._gyro_prev = (0.0, 0.0, 0.0)
        self._rate = (0.0, 0.0, 0.0)
        self._rate_dot = (0.0, 0.0, 0.0)

    def update(self, t: float, gyro: np.ndarray, accel: np.ndarray) -> TiltEstimate:
        """Process the IMU sample taken at time ``t`` (s, increasing between calls).

        Args:
            t: sample time, s.
            gyro: measured angular velocity of the base, base frame, rad/s.
            accel: measured specific force, base frame, m/s².
        """
        t = _real(t, "t", "(s)", lambda v: True)
        w = _floats3(gyro, "gyro", "rad/s, base frame")
        a = _floats3(accel, "accel", "m/s^2, base frame")
        return self._update(t, w, a)

    def _update(self, t: float, w: list[float], a: list[float]) -> TiltEstimate:
        """:meth:`update` on plain floats (the filters run at the IMU rate), inputs already checked."""
        wx, wy, wz = w
        if self._t is None:
            # The initial orientation is the one at the first sample: nothing to integrate yet.
            if self._initial_quaternion is None and a[0] * a[0] + a[1] * a[1] + a[2] * a[2] > 0.0:
                self.filter.align(a)
            self._rate = (wx, wy, wz)
            quaternion = self.filter.quaternion
        else:
            dt = t - self._t
            if not dt > 0.0:
                raise ValueError(f"t must increase between updates (s), got {t!r} after {self._t!r}")
            quaternion = self.filter.update(w, a, dt)
            if self.rate_filter_cutoff_hz is None:
                self._rate = (wx, wy, wz)
            else:
                k = _low_pass_gain(self.rate_filter_cutoff_hz, dt)
                self._rate = tuple(r + k * (x - r) for r, x in zip(self._rate, (wx, wy, wz), strict=True))
            k = _low_pass_gain(self.psi_ddot_cutoff_hz, dt)
            (d0, d1, d2), (p0, p1, p2) = self._rate_dot, self._gyro_prev
            self._rate_dot = (
                d0 + k * ((wx - p0) / dt - d0),
                d1 + k * ((wy - p1) / dt - d1),
                d2 + k * ((wz - p2) / dt - d2),
            )
        self._t = t
        self._gyro_prev = (wx, wy, wz)
        up = up_from_quaternion(quaternion.tolist())
        axis, psi = self._selector.select(up.tolist(), self._rate, self.angle_tolerance)
        if axis is None:
            psi_dot = psi_ddot = 0.0
        else:
            ux, uy, uz = self._directions_t[axis]
            (rx, ry, rz), (dx, dy, dz) = self._rate, self._rate_dot
            psi_dot = rx * ux + ry * uy + rz * uz
            psi_ddot = dx * ux + dy * uy + dz * uz
        return TiltEstimate(axis, psi, psi_dot, psi_ddot, quaternion, up)


# --------------------------------------------------------------------------------------------------
# The full state estimator of the PyBullet backend
# --------------------------------------------------------------------------------------------------

YAW_RATE_SOURCES = ("fused", "odometry", "gyro")


@dataclass(frozen=True)
class PepperEstimatorConfig:
    """Options of :class:`PepperStateEstimator` (SI units). The update period is the plant's
    ``estimator_period`` (10 ms by default), not an option here.

    Attributes:
        imu_noise: the IMU's errors and output rate; default :class:`ImuNoise` (MPU-6500 class after
            calibration, 100 Hz: one fresh sample per 10 ms update).
        seed: seed of the IMU noise (integer ≥ 0), default 0: runs are deterministic.
        beta: Madgwick gain β, rad/s (≥ 0), default :data:`toolbox.estimation.madgwick.DEFAULT_BETA` =
        0.033. The
            accelerometer pulls the estimated up at 2β rad/s at most toward its own up, which the base's
            accelerations (up to 4 m/s²: 0.4 rad of apparent tilt) and a tilt's lever arm move.
        accelerometer_compensation: True (default) to remove the base acceleration known from the
            odometry (its filtered derivative, horizontal in the world) from the specific force given to
            Madgwick's filter; in a 100 N push the ψ error then stays below 0.011 rad instead of 0.028.
        rate_filter_cutoff_hz: low-pass on the gyrometer for ψ̇, Hz (> 0), or None (default) for the raw
            gyrometer, as in the paper.
        psi_ddot_cutoff_hz: low-pass on the differentiated gyrometer for ψ̈, Hz (> 0), default
            :data:`DEFAULT_PSI_DDOT_CUTOFF_HZ` = 10 Hz.
        angle_tolerance: ψ below which the base is flat, rad (≥ 0), default
            :data:`DEFAULT_ANGLE_TOLERANCE` = 0.01 rad; above it, only the two wheels of the tilt edge
            are taken as on the ground (odometry and ``wheels_in_contact``).
        pivot_rate_threshold: below ``angle_tolerance``, a rotation rate about an edge above this
            (rad/s, ≥ 0; default 0.05, 15 σ of the default gyrometer noise) means the base pivots about
            that edge (lifting off, landing, rocking), and only its two wheels are used.
        yaw_rate_source: 'fused' (default): the odometry's ω_z while it agrees with the gyrometer's
            vertical rate ``up · ω`` within ``yaw_rate_tolerance`` (the bias of the gyrometer is then
            learnt), else the bias-corrected gyrometer (a wheel off the ground, at a touchdown's bounce,
            turns the odometry's ω_z wrong); 'odometry': the wheels' ω_z with three wheels down;
            'gyro': the gyrometer's vertical rate, uncorrected (its 2 mrad/s bias drifts the yaw). With
            two wheels down, the gyrometer's rate, bias-corrected for 'fused'.
        yaw_rate_tolerance: agreement of the odometry's and the gyrometer's yaw rates for 'fused',
            rad/s (≥ 0), default 0.02.
        gyro_bias_time_constant: time constant of the vertical gyrometer-bias estimate of 'fused', s
            (> 0), default 2 s.
        offset_velocity_cutoff_hz: low-pass on the differentiated upper-body offset c̄ − b̄ (world), Hz
            (> 0), default 25 Hz (τ = 6.4 ms, a third of a 20 ms control period).
        acceleration_cutoff_hz: low-pass on the differentiated base and upper-body velocities (the
            reported accelerations, which the controller does not use, and the accelerometer
            compensation), Hz (> 0), default 10 Hz.
        fallen_angle: estimated ψ beyond which the robot is reported fallen (latched until reset),
            rad, in (0, π/2]; None (default): the plant's ``fallen_angle``.
    """

    imu_noise: ImuNoise = field(default_factory=ImuNoise)
    seed: int = 0
    beta: float = DEFAULT_BETA
    rate_filter_cutoff_hz: float | None = None
    psi_ddot_cutoff_hz: float = DEFAULT_PSI_DDOT_CUTOFF_HZ
    angle_tolerance: float = DEFAULT_ANGLE_TOLERANCE
    yaw_rate_source: str = "fused"
    offset_velocity_cutoff_hz: float = 25.0
    acceleration_cutoff_hz: float = 10.0
    fallen_angle: float | None = None
    accelerometer_compensation: bool = True
    pivot_rate_threshold: float = 0.05
    yaw_rate_tolerance: float = 0.02
    gyro_bias_time_constant: float = 2.0

    def __post_init__(self) -> None:
        def bad(name: str, allowed: str) -> ConfigError:
            return ConfigError(f"PepperEstimatorConfig.{name} must be {allowed}, got {getattr(self, name)!r}")

        def real(name: str) -> float | None:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                return None
            return float(value)

        if not isinstance(self.accelerometer_compensation, bool):
            raise bad("accelerometer_compensation", "a bool")
        if not isinstance(self.imu_noise, ImuNoise):
            raise bad("imu_noise", "an ImuNoise")
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral) or self.seed < 0:
            raise bad("seed", "an integer >= 0")
        for name in ("beta", "angle_tolerance", "pivot_rate_threshold", "yaw_rate_tolerance"):
            value = real(name)
            if value is None or value < 0.0:
                raise bad(name, "a finite number >= 0")
        for name in ("psi_ddot_cutoff_hz", "offset_velocity_cutoff_hz", "acceleration_cutoff_hz"):
            value = real(name)
            if value is None or value <= 0.0:
                raise bad(name, "a finite number > 0 Hz")
        value = real("gyro_bias_time_constant")
        if value is None or value <= 0.0:
            raise bad("gyro_bias_time_constant", "a finite number > 0 s")
        if self.rate_filter_cutoff_hz is not None and not (real("rate_filter_cutoff_hz") or 0.0) > 0.0:
            raise bad("rate_filter_cutoff_hz", "a finite number > 0 Hz or None")
        if self.yaw_rate_source not in YAW_RATE_SOURCES:
            raise bad("yaw_rate_source", f"one of {list(YAW_RATE_SOURCES)}")
        if self.fallen_angle is not None:
            value = real("fallen_angle")
            if value is None or not 0.0 < value <= math.pi / 2:
                raise bad("fallen_angle", "in (0, pi/2] rad or None")


class PepperStateEstimator:
    """The state the controller sees on the PyBullet backend, from the robot's sensors only (section
    VI of the paper): the :class:`~toolbox.plants.pybullet.plant.StateEstimator` of
    :class:`~toolbox.plants.pybullet.plant.PybulletPlant`.

    Give it to the plant (``PybulletPlant(robot, config, estimator=PepperStateEstimator(robot))``): the
    plant calls :meth:`attach` once (its wheel geometry, update period and upper-body kinematics),
    :meth:`reset` and :meth:`initialize` at each reset (the initial pose: the odometry's origin), and
    :meth:`update` every ``estimator_period`` with its true IMU sample, joint encoders and wheel speeds.

    Each update (the order matters: the odometry uses the previous tilt estimate, the tilt filter the
    current odometry):

    1. **Contact state**: the two wheels of the estimated tilt edge when ψ̂ > ``angle_tolerance``, else
       those of the edge the gyrometer shows the base pivoting about (rate > ``pivot_rate_threshold``),
       else all three.
    2. **Base motion, wheel odometry**: the rolling speeds ``s_i = r·ω_i`` of those wheels, moved to
       their wheel centres (the pivot line while tilting: ``+ r (ω × up) · r_i`` with the gyrometer ω
       and the estimated up, zero on flat ground), solve ``r_i · (v + ω_z ẑ × p_i) = s_i`` in the base
       frame (``p_i`` the contact from the base CoM and ``r_i`` the rolling direction, of the plant's
       geometry): (v_x, v_y, ω_z) exactly with three wheels (3 × 3), (v_x, v_y) with two and ω_z from
       the gyrometer; ω_z per ``yaw_rate_source`` (default 'fused': the wheels' while they agree with
       the gyrometer, whose bias is then learnt, else the gyrometer). The yaw and the base position
       are integrated (trapezoidal rule) in the world: the "bar" base position b̄ is the ground motion.
    3. **Tilt**: the true IMU sample goes through :class:`ImuModel` (noise, bias, sample-and-hold at
       ``imu_noise.sample_rate``, seeded) and each fresh sample, only those, through
       :class:`TiltEstimator` (tilt axis and ψ from Madgwick's filter, ψ̇ from the gyrometer, ψ̈ by a
       filtered derivative), with the odometry's base acceleration removed from the accelerometer
       (``accelerometer_compensation``).
    4. **Upper body**: c̄ − b̄ by direct kinematics of the joint encoders (the plant's
       :meth:`~toolbox.plants.pybullet.plant.PybulletPlant.upper_body_offset`, the chain of its IK: the
       leg joints outside ``ik_joints`` are taken at the posture), turned into the world by the
       estimated yaw; its rate by a filtered backward difference.

    Accelerations are filtered backward differences of the velocities. ``cop`` is not measured (the
    base position is reported), ``push_force`` is unknown (zeros); ``fallen`` latches when ψ̂ >
    ``fallen_angle``.

    Measured on the PyBullet plant (default options, ``tests/test_pybullet_estimation.py``): standing
    and driving 1 m at 0.5 m/s, b̄ within 0.2 mm and 0.4 mm/s of the truth, c̄ within 0.6 mm, yaw
    within 1.2 mrad turning at 0.5 rad/s; while tilted by more than 0.02 rad in pushes, ψ within 0.013
    rad (the accelerometer bias alone is 0.005) and ψ̇ within 0.005 rad/s; in the closed-loop pushes of
    ``scenarios/`` b̄ within 5 mm, yaw within 2 mrad. Transients: at a touchdown the velocity is off by
    up to 0.15 m/s for one or two samples and c̄ − b̄ by ~5 mm (the knee, outside the IK chain, flexes).

    Args:
        robot: the robot (tilt axes: their wheels and directions).
        config: options; defaults to ``PepperEstimatorConfig()``.
    """

    def __init__(self, robot: Robot, config: PepperEstimatorConfig | None = None):
        if not isinstance(robot, Robot):
            raise ValueError(f"robot must be a toolbox.model.robot.Robot, got {type(robot).__name__}")
        if not isinstance(config, (PepperEstimatorConfig, type(None))):
            raise ValueError(f"config must be a PepperEstimatorConfig or None, got {config!r}")
        self.robot = robot
        self.config = cfg = config or PepperEstimatorConfig()
        self.imu = ImuModel(cfg.imu_noise, cfg.seed)
        self.tilt = TiltEstimator(
            robot,
            cfg.beta,
            cfg.imu_noise.sample_period,
            cfg.rate_filter_cutoff_hz,
            psi_ddot_cutoff_hz=cfg.psi_ddot_cutoff_hz,
            angle_tolerance=cfg.angle_tolerance,
        )
        self._axis_wheels = {name: robot.axis(name).wheels for name in robot.tilt_axes}
        self._normals = AxisSelector(robot).normals
        self._offset_of = None
        self.period: float | None = None
        self._initial = (0.0, 0.0, 0.0)  # x, y of b̄ and yaw at reset

    # ------------------------------------------------------------------------------------------
    # The plant's hooks
    # ------------------------------------------------------------------------------------------

    def attach(self, plant) -> None:
        """Take the plant's wheel geometry (contacts from the base CoM, rolling directions, radius),
        its upper-body direct kinematics and its update period (called once by the plant)."""
        g = plant.geometry
        self.period = float(plant.config.estimator_period)
        self.wheel_radius = float(g.wheel_radius)
        positions = g.wheel_positions_from_base_com()
        self.wheel_names = tuple(plant.robot.wheel_positions)
        if set(self.wheel_names) != set(self.robot.wheel_positions):
            raise ValueError(
                f"plant wheels {sorted(self.wheel_names)} differ from the estimator robot's "
                f"{sorted(self.robot.wheel_positions)}"
            )
        # rows r_i · (v_x, v_y, ω_z) of each wheel: (r_x, r_y, r · (ẑ × p))
        self._rows = {}
        self._rolling = {}
        for w in self.wheel_names:
            rx, ry = (float(v) for v in g.rolling_directions[w])
            px, py = (float(v) for v in positions[w])
            self._rows[w] = (rx, ry, -rx * py + ry * px)
            self._rolling[w] = (rx, ry)
        A = np.array([self._rows[w] for w in self.wheel_names])
        self._solve3 = np.linalg.pinv(A).tolist()  # least squares (A square and regular: its inverse)
        self._rolling_list = [self._rolling[w] for w in self.wheel_names]
        self._edge_rows = {
            name: tuple((self.wheel_names.index(w), self._rows[w][2]) for w in wheels)
            for name, wheels in self._axis_wheels.items()
        }
        self._solve2 = {}
        for name, (w1, w2) in self._axis_wheels.items():
            B = np.array([self._rows[w1][:2], self._rows[w2][:2]])
            self._solve2[name] = np.linalg.inv(B).tolist()
        self._offset_of = plant.upper_body_offset
        self._ik_joints = tuple(plant.config.ik_joints)
        self._fallen_angle = (
            float(plant.config.fallen_angle) if self.config.fallen_angle is None else self.config.fallen_angle
        )
        cfg = self.config
        self._gain_offset = _low_pass_gain(cfg.offset_velocity_cutoff_hz, self.period)
        self._gain_acc = _low_pass_gain(cfg.acceleration_cutoff_hz, self.period)
        self._gain_bias = min(1.0, self.period / cfg.gyro_bias_time_constant)
        rolling = np.array([self._rows[w][:2] for w in self.wheel_names])
        self._solve_v = np.linalg.pinv(rolling).tolist()  # (v_x, v_y) from 3 wheels given ω_z
        self._levers = [self._rows[w][2] for w in self.wheel_names]
        self.reset()

    def reset(self) -> None:
        """Forget everything measured (the IMU noise sequence restarts from the seed); the pose goes
        back to the one given to :meth:`initialize` (default: origin, yaw 0)."""
        self.imu.reset()
        self.tilt.reset()
        self._estimate: TiltEstimate | None = None
        self._t: float | None = None
        self._x, self._y, self._yaw = self._initial
        self._fallen = False
        self._yaw_bias = 0.0  # the gyrometer's vertical bias, learnt by 'fused'

    def initialize(self, initial) -> None:
        """Start the odometry at the pose of ``initial`` (a PlantState: the b̄ position and the yaw at
        reset, the robot's known starting point); called by the plant after :meth:`reset`."""
        self._initial = (float(initial.b[0, 0]), float(initial.b[1, 0]), float(initial.yaw))
        self._x, self._y, self._yaw = self._initial

    def update(self, t: float, imu_sample, joint_positions: dict, wheel_velocities: dict) -> PlantState:
        """The estimate at time ``t`` (s) from the plant's true IMU sample (gyrometer and specific force
        in the base frame), its joint encoders (rad) and wheel speeds (rad/s)."""
        if self._offset_of is None:
            raise RuntimeError("PepperStateEstimator.attach(plant) must be called first (the plant does it)")
        cfg = self.config
        t = _real(t, "t", "(s)", lambda v: True)
        w_true = _floats3(imu_sample.gyro, "imu_sample.gyro", "rad/s, base frame")
        f_true = _floats3(imu_sample.accel, "imu_sample.accel", "m/s^2, base frame")
        t_imu, gyro, accel, fresh = self.imu._measure(t, w_true, f_true)
        gx, gy, gz = gyro
        # 1. odometry, with the contact state and the up direction of the previous tilt estimate
        prev = self._estimate
        if prev is None:
            ux, uy, uz, axis = 0.0, 0.0, 1.0, None
        else:
            ux, uy, uz = prev.up_in_base.tolist()
            axis = prev.axis if prev.axis is not None and prev.psi > cfg.angle_tolerance else None
        if axis is None:  # rotating about an edge (lifting off, landing, bouncing): its wheels are down
            best = 0.0
            for name, (nx, ny) in self._normals.items():
                rate = -ny * gx + nx * gy  # ω · (ẑ × n)
                if abs(rate) > best:
                    best, pivot = abs(rate), name
            if best > cfg.pivot_rate_threshold:
                axis = pivot
        r = self.wheel_radius
        cx, cy = gy * uz - gz * uy, gz * ux - gx * uz  # (ω × up)_x, (ω × up)_y: the wheel centres' speed
        speeds = [  # wheel order of ``wheel_names``
            r * (float(wheel_velocities[w]) + rx * cx + ry * cy)
            for w, (rx, ry) in zip(self.wheel_names, self._rolling_list, strict=True)
        ]
        vertical_rate = ux * gx + uy * gy + uz * gz  # vertical component of ω
        gyro_yaw_rate = vertical_rate - self._yaw_bias
        if axis is None:  # three wheels: (v_x, v_y, ω_z) by least squares
            s0, s1, s2 = speeds
            (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._solve3
            vx, vy, wz = a0 * s0 + a1 * s1 + a2 * s2, b0 * s0 + b1 * s1 + b2 * s2, c0 * s0 + c1 * s1 + c2 * s2
            source = cfg.yaw_rate_source
            if source == "fused" and abs(wz - gyro_yaw_rate) <= cfg.yaw_rate_tolerance:
                self._yaw_bias += self._gain_bias * (vertical_rate - wz - self._yaw_bias)  # learn the bias
            elif source != "odometry":  # the gyrometer's rate, (v_x, v_y) by least squares given it
                wz = gyro_yaw_rate
                (p0, p1, p2), (q0, q1, q2) = self._solve_v
                (l0, l1, l2) = self._levers
                s0, s1, s2 = s0 - wz * l0, s1 - wz * l1, s2 - wz * l2
                vx, vy = p0 * s0 + p1 * s1 + p2 * s2, q0 * s0 + q1 * s1 + q2 * s2
            wheels = self.wheel_names
        else:  # two wheels on the ground, ω_z from the gyrometer
            wz = gyro_yaw_rate
            wheels = self._axis_wheels[axis]
            (i1, l1), (i2, l2) = self._edge_rows[axis]  # wheel index and lever r_i · (ẑ × p_i)
            s1, s2 = speeds[i1] - wz * l1, speeds[i2] - wz * l2
            (a11, a12), (a21, a22) = self._solve2[axis]
            vx, vy = a11 * s1 + a12 * s2, a21 * s1 + a22 * s2
        # 2. integrate the yaw and the position (world); upper body by direct kinematics
        ox, oy = self._offset_of([joint_positions[j] for j in self._ik_joints]).tolist()
        first = self._t is None
        dt = 0.0 if first else t - self._t
        if not first and not dt > 0.0:
            raise ValueError(f"t must increase between updates (s), got {t!r} after {self._t!r}")
        yaw = self._yaw if first else self._yaw + 0.5 * (self._wz + wz) * dt
        cs, sn = math.cos(yaw), math.sin(yaw)
        v = (cs * vx - sn * vy, sn * vx + cs * vy)
        off = (cs * ox - sn * oy, sn * ox + cs * oy)
        if first:
            self._off_rate = self._acc_b = self._acc_c = (0.0, 0.0)
            vc = v
        else:
            self._x += 0.5 * (self._v[0] + v[0]) * dt
            self._y += 0.5 * (self._v[1] + v[1]) * dt
            nominal = abs(dt - self.period) < 1e-9
            k = self._gain_offset if nominal else _low_pass_gain(cfg.offset_velocity_cutoff_hz, dt)
            ka = self._gain_acc if nominal else _low_pass_gain(cfg.acceleration_cutoff_hz, dt)
            ro, ab, ac, v0, vc0, off0 = self._off_rate, self._acc_b, self._acc_c, self._v, self._vc, self._off
            ro = self._off_rate = (
                ro[0] + k * ((off[0] - off0[0]) / dt - ro[0]),
                ro[1] + k * ((off[1] - off0[1]) / dt - ro[1]),
            )
            vc = (v[0] + ro[0], v[1] + ro[1])
            self._acc_b = (
                ab[0] + ka * ((v[0] - v0[0]) / dt - ab[0]),
                ab[1] + ka * ((v[1] - v0[1]) / dt - ab[1]),
            )
            self._acc_c = (
                ac[0] + ka * ((vc[0] - vc0[0]) / dt - ac[0]),
                ac[1] + ka * ((vc[1] - vc0[1]) / dt - ac[1]),
            )
        self._t, self._yaw, self._wz, self._v, self._vc, self._off = t, yaw, wz, v, vc, off
        # 3. tilt: each fresh IMU sample through the Madgwick filter (the base acceleration removed)
        if fresh or prev is None:
            if cfg.accelerometer_compensation:
                axw, ayw = self._acc_b
                ax, ay = cs * axw + sn * ayw, -sn * axw + cs * ayw  # base frame
                along = ax * ux + ay * uy  # keep the part perpendicular to up: horizontal in the world
                accel = (accel[0] - ax + along * ux, accel[1] - ay + along * uy, accel[2] + along * uz)
            self._estimate = self.tilt._update(t_imu, list(gyro), list(accel))
        est = self._estimate
        if est.psi > self._fallen_angle:
            self._fallen = True
        bx, by = self._x, self._y
        acc_b, acc_c = self._acc_b, self._acc_c
        return PlantState(
            t=t,
            b=np.array([[bx, v[0], acc_b[0]], [by, v[1], acc_b[1]]]),
            c=np.array([[bx + off[0], vc[0], acc_c[0]], [by + off[1], vc[1], acc_c[1]]]),
            yaw=yaw,
            yaw_rate=wz,
            tilt_axis=est.axis,
            psi=est.psi,
            psi_dot=est.psi_dot,
            psi_ddot=est.psi_ddot,
            wheels_in_contact=tuple(wheels),
            cop=np.array([bx, by]),
            push_force=np.zeros(3),
            fallen=self._fallen,
        )
