"""A rigid-body Pepper in PyBullet that really tilts: the backend ``name = "pybullet"``.

The body is the URDF of :mod:`toolbox.plants.pybullet.urdf`, built from the link table
(``configs/robots/pepper_links.yaml``) and re-rooted at the mobile base ``Tibia`` (the floating base).
Physics at 1 kHz (``timestep`` 0.001 s), DIRECT mode by default (``gui=True`` opens the viewer).

**Wheels, model "traction"** (the default). Omniwheels roll along one direction and slide freely
sideways on their rollers. PyBullet's anisotropic friction depends on the world heading (measured: it
tips the robot in plain sideways driving), so it is not used. Instead each wheel is a **frictionless
sphere** of the wheel radius (lateral, spinning and rolling friction 0, welded to the base) that carries
the normal force, plus a **traction force** applied at its contact point along its rolling direction
``ẑ × axle`` (axle headings +1.075, −1.075, π rad in the base frame), horizontal:

* set-point: the rolling-direction speed of the contact point for the commanded base motion,
  ``s_i = r_i · (v_cmd + ω_cmd ẑ × (p_i − b))`` (world frame, the set-point velocity ``v_cmd``
  slew-limited to ``robot.limits.base_acceleration`` and clamped to ``robot.limits.base_velocity`` per
  world axis, ``|s_i|`` to ``wheel_velocity_limit · radius``);
* a PI loop on the measured speed ``v_i`` of the contact point along ``r_i`` (the wheel's velocity
  loop; its integral is the wheel position error, which also holds the heading):
  ``F_i = k_p (s_i − v_i) + k_i ∫(s_i − v_i)``;
* capped by the grip ``μ · N_i`` (``N_i`` the wheel's current normal force from the contact points) and
  by the motor, ``wheel_torque_limit / radius``; anti-windup by back-calculation. A wheel off the
  ground gets no force and its integral is frozen.

The three rolling directions span the plane, so the base is holonomic; the frictionless spheres give
the free sideways sliding of the rollers. An optional model "rollers" (passive roller bodies) is not
implemented (:class:`NotImplementedError`).

The wheels are welded to the base and lumped with it into one link (by
:func:`~toolbox.plants.pybullet.urdf.build_urdf`:
PyBullet's own ``URDF_MERGE_FIXED_LINKS`` misplaces the composite CoM of a re-rooted chain); a contact
belongs to a wheel when it lies on that wheel's sphere. The base's lateral friction is 0 (its skirt
included) until the robot has fallen, then ``friction``.

**Upper body**: HipRoll, HipPitch and KneePitch are position-controlled (PyBullet motors with the
URDF's effort limits, time constant ``joint_time_constant``, feed-forward joint velocity).
``Command.upper_body_velocity`` is integrated into an offset reference ``o_ref = c̄ − b̄`` (world,
optionally clamped to the reach box of the base frame), and a damped-least-squares inverse kinematics
(:class:`~toolbox.model.kinematics.LumpedChain`) gives the hip roll/pitch that put the upper-body CoM there
(knee held); the joint targets are interpolated over each :meth:`PybulletPlant.step`. With the hips'
limits the reach is about ±0.14 m forward/backward but only ±0.060 m sideways (HipRoll ±0.515 rad).
The arms and head are held in StandInit: rigidly by default (``arm_joints="rigid"``: fixed joints
lumped into the torso, ~5× faster stepping, 23× instead of 4× real time), or by position-controlled
motors (``arm_joints="position"``).

**Sensors**: :meth:`PybulletPlant.imu_sample` (true gyrometer and accelerometer of the base IMU),
:meth:`~PybulletPlant.joint_positions`, :meth:`~PybulletPlant.wheel_velocities`; an estimator given to
the constructor (:class:`StateEstimator`, e.g. :class:`toolbox.estimation.estimator.PepperStateEstimator`) is
fed with them every ``estimator_period`` and answers :meth:`~PybulletPlant.observe` (without one,
``observe`` is the truth). :meth:`~PybulletPlant.upper_body_offset` is the upper body's direct
kinematics (the IK's chain) for an estimator.

**Pushes**: ``Push.force_at(t)`` (at the middle of each physics step) is applied in the world frame at
a point fixed on the torso, the point that was at ``Push.height`` above the ground on the vertical
through the base CoM in the standing posture at reset.

**Truth** (:class:`~toolbox.control.types.PlantState`): ``b``, ``c`` are the **bar positions**: the base
and upper-body CoMs rotated back by the base tilt (the rotation taking the base's z axis to the
vertical) about the line through the centres of the tilt edge's two wheels (the pivot of sphere
wheels), so that they are where the CoMs would be if the base were flat (equation (3) of the paper);
velocities and accelerations by finite differences (over one physics step, and over
``acceleration_window``). ``tilt_axis``/``psi``/``psi_dot`` come from the base orientation through
:func:`~toolbox.control.tilt_axis.select_tilt_axis` and :func:`~toolbox.control.tilt_axis.tilt_rate_about`
(None and
zeros while the three wheels are on the ground). ``wheels_in_contact``: normal force above
``contact_threshold``. ``fallen`` (latched): base tilt beyond ``fallen_angle`` or any other part of the
robot on the ground; the wheels then stop driving.

**Speed** (``benchmarks/bench_sim.py``; 1 kHz physics, 20 ms control): every physics step makes one
base-pose, one base-velocity and one contact query, one ``applyExternalForce`` and one
``applyExternalTorque`` for the three wheels' traction (their sum and moment about the base's inertial
origin: the wrench PyBullet makes of forces at points), one ``applyExternalForce`` per active push and,
while the upper body moves, one motor command for the IK joints, with plain floats in between. The bar
positions are sampled only at the four physics steps of a control period the finite differences need,
the truth is computed once per state, the IK uses an exact trigonometric form of its chain's CoM
(:class:`~toolbox.plants.pybullet.ik.ChainOffset`), friction is pyramidal and the ground a static rigid
body (both: the same result, bit for bit), and the upper body's ground collisions are computed only
once it comes near the ground (:data:`UPPER_COLLISION_HEIGHT`). ``stepSimulation`` itself (50 solver
iterations) is then about a third of a closed-loop run, the controller a fifth, the estimator a tenth.

Frames and units: world frame z up, SI units. The base frame has x forward, y left.
"""

