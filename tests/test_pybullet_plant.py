"""The PyBullet plant against hand-written statics, kinematics and the tip-over closed form.

Expected values come from the link table (whole-body CoM, wheel contacts) solved here by hand, from
the commanded motion, or from the moment balance about the front edge; never from the plant's output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pybullet")

from toolbox.estimation.imu import ImuSample  # noqa: E402
from toolbox.exceptions import ConfigError  # noqa: E402
from toolbox.model.kinematics import base_geometry, load_link_table  # noqa: E402
from toolbox.plants.base import Command, PlantState, Push  # noqa: E402
from toolbox.plants.pybullet.plant import PybulletPlant, PybulletPlantConfig  # noqa: E402

G = 9.81
PUSH_HEIGHT = 0.9  # m, on the torso


@pytest.fixture(scope="module")
def plant(robot):
    plant = PybulletPlant(robot)
    yield plant
    plant.close()


@pytest.fixture(scope="module")
def geometry():
    return base_geometry(load_link_table(), "StandInit")


def _finite(state: PlantState) -> bool:
    arrays = (state.b, state.c, state.cop, state.push_force)
    scalars = (state.psi, state.psi_dot, state.psi_ddot, state.yaw, state.yaw_rate)
    return all(np.all(np.isfinite(a)) for a in arrays) and all(math.isfinite(s) for s in scalars)


# ------------------------------------------------------------------------------------------------
# Standing
# ------------------------------------------------------------------------------------------------


def test_standing_wheel_loads_match_statics(plant, geometry):
    """Three-point statics solved by hand: ΣN = Mg, Σ N·x = Mg·x_G, Σ N·y = Mg·y_G with the whole-body
    CoM of the link table and the wheel contact points (wheel centre projected on the ground)."""
    plant.reset()
    plant.step(Command(), 0.3, [])
    names = list(geometry.wheel_contacts)
    (x1, y1, _), (x2, y2, _), (x3, y3, _) = (geometry.wheel_contacts[w] for w in names)
    xg, yg = geometry.whole_com[:2]
    W = geometry.total_mass * G
    A = np.array([[1.0, 1.0, 1.0], [x1, x2, x3], [y1, y2, y3]])
    expected = dict(zip(names, np.linalg.solve(A, [W, W * xg, W * yg]), strict=True))
    measured = plant.wheel_normal_forces
    for w in names:
        assert measured[w] == pytest.approx(expected[w], rel=0.02), (w, measured, expected)
    assert sum(measured.values()) == pytest.approx(W, rel=0.01)
    assert plant.contact_forces().body_normal_force == 0.0


def test_standing_state(plant, geometry):
    for yaw in (0.0, 1.0):
        s0 = plant.reset(yaw=yaw)
        s = plant.step(Command(), 0.5, [])
        for state in (s0, s):
            assert state.tilt_axis is None and state.psi == 0.0 and not state.fallen
            assert set(state.wheels_in_contact) == {"front_left", "front_right", "back"}
            assert np.abs(state.b[:, 0]).max() < 1e-4  # the base CoM stays over the origin
            assert abs(state.yaw - yaw) < 1e-4
        assert np.abs(s.b[:, 1:]).max() < 1e-3 and abs(s.yaw_rate) < 1e-3
        # the upper body in StandInit: c̄ − b̄ is the link table's offset, turned by the yaw
        offset = geometry.upper_com[:2] - geometry.base_com[:2]
        c, sn = math.cos(yaw), math.sin(yaw)
        assert np.allclose(
            s.c[:, 0] - s.b[:, 0], [c * offset[0] - sn * offset[1], sn * offset[0] + c * offset[1]], atol=1e-3
        )


def test_imu_standing_measures_gravity_in_the_base_frame(plant):
    plant.reset(yaw=0.7)
    plant.step(Command(), 0.2, [])
    imu = plant.imu_sample()
    assert isinstance(imu, ImuSample)
    assert np.allclose(imu.accel, [0.0, 0.0, G], atol=0.02)
    assert np.abs(imu.gyro).max() < 1e-3


def test_imu_measures_the_base_acceleration_in_its_frame(plant):
    """A velocity ramp of 1 m/s² along world x (command updated every physics step), robot heading
    0.9 rad: the accelerometer reads the acceleration turned into the base frame, plus g up."""
    yaw, a = 0.9, 1.0
    plant.reset(yaw=yaw)
    for k in range(600):
        s = plant.step(Command(base_velocity=np.array([a * (k + 1) * 1e-3, 0.0])), 1e-3, [])
    imu = plant.imu_sample()
    expected = [math.cos(yaw) * a, -math.sin(yaw) * a, G]
    assert np.allclose(imu.accel, expected, atol=0.03), imu.accel
    assert np.allclose(s.b[:, 2], [a, 0.0], atol=0.03) and s.b[0, 1] == pytest.approx(0.6, abs=0.01)


# ------------------------------------------------------------------------------------------------
# Driving: holonomic, heading-independent
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("heading,yaw", [(0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (0.3, 1.2)])
def test_driving_tracks_the_command_without_heading_drift(plant, heading, yaw):
    """0.5 m/s in the world direction ``heading`` with the yaw held (last case: yaw ≠ direction):
    velocity within 2 % of the command, distance within 2 %, heading drift < 0.01 rad over 2 s."""
    v = 0.5 * np.array([math.cos(heading), math.sin(heading)])
    plant.reset(base_velocity=v, yaw=yaw)
    worst = 0.0
    for _ in range(100):  # 2 s at 20 ms
        s = plant.step(Command(base_velocity=v), 0.02, [])
        worst = max(worst, float(np.linalg.norm(s.b[:, 1] - v)))
    assert worst < 0.02 * 0.5, worst
    assert np.linalg.norm(s.b[:, 0] - 2.0 * v) < 0.02 * 1.0
    assert abs(s.yaw - yaw) < 0.01
    assert s.tilt_axis is None and len(s.wheels_in_contact) == 3 and not s.fallen
    assert np.allclose(plant.imu_sample().accel, [0.0, 0.0, G], atol=0.05)


def test_yaw_rate_command_turns_the_base(plant):
    plant.reset()
    for _ in range(50):
        s = plant.step(Command(yaw_rate=0.5), 0.02, [])
    assert s.yaw == pytest.approx(0.5, abs=0.02)  # 1 s at 0.5 rad/s (a few ms of lag)
    assert s.yaw_rate == pytest.approx(0.5, rel=0.02)
    assert np.abs(s.b[:, 0]).max() < 0.01


def test_upper_body_velocity_moves_the_upper_body_offset(plant):
    s0 = plant.reset(yaw=0.8)
    u = np.array([0.1, -0.06])
    for _ in range(25):
        plant.step(Command(upper_body_velocity=u), 0.02, [])
    s = plant.step(Command(), 0.2, [])  # settle the joints' lag
    moved = (s.c[:, 0] - s.b[:, 0]) - (s0.c[:, 0] - s0.b[:, 0])
    assert np.allclose(moved, 0.5 * u, atol=0.002)
    assert len(s.wheels_in_contact) == 3


# ------------------------------------------------------------------------------------------------
# Pushes
# ------------------------------------------------------------------------------------------------


def _push_from_behind(plant, force: float, duration: float = 2.0, stop_psi: float = 0.3):
    """Constant push along +x (robot yaw 0), wheels held (zero command); returns the largest tilt
    about 'front', the smallest back-wheel load and the last state."""
    plant.reset()
    push = Push(force=(force, 0.0, 0.0), height=PUSH_HEIGHT, start=0.0, duration=duration)
    max_psi, min_back = 0.0, math.inf
    for _ in range(int(round(duration / 0.02))):
        s = plant.step(Command(), 0.02, [push])
        if s.tilt_axis == "front":
            max_psi = max(max_psi, s.psi)
        min_back = min(min_back, plant.wheel_normal_forces["back"])
        if s.fallen or max_psi > stop_psi:
            break
    return max_psi, min_back, s


def test_push_from_behind_tilts_about_the_front_axis(plant):
    max_psi, min_back, s = _push_from_behind(plant, 45.0, duration=1.0, stop_psi=0.15)
    assert max_psi > 0.1 and s.tilt_axis == "front" and s.psi_dot > 0.0
    assert min_back < 1e-6  # the back wheel is off the ground
    assert set(s.wheels_in_contact) == {"front_left", "front_right"}
    assert [e.kind for e in plant.events][:1] == ["liftoff"] and plant.events[0].axis == "front"
    assert np.allclose(s.push_force, [45.0, 0.0, 0.0])


def test_short_push_lifts_off_then_lands(plant):
    plant.reset()
    push = Push(force=(40.0, 0.0, 0.0), height=PUSH_HEIGHT, start=0.0, duration=0.2)
    max_psi = 0.0
    for _ in range(40):
        s = plant.step(Command(), 0.02, [push])
        max_psi = max(max_psi, s.psi)
    kinds = [(e.kind, e.axis) for e in plant.events]
    assert kinds[:2] == [("liftoff", "front"), ("touchdown", "front")]
    assert 0.01 < max_psi < 0.2 and not s.fallen and len(s.wheels_in_contact) == 3
    assert plant.events[1].psi_dot < -0.1 and plant.last_impact_rate is not None


def test_bar_positions_undo_the_tilt(plant, geometry):
    """Tilt the standing robot by hand about the line through the front wheels' centres: the bar
    positions are the untilted CoMs (white box: sets the simulator's base pose)."""
    s0 = plant.reset()
    T = plant._base_link_pose()
    centres = [
        T @ np.append(geometry.wheel_centres[w] - [0, 0, geometry.ground_height], 1.0)
        for w in ("front_left", "front_right")
    ]
    pivot = 0.5 * (centres[0][:3] + centres[1][:3])
    psi = 0.2  # about +y: the base leans forward, over the front edge
    c, sn = math.cos(psi), math.sin(psi)
    R = np.array([[c, 0.0, sn], [0.0, 1.0, 0.0], [-sn, 0.0, c]])
    T_tilted = np.eye(4)
    T_tilted[:3, :3] = R @ T[:3, :3]
    T_tilted[:3, 3] = pivot + R @ (T[:3, 3] - pivot)
    plant._set_base_link_pose(T_tilted)
    plant._refresh()
    sample = plant._sample()
    assert np.allclose(sample.b, s0.b[:, 0], atol=1e-9) and np.allclose(sample.c, s0.c[:, 0], atol=1e-9)
    assert abs(sample.yaw - s0.yaw) < 1e-6
    plant.reset()


def test_small_push_does_not_tilt(plant):
    max_psi, min_back, s = _push_from_behind(plant, 15.0, duration=0.6)
    assert max_psi == 0.0 and min_back > 20.0 and s.tilt_axis is None


def test_tip_over_threshold_matches_the_closed_form(plant, geometry):
    """The smallest constant push at z_F that tips the robot with its wheels held: F·z_F = M·g·d_front
    (moment balance about the front edge at the start of the tilt, d_front from the base CoM
    projection) within 10 %; found by bisection over 2 s runs (~2-3 s of wall time)."""
    lo, hi = 10.0, 60.0
    assert _push_from_behind(plant, lo)[0] < 0.01 and _push_from_behind(plant, hi)[0] > 0.1
    for _ in range(7):
        mid = 0.5 * (lo + hi)
        max_psi, _, s = _push_from_behind(plant, mid)
        if max_psi > 0.1 or s.fallen:
            hi = mid
        else:
            lo = mid
    threshold = 0.5 * (lo + hi)
    d_front = geometry.edge_distance("front_left", "front_right")
    closed_form = geometry.total_mass * G * d_front / PUSH_HEIGHT
    assert threshold == pytest.approx(closed_form, rel=0.10), (threshold, closed_form)


@pytest.mark.parametrize("direction", [(1.0, 0.0), (-0.6, 0.8)])
def test_very_strong_push_falls_without_nan(plant, direction):
    plant.reset()
    f = 500.0
    push = Push(force=(f * direction[0], f * direction[1], 0.0), height=PUSH_HEIGHT, start=0.05, duration=0.2)
    fallen_at = None
    for k in range(75):  # 1.5 s
        s = plant.step(Command(), 0.02, [push])
        assert _finite(s), s
        if s.fallen and fallen_at is None:
            fallen_at = k
    assert fallen_at is not None and s.fallen  # latched
    assert any(e.kind == "fall" for e in plant.events)
    assert all(math.isfinite(v) for v in plant.wheel_normal_forces.values())


# ------------------------------------------------------------------------------------------------
# Interface details
# ------------------------------------------------------------------------------------------------


def test_observe_uses_a_given_estimator(robot):
    class Recorder:
        def __init__(self):
            self.calls = []
            self.resets = 0

        def reset(self):
            self.resets += 1

        def update(self, t, imu_sample, joint_positions, wheel_velocities):
            self.calls.append((t, imu_sample, joint_positions, wheel_velocities))
            return PlantState(t=t, b=np.zeros((2, 3)), c=np.ones((2, 3)))

    estimator = Recorder()
    plant = PybulletPlant(robot, PybulletPlantConfig(estimator_period=0.005), estimator=estimator)
    try:
        plant.step(Command(), 0.02, [])
        assert estimator.resets == 1
        assert len(estimator.calls) == 1 + 4  # at reset, then every 5 ms
        t, imu, joints, wheels = estimator.calls[-1]
        assert t == pytest.approx(0.02) and isinstance(imu, ImuSample)
        assert {"HipPitch", "HipRoll", "KneePitch"} <= set(joints) and set(wheels) == set(
            robot.wheel_positions
        )
        assert np.all(plant.observe().c == 1.0)
        assert plant.truth().c[0, 0] != 1.0
    finally:
        plant.close()


def test_config_validation_and_rollers(robot):
    for bad in (
        {"timestep": 0.0},
        {"friction": -1.0},
        {"wheel_model": "tracks"},
        {"ik_joints": ("HeadYaw",)},
        {"fallen_angle": 2.0},
        {"gui": 1},
    ):
        with pytest.raises(ConfigError):
            PybulletPlantConfig(**bad)
    with pytest.raises(NotImplementedError, match="rollers"):
        PybulletPlant(robot, PybulletPlantConfig(wheel_model="rollers"))


def test_bad_arguments(plant):
    with pytest.raises(ValueError):
        plant.reset(base_velocity=[1.0])
    with pytest.raises(ValueError):
        plant.step(Command(base_velocity=np.array([math.nan, 0.0])), 0.02, [])
    with pytest.raises(ValueError):
        plant.step(Command(), -1.0, [])


def test_truth_is_a_fresh_object_each_call(plant):
    plant.reset()
    plant.step(Command(), 0.04, [])
    a = plant.truth()
    a.b[:] = 99.0
    a.cop[:] = 99.0
    b = plant.truth()
    assert b is not a and np.abs(b.b).max() < 1.0 and np.abs(b.cop).max() < 1.0


def test_wheel_speeds_at_reset_are_those_of_the_initial_velocity(plant, geometry):
    """The wheel sensors are consistent with the state from t = 0: rolling speed r_i · v / radius."""
    v = np.array([0.4, -0.2])
    plant.reset(base_velocity=v, yaw=0.3)
    c, sn = math.cos(0.3), math.sin(0.3)
    v_base = np.array([c * v[0] + sn * v[1], -sn * v[0] + c * v[1]])
    speeds = plant.wheel_velocities()
    for w, r in geometry.rolling_directions.items():
        assert speeds[w] == pytest.approx(float(r @ v_base) / geometry.wheel_radius, abs=1e-3)


@pytest.mark.parametrize("joints", [("HipRoll", "HipPitch"), ("HipRoll", "HipPitch", "KneePitch")])
def test_fast_chain_offset_is_the_lumped_chain(robot, joints):
    """The IK's trigonometric form of the upper-body CoM equals the chain it was built from."""
    p = PybulletPlant(robot, PybulletPlantConfig(ik_joints=joints))
    try:
        assert p._ik_offset.exact
        rng = np.random.default_rng(1)
        for q in rng.uniform(-1.0, 1.0, size=(20, len(joints))):
            expected = p._ik_chain.com(q)[:2] - p._ik_b
            np.testing.assert_allclose(p.upper_body_offset(q), expected, atol=1e-12)
            J = np.array(p._ik_offset.jacobian(q)).T
            np.testing.assert_allclose(J, p._ik_chain.jacobian(q)[:2], atol=1e-8)
        target = np.array([0.05, -0.03])
        np.testing.assert_allclose(p.upper_body_offset(p.solve_ik(target)), target, atol=1e-6)
    finally:
        p.close()


def test_upper_body_collides_with_the_ground_once_it_comes_near(plant):
    """Standing, the upper links' ground collisions are off (never near the ground); after a fall they
    are on, and the torso lies on the floor instead of going through it."""
    import pybullet

    plant.reset()
    assert not plant._upper_collisions
    plant.reset()
    push = Push(force=(500.0, 0.0, 0.0), height=PUSH_HEIGHT, start=0.05, duration=0.2)
    for _ in range(100):  # 2 s
        s = plant.step(Command(), 0.02, [push])
    assert s.fallen and plant._upper_collisions
    lowest = min(
        pybullet.getAABB(plant._body, i, physicsClientId=plant._cid)[0][2] for i in plant._upper_indices
    )
    assert lowest > -0.02
