"""The rigid-body tilt model against the PyBullet body (needs PyBullet; ~7 s).

The PyBullet robot is placed tilted by ψ0 about the axle line of a tilt edge (the line through the two
wheel centres), at rest, wheels holding (zero command), and released. Measured: its static tip angle
(bisection on ψ0: back on three wheels or over) and its tilt acceleration at release (a quadratic fit
of the first 20 ms). Both are compared with the 'rigid' model of :mod:`toolbox.model.rigid_tilt`
(pivot at the axle height, the bodies' inertias) and, for contrast, the two-mass ground-edge model.
The pose is set through the plant's private helpers (this test is about the model, not the plant API).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from toolbox.model.config import load_robot
from toolbox.model.equations import tilt_dynamics_along_direction
from toolbox.model.rigid_tilt import rigid_body_parameters, rigid_tilt_dynamics_along_direction
from toolbox.model.robot import Robot

ROOT = Path(__file__).resolve().parents[1]

@pytest.fixture(scope="module")
def setup():
    pytest.importorskip("pybullet")
    from toolbox.experiments.runner import make_plant

    robot = Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))
    plant = make_plant("pybullet", robot, estimator=False)
    yield robot, plant
    plant.close()


def _release(robot, plant, axis: str, psi0: float):
    """Reset, tilt the body by ψ0 about the axle line of ``axis`` at rest; return the standing state."""
    standing = plant.reset()
    g = plant.geometry
    T0 = plant._base_link_pose()
    centre = g.wheel_centres[robot.axis(axis).wheels[0]] - np.array([0.0, 0.0, g.ground_height])
    A = (T0 @ np.append(centre, 1.0))[:3]
    n3 = np.append(robot.axis(axis).normal, 0.0)
    u = np.cross([0.0, 0.0, 1.0], n3)
    u /= np.linalg.norm(u)
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    R = np.eye(3) + math.sin(psi0) * K + (1 - math.cos(psi0)) * K @ K
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, A - R @ A
    plant._set_base_link_pose(M @ T0)
    plant._p.resetBaseVelocity(plant._body, [0, 0, 0], [0, 0, 0], physicsClientId=plant._cid)
    plant._refresh()
    plant._read_contacts()
    return standing


def _comes_back(robot, plant, axis: str, psi0: float) -> bool:
    from toolbox.plants.base import Command

    _release(robot, plant, axis, psi0)
    for _ in range(300):  # 3 s
        s = plant.step(Command(), 0.01, [])
        if s.fallen or s.psi > 0.6:
            return False
        if s.tilt_axis is None:
            return True
    return s.psi < psi0


def _model_tip(f) -> float:
    lo, hi = 0.0, 0.6
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if float(f(mid)) < 0.0 else (lo, mid)
    return lo


@pytest.mark.parametrize("axis", ["front", "left"])
def test_tip_angle_and_release_acceleration(setup, axis):
    robot, plant = setup
    P, d = robot.params, robot.axis(axis).d
    R = rigid_body_parameters(robot, axis)
    standing = plant.reset()
    n = robot.axis(axis).normal
    k = float(n @ (standing.c[:, 0] - standing.b[:, 0]))  # the standing upper-body offset
    rigid_tip = _model_tip(lambda p: rigid_tilt_dynamics_along_direction(P, d, R, 0, 0, 0, k, 0, 0, p, 0)[0])
    edge_tip = _model_tip(lambda p: tilt_dynamics_along_direction(P, d, 0, 0, 0, k, 0, 0, p, 0)[0])
    lo, hi = 0.15, 0.40
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _comes_back(robot, plant, axis, mid) else (lo, mid)
    assert abs(0.5 * (lo + hi) - rigid_tip) < 0.005  # measured: 0.2764 / 0.2537 rad, model the same
    assert abs(0.5 * (lo + hi) - edge_tip) > 0.03  # the ground edge: 0.230 / 0.211 rad

    from toolbox.plants.base import Command

    for psi0 in (0.05, 0.2):
        _release(robot, plant, axis, psi0)
        t, psi, bar = [], [], []
        for _ in range(20):
            s = plant.step(Command(), 0.001, [])
            t.append(s.t)
            psi.append(s.psi)
            bar.append(float(n @ s.b[:, 0]))
        psi_dd = 2.0 * np.polyfit(t, psi, 2)[0]
        bar_dd = 2.0 * np.polyfit(t, bar, 2)[0]  # the wheels' loop moves the axle a little
        model = float(rigid_tilt_dynamics_along_direction(P, d, R, 0, 0, bar_dd, k, 0, 0, psi0, 0)[0])
        assert psi_dd == pytest.approx(model, rel=0.03)  # measured within 1 %
