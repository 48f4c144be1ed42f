"""A rigid-body Pepper in PyBullet that really tilts: the backend ``name = "pybullet"``.

The body is the URDF of :mod:`toolbox.urdf`, built from the link table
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

The wheels are welded to the base and lumped with it into one link (by :func:`~toolbox.urdf.build_urdf`:
PyBullet's own ``URDF_MERGE_FIXED_LINKS`` misplaces the composite CoM of a re-rooted chain); a contact
belongs to a wheel when it lies on that wheel's sphere. The base's lateral friction is 0 (its skirt
included) until the robot has fallen, then ``friction``.

**Upper body**: HipRoll, HipPitch and KneePitch are position-controlled (PyBullet motors with the
URDF's effort limits, time constant ``joint_time_constant``, feed-forward joint velocity).
``Command.upper_body_velocity`` is integrated into an offset reference ``o_ref = c̄ − b̄`` (world,
optionally clamped to the reach box of the base frame), and a damped-least-squares inverse kinematics
(:class:`~toolbox.kinematics.LumpedChain`) gives the hip roll/pitch that put the upper-body CoM there
(knee held); the joint targets are interpolated over each :meth:`PybulletPlant.step`. With the hips'
limits the reach is about ±0.14 m forward/backward but only ±0.060 m sideways (HipRoll ±0.515 rad).
The arms and head are held in StandInit: rigidly by default (``arm_joints="rigid"``: fixed joints
lumped into the torso, ~5× faster stepping, 23× instead of 4× real time), or by position-controlled
motors (``arm_joints="position"``).

**Sensors**: :meth:`PybulletPlant.imu_sample` (true gyrometer and accelerometer of the base IMU),
:meth:`~PybulletPlant.joint_positions`, :meth:`~PybulletPlant.wheel_velocities`; an estimator given to
the constructor (:class:`StateEstimator`) is fed with them every ``estimator_period`` and answers
:meth:`~PybulletPlant.observe` (without one, ``observe`` is the truth).

**Pushes**: ``Push.force_at(t)`` (at the middle of each physics step) is applied in the world frame at
a point fixed on the torso, the point that was at ``Push.height`` above the ground on the vertical
through the base CoM in the standing posture at reset.

**Truth** (:class:`~toolbox.plants.base.PlantState`): ``b``, ``c`` are the **bar positions**: the base
and upper-body CoMs rotated back by the base tilt (the rotation taking the base's z axis to the
vertical) about the line through the centres of the tilt edge's two wheels (the pivot of sphere
wheels), so that they are where the CoMs would be if the base were flat (equation (3) of the paper);
velocities and accelerations by finite differences (over one physics step, and over
``acceleration_window``). ``tilt_axis``/``psi``/``psi_dot`` come from the base orientation through
:func:`~toolbox.tilt_axis.select_tilt_axis` and :func:`~toolbox.tilt_axis.tilt_rate_about` (None and
zeros while the three wheels are on the ground). ``wheels_in_contact``: normal force above
``contact_threshold``. ``fallen`` (latched): base tilt beyond ``fallen_angle`` or any other part of the
robot on the ground; the wheels then stop driving.

Frames and units: world frame z up, SI units. The base frame has x forward, y left.
"""

from __future__ import annotations

import contextlib
import math
import tempfile
from collections import deque
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from ..config import AXIS_NAMES
from ..exceptions import ConfigError
from ..kinematics import (
    DEFAULT_LINKS_PATH,
    LinkTable,
    LumpedChain,
    base_geometry,
    forward_kinematics,
    link_coms,
    load_link_table,
    make_transform,
    mass_center,
    point_in_frame,
)
from ..robot import Robot
from ..tilt_axis import select_tilt_axis, tilt_angle_about, tilt_axis_direction
from ..urdf import build_urdf
from .base import Command, PlantState, Push
from .reduced import ContactEvent

LEG_JOINTS = ("HipRoll", "HipPitch", "KneePitch")