from __future__ import annotations

import contextlib
import math
import tempfile
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from toolbox.control.tilt_axis import tilt_axis_direction
from toolbox.estimation.estimator import AxisSelector
from toolbox.exceptions import ConfigError
from toolbox.model.config import AXIS_NAMES
from toolbox.model.kinematics import (
    DEFAULT_LINKS_PATH,
    LinkTable,
    base_geometry,
    forward_kinematics,
    link_coms,
    load_link_table,
    make_transform,
    mass_center,
    moved_wheels,
    point_in_frame,
    scaled_bodies,
)
from toolbox.model.robot import Robot
from toolbox.plants.base import Command, PlantState, Push
from toolbox.plants.pybullet.ik import ChainOffset, UpperBodyIk  # noqa: F401
from toolbox.plants.pybullet.options import LEG_JOINTS, PybulletPlantConfig  # noqa: F401
from toolbox.plants.pybullet.sensors import ContactForces, PlantSensors, StateEstimator  # noqa: F401
from toolbox.plants.pybullet.truth import PlantTruth, _Sample
from toolbox.plants.pybullet.urdf import build_urdf
from toolbox.plants.pybullet.wheels import WheelTraction, _Wheel
from toolbox.plants.reduced import ContactEvent

UPPER_COLLISION_HEIGHT = 0.15
"""m: the upper body's collisions with the ground are computed only once one of its links' bounding
boxes comes below this height (or the robot has fallen), until the next reset. Standing, its lowest box
is 0.33 m up; checked every :data:`UPPER_COLLISION_CHECK_EVERY` physics steps (10 ms: 15 m/s would be
needed to cross the margin unseen). The narrow phase of the three upper links against the plane is 10 %
of a physics step, and they cannot touch the ground before, so the simulation is unchanged."""

UPPER_COLLISION_CHECK_EVERY = 10
"""Physics steps between two checks of :data:`UPPER_COLLISION_HEIGHT`."""


def _quat_matrix(p: Any, quat) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)


