"""The upper body as a second pendulum on the base when a leg joint's torque saturates.

On the robot (and on the PyBullet plant) the upper-body offset ``c̄ − b̄`` is held by position-controlled
joints — HipPitch and KneePitch (the offset forward/backward), HipRoll (sideways) — whose torque is capped
by the link table's effort limits (HipPitch 19.8 N·m, KneePitch 27.7 N·m, HipRoll 10.2 N·m for Pepper). A
push on the torso below the hips (or strong enough above them) needs more: the joint then yields and
the upper body swings on the base as a pendulum with the joint torque at its limit.

The model (the reduced plant's ``upper_body_joints: effort_limited``):

* the upper body is the two-mass model's point mass m_c at c plus its rotational inertia about its CoM
  (the link table's, in the posture) along the joint axis; joint j is a horizontal axis of the base
  frame (pitch joints: the base's y axis, the roll joint: its x axis) through the point of the base's
  vertical line at bar height z_j (the joint's height in the standing posture), tilting with the base;
* the yield is the upper body's displacement δ (bar position, world, added to the commanded offset),
  a rotation φ = δ_a / L_j about joint j (δ_a the component along the joint's direction a: forward for
  the pitch joints, left for the roll joint; ``L_j = h − z_j``): the CoM's vertical motion of the
  rotation is second order and neglected, as the two-mass model neglects it for the offset;
* the torque joint j must give for a motion is Newton–Euler of the upper body about the joint point J:
  ``τ_j = k · [(c − J) × m_c (c̈ + g) − Σ_i (p_i − J) × F_i − (c − J) × f_c] + I_a (ψ̈ t·k + φ̈)``,
  k the joint axis (``ẑ × a``, rotated with the tilt), F_i the pushes (all applied to the upper body,
  as the PyBullet plant applies them to the torso, on the base's line at their bar heights), f_c any
  other force on the upper body's CoM (the slope's part of gravity);
* while every joint's torque for the motion its position loop demands stays within its limit, the
  joints impose it (no yield beyond the loop's return of δ to 0); beyond it the joint of the largest
  ratio |τ_j| / τ_max,j along each direction is free with its torque at ± τ_max,j and the
  upper body's acceleration along that direction follows from ``τ_j = ± τ_max,j``.

Frames and units: world frame, z up, SI (m, s, rad, N, N·m, kg·m²).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from toolbox.exceptions import ConfigError
from toolbox.model.kinematics import (
    DEFAULT_LINKS_PATH,
    LinkTable,
    base_geometry,
    forward_kinematics,
    load_link_table,
    point_in_frame,
)
from toolbox.model.rigid_tilt import group_inertia

YIELD_JOINTS: dict[str, Literal["forward", "left"]] = {
    "HipPitch": "forward",
    "KneePitch": "forward",
    "HipRoll": "left",
}
"""The leg joints that hold the upper-body offset and the direction of the offset each one moves."""


@dataclass(frozen=True)
class YieldJoint:
    """One joint that may yield.

    Attributes:
        name: the link table's joint name.
        direction: 'forward' (a pitch joint: the offset along the base's x axis) or 'left' (roll: y).
        pivot_height: height z_j of the joint axis above the ground in the standing posture, m.
        effort: torque limit τ_max, N·m (> 0).
    """

    name: str
    direction: Literal["forward", "left"]
    pivot_height: float
    effort: float


@dataclass(frozen=True)
class JointYieldParameters:
    """What the yield model takes from the link table.

    Attributes:
        joints: the joints that may yield.
        inertia_forward: the upper body's rotational inertia about its CoM about the pitch axis (base y),
            kg·m² (the inertia of a forward yield's rotation).
        inertia_left: the same about the roll axis (base x), kg·m².
    """

    joints: tuple[YieldJoint, ...]
    inertia_forward: float
    inertia_left: float

    def inertia(self, direction: str) -> float:
        """The upper body's inertia of a yield along ``direction`` ('forward' or 'left'), kg·m²."""
        return self.inertia_forward if direction == "forward" else self.inertia_left


def joint_yield_parameters(
    joints: tuple[str, ...] | list[str],
    *,
    effort_scale: float = 1.0,
    table: LinkTable | None = None,
    posture: Mapping[str, float] | str | None = "StandInit",
) -> JointYieldParameters:
    """The yield parameters of ``joints`` from the link table in ``posture``.

    Args:
        joints: names among :data:`YIELD_JOINTS`.
        effort_scale: factor on the table's effort limits (> 0; the PyBullet plant's
            ``joint_effort_scale``).
        table: the link table (default: ``configs/robots/pepper_links.yaml``).
        posture: joint positions or a posture name of the table.

    Raises:
        ConfigError: an unknown joint, a joint of the table without an effort limit, a bad scale.
    """
    if not (np.isfinite(effort_scale) and effort_scale > 0.0):
        raise ConfigError(f"effort_scale must be a finite number > 0, got {effort_scale!r}")
    table = load_link_table(DEFAULT_LINKS_PATH) if table is None else table
    geo = base_geometry(table, posture)
    frames = forward_kinematics(table, geo.posture)
    out = []
    for name in joints:
        if name not in YIELD_JOINTS or name not in table.joints:
            raise ConfigError(f"yield joint {name!r} must be one of {sorted(YIELD_JOINTS)}")
        joint = table.joints[name]
        if joint.limit is None or not joint.limit.effort > 0.0:
            raise ConfigError(f"joint {name!r} of the link table has no effort limit")
        z = float(point_in_frame(frames, joint.parent, joint.origin_xyz)[2]) + geo.ground_height
        out.append(YieldJoint(name, YIELD_JOINTS[name], z, float(joint.limit.effort) * effort_scale))
    base_names = set(table.base_links())
    _, _, inertia = group_inertia(table, frames, [k for k in table.links if k not in base_names])
    return JointYieldParameters(tuple(out), float(inertia[1, 1]), float(inertia[0, 0]))


def joint_torque_needed(
    m_c: float,
    g: float,
    joint_point,
    joint_axis,
    pivot_bar_height: float,
    c,
    c_dd,
    line_direction,
    push_force,
    push_height_moment,
    upper_body_force,
    angular_acceleration_along_axis,
    inertia: float,
):
    """Torque (N·m) joint j must apply to the upper body about its axis k for the given motion.

    Newton–Euler of the upper body about the joint point J (module docstring):
    ``k · [(c − J) × m_c (c̈ + g ẑ) − ∂ × (G − z_j F) − (c − J) × f_c] + I α``, where the pushes act on the
    body line ``foot + z̄ ∂`` (so ``Σ (p_i − J) × F_i = ∂ × (G − z_j F)`` with ``G = Σ z̄_i F_i``, J at bar
    height z_j on that line), f_c is any other force at the upper body's CoM and α the upper body's
    angular acceleration along k.

    Args:
        m_c, g: upper-body mass (kg) and gravity (m/s², along −z).
        joint_point: J, world 3-vector (m).
        joint_axis: unit 3-vector k (world).
        pivot_bar_height: z_j, the joint's bar height on the body line (m).
        c, c_dd: upper-body CoM position (m) and acceleration (m/s²), world 3-vectors.
        line_direction: unit direction ∂ of the body's line (world).
        push_force, push_height_moment: F = Σ F_i (N) and G = Σ z̄_i F_i (N·m) of the pushes.
        upper_body_force: f_c, world 3-vector (N).
        angular_acceleration_along_axis: α, rad/s².
        inertia: the upper body's inertia about its CoM along k, kg·m².
    """
    gv = ca.vertcat(0, 0, g)
    r = c - joint_point
    moment = (
        ca.cross(r, m_c * (c_dd + gv))
        - ca.cross(line_direction, push_height_moment - pivot_bar_height * push_force)
        - ca.cross(r, upper_body_force)
    )
    return ca.dot(joint_axis, moment) + inertia * angular_acceleration_along_axis
