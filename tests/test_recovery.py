"""The recovery controller: the wheels' lag compensated in the command, and a push only it recovers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolbox.control.lag import lag_command, lag_response
from toolbox.exceptions import ConfigError
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import parse_scenario
from toolbox.model.config import load_controller
from toolbox.plants.base import Command
from toolbox.plants.reduced import ReducedPlant, ReducedPlantConfig

from .conftest import ROBOT_YAML, ROOT, SCENARIOS

RECOVERY_YAML = ROOT / "configs" / "controllers" / "recovery.yaml"
PAPER_YAML = ROOT / "configs" / "controllers" / "paper.yaml"
DT, TAU, AMAX = 0.02, 0.02, 4.0


def _simulate_loop(v0: float, v_cmd: float, dt: float, tau: float, a_max: float, steps: int = 20000) -> float:
    """v' = clip((v_cmd − v)/τ, ±a_max) by explicit Euler with a tiny step (independent of the module)."""
    h, v = dt / steps, v0
    for _ in range(steps):
        v += h * min(a_max, max(-a_max, (v_cmd - v) / tau))
    return v


def test_unclipped_lag_command_is_the_closed_form_inverse_of_the_first_order_lag():
    # without the clip, v(dt) = v_cmd + (v0 − v_cmd) e^(−dt/τ): v_cmd = v0 + Δv / (1 − e^(−dt/τ))
    v0, target = 0.3, 0.33
    expected = v0 + (target - v0) / (1.0 - math.exp(-DT / TAU))
    assert lag_command(v0, target, DT, TAU, AMAX) == pytest.approx(expected, rel=1e-14)
    assert _simulate_loop(v0, expected, DT, TAU, AMAX) == pytest.approx(target, abs=1e-5)


@pytest.mark.parametrize("v0,target", [(0.0, 0.07), (1.0, 0.93), (-0.5, -0.44), (0.2, 0.2 + 4.0 * 0.02)])
def test_the_realised_velocity_after_one_period_equals_the_planned_one(v0, target):
    """Clipped cases included: the loop spends part (or all) of the period at the acceleration limit."""
    v_cmd = lag_command(v0, target, DT, TAU, AMAX)
    assert _simulate_loop(v0, v_cmd, DT, TAU, AMAX) == pytest.approx(target, abs=2e-5)
    assert lag_response(v0, v_cmd, DT, TAU, AMAX) == pytest.approx(target, abs=1e-12)


def test_a_target_beyond_one_period_at_the_limit_gets_the_limit_over_the_whole_period():
    v_cmd = lag_command(0.0, 0.5, DT, TAU, AMAX)
    assert v_cmd == pytest.approx(AMAX * (DT + TAU))
    assert _simulate_loop(0.0, v_cmd, DT, TAU, AMAX) == pytest.approx(AMAX * DT, abs=1e-5)


def test_on_the_reduced_plant_the_compensated_command_reaches_the_planned_velocity(robot):
    """The plant's own wheel loop (τ_b 0.02 s, RK4), standing: one period, command held."""
    target = 0.05
    for v_cmd, expected in (
        (target, target * (1 - math.exp(-1.0))),
        (lag_command(0.0, target, DT, TAU, AMAX), target),
    ):
        plant = ReducedPlant(robot, ReducedPlantConfig(base_velocity_time_constant=TAU))
        plant.reset()
        plant.step(Command(base_velocity=np.array([v_cmd, 0.0])), DT, [])
        assert plant.truth().b[0, 1] == pytest.approx(expected, abs=1e-6)


def test_the_paper_controller_does_not_compensate_and_the_options_are_validated(tmp_path):
    paper = load_controller(PAPER_YAML)
    assert (
        paper.command.base_velocity_time_constant == 0.0 and paper.command.tilt_acceleration == "first_jerk"
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text(PAPER_YAML.read_text() + "command:\n  base_velocity_time_constant: -0.01\n")
    with pytest.raises(ConfigError, match="command.base_velocity_time_constant"):
        load_controller(bad)


def _push_run(controller: str, force: float, mpcs=None):
    data = {
        "name": "push_from_behind",
        "robot": str(ROBOT_YAML),
        "controller": controller,
        "duration": 3.0,
        "pushes": [{"force": [force, 0.0, 0.0], "height": 0.9, "start": 0.2, "duration": 0.05}],
    }
    return run_scenario(parse_scenario(data, SCENARIOS), backend="reduced", mpcs=mpcs).summary


def test_the_recovery_controller_recovers_a_push_the_paper_controller_does_not(paper_mpcs):
    """0.05 s at 0.9 m from behind, 340 N: the paper controller falls from 280 N on (bisection, README)."""
    paper = _push_run(str(PAPER_YAML), 340.0, paper_mpcs)
    recovery = _push_run(str(RECOVERY_YAML), 340.0)
    assert paper["fell"] and not paper["recovered"]
    assert recovery["recovered"] and not recovery["fell"]
    lim = recovery["psi_dot_impact_limit"]
    assert recovery["psi_dot_impact"] is not None and -(lim + 0.05) <= recovery["psi_dot_impact"] < 0.0