class PybulletPlant(UpperBodyIk, PlantSensors, WheelTraction, PlantTruth):
    """Rigid-body simulation backend in PyBullet (see the module docstring for the model).

    Args:
        robot: the robot (wheel names, tilt axes and limits; the mass properties come from the link
            table).
        config: options; defaults to ``PybulletPlantConfig()``.
        estimator: optional state estimator (:class:`StateEstimator`) answering :meth:`observe`; when
            None, :meth:`observe` returns the truth.

    Attributes:
        name: 'pybullet'.
        table: the link table; ``geometry``: its :class:`~toolbox.model.kinematics.BaseGeometry` in the
        posture.
        wheel_normal_forces: normal force of each wheel, N (current).
        events: lift-offs, touchdowns and the fall since the last reset
            (:class:`~toolbox.plants.reduced.ContactEvent`; touchdown ``psi_dot`` is the tilt rate just
            before the impact).
        last_impact_rate: tilt rate before the last touchdown, rad/s (≤ 0), None before any.
    """

    name = "pybullet"

    def __init__(
        self, robot: Robot, config: PybulletPlantConfig | None = None, estimator: StateEstimator | None = None
    ):
        import pybullet

        self.robot = robot
        self.config = cfg = config or PybulletPlantConfig()
        if cfg.wheel_model == "rollers":
            raise NotImplementedError(
                "wheel_model='rollers' (passive roller bodies on each wheel) is not implemented: PyBullet "
                "would need ~30 small roller links, far slower than real time, and its contacts on small "
                "rollers are noisy; use wheel_model='traction'"
            )
        self.estimator = estimator
        self._p = pybullet
        table = load_link_table(cfg.links_path or DEFAULT_LINKS_PATH)
        posture = table.posture(cfg.posture)
        self.table: LinkTable = scaled_bodies(
            table,
            posture,
            base_mass_scale=cfg.base_mass_scale,
            base_com_shift=cfg.base_com_shift,
            upper_body_mass_scale=cfg.upper_body_mass_scale,
            upper_body_com_shift=cfg.upper_body_com_shift,
        )
        if cfg.wheel_positions is not None:
            try:
                self.table = moved_wheels(self.table, posture, cfg.wheel_positions)
            except ValueError as exc:
                raise ConfigError(f"wheel_positions: {exc}") from None
        self.posture = posture
        self.geometry = base_geometry(self.table, posture)
        names = set(self.table.mobile_base.wheel_joints)
        if len(names) != 3:
            raise ConfigError(f"the PyBullet plant needs three wheels, the link table has {sorted(names)}")
        if names != set(robot.wheel_positions):
            raise ConfigError(
                f"robot wheels {sorted(robot.wheel_positions)} differ from the link table's {sorted(names)}"
            )
        for j in LEG_JOINTS:
            if j not in self.table.joints:
                raise ConfigError(f"link table has no joint {j!r}")
        self._g = float(robot.config.gravity)
        a, b = self.config.slope_angle, self.config.slope_direction
        # gravity in the slope frame (the world of this simulation); (0, 0, -g) on flat ground
        self._gravity = (
            self._g * math.sin(a) * math.cos(b),
            self._g * math.sin(a) * math.sin(b),
            -self._g * math.cos(a),
        )
        self._dt = cfg.timestep
        self._window = max(1, int(round(cfg.acceleration_window / cfg.timestep)))
        self._estimator_every = max(1, int(round(cfg.estimator_period / cfg.timestep)))
        self._connect()
        self._build_body()
        self._setup_ik()
        if estimator is not None and hasattr(estimator, "attach"):
            estimator.attach(self)
        self.reset()

    # ------------------------------------------------------------------------------------------
    # Construction
    # ------------------------------------------------------------------------------------------

    def _connect(self) -> None:
        p = self._p
        self._cid = p.connect(p.GUI if self.config.gui else p.DIRECT)
        if self._cid < 0:
            raise RuntimeError("could not connect to PyBullet")
        p.setGravity(*self._gravity, physicsClientId=self._cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self._dt,
            numSolverIterations=self.config.solver_iterations,
            numSubSteps=0,
            # pyramid instead of cone friction: the same result with the frictionless wheels (μ = 0 in
            # every contact of a robot standing or tilting; bit-identical runs), 10 % cheaper per step
            enableConeFriction=0,
            physicsClientId=self._cid,
        )
        plane_shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self._cid)
        # a static rigid body (maximal coordinates), not a multibody: the same contacts (bit-identical
        # runs), one constraint group less per step (3 % faster)
        self._plane = p.createMultiBody(
            0.0, plane_shape, useMaximalCoordinates=True, physicsClientId=self._cid
        )
        p.changeDynamics(self._plane, -1, lateralFriction=1.0, physicsClientId=self._cid)

    def _build_body(self) -> None:
        p, cid, cfg, table = self._p, self._cid, self.config, self.table
        wheel_joints = set(table.mobile_base.wheel_joints.values())
        if cfg.arm_joints == "rigid":
            frozen = {
                name: self.posture.get(name, 0.0)
                for name, j in table.joints.items()
                if j.movable and name not in wheel_joints and name not in LEG_JOINTS
            }
        else:
            frozen = {}
        model = build_urdf(table, wheel_joint_type="fixed", frozen_joints=frozen, merge_fixed=True)
        self.urdf = model
        with tempfile.TemporaryDirectory() as tmp:
            path = model.write(Path(tmp) / "pepper.urdf")
            self._body = p.loadURDF(str(path), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        body = self._body
        self._link_index: dict[str, int] = {model.root: -1}
        self._joint_index: dict[str, int] = {}
        motor_joints: list[tuple[str, int]] = []
        for i in range(p.getNumJoints(body, physicsClientId=cid)):
            info = p.getJointInfo(body, i, physicsClientId=cid)
            jname, lname = info[1].decode(), info[12].decode()
            self._link_index[lname] = i
            self._joint_index[jname] = i
            if info[2] != p.JOINT_FIXED:
                motor_joints.append((jname, i))
        for j in LEG_JOINTS:
            if j not in self._joint_index:
                raise ConfigError(f"joint {j!r} missing from the simulated body")
        self._motor_joints = motor_joints
        # mass properties as simulated (merged links): masses and local inertial frames
        self._mass: dict[int, float] = {}
        for lname, i in self._link_index.items():
            info = p.getDynamicsInfo(body, i, physicsClientId=cid)
            self._mass[i] = float(info[0])
            if i == -1:
                self._base_inertial = make_transform(info[3], _quat_matrix(p, info[4]))
            del lname
        self._upper_indices = [i for i in self._link_index.values() if i != -1]
        self._upper_masses = [self._mass[i] for i in self._upper_indices]
        self._upper_mass = sum(self._upper_masses)
        # frictionless base and wheels (the wheels are merged into the base link), grip for the rest
        p.changeDynamics(
            body, -1, lateralFriction=0.0, spinningFriction=0.0, rollingFriction=0.0, physicsClientId=cid
        )
        for i in self._upper_indices:
            p.changeDynamics(body, i, lateralFriction=cfg.friction, physicsClientId=cid)
        # geometry in the base inertial frame (the simulated base pose is its inertial frame)
        inv_li = np.linalg.inv(self._base_inertial)
        frames = forward_kinematics(table, self.posture)
        coms = link_coms(table, frames)
        _, b_local = mass_center(table, coms, table.base_links())
        self._b_local = tuple((inv_li @ np.append(b_local, 1.0))[:3].tolist())  # base CoM (Tibia + wheels)
        self._wheels: list[_Wheel] = []
        for w in self.robot.wheel_positions:  # the robot's order
            centre = frames[table.wheel_links()[w]][:3, 3]
            roll = np.append(self.geometry.rolling_directions[w], 0.0)
            self._wheels.append(
                _Wheel(
                    w,
                    tuple((inv_li @ np.append(centre, 1.0))[:3].tolist()),
                    tuple((inv_li[:3, :3] @ roll).tolist()),
                )
            )
        self._wheel_centres = [w.centre for w in self._wheels]
        order = [w.name for w in self._wheels]
        self._edge_normals = np.array([self.robot.axis(a).normal for a in AXIS_NAMES])
        self._edge_normals_t = [tuple(float(v) for v in n) for n in self._edge_normals]
        self._base_axes_local = [tuple(inv_li[:3, k].tolist()) for k in range(3)]
        self._edge_wheels = [tuple(order.index(w) for w in self.robot.axis(a).wheels) for a in AXIS_NAMES]
        self._axis_dirs = {
            a: tuple((inv_li[:3, :3] @ tilt_axis_direction(self.robot, a)).tolist()) for a in AXIS_NAMES
        }
        self._base_z = tuple(inv_li[:3, 2].tolist())  # the Tibia z axis in the inertial frame
        self._cos_fallen = math.cos(cfg.fallen_angle)
        self._a_max = float(self.robot.limits.base_acceleration)
        self._track_events = False
        # constants of the per-step loop, as plain floats
        r = self.geometry.wheel_radius
        self._radius = float(r)
        self._reach2 = float((r + 0.005) ** 2)
        self._slew = cfg.clamp_base_acceleration
        self._cap_motor = cfg.wheel_torque_limit / r
        self._s_max = cfg.wheel_velocity_limit * r
        self._kp, self._ki = float(cfg.wheel_velocity_gain), float(cfg.wheel_position_gain)
        self._mu, self._th = float(cfg.friction), float(cfg.contact_threshold)
        self._world_frame = p.WORLD_FRAME
        self._truth_cache: PlantState | None = None
        self._selector = AxisSelector(self.robot)
        self._upper_collisions = True
        self._contact_mask = self._loaded = 0
        self._touching = False
        self._fallen = False
        imu = table.sensor_frames.get(table.mobile_base.imu_frame or "")
        imu_local = np.zeros(3) if imu is None else np.asarray(imu.origin_xyz, float)
        if imu is not None and imu.parent != table.mobile_base.root:
            imu_local = point_in_frame(frames, imu.parent, imu.origin_xyz)
        self._imu_local = (inv_li @ np.append(imu_local, 1.0))[:3]
        self._base_rot_local = inv_li[:3, :3]  # base (Tibia) axes in the inertial frame
        self._imu_local_t = tuple(float(v) for v in self._imu_local)
        self._posture_joints = {n: v for n, v in self.posture.items() if n in table.joints}
        # position-controlled joints: effort limits and gains
        self._motor_idx = [i for _, i in motor_joints]
        self._motor_names = [n for n, _ in motor_joints]
        self._motor_force = [
            (table.joints[n].limit.effort if table.joints[n].limit else 10.0) * cfg.joint_effort_scale
            for n in self._motor_names
        ]
        self._motor_gain = [min(1.0, self._dt / cfg.joint_time_constant)] * len(motor_joints)
        if "torso" not in self._link_index or self._link_index["torso"] < 0:
            raise ConfigError("the simulated body has no 'torso' link to push")
        self._torso = self._link_index["torso"]

    # ------------------------------------------------------------------------------------------
    # Inverse kinematics of the upper body
    # ------------------------------------------------------------------------------------------

    # ------------------------------------------------------------------------------------------
    # PlantBackend interface
    # ------------------------------------------------------------------------------------------

    def reset(self, base_velocity: np.ndarray | None = None, yaw: float = 0.0) -> PlantState:
        """Stand on three wheels with the base CoM over the origin, heading ``yaw``, in the posture,
        after ``settle_time`` of standing still; then optionally moving at ``base_velocity`` (world,
        m/s: the whole robot, and the wheels' set-point until the first :meth:`step`)."""
        v0 = np.zeros(2) if base_velocity is None else np.asarray(base_velocity, dtype=float).reshape(-1)
        if v0.shape != (2,) or not np.all(np.isfinite(v0)):
            raise ValueError(f"base_velocity must be 2 finite numbers (vx, vy) in m/s, got {base_velocity!r}")
        if not math.isfinite(float(yaw)):
            raise ValueError(f"yaw must be a finite number, got {yaw!r}")
        p, cid, body = self._p, self._cid, self._body
        yaw = float(yaw)
        cy, sy = math.cos(yaw), math.sin(yaw)
        Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        g = self.geometry
        # Tibia frame: at the ground height, rotated by yaw, with the base CoM over the origin
        tibia_xy = -(Rz[:2, :2] @ g.base_com[:2])
        T_tibia = make_transform([tibia_xy[0], tibia_xy[1], g.ground_height], Rz)
        self._set_base_link_pose(T_tibia)
        p.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        for name, i in self._motor_joints:
            p.resetJointState(body, i, self.posture.get(name, 0.0), 0.0, physicsClientId=cid)
        self._q_ik = np.array([self.posture.get(j, 0.0) for j in self._ik_names])
        self._motor_target = [float(self.posture.get(n, 0.0)) for n in self._motor_names]
        self._motor_velocity = [0.0] * len(self._motor_names)
        self._ik_slots = [self._motor_names.index(j) for j in self._ik_names]
        self._ik_motor = (
            [self._motor_idx[k] for k in self._ik_slots],
            [self._motor_force[k] for k in self._ik_slots],
            [self._motor_gain[k] for k in self._ik_slots],
            [1.0] * len(self._ik_slots),
        )
        self._offset_ref = Rz[:2, :2] @ self.upper_body_offset(self._q_ik)
        self._apply_motor_targets()
        for w in self._wheels:
            w.integral = w.traction = w.normal_force = 0.0
            w.contact_point = (0.0, 0.0, 0.0)
        self._v_sp = self._v_cmd = (0.0, 0.0)
        self._yaw_rate_cmd = 0.0
        self._t = 0.0
        self._n_steps = 0
        self._fallen = False
        self._pushes: list[Push] = []
        self._push_now = (0.0, 0.0, 0.0)
        self._track_events = False
        p.changeDynamics(body, -1, lateralFriction=0.0, physicsClientId=cid)  # frictionless wheels
        self._set_upper_collisions(False)
        self._refresh()
        self._read_contacts()
        self._gate_upper_collisions()
        # settle: stand still, wheels holding, then put the base CoM back over the origin exactly
        for _ in range(int(round(self.config.settle_time / self._dt))):
            self._substep()
        T_now = self._base_link_pose()
        T_now[:2, 3] = T_tibia[:2, 3]
        self._set_base_link_pose(T_now)
        p.resetBaseVelocity(body, [float(v0[0]), float(v0[1]), 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        for _, i in self._motor_joints:
            q = p.getJointState(body, i, physicsClientId=cid)[0]
            p.resetJointState(body, i, q, 0.0, physicsClientId=cid)
        for w in self._wheels:
            w.integral = 0.0
        self._v_sp = self._v_cmd = (float(v0[0]), float(v0[1]))
        self._t = 0.0
        self._n_steps = 0
        self._fallen = False
        self._vel_before = None  # base velocities before the last physics step (None: at rest)
        self._refresh()
        self._read_contacts()
        self._measure_wheel_speeds()  # the wheel sensors at t = 0 (the traction loop updates them)
        self.events: list[ContactEvent] = []
        self.last_impact_rate: float | None = None
        self._contact_set = self._wheels_down()
        self._contact_mask = self._loaded
        self._track_events = True
        # push points: fixed on the torso, at a height above the ground on the vertical of the base CoM
        T_torso = self._torso_pose()
        bx, by, _ = self._world(self._b_local)
        inv_torso = np.linalg.inv(T_torso)
        self._push_point_a = (inv_torso @ np.array([bx, by, 0.0, 1.0]))[:3]
        self._push_point_b = inv_torso[:3, :3] @ np.array([0.0, 0.0, 1.0])
        self._push_points: dict[float, tuple[float, float, float]] = {}
        self._reset_velocity = v0.copy()
        self._samples: deque[_Sample] = deque(maxlen=6)
        self._add_sample()
        self._estimate: PlantState | None = None
        if self.estimator is not None:
            if hasattr(self.estimator, "reset"):
                self.estimator.reset()
            if hasattr(self.estimator, "initialize"):
                self.estimator.initialize(self.truth())
            self._update_estimator()
        return self.truth()

    def step(self, command: Command, duration: float, pushes: list[Push]) -> PlantState:
        """Apply ``command`` for ``duration`` s (physics sub-steps of ``timestep``; the duration is
        rounded to a whole number of them) with ``pushes``; return the true state at the end."""
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ValueError(f"duration must be a finite number >= 0 s, got {duration!r}")
        v_cmd = np.asarray(command.base_velocity, dtype=float).reshape(2)
        u = np.asarray(command.upper_body_velocity, dtype=float).reshape(2)
        yaw_rate = float(command.yaw_rate)
        if not (np.all(np.isfinite(v_cmd)) and np.all(np.isfinite(u)) and math.isfinite(yaw_rate)):
            raise ValueError(f"command must be finite, got {command!r}")
        limits = self.robot.limits
        if self.config.clamp_base_velocity:
            v_cmd = np.clip(v_cmd, -limits.base_velocity, limits.base_velocity)
        self._v_cmd, self._yaw_rate_cmd = (float(v_cmd[0]), float(v_cmd[1])), yaw_rate
        self._pushes = list(pushes)
        n = int(round(duration / self._dt))
        if n == 0:
            return self.truth()
        # upper body: integrate the offset reference, clamp it to the reach box, solve the IK
        yaw = self._samples[-1].yaw
        offset = self._offset_ref + u * (n * self._dt)
        cy, sy = math.cos(yaw), math.sin(yaw)
        fwd, left = cy * offset[0] + sy * offset[1], -sy * offset[0] + cy * offset[1]
        if self.config.clamp_upper_body_to_reach:
            kx, ky = limits.upper_body_reach
            fwd, left = min(max(fwd, -kx), kx), min(max(left, -ky), ky)
            offset = np.array([cy * fwd - sy * left, sy * fwd + cy * left])
        self._offset_ref = offset
        q_start = self._q_ik.copy()
        q_end = self.solve_ik(np.array([fwd, left]), q_start) if not self._fallen else q_start
        self._q_ik = q_end
        q0, dq = q_start.tolist(), (q_end - q_start).tolist()
        rate = ((q_end - q_start) / (n * self._dt)).tolist()
        moving = any(d != 0.0 for d in dq)
        slots = self._ik_slots
        # samples for the finite differences: the last two sub-steps (velocity) and two sub-steps one
        # acceleration window earlier
        w = self._window
        sample_at = {n - 1, n - 2, n - 2 - w, n - 1 - w}
        estimator, every = self.estimator, self._estimator_every
        sent = [self._motor_target[k] for k in slots]
        for k in range(n):
            if moving and not self._fallen:  # joint targets interpolated over the step
                f = (k + 1) / n
                sent = [a + f * d for a, d in zip(q0, dq, strict=True)]
                self._apply_ik_targets(sent, rate)
            self._substep()
            if k in sample_at:
                self._add_sample()
            if estimator is not None and self._n_steps % every == 0:
                self._update_estimator()
        if moving:  # hold the last target sent
            for slot, q in zip(slots, sent, strict=True):
                self._motor_target[slot], self._motor_velocity[slot] = q, 0.0
            self._apply_ik_targets(sent, [0.0] * len(slots))
        return self.truth()

    def observe(self) -> PlantState:
        """The estimator's latest state when an estimator was given, else a copy of the true state."""
        if self.estimator is None:
            return self.truth()
        if self._estimate is None:
            self._update_estimator()
        return self._estimate

    # ------------------------------------------------------------------------------------------
    # Sensors and diagnostics
    # ------------------------------------------------------------------------------------------

    @property
    def t(self) -> float:
        return self._t

    def camera_image(
        self,
        width: int = 320,
        height: int = 240,
        distance: float = 2.2,
        yaw_deg: float = 50.0,
        pitch_deg: float = -18.0,
    ) -> np.ndarray:
        """An RGB picture (``height × width × 3``, uint8) of the robot by PyBullet's software renderer
        (TinyRenderer: headless, no GPU), the camera ``distance`` m from the base, looking at it from
        azimuth ``yaw_deg`` and elevation ``pitch_deg`` (degrees, PyBullet's convention)."""
        p, cid = self._p, self._cid
        pos, _ = p.getBasePositionAndOrientation(self._body, physicsClientId=cid)
        target = [pos[0], pos[1], 0.55]
        view = p.computeViewMatrixFromYawPitchRoll(target, distance, yaw_deg, pitch_deg, 0.0, 2)
        proj = p.computeProjectionMatrixFOV(50.0, width / height, 0.05, 20.0)
        _, _, rgba, _, _ = p.getCameraImage(
            width, height, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=cid
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def close(self) -> None:
        """Disconnect from PyBullet (the plant is unusable afterwards)."""
        if getattr(self, "_cid", -1) >= 0:
            with contextlib.suppress(Exception):  # already disconnected
                self._p.disconnect(physicsClientId=self._cid)
            self._cid = -1

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order
        with contextlib.suppress(Exception):
            self.close()

    # ------------------------------------------------------------------------------------------
    # Internals
    # ------------------------------------------------------------------------------------------

    def _set_base_link_pose(self, T_link: np.ndarray) -> None:
        """Place the base link (``Tibia``) frame at ``T_link`` (the simulator holds the inertial frame)."""
        T = T_link @ self._base_inertial
        self._p.resetBasePositionAndOrientation(
            self._body, T[:3, 3].tolist(), _matrix_quat(T[:3, :3]), physicsClientId=self._cid
        )

    def _base_link_pose(self) -> np.ndarray:
        pos, quat = self._p.getBasePositionAndOrientation(self._body, physicsClientId=self._cid)
        return make_transform(pos, _quat_matrix(self._p, quat)) @ np.linalg.inv(self._base_inertial)

    def _push_point(self, height: float) -> tuple[float, float, float]:
        """The push point of a height (m above the ground at reset) in the torso's URDF frame."""
        point = self._push_points.get(height)
        if point is None:
            point = tuple((self._push_point_a + height * self._push_point_b).tolist())
            self._push_points[height] = point
        return point

    def _torso_pose(self) -> np.ndarray:
        """Pose of the torso link frame (URDF frame) in the world."""
        state = self._p.getLinkState(self._body, self._torso, physicsClientId=self._cid)
        return make_transform(state[4], _quat_matrix(self._p, state[5]))

    def _apply_motor_targets(self) -> None:
        """Send every position motor its target (``_motor_target``, ``_motor_velocity``)."""
        self._p.setJointMotorControlArray(
            self._body,
            self._motor_idx,
            self._p.POSITION_CONTROL,
            targetPositions=self._motor_target,
            targetVelocities=self._motor_velocity,
            forces=self._motor_force,
            positionGains=self._motor_gain,
            velocityGains=[1.0] * len(self._motor_idx),
            physicsClientId=self._cid,
        )

    def _refresh(self) -> None:
        """Read the base pose and velocity (after a physics step or a reset) into the cache."""
        p, cid, body = self._p, self._cid, self._body
        pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        self._pos = pos
        self._R = p.getMatrixFromQuaternion(quat)  # row-major 3×3 of the base inertial frame
        self._lin, self._ang = p.getBaseVelocity(body, physicsClientId=cid)

    def _world(self, local: tuple[float, float, float]) -> tuple[float, float, float]:
        """A point of the base inertial frame in the world (from the cache)."""
        R, pos, (x, y, z) = self._R, self._pos, local
        return (
            pos[0] + R[0] * x + R[1] * y + R[2] * z,
            pos[1] + R[3] * x + R[4] * y + R[5] * z,
            pos[2] + R[6] * x + R[7] * y + R[8] * z,
        )

    def _substep(self) -> None:
        """One physics step: wheel traction, pushes, ``stepSimulation``, then contacts and events.

        Per step: one base pose, one base velocity and one contact query, the wheels' traction as one
        force and one torque on the base, one force per active push; plain floats (no numpy)."""
        p, cid, body, dt = self._p, self._cid, self._body, self._dt
        lin, ang = self._lin, self._ang
        self._apply_traction()
        apply_force, world_frame = p.applyExternalForce, self._world_frame
        # pushes at the middle of the step, at their point on the torso
        total = (0.0, 0.0, 0.0)
        if self._pushes:
            t_mid = self._t + 0.5 * dt
            torso = None
            for push in self._pushes:
                u = (t_mid - push.start) / push.duration  # the window test of Push.force_at, first
                if u < 0.0 or u >= 1.0:
                    continue
                fx, fy, fz = push.force_at(t_mid).tolist()
                if fx == 0.0 and fy == 0.0 and fz == 0.0:
                    continue
                if torso is None:
                    state = p.getLinkState(body, self._torso, physicsClientId=cid)
                    torso = (state[4], p.getMatrixFromQuaternion(state[5]))
                total = (total[0] + fx, total[1] + fy, total[2] + fz)
                (ox, oy, oz), Rt = torso
                x, y, z = self._push_point(push.height)
                point = (
                    ox + Rt[0] * x + Rt[1] * y + Rt[2] * z,
                    oy + Rt[3] * x + Rt[4] * y + Rt[5] * z,
                    oz + Rt[6] * x + Rt[7] * y + Rt[8] * z,
                )
                apply_force(body, self._torso, (fx, fy, fz), point, world_frame, physicsClientId=cid)
        self._push_now = total
        p.stepSimulation(physicsClientId=cid)
        self._n_steps += 1
        self._t = self._n_steps * dt
        self._truth_cache = None
        pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=cid)  # as _refresh
        self._pos, self._R = pos, p.getMatrixFromQuaternion(quat)
        self._lin, self._ang = p.getBaseVelocity(body, physicsClientId=cid)
        self._vel_before = (lin, ang)  # for the IMU's finite-difference accelerations
        self._read_contacts()
        if not self._upper_collisions and (self._fallen or self._n_steps % UPPER_COLLISION_CHECK_EVERY == 0):
            self._gate_upper_collisions()
        R, (zx, zy, zz) = self._R, self._base_z  # the new pose
        if self._track_events and (  # else nothing happens: the same wheels down, no fall
            self._loaded != self._contact_mask
            or not self._fallen
            and (self._touching or R[6] * zx + R[7] * zy + R[8] * zz < self._cos_fallen)
        ):
            self._after_substep(ang)

    def _set_upper_collisions(self, enabled: bool) -> None:
        """Collisions of the upper-body links with the ground on or off (see UPPER_COLLISION_HEIGHT)."""
        for i in self._upper_indices:
            self._p.setCollisionFilterPair(
                self._body, self._plane, i, -1, int(enabled), physicsClientId=self._cid
            )
        self._upper_collisions = enabled

    def _gate_upper_collisions(self) -> None:
        """Switch the upper body's ground collisions on once fallen or once a link's bounding box is
        below UPPER_COLLISION_HEIGHT (they stay on until the next reset)."""
        if self._upper_collisions:
            return
        p, cid, body = self._p, self._cid, self._body
        if self._fallen or any(
            p.getAABB(body, i, physicsClientId=cid)[0][2] < UPPER_COLLISION_HEIGHT
            for i in self._upper_indices
        ):
            self._set_upper_collisions(True)


def _matrix_quat(R: np.ndarray) -> list[float]:
    """Quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    return [x, y, z, w]
