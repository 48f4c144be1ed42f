"""Tilt-axis selection and tilt rate against rotations built independently (scipy Rotation), with the
edge and its sign taken from the wheel positions: a positive tilt must lift the third wheel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from toolbox.control.tilt_axis import (
    TiltAxisEstimate,
    select_tilt_axis,
    tilt_angle_about,
    tilt_axis_direction,
    tilt_rate_about,
)
from toolbox.model.config import load_robot
from toolbox.model.robot import Robot

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot(load_robot(ROOT / "configs" / "robots" / "pepper.yaml"))


def edge_rotation_axis(robot: Robot, name: str) -> np.ndarray:
    """Unit direction of the edge ``name`` (base frame) oriented so that a positive rotation about it
    lifts the wheel that is not on the edge: from the wheel positions only."""
    cfg = robot.config
    w1, w2 = cfg.tilt_axes[name].wheels
    (third,) = set(cfg.wheels.positions) - {w1, w2}
    p1, p2, p3 = (np.array([*cfg.wheels.positions[w], 0.0]) for w in (w1, w2, third))
    u = (p2 - p1) / np.linalg.norm(p2 - p1)
    lifted = Rotation.from_rotvec(0.1 * u).apply(p3 - p1)[2]
    return u if lifted > 0 else -u


def up_in_base(rotation: Rotation) -> np.ndarray:
    """World up seen from a base whose attitude (base → world) is ``rotation``."""
    return rotation.inv().apply([0.0, 0.0, 1.0])


@pytest.mark.parametrize("name", ["front", "left", "right"])
def test_rotation_about_each_edge_is_recognised(robot: Robot, name: str) -> None:
    u = edge_rotation_axis(robot, name)
    assert np.allclose(tilt_axis_direction(robot, name), u, atol=1e-12)
    rng = np.random.default_rng(["front", "left", "right"].index(name))
    for psi in rng.uniform(1e-3, 0.6, size=10):
        est = select_tilt_axis(robot, up_in_base(Rotation.from_rotvec(psi * u)))
        assert est.axis == name
        assert est.psi == pytest.approx(psi, abs=1e-12)
        # the expected form of the up vector: (−sin ψ n, cos ψ) with n the outward normal
        n = robot.axis(name).normal
        assert np.allclose(up_in_base(Rotation.from_rotvec(psi * u)), [*(-np.sin(psi) * n), np.cos(psi)])


def test_lifting_the_third_wheel_leans_toward_the_outward_normal(robot: Robot) -> None:
    # the base z axis, seen in the world, moves toward the edge's outward normal
    for name in ("front", "left", "right"):
        z_world = Rotation.from_rotvec(0.2 * edge_rotation_axis(robot, name)).apply([0.0, 0.0, 1.0])
        assert z_world[:2] @ robot.axis(name).normal > 0.19


def test_mixed_rotation_picks_the_dominant_edge(robot: Robot) -> None:
    u_front = edge_rotation_axis(robot, "front")
    u_left = edge_rotation_axis(robot, "left")
    r = Rotation.from_rotvec(0.05 * u_left) * Rotation.from_rotvec(0.2 * u_front)
    est = select_tilt_axis(robot, up_in_base(r))
    assert est.axis == "front"
    assert 0.15 < est.psi < 0.25
    # the angle about an edge is the signed rotation about it: the opposite tilt is negative
    assert tilt_angle_about(
        robot, "front", up_in_base(Rotation.from_rotvec(-0.1 * u_front))
    ) == pytest.approx(-0.1)


def test_flat_base(robot: Robot) -> None:
    assert select_tilt_axis(robot, np.array([0.0, 0.0, 1.0])) == TiltAxisEstimate(None, 0.0)
    # below the tolerance: flat, whatever the lean direction
    tiny = up_in_base(Rotation.from_rotvec(1e-8 * edge_rotation_axis(robot, "left")))
    assert select_tilt_axis(robot, tiny) == TiltAxisEstimate(None, 0.0)
    # flat but starting to tilt: the edge with the largest positive rate
    omega = 0.4 * edge_rotation_axis(robot, "right")
    assert select_tilt_axis(robot, [0, 0, 1], angular_velocity_in_base=omega) == TiltAxisEstimate(
        "right", 0.0
    )
    # flat and still: no axis
    assert select_tilt_axis(robot, [0, 0, 1], angular_velocity_in_base=np.zeros(3)).axis is None
    # a non-unit up vector is normalised
    u = edge_rotation_axis(robot, "front")
    est = select_tilt_axis(robot, 3.0 * up_in_base(Rotation.from_rotvec(0.1 * u)))
    assert est.axis == "front" and est.psi == pytest.approx(0.1, abs=1e-12)


@pytest.mark.parametrize("name", ["front", "left", "right"])
def test_tilt_rate_sign_convention(robot: Robot, name: str) -> None:
    u = edge_rotation_axis(robot, name)
    yaw_free = np.cross(u, [0.0, 0.0, 1.0])  # horizontal, perpendicular to the edge

    def attitude(t: float) -> Rotation:
        return Rotation.from_rotvec((0.1 + 0.7 * t) * u)

    t, h = 0.2, 1e-6
    # body angular velocity from R(t)ᵀ R(t + h) = exp([ω_body] h)
    omega = (attitude(t).inv() * attitude(t + h)).as_rotvec() / h
    rate = tilt_rate_about(robot, name, omega)
    assert rate == pytest.approx(0.7, rel=1e-6)
    # ψ̇ > 0: the selected tilt angle increases at that rate
    psi0 = select_tilt_axis(robot, up_in_base(attitude(t))).psi
    psi1 = select_tilt_axis(robot, up_in_base(attitude(t + 1e-4))).psi
    assert (psi1 - psi0) / 1e-4 == pytest.approx(rate, rel=1e-6)
    # rotations about the vertical or about the direction across the edge do not tilt about it
    assert tilt_rate_about(robot, name, [0.0, 0.0, 2.0]) == pytest.approx(0.0, abs=1e-15)
    assert tilt_rate_about(robot, name, 2.0 * yaw_free) == pytest.approx(0.0, abs=1e-12)
    assert tilt_rate_about(robot, name, -omega) == pytest.approx(-0.7, rel=1e-6)


def test_input_validation(robot: Robot) -> None:
    with pytest.raises(ValueError):
        select_tilt_axis(robot, np.array([0.0, 1.0]))
    with pytest.raises(ValueError):
        select_tilt_axis(robot, np.array([0.0, 0.0, np.nan]))
    with pytest.raises(ValueError):
        select_tilt_axis(robot, np.zeros(3))
    with pytest.raises(ValueError):
        tilt_rate_about(robot, "back", np.zeros(3))
