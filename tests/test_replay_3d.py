"""The kinematic 3-D replay of a logged run (toolbox.plants.pybullet.replay): the PyBullet robot posed
as equation (3) says (checked link by link against the closed form with the robot config's edge
distances), the hips putting the upper-body CoM where the log says (PyBullet's own forward
kinematics), and the picture showing the head where the closed form and the camera projection put it."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from toolbox.model.config import AXIS_NAMES, load_robot
from toolbox.model.robot import Robot

from .conftest import ROOT

pytest.importorskip("pybullet")

from toolbox.plants.pybullet.plant import PybulletPlant  # noqa: E402
from toolbox.plants.pybullet.replay import KinematicReplay, replay_frames  # noqa: E402

BACKGROUND = ((239, 239, 239), (162, 186, 239), (255, 255, 255))
"""TinyRenderer's colours of the checkered floor's two squares and of the sky."""


@pytest.fixture(scope="module")
def replay():
    r = KinematicReplay(Robot(load_robot(ROOT / "configs/robots/pepper.yaml")))
    yield r
    r.close()


def _link_coms(replay: KinematicReplay) -> np.ndarray:
    """World CoMs of every simulated link (base first), m, from PyBullet."""
    p, cid, body = replay.plant._p, replay.plant._cid, replay.plant._body
    base = p.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
    n = p.getNumJoints(body, physicsClientId=cid)
    links = [p.getLinkState(body, i, physicsClientId=cid)[0] for i in range(n)]
    return np.array([base, *links])


def _tilted(points: np.ndarray, b: np.ndarray, normal: np.ndarray, d: float, psi: float) -> np.ndarray:
    """Equation (3) in 3-D: ``points`` rotated by ψ about the horizontal line at distance d from b̄
    along the outward ``normal`` (world), on the ground; the coordinate along that line is kept."""
    along = np.array([-normal[1], normal[0]])
    rel = points[:, :2] - b
    x_bar, s, z_bar = rel @ normal, rel @ along, points[:, 2]
    x = d + (x_bar - d) * math.cos(psi) + z_bar * math.sin(psi)
    z = z_bar * math.cos(psi) - (x_bar - d) * math.sin(psi)
    return np.column_stack([b[0] + x * normal[0] + s * along[0], b[1] + x * normal[1] + s * along[1], z])


@pytest.mark.parametrize("axis", AXIS_NAMES)
def test_the_body_is_tilted_about_the_edge_as_equation_3_says(replay, axis):
    b, yaw, psi = np.array([0.3, -0.2]), 0.7, 0.25
    c = b + replay.plant.geometry.upper_com[:2] - replay.plant.geometry.base_com[:2]
    replay.pose(b, c, yaw, None, 0.0)
    standing = _link_coms(replay)
    assert standing[0, :2] == pytest.approx(b, abs=1e-9)  # the base CoM over b̄
    assert standing[0, 2] == pytest.approx(replay.plant.geometry.l, abs=1e-9)
    replay.pose(b, c, yaw, axis, psi)
    edge = replay.robot.axis(axis)
    phi = yaw + edge.normal_angle
    expected = _tilted(standing, b, np.array([math.cos(phi), math.sin(phi)]), edge.d, psi)
    # the config's d matches the URDF's edges to 1 mm (Robot checks it)
    assert np.abs(_link_coms(replay) - expected).max() < 2e-3


def test_the_hips_put_the_upper_body_com_at_the_logged_offset(replay):
    p, cid, body = replay.plant._p, replay.plant._cid, replay.plant._body
    n = p.getNumJoints(body, physicsClientId=cid)
    masses = np.array([p.getDynamicsInfo(body, i, physicsClientId=cid)[0] for i in range(-1, n)])
    b, yaw = np.array([-0.1, 0.4]), -1.2
    for fwd, left in [(0.05, 0.03), (-0.06, -0.04), (0.0, 0.0)]:
        Rz = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        offset_world = Rz @ [fwd, left]
        replay.pose(b, b + offset_world, yaw, None, 0.0)
        coms = _link_coms(replay)
        upper = masses[1:] @ coms[1:] / masses[1:].sum()
        assert upper[:2] - coms[0, :2] == pytest.approx(offset_world, abs=1e-3)


def _silhouette(frame: np.ndarray) -> np.ndarray:
    background = np.zeros(frame.shape[:2], bool)
    for colour in BACKGROUND:
        background |= np.all(np.abs(frame.astype(int) - colour) <= 2, axis=-1)
    return ~background


def _pixel(point: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The pixel (column, row) of a world point in :meth:`PybulletPlant.camera_image` (its defaults),
    projected with PyBullet's view and projection matrices (column-major 4×4, OpenGL clip space)."""
    import pybullet as p

    args = inspect.signature(PybulletPlant.camera_image).parameters
    width, height = args["width"].default, args["height"].default
    distance, yaw, pitch = (args[k].default for k in ("distance", "yaw_deg", "pitch_deg"))
    view = p.computeViewMatrixFromYawPitchRoll([target[0], target[1], 0.55], distance, yaw, pitch, 0.0, 2)
    proj = p.computeProjectionMatrixFOV(50.0, width / height, 0.05, 20.0)
    clip = np.array(proj).reshape(4, 4).T @ np.array(view).reshape(4, 4).T @ np.append(point, 1.0)
    ndc = clip[:3] / clip[3]
    return np.array([(ndc[0] + 1) / 2 * width, (1 - ndc[1]) / 2 * height])


