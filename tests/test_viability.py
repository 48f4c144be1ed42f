"""The recovery limit (toolbox.viability) against independent computations.

Fast tests use N = 40 shooting intervals (one NLP build, shared); the reference values of the
README (N = 150) are slow tests.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from toolbox.cli import main
from toolbox.exceptions import ConfigError
from toolbox.model.config import load_controller, load_robot
from toolbox.model.robot import Robot
from toolbox.viability import (
    ViabilityLimits,
    ViabilityRegion,
    max_recoverable_rate,
    passive_limit,
    simulate,
)

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "configs/robots/pepper.yaml"
CTRL = ROOT / "configs/controllers/paper.yaml"
N_FAST = 40
FAST = {
    "intervals": N_FAST,
    "touchdown_time_bounds": (0.3, 1.2),
}  # h ≤ 30 ms: RK4 with 2 sub-steps stays accurate


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot(load_robot(ROBOT))


@pytest.fixture(scope="module")
def limits(robot) -> ViabilityLimits:
    return ViabilityLimits.from_configs(robot, load_controller(CTRL))


@pytest.fixture(scope="module")
def optimum(robot, limits):
    return max_recoverable_rate(robot, "front", limits, 0.035, **FAST)


def _passive_comes_back(robot: Robot, axis: str, psi: float, psi_dot: float) -> bool:
    """Unactuated model (zero jerks, base and upper body at rest), fine RK4: does ψ return to 0?"""
    h, N = 0.01, 600  # 6 s, 10 RK4 sub-steps of 1 ms per interval
    x0 = np.array([psi, psi_dot, 0, 0, 0, 0, 0, 0], float)
    X = simulate(robot, axis, x0, np.zeros((N, 2)), h, steps=10)
    return bool(np.any(X[:, 0] <= 0.0)) and not bool(np.any(X[:, 0] > 1.0))


@pytest.mark.parametrize("axis, psi", [("front", 0.02), ("front", 0.1), ("left", 0.05)])
def test_passive_limit_matches_bisection_of_the_unactuated_simulation(robot, axis, psi):
    lo, hi = 0.0, 3.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _passive_comes_back(robot, axis, psi, mid) else (lo, mid)
    assert passive_limit(robot, axis, psi) == pytest.approx(0.5 * (lo + hi), abs=2e-3)


def test_passive_limit_beyond_the_top_is_negative_and_touchdown_bound_is_energy(robot):
    # beyond the top angle (~0.22 rad) the robot must move back to come back: the limit is negative
    assert passive_limit(robot, "front", 0.3) < 0.0
    assert not _passive_comes_back(robot, "front", 0.3, 0.0)
    # touchdown bound: from the returned rate the touchdown is at exactly the impact limit (simulated)
    rate = passive_limit(robot, "front", 0.03, psi_dot_impact_limit=0.8)
    X = simulate(
        robot, "front", np.array([0.03, rate, 0, 0, 0, 0, 0, 0.0]), np.zeros((4000, 2)), 1e-3, steps=2
    )
    k = int(np.argmax(X[:, 0] <= 0.0))
    assert k > 0
    assert X[k, 1] == pytest.approx(-0.8, abs=5e-3)


def test_optimum_is_certified_and_above_the_passive_limit(optimum, robot):
    assert optimum.status in ("optimal", "acceptable")
    assert optimum.certification_residual < 5e-3  # N = 40 (h ≈ 28 ms); 1e-4 at N = 150
    assert optimum.touchdown_rate >= -0.8 - 1e-6
    assert optimum.psi_dot_max > 2.0 * passive_limit(robot, "front", 0.035)
    tr = optimum.trajectory
    assert np.all(np.abs(tr["b_vel"]) <= 2.0 + 1e-6) and np.all(np.abs(tr["b_acc"]) <= 4.0 + 1e-6)
    assert np.all(tr["offset"] <= 0.1 + 1e-6) and np.all(tr["psi"] >= -1e-6)


def test_bisection_of_open_loop_resimulations_of_the_optimal_inputs(optimum, robot):
    """Same inputs, scaled initial rate: re-simulated finely, the robot touches down by T below
    ψ̇_max and not above it; the boundary found by bisection is ψ̇_max."""
    tr = optimum.trajectory
    h = float(tr["t"][1] - tr["t"][0])
    U = np.column_stack([tr["jerk_b"], tr["jerk_offset"]])
    x0 = np.array(
        [
            tr[k][0]
            for k in ("psi", "psi_dot", "b_pos", "b_vel", "b_acc", "offset", "offset_vel", "offset_acc")
        ]
    )

    def lands(rate: float) -> bool:
        x = x0.copy()
        x[1] = rate
        X = simulate(robot, "front", x, U, h, steps=40)
        return bool(np.any(X[1:, 0] <= 0.0))

    lo, hi = 0.9 * optimum.psi_dot_max, 1.1 * optimum.psi_dot_max
    assert lands(lo) and not lands(hi)
    for _ in range(25):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if lands(mid) else (lo, mid)
    assert 0.5 * (lo + hi) == pytest.approx(optimum.psi_dot_max, rel=2e-3)


def test_tiny_actuation_approaches_the_passive_limit(robot):
    tiny = ViabilityLimits(
        base_velocity=1e-4,
        base_acceleration=1e-4,
        base_jerk=None,
        reach=(-1e-5, 1e-5),
        psi_dot_impact_limit=0.8,
        upper_body_jerk=1e-4,
    )
    res = max_recoverable_rate(robot, "front", tiny, 0.035, intervals=N_FAST)
    assert res.ok
    expected = passive_limit(robot, "front", 0.035, psi_dot_impact_limit=0.8)  # the touchdown bound binds
    assert res.psi_dot_max == pytest.approx(expected, abs=5e-3)


def test_more_acceleration_or_velocity_recovers_more(robot, limits, optimum):
    weaker = dataclasses.replace(limits, base_acceleration=2.0)
    slower = dataclasses.replace(limits, base_velocity=1.0)
    r_weak = max_recoverable_rate(robot, "front", weaker, 0.035, warm_start=optimum, **FAST)
    r_slow = max_recoverable_rate(robot, "front", slower, 0.035, warm_start=optimum, **FAST)
    assert r_weak.ok and r_slow.ok
    assert r_weak.psi_dot_max < optimum.psi_dot_max - 0.05
    assert r_slow.psi_dot_max < optimum.psi_dot_max - 0.05


def test_region_json_round_trip_and_stale_detection(tmp_path, robot, limits, optimum):
    from toolbox.viability.limits import robot_config_hash

    region = ViabilityRegion(
        axis="front",
        model="exact",
        limits=limits,
        base_velocity=0.0,
        psi=np.array([0.035, 0.05]),
        psi_dot_max=np.array([optimum.psi_dot_max, optimum.psi_dot_max - 0.1]),
        results=[optimum, dataclasses.replace(optimum, psi=0.05, psi_dot_max=optimum.psi_dot_max - 0.1)],
        robot_hash=robot_config_hash(robot),
        robot_name="pepper",
    )
    path = tmp_path / "viability.json"
    region.to_json(path)
    back = ViabilityRegion.from_json(path, robot=robot, limits=limits)
    assert np.allclose(back.psi_dot_max, region.psi_dot_max)
    mid = back.psi_dot_max_at(0.0425)
    assert mid == pytest.approx(optimum.psi_dot_max - 0.05)
    assert back.contains(0.0425, mid - 1e-3) and not back.contains(0.0425, mid + 1e-3)
    with pytest.raises(ConfigError, match="grid"):
        back.psi_dot_max_at(0.2)
    with pytest.raises(ConfigError, match="limits"):
        ViabilityRegion.from_json(path, limits=dataclasses.replace(limits, base_acceleration=3.0))
    other = load_robot(ROBOT).model_copy(update={"gravity": 9.8})
    with pytest.raises(ConfigError, match="robot config"):
        ViabilityRegion.from_json(path, robot=Robot(other))
    data = json.loads(path.read_text())
    assert data["robot"]["sha256"] == robot_config_hash(robot)


def test_bad_input_is_one_line_config_error(robot, limits):
    with pytest.raises(ConfigError, match="axis"):
        max_recoverable_rate(robot, "back", limits, 0.03)
    with pytest.raises(ConfigError, match="psi"):
        max_recoverable_rate(robot, "front", limits, -0.1)
    with pytest.raises(ConfigError, match="base_velocity"):
        max_recoverable_rate(robot, "front", limits, 0.03, base_velocity=3.0)
    with pytest.raises(ConfigError, match="reach"):
        ViabilityLimits(2.0, 4.0, None, (0.05, 0.1), 0.8)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--psi", "2"], "--psi must be in"),
        (["--psi-grid", "0:1"], "--psi-grid must be START:STOP:N"),
        ([], "exactly one of --psi"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(capsys, extra, message):
    rc = main(["viability", "--robot", str(ROBOT), "--controller", str(CTRL), *extra])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and err.count("\n") == 1


@pytest.mark.slow
@pytest.mark.parametrize("psi, expected", [(0.02, 2.12), (0.035, 2.05)])
def test_reference_values_of_the_notes(robot, limits, psi, expected):
    """Sanity check against an independent computation (tolerance: its N and formulation differ)."""
    res = max_recoverable_rate(robot, "front", limits, psi)
    assert res.ok and res.certification_residual < 1e-3
    assert res.psi_dot_max == pytest.approx(expected, abs=0.03)


@pytest.mark.slow
def test_linear_model_is_optimistic(robot, limits, optimum):
    lin = max_recoverable_rate(robot, "front", limits, 0.035, model="linear", **FAST)
    assert lin.ok and lin.psi_dot_max > optimum.psi_dot_max


@pytest.mark.slow
def test_plant_replay_touches_down(robot, optimum):
    """Open loop on the reduced plant (actuator lags compensated): just below ψ̇_max it touches down
    softly. (Along the boundary the tilt is unstable, so the ψ residual grows with time; not asserted.)"""
    from toolbox.experiments.viability_check import certify_on_plant

    cert = certify_on_plant(robot, "front", optimum, psi_dot=0.98 * optimum.psi_dot_max)
    assert cert.touched_down and not cert.fallen
    assert math.isfinite(cert.touchdown_rate) and cert.touchdown_rate >= -0.8 - 0.05
