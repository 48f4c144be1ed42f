"""Shared fixtures: the shipped Pepper robot and paper controller configs."""

from __future__ import annotations

from pathlib import Path

import pytest

from toolbox.model.config import load_controller, load_robot
from toolbox.model.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
ROBOT_YAML = ROOT / "configs" / "robots" / "pepper.yaml"
CONTROLLER_YAML = ROOT / "configs" / "controllers" / "paper.yaml"


@pytest.fixture(scope="session")
def robot_config():
    return load_robot(ROBOT_YAML)


@pytest.fixture(scope="session")
def robot(robot_config):
    return Robot(robot_config)


@pytest.fixture(scope="session")
def controller():
    return load_controller(CONTROLLER_YAML)


@pytest.fixture(scope="session")
def paper_mpcs(robot, controller):
    """The MPCs of the paper controller, condensed once for the whole test session (about 4 s)."""
    from toolbox.control.controller import build_mpcs

    return build_mpcs(robot, controller)


SCENARIOS = ROOT / "scenarios"