def test_the_picture_shows_the_head_where_the_tilt_puts_it():
    """A log standing, then tilted by 0.3 rad about the front edge: in each frame the robot covers a
    disc around the head's projected position (standing from the link table, tilted by equation (3)),
    and not the other one."""
    from toolbox.model.kinematics import forward_kinematics, link_coms

    robot = Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))
    n = 4
    log = {
        "t": np.arange(n) * 0.04,
        "b": np.zeros((n, 2, 3)),
        "c": np.zeros((n, 2, 3)),
        "yaw": np.zeros(n),
        "psi": np.array([0.0, 0.0, 0.3, 0.3]),
        "tilt_axis": np.array([-1, -1, 0, 0]),
    }
    replay = KinematicReplay(robot)
    g = replay.plant.geometry
    log["c"][:, :, 0] = g.upper_com[:2] - g.base_com[:2]  # the posture's offset: the hips stay put
    table = replay.plant.table
    head = link_coms(table, forward_kinematics(table, replay.plant.posture, root="Tibia"))["Head"]
    replay.close()
    standing = head + np.array([-g.base_com[0], -g.base_com[1], g.ground_height])  # b̄ at the origin
    front = robot.axis("front")
    tilted = _tilted(standing[None], np.zeros(2), front.normal, front.d, 0.3)[0]
    frames = replay_frames(log, robot)
    assert len(frames) == n
    base_tilted = _tilted(np.array([[0.0, 0.0, g.l]]), np.zeros(2), front.normal, front.d, 0.3)[0]
    # the camera looks at the base CoM: the frames' targets differ
    at_standing, at_tilted = _pixel(standing, np.zeros(2)), _pixel(tilted, base_tilted[:2])
    seen_standing_in_tilted = _pixel(standing, base_tilted[:2])
    assert np.linalg.norm(at_tilted - seen_standing_in_tilted) > 25.0  # px: a visible lean
    rows, cols = np.mgrid[0:240, 0:320]

    def cover(frame, centre) -> float:
        disc = (cols - centre[0]) ** 2 + (rows - centre[1]) ** 2 <= 5.0**2
        return float(_silhouette(frame)[disc].mean())

    assert cover(frames[0], at_standing) > 0.95 and cover(frames[0], _pixel(tilted, np.zeros(2))) < 0.2
    assert cover(frames[2], at_tilted) > 0.95 and cover(frames[2], seen_standing_in_tilted) < 0.2
    assert np.array_equal(frames[2], frames[3]) and np.array_equal(frames[0], frames[1])
