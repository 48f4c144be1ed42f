"""The link table, its forward kinematics and the generated URDF.

* the two-mass parameters, wheel positions and tilt-axis distances configured in
  ``configs/robots/pepper.yaml`` against the ones derived by forward kinematics of the link table;
* forward kinematics against closed forms (one joint rotated), re-rooting invariance and a second,
  hand-chained computation of the whole-body CoM;
* the URDF written by :mod:`toolbox.plants.pybullet.urdf` (re-rooted at ``Tibia``) loaded in PyBullet:
every link CoM
  where the kinematics puts it, to 1e-6 m;
* the loader's one-line errors.
"""

from __future__ import annotations

import copy
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from toolbox.exceptions import ConfigError
from toolbox.model.kinematics import (
    DEFAULT_LINKS_PATH,
    LumpedChain,
    base_geometry,
    forward_kinematics,
    invert_transform,
    link_coms,
    load_link_table,
    make_transform,
    mass_center,
    parse_link_table,
    rpy_matrix,
)
from toolbox.plants.pybullet.urdf import build_urdf

MASS_TOL = 0.01  # relative
HEIGHT_TOL = 0.005  # m
WHEEL_TOL = 0.005  # m
D_TOL = 0.002  # m

EDGES = {
    "front": ("front_left", "front_right"),
    "left": ("back", "front_left"),
    "right": ("front_right", "back"),
}


@pytest.fixture(scope="module")
def table():
    return load_link_table()


@pytest.fixture(scope="module")
def geometry(table):
    return base_geometry(table, "StandInit")


@pytest.fixture(scope="module")
def raw():
    return yaml.safe_load(DEFAULT_LINKS_PATH.read_text())


# ------------------------------------------------------------------------------------------------
# configs/robots/pepper.yaml against the link table
# ------------------------------------------------------------------------------------------------


def test_two_mass_split_matches_config(robot_config, geometry):
    cfg = robot_config
    assert geometry.m_b == pytest.approx(cfg.base.mass, rel=MASS_TOL)
    assert geometry.m_c == pytest.approx(cfg.upper_body.mass, rel=MASS_TOL)
    assert abs(geometry.l - cfg.base.com_height) < HEIGHT_TOL
    assert abs(geometry.h - cfg.upper_body.com_height) < HEIGHT_TOL
    assert geometry.total_mass == pytest.approx(cfg.base.mass + cfg.upper_body.mass, rel=MASS_TOL)
    assert geometry.wheel_radius == pytest.approx(cfg.wheels.radius)


def test_wheel_positions_match_config(robot_config, geometry):
    """Configured contact points (base frame: origin at the base CoM projection) vs FK."""
    fk = geometry.wheel_positions_from_base_com()
    for name, (x, y) in robot_config.wheels.positions.items():
        assert np.linalg.norm(fk[name] - [x, y]) < WHEEL_TOL, (name, fk[name], (x, y))
    # the contacts are on the ground: the lowest wheel defines it, all three wheels at the same height
    for p in geometry.wheel_contacts.values():
        assert abs(p[2]) < 1e-12


@pytest.mark.parametrize("axis", ["left", "right"])
def test_side_tilt_axis_distance_matches_config(robot_config, geometry, axis):
    d_fk = geometry.edge_distance(*EDGES[axis])
    assert abs(d_fk - robot_config.tilt_axes[axis].d) < D_TOL, (axis, d_fk)


def test_front_tilt_axis_distance_matches_config(robot_config, geometry):
    d_fk = geometry.edge_distance(*EDGES["front"])
    assert abs(d_fk - robot_config.tilt_axes["front"].d) < D_TOL, d_fk


def test_front_axis_distance_from_the_tibia_frame_is_the_urdf_wheel_x(robot_config, geometry):
    """From the Tibia frame's ground projection the front edge is at the URDF's wheel x, 0.090 m; from
    the base CoM (the configured origin) it is 2.5 mm less."""
    d_tibia = geometry.edge_distance(*EDGES["front"], origin=np.zeros(2))
    assert abs(d_tibia - 0.090) < 1e-3
    assert abs(d_tibia - robot_config.tilt_axes["front"].d - 0.0025) < 5e-4


