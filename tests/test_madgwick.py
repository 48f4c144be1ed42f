"""Madgwick's IMU filter against orientations built independently with scipy's Rotation.

Conventions checked: ``q = [w, x, y, z]`` is the sensor frame in the world frame, the gyrometer rate
is in the sensor frame (so it composes on the right), the accelerometer measures ``+g ẑ`` (world)
expressed in the sensor frame at rest. Yaw is unobservable: only the world-up vector seen from the
sensor is compared. The bounds come from the gradient step: a normalised step of β·Δt on the unit
quaternion turns the estimated up by at most 2β·Δt per sample (2β rad/s).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from toolbox.estimation.madgwick import (
    DEFAULT_BETA,
    MadgwickFilter,
    quaternion_from_up,
    quaternion_multiply,
    up_from_quaternion,
)

G = 9.81
BETA = DEFAULT_BETA  # 0.033, Madgwick's suggestion for an IMU
DT = 0.01  # 100 Hz


def wxyz(rot: Rotation) -> np.ndarray:
    """scipy's scalar-last quaternion as [w, x, y, z]."""
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z])


def true_up(rot: Rotation) -> np.ndarray:
    """World up expressed in the sensor frame of a sensor with orientation ``rot`` (sensor → world)."""
    return rot.inv().apply([0.0, 0.0, 1.0])


def angle_between(u: np.ndarray, v: np.ndarray) -> float:
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    return float(np.arctan2(np.linalg.norm(np.cross(u, v)), u @ v))


# ------------------------------------------------------------------------------------------------
# Quaternion helpers
# ------------------------------------------------------------------------------------------------


def test_quaternion_helpers_match_scipy():
    rots = Rotation.random(6, random_state=7)
    for i in range(0, 6, 2):
        p, q = rots[i], rots[i + 1]
        np.testing.assert_allclose(
            np.abs(quaternion_multiply(wxyz(p), wxyz(q)) @ wxyz(p * q)), 1.0, atol=1e-12
        )  # same rotation up to the sign of the quaternion
        np.testing.assert_allclose(up_from_quaternion(wxyz(p)), true_up(p), atol=1e-12)
        f = MadgwickFilter(BETA, DT, wxyz(p))
        np.testing.assert_allclose(f.rotation_matrix(), p.as_matrix(), atol=1e-12)
        np.testing.assert_allclose(f.up_in_sensor_frame(), true_up(p), atol=1e-12)


@pytest.mark.parametrize(
    "up", [[0.0, 0.0, 1.0], [0.3, -0.2, 0.9], [1.0, 0.0, 0.0], [0.1, 0.0, -1.0], [0, 0, -2]]
)
def test_quaternion_from_up_gives_that_up(up):
    q = quaternion_from_up(np.array(up, float))
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-12)
    np.testing.assert_allclose(up_from_quaternion(q), np.array(up) / np.linalg.norm(up), atol=1e-12)


