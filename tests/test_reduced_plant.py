"""The reduced-model plant against independent closed forms (statics, energy, geometry, actuation).

Every expected value below is computed here from the robot parameters and the wheel positions (moments
about an edge, energy of two point masses pivoting about a fixed line, the exponential/saturated
velocity loop), never copied from the plant's output.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from toolbox.exceptions import ConfigError
from toolbox.model.equations import tilt_relation_residual
from toolbox.plants import Command, Push, ReducedPlant, ReducedPlantConfig

PUSH_HEIGHT = 0.9  # m, application height of the test pushes
TAU_B = ReducedPlantConfig().base_velocity_time_constant


@pytest.fixture(scope="module")
def plant(robot):
    return ReducedPlant(robot)


# ------------------------------------------------------------------------------------------------
# Independent geometry and mechanics (hand-written, from the wheel positions and the two masses)
# ------------------------------------------------------------------------------------------------


def edge_geometry(robot, wheel_a: str, wheel_b: str) -> tuple[np.ndarray, float]:
    """Outward unit normal (base frame) and distance to the origin of the line through two wheels."""
    pa, pb = (np.asarray(robot.config.wheels.positions[w], float) for w in (wheel_a, wheel_b))
    tangent = (pb - pa) / np.linalg.norm(pb - pa)
    normal = np.array([tangent[1], -tangent[0]])
    if normal @ pa < 0:
        normal = -normal
    return normal, float(normal @ pa)


EDGES = {
    "front": ("front_left", "front_right"),
    "left": ("back", "front_left"),
    "right": ("front_right", "back"),
}


def masses(robot) -> list[tuple[float, float]]:
    P = robot.params
    return [(P.m_b, P.l), (P.m_c, P.h)]


def pivot_inertia(robot, d: float) -> float:
    """Σ m (z̄² + d²): inertia of the two point masses (upper body over the base) about the edge."""
    return sum(m * (z * z + d * d) for m, z in masses(robot))


def fixed_pivot_psi_ddot(robot, d, psi, base_acc=0.0, push=0.0, push_height=PUSH_HEIGHT) -> float:
    """ψ̈ of two point masses on a common vertical line, tilting about an edge at distance d whose
    pivot accelerates at ``base_acc`` along the normal, with a push ``push`` (N) along the normal.

    Moments about the edge in the edge's (accelerating) frame: a mass at bar height z̄ is at
    (−d cos ψ + z̄ sin ψ, z̄ cos ψ + d sin ψ) from the pivot.
    """
    g = robot.params.g
    torque = sum(
        m * (g * (z * math.sin(psi) - d * math.cos(psi)) - base_acc * (z * math.cos(psi) + d * math.sin(psi)))
        for m, z in masses(robot)
    )
    torque += push * (push_height * math.cos(psi) + d * math.sin(psi))
    return torque / pivot_inertia(robot, d)


def touchdown_rate_from_energy(robot, d: float, psi0: float) -> float:
    """Tilt rate at ψ = 0 of a passive fall-back from rest at ψ0 (fixed pivot, energy conservation)."""
    g = robot.params.g
    drop = sum(m * g * ((z * math.cos(psi0) + d * math.sin(psi0)) - z) for m, z in masses(robot))
    return -math.sqrt(2.0 * drop / pivot_inertia(robot, d))


def run(plant, command: Command, duration: float, pushes=(), period: float = 0.01):
    """Step the plant in control periods; return every reported state."""
    states = []
    n = int(round(duration / period))
    for _ in range(n):
        states.append(plant.step(command, period, list(pushes)))
    return states


# ------------------------------------------------------------------------------------------------
# Three wheels on the ground
# ------------------------------------------------------------------------------------------------


def test_standing_still_cop_is_the_mass_weighted_position(robot, plant):
    plant.reset(yaw=0.4)
    P = robot.params
    # move the upper body with a gentle velocity ramp (a step would be an acceleration spike u/τ_c), then
    # hold it: the offset is the integral of the commanded velocity
    period, profile = (
        0.01,
        [0.005 * k for k in range(1, 11)] + [0.05] * 20 + [0.005 * k for k in range(10, -1, -1)],
    )
    direction = np.array([0.8, -0.6])
    states = []
    for speed in profile:
        states += run(plant, Command(upper_body_velocity=speed * direction), period, period=period)
    states += run(plant, Command(), 0.5)
    s = states[-1]
    expected_offset = sum(profile) * period * direction
    np.testing.assert_allclose(s.c[:, 0] - s.b[:, 0], expected_offset, atol=1e-9)
    np.testing.assert_allclose(s.c[:, 1:], 0.0, atol=1e-9)
    weighted = (P.m_b * s.b[:, 0] + P.m_c * s.c[:, 0]) / P.total_mass
    np.testing.assert_allclose(s.cop, weighted, atol=1e-9)
    assert all(st.tilt_axis is None and st.psi == 0.0 for st in states)
    assert len(s.wheels_in_contact) == 3 and plant.events == []


def test_three_wheel_cop_matches_equation_2_while_accelerating(robot, plant):
    plant.reset()
    P = robot.params
    v_cmd = np.array([0.01, -0.005])  # unsaturated: |v_cmd| / τ < a_max
    for s in run(plant, Command(base_velocity=v_cmd), 0.1, period=0.005):
        # the velocity loop from rest: v = v_cmd (1 − e^{−t/τ}), b̈ = (v_cmd − v)/τ
        np.testing.assert_allclose(s.b[:, 1], v_cmd * (1 - math.exp(-s.t / TAU_B)), atol=1e-9)
        np.testing.assert_allclose(s.b[:, 2], v_cmd * math.exp(-s.t / TAU_B) / TAU_B, atol=1e-7)
        cop_2 = (P.m_b * s.b[:, 0] + P.m_c * s.c[:, 0]) / P.total_mass - (
            P.m_b * P.l * s.b[:, 2] + P.m_c * P.h * s.c[:, 2]
        ) / (P.total_mass * P.g)
        np.testing.assert_allclose(s.cop, cop_2, atol=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.8])
def test_push_from_behind_tips_over_the_front_edge_at_the_static_threshold(robot, plant, yaw):
    normal, d_front = edge_geometry(robot, *EDGES["front"])
    P = robot.params
    threshold = P.total_mass * P.g * d_front / PUSH_HEIGHT  # F z_F = (m_b + m_c) g d
    forward = np.array([math.cos(yaw), math.sin(yaw)])  # the base's x axis in the world
    for factor, tilts in ((0.99, False), (1.01, True)):
        plant.reset(yaw=yaw)
        force = factor * threshold * forward
        push = Push(force=(force[0], force[1], 0.0), height=PUSH_HEIGHT, start=0.05, duration=0.6)
        states = run(plant, Command(), 0.5, [push])
        tilted = [s for s in states if s.tilt_axis is not None]
        if tilts:
            assert tilted and all(s.tilt_axis == "front" for s in tilted)
            assert states[-1].psi > 1e-3
            assert [e.kind for e in plant.events] == ["liftoff"]
        else:
            assert not tilted and plant.events == []
            # below the threshold the CoP sits at x_G + F z_F / (M g), inside the triangle
            expected = factor * d_front * forward
            np.testing.assert_allclose(states[-1].cop, expected, atol=1e-9)


@pytest.mark.parametrize("side,axis", [(1.0, "left"), (-1.0, "right")])
def test_side_pushes_tip_over_the_side_edge_at_the_static_threshold(robot, plant, side, axis):
    normal, d_edge = edge_geometry(robot, *EDGES[axis])
    P = robot.params
    # a push along ±y moves the CoP by F z_F / (M g) along y: it reaches the edge at n_y Δy = d
    threshold = P.total_mass * P.g * d_edge / (abs(normal[1]) * PUSH_HEIGHT)
    for factor, tilts in ((0.99, False), (1.02, True)):
        plant.reset()
        push = Push(force=(0.0, side * factor * threshold, 0.0), height=PUSH_HEIGHT, start=0.0, duration=1.0)
        states = run(plant, Command(), 0.4, [push])
        axes = {s.tilt_axis for s in states} - {None}
        assert axes == ({axis} if tilts else set())
    # while tilting, the CoP is on the edge and only its two wheels touch the ground
    s = states[-1]
    assert np.isclose(normal @ (s.cop - s.b[:, 0]), d_edge, atol=1e-9)
    assert set(s.wheels_in_contact) == set(EDGES[axis])


# ------------------------------------------------------------------------------------------------
# Tilting about an edge
# ------------------------------------------------------------------------------------------------


def test_three_wheel_cop_and_normal_force_with_a_vertical_push_component(robot, plant):
    P = robot.params
    fx, fz = 30.0, -100.0  # forward and downward
    push = Push(force=(fx, 0.0, fz), height=PUSH_HEIGHT, start=0.0, duration=1.0)
    plant.reset()
    s = plant.step(Command(), 0.05, [push])
    # moments about the CoP (on the ground, x_G = 0): p (M g − F_z) = z_F F_x
    expected_x = PUSH_HEIGHT * fx / (P.total_mass * P.g - fz)
    np.testing.assert_allclose(s.cop, [expected_x, 0.0], atol=1e-12)
    assert plant.contact_normal_force == pytest.approx(P.total_mass * P.g - fz, rel=1e-12)


@pytest.mark.parametrize("axis,psi0", [("front", 0.1), ("front", 0.2), ("left", 0.12), ("right", 0.05)])
def test_passive_fall_back_touchdown_rate_matches_energy_conservation(robot, plant, axis, psi0):
    _, d_edge = edge_geometry(robot, *EDGES[axis])
    plant.reset(yaw=0.3, tilt_axis=axis, psi=psi0)
    states = run(plant, Command(), 1.5)
    expected = touchdown_rate_from_energy(robot, d_edge, psi0)
    assert plant.last_impact_rate == pytest.approx(expected, rel=1e-3)
    assert [e.kind for e in plant.events] == ["touchdown"]
    assert plant.events[0].psi_dot == plant.last_impact_rate
    # inelastic impact: three wheels, no tilt afterwards; the base never moved
    assert states[-1].tilt_axis is None and states[-1].psi == 0.0 and states[-1].psi_dot == 0.0
    assert len(states[-1].wheels_in_contact) == 3
    np.testing.assert_allclose(states[-1].b[:, 0], 0.0, atol=1e-12)


def test_start_just_beyond_the_static_tip_angle_falls_and_just_before_falls_back(robot, plant):
    P = robot.params
    _, d_front = edge_geometry(robot, *EDGES["front"])
    z_com = (P.m_b * P.l + P.m_c * P.h) / P.total_mass
    psi_tip = math.atan(d_front / z_com)  # whole-body CoM straight above the edge
    plant.reset(tilt_axis="front", psi=psi_tip - 0.01)
    run(plant, Command(), 3.0, period=0.05)
    assert [e.kind for e in plant.events] == ["touchdown"]
    plant.reset(tilt_axis="front", psi=psi_tip + 0.01)
    states = run(plant, Command(), 3.0, period=0.05)
    assert states[-1].fallen and [e.kind for e in plant.events] == ["fall"]


@pytest.mark.parametrize("axis", ["front", "left"])
def test_tilt_acceleration_matches_the_fixed_pivot_moment_balance(robot, plant, axis):
    _, d_edge = edge_geometry(robot, *EDGES[axis])
    for psi in (0.0, 0.05, 0.3, 0.8):
        s = plant.reset(yaw=-0.6, tilt_axis=axis, psi=psi)
        assert s.psi_ddot == pytest.approx(fixed_pivot_psi_ddot(robot, d_edge, psi), rel=1e-12, abs=1e-12)


def test_push_moment_follows_the_tilted_application_point(robot, plant):
    yaw, psi = 0.5, 0.05
    normal, d_edge = edge_geometry(robot, *EDGES["left"])
    R = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    n_world, t_world = R @ normal, R @ np.array([-normal[1], normal[0]])
    # the push that holds the robot still at ψ (zero of the fixed-pivot balance), plus a push along the
    # axis, which has no moment about it
    g_torque = sum(
        m * robot.params.g * (d_edge * math.cos(psi) - z * math.sin(psi)) for m, z in masses(robot)
    )
    hold = g_torque / (PUSH_HEIGHT * math.cos(psi) + d_edge * math.sin(psi))
    for along_axis in (0.0, 30.0):
        force = hold * n_world + along_axis * t_world
        push = Push(force=(force[0], force[1], 0.0), height=PUSH_HEIGHT, start=0.0, duration=1.0)
        plant.reset(yaw=yaw, tilt_axis="left", psi=psi)
        s = plant.step(Command(yaw_rate=0.0), 0.001, [push])
        assert abs(s.psi_ddot) < 1e-9
        assert s.psi == pytest.approx(psi, abs=1e-12)
    for extra in (-20.0, 15.0):  # off balance: compare with the closed form
        force = (hold + extra) * n_world
        push = Push(force=(force[0], force[1], 0.0), height=PUSH_HEIGHT, start=0.0, duration=1.0)
        plant.reset(yaw=yaw, tilt_axis="left", psi=psi)
        s = plant.step(Command(), 0.001, [push])
        expected = fixed_pivot_psi_ddot(robot, d_edge, s.psi, push=hold + extra)
        assert s.psi_ddot == pytest.approx(expected, rel=1e-9)


def _world_point(b_bar, theta, d, xy_bar, z_bar, psi) -> np.ndarray:
    """Hand-written rotation (3) in the edge frame, back to the world (3-vector)."""
    n = np.array([math.cos(theta), math.sin(theta)])
    t = np.array([-math.sin(theta), math.cos(theta)])
    x_rel = n @ (xy_bar - b_bar) - d  # from the pivot, along the normal
    y_rel = t @ (xy_bar - b_bar)
    x = x_rel * math.cos(psi) + z_bar * math.sin(psi)
    z = z_bar * math.cos(psi) - x_rel * math.sin(psi)
    return np.concatenate([b_bar + (d + x) * n + y_rel * t, [z]])


def test_general_tilting_state_matches_a_finite_difference_moment_balance(robot, plant):
    """Moving base, moving upper body (along and across the edge), yaw rate and an oblique push: ψ̈,
    the CoP on the edge and the normal force against moments about the edge of two point masses whose
    accelerations are finite differences of the hand-written rotation (3)."""
    P = robot.params
    axis = "right"
    normal, d_edge = edge_geometry(robot, *EDGES[axis])
    force = np.array([-30.0, -45.0, 10.0])
    push = Push(force=tuple(force), height=PUSH_HEIGHT, start=0.0, duration=1.0)
    plant.reset(yaw=0.3, tilt_axis=axis, psi=0.15, psi_dot=0.8)
    command = Command(
        base_velocity=np.array([-0.1, 0.05]), yaw_rate=0.7, upper_body_velocity=np.array([0.2, -0.1])
    )
    s = plant.step(command, 0.05, [push])
    assert s.tilt_axis == axis and s.psi > 0.1

    theta = s.yaw + math.atan2(normal[1], normal[0])
    offset = s.c - s.b  # (x, y) × (position, velocity, acceleration) of c̄ − b̄

    def points(tau: float, psi_ddot: float) -> list[np.ndarray]:
        """b, c and the push point at time s.t + tau, coordinates extrapolated to second order."""
        b_bar = s.b[:, 0] + s.b[:, 1] * tau + 0.5 * s.b[:, 2] * tau**2
        o = offset[:, 0] + offset[:, 1] * tau + 0.5 * offset[:, 2] * tau**2
        th = theta + s.yaw_rate * tau
        psi = s.psi + s.psi_dot * tau + 0.5 * psi_ddot * tau**2
        return [
            _world_point(b_bar, th, d_edge, b_bar, P.l, psi),
            _world_point(b_bar, th, d_edge, b_bar + o, P.h, psi),
            _world_point(b_bar, th, d_edge, b_bar, PUSH_HEIGHT, psi),
        ]

    n3 = np.array([math.cos(theta), math.sin(theta), 0.0])
    t3 = np.array([-math.sin(theta), math.cos(theta), 0.0])
    pivot = np.concatenate([s.b[:, 0], [0.0]]) + d_edge * n3
    gravity = np.array([0.0, 0.0, P.g])

    def balance(psi_ddot: float) -> tuple[np.ndarray, float]:
        """Moment about the pivot of the inertial, gravity and push forces; vertical contact force."""
        h = 1e-4
        before, now, after = points(-h, psi_ddot), points(0.0, psi_ddot), points(h, psi_ddot)
        acc = [(a - 2 * m + b) / h**2 for a, m, b in zip(after, now, before, strict=True)]
        moment = sum(
            np.cross(now[i] - pivot, mass * (acc[i] + gravity)) for i, mass in enumerate((P.m_b, P.m_c))
        )
        moment = moment - np.cross(now[2] - pivot, force)
        normal_force = P.m_b * (acc[0][2] + P.g) + P.m_c * (acc[1][2] + P.g) - force[2]
        return moment, normal_force

    r0, r1 = (balance(x)[0] @ t3 for x in (0.0, 1.0))
    psi_ddot = -r0 / (r1 - r0)  # the moment about the edge is affine in ψ̈
    assert s.psi_ddot == pytest.approx(psi_ddot, rel=1e-5)
    moment, normal_force = balance(psi_ddot)
    assert plant.contact_normal_force == pytest.approx(normal_force, rel=1e-5)
    along = (moment @ n3) / normal_force  # where on the edge the contact moment vanishes
    np.testing.assert_allclose(s.cop, (pivot + along * t3)[:2], atol=1e-6)


def test_small_angles_follow_the_linear_tilt_relation_7(robot, plant):
    """(7) neglects the pivot inertia M d² against Σ m z̄²: to first order in ψ, ψ̈_plant (1 + ε) equals
    the ψ̈ of (7), ε = M d² / (m_b l² + m_c h²) ≈ 3 %."""
    P = robot.params
    _, d_front = edge_geometry(robot, *EDGES["front"])
    eps = P.total_mass * d_front**2 / (P.m_b * P.l**2 + P.m_c * P.h**2)
    for psi0 in (0.002, 0.01):
        plant.reset(tilt_axis="front", psi=psi0)
        # a gentle forward velocity command: the pivot accelerates at ~1 m/s² toward the tilt
        s = plant.step(Command(base_velocity=np.array([0.02, 0.0])), 0.001, [])
        b, c = s.b[0], s.c[0]
        assert b[2] > 0.5
        r0 = float(tilt_relation_residual(P, d_front, b[0], c[0], b[2], c[2], s.psi, 0.0))
        r1 = float(tilt_relation_residual(P, d_front, b[0], c[0], b[2], c[2], s.psi, 1.0))
        psi_ddot_7 = -r0 / (r1 - r0)
        assert s.psi_ddot * (1 + eps) == pytest.approx(psi_ddot_7, rel=2e-3)
        assert s.psi_ddot == pytest.approx(psi_ddot_7, rel=0.04)  # plain agreement within ε


# ------------------------------------------------------------------------------------------------
# Actuation
# ------------------------------------------------------------------------------------------------


def test_base_tracks_the_commanded_velocity_through_the_saturated_loop(robot, plant):
    a_max = robot.limits.base_acceleration
    plant.reset()
    v_cmd = 0.3
    states = run(plant, Command(base_velocity=np.array([v_cmd, 0.0])), 1.0, period=0.005)
    # saturated at a_max until v_cmd − v = τ a_max, then exponential
    t_sat = (v_cmd - TAU_B * a_max) / a_max
    for s in states:
        expected = a_max * s.t if s.t <= t_sat else v_cmd - TAU_B * a_max * math.exp(-(s.t - t_sat) / TAU_B)
        assert s.b[0, 1] == pytest.approx(expected, abs=1e-6)
        assert abs(s.b[0, 2]) <= a_max + 1e-12
    assert abs(states[-1].b[0, 1] - v_cmd) < 1e-9
    assert all(s.tilt_axis is None for s in states)


def test_upper_body_offset_stays_in_the_reach_box(robot, plant):
    plant.reset(yaw=math.pi / 2)
    reach_x, reach_y = robot.limits.upper_body_reach
    # world +x is the base's −y: the offset saturates at the lateral reach
    s = run(plant, Command(upper_body_velocity=np.array([0.5, 0.0])), 0.6)[-1]
    np.testing.assert_allclose(s.c[:, 0] - s.b[:, 0], [reach_y, 0.0], atol=1e-9)


def test_moving_base_braking_hard_tilts_forward(robot, plant):
    P = robot.params
    a_max = robot.limits.base_acceleration
    _, d_front = edge_geometry(robot, *EDGES["front"])
    # (2) at full deceleration puts the CoP beyond the front edge: the braking must lift the back wheel
    assert (P.m_b * P.l + P.m_c * P.h) * a_max / (P.total_mass * P.g) > d_front
    plant.reset(base_velocity=np.array([0.3, 0.0]))
    cruising = run(plant, Command(base_velocity=np.array([0.3, 0.0])), 0.2)
    assert all(s.tilt_axis is None for s in cruising)
    states = run(plant, Command(), 1.0, period=0.005)
    assert max(s.psi for s in states) > 1e-3
    assert {s.tilt_axis for s in states} - {None} == {"front"}
    assert [e.kind for e in plant.events] == ["liftoff", "touchdown"]
    assert plant.last_impact_rate < 0.0
    assert not states[-1].fallen and states[-1].tilt_axis is None


# ------------------------------------------------------------------------------------------------
# Pushes, falls, interface
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("profile,fraction", [("constant", 1.0), ("ramp", 0.5), ("half_sine", 2.0 / math.pi)])
def test_push_profiles_integrate_to_the_expected_impulse(plant, profile, fraction):
    F, T = 120.0, 0.25
    push = Push(force=(F, -0.5 * F, 0.0), height=PUSH_HEIGHT, start=0.3, duration=T, profile=profile)
    n = 20_000
    t = 0.2 + (np.arange(n) + 0.5) * (0.5 / n)  # midpoint rule over [0.2, 0.7]
    impulse = sum(push.force_at(ti) for ti in t) * (0.5 / n)
    np.testing.assert_allclose(impulse, fraction * T * np.array([F, -0.5 * F, 0.0]), rtol=1e-4, atol=1e-6)
    plant.reset()
    s = plant.step(Command(), 0.4, [push])
    np.testing.assert_allclose(s.push_force, push.force_at(0.4), atol=1e-12)


def test_no_nan_after_falling(robot, plant):
    plant.reset()
    push = Push(force=(400.0, 50.0, 0.0), height=PUSH_HEIGHT, start=0.0, duration=0.3)
    states = run(plant, Command(), 2.0, [push])
    assert states[-1].fallen
    assert plant.events[-1].kind == "fall"
    fallen_at = next(s.t for s in states if s.fallen)
    states += run(plant, Command(base_velocity=np.array([1.0, 1.0]), yaw_rate=1.0), 1.0, [push])
    after = [s for s in states if s.t >= fallen_at]
    for s in after:
        assert s.fallen
        assert s.psi >= ReducedPlantConfig().fallen_angle
        for value in (s.b, s.c, s.cop, [s.psi, s.psi_dot, s.psi_ddot, s.yaw]):
            assert np.all(np.isfinite(value))
    assert after[-1].t == pytest.approx(3.0)


def test_observe_is_a_copy_of_truth(plant):
    plant.reset(base_velocity=np.array([0.1, 0.0]))
    plant.step(Command(base_velocity=np.array([0.1, 0.0])), 0.1, [])
    seen = plant.observe()
    seen.b[0, 0] = 99.0
    seen.cop[:] = 99.0
    truth = plant.truth()
    assert truth.b[0, 0] == pytest.approx(0.01, abs=1e-12)
    assert truth.cop[0] != 99.0
    assert plant.name == "reduced"


def test_step_durations_that_are_not_multiples_of_the_internal_step(plant):
    plant.reset(base_velocity=np.array([0.2, -0.1]))
    s = plant.step(Command(base_velocity=np.array([0.2, -0.1])), 0.0125, [])
    assert s.t == pytest.approx(0.0125)
    np.testing.assert_allclose(s.b[:, 0], [0.2 * 0.0125, -0.1 * 0.0125], atol=1e-12)


def test_a_three_second_run_is_fast(robot, plant):
    """3 s at 1 ms internal steps, tilting all along, in well under 3 s of wall time."""
    P = robot.params
    _, d_front = edge_geometry(robot, *EDGES["front"])
    psi_tip = math.atan(d_front * P.total_mass / (P.m_b * P.l + P.m_c * P.h))
    plant.reset(tilt_axis="front", psi=psi_tip - 1e-7)  # balanced over the edge: hovers for seconds
    push = Push(force=(1e-6, 0.0, 0.0), height=PUSH_HEIGHT, start=0.0, duration=5.0)  # a push is active
    start = time.perf_counter()
    states = run(plant, Command(), 3.0, [push], period=0.02)
    elapsed = time.perf_counter() - start
    assert all(s.tilt_axis == "front" and not s.fallen for s in states)
    assert elapsed < 1.5, f"3 s simulated took {elapsed:.2f} s"


@pytest.mark.parametrize(
    "kwargs,field",
    [
        ({"base_velocity_time_constant": 0.0}, "base_velocity_time_constant"),
        ({"upper_body_time_constant": 2.0}, "upper_body_time_constant"),
        ({"internal_step": 0.006}, "internal_step"),
        ({"internal_step": -1e-3}, "internal_step"),
        ({"fallen_angle": 2.0}, "fallen_angle"),
        ({"fallen_angle": float("nan")}, "fallen_angle"),
        ({"clamp_base_velocity": 1}, "clamp_base_velocity"),
    ],
)
def test_config_rejects_bad_values_with_one_line_naming_the_field(kwargs, field):
    with pytest.raises(ValueError) as err:
        ReducedPlantConfig(**kwargs)
    assert isinstance(err.value, ConfigError)
    message = str(err.value)
    assert field in message and "\n" not in message


def test_reset_rejects_bad_initial_states(plant):
    with pytest.raises(ValueError, match="axis"):
        plant.reset(tilt_axis="back")
    with pytest.raises(ValueError, match="psi"):
        plant.reset(tilt_axis="front", psi=-0.1)
    with pytest.raises(ValueError, match="base_velocity"):
        plant.reset(base_velocity=np.array([np.nan, 0.0]))