@dataclass(frozen=True)
class PybulletPlantConfig:
    """Options of the PyBullet plant (SI units).

    Attributes:
        timestep: physics step, s (1 kHz by default), in (0, 0.005].
        gui: True to open PyBullet's viewer (GUI mode) instead of DIRECT.
        solver_iterations: PyBullet constraint-solver iterations per step (contacts and motors), ≥ 1.
        wheel_model: 'traction' (frictionless sphere wheels driven by contact forces, see the module
            docstring) or 'rollers' (not implemented).
        friction: μ, grip of the wheels' traction (|F_i| ≤ μ N_i) and friction of the other links with
            the ground, > 0.
        wheel_torque_limit: wheel motor torque, N·m (the force at the contact is capped at torque /
            radius). Default 10 N·m: 143 N at the rim of the 0.07 m wheel, for ~4 m/s² of the 28.7 kg
            robot even on two wheels (≈ 65 N each) with margin; the URDF's 3.25 N·m is the public
            motion API's cap (46 N: about 1.6 m/s² on three wheels), too low for recoveries.
        wheel_velocity_limit: wheel speed, rad/s (the rim-speed set-point is capped at limit · radius).
            Default 40 rad/s: 2.8 m/s at the rim, enough for 2 m/s of the base in any direction plus a
            turn; the URDF's 6.28 rad/s (0.44 m/s) is the public API's cap, while the paper's robot
            reached 1.8 m/s in recoveries.
        wheel_velocity_gain: k_p of each wheel's velocity loop, N/(m/s). Default 1000: with the three
            wheels (Σ r_i r_iᵀ = 1.5 I) a 19 ms time constant of the 28.7 kg robot.
        wheel_position_gain: k_i of the loop, N/m (the stiffness holding the wheel position). Default
            1e4: closed-loop poles ≈ −14 and −36 s⁻¹ (well damped).
        clamp_base_velocity: clamp the base velocity set-point to ±``robot.limits.base_velocity`` per
            world axis.
        clamp_base_acceleration: slew-limit the base velocity set-point to
            ±``robot.limits.base_acceleration`` per world axis.
        joint_time_constant: time constant of the upper-body joints' position motors, s (PyBullet
            position gain = timestep / τ), ≥ timestep.
        joint_effort_scale: factor on the URDF effort limits of the position-controlled joints, > 0.
        arm_joints: 'rigid' (arms and head fixed in the posture and merged into the torso) or
            'position' (position-controlled motors holding the posture; about 5× slower).
        posture: the standing posture of the link table (arms, head, initial legs).
        ik_joints: joints moved by the upper-body inverse kinematics (others of HipRoll, HipPitch,
            KneePitch are held in the posture).
        ik_damping: λ of the damped least squares, m.
        clamp_upper_body_to_reach: clamp the offset reference c̄ − b̄ to ``robot.limits.upper_body_reach``
            (base frame), as the reduced plant does.
        fallen_angle: base tilt (angle between its z axis and the vertical) declared fallen, rad, in
            (0, π/2].
        contact_threshold: normal force above which a wheel counts as on the ground, N, > 0.
        tilt_angle_tolerance: tilt below which the base is flat for :func:`select_tilt_axis`, rad.
        acceleration_window: finite-difference window of the reported accelerations, s (≥ timestep).
        settle_time: time the robot stands still (wheels holding) at reset before t = 0, s, ≥ 0.
        estimator_period: period at which an estimator given to the plant is updated, s (≥ timestep).
        links_path: the link table YAML (default: the shipped ``configs/robots/pepper_links.yaml``).
    """

    timestep: float = 0.001
    gui: bool = False
    solver_iterations: int = 50
    wheel_model: Literal["traction", "rollers"] = "traction"
    friction: float = 0.8
    wheel_torque_limit: float = 10.0
    wheel_velocity_limit: float = 40.0
    wheel_velocity_gain: float = 1000.0
    wheel_position_gain: float = 1.0e4
    clamp_base_velocity: bool = True
    clamp_base_acceleration: bool = True
    joint_time_constant: float = 0.01
    joint_effort_scale: float = 1.0
    arm_joints: Literal["rigid", "position"] = "rigid"
    posture: str = "StandInit"
    ik_joints: tuple[str, ...] = ("HipRoll", "HipPitch")
    ik_damping: float = 0.01
    clamp_upper_body_to_reach: bool = True
    fallen_angle: float = 1.0
    contact_threshold: float = 1.0
    tilt_angle_tolerance: float = 1e-3
    acceleration_window: float = 0.01
    settle_time: float = 0.05
    estimator_period: float = 0.01
    links_path: str | None = None

    def __post_init__(self) -> None:
        choices = {"wheel_model": ("traction", "rollers"), "arm_joints": ("rigid", "position")}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in choices:
                if value not in choices[f.name]:
                    raise ConfigError(
                        f"PybulletPlantConfig.{f.name} must be one of {list(choices[f.name])}, got {value!r}"
                    )
            elif f.type in ("bool", bool):
                if not isinstance(value, bool):
                    raise ConfigError(f"PybulletPlantConfig.{f.name} must be a bool, got {value!r}")
            elif f.name in ("posture", "links_path"):
                if value is not None and (not isinstance(value, str) or not value):
                    raise ConfigError(
                        f"PybulletPlantConfig.{f.name} must be a non-empty string, got {value!r}"
                    )
            elif f.name == "ik_joints":
                if not value or not all(j in LEG_JOINTS for j in value) or len(set(value)) != len(value):
                    raise ConfigError(
                        f"PybulletPlantConfig.ik_joints must be distinct names among {list(LEG_JOINTS)}, "
                        f"got {value!r}"
                    )
            elif isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ConfigError(f"PybulletPlantConfig.{f.name} must be a finite number, got {value!r}")
        positive = (
            "friction",
            "wheel_torque_limit",
            "wheel_velocity_limit",
            "wheel_velocity_gain",
            "joint_effort_scale",
            "ik_damping",
            "contact_threshold",
        )
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"PybulletPlantConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("wheel_position_gain", "tilt_angle_tolerance", "settle_time"):
            if getattr(self, name) < 0.0:
                raise ConfigError(f"PybulletPlantConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0.0 < self.timestep <= 0.005:
            raise ConfigError(f"PybulletPlantConfig.timestep must be in (0, 0.005] s, got {self.timestep!r}")
        if not isinstance(self.solver_iterations, int) or self.solver_iterations < 1:
            raise ConfigError(
                "PybulletPlantConfig.solver_iterations must be an integer >= 1, "
                f"got {self.solver_iterations!r}"
            )
        for name in ("joint_time_constant", "acceleration_window", "estimator_period"):
            if getattr(self, name) < self.timestep:
                raise ConfigError(
                    f"PybulletPlantConfig.{name} must be >= timestep = {self.timestep:g} s, "
                    f"got {getattr(self, name)!r}"
                )
        if not 0.0 < self.fallen_angle <= math.pi / 2:
            raise ConfigError(
                f"PybulletPlantConfig.fallen_angle must be in (0, pi/2] rad, got {self.fallen_angle!r}"
            )


@dataclass(frozen=True)
class ImuSample:
    """What the base IMU measures (true values, no noise), in the IMU frame (axes of the base frame).

    Attributes:
        t: time, s.
        angular_velocity: gyrometer, rad/s (3,).
        specific_force: accelerometer, m/s² (3,): acceleration of the sensor point minus gravity
            (+g up when standing still).
    """

    t: float
    angular_velocity: np.ndarray
    specific_force: np.ndarray


class StateEstimator(Protocol):
    """What the plant needs of an estimator to answer :meth:`PybulletPlant.observe` with it.

    ``update`` is called every ``estimator_period`` during :meth:`PybulletPlant.step` (and at reset);
    an optional ``reset()`` method is called by :meth:`PybulletPlant.reset` first.
    """

    def update(
        self,
        t: float,
        imu_sample: ImuSample,
        joint_positions: dict[str, float],
        wheel_velocities: dict[str, float],
    ) -> PlantState: ...


@dataclass(frozen=True)
class ContactForces:
    """Contact forces at the current time.

    Attributes:
        wheel_normal_forces: normal force of each wheel, N.
        wheel_traction_forces: traction force of each wheel along its rolling direction, N (as applied
            during the last physics step).
        body_normal_force: normal force on the ground of every other part of the robot, N.
    """

    wheel_normal_forces: dict[str, float]
    wheel_traction_forces: dict[str, float]
    body_normal_force: float


@dataclass
class _Sample:
    t: float
    b: np.ndarray  # bar position of the base CoM (2,)
    c: np.ndarray  # bar position of the upper-body CoM (2,)
    omega: np.ndarray  # base angular velocity, world (3,)
    yaw: float


@dataclass
class _Wheel:
    """State of one wheel's traction loop (tuples: plain floats are faster than numpy here)."""

    name: str
    centre: tuple[float, float, float]  # wheel centre in the base inertial frame
    rolling: tuple[float, float, float]  # rolling direction ẑ × axle in the base inertial frame
    integral: float = 0.0  # ∫ (set-point − speed) dt, m
    normal_force: float = 0.0  # N, from the last physics step's contact points
    traction: float = 0.0  # N, along the rolling direction, as applied in the last step
    contact_point: tuple[float, float, float] = (0.0, 0.0, 0.0)  # world (on the ground)
    speed: float = 0.0  # rolling-direction speed of the contact point, m/s
    setpoint: float = 0.0  # m/s


def _quat_matrix(p: Any, quat) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)