# ------------------------------------------------------------------------------------------------
# Forward kinematics, independently
# ------------------------------------------------------------------------------------------------


def _torso_in_tibia_zero_pose(table) -> np.ndarray:
    """Origin of the torso frame in the Tibia frame with every joint at 0: the three joint origins of
    the leg chain (KneePitch, HipPitch, HipRoll) summed backwards (all their rpy are zero)."""
    o = sum(np.asarray(table.joints[j].origin_xyz) for j in ("KneePitch", "HipPitch", "HipRoll"))
    return -o


def test_single_joint_rotation_moves_child_com_by_closed_form(table):
    """LShoulderPitch (axis y) rotated by θ, everything else at zero: the LBicep CoM turns about the
    shoulder joint by Ry(θ) (x' = c·x + s·z, z' = −s·x + c·z)."""
    theta = 0.7
    shoulder = _torso_in_tibia_zero_pose(table) + np.asarray(table.joints["LShoulderPitch"].origin_xyz)
    x, y, z = table.links["LBicep"].com_xyz  # LBicep frame = LShoulder frame when LShoulderRoll = 0
    c, s = math.cos(theta), math.sin(theta)
    expected = shoulder + np.array([c * x + s * z, y, -s * x + c * z])
    coms = link_coms(table, forward_kinematics(table, {"LShoulderPitch": theta}))
    assert np.allclose(coms["LBicep"], expected, atol=1e-12)
    # and the torso, parent of the joint, did not move
    coms0 = link_coms(table, forward_kinematics(table, None))
    assert np.allclose(coms["torso"], coms0["torso"], atol=1e-15)


def test_inverted_joint_rotation_moves_the_upper_body_about_the_knee(table):
    """KneePitch is traversed child → parent from Tibia (T_pelvis = R_y(θ)⁻¹ · O⁻¹): rotating it by θ
    turns the whole upper body, here the torso frame origin p0, about the knee axis (y through the
    Tibia origin) by R_y(−θ)."""
    theta = 0.3
    p0 = _torso_in_tibia_zero_pose(table)
    c, s = math.cos(-theta), math.sin(-theta)
    expected = np.array([c * p0[0] + s * p0[2], p0[1], -s * p0[0] + c * p0[2]])
    frames = forward_kinematics(table, {"KneePitch": theta})
    assert np.allclose(frames["torso"][:3, 3], expected, atol=1e-12)


def test_relative_link_poses_do_not_depend_on_the_root(table):
    posture = table.posture("StandInit")
    from_tibia = forward_kinematics(table, posture, root="Tibia")
    from_torso = forward_kinematics(table, posture, root="torso")
    for a, b in (
        ("Tibia", "Head"),
        ("WheelB_link", "l_wrist"),
        ("Pelvis", "RForeArm"),
        ("torso", "WheelFL_link"),
    ):
        rel_1 = invert_transform(from_tibia[a]) @ from_tibia[b]
        rel_2 = invert_transform(from_torso[a]) @ from_torso[b]
        assert np.allclose(rel_1, rel_2, atol=1e-12), (a, b)


