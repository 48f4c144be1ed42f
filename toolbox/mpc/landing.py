"""The landing MPC (section V-A): the no-tilt problem with its tracking weights at zero, and the
motion of the base and of the upper body kept parallel to the tilt direction.

With θ the world angle of the tilt direction (the outward normal of the tilt axis, rotated by the
base yaw), at every sample ``−sin θ · Ḃx_k + cos θ · Ḃy_k = 0`` and the same for Ċ (hard equalities).
"""

from __future__ import annotations

import casadi as ca

from ..config import ControllerConfig
from ..robot import Robot
from .no_tilt import three_wheel_definition
from .qp import ConstraintGroup, QpDefinition


def landing_definition(robot: Robot, ctrl: ControllerConfig, axis: str) -> QpDefinition:
    """The landing MPC while the robot falls back about the tilt axis ``axis``."""
    normal_angle = robot.axis(axis).normal_angle
    w = ctrl.landing.weights

    def parallel_motion(par, bx, by, cx, cy):
        theta = par["yaw"] + normal_angle
        s, c = ca.sin(theta), ca.cos(theta)
        zero = ca.SX.zeros(ctrl.horizon)
        return [
            ConstraintGroup("base_parallel", -s * bx.vel + c * by.vel, zero, zero),
            ConstraintGroup("upper_body_parallel", -s * cx.vel + c * cy.vel, zero, zero),
        ]

    return three_wheel_definition(
        robot,
        ctrl,
        f"landing_{axis}",
        0.0,
        0.0,
        w.cop_centring,
        w.upper_body_centring,
        w.jerk,
        parallel_motion,
    )
