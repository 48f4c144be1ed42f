"""The landing MPC (section V-A): the no-tilt problem with its tracking weights at zero, and the
motion of the base and of the upper body kept parallel to the tilt direction.

With θ the world angle of the tilt direction (the outward normal of the tilt axis, rotated by the
base yaw), at every sample ``−sin θ · B̈x_k + cos θ · B̈y_k = 0`` and the same for C̈ (hard
equalities): no acceleration along the tilt axis, so the velocity along it stays what it was when the
landing began (the tilt controller brings it towards zero). The constraint is on the acceleration, not
on the velocity: a velocity along the axis at the start of the landing (the heading drifts while the
robot rolls on two wheels) cannot be removed within one sample at the acceleration limit, and an
equality on the velocity made the landing QP infeasible — hard and soft — in such states (measured on
PyBullet in the Fig. 8 strong rows: the zero-jerk fallback then held the last deceleration for a
second, which tilted the robot again).
"""

from __future__ import annotations

import casadi as ca

from toolbox.model.config import ControllerConfig
from toolbox.model.robot import Robot
from toolbox.mpc.no_tilt import three_wheel_definition
from toolbox.qp.definition import ConstraintGroup, QpDefinition


def landing_definition(robot: Robot, ctrl: ControllerConfig, axis: str) -> QpDefinition:
    """The landing MPC while the robot falls back about the tilt axis ``axis``."""
    normal_angle = robot.axis(axis).normal_angle
    w = ctrl.landing.weights

    def parallel_motion(par, bx, by, cx, cy):
        theta = par["yaw"] + normal_angle
        s, c = ca.sin(theta), ca.cos(theta)
        zero = ca.SX.zeros(ctrl.horizon)
        return [
            ConstraintGroup("base_parallel", -s * bx.acc + c * by.acc, zero, zero),
            ConstraintGroup("upper_body_parallel", -s * cx.acc + c * cy.acc, zero, zero),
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
