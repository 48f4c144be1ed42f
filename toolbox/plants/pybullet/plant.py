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
(:class:`_ChainOffset`), friction is pyramidal and the ground a static rigid body (both: the same
result, bit for bit), and the upper body's ground collisions are computed only once it comes near the
ground (:data:`UPPER_COLLISION_HEIGHT`). ``stepSimulation`` itself (50 solver iterations) is then
about a third of a closed-loop run, the controller a fifth, the estimator a tenth.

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

from toolbox.control.tilt_axis import tilt_axis_direction
from toolbox.estimation.estimator import AxisSelector
from toolbox.exceptions import ConfigError
from toolbox.model.config import AXIS_NAMES
from toolbox.model.kinematics import (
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
from toolbox.model.robot import Robot
from toolbox.plants.base import Command, PlantState, Push
from toolbox.plants.pybullet.urdf import build_urdf
from toolbox.plants.reduced import ContactEvent

LEG_JOINTS = ("HipRoll", "HipPitch", "KneePitch")

UPPER_COLLISION_HEIGHT = 0.15
"""m: the upper body's collisions with the ground are computed only once one of its links' bounding
boxes comes below this height (or the robot has fallen), until the next reset. Standing, its lowest box
is 0.33 m up; checked every :data:`UPPER_COLLISION_CHECK_EVERY` physics steps (10 ms: 15 m/s would be
needed to cross the margin unseen). The narrow phase of the three upper links against the plane is 10 %
of a physics step, and they cannot touch the ground before, so the simulation is unchanged."""

UPPER_COLLISION_CHECK_EVERY = 10
"""Physics steps between two checks of :data:`UPPER_COLLISION_HEIGHT`."""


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

    ``update`` is called every ``estimator_period`` during :meth:`PybulletPlant.step` (and at reset).
    Optional methods, called when the estimator has them:

    * ``attach(plant)``: once, by the plant's constructor before its first reset (the estimator takes
      the plant's geometry, kinematics and ``estimator_period``);
    * ``reset()``: by :meth:`PybulletPlant.reset`, first;
    * ``initialize(state)``: by :meth:`PybulletPlant.reset` after ``reset()``, with the true state at
      t = 0 (the known starting pose an odometry integrates from).

    :class:`toolbox.estimation.estimator.PepperStateEstimator` is the estimator from the robot's sensors.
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
    b: tuple[float, float]  # bar position of the base CoM
    c: tuple[float, float]  # bar position of the upper-body CoM
    omega: tuple[float, float, float]  # base angular velocity, world
    yaw: float


@dataclass(slots=True)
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


def _trig_basis(q) -> list[float]:
    """⊗_k (1, cos q_k, sin q_k): the products of one of 1, cos, sin of every joint (3ⁿ terms, the first
    joint's factor varying slowest)."""
    phi = [1.0]
    for v in q:
        c, s = math.cos(v), math.sin(v)
        phi = [f * g for f in phi for g in (1.0, c, s)]
    return phi


def _trig_basis_derivative(q, k: int) -> list[float]:
    """∂/∂q_k of :func:`_trig_basis`."""
    phi = [1.0]
    for j, v in enumerate(q):
        c, s = math.cos(v), math.sin(v)
        factors = (0.0, -s, c) if j == k else (1.0, c, s)
        phi = [f * g for f in phi for g in factors]
    return phi


class _ChainOffset:
    """The horizontal CoM of a :class:`~toolbox.model.kinematics.LumpedChain` as an exact trigonometric
    polynomial of its joints, for the IK and the direct kinematics at the control rate.

    Every lumped group's frame is a product of constant transforms and of one rotation ``R(a, ±q_k)``
    per revolute joint on its path, each linear in (1, cos q_k, sin q_k) (Rodrigues), so the CoM is
    ``Cᵀ φ(q)`` with φ = :func:`_trig_basis`. ``C`` is interpolated from the chain's own
    :meth:`~toolbox.model.kinematics.LumpedChain.com` at the 3ⁿ grid angles {0, 2π/3, 4π/3}ⁿ (an invertible
    system) and checked at random postures; the kinematics stay those of the chain (none are written
    here). If the check fails (e.g. a prismatic joint), ``exact`` is False and the chain is evaluated.

    Cost for the two default IK joints: ~1 µs per CoM, ~5 µs with the Jacobian (the chain: ~150 µs per CoM,
    ~600 µs per central-difference Jacobian).
    """

    def __init__(self, chain: LumpedChain, origin_xy: np.ndarray, tolerance: float = 1e-10):
        self.chain = chain
        self.origin = (float(origin_xy[0]), float(origin_xy[1]))
        n = len(chain.free_joints)
        grid = np.array(np.meshgrid(*[[0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0]] * n, indexing="ij"))
        grid = grid.reshape(n, -1).T
        basis = np.array([_trig_basis(q) for q in grid])
        values = np.array([chain.com(q)[:2] for q in grid])
        coefficients = np.linalg.solve(basis, values)  # (3ⁿ, 2)
        self._cx = coefficients[:, 0].tolist()
        self._cy = coefficients[:, 1].tolist()
        self._cx[0] -= self.origin[0]
        self._cy[0] -= self.origin[1]
        rng = np.random.default_rng(0)
        checks = rng.uniform(-math.pi, math.pi, size=(8, n))
        self.exact = all(
            max(abs(a - b) for a, b in zip(self._fit(q), chain.com(q)[:2] - origin_xy, strict=True))
            < tolerance
            for q in checks
        )

    def _fit(self, q) -> tuple[float, float]:
        phi = _trig_basis(q)
        return (
            sum(c * f for c, f in zip(self._cx, phi, strict=True)),
            sum(c * f for c, f in zip(self._cy, phi, strict=True)),
        )

    def offset(self, q) -> tuple[float, float]:
        """(x, y) of the CoM minus ``origin_xy`` in the chain's root frame, m."""
        if self.exact:
            if len(q) != 2:
                return self._fit(q)
            c1, s1, c2, s2 = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
            x, y = self._cx, self._cy
            return (
                x[0]
                + x[1] * c2
                + x[2] * s2
                + c1 * (x[3] + x[4] * c2 + x[5] * s2)
                + s1 * (x[6] + x[7] * c2 + x[8] * s2),
                y[0]
                + y[1] * c2
                + y[2] * s2
                + c1 * (y[3] + y[4] * c2 + y[5] * s2)
                + s1 * (y[6] + y[7] * c2 + y[8] * s2),
            )
        com = self.chain.com(q)
        return float(com[0]) - self.origin[0], float(com[1]) - self.origin[1]

    def jacobian(self, q) -> list[tuple[float, float]]:
        """∂(x, y)/∂q_k for each joint k (columns of the 2 × n Jacobian), m/rad."""
        return self.offset_and_jacobian(q)[1]

    def offset_and_jacobian(self, q) -> tuple[tuple[float, float], list[tuple[float, float]]]:
        """:meth:`offset` and :meth:`jacobian` at once (one evaluation of the trigonometric terms)."""
        if not self.exact:
            J = self.chain.jacobian(q)
            return self.offset(q), [(float(J[0, k]), float(J[1, k])) for k in range(J.shape[1])]
        n = len(q)
        if n == 2:  # the default IK joints: φ = (1, c₁, s₁) ⊗ (1, c₂, s₂), explicitly
            c1, s1, c2, s2 = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
            out = []
            for k in (self._cx, self._cy):
                a0, a1, a2 = (k[i] + k[i + 1] * c2 + k[i + 2] * s2 for i in (0, 3, 6))
                b0, b1, b2 = (k[i + 2] * c2 - k[i + 1] * s2 for i in (0, 3, 6))
                out.append((a0 + c1 * a1 + s1 * a2, c1 * a2 - s1 * a1, b0 + c1 * b1 + s1 * b2))
            (x, x1, x2), (y, y1, y2) = out
            return (x, y), [(x1, y1), (x2, y2)]
        trig = [(math.cos(v), math.sin(v)) for v in q]
        # φ and its n partial derivatives, built factor by factor (kron of (1, c, s) or (0, −s, c))
        bases = [[1.0] for _ in range(n + 1)]
        for j, (c, s) in enumerate(trig):
            value, slope = (1.0, c, s), (0.0, -s, c)
            for k in range(n + 1):
                factors = slope if k == j + 1 else value
                bases[k] = [f * g for f in bases[k] for g in factors]
        cx, cy = self._cx, self._cy
        sums = [
            (sum(a * f for a, f in zip(cx, b, strict=True)), sum(a * f for a, f in zip(cy, b, strict=True)))
            for b in bases
        ]
        return sums[0], sums[1:]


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
        self.table: LinkTable = load_link_table(cfg.links_path or DEFAULT_LINKS_PATH)
        posture = self.table.posture(cfg.posture)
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
        p.setGravity(0.0, 0.0, -self._g, physicsClientId=self._cid)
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
        self._ik_offset = _ChainOffset(self._ik_chain, self._ik_b)
        self._ik_lower_t = tuple(float(v) for v in self._ik_lower)
        self._ik_upper_t = tuple(float(v) for v in self._ik_upper)

    # ------------------------------------------------------------------------------------------
    # Inverse kinematics of the upper body
    # ------------------------------------------------------------------------------------------

    def upper_body_offset(self, q: np.ndarray) -> np.ndarray:
        """c̄ − b̄ in the base frame (x, y), m, for the IK joints at ``q`` (others in the posture): the
        direct kinematics of the upper body (the IK's chain), also for an estimator's encoders."""
        return np.array(self._ik_offset.offset(q))

    def solve_ik(
        self, offset_base: np.ndarray, q0: np.ndarray | None = None, iterations: int = 8
    ) -> np.ndarray:
        """IK joint positions (in ``config.ik_joints`` order) placing the upper-body CoM at
        ``offset_base`` (x, y, base frame, m) from the base CoM: damped least squares from ``q0``,
        clamped to the joint limits."""
        q = [float(v) for v in (self._q_ik if q0 is None else q0)]
        lam2 = self.config.ik_damping**2
        tx, ty = float(offset_base[0]), float(offset_base[1])
        chain, lower, upper = self._ik_offset, self._ik_lower_t, self._ik_upper_t
        for _ in range(iterations):
            (ox, oy), cols = chain.offset_and_jacobian(q)
            ex, ey = tx - ox, ty - oy
            if max(abs(ex), abs(ey)) < 1e-7:
                break
            # dq = Jᵀ (J Jᵀ + λ² I)⁻¹ e, J the 2 × n Jacobian of the offset (columns ``cols``)
            a11 = sum(jx * jx for jx, _ in cols) + lam2
            a12 = sum(jx * jy for jx, jy in cols)
            a22 = sum(jy * jy for _, jy in cols) + lam2
            det = a11 * a22 - a12 * a12
            zx, zy = (a22 * ex - a12 * ey) / det, (a11 * ey - a12 * ex) / det
            q = [
                min(max(v + jx * zx + jy * zy, lo), hi)
                for v, (jx, jy), lo, hi in zip(q, cols, lower, upper, strict=True)
            ]
        return np.array(q)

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

    def truth(self) -> PlantState:
        """The true state at the current time (a fresh object).

        Computed once per state (cached until the next physics step or sample), copied per call."""
        state = self._truth_cache
        if state is None:
            state = self._truth_cache = self._compute_truth()
        return PlantState(
            t=state.t,
            b=state.b.copy(),
            c=state.c.copy(),
            yaw=state.yaw,
            yaw_rate=state.yaw_rate,
            tilt_axis=state.tilt_axis,
            psi=state.psi,
            psi_dot=state.psi_dot,
            psi_ddot=state.psi_ddot,
            wheels_in_contact=state.wheels_in_contact,
            cop=state.cop.copy(),
            push_force=state.push_force.copy(),
            fallen=state.fallen,
        )

    def _compute_truth(self) -> PlantState:
        s = self._samples
        last = s[-1]
        dt = self._dt
        # velocity pairs: consecutive samples one physics step apart
        pairs = [(s[i], s[i + 1]) for i in range(len(s) - 1) if abs(s[i + 1].t - s[i].t - dt) < 1e-9]
        abx = aby = acx = acy = 0.0
        omega_dot = (0.0, 0.0, 0.0)
        if pairs and pairs[-1][1] is last:
            a, b_ = pairs[-1]
            vbx, vby = (b_.b[0] - a.b[0]) / dt, (b_.b[1] - a.b[1]) / dt
            vcx, vcy = (b_.c[0] - a.c[0]) / dt, (b_.c[1] - a.c[1]) / dt
            yaw_rate = (b_.yaw - a.yaw) / dt
            older = [pr for pr in pairs[:-1] if pr[1].t < last.t - 0.5 * dt]
            if older:  # the pair closest to one window back
                target = last.t - self._window * dt
                a0, b0 = min(older, key=lambda pr: abs(pr[1].t - target))
                span = last.t - b0.t
                abx = (vbx - (b0.b[0] - a0.b[0]) / dt) / span
                aby = (vby - (b0.b[1] - a0.b[1]) / dt) / span
                acx = (vcx - (b0.c[0] - a0.c[0]) / dt) / span
                acy = (vcy - (b0.c[1] - a0.c[1]) / dt) / span
                omega_dot = tuple((x - x0) / span for x, x0 in zip(last.omega, b0.omega, strict=True))
        else:  # just reset: the initial velocity
            (vbx, vby) = (vcx, vcy) = self._reset_velocity.tolist()
            yaw_rate = 0.0
        down = self._wheels_down()
        axis, psi, psi_dot, psi_ddot = None, 0.0, 0.0, 0.0
        if len(down) < 3 or self._fallen:
            axes = self._base_axes()  # the base frame's axes in the world
            up = tuple(ax[2] for ax in axes)  # world up in the base frame
            w0, w1, w2 = last.omega
            omega_base = tuple(ax[0] * w0 + ax[1] * w1 + ax[2] * w2 for ax in axes)
            tol = self.config.tilt_angle_tolerance
            axis, psi = self._selector.select(up, omega_base, tol)
            if psi <= tol:  # just lifting off: the edge still on the ground, else the fastest-tilting one
                axis, psi = self._edge_of(down) or axis, 0.0
                if axis is not None:
                    psi = max(0.0, self._selector.angle_about(axis, up))
            if axis is not None:
                nx, ny = self._selector.normals[axis]  # the edge direction u = ẑ × n = (−n_y, n_x, 0)
                d0, d1, d2 = omega_dot
                (x0, x1, x2), (y0, y1, y2) = axes[0], axes[1]
                psi_dot = -ny * omega_base[0] + nx * omega_base[1]
                psi_ddot = -ny * (x0 * d0 + x1 * d1 + x2 * d2) + nx * (y0 * d0 + y1 * d1 + y2 * d2)
        total = cx = cy = 0.0
        for w in self._wheels:
            if w.name in down:
                f = w.normal_force
                total += f
                cx += f * w.contact_point[0]
                cy += f * w.contact_point[1]
        cop = (cx / total, cy / total) if down and total > 0.0 else last.b
        return PlantState(
            t=self._t,
            b=np.array([[last.b[0], vbx, abx], [last.b[1], vby, aby]]),
            c=np.array([[last.c[0], vcx, acx], [last.c[1], vcy, acy]]),
            yaw=last.yaw,
            yaw_rate=float(yaw_rate),
            tilt_axis=axis,
            psi=float(psi),
            psi_dot=float(psi_dot),
            psi_ddot=float(psi_ddot),
            wheels_in_contact=tuple(down),
            cop=np.array(cop, dtype=float),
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
        at the URDF's position (0.0147, −0.0017, −0.263) m from the ``Tibia`` frame).

        ``a = a_O + α × r + ω × (ω × r)`` at the lever arm ``r`` from the base's inertial origin O (its
        acceleration a_O and α by finite differences over the last physics step), minus gravity, turned
        into the base frame."""
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self._R
        wx, wy, wz = self._ang
        (ax, ay, az), (bx, by, bz) = self._step_accelerations()
        x, y, z = self._imu_local_t
        rx, ry, rz = r00 * x + r01 * y + r02 * z, r10 * x + r11 * y + r12 * z, r20 * x + r21 * y + r22 * z
        # ω × r, then a_O + α × r + ω × (ω × r) − g
        ux, uy, uz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
        fx = ax + by * rz - bz * ry + wy * uz - wz * uy
        fy = ay + bz * rx - bx * rz + wz * ux - wx * uz
        fz = az + bx * ry - by * rx + wx * uy - wy * ux + self._g
        return ImuSample(
            t=self._t,
            angular_velocity=self._to_base_frame(wx, wy, wz),
            specific_force=self._to_base_frame(fx, fy, fz),
        )

    def _step_accelerations(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Linear and angular accelerations of the base inertial frame over the last physics step
        (finite differences, world; zeros right after a reset)."""
        if self._vel_before is None:
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        (l0, l1, l2), (a0, a1, a2) = self._vel_before
        (m0, m1, m2), (b0, b1, b2) = self._lin, self._ang
        dt = self._dt
        return (
            ((m0 - l0) / dt, (m1 - l1) / dt, (m2 - l2) / dt),
            ((b0 - a0) / dt, (b1 - a1) / dt, (b2 - a2) / dt),
        )

    def _to_base_frame(self, x: float, y: float, z: float) -> np.ndarray:
        """A world vector in the base (``Tibia``) frame, from the cached pose."""
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self._R
        # inertial frame first (Rᵀ v), then the base axes (columns of _base_rot_local)
        ix, iy, iz = r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z, r02 * x + r12 * y + r22 * z
        return np.array([ex * ix + ey * iy + ez * iz for ex, ey, ez in self._base_axes_local])

    def joint_positions(self) -> dict[str, float]:
        """Positions of the simulated joints (rad): the legs, and the arms/head (posture if rigid)."""
        states = self._p.getJointStates(self._body, self._motor_idx, physicsClientId=self._cid)
        out = dict(self._posture_joints)
        for n, st in zip(self._motor_names, states, strict=True):
            out[n] = float(st[0])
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

    def _apply_ik_targets(self, targets: list[float], velocities: list[float]) -> None:
        """Send the IK joints' motors their targets (the other motors keep their last command; the
        caller keeps ``_motor_target`` and ``_motor_velocity`` up to date)."""
        idx, force, gain, vgain = self._ik_motor
        self._p.setJointMotorControlArray(
            self._body,
            idx,
            self._p.POSITION_CONTROL,
            targetPositions=targets,
            targetVelocities=velocities,
            forces=force,
            positionGains=gain,
            velocityGains=vgain,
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
        """Normal forces of the wheels and of the other parts, from the last step's contact points (one
        ``getContactPoints`` query for the body; a base contact belongs to the wheel whose sphere it
        lies on). Unrolled for the three wheels: this runs at every physics step."""
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self._R
        px, py, pz = self._pos
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._wheel_centres
        x0, y0, z0 = (
            px + r00 * a0 + r01 * a1 + r02 * a2,
            py + r10 * a0 + r11 * a1 + r12 * a2,
            pz + r20 * a0 + r21 * a1 + r22 * a2,
        )
        x1, y1, z1 = (
            px + r00 * b0 + r01 * b1 + r02 * b2,
            py + r10 * b0 + r11 * b1 + r12 * b2,
            pz + r20 * b0 + r21 * b1 + r22 * b2,
        )
        x2, y2, z2 = (
            px + r00 * c0 + r01 * c1 + r02 * c2,
            py + r10 * c0 + r11 * c1 + r12 * c2,
            pz + r20 * c0 + r21 * c1 + r22 * c2,
        )
        f0 = f1 = f2 = body_force = 0.0
        q0 = q1 = q2 = None
        touching = False
        reach2 = self._reach2  # contacts on a wheel sphere's surface
        for c in self._p.getContactPoints(self._body, self._plane, physicsClientId=self._cid):
            normal = c[9]
            if c[3] == -1:  # the base: a wheel if the contact is on one of the wheel spheres
                ax, ay, az = c[5]
                dx, dy, dz = ax - x0, ay - y0, az - z0
                if dx * dx + dy * dy + dz * dz <= reach2:
                    f0 += normal
                    q0 = c[6]
                    continue
                dx, dy, dz = ax - x1, ay - y1, az - z1
                if dx * dx + dy * dy + dz * dz <= reach2:
                    f1 += normal
                    q1 = c[6]
                    continue
                dx, dy, dz = ax - x2, ay - y2, az - z2
                if dx * dx + dy * dy + dz * dz <= reach2:
                    f2 += normal
                    q2 = c[6]
                    continue
            if normal > 0.0 or c[8] < -1e-3:  # any other part of the robot on the ground
                body_force += normal
                touching = True
        r, th = self._radius, self._th
        w0, w1, w2 = self._wheels
        w0.normal_force, w1.normal_force, w2.normal_force = f0, f1, f2
        w0.contact_point = (x0, y0, z0 - r) if q0 is None else q0
        w1.contact_point = (x1, y1, z1 - r) if q1 is None else q1
        w2.contact_point = (x2, y2, z2 - r) if q2 is None else q2
        self._loaded = (f0 > th) | (f1 > th) << 1 | (f2 > th) << 2  # bit k: wheel k above the threshold
        self._body_force = body_force
        self._touching = touching

    def _substep(self) -> None:
        """One physics step: wheel traction, pushes, ``stepSimulation``, then contacts and events.

        Per step: one base pose, one base velocity and one contact query, the wheels' traction as one
        force and one torque on the base, one force per active push; plain floats (no numpy)."""
        p, cid, body, dt = self._p, self._cid, self._body, self._dt
        pos, R, lin, ang = self._pos, self._R, self._lin, self._ang
        # set-point slew limit
        v_cmd, v_sp = self._v_cmd, self._v_sp
        if self._slew:
            dv = self._a_max * dt
            ex, ey = v_cmd[0] - v_sp[0], v_cmd[1] - v_sp[1]
            vx_sp = v_sp[0] + (-dv if ex < -dv else (dv if ex > dv else ex))
            vy_sp = v_sp[1] + (-dv if ey < -dv else (dv if ey > dv else ey))
            self._v_sp = (vx_sp, vy_sp)
        else:
            vx_sp, vy_sp = self._v_sp = v_cmd
        r00, r01, r02, r10, r11, r12 = R[:6]
        p0, p1, p2 = pos
        bx, by, bz = self._b_local
        bx, by = p0 + r00 * bx + r01 * by + r02 * bz, p1 + r10 * bx + r11 * by + r12 * bz
        wz = self._yaw_rate_cmd
        cap_motor, s_max = self._cap_motor, self._s_max
        kp, ki, mu, th = self._kp, self._ki, self._mu, self._th
        lin0, lin1 = lin[0], lin[1]
        ang0, ang1, ang2 = ang
        fallen = self._fallen
        apply_force, world_frame = p.applyExternalForce, self._world_frame
        # the wheels' traction forces on the base, summed into one force and one torque about the base's
        # inertial origin (what PyBullet does with a force at a point: F, (point − origin) × F)
        fx = fy = tx = ty = tz = 0.0
        for w in self._wheels:
            l0, l1, l2 = w.rolling
            rx, ry = r00 * l0 + r01 * l1 + r02 * l2, r10 * l0 + r11 * l1 + r12 * l2
            norm = math.hypot(rx, ry)
            rx, ry = rx / norm, ry / norm
            point = w.contact_point
            cx, cy, cz = point
            relx, rely, relz = cx - p0, cy - p1, cz - p2
            # velocity of the base's material point at the contact: v + ω × rel
            speed = rx * (lin0 + ang1 * relz - ang2 * rely) + ry * (lin1 + ang2 * relx - ang0 * relz)
            w.speed = speed
            sp = rx * (vx_sp - wz * (cy - by)) + ry * (vy_sp + wz * (cx - bx))
            sp = w.setpoint = -s_max if sp < -s_max else (s_max if sp > s_max else sp)
            if fallen or w.normal_force <= th:
                w.traction = 0.0
                continue
            err = sp - speed
            w.integral += err * dt
            cap = mu * w.normal_force
            if cap > cap_motor:
                cap = cap_motor
            force = kp * err + ki * w.integral
            if force > cap or force < -cap:
                force = cap if force > 0 else -cap
                if ki > 0.0:  # back-calculation anti-windup
                    w.integral = (force - kp * err) / ki
            w.traction = force
            gx, gy = force * rx, force * ry
            fx, fy = fx + gx, fy + gy
            tx, ty, tz = tx - relz * gy, ty + relz * gx, tz + relx * gy - rely * gx  # rel × (gx, gy, 0)
        if fx != 0.0 or fy != 0.0 or tz != 0.0 or tx != 0.0 or ty != 0.0:
            apply_force(body, -1, (fx, fy, 0.0), pos, world_frame, physicsClientId=cid)
            p.applyExternalTorque(body, -1, (tx, ty, tz), world_frame, physicsClientId=cid)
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

    def _measure_wheel_speeds(self) -> None:
        """Each wheel's rolling-direction speed of its contact point and its set-point, for the cached
        state, as the traction loop of :meth:`_substep` measures them (for the sensors at reset)."""
        R, (p0, p1, p2), (lin0, lin1, _), (ang0, ang1, ang2) = self._R, self._pos, self._lin, self._ang
        for w in self._wheels:
            l0, l1, l2 = w.rolling
            rx, ry = R[0] * l0 + R[1] * l1 + R[2] * l2, R[3] * l0 + R[4] * l1 + R[5] * l2
            norm = math.hypot(rx, ry)
            rx, ry = rx / norm, ry / norm
            relx, rely, relz = (c - o for c, o in zip(w.contact_point, (p0, p1, p2), strict=True))
            w.speed = rx * (lin0 + ang1 * relz - ang2 * rely) + ry * (lin1 + ang2 * relx - ang0 * relz)
            sp = rx * self._v_sp[0] + ry * self._v_sp[1]
            w.setpoint = min(max(sp, -self._s_max), self._s_max)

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
        self._contact_mask = self._loaded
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

    def _add_sample(self) -> None:
        self._samples.append(self._sample())
        self._truth_cache = None

    def _sample(self) -> _Sample:
        """Bar positions of the two CoMs, base angular velocity and heading at the current time.

        The swing rotation S takes the vertical to the base z axis (axis k = ẑ × z_b, angle θ); the
        CoMs are rotated by S⁻¹ about the line through the centres of the two wheels of the edge the
        base leans over (the pivot of sphere wheels), and the heading is that of S⁻¹ · x_b.
        """
        R, (p0, p1, p2) = self._R, self._pos
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
        x, y, z = self._b_local
        bx, by, bz = (
            p0 + r00 * x + r01 * y + r02 * z,
            p1 + r10 * x + r11 * y + r12 * z,
            p2 + r20 * x + r21 * y + r22 * z,
        )
        states = self._p.getLinkStates(self._body, self._upper_indices, physicsClientId=self._cid)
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
            (ax, ay, az), (ex, ey, ez) = self._wheel_centres[w1], self._wheel_centres[w2]
            x, y, z = 0.5 * (ax + ex), 0.5 * (ay + ey), 0.5 * (az + ez)  # the pivot: the centres' middle
            px, py, pz = (
                p0 + r00 * x + r01 * y + r02 * z,
                p1 + r10 * x + r11 * y + r12 * z,
                p2 + r20 * x + r21 * y + r22 * z,
            )
            # Rodrigues by −θ about (kx, ky, 0): v cosθ − (k × v) sinθ + k (k·v)(1 − cosθ), (x, y) only
            vc = 1.0 - cos_t
            out = []
            for vx, vy, vz in ((bx - px, by - py, bz - pz), (cx - px, cy - py, cz - pz), xb):
                kv = (kx * vx + ky * vy) * vc
                out.append((vx * cos_t - ky * vz * sin_t + kx * kv, vy * cos_t + kx * vz * sin_t + ky * kv))
            (rbx, rby), (rcx, rcy), (hx, hy) = out
            b_bar, c_bar = (px + rbx, py + rby), (px + rcx, py + rcy)
        else:
            b_bar, c_bar = (bx, by), (cx, cy)
        yaw = math.atan2(hy, hx)
        if self._samples:
            prev = self._samples[-1].yaw
            yaw = prev + (yaw - prev + math.pi) % (2 * math.pi) - math.pi
        return _Sample(t=self._t, b=b_bar, c=c_bar, omega=self._ang, yaw=yaw)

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