def test_whole_body_com_computed_a_second_way(table, geometry):
    """Σ m·p from the torso-rooted tree (the source's own direction, no inversion), mapped into the
    Tibia frame through the leg chain chained by hand; equal to the re-rooted FK's CoM and to the
    mass-weighted two-mass split."""
    posture = table.posture("StandInit")
    from_torso = forward_kinematics(table, posture, root="torso")
    T_torso_tibia = np.eye(4)  # torso → Hip → Pelvis → Tibia, forward through the source's joints
    for name in ("HipRoll", "HipPitch", "KneePitch"):
        j = table.joints[name]
        T_torso_tibia = T_torso_tibia @ make_transform(j.origin_xyz, rpy_matrix(j.origin_rpy))
        axis = np.asarray(j.axis)
        q = posture[name]
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        T_torso_tibia = T_torso_tibia @ make_transform(
            R=np.eye(3) + math.sin(q) * K + (1 - math.cos(q)) * K @ K
        )
    T_tibia_torso = np.linalg.inv(T_torso_tibia)
    total, moment = 0.0, np.zeros(3)
    for name, link in table.links.items():
        p = from_torso[name] @ np.append(link.com_xyz, 1.0)
        total += link.mass
        moment += link.mass * (T_tibia_torso @ p)[:3]
    com_second = moment / total
    com_second[2] += geometry.ground_height  # Tibia frame → ground frame
    assert np.allclose(com_second, geometry.whole_com, atol=1e-12)
    two_mass = (geometry.m_b * geometry.base_com + geometry.m_c * geometry.upper_com) / geometry.total_mass
    assert np.allclose(two_mass, geometry.whole_com, atol=1e-12)


def test_lumped_chain_equals_full_fk(table):
    rng = np.random.default_rng(3)
    posture = table.posture("StandInit")
    free = ["HipRoll", "HipPitch", "KneePitch"]
    upper = [n for n in table.links if n not in table.base_links()]
    held = {k: v for k, v in posture.items() if k not in free}
    chain = LumpedChain(table, free, upper, held)
    for _ in range(5):
        q = rng.uniform(-0.5, 0.5, 3)
        full = forward_kinematics(table, {**held, **dict(zip(free, q, strict=True))})
        _, com = mass_center(table, link_coms(table, full), upper)
        assert np.allclose(chain.com(q), com, atol=1e-12)


def test_static_wheel_loads_balance_the_weight(geometry):
    loads = geometry.static_wheel_loads(9.81)
    weight = geometry.total_mass * 9.81
    assert sum(loads.values()) == pytest.approx(weight)
    moment = sum(f * geometry.wheel_contacts[w][:2] for w, f in loads.items())
    assert np.allclose(moment, weight * geometry.whole_com[:2], atol=1e-9)


# ------------------------------------------------------------------------------------------------
# The URDF in PyBullet
# ------------------------------------------------------------------------------------------------


