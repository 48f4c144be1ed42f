"""Ground slopes (plant.slope): standing still on a slope, the contact forces are what statics says.

Independent computation: the CoP of the contact forces lies where the gravity line through the CoM meets
the ground, ``z_com tan α`` downhill of the CoM's normal projection, and the total normal force is
``M g cos α``; on three wheels the loads follow from the force and moment balance (three equations)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolbox.control.types import Command
from toolbox.experiments.plant_spec import PlantSpec
from toolbox.model.config import load_robot
from toolbox.model.robot import Robot
from toolbox.plants.reduced import ReducedPlant

from .conftest import ROOT

ROBOT = Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))
RC = ROBOT.config
MASS = RC.base.mass + RC.upper_body.mass
Z_COM = (RC.base.mass * RC.base.com_height + RC.upper_body.mass * RC.upper_body.com_height) / MASS


def _downhill(direction_deg: float) -> np.ndarray:
    b = math.radians(direction_deg)
    return np.array([math.cos(b), math.sin(b)])


@pytest.mark.parametrize(("angle", "direction"), [(0.0, 0.0), (3.0, 0.0), (5.0, 90.0), (5.0, 200.0)])
def test_reduced_plant_cop_and_normal_force_on_a_slope(angle, direction):
    options = PlantSpec(slope={"angle_deg": angle, "direction_deg": direction}).options("reduced")
    plant = ReducedPlant(ROBOT, **options)
    plant.reset()
    state = plant.step(Command(), 0.2, [])
    assert state.tilt_axis is None
    expected = Z_COM * math.tan(math.radians(angle)) * _downhill(direction)
    assert state.cop == pytest.approx(expected, abs=1e-9)
    assert plant.contact_normal_force == pytest.approx(MASS * RC.gravity * math.cos(math.radians(angle)))


def test_pybullet_wheel_loads_on_a_slope_follow_statics():
    pytest.importorskip("pybullet")
    from toolbox.plants.registry import make_plant

    names = list(RC.wheels.positions)
    wheels = np.array([RC.wheels.positions[n] for n in names])

    def loads(angle: float, direction: float) -> np.ndarray:
        options = PlantSpec(slope={"angle_deg": angle, "direction_deg": direction}).options("pybullet")
        plant = make_plant("pybullet", ROBOT, estimator=False, **options)
        try:
            plant.reset()
            for _ in range(25):
                plant.step(Command(), 0.02, [])
            return np.array([plant.wheel_normal_forces[n] for n in names])
        finally:
            plant.close()

    flat = loads(0.0, 0.0)
    com = (flat[:, None] * wheels).sum(axis=0) / flat.sum()  # the CoM's projection, from the flat loads
    for angle, direction in ((5.0, 90.0), (5.0, 200.0)):
        cop = com + Z_COM * math.tan(math.radians(angle)) * _downhill(direction)
        balance = np.vstack([np.ones(3), wheels.T])
        normal = MASS * RC.gravity * math.cos(math.radians(angle))
        expected = np.linalg.solve(balance, normal * np.array([1.0, cop[0], cop[1]]))
        measured = loads(angle, direction)
        assert np.abs(measured - flat).max() > 20.0  # the slope moves the loads by tens of newtons
        assert measured == pytest.approx(expected, abs=1.0)  # N, of loads of 60–140 N


def test_a_slope_given_twice_is_refused():
    from toolbox.exceptions import ConfigError

    with pytest.raises(ValueError, match="give the slope once, as plant.slope"):
        PlantSpec(slope={"angle_deg": 2.0}, reduced={"slope_angle": 0.1})
    with pytest.raises((ValueError, ConfigError), match="angle_deg"):
        PlantSpec(slope={"angle_deg": 30.0})
