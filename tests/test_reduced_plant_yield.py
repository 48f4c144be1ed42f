"""The reduced plant's leg joints with effort limits (``upper_body_joints: effort_limited``).

Closed forms, on three wheels with the wheels holding (zero command) and a constant push F along the
joint's direction at height z on the upper body. By hand, Newton–Euler of the upper body (point mass
m_c at the CoM height h, inertia I about its CoM) about the joint at height z_j, L = h − z_j, with the
yield δ of its CoM (a rotation φ = δ / L about the joint):

    τ = (m_c L + I / L) δ̈ − m_c g δ − (z − z_j) F.

* Unsaturated (|τ| ≤ τ_max at δ = 0, δ̈ = 0): nothing moves, the plant is today's plant.
* Saturated (τ = ± τ_max, the sign of the torque needed): ``δ̈ = ω² δ − k`` with
  ``ω² = m_c g / (m_c L + I / L)`` and ``k = ((z_j − z) F ∓ τ_max) / (m_c L + I / L)``, so from rest
  ``δ(t) = (k / ω²)(1 − cosh ω t)``:
  the upper body swings (back about the hips, forward about the knee for a push between them) as an
  inverted pendulum held by the constant torque τ_max.

The joint heights are summed here from the link table's joint origins (the knee at the base frame's
origin, ``ground_height`` above the ground; the hip pitch axis the knee's offset above it), the upper
body's inertia is the link table's (:func:`toolbox.model.rigid_tilt.group_inertia`, checked link by link
in ``tests/test_rigid_tilt.py``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolbox.model.kinematics import DEFAULT_LINKS_PATH, base_geometry, forward_kinematics, load_link_table
from toolbox.model.rigid_tilt import group_inertia
from toolbox.plants import Command, Push, ReducedPlant, ReducedPlantConfig

PUSH_HEIGHT = 0.45  # m, below the hips: a push there turns the upper body about them


def _hand_joint(name: str) -> tuple[float, float]:
    """(height of the joint above the ground, m; its URDF effort limit, N·m), summed by hand."""
    table = load_link_table(DEFAULT_LINKS_PATH)
    geo = base_geometry(table, "StandInit")
    knee, hip_pitch = table.joints["KneePitch"], table.joints["HipPitch"]
    z_hip = geo.ground_height - knee.origin_xyz[2]
    # the roll axis: the HipPitch joint's offset above the pitch axis, turned by the posture's hip pitch
    z_roll = z_hip - hip_pitch.origin_xyz[2] * math.cos(geo.posture["HipPitch"])
    heights = {"KneePitch": geo.ground_height, "HipPitch": z_hip, "HipRoll": z_roll}
    return heights[name], table.joints[name].limit.effort


def _upper_inertia(axis: int) -> float:
    """The upper body's inertia about its CoM about the base's x (0) or y (1) axis, kg·m²."""
    table = load_link_table(DEFAULT_LINKS_PATH)
    geo = base_geometry(table, "StandInit")
    frames = forward_kinematics(table, geo.posture)
    base = set(table.base_links())
    return float(group_inertia(table, frames, [k for k in table.links if k not in base])[2][axis, axis])


def _upper_inertia_yy() -> float:
    return _upper_inertia(1)


@pytest.mark.parametrize("joint", ["HipPitch", "KneePitch", "HipRoll"])
def test_saturated_joint_swings_as_a_pendulum_with_its_torque_at_the_limit(robot, joint):
    scale = 0.01  # a weak joint, so that a push small enough to keep three wheels down saturates it
    plant = ReducedPlant(
        robot,
        ReducedPlantConfig(
            upper_body_joints="effort_limited", joint_effort_scale=scale, yield_joints=(joint,)
        ),
    )
    P = robot.params
    z_j, effort = _hand_joint(joint)
    tau_max = scale * effort
    F = 20.0
    along, across = (1, 0) if joint == "HipRoll" else (0, 1)  # the roll joint yields sideways
    L, inertia = P.h - z_j, _upper_inertia(across)
    m_eff = P.m_c * L + inertia / L
    needed = (z_j - PUSH_HEIGHT) * F  # at rest: the push's moment about the joint
    assert abs(needed) > tau_max  # saturated from the start, at the limit of the needed torque's sign
    omega, k = math.sqrt(P.m_c * P.g / m_eff), (needed - math.copysign(tau_max, needed)) / m_eff
    force = [0.0, 0.0, 0.0]
    force[along] = F
    pushes = [Push(force=tuple(force), height=PUSH_HEIGHT, start=0.0, duration=5.0)]
    plant.reset()
    for _ in range(5):
        s = plant.step(Command(), 0.05, pushes)
        assert s.tilt_axis is None  # three wheels down: the base holds still
        delta = s.c[along, 0] - s.b[along, 0]
        expected = k / omega**2 * (1.0 - math.cosh(omega * s.t))
        assert delta == pytest.approx(expected, rel=1e-6, abs=1e-9)
        assert s.c[across, 0] == pytest.approx(0.0, abs=1e-12)  # no yield across the push
        assert np.allclose(s.b[:, 0], 0.0, atol=1e-12)
    assert abs(delta) > 0.01  # the upper body swung by more than a centimetre


def test_a_saturated_joint_with_twice_the_torque_yields_less(robot):
    """The same push with a stronger joint: δ(t) follows the closed form with the larger τ_max."""
    P = robot.params
    z_j, effort = _hand_joint("HipPitch")
    L, inertia = P.h - z_j, _upper_inertia_yy()
    m_eff = P.m_c * L + inertia / L
    omega = math.sqrt(P.m_c * P.g / m_eff)
    F, t_end = 20.0, 0.2
    out = []
    for scale in (0.01, 0.1):
        plant = ReducedPlant(
            robot,
            ReducedPlantConfig(
                upper_body_joints="effort_limited", joint_effort_scale=scale, yield_joints=("HipPitch",)
            ),
        )
        plant.reset()
        s = plant.step(
            Command(), t_end, [Push(force=(F, 0.0, 0.0), height=PUSH_HEIGHT, start=0.0, duration=5.0)]
        )
        k = ((z_j - PUSH_HEIGHT) * F - scale * effort) / m_eff
        assert s.c[0, 0] - s.b[0, 0] == pytest.approx(k / omega**2 * (1 - math.cosh(omega * t_end)), rel=1e-6)
        out.append(s.c[0, 0] - s.b[0, 0])
    assert out[0] < out[1] < 0.0


@pytest.mark.parametrize("model", ["ideal", "rigid"])
def test_unsaturated_joints_leave_the_plant_unchanged(robot, model):
    """A push whose torque at every joint stays within the limits (checked by hand at the start), through
    lift-off, tilt and touchdown: the same trajectory as with ideal joints."""
    P = robot.params
    F, z = 35.0, 0.9  # tilts the robot about its front edge: F z > M g d
    assert F * z > P.total_mass * P.g * robot.axis("front").d
    for joint in ("HipPitch", "KneePitch"):
        z_j, effort = _hand_joint(joint)
        assert (z - z_j) * F < 0.75 * effort
    pushes = [Push(force=(F, 0.0, 0.0), height=z, start=0.05, duration=0.3)]
    ideal = ReducedPlant(robot, ReducedPlantConfig(model=model))
    limited = ReducedPlant(robot, ReducedPlantConfig(model=model, upper_body_joints="effort_limited"))
    ideal.reset()
    limited.reset()
    tilted = False
    for _ in range(60):
        cmd = Command(base_velocity=np.array([0.05, 0.0]), upper_body_velocity=np.array([-0.02, 0.0]))
        a, b = ideal.step(cmd, 0.01, pushes), limited.step(cmd, 0.01, pushes)
        tilted |= a.tilt_axis is not None
        assert b.tilt_axis == a.tilt_axis
        for x, y in ((a.psi, b.psi), (a.psi_dot, b.psi_dot)):
            assert y == pytest.approx(x, abs=1e-9)
        assert np.allclose(a.b, b.b, atol=1e-9) and np.allclose(a.c, b.c, atol=1e-9)
    assert tilted


def test_bad_yield_options_are_one_line_errors():
    with pytest.raises(ValueError, match="yield_joints must be distinct"):
        ReducedPlantConfig(upper_body_joints="effort_limited", yield_joints=("HipPitch", "HipPitch"))
    with pytest.raises(ValueError, match="joint_effort_scale"):
        ReducedPlantConfig(joint_effort_scale=0.0)
    with pytest.raises(ValueError, match="yield_joints"):
        ReducedPlantConfig(yield_joints=("Elbow",))


def test_saturated_hip_while_tilting_holds_its_torque_at_the_limit(robot):
    """Tilting about the front edge under a push from behind below the hips (ideal model, ground-edge
    pivot): the hip torque of Newton–Euler about the hip axis, from the CoMs' world motion (equation (3)
    written here, accelerations by central differences of the plant's trajectory), equals the limit."""
    P = robot.params
    z_j, effort = _hand_joint("HipPitch")
    L, inertia = P.h - z_j, _upper_inertia_yy()
    F, z = 200.0, PUSH_HEIGHT
    plant = ReducedPlant(
        robot, ReducedPlantConfig(upper_body_joints="effort_limited", yield_joints=("HipPitch",))
    )
    pushes = [Push(force=(F, 0.0, 0.0), height=z, start=0.0, duration=5.0)]
    plant.reset()
    plant.step(Command(), 0.06, pushes)
    h = 0.001
    states = [plant.truth()] + [plant.step(Command(), h, pushes) for _ in range(2)]
    assert all(s.tilt_axis == "front" for s in states) and states[1].psi > 0.02
    d = robot.axis("front").d
    assert robot.axis("front").normal == pytest.approx((1.0, 0.0))

    def world(s, x_bar: float, z_bar: float) -> np.ndarray:
        px = s.b[0, 0] + d
        c, sn = math.cos(s.psi), math.sin(s.psi)
        return np.array([px + (x_bar - px) * c + z_bar * sn, z_bar * c - (x_bar - px) * sn])

    cw = [world(s, s.c[0, 0], P.h) for s in states]
    c_acc = (cw[0] - 2 * cw[1] + cw[2]) / h**2
    deltas = [s.c[0, 0] - s.b[0, 0] for s in states]
    delta_dd = (deltas[0] - 2 * deltas[1] + deltas[2]) / h**2
    s = states[1]
    J, Q = world(s, s.b[0, 0], z_j), world(s, s.b[0, 0], z)
    r, q = cw[1] - J, Q - J
    # (u × f)_y = u_z f_x − u_x f_z, with f = m_c (c̈ + g ẑ) and the push (F, 0)
    moment = r[1] * P.m_c * c_acc[0] - r[0] * P.m_c * (c_acc[1] + P.g) - q[1] * F
    torque = moment + inertia * (s.psi_ddot + delta_dd / L)
    assert abs(torque) == pytest.approx(effort, rel=0.02)


def test_a_robot_that_is_not_the_link_tables_is_refused(robot):
    from toolbox.exceptions import ConfigError
    from toolbox.model.robot import Robot

    cfg = robot.config.model_copy(update={"base": robot.config.base.model_copy(update={"mass": 30.0})})
    with pytest.raises(ConfigError, match="base.mass"):
        ReducedPlant(Robot(cfg), ReducedPlantConfig(upper_body_joints="effort_limited"))
