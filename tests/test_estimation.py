"""IMU model and tilt estimator against synthetic motions computed independently.

A synthetic tilt about an edge of the support triangle: the base rotates by ψ(t) about the edge line
(direction u = ẑ × n from the edge's outward normal n, through the two wheel contacts), so the true
body rate is ψ̇ u and the IMU, at r from the edge (base frame), measures the specific force
Rᵀ g ẑ + ψ̈ u × r + ψ̇² u × (u × r). The profile ψ = A (1 − cos Ω t) starts from rest on three wheels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from toolbox.control.tilt_axis import select_tilt_axis, tilt_angle_about
from toolbox.estimation.estimator import (
    DEFAULT_ANGLE_TOLERANCE,
    DEFAULT_PSI_DDOT_CUTOFF_HZ,
    AxisSelector,
    ImuModel,
    ImuNoise,
    TiltEstimate,
    TiltEstimator,
)
from toolbox.estimation.madgwick import DEFAULT_BETA

G = 9.81
RATE = 100.0
DT = 1.0 / RATE
IMU_IN_BASE = np.array([0.0147, -0.0017, 0.07])  # m, Pepper's base IMU about 7 cm above the ground
AXES = ("front", "left", "right")


def angle_between(u: np.ndarray, v: np.ndarray) -> float:
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    return float(np.arctan2(np.linalg.norm(np.cross(u, v)), u @ v))


# ------------------------------------------------------------------------------------------------
# ImuNoise, ImuModel
# ------------------------------------------------------------------------------------------------


def test_noise_defaults_and_per_sample_std():
    n = ImuNoise()
    assert n.gyro_noise_std == pytest.approx(n.gyro_noise_density * math.sqrt(n.sample_rate))
    assert n.accel_noise_std == pytest.approx(n.accel_noise_density * math.sqrt(n.sample_rate))
    assert n.sample_period == pytest.approx(1.0 / n.sample_rate)
    # MEMS orders of magnitude: ~0.1 deg/s gyro noise per sample, a few 10 mg accel noise and bias.
    assert 1e-4 < n.gyro_noise_std < 1e-2
    assert 1e-3 < n.accel_noise_std < 0.1
    assert max(abs(b) for b in n.gyro_bias) < math.radians(1.0)
    assert max(abs(b) for b in n.accel_bias) < 0.1 * G
    assert ImuNoise(gyro_bias=np.array([1.0, 2.0, 3.0])).gyro_bias == (1.0, 2.0, 3.0)


def test_imu_model_statistics_and_determinism():
    noise = ImuNoise()
    w_true, f_true = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.0, G])
    samples = [ImuModel(noise, seed=4).measure(0.0, w_true, f_true)]
    imu = ImuModel(noise, seed=4)
    gyro, accel = [], []
    for k in range(4000):
        s = imu.measure(k * DT, w_true, f_true)
        assert s.fresh
        gyro.append(s.gyro - w_true)
        accel.append(s.accel - f_true)
    gyro, accel = np.array(gyro), np.array(accel)
    np.testing.assert_array_equal(samples[0].gyro, gyro[0] + w_true)  # same seed, same sequence
    n = len(gyro)
    np.testing.assert_allclose(
        gyro.mean(axis=0), noise.gyro_bias, atol=4 * noise.gyro_noise_std / math.sqrt(n)
    )
    np.testing.assert_allclose(
        accel.mean(axis=0), noise.accel_bias, atol=4 * noise.accel_noise_std / math.sqrt(n)
    )
    np.testing.assert_allclose(gyro.std(axis=0), noise.gyro_noise_std, rtol=0.06)
    np.testing.assert_allclose(accel.std(axis=0), noise.accel_noise_std, rtol=0.06)
    other = ImuModel(noise, seed=5).measure(0.0, w_true, f_true)
    assert not np.allclose(other.gyro, samples[0].gyro)


def test_imu_model_holds_between_ticks():
    imu = ImuModel(ImuNoise(sample_rate=100.0), seed=1)
    fresh_times = []
    last = None
    for k in range(101):  # caller at 1 kHz for 0.1 s
        t = 1.0 + k * 1e-3
        s = imu.measure(t, np.array([0.0, 0.0, k]), np.array([0.0, 0.0, G]))
        if s.fresh:
            fresh_times.append(t)
            assert s.gyro[2] == pytest.approx(k, abs=0.1)  # the truth at that call
        else:
            np.testing.assert_array_equal(s.gyro, last.gyro)
            assert s.t == last.t
        last = s
    np.testing.assert_allclose(np.diff(fresh_times), 0.01, atol=1e-9)
    assert len(fresh_times) == 11
    slow = ImuModel(ImuNoise(sample_rate=100.0), seed=1)  # caller slower than the sensor
    assert all(slow.measure(0.05 * k, np.zeros(3), np.zeros(3)).fresh for k in range(5))


# ------------------------------------------------------------------------------------------------
# Static tilt with noise and bias
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_noisy_static_tilt_error_bounded_by_the_accelerometer_bias(seed, robot):
    """Fixed tilted base (up to ~0.35 rad), default ImuNoise, 10 s. The accelerometer bias b tilts the
    measured up by the floor φ_b = ∠(g·up, g·up + b) ≈ 0.006 rad (computed here from b): the error
    averages to φ_b (within 1 mrad over the last 5 s) and never exceeds φ_b + 6 mrad (measured ≤ φ_b +
    5 mrad, the worst being the one-sample alignment at start, σ_a/g ≈ 3 mrad per axis)."""
    noise = ImuNoise()
    rot = Rotation.from_euler("zyx", [1.0 * seed, 0.3 * math.sin(seed + 1), 0.2 * math.cos(seed)])
    up = rot.inv().apply([0.0, 0.0, 1.0])
    floor = angle_between(up, G * up + np.array(noise.accel_bias))
    imu = ImuModel(noise, seed=seed)
    est = TiltEstimator(robot, DEFAULT_BETA, DT)
    errors = []
    for k in range(1001):
        s = imu.measure(k * DT, np.zeros(3), G * up)
        e = est.update(s.t, s.gyro, s.accel)
        errors.append(angle_between(e.up_in_base, up))
    errors = np.array(errors)
    assert 0.004 < floor < 0.008
    assert errors.max() <= floor + 0.006
    assert abs(errors[500:].mean() - floor) < 1e-3


def test_flat_robot_at_rest_reports_no_tilt_angle(robot):
    """Noise floor below DEFAULT_ANGLE_TOLERANCE: a resting robot reads ψ = 0 once the one-sample
    alignment error (up to ≈ 0.01 rad with σ_a/g ≈ 3 mrad per axis plus the bias) has been corrected
    at 2β rad/s, i.e. after 0.2 s."""
    imu = ImuModel(ImuNoise(), seed=2)
    est = TiltEstimator(robot, DEFAULT_BETA, DT)
    for k in range(500):
        s = imu.measure(k * DT, np.zeros(3), np.array([0.0, 0.0, G]))
        e = est.update(s.t, s.gyro, s.accel)
        assert e.psi == 0.0 or k < 20
        assert abs(e.psi_dot) < 5 * ImuNoise().gyro_noise_std + np.linalg.norm(ImuNoise().gyro_bias)


# ------------------------------------------------------------------------------------------------
# Synthetic tilt about each edge
# ------------------------------------------------------------------------------------------------

AMPLITUDE = 0.05  # rad: ψ from 0 to 0.1 rad
FREQUENCY = 1.5  # Hz: ψ̈ amplitude A Ω² = 4.4 rad/s²
OMEGA = 2.0 * math.pi * FREQUENCY


def synthetic_tilt(robot, name: str, noise: ImuNoise | None, lever: bool, seed: int = 0, **kwargs):
    """Run the estimator on 0.3 s at rest then two periods of ψ = A (1 − cos Ω t) about edge ``name``.

    Returns arrays t, true ψ, ψ̇, ψ̈, and the list of estimates."""
    n = np.array([*robot.axis(name).normal, 0.0])
    u = np.cross([0.0, 0.0, 1.0], n)  # positive rotation about u leans toward n
    w1, w2 = robot.axis(name).wheels
    p1 = np.array([*robot.wheel_positions[w1], 0.0])
    p2 = np.array([*robot.wheel_positions[w2], 0.0])
    assert abs((p2 - p1) @ n) < 1e-12  # u is the edge direction
    r = IMU_IN_BASE - p1 if lever else np.zeros(3)  # from a point of the edge to the IMU, base frame
    imu = ImuModel(noise, seed) if noise is not None else None
    est = TiltEstimator(robot, DEFAULT_BETA, DT, **kwargs)
    rows, estimates = [], []
    for i in range(-30, int(round(2 * RATE / FREQUENCY)) + 1):
        t = i * DT
        if t < 0.0:
            psi = psi_d = psi_dd = 0.0
        else:
            psi = AMPLITUDE * (1 - math.cos(OMEGA * t))
            psi_d = AMPLITUDE * OMEGA * math.sin(OMEGA * t)
            psi_dd = AMPLITUDE * OMEGA**2 * math.cos(OMEGA * t)
        base = Rotation.from_rotvec(psi * u)
        specific_force = (
            base.inv().apply([0.0, 0.0, G]) + psi_dd * np.cross(u, r) + psi_d**2 * np.cross(u, np.cross(u, r))
        )
        rate = psi_d * u
        if imu is not None:
            s = imu.measure(t, rate, specific_force)
            gyro, accel = s.gyro, s.accel
        else:
            gyro, accel = rate, specific_force
        estimates.append(est.update(t, gyro, accel))
        rows.append((t, psi, psi_d, psi_dd))
    t, psi, psi_d, psi_dd = np.array(rows).T
    return t, psi, psi_d, psi_dd, estimates, u


def tilted(psi: np.ndarray) -> np.ndarray:
    """Samples where the true ψ exceeds the flat tolerance by more than the ψ error bound (0.02 rad), so
    that the estimate is not clamped to 0 (below the tolerance ψ reads 0.0, an error of up to 0.01)."""
    return psi > DEFAULT_ANGLE_TOLERANCE + 0.02


@pytest.mark.parametrize("name", AXES)
def test_tilt_about_each_edge_noise_free(name, robot):
    """Noise-free, IMU on the edge: ψ within 2β·Δt = 6.6e-4 rad (the gradient step's overshoot),
    ψ̇ exact; with the IMU 7 cm up, its lever arm makes the accelerometer's up wrong by up to
    ψ̈ r / g ≈ 0.05 rad, and ψ stays within 0.012 rad (measured 0.0097)."""
    for lever, bound in ((False, 2 * DEFAULT_BETA * DT + 1e-6), (True, 0.012)):
        t, psi, psi_d, _, est, _ = synthetic_tilt(robot, name, None, lever)
        m = tilted(psi)
        assert all(e.axis == name for e, keep in zip(est, m, strict=True) if keep)
        psi_hat = np.array([e.psi for e in est])
        psi_d_hat = np.array([e.psi_dot for e in est])
        assert np.abs(psi_hat - psi)[m].max() <= bound
        np.testing.assert_allclose(psi_d_hat[m], psi_d[m], atol=1e-12)


@pytest.mark.parametrize("name", AXES)
def test_tilt_about_each_edge_with_noise(name, robot):
    """Default ImuNoise, IMU 7 cm up. Axis always right while ψ > 0.03 rad; ψ within 0.02 rad (measured
    0.013: bias floor ≈ 0.005 plus the lever-arm pull); ψ̇ within |b_g·u| + 4.5 σ_gyro of the truth."""
    noise = ImuNoise()
    t, psi, psi_d, _, est, u = synthetic_tilt(robot, name, noise, lever=True, seed=3)
    m = tilted(psi)
    assert all(e.axis == name for e, keep in zip(est, m, strict=True) if keep)
    psi_hat = np.array([e.psi for e in est])
    psi_d_hat = np.array([e.psi_dot for e in est])
    assert np.abs(psi_hat - psi)[m].max() <= 0.02
    rate_noise = abs(np.array(noise.gyro_bias) @ u) + 4.5 * noise.gyro_noise_std
    assert np.abs(psi_d_hat - psi_d)[m].max() <= rate_noise
    assert all(isinstance(e, TiltEstimate) and e.quaternion.shape == (4,) for e in est)


def _derivative_filter_response() -> complex:
    """Frequency response at Ω of the documented ψ̈ chain: backward difference (1 − z⁻¹)/Δt followed by
    the first-order low-pass y += α (x − y), α = Δt / (τ + Δt), τ = 1 / (2π f_c)."""
    tau = 1.0 / (2.0 * math.pi * DEFAULT_PSI_DDOT_CUTOFF_HZ)
    alpha = DT / (tau + DT)
    z_inv = np.exp(-1j * OMEGA * DT)
    return (1.0 - z_inv) / DT * alpha / (1.0 - (1.0 - alpha) * z_inv)


@pytest.mark.parametrize("name", AXES)
def test_psi_ddot_of_a_sinusoidal_tilt(name, robot):
    """ψ̈ of ψ = A (1 − cos Ω t): ψ̈ = A Ω² cos Ω t (4.4 rad/s² amplitude at 1.5 Hz).

    * noise-free, after the transient (t > 0.3 s): equal to the steady-state response of the
      documented filter chain applied to ψ̇ = A Ω sin Ω t (within 1e-4 rad/s²);
    * against the truth delayed by the filter delay τ + Δt/2 = 21 ms (τ = 1/(2π·10 Hz)): within 0.1
      rad/s² noise-free (measured 0.081: the amplitude loss (Ωτ)²/2 ≈ 1 % and the discretisation);
    * with noise: within 0.1 + 4 σ_ψ̈, σ_ψ̈ = σ_gyro α/Δt √(2/(2 − α)) ≈ 0.075 rad/s² (the std of a
      differenced then low-passed white noise), i.e. 0.4 rad/s² (9 % of the amplitude; measured 0.25).
    """
    tau = 1.0 / (2.0 * math.pi * DEFAULT_PSI_DDOT_CUTOFF_HZ)
    delay = tau + DT / 2
    t, psi, _, _, est, _ = synthetic_tilt(robot, name, None, lever=True)
    psi_dd_hat = np.array([e.psi_ddot for e in est])
    m = tilted(psi)
    steady = m & (t > 0.3)
    expected = np.imag(AMPLITUDE * OMEGA * np.exp(1j * OMEGA * t) * _derivative_filter_response())
    np.testing.assert_allclose(psi_dd_hat[steady], expected[steady], atol=1e-4)
    delayed_truth = AMPLITUDE * OMEGA**2 * np.cos(OMEGA * (t - delay))
    late = m & (t > 0.15)
    assert np.abs(psi_dd_hat - delayed_truth)[late].max() <= 0.1

    noise = ImuNoise()
    t, psi, _, _, est, _ = synthetic_tilt(robot, name, noise, lever=True, seed=5)
    psi_dd_hat = np.array([e.psi_ddot for e in est])
    alpha = DT / (tau + DT)
    sigma = noise.gyro_noise_std * alpha / DT * math.sqrt(2.0 / (2.0 - alpha))
    late = tilted(psi) & (t > 0.15)
    assert np.abs(psi_dd_hat - delayed_truth)[late].max() <= 0.1 + 4 * sigma


def test_rate_filter_is_a_first_order_low_pass(robot):
    """With rate_filter_cutoff_hz, ψ̇ follows a rate step as 1 − (1 − α)^k (backward-Euler first order)."""
    cutoff = 5.0
    est = TiltEstimator(robot, DEFAULT_BETA, DT, rate_filter_cutoff_hz=cutoff, angle_tolerance=0.0)
    u = np.cross([0.0, 0.0, 1.0], [*robot.axis("front").normal, 0.0])
    est.update(0.0, np.zeros(3), [0.0, 0.0, G])
    alpha = DT / (1.0 / (2.0 * math.pi * cutoff) + DT)
    for k in range(1, 20):
        e = est.update(k * DT, 0.5 * u, [0.0, 0.0, G])
        assert e.axis == "front"
        assert e.psi_dot == pytest.approx(0.5 * (1.0 - (1.0 - alpha) ** k), rel=1e-9)


def test_reset_and_initial_quaternion(robot):
    rot = Rotation.from_rotvec([0.0, 0.1, 0.0])  # leaning forward by 0.1 rad
    x, y, z, w = rot.as_quat()
    est = TiltEstimator(robot, DEFAULT_BETA, DT, initial_quaternion=[w, x, y, z])
    e = est.update(0.0, np.zeros(3), [0.0, 0.0, G])  # the initial orientation wins on the first sample
    assert e.axis == "front" and e.psi == pytest.approx(0.1, abs=1e-12)
    est.update(0.01, np.zeros(3), [0.0, 0.0, G])
    est.reset()
    assert est.update(0.0, np.zeros(3), [0.0, 0.0, G]).psi == pytest.approx(0.1, abs=1e-12)


# ------------------------------------------------------------------------------------------------
# Argument validation
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"gyro_noise_density": -1.0}, "gyro_noise_density must be a finite number >= 0 rad/s/sqrt(Hz)"),
        (
            {"accel_noise_density": math.inf},
            "accel_noise_density must be a finite number >= 0 m/s^2/sqrt(Hz)",
        ),
        ({"sample_rate": 0.0}, "sample_rate must be a finite number > 0 Hz, got 0.0"),
        ({"gyro_bias": (0.0, 0.0)}, "gyro_bias must be a finite 3-vector (rad/s, sensor frame)"),
        ({"accel_bias": (0.0, 0.0, math.nan)}, "accel_bias must be a finite 3-vector (m/s^2, sensor frame)"),
    ],
)
def test_imu_noise_validation(kwargs, message):
    with pytest.raises(ValueError) as info:
        ImuNoise(**kwargs)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_imu_model_validation():
    with pytest.raises(ValueError, match=r"seed must be an integer >= 0, got -1"):
        ImuModel(ImuNoise(), seed=-1)
    with pytest.raises(ValueError, match=r"noise must be an ImuNoise or None"):
        ImuModel({"sample_rate": 100.0}, seed=0)
    imu = ImuModel(ImuNoise(), seed=0)
    imu.measure(1.0, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=r"t must not decrease between calls \(s\), got 0.5 after 1.0"):
        imu.measure(0.5, np.zeros(3), np.zeros(3))
    with pytest.raises(
        ValueError, match=r"specific_force must be a finite 3-vector \(m/s\^2, sensor frame\)"
    ):
        imu.measure(2.0, np.zeros(3), [0.0, 1.0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"beta": -1.0}, "beta must be a finite number >= 0 rad/s, got -1.0"),
        ({"sample_period": 0.0}, "sample_period must be a finite number > 0 s, got 0.0"),
        (
            {"rate_filter_cutoff_hz": 0.0},
            "rate_filter_cutoff_hz must be a finite number > 0 Hz (or None), got 0.0",
        ),
        ({"psi_ddot_cutoff_hz": -5.0}, "psi_ddot_cutoff_hz must be a finite number > 0 Hz, got -5.0"),
        ({"angle_tolerance": math.nan}, "angle_tolerance must be a finite number >= 0 rad, got nan"),
    ],
)
def test_tilt_estimator_validation(kwargs, message, robot):
    args = {"beta": DEFAULT_BETA, "sample_period": DT, **kwargs}
    with pytest.raises(ValueError) as info:
        TiltEstimator(robot, **args)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_tilt_estimator_update_validation(robot):
    with pytest.raises(ValueError, match=r"robot must be a toolbox.model.robot.Robot, got dict"):
        TiltEstimator({}, DEFAULT_BETA, DT)
    est = TiltEstimator(robot, DEFAULT_BETA, DT)
    est.update(0.0, np.zeros(3), [0.0, 0.0, G])
    with pytest.raises(ValueError, match=r"t must increase between updates \(s\), got 0.0 after 0.0"):
        est.update(0.0, np.zeros(3), [0.0, 0.0, G])
    with pytest.raises(ValueError, match=r"gyro must be a finite 3-vector \(rad/s, base frame\)"):
        est.update(0.01, [0.0, np.inf, 0.0], [0.0, 0.0, G])
    with pytest.raises(ValueError, match=r"accel must be a finite 3-vector \(m/s\^2, base frame\)"):
        est.update(0.01, np.zeros(3), [0.0, 0.0])


# ------------------------------------------------------------------------------------------------
# Fast paths: the same numbers as the reference functions
# ------------------------------------------------------------------------------------------------


def test_imu_noise_is_the_generator_sequence():
    """Noise drawn ahead in blocks: sample k uses normals 6k..6k+2 (gyro) and 6k+3..6k+5 (accel) of
    ``default_rng(seed)``, as if drawn one sample at a time."""
    noise = ImuNoise()
    imu = ImuModel(noise, seed=11)
    normals = np.random.default_rng(11).standard_normal(6 * 300).reshape(300, 6)
    w, f = np.array([0.1, 0.0, -0.2]), np.array([0.0, 0.3, G])
    for k in range(300):
        s = imu.measure(k * DT, w, f)
        np.testing.assert_allclose(s.gyro, w + noise.gyro_bias + noise.gyro_noise_std * normals[k, :3])
        np.testing.assert_allclose(s.accel, f + noise.accel_bias + noise.accel_noise_std * normals[k, 3:])


def test_axis_selector_is_select_tilt_axis(robot):
    selector = AxisSelector(robot)
    rng = np.random.default_rng(5)
    for _ in range(500):
        up = np.array([*rng.normal(0.0, 0.05, 2), 1.0])
        up /= np.linalg.norm(up)
        rate = rng.normal(0.0, 0.1, 3)
        tol = float(rng.choice([0.0, 0.01, 0.05]))
        expected = select_tilt_axis(robot, up, rate, tol)
        axis, psi = selector.select(tuple(up), tuple(rate), tol)
        assert axis == expected.axis and psi == pytest.approx(expected.psi, abs=1e-12)
        assert selector.select(tuple(up), None, tol) == (
            (expected.axis, pytest.approx(expected.psi, abs=1e-12)) if expected.psi > tol else (None, 0.0)
        )
        for name in AXES:
            assert selector.angle_about(name, tuple(up)) == pytest.approx(tilt_angle_about(robot, name, up))
