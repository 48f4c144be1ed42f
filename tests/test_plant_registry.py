"""Plants by name (toolbox.plants.registry), their close() after a run, and the plant options' checks."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.exceptions import ConfigError, ToolboxError
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import BACKEND_NAMES, load_scenario
from toolbox.plants import registry
from toolbox.plants.reduced import ReducedPlant, ReducedPlantConfig

from .conftest import SCENARIOS


class _Recording(ReducedPlant):
    """The reduced plant, counting close() calls and failing its step number ``fail_at`` (None: never)."""

    closed = 0

    def __init__(self, robot, fail_at=None):
        super().__init__(robot)
        self.fail_at, self.steps = fail_at, 0

    def step(self, command, duration, pushes):
        self.steps += 1
        if self.steps == self.fail_at:
            raise RuntimeError("simulator lost")
        return super().step(command, duration, pushes)

    def close(self) -> None:
        type(self).closed += 1


@pytest.fixture()
def recording(monkeypatch):
    _Recording.closed = 0
    monkeypatch.setitem(registry._FACTORIES, "recording", lambda robot, **o: _Recording(robot, **o))
    return _Recording


def test_the_scenario_backends_are_the_registered_plants():
    assert set(BACKEND_NAMES) == {"reduced", "pybullet"} == set(registry.plant_names())


def test_unknown_names_and_options_are_one_line_errors(robot):
    with pytest.raises(ToolboxError, match=r"backend must be one of \['reduced', 'pybullet'\], got 'mujoco'"):
        registry.make_plant("mujoco", robot)
    with pytest.raises(ToolboxError, match="unknown reduced plant option"):
        registry.make_plant("reduced", robot, gui=True)
    with pytest.raises(ToolboxError, match="already registered"):
        registry.register_plant("reduced", registry.make_plant)


def test_the_runner_closes_the_plant_after_a_run_and_after_a_failure(recording):
    scenario = load_scenario(SCENARIOS / "medium_push.yaml")
    short = scenario.spec.model_copy(update={"duration": 0.1})
    scenario = type(scenario)(short, scenario.path, scenario.robot_config, scenario.controller_config)
    result = run_scenario(scenario, backend="recording")
    assert recording.closed == 1 and result.log["t"].shape[0] == 6  # 0.1 s at 20 ms, both ends
    with pytest.raises(RuntimeError, match="simulator lost"):
        run_scenario(scenario, backend="recording", plant_options={"fail_at": 2})
    assert recording.closed == 2


def test_plant_options_are_validated_with_one_line_naming_the_field():
    cfg = ReducedPlantConfig()
    changed = cfg.replaced(internal_step=0.002)
    assert changed.internal_step == 0.002 and cfg.internal_step == 0.001  # a copy; the original frozen
    with pytest.raises(ConfigError, match=r"ReducedPlantConfig: internal_step must be in \(0, 0.005\]"):
        cfg.replaced(internal_step=0.006)  # the cross-field check runs on the copy too
    with pytest.raises(ConfigError, match="ReducedPlantConfig: field 'frobnicate': unknown key"):
        ReducedPlantConfig(frobnicate=1)
    with pytest.raises(ConfigError, match="not a bool"):
        ReducedPlantConfig(fallen_angle=True)
    assert np.isclose(ReducedPlantConfig(fallen_angle=1).fallen_angle, 1.0)  # an int is a number


def test_a_scenario_may_name_a_registered_plant_and_no_other(recording):
    """The scenario's ``backend`` is checked against the registry when it is validated, so a plant
    registered after import is a valid backend, and an unknown one is a one-line error naming the field."""
    from toolbox.experiments.scenario import ScenarioSpec

    base = {"name": "s", "robot": "r.yaml", "controller": "c.yaml", "duration": 1.0}
    assert ScenarioSpec.model_validate({**base, "backend": "recording"}).backend == "recording"
    expected = r"backend[\s\S]*must be one of \['reduced', 'pybullet', 'recording'\]"
    with pytest.raises(ValueError, match=expected):
        ScenarioSpec.model_validate({**base, "backend": "mujoco"})