def test_initial_quaternion_is_normalised_and_align_uses_the_accelerometer():
    f = MadgwickFilter(BETA, DT, [2.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(f.quaternion, [1.0, 0.0, 0.0, 0.0])
    rot = Rotation.from_euler("xyz", [0.2, -0.4, 1.0])
    f.align(G * true_up(rot))
    assert angle_between(f.up_in_sensor_frame(), true_up(rot)) < 1e-12


# ------------------------------------------------------------------------------------------------
# Gyro integration (β = 0) and the gradient step
# ------------------------------------------------------------------------------------------------


def test_gyro_only_integration_is_exact_for_a_constant_body_rate():
    r0 = Rotation.from_euler("zyx", [0.4, -0.3, 0.8])
    omega = np.array([0.7, -1.1, 0.4])  # rad/s, sensor frame
    f = MadgwickFilter(0.0, DT, wxyz(r0))
    for _ in range(50):
        f.update(omega, [0.0, 0.0, G])  # accelerometer ignored with β = 0
    expected = r0 * Rotation.from_rotvec(omega * 50 * DT)  # body rate composes on the right
    np.testing.assert_allclose(f.rotation_matrix(), expected.as_matrix(), atol=1e-12)


def test_correction_turns_the_up_estimate_at_2_beta_rad_per_s():
    """Started 0.2 rad off, at rest: the error falls by 2β·t (the normalised gradient step)."""
    rot = Rotation.from_rotvec([0.2, 0.0, 0.0])
    f = MadgwickFilter(BETA, DT)
    steps = 100
    for _ in range(steps):
        f.update(np.zeros(3), G * true_up(rot))
    expected = 0.2 - 2.0 * BETA * steps * DT
    assert angle_between(f.up_in_sensor_frame(), true_up(rot)) == pytest.approx(expected, abs=2e-3)


def test_free_fall_sample_skips_the_correction():
    f = MadgwickFilter(BETA, DT)
    q = f.update(np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(q, [1.0, 0.0, 0.0, 0.0])


# ------------------------------------------------------------------------------------------------
# Static and dynamic accuracy
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("index", range(4))
def test_static_converges_to_the_true_roll_and_pitch(index):
    """Random fixed orientation, zero rate, exact specific force; start from the identity.

    Convergence is at ≤ 2β = 0.066 rad/s (slower far away), so 60 s covers tilts of up to ~3 rad;
    then the estimate chatters within 2β·Δt = 6.6e-4 rad of the truth (measured ≤ 5e-4)."""
    rot = Rotation.random(4, random_state=11)[index]
    up = true_up(rot)
    f = MadgwickFilter(BETA, DT)
    worst_late = 0.0
    for k in range(6000):
        f.update(np.zeros(3), G * up)
        if k >= 5500:
            worst_late = max(worst_late, angle_between(f.up_in_sensor_frame(), up))
    assert worst_late < 1e-3
    assert worst_late <= 2.0 * BETA * DT + 1e-9


def _rotate_about_horizontal_axis(lever: float, seed: int) -> float:
    """Max up-vector error over 0.3 s of a 1 rad/s rotation about a horizontal world axis k.

    The orientation is R(t) = Rot(k, ω t) R0 in closed form; the body rate is the constant R0ᵀ ω k. With
    ``lever`` > 0 the sensor sits that far (m) from the rotation axis, so the accelerometer also sees
    the centripetal acceleration −ω² r⊥ (world frame)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0.0, 2.0 * np.pi)
    k = np.array([np.cos(a), np.sin(a), 0.0])
    r0 = Rotation.from_euler("zyx", [rng.uniform(-3, 3), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)])
    rate = 1.0
    body_rate = r0.inv().apply(rate * k)
    offset_sensor = np.array([0.0, 0.0, lever])
    f = MadgwickFilter(BETA, DT, wxyz(r0))
    worst = 0.0
    for i in range(1, 31):
        rt = Rotation.from_rotvec(rate * i * DT * k) * r0
        r_world = rt.apply(offset_sensor)
        centripetal = -(rate**2) * (r_world - (r_world @ k) * k)
        specific_force = rt.inv().apply(centripetal + np.array([0.0, 0.0, G]))
        f.update(body_rate, specific_force)
        worst = max(worst, angle_between(f.up_in_sensor_frame(), true_up(rt)))
    return worst


@pytest.mark.parametrize("seed", range(3))
def test_dynamic_tilt_tracks_the_true_up(seed):
    """1 rad/s about a horizontal axis for 0.3 s, noise-free, sensor on the axis, started exact.

    The gyro integration is exact for a constant rate, so the only error is the gradient step's
    overshoot: ≤ 2β·Δt = 6.6e-4 rad per sample (measured 6.6e-4: the first step, taken at f ≈ 0 in
    an arbitrary direction, is a full one). The report's explicit Euler step (gradient at the previous
    estimate) would lead the truth by ω·Δt = 0.01 rad here."""
    assert _rotate_about_horizontal_axis(0.0, seed) <= 2.0 * BETA * DT + 1e-6


@pytest.mark.parametrize("seed", range(3))
def test_dynamic_tilt_with_lever_arm_error_bounded_by_the_gradient_rate(seed):
    """Same motion with the sensor 0.1 m off the axis: the accelerometer's up is wrong by up to
    ω² r / g = 0.01 rad, but the gradient step can pull the estimate at most 2β·t = 0.0198 rad in
    0.3 s (plus one step). Measured ≤ 0.0039 rad."""
    worst = _rotate_about_horizontal_axis(0.1, seed)
    assert worst <= min(1.0**2 * 0.1 / G, 2.0 * BETA * 0.3) + 2.0 * BETA * DT
    assert worst > 2.0 * BETA * DT  # the disturbance is seen: the test would catch an ignored lever arm


# ------------------------------------------------------------------------------------------------
# Argument validation
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"beta": -0.1, "sample_period": DT}, "beta must be a finite number >= 0 rad/s, got -0.1"),
        ({"beta": float("nan"), "sample_period": DT}, "beta must be a finite number >= 0 rad/s"),
        ({"beta": BETA, "sample_period": 0.0}, "sample_period must be a finite number > 0 s, got 0.0"),
        ({"beta": BETA, "sample_period": "fast"}, "sample_period must be a finite number > 0 s"),
        (
            {"beta": BETA, "sample_period": DT, "initial_quaternion": [1.0, 0.0, 0.0]},
            "initial_quaternion must be a finite 4-vector ([w, x, y, z])",
        ),
        (
            {"beta": BETA, "sample_period": DT, "initial_quaternion": [0.0, 0.0, 0.0, 0.0]},
            "initial_quaternion must be a non-zero [w, x, y, z] quaternion",
        ),
    ],
)
def test_constructor_validation(kwargs, message):
    with pytest.raises(ValueError) as info:
        MadgwickFilter(**kwargs)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_update_validation():
    f = MadgwickFilter(BETA, DT)
    with pytest.raises(ValueError, match=r"gyro_rad_s must be a finite 3-vector \(rad/s, sensor frame\)"):
        f.update([0.0, 0.0], [0.0, 0.0, G])
    with pytest.raises(ValueError, match=r"accel_m_s2 must be a finite 3-vector \(m/s\^2, sensor frame\)"):
        f.update(np.zeros(3), [0.0, np.nan, G])
    with pytest.raises(ValueError, match=r"dt must be a finite number > 0 s, got -0.01"):
        f.update(np.zeros(3), [0.0, 0.0, G], dt=-0.01)
    with pytest.raises(ValueError, match=r"up_in_sensor must be a non-zero 3-vector"):
        quaternion_from_up(np.zeros(3))
