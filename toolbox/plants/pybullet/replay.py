"""A kinematic 3-D replay of a logged run (any backend, e.g. the reduced plant's ``log.npz``) with the
PyBullet robot and its software camera (:meth:`PybulletPlant.camera_image`: TinyRenderer, headless).

No physics is stepped: for every frame the rigid-body Pepper of :class:`PybulletPlant` (built once, in a
DIRECT client) is *posed* from the log and photographed:

* **base**: standing on its three wheels with heading ``yaw`` and its CoM over the logged bar position
  b̄ (x, y), as :meth:`PybulletPlant.reset` places it; then, while the log has a tilt axis, the whole
  body is rotated by ψ about the tilt edge, the line through the ground contacts of that edge's two
  wheels (equation (3) of the paper, in 3-D: the rotation about ``ẑ × n`` by +ψ, ``n`` the edge's
  outward normal, lifts the base off the third wheel and leans the robot toward ``n``);
* **upper body**: the hips (``PybulletPlantConfig.ik_joints``, HipRoll and HipPitch) from the plant's
  own inverse kinematics (:meth:`~toolbox.plants.pybullet.ik.UpperBodyIk.solve_ik`) so that the
  upper-body CoM is at the logged offset c̄ − b̄ from the base CoM (base frame, the offset of the
  two-mass model); the knee, arms and head stay in the posture. Offsets beyond the hips' reach (about
  ±0.14 m forward, ±0.060 m sideways) are clamped by the joint limits. The offset is taken as logged:
  the reduced plant standing has c̄ = b̄, which pitches the hips 0.08 rad forward of StandInit (whose
  upper-body CoM is 0.014 m behind the base CoM).

The body is the PyBullet plant's (URDF link table, scaled and with moved wheels when its config says so,
see :func:`toolbox.model.kinematics.scaled_bodies` and :func:`~toolbox.model.kinematics.moved_wheels`);
a ground slope is not drawn (the log's frame is the slope's, whose ground is the plane z = 0).
Frames: world z up, SI units, angles in rad.
"""

from __future__ import annotations

import math

import numpy as np

from toolbox.exceptions import ToolboxError
from toolbox.model.config import AXIS_NAMES
from toolbox.model.kinematics import make_transform
from toolbox.model.robot import Robot
from toolbox.plants.pybullet.options import PybulletPlantConfig
from toolbox.plants.pybullet.plant import PybulletPlant

REPLAY_PERIOD = 0.04
"""s between two frames of a replay (25 frames/s)."""

LOG_KEYS = ("t", "b", "c", "yaw", "psi", "tilt_axis")
"""The log arrays a replay reads (the runner's control-rate log)."""


def _rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: the rotation by ``angle`` (rad, right hand) about the unit vector ``axis``."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


class KinematicReplay:
    """The PyBullet robot posed from logged states and photographed (see the module docstring).

    Args:
        robot: the robot whose tilt axes name the edges (wheel names and outward normals, base frame).
        config: the body's options (masses, CoM heights, wheel positions, posture, IK joints); the
            physics options are not used. Default ``PybulletPlantConfig()``.
    """

    def __init__(self, robot: Robot, config: PybulletPlantConfig | None = None):
        self.robot = robot
        self.plant = PybulletPlant(robot, (config or PybulletPlantConfig()).replaced(gui=False))
        self._ik_joints = [self.plant._joint_index[j] for j in self.plant._ik_names]
        self._q = self.plant._q_ik.copy()

    def pose(self, b_xy, c_xy, yaw: float, axis: str | None, psi: float) -> None:
        """Place the body: base CoM over ``b_xy`` (bar position, world, m) with heading ``yaw`` (rad),
        upper-body CoM at ``c_xy − b_xy`` from it, tilted by ``psi`` (rad) about the edge ``axis``
        ('front', 'left', 'right'; None: standing on three wheels)."""
        plant, g = self.plant, self.plant.geometry
        b = np.asarray(b_xy, float).reshape(2)
        cy, sy = math.cos(yaw), math.sin(yaw)
        Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        # the ground frame (Tibia frame at z = 0) with the base CoM over b̄
        origin = np.append(b - Rz[:2, :2] @ g.base_com[:2], 0.0)
        T = make_transform([origin[0], origin[1], g.ground_height], Rz)
        if axis is not None and psi != 0.0:
            edge = self.robot.axis(axis)
            p0, p1 = (origin + Rz @ g.wheel_contacts[w] for w in edge.wheels)
            normal = Rz @ np.append(edge.normal, 0.0)
            direction = (p1 - p0) / np.linalg.norm(p1 - p0)
            if float(direction @ np.cross([0.0, 0.0, 1.0], normal)) < 0.0:
                direction = -direction  # ẑ × n: +ψ leans the robot toward n
            R = _rotation_about(direction, float(psi))
            T = make_transform(p0 - R @ p0, R) @ T
        plant._set_base_link_pose(T)
        offset = Rz[:2, :2].T @ (np.asarray(c_xy, float).reshape(2) - b)
        self._q = plant.solve_ik(offset, self._q)
        p, cid = plant._p, plant._cid
        for i, q in zip(self._ik_joints, self._q, strict=True):
            p.resetJointState(plant._body, i, float(q), 0.0, physicsClientId=cid)

    def frames(self, log: dict[str, np.ndarray], period: float = REPLAY_PERIOD, **camera) -> list[np.ndarray]:
        """Camera pictures (RGB uint8, ``height × width × 3``) of ``log`` every ``period`` s (rounded to
        whole log samples), from :meth:`PybulletPlant.camera_image` (``camera``: its arguments)."""
        missing = [k for k in LOG_KEYS if k not in log]
        if missing:
            raise ToolboxError(f"a replay needs the log arrays {list(LOG_KEYS)}; missing {missing}")
        t = np.asarray(log["t"], float)
        if not (math.isfinite(period) and period > 0.0):
            raise ToolboxError(f"period must be a finite number > 0 s, got {period!r}")
        step = max(1, int(round(period / (t[1] - t[0])))) if len(t) > 1 else 1
        out = []
        for k in range(0, len(t), step):
            code = int(log["tilt_axis"][k])
            axis = AXIS_NAMES[code] if code >= 0 else None
            psi = float(log["psi"][k]) if axis is not None else 0.0
            b, c, yaw = log["b"][k, :, 0], log["c"][k, :, 0], float(log["yaw"][k])
            if not all(math.isfinite(v) for v in (*b, *c, yaw, psi)):
                raise ToolboxError(f"the log is not finite at t = {t[k]:.3f} s: nothing to show there")
            self.pose(b, c, yaw, axis, psi)
            out.append(self.plant.camera_image(**camera))
        return out

    def close(self) -> None:
        """Disconnect the PyBullet client."""
        self.plant.close()


def replay_frames(
    log: dict[str, np.ndarray],
    robot: Robot,
    config: PybulletPlantConfig | None = None,
    period: float = REPLAY_PERIOD,
    **camera,
) -> list[np.ndarray]:
    """:meth:`KinematicReplay.frames` of ``log`` with a replay built and closed here."""
    replay = KinematicReplay(robot, config)
    try:
        return replay.frames(log, period, **camera)
    finally:
        replay.close()