class PybulletPlant:
    """Rigid-body simulation backend in PyBullet (see the module docstring for the model).

    Args:
        robot: the robot (wheel names, tilt axes and limits; the mass properties come from the link
            table).
        config: options; defaults to ``PybulletPlantConfig()``.
        estimator: optional state estimator (:class:`StateEstimator`) answering :meth:`observe`; when
            None, :meth:`observe` returns the truth.

    Attributes:
        name: 'pybullet'.
        table: the link table; ``geometry``: its :class:`~toolbox.kinematics.BaseGeometry` in the posture.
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
        self.table: LinkTable = load_link_table(cfg.links_path or DEFAULT_LINKS_PATH)
        posture = self.table.posture(cfg.posture)
        self.posture = posture
        self.geometry = base_geometry(self.table, posture)
        names = set(self.table.mobile_base.wheel_joints)
        if names != set(robot.wheel_positions):
            raise ConfigError(
                f"robot wheels {sorted(robot.wheel_positions)} differ from the link table's {sorted(names)}"
            )
        for j in LEG_JOINTS:
            if j not in self.table.joints:
                raise ConfigError(f"link table has no joint {j!r}")
        self._g = float(robot.config.gravity)
        self._dt = cfg.timestep
        self._window = max(1, int(round(cfg.acceleration_window / cfg.timestep)))
        self._estimator_every = max(1, int(round(cfg.estimator_period / cfg.timestep)))
        self._connect()
        self._build_body()
        self._setup_ik()
        self.reset()

    # ------------------------------------------------------------------------------------------
    # Construction
    # ------------------------------------------------------------------------------------------

    def _connect(self) -> None:
        p = self._p
        self._cid = p.connect(p.GUI if self.config.gui else p.DIRECT)
        if self._cid < 0:
            raise RuntimeError("could not connect to PyBullet")
        p.setGravity(0.0, 0.0, -self._g, physicsClientId=self._cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self._dt,
            numSolverIterations=self.config.solver_iterations,
            numSubSteps=0,
            physicsClientId=self._cid,
        )
        plane_shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self._cid)
        self._plane = p.createMultiBody(0.0, plane_shape, physicsClientId=self._cid)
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
        imu = table.sensor_frames.get(table.mobile_base.imu_frame or "")
        imu_local = np.zeros(3) if imu is None else np.asarray(imu.origin_xyz, float)
        if imu is not None and imu.parent != table.mobile_base.root:
            imu_local = point_in_frame(frames, imu.parent, imu.origin_xyz)
        self._imu_local = (inv_li @ np.append(imu_local, 1.0))[:3]
        self._base_rot_local = inv_li[:3, :3]  # base (Tibia) axes in the inertial frame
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

    def _setup_ik(self) -> None:
        table, cfg = self.table, self.config
        upper = [n for n in table.links if n not in table.base_links()]
        self._ik_names = list(cfg.ik_joints)
        held = {k: v for k, v in self.posture.items() if k not in self._ik_names}
        self._ik_chain = LumpedChain(table, self._ik_names, upper, held)
        self._ik_lower = np.array([table.joints[j].limit.lower for j in self._ik_names])
        self._ik_upper = np.array([table.joints[j].limit.upper for j in self._ik_names])
        frames = forward_kinematics(table, self.posture)
        _, b = mass_center(table, link_coms(table, frames), table.base_links())
        self._ik_b = b[:2]

    # ------------------------------------------------------------------------------------------
    # Inverse kinematics of the upper body
    # ------------------------------------------------------------------------------------------

    def upper_body_offset(self, q: np.ndarray) -> np.ndarray:
        """c̄ − b̄ in the base frame (x, y), m, for the IK joints at ``q`` (others in the posture)."""
        return self._ik_chain.com(q)[:2] - self._ik_b

    def solve_ik(
        self, offset_base: np.ndarray, q0: np.ndarray | None = None, iterations: int = 8
    ) -> np.ndarray:
        """IK joint positions (in ``config.ik_joints`` order) placing the upper-body CoM at
        ``offset_base`` (x, y, base frame, m) from the base CoM: damped least squares from ``q0``,
        clamped to the joint limits."""
        q = np.array(self._q_ik if q0 is None else q0, float)
        lam2 = self.config.ik_damping**2
        target = np.asarray(offset_base, float)
        for _ in range(iterations):
            err = target - self.upper_body_offset(q)
            if float(np.abs(err).max()) < 1e-7:
                break
            J = self._ik_chain.jacobian(q)[:2]
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(2), err)
            q = np.clip(q + dq, self._ik_lower, self._ik_upper)
        return q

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
        self._motor_target = np.array([self.posture.get(n, 0.0) for n in self._motor_names])
        self._motor_velocity = np.zeros(len(self._motor_names))
        self._ik_slots = [self._motor_names.index(j) for j in self._ik_names]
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
        self._refresh()
        self._read_contacts()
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
        self._acc = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._refresh()
        self._read_contacts()
        self.events: list[ContactEvent] = []
        self.last_impact_rate: float | None = None
        self._contact_set = self._wheels_down()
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
        self._samples.append(self._sample())
        self._estimate: PlantState | None = None
        if self.estimator is not None:
            if hasattr(self.estimator, "reset"):
                self.estimator.reset()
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
        rate = (q_end - q_start) / (n * self._dt)
        moving = bool(np.any(q_end != q_start))
        # samples for the finite differences: the last two sub-steps (velocity) and two sub-steps one
        # acceleration window earlier
        w = self._window
        sample_at = {n - 1, n - 2, n - 2 - w, n - 1 - w}
        for k in range(n):
            if moving and not self._fallen:
                q = q_start + (k + 1) / n * (q_end - q_start)
                for slot, value, qd in zip(self._ik_slots, q, rate, strict=True):
                    self._motor_target[slot] = value
                    self._motor_velocity[slot] = qd
                self._apply_motor_targets()
            self._substep()
            if k in sample_at:
                self._samples.append(self._sample())
            if self.estimator is not None and self._n_steps % self._estimator_every == 0:
                self._update_estimator()
        if moving:
            for slot in self._ik_slots:
                self._motor_velocity[slot] = 0.0
            self._apply_motor_targets()
        return self.truth()

    def observe(self) -> PlantState:
        """The estimator's latest state when an estimator was given, else a copy of the true state."""
        if self.estimator is None:
            return self.truth()
        if self._estimate is None:
            self._update_estimator()
        return self._estimate

    def truth(self) -> PlantState:
        """The true state at the current time (a fresh object)."""
        s = list(self._samples)
        last = s[-1]
        dt = self._dt
        # velocity pairs: consecutive samples one physics step apart
        pairs = [(s[i], s[i + 1]) for i in range(len(s) - 1) if abs(s[i + 1].t - s[i].t - dt) < 1e-9]
        ab = ac = np.zeros(2)
        omega_dot = np.zeros(3)
        if pairs and pairs[-1][1] is last:
            a, b_ = pairs[-1]
            vb, vc = (b_.b - a.b) / dt, (b_.c - a.c) / dt
            yaw_rate = (b_.yaw - a.yaw) / dt
            older = [pr for pr in pairs[:-1] if pr[1].t < last.t - 0.5 * dt]
            if older:  # the pair closest to one window back
                target = last.t - self._window * dt
                a0, b0 = min(older, key=lambda pr: abs(pr[1].t - target))
                span = last.t - b0.t
                ab = (vb - (b0.b - a0.b) / dt) / span
                ac = (vc - (b0.c - a0.c) / dt) / span
                omega_dot = (last.omega - b0.omega) / span
        else:  # just reset: the initial velocity
            vb = vc = self._reset_velocity.copy()
            yaw_rate = 0.0
        R = self._base_rotation()
        up = R.T @ np.array([0.0, 0.0, 1.0])
        omega_base = R.T @ last.omega
        down = self._wheels_down()
        axis, psi, psi_dot, psi_ddot = None, 0.0, 0.0, 0.0
        if len(down) < 3 or self._fallen:
            tol = self.config.tilt_angle_tolerance
            est = select_tilt_axis(self.robot, up, omega_base, tol)
            if est.psi > tol:
                axis, psi = est.axis, est.psi
            else:  # just lifting off: the edge still on the ground, else the fastest-tilting one
                axis = self._edge_of(down) or est.axis
                if axis is not None:
                    psi = max(0.0, tilt_angle_about(self.robot, axis, up))
            if axis is not None:
                u_axis = tilt_axis_direction(self.robot, axis)
                psi_dot = float(omega_base @ u_axis)
                psi_ddot = float((R.T @ omega_dot) @ u_axis)
        b = np.column_stack([last.b, vb, ab])
        c = np.column_stack([last.c, vc, ac])
        forces = [w.normal_force for w in self._wheels if w.name in down]
        if forces and sum(forces) > 0.0:
            cop = sum(w.normal_force * np.array(w.contact_point[:2]) for w in self._wheels if w.name in down)
            cop = cop / sum(forces)
        else:
            cop = last.b.copy()
        return PlantState(
            t=self._t,
            b=b,
            c=c,
            yaw=last.yaw,
            yaw_rate=float(yaw_rate),
            tilt_axis=axis,
            psi=float(psi),
            psi_dot=float(psi_dot),
            psi_ddot=float(psi_ddot),
            wheels_in_contact=tuple(down),
            cop=np.asarray(cop, float),
            push_force=np.array(self._push_now, dtype=float),
            fallen=self._fallen,
        )

    # ------------------------------------------------------------------------------------------
    # Sensors and diagnostics
    # ------------------------------------------------------------------------------------------

    @property
    def wheel_normal_forces(self) -> dict[str, float]:
        """Normal force of each wheel, N (from the contact points of the last physics step)."""
        return {w.name: w.normal_force for w in self._wheels}

    def contact_forces(self) -> ContactForces:
        """Wheel normal and traction forces and the other parts' normal force (N)."""
        return ContactForces(
            wheel_normal_forces=self.wheel_normal_forces,
            wheel_traction_forces={w.name: w.traction for w in self._wheels},
            body_normal_force=self._body_force,
        )

    def imu_sample(self) -> ImuSample:
        """True gyrometer and accelerometer of the base IMU (frame axes = base frame; the accelerometer
        at the URDF's position (0.0147, −0.0017, −0.263) m from the ``Tibia`` frame)."""
        R_in = np.array(self._R).reshape(3, 3)
        omega = np.array(self._ang)
        acc, alpha = (np.array(v) for v in self._acc)
        r = R_in @ self._imu_local
        a = acc + np.cross(alpha, r) + np.cross(omega, np.cross(omega, r))
        R_base = R_in @ self._base_rot_local
        gravity = np.array([0.0, 0.0, -self._g])
        return ImuSample(
            t=self._t, angular_velocity=R_base.T @ omega, specific_force=R_base.T @ (a - gravity)
        )

    def joint_positions(self) -> dict[str, float]:
        """Positions of the simulated joints (rad): the legs, and the arms/head (posture if rigid)."""
        p, cid = self._p, self._cid
        out = {n: v for n, v in self.posture.items() if n in self.table.joints}
        states = p.getJointStates(self._body, self._motor_idx, physicsClientId=cid)
        out.update({n: float(s[0]) for n, s in zip(self._motor_names, states, strict=True)})
        return out

    def wheel_velocities(self) -> dict[str, float]:
        """Wheel speeds, rad/s: the contact point's speed along the rolling direction over the radius
        (positive: driving the base along ``ẑ × axle``); for a wheel off the ground, its set-point."""
        r = self.geometry.wheel_radius
        down = set(self._wheels_down())
        return {w.name: (w.speed if w.name in down else w.setpoint) / r for w in self._wheels}

    @property
    def t(self) -> float:
        return self._t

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

    def _base_rotation(self) -> np.ndarray:
        """Rotation of the base (``Tibia``) frame in the world (from the cache)."""
        return np.array(self._R).reshape(3, 3) @ self._base_rot_local

    def _apply_motor_targets(self) -> None:
        self._p.setJointMotorControlArray(
            self._body,
            self._motor_idx,
            self._p.POSITION_CONTROL,
            targetPositions=self._motor_target.tolist(),
            targetVelocities=self._motor_velocity.tolist(),
            forces=self._motor_force,
            positionGains=self._motor_gain,
            velocityGains=[1.0] * len(self._motor_idx),
            physicsClientId=self._cid,
        )

    def _wheels_down(self) -> list[str]:
        th = self.config.contact_threshold
        return [w.name for w in self._wheels if w.normal_force > th]

    def _edge_of(self, down: list[str]) -> str | None:
        if len(down) != 2:
            return None
        for name in AXIS_NAMES:
            if set(self.robot.axis(name).wheels) == set(down):
                return name
        return None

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

    def _read_contacts(self) -> None:
        """Normal forces of the wheels and of the other parts, from the last step's contact points."""
        p, cid = self._p, self._cid
        R, pos = self._R, self._pos
        centres = [
            (
                pos[0] + R[0] * x + R[1] * y + R[2] * z,
                pos[1] + R[3] * x + R[4] * y + R[5] * z,
                pos[2] + R[6] * x + R[7] * y + R[8] * z,
            )
            for x, y, z in self._wheel_centres
        ]
        forces = [0.0, 0.0, 0.0]
        points: list[tuple[float, float, float] | None] = [None, None, None]
        body_force = 0.0
        touching = False
        reach2 = (self.geometry.wheel_radius + 0.005) ** 2  # contacts on a wheel sphere's surface
        for c in p.getContactPoints(bodyA=self._body, bodyB=self._plane, physicsClientId=cid):
            link, on_a, normal = c[3], c[5], c[9]
            wheel = -1
            if link == -1:  # the base: a wheel if the contact is on one of the wheel spheres
                for k, centre in enumerate(centres):
                    dx, dy, dz = on_a[0] - centre[0], on_a[1] - centre[1], on_a[2] - centre[2]
                    if dx * dx + dy * dy + dz * dz <= reach2:
                        wheel = k
                        break
            if wheel >= 0:
                forces[wheel] += normal
                points[wheel] = c[6]
            elif normal > 0.0 or c[8] < -1e-3:  # any other part of the robot on the ground
                body_force += normal
                touching = True
        r = self.geometry.wheel_radius
        for k, w in enumerate(self._wheels):
            w.normal_force = forces[k]
            w.contact_point = (
                points[k] if points[k] is not None else (centres[k][0], centres[k][1], centres[k][2] - r)
            )
        self._body_force = body_force
        self._touching = touching

    def _substep(self) -> None:
        """One physics step: wheel traction, pushes, ``stepSimulation``, then contacts and events."""
        p, cid, body, dt, cfg = self._p, self._cid, self._body, self._dt, self.config
        pos, R, lin, ang = self._pos, self._R, self._lin, self._ang
        # set-point slew limit
        if cfg.clamp_base_acceleration:
            dv = self._a_max * dt
            vx_sp = self._v_sp[0] + min(max(self._v_cmd[0] - self._v_sp[0], -dv), dv)
            vy_sp = self._v_sp[1] + min(max(self._v_cmd[1] - self._v_sp[1], -dv), dv)
        else:
            vx_sp, vy_sp = self._v_cmd[0], self._v_cmd[1]
        self._v_sp = (vx_sp, vy_sp)
        bx, by, _ = self._world(self._b_local)
        wz = self._yaw_rate_cmd
        r = self.geometry.wheel_radius
        cap_motor = cfg.wheel_torque_limit / r
        s_max = cfg.wheel_velocity_limit * r
        kp, ki, mu = cfg.wheel_velocity_gain, cfg.wheel_position_gain, cfg.friction
        th = cfg.contact_threshold
        world_frame = p.WORLD_FRAME
        fallen = self._fallen
        for w in self._wheels:
            l0, l1, l2 = w.rolling
            rx, ry = R[0] * l0 + R[1] * l1 + R[2] * l2, R[3] * l0 + R[4] * l1 + R[5] * l2
            norm = math.hypot(rx, ry)
            rx, ry = rx / norm, ry / norm
            px, py, pz = w.contact_point
            relx, rely, relz = px - pos[0], py - pos[1], pz - pos[2]
            # velocity of the base's material point at the contact: v + ω × rel
            vx = lin[0] + ang[1] * relz - ang[2] * rely
            vy = lin[1] + ang[2] * relx - ang[0] * relz
            w.speed = rx * vx + ry * vy
            sp = rx * (vx_sp - wz * (py - by)) + ry * (vy_sp + wz * (px - bx))
            w.setpoint = min(max(sp, -s_max), s_max)
            if fallen or w.normal_force <= th:
                w.traction = 0.0
                continue
            err = w.setpoint - w.speed
            w.integral += err * dt
            cap = min(mu * w.normal_force, cap_motor)
            force = kp * err + ki * w.integral
            if force > cap or force < -cap:
                force = cap if force > 0 else -cap
                if ki > 0.0:  # back-calculation anti-windup
                    w.integral = (force - kp * err) / ki
            w.traction = force
            p.applyExternalForce(
                body, -1, (force * rx, force * ry, 0.0), (px, py, pz), world_frame, physicsClientId=cid
            )
        # pushes at the middle of the step, at their point on the torso
        total = (0.0, 0.0, 0.0)
        if self._pushes:
            t_mid = self._t + 0.5 * dt
            torso = None
            for push in self._pushes:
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
                p.applyExternalForce(body, self._torso, (fx, fy, fz), point, world_frame, physicsClientId=cid)
        self._push_now = total
        p.stepSimulation(physicsClientId=cid)
        self._n_steps += 1
        self._t = self._n_steps * dt
        self._refresh()
        # finite-difference accelerations of the base inertial frame over the step (for the IMU)
        lin2, ang2 = self._lin, self._ang
        self._acc = (
            ((lin2[0] - lin[0]) / dt, (lin2[1] - lin[1]) / dt, (lin2[2] - lin[2]) / dt),
            ((ang2[0] - ang[0]) / dt, (ang2[1] - ang[1]) / dt, (ang2[2] - ang[2]) / dt),
        )
        self._read_contacts()
        self._after_substep(ang)

    def _tilt_rate_world(self, axis: str, omega) -> float:
        """ψ̇ about ``axis`` from the world angular velocity ``omega`` and the cached base pose."""
        u = self._world_dir(self._axis_dirs[axis])
        return omega[0] * u[0] + omega[1] * u[1] + omega[2] * u[2]

    def _world_dir(self, local) -> tuple[float, float, float]:
        R, (x, y, z) = self._R, local
        return (
            R[0] * x + R[1] * y + R[2] * z,
            R[3] * x + R[4] * y + R[5] * z,
            R[6] * x + R[7] * y + R[8] * z,
        )

    def _after_substep(self, omega) -> None:
        """Contact events and the fall check, after a physics step (``omega``: the base angular velocity
        before it, world, rad/s: a touchdown records the tilt rate just before the impact)."""
        if not self._track_events:
            return
        down = self._wheels_down()
        prev = self._contact_set
        if len(prev) == 3 and len(down) == 2:
            axis = self._edge_of(down)
            if axis is not None:
                self.events.append(ContactEvent(t=self._t, kind="liftoff", axis=axis, psi_dot=0.0))
        elif len(prev) == 2 and len(down) == 3:
            axis = self._edge_of(prev)
            if axis is not None:
                rate = min(self._tilt_rate_world(axis, omega), 0.0)
                self.last_impact_rate = rate
                self.events.append(ContactEvent(t=self._t, kind="touchdown", axis=axis, psi_dot=rate))
        self._contact_set = down
        if not self._fallen:
            cos_tilt = self._world_dir(self._base_z)[2]
            if self._touching or cos_tilt < self._cos_fallen:
                self._fallen = True
                # lying on the ground: the base (and its wheels) get the ground friction of the body
                self._p.changeDynamics(
                    self._body, -1, lateralFriction=self.config.friction, physicsClientId=self._cid
                )
                axis = self._edge_of(prev) or self._leaning_edge()
                self.events.append(
                    ContactEvent(
                        t=self._t, kind="fall", axis=axis, psi_dot=self._tilt_rate_world(axis, self._ang)
                    )
                )

    def _base_axes(self) -> tuple[tuple[float, float, float], ...]:
        """The base (``Tibia``) frame's x, y, z axes in the world, from the cached pose."""
        return tuple(self._world_dir(a) for a in self._base_axes_local)

    def _leaning_edge_index(self, up_x: float, up_y: float) -> int:
        """Index (in AXIS_NAMES) of the edge the base leans over most: the largest tilt angle, i.e. the
        largest −n · up_xy with ``up`` the world up in the base frame."""
        best, best_value = 0, -math.inf
        for k, (nx, ny) in enumerate(self._edge_normals_t):
            value = -(nx * up_x + ny * up_y)
            if value > best_value:
                best, best_value = k, value
        return best

    def _leaning_edge(self) -> str:
        x, y, z = self._base_axes()
        return AXIS_NAMES[self._leaning_edge_index(x[2], y[2])]

    def _sample(self) -> _Sample:
        """Bar positions of the two CoMs, base angular velocity and heading at the current time.

        The swing rotation S takes the vertical to the base z axis (axis k = ẑ × z_b, angle θ); the
        CoMs are rotated by S⁻¹ about the line through the centres of the two wheels of the edge the
        base leans over (the pivot of sphere wheels), and the heading is that of S⁻¹ · x_b.
        """
        p, cid, body = self._p, self._cid, self._body
        bx, by, bz = self._world(self._b_local)
        states = p.getLinkStates(body, self._upper_indices, physicsClientId=cid)
        cx = cy = cz = 0.0
        for m, st in zip(self._upper_masses, states, strict=True):
            q = st[0]
            cx, cy, cz = cx + m * q[0], cy + m * q[1], cz + m * q[2]
        inv_m = 1.0 / self._upper_mass
        cx, cy, cz = cx * inv_m, cy * inv_m, cz * inv_m
        xb, yb, zb = self._base_axes()
        kx, ky = -zb[1], zb[0]  # ẑ × z_b
        sin_t = math.hypot(kx, ky)
        hx, hy = xb[0], xb[1]  # heading axis (the base x axis) before un-rotating
        if sin_t > 1e-12:
            kx, ky = kx / sin_t, ky / sin_t
            cos_t = zb[2]
            w1, w2 = self._edge_wheels[self._leaning_edge_index(xb[2], yb[2])]
            p1, p2 = self._world(self._wheel_centres[w1]), self._world(self._wheel_centres[w2])
            px, py, pz = 0.5 * (p1[0] + p2[0]), 0.5 * (p1[1] + p2[1]), 0.5 * (p1[2] + p2[2])

            def unrotate(vx: float, vy: float, vz: float) -> tuple[float, float]:
                # Rodrigues by −θ about (kx, ky, 0): v cosθ − (k × v) sinθ + k (k·v)(1 − cosθ)
                kv = kx * vx + ky * vy
                crx, cry = ky * vz, -kx * vz  # (k × v)_x, (k × v)_y
                return (
                    vx * cos_t - crx * sin_t + kx * kv * (1.0 - cos_t),
                    vy * cos_t - cry * sin_t + ky * kv * (1.0 - cos_t),
                )

            rbx, rby = unrotate(bx - px, by - py, bz - pz)
            rcx, rcy = unrotate(cx - px, cy - py, cz - pz)
            b_bar, c_bar = np.array([px + rbx, py + rby]), np.array([px + rcx, py + rcy])
            hx, hy = unrotate(*xb)
        else:
            b_bar, c_bar = np.array([bx, by]), np.array([cx, cy])
        yaw = math.atan2(hy, hx)
        if self._samples:
            prev = self._samples[-1].yaw
            yaw = prev + (yaw - prev + math.pi) % (2 * math.pi) - math.pi
        return _Sample(t=self._t, b=b_bar, c=c_bar, omega=np.array(self._ang), yaw=yaw)

    def _update_estimator(self) -> None:
        self._estimate = self.estimator.update(
            self._t, self.imu_sample(), self.joint_positions(), self.wheel_velocities()
        )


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
