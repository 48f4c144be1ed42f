"""Options of the PyBullet plant (:class:`PybulletPlantConfig`), validated on the strict base model."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, StrictBool, StrictInt, StrictStr, model_validator

from toolbox.model.strict import FiniteFloat, StrictOptions

LEG_JOINTS = ("HipRoll", "HipPitch", "KneePitch")
MAX_WHEEL_COORDINATE = 0.5  # m, |x| and |y| of a wheel position (wheel_positions)



class PybulletPlantConfig(StrictOptions):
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
        base_mass_scale, base_com_shift, upper_body_mass_scale, upper_body_com_shift: the robot's two
            bodies (the two-mass split of the link table) heavier or lighter (factor on every link's mass
            and inertia, in (0, 10]) and higher or lower (m, every link's CoM moved vertically in the
            posture; ±0.1 m for the base, ±0.2 m for the upper body):
            :func:`toolbox.model.kinematics.scaled_bodies`. A scenario's ``plant.robot_overrides`` of
            the masses and CoM heights become these.
        wheel_positions: the wheels' ground contact points, toolbox wheel name → (x, y), m, from the
            ground projection of the base CoM in the base frame (as in the robot config), each
            coordinate within ±0.5 m; None: the link table's. The wheel joints of the table are moved
            horizontally, their links with them (:func:`toolbox.model.kinematics.moved_wheels`), so
            the simulated support triangle is this one. A scenario's ``plant.robot_overrides`` of
            ``wheels.positions`` become this.
        slope_angle: angle α of the ground plane to the horizontal, rad, in [0, 20°]: the world frame
            is the slope's (the ground plane z = 0, gravity g (sin α cos β, sin α sin β, −cos α)),
            which is a tilted plane seen from the slope; the IMU measures the true specific force.
        slope_direction: β, direction of steepest descent in the slope frame, rad from +x toward +y.
    """

    timestep: FiniteFloat = Field(default=0.001, gt=0.0, le=0.005)
    gui: StrictBool = False
    solver_iterations: StrictInt = Field(default=50, ge=1)
    wheel_model: Literal["traction", "rollers"] = "traction"
    friction: FiniteFloat = Field(default=0.8, gt=0.0)
    wheel_torque_limit: FiniteFloat = Field(default=10.0, gt=0.0)
    wheel_velocity_limit: FiniteFloat = Field(default=40.0, gt=0.0)
    wheel_velocity_gain: FiniteFloat = Field(default=1000.0, gt=0.0)
    wheel_position_gain: FiniteFloat = Field(default=1.0e4, ge=0.0)
    clamp_base_velocity: StrictBool = True
    clamp_base_acceleration: StrictBool = True
    joint_time_constant: FiniteFloat = 0.01
    joint_effort_scale: FiniteFloat = Field(default=1.0, gt=0.0)
    arm_joints: Literal["rigid", "position"] = "rigid"
    posture: StrictStr = Field(default="StandInit", min_length=1)
    ik_joints: tuple[Literal["HipRoll", "HipPitch", "KneePitch"], ...] = Field(
        default=("HipRoll", "HipPitch"), min_length=1
    )
    ik_damping: FiniteFloat = Field(default=0.01, gt=0.0)
    clamp_upper_body_to_reach: StrictBool = True
    fallen_angle: FiniteFloat = Field(default=1.0, gt=0.0, le=math.pi / 2)
    contact_threshold: FiniteFloat = Field(default=1.0, gt=0.0)
    tilt_angle_tolerance: FiniteFloat = Field(default=1e-3, ge=0.0)
    acceleration_window: FiniteFloat = 0.01
    settle_time: FiniteFloat = Field(default=0.05, ge=0.0)
    estimator_period: FiniteFloat = 0.01
    links_path: StrictStr | None = Field(default=None, min_length=1)
    base_mass_scale: FiniteFloat = Field(default=1.0, gt=0.0, le=10.0)
    base_com_shift: FiniteFloat = Field(default=0.0, ge=-0.1, le=0.1)
    upper_body_mass_scale: FiniteFloat = Field(default=1.0, gt=0.0, le=10.0)
    upper_body_com_shift: FiniteFloat = Field(default=0.0, ge=-0.2, le=0.2)
    wheel_positions: dict[StrictStr, tuple[FiniteFloat, FiniteFloat]] | None = None
    slope_angle: FiniteFloat = Field(default=0.0, ge=0.0, le=math.radians(20.0))
    slope_direction: FiniteFloat = Field(default=0.0, ge=-2 * math.pi, le=2 * math.pi)

    @model_validator(mode="after")
    def _consistent(self) -> PybulletPlantConfig:
        if len(set(self.ik_joints)) != len(self.ik_joints):
            raise ValueError(
                f"ik_joints must be distinct names among {list(LEG_JOINTS)}, got {self.ik_joints!r}"
            )
        for wheel, xy in (self.wheel_positions or {}).items():
            if not all(abs(v) <= MAX_WHEEL_COORDINATE for v in xy):
                raise ValueError(
                    f"wheel_positions.{wheel} = {list(xy)} m: each coordinate must be within "
                    f"±{MAX_WHEEL_COORDINATE} m of the base CoM"
                )
        for name in ("joint_time_constant", "acceleration_window", "estimator_period"):
            if getattr(self, name) < self.timestep:
                raise ValueError(
                    f"{name} must be >= timestep = {self.timestep:g} s, got {getattr(self, name)!r}"
                )
        return self