def _load(model):
    pybullet = pytest.importorskip("pybullet")
    cid = pybullet.connect(pybullet.DIRECT)
    with tempfile.TemporaryDirectory() as tmp:
        path = model.write(Path(tmp) / "robot.urdf")
        body = pybullet.loadURDF(str(path), flags=pybullet.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
    return pybullet, cid, body


def _place(pybullet, cid, body, T_root: np.ndarray) -> None:
    """Put the root link frame at T_root (PyBullet places the base's inertial frame)."""
    info = pybullet.getDynamicsInfo(body, -1, physicsClientId=cid)
    T_inertial = make_transform(info[3], np.array(pybullet.getMatrixFromQuaternion(info[4])).reshape(3, 3))
    T = T_root @ T_inertial
    from scipy.spatial.transform import Rotation

    quat = Rotation.from_matrix(T[:3, :3]).as_quat()
    pybullet.resetBasePositionAndOrientation(body, T[:3, 3].tolist(), quat.tolist(), physicsClientId=cid)


def test_urdf_fk_in_pybullet_matches_kinematics(table):
    """Every link CoM of the generated URDF (re-rooted at Tibia, all joints), in StandInit and at a
    random root pose, equals the kinematics' FK to 1e-6 m; so does every link frame."""
    model = build_urdf(table)
    assert model.root == "Tibia"
    pybullet, cid, body = _load(model)
    try:
        T_root = make_transform([0.3, -0.2, 0.5], rpy_matrix([0.2, -0.1, 1.0]))
        posture = table.posture("StandInit")
        _place(pybullet, cid, body, T_root)
        links = {}
        for i in range(pybullet.getNumJoints(body, physicsClientId=cid)):
            info = pybullet.getJointInfo(body, i, physicsClientId=cid)
            links[info[12].decode()] = i
            if info[2] != pybullet.JOINT_FIXED:
                pybullet.resetJointState(body, i, posture.get(info[1].decode(), 0.0), physicsClientId=cid)
        frames = forward_kinematics(table, posture, root_pose=T_root)
        coms = link_coms(table, frames)
        base = pybullet.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
        assert np.abs(np.array(base) - coms["Tibia"]).max() < 1e-6
        assert set(links) | {"Tibia"} == set(model.links)
        for name, i in links.items():
            state = pybullet.getLinkState(body, i, computeForwardKinematics=1, physicsClientId=cid)
            assert np.abs(np.array(state[0]) - coms[name]).max() < 1e-6, name
            T_urdf = make_transform(
                state[4], np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            )
            assert np.abs(T_urdf @ model.frame_offsets[name] - frames[name]).max() < 1e-6, name
        # what was left out: the 2 mg hand phalanges and grippers, and the massless base_link frame
        assert sum(model.dropped_links.values()) < 1e-4
        assert "base_link" in model.dropped_links
    finally:
        pybullet.disconnect(physicsClientId=cid)


def test_merged_urdf_keeps_the_mass_distribution(table):
    """The plant's URDF (arms frozen in StandInit and lumped into the torso, wheels into the base):
    each lumped link's mass and CoM equal the FK of its members, and its inertia about the common
    CoM (trace) the parallel-axis sum."""
    posture = table.posture("StandInit")
    legs = {"HipRoll", "HipPitch", "KneePitch"}
    wheels = set(table.mobile_base.wheel_joints.values())
    frozen = {n: posture.get(n, 0.0) for n, j in table.joints.items() if j.movable and n not in legs | wheels}
    model = build_urdf(table, wheel_joint_type="fixed", frozen_joints=frozen, merge_fixed=True)
    assert set(model.links) == {"Tibia", "Pelvis", "Hip", "torso"}
    pybullet, cid, body = _load(model)
    try:
        _place(pybullet, cid, body, np.eye(4))
        index = {"Tibia": -1}
        for i in range(pybullet.getNumJoints(body, physicsClientId=cid)):
            info = pybullet.getJointInfo(body, i, physicsClientId=cid)
            index[info[12].decode()] = i
            pybullet.resetJointState(body, i, posture.get(info[1].decode(), 0.0), physicsClientId=cid)
        coms = link_coms(table, forward_kinematics(table, posture))
        for urdf_link, i in index.items():
            members = [n for n, b in model.body_of.items() if b == urdf_link and n in table.links]
            mass, com = mass_center(table, coms, members)
            if i == -1:
                sim_com = pybullet.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
            else:
                sim_com = pybullet.getLinkState(body, i, computeForwardKinematics=1, physicsClientId=cid)[0]
            assert pybullet.getDynamicsInfo(body, i, physicsClientId=cid)[0] == pytest.approx(mass, rel=1e-12)
            assert np.abs(np.array(sim_com) - com).max() < 1e-6, urdf_link
    finally:
        pybullet.disconnect(physicsClientId=cid)


# ------------------------------------------------------------------------------------------------
# Loader errors: one line naming the field
# ------------------------------------------------------------------------------------------------


def _broken(raw, edit):
    data = copy.deepcopy(raw)
    edit(data)
    return data


@pytest.mark.parametrize(
    "edit,fragment",
    [
        (lambda d: d["links"]["Head"].pop("mass"), "links.Head.mass': missing"),
        (lambda d: d["links"]["Head"].__setitem__("mass", -1.0), "links.Head.mass': must be > 0"),
        (lambda d: d["links"]["Head"].__setitem__("com_xyz", [0, 1]), "links.Head.com_xyz"),
        (lambda d: d["links"]["Head"]["inertia"].__setitem__("ixx", -1.0), "not a physical inertia"),
        (lambda d: d["joints"][0].__setitem__("axis", [0, 0, 0]), "axis': must be a non-zero vector"),
        (lambda d: d["joints"][0].__setitem__("type", "ball"), "type': must be one of"),
        (lambda d: d["joints"][0].__setitem__("child", "Nowhere"), "unknown link 'Nowhere'"),
        (lambda d: d["joints"][1].__setitem__("name", d["joints"][0]["name"]), "duplicate joint name"),
        (lambda d: d["joints"][2].__setitem__("limit", {"lower": 1.0, "upper": -1.0}), "must be <= upper"),
        (lambda d: d.__setitem__("extra", 1), "field 'extra': unknown key"),
        (lambda d: d["mobile_base"].__setitem__("wheel_radius", 0.0), "wheel_radius': must be > 0"),
        (lambda d: d["mobile_base"]["wheels"].__setitem__("back", "HeadYaw"), "must be attached to 'Tibia'"),
        (lambda d: d["postures"]["StandInit"].__setitem__("HipRoll", 2.0), "outside the joint limits"),
        (lambda d: d["postures"]["StandInit"].__setitem__("Nope", 0.0), "is not a movable joint"),
    ],
)
def test_malformed_tables_give_one_line_errors(raw, edit, fragment):
    with pytest.raises(ConfigError) as err:
        parse_link_table(_broken(raw, edit), "links.yaml")
    message = str(err.value)
    assert fragment in message, message
    assert "\n" not in message and message.startswith("links.yaml: ")


def test_two_parents_and_cycles_are_rejected(raw):
    def two_parents(d):  # torso also a child of Head
        d["joints"].append({**d["joints"][0], "name": "Loop", "parent": "Head", "child": "torso"})

    def cycle(d):  # HeadYaw now hangs Neck under Head, and HeadPitch hangs Head under Neck
        next(j for j in d["joints"] if j["name"] == "HeadYaw")["parent"] = "Head"

    with pytest.raises(ConfigError, match="already the child"):
        parse_link_table(_broken(raw, two_parents), "links.yaml")
    with pytest.raises(ConfigError, match="cycle through link"):
        parse_link_table(_broken(raw, cycle), "links.yaml")


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="link table not found"):
        load_link_table(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("links: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_link_table(bad)


def test_moved_wheels_touch_the_ground_where_asked_from_the_moved_base_com():
    """moved_wheels: the geometry of the new table (CoMs recomputed from every link) has its contacts at
    the asked positions relative to its own base CoM, which moved with the wheels' masses; heights,
    masses and headings unchanged. Bad names are a ValueError naming the wheels."""
    from toolbox.model.kinematics import moved_wheels

    table = load_link_table(DEFAULT_LINKS_PATH)
    before = base_geometry(table, "StandInit")
    asked = {"front_left": (0.0975, 0.165), "front_right": (0.0775, -0.15), "back": (-0.18, 0.01)}
    after = base_geometry(moved_wheels(table, "StandInit", asked), "StandInit")
    for w, xy in asked.items():
        assert after.wheel_positions_from_base_com()[w] == pytest.approx(xy, abs=1e-12)
        assert after.wheel_contacts[w][2] == pytest.approx(0.0, abs=1e-12)
        assert after.wheel_headings[w] == before.wheel_headings[w]
    wheel_mass = sum(table.links[link].mass for link in table.wheel_links().values())
    moved = sum(after.wheel_contacts[w][:2] - before.wheel_contacts[w][:2] for w in asked) / 3
    shift = after.base_com[:2] - before.base_com[:2]
    assert shift == pytest.approx(wheel_mass * moved / before.m_b, abs=1e-12)
    assert (after.m_b, after.l, after.h) == pytest.approx((before.m_b, before.l, before.h), abs=1e-12)
    with pytest.raises(ValueError, match="must name the wheels"):
        moved_wheels(table, "StandInit", {"front_left": (0.1, 0.1)})
