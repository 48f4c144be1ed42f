"""PepperStateEstimator on the PyBullet plant, against the plant's truth.

The estimator only sees the sensors (IMU with noise and bias, joint encoders, wheel speeds); the truth
(``plant.truth()``) is the simulator's own state. Bounds are stated per test, with what was measured.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pybullet")

from toolbox.estimation.estimator import (  # noqa: E402
    ImuNoise,
    PepperEstimatorConfig,
    PepperStateEstimator,
    TiltEstimator,
)
from toolbox.exceptions import ConfigError, ToolboxError  # noqa: E402
from toolbox.experiments.runner import make_plant, run_scenario  # noqa: E402
from toolbox.experiments.scenario import load_scenario  # noqa: E402
from toolbox.plants.base import Command, Push  # noqa: E402
from toolbox.plants.pybullet.plant import PybulletPlant, PybulletPlantConfig  # noqa: E402

from .conftest import SCENARIOS  # noqa: E402

PUSH_HEIGHT = 0.9  # m, on the torso


@pytest.fixture(scope="module")
def plant(robot):
    plant = PybulletPlant(robot, estimator=PepperStateEstimator(robot))
    yield plant
    plant.close()


def _errors(plant, command: Command, steps: int, pushes=(), dt: float = 0.02):
    """Run ``steps`` control periods; per step the truth, the estimate and their differences."""
    rows = []
    for _ in range(steps):
        truth = plant.step(command, dt, list(pushes))
        seen = plant.observe()
        rows.append((truth, seen))
    return rows


def _worst(rows, f) -> float:
    return max(f(truth, seen) for truth, seen in rows)


# ------------------------------------------------------------------------------------------------
# Odometry: standing and driving
# ------------------------------------------------------------------------------------------------


def test_standing_estimate_matches_the_truth(plant):
    """1 s standing at yaw 0.4: b̄ within 1 mm and 5 mm/s, yaw within 2 mrad, flat (ψ̂ = 0 once the
    one-sample alignment has been corrected), c̄ − b̄ within 1 mm (measured: 0.12 mm, 0.4 mm/s, 0, 0.002 mm)."""
    plant.reset(yaw=0.4)
    rows = _errors(plant, Command(), 50)
    assert _worst(rows, lambda t, s: np.linalg.norm(s.b[:, 0] - t.b[:, 0])) < 1e-3
    assert _worst(rows, lambda t, s: np.linalg.norm(s.b[:, 1] - t.b[:, 1])) < 5e-3
    assert _worst(rows, lambda t, s: abs(s.yaw - t.yaw)) < 2e-3
    assert _worst(rows, lambda t, s: np.linalg.norm((s.c - s.b)[:, 0] - (t.c - t.b)[:, 0])) < 1e-3
    assert all(s.psi == 0.0 for _, s in rows[10:])
    assert all(len(s.wheels_in_contact) == 3 and not s.fallen for _, s in rows)


@pytest.mark.parametrize("heading,yaw", [(0.0, 0.0), (1.0, 0.0), (0.3, 1.2)])
def test_driving_odometry_drift_is_small(plant, heading, yaw):
    """0.5 m/s for 2 s (1 m) in the world direction ``heading``, yaw held: the odometry's b̄ stays
    within 5 mm of the truth (0.5 % of the distance), its velocity within 0.01 m/s, its yaw within
    5 mrad, c̄ within 5 mm (measured: 0.2 mm, 0.4 mm/s, 0 — the wheels are exact odometers here —, 0.6 mm)."""
    v = 0.5 * np.array([math.cos(heading), math.sin(heading)])
    plant.reset(base_velocity=v, yaw=yaw)
    rows = _errors(plant, Command(base_velocity=v), 100)
    truth, seen = rows[-1]
    assert np.linalg.norm(truth.b[:, 0] - 2.0 * v) < 0.02  # it did drive 1 m
    assert _worst(rows, lambda t, s: np.linalg.norm(s.b[:, 0] - t.b[:, 0])) < 5e-3
    assert _worst(rows, lambda t, s: np.linalg.norm(s.b[:, 1] - t.b[:, 1])) < 0.01
    assert _worst(rows, lambda t, s: abs(s.yaw - t.yaw)) < 5e-3
    assert _worst(rows, lambda t, s: np.linalg.norm(s.c[:, 0] - t.c[:, 0])) < 5e-3
    assert all(s.psi == 0.0 for _, s in rows[10:])


def test_turning_odometry_follows_the_yaw(plant):
    """0.5 rad/s for 1 s while driving at 0.3 m/s: yaw within 5 mrad, yaw rate within 0.02 rad/s, b̄
    within 5 mm (measured 1.2 mrad, 1.8 mrad/s, 0.3 mm)."""
    v = np.array([0.3, 0.0])
    plant.reset(base_velocity=v)
    rows = _errors(plant, Command(base_velocity=v, yaw_rate=0.5), 50)
    assert rows[-1][0].yaw == pytest.approx(0.5, abs=0.03)
    assert _worst(rows, lambda t, s: abs(s.yaw - t.yaw)) < 5e-3
    assert _worst(rows, lambda t, s: abs(s.yaw_rate - t.yaw_rate)) < 0.02
    assert _worst(rows, lambda t, s: np.linalg.norm(s.b[:, 0] - t.b[:, 0])) < 5e-3


# ------------------------------------------------------------------------------------------------
# Tilt: ψ and ψ̇ during pushes
# ------------------------------------------------------------------------------------------------


def _tilted(rows, threshold: float = 0.02):
    """(truth, estimate) pairs while the truth is tilted by more than ``threshold`` (the estimator
    reports ψ = 0 below its 0.01 rad tolerance, and its floor is the accelerometer bias, 5 mrad)."""
    return [(t, s) for t, s in rows if t.tilt_axis is not None and t.psi > threshold]


@pytest.mark.parametrize(
    "force,duration,yaw,axis",
    [((45.0, 0.0, 0.0), 0.5, 0.0, "front"), ((0.0, 60.0, 0.0), 0.2, 0.3, "left")],
)
def test_push_tilt_estimate_tracks_the_truth(plant, force, duration, yaw, axis):
    """A push on the torso, wheels held: while the truth is tilted by more than 0.02 rad the estimate
    has the same tilt axis, ψ within 0.02 rad and ψ̇ within 0.02 rad/s (measured: 0.013 rad and 0.003
    rad/s up to ψ = 0.33 rad from behind, 0.004 rad and 0.004 rad/s from the side), ψ̈ within 0.5
    rad/s² (measured 0.3) but just after the push ends, b̄ within 2 cm."""
    plant.reset(yaw=yaw)
    push = Push(force=force, height=PUSH_HEIGHT, start=0.05, duration=duration)
    rows = []
    for _ in range(50):
        rows += _errors(plant, Command(), 1, [push])
        if rows[-1][0].psi > 0.3:
            break
    tilted = _tilted(rows)
    assert len(tilted) >= 8 and {t.tilt_axis for t, _ in tilted} == {axis}
    assert all(s.tilt_axis == t.tilt_axis for t, s in tilted)
    assert max(abs(s.psi - t.psi) for t, s in tilted) < 0.02
    assert max(abs(s.psi_dot - t.psi_dot) for t, s in tilted) < 0.02
    # ψ̈ (10 Hz low-pass) within 0.5 rad/s² but in the 40 ms after the push ends (a step of ψ̈)
    smooth = [(t, s) for t, s in tilted if not 0.0 <= t.t - (push.start + push.duration) < 0.045]
    assert max(abs(s.psi_ddot - t.psi_ddot) for t, s in smooth) < 0.5
    assert _worst(rows, lambda t, s: np.linalg.norm(s.b[:, 0] - t.b[:, 0])) < 0.02
    assert set(tilted[-1][1].wheels_in_contact) == set(tilted[-1][0].wheels_in_contact)


def test_the_landing_bounce_does_not_turn_the_estimated_yaw(plant):
    """A short push lifts the back wheel; at the touchdown the robot rocks on one or two wheels with
    tilts below 1 mrad (the wheels off the ground report their set-points) and really yaws by 0.04
    rad: the 'fused' yaw rate follows the gyrometer then (yaw within 5 mrad, measured 2.6 mrad; the
    wheels alone, 'odometry': 25 mrad), and b̄ stays within 2 cm (measured 8 mm)."""
    plant.reset()
    push = Push(force=(40.0, 0.0, 0.0), height=PUSH_HEIGHT, start=0.05, duration=0.2)
    rows = _errors(plant, Command(), 200, [push], dt=0.005)
    assert [e.kind for e in plant.events][:2] == ["liftoff", "touchdown"]
    assert abs(rows[-1][0].yaw) > 0.02  # the bounce did turn the robot
    assert _worst(rows, lambda t, s: abs(s.yaw - t.yaw)) < 5e-3
    assert _worst(rows, lambda t, s: np.linalg.norm(s.b[:, 0] - t.b[:, 0])) < 0.02


# ------------------------------------------------------------------------------------------------
# Interface, options, determinism
# ------------------------------------------------------------------------------------------------


def test_only_fresh_imu_samples_reach_the_tilt_filter(robot, monkeypatch):
    """Estimator period 5 ms, IMU at 100 Hz: the Madgwick filter is updated every 10 ms only."""
    times = []
    update = TiltEstimator._update

    def spy(self, t, w, a):
        times.append(t)
        return update(self, t, w, a)

    monkeypatch.setattr(TiltEstimator, "_update", spy)
    plant = PybulletPlant(robot, PybulletPlantConfig(estimator_period=0.005), PepperStateEstimator(robot))
    try:
        plant.step(Command(), 0.1, [])
        assert np.allclose(np.diff(times), 0.01) and len(times) == 11
        assert plant.observe().t == pytest.approx(0.1)
    finally:
        plant.close()


def test_same_seed_same_estimate_other_seed_other(robot):
    push = Push(force=(30.0, 10.0, 0.0), height=PUSH_HEIGHT, start=0.0, duration=0.2)
    out = []
    for seed in (3, 3, 4):
        plant = PybulletPlant(robot, estimator=PepperStateEstimator(robot, PepperEstimatorConfig(seed=seed)))
        try:
            plant.step(Command(), 0.2, [push])
            s = plant.observe()
            out.append(np.concatenate([s.b.ravel(), s.c.ravel(), [s.psi, s.psi_dot, s.yaw]]))
        finally:
            plant.close()
    np.testing.assert_array_equal(out[0], out[1])
    assert not np.array_equal(out[0], out[2])


def test_estimator_requires_attach(robot):
    est = PepperStateEstimator(robot)
    with pytest.raises(RuntimeError, match="attach"):
        est.update(0.0, None, {}, {})


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"beta": -1.0}, "beta"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"imu_noise": "mpu"}, "imu_noise"),
        ({"psi_ddot_cutoff_hz": 0.0}, "psi_ddot_cutoff_hz"),
        ({"offset_velocity_cutoff_hz": math.nan}, "offset_velocity_cutoff_hz"),
        ({"rate_filter_cutoff_hz": -2.0}, "rate_filter_cutoff_hz"),
        ({"yaw_rate_source": "compass"}, "yaw_rate_source"),
        ({"fallen_angle": 2.0}, "fallen_angle"),
        ({"accelerometer_compensation": 1}, "accelerometer_compensation"),
        ({"gyro_bias_time_constant": 0.0}, "gyro_bias_time_constant"),
    ],
)
def test_config_validation(kwargs, message):
    with pytest.raises(ConfigError, match=message) as info:
        PepperEstimatorConfig(**kwargs)
    assert "\n" not in str(info.value)


def test_config_defaults():
    cfg = PepperEstimatorConfig()
    assert cfg.imu_noise == ImuNoise() and cfg.seed == 0 and cfg.beta == pytest.approx(0.033)
    assert cfg.yaw_rate_source == "fused" and cfg.accelerometer_compensation
    assert cfg.fallen_angle is None and cfg.rate_filter_cutoff_hz is None


def test_make_plant_pybullet_estimates_by_default(robot):
    plant = make_plant("pybullet", robot)
    try:
        assert isinstance(plant.estimator, PepperStateEstimator)
        assert plant.estimator.period == plant.config.estimator_period
        assert plant.observe() is not plant.truth()
    finally:
        plant.close()
    plant = make_plant("pybullet", robot, estimator=False, solver_iterations=20)
    try:
        assert plant.estimator is None and plant.config.solver_iterations == 20
    finally:
        plant.close()
    plant = make_plant("pybullet", robot, estimator={"seed": 7, "imu_noise": {"sample_rate": 200.0}})
    try:
        assert plant.estimator.config.seed == 7 and plant.estimator.config.imu_noise.sample_rate == 200.0
    finally:
        plant.close()
    with pytest.raises(ToolboxError, match="unknown pybullet plant option"):
        make_plant("pybullet", robot, frobnicate=True)
    with pytest.raises(ToolboxError, match="unknown estimator option"):
        make_plant("pybullet", robot, estimator={"gain": 1.0})
    with pytest.raises(ToolboxError, match="estimator"):
        make_plant("pybullet", robot, estimator=3)


# ------------------------------------------------------------------------------------------------
# Closed loop
# ------------------------------------------------------------------------------------------------


def test_medium_push_recovers_with_the_estimator(paper_mpcs):
    """scenarios/medium_push.yaml (100 N) on the PyBullet backend, the controller seeing only the
    estimate: recovered through tilt and landing; while tilted by more than 0.02 rad the observed ψ is
    within 0.02 rad of the truth (measured 0.008) and ψ̇ within 0.02 rad/s (measured 0.003)."""
    scenario = load_scenario(SCENARIOS / "medium_push.yaml")
    result = run_scenario(scenario, backend="pybullet", mpcs=paper_mpcs)
    s, log = result.summary, result.log
    assert s["recovered"] and not s["fell"], s
    assert [x["state"] for x in s["states"]] == ["no_tilt", "tilt", "landing", "no_tilt"]
    tilted = (log["tilt_axis"] >= 0) & (log["psi"] > 0.02)
    assert tilted.sum() > 10
    assert np.all(log["observed_tilt_axis"][tilted] == log["tilt_axis"][tilted])
    assert np.abs(log["observed_psi"][tilted] - log["psi"][tilted]).max() < 0.02
    assert np.abs(log["observed_psi_dot"][tilted] - log["psi_dot"][tilted]).max() < 0.02
