"""Config validation: unknown keys, wrong types, ranges and geometry, each as one line naming the field."""

from __future__ import annotations

import copy

import pytest
import yaml

from toolbox.exceptions import ConfigError
from toolbox.model.config import load_controller, load_robot, parse_controller, parse_robot

from .conftest import CONTROLLER_YAML, ROBOT_YAML


@pytest.fixture
def robot_dict():
    return yaml.safe_load(ROBOT_YAML.read_text())


@pytest.fixture
def controller_dict():
    return yaml.safe_load(CONTROLLER_YAML.read_text())


def _error(fn, data) -> str:
    with pytest.raises(ConfigError) as exc:
        fn(data)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_shipped_configs_load():
    r = load_robot(ROBOT_YAML)
    c = load_controller(CONTROLLER_YAML)
    assert r.base.mass == pytest.approx(16.34, abs=0.01) and c.solver.backend == "daqp"


def test_unknown_key_is_named(robot_dict):
    robot_dict["base"]["masss"] = 3.0
    assert "base.masss" in _error(parse_robot, robot_dict) and "unknown key" in _error(
        parse_robot, robot_dict
    )


def test_wrong_type_is_named(robot_dict):
    robot_dict["base"]["mass"] = "heavy"
    assert "base.mass" in _error(parse_robot, robot_dict)


def test_out_of_range_names_field_and_bound(controller_dict):
    controller_dict["horizon"] = 1
    msg = _error(parse_controller, controller_dict)
    assert "horizon" in msg and "greater than or equal to 2" in msg


def test_unknown_backend_lists_choices(controller_dict):
    controller_dict["solver"]["backend"] = "gurobi"
    msg = _error(parse_controller, controller_dict)
    assert "solver.backend" in msg and "daqp" in msg and "clarabel" in msg


def test_tilt_axis_distance_checked_against_wheels(robot_dict):
    # the left edge joins the back and front-left wheels: its distance to the origin by hand
    (x1, y1), (x2, y2) = (
        robot_dict["wheels"]["positions"]["back"],
        robot_dict["wheels"]["positions"]["front_left"],
    )
    d = abs(x1 * y2 - x2 * y1) / ((x2 - x1) ** 2 + (y2 - y1) ** 2) ** 0.5
    good = copy.deepcopy(robot_dict)
    good["tilt_axes"]["left"]["d"] = round(d, 4)
    parse_robot(good)
    robot_dict["tilt_axes"]["left"]["d"] = d + 0.01
    assert "tilt_axes.left.d" in _error(parse_robot, robot_dict)


def test_resolve_period_must_not_exceed_sampling_period(controller_dict):
    controller_dict["resolve_period"] = 0.5
    assert "resolve_period" in _error(parse_controller, controller_dict)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_robot(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_robot(bad)
