"""The no-tilt MPC of reference [1]: three wheels on the ground, x and y together.

Decision variables ``X = [C⃛x; C⃛y; B⃛x; B⃛y]`` (4N jerks, world frame, m/s³).

Objective (all ½‖·‖²): base velocity tracking (w_v), base position tracking (w_p), CoP centring
relative to the base (w_cop), upper body over the base (w_com), jerk regularisation (w_j).

Constraints, for every sample k = 1..N, with the base yaw θ_k = yaw + yaw_rate·t_k known:

* CoP (2) inside the support triangle shrunk by the margin, in the base frame rotated by θ_k (soft);
* upper-body reach: ``R(θ_k)ᵀ (C_k − B_k)`` inside the box ±k_max (soft);
* base limits per world axis: ``|Ḃ_k| ≤ v_max``, ``|B̈_k| ≤ a_max``; ``|B⃛_k| ≤ j_max`` as bounds.

:func:`three_wheel_definition` is shared with the landing MPC, which adds its own constraints.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from toolbox.model.config import ControllerConfig
from toolbox.model.equations import cop_linear
from toolbox.model.prediction import prediction_matrices
from toolbox.model.robot import Robot
from toolbox.mpc.horizon import AxisMotion, rotate_from_frame, rotate_to_frame, sample_times
from toolbox.mpc.state import parameter_symbols
from toolbox.qp.definition import ConstraintGroup, QpDefinition


def three_wheel_definition(
    robot: Robot,
    ctrl: ControllerConfig,
    name: str,
    w_velocity: float,
    w_position: float,
    w_cop: float,
    w_upper_body: float,
    w_jerk: float,
    extra_constraints: Callable[[dict, AxisMotion, AxisMotion, AxisMotion, AxisMotion], list] | None = None,
) -> QpDefinition:
    """The QP of the three-wheel model (2) with the given weights; see the module docstring."""
    N, T = ctrl.horizon, ctrl.sampling_period
    P = robot.params
    pm = prediction_matrices(N, T)
    p, par = parameter_symbols()
    x = ca.SX.sym("jerks", 4 * N)
    cx = AxisMotion.predict(pm, x[0:N], par["c"][0:3])
    cy = AxisMotion.predict(pm, x[N : 2 * N], par["c"][3:6])
    bx = AxisMotion.predict(pm, x[2 * N : 3 * N], par["b"][0:3])
    by = AxisMotion.predict(pm, x[3 * N : 4 * N], par["b"][3:6])

    px = cop_linear(P, bx.pos, cx.pos, bx.acc, cx.acc)
    py = cop_linear(P, by.pos, cy.pos, by.acc, cy.acc)
    theta = par["yaw"] + par["yaw_rate"] * ca.DM(sample_times(N, T))
    # CoP and upper body relative to the base, in the base frame of each sample
    cop_u, cop_v = rotate_to_frame(theta, px - bx.pos, py - by.pos)
    ub_u, ub_v = rotate_to_frame(theta, cx.pos - bx.pos, cy.pos - by.pos)

    v_ref = par["base_velocity_ref"]
    t = ca.DM(sample_times(N, T))
    pos_ref_x = par["base_position_ref"][0] + v_ref[0] * t
    pos_ref_y = par["base_position_ref"][1] + v_ref[1] * t
    cop_ref, ub_ref = par["cop_offset_ref"], par["upper_body_offset_ref"]
    cop_ref_x, cop_ref_y = rotate_from_frame(theta, cop_ref[0], cop_ref[1])
    ub_ref_x, ub_ref_y = rotate_from_frame(theta, ub_ref[0], ub_ref[1])

    objective = 0.5 * (
        w_velocity * (ca.sumsqr(bx.vel - v_ref[0]) + ca.sumsqr(by.vel - v_ref[1]))
        + w_position * (ca.sumsqr(bx.pos - pos_ref_x) + ca.sumsqr(by.pos - pos_ref_y))
        # centring terms in the world frame against the rotated references: same value as in the
        # base frame (a rotation keeps norms) but with a Hessian that does not depend on the yaw
        + w_cop * (ca.sumsqr(px - bx.pos - cop_ref_x) + ca.sumsqr(py - by.pos - cop_ref_y))
        + w_upper_body * (ca.sumsqr(cx.pos - bx.pos - ub_ref_x) + ca.sumsqr(cy.pos - by.pos - ub_ref_y))
        + w_jerk * ca.sumsqr(x)
    )

    poly = robot.cop_polygon
    cop_rows = [float(nx) * cop_u + float(ny) * cop_v for nx, ny in poly.normals]
    cop_bound = ca.vertcat(*[ca.repmat(float(o), N, 1) for o in poly.offsets])
    kx, ky = robot.limits.upper_body_reach
    vmax, amax = robot.limits.base_velocity, robot.limits.base_acceleration
    constraints = [
        ConstraintGroup("cop", ca.vertcat(*cop_rows), None, cop_bound, soft=True),
        ConstraintGroup("reach_x", ub_u, -kx, kx, soft=True),
        ConstraintGroup("reach_y", ub_v, -ky, ky, soft=True),
        ConstraintGroup("base_velocity", ca.vertcat(bx.vel, by.vel), -vmax, vmax),
        ConstraintGroup("base_acceleration", ca.vertcat(bx.acc, by.acc), -amax, amax),
    ]
    if extra_constraints is not None:
        constraints += extra_constraints(par, bx, by, cx, cy)
    lbx = ubx = None
    jmax = robot.limits.base_jerk
    if jmax is not None:
        free = np.full(2 * N, np.inf)
        lbx = ca.SX(np.concatenate([-free, np.full(2 * N, -jmax)]))
        ubx = ca.SX(np.concatenate([free, np.full(2 * N, jmax)]))

    outputs = {
        "jerk_c": ca.horzcat(cx.jerk, cy.jerk),
        "jerk_b": ca.horzcat(bx.jerk, by.jerk),
        "b_pos": ca.horzcat(bx.pos, by.pos),
        "b_vel": ca.horzcat(bx.vel, by.vel),
        "b_acc": ca.horzcat(bx.acc, by.acc),
        "c_pos": ca.horzcat(cx.pos, cy.pos),
        "c_vel": ca.horzcat(cx.vel, cy.vel),
        "c_acc": ca.horzcat(cx.acc, cy.acc),
        "cop": ca.horzcat(px, py),
        "cop_base_frame": ca.horzcat(cop_u, cop_v),
    }
    return QpDefinition(
        name=name,
        x=x,
        p=p,
        objective=objective,
        constraints=constraints,
        outputs=outputs,
        lbx=lbx,
        ubx=ubx,
        soft_weight=ctrl.solver.soft_constraint_weight,
    )


def no_tilt_definition(robot: Robot, ctrl: ControllerConfig) -> QpDefinition:
    """The no-tilt MPC with the weights of ``ctrl.no_tilt``."""
    w = ctrl.no_tilt.weights
    return three_wheel_definition(
        robot,
        ctrl,
        "no_tilt",
        w.base_velocity,
        w.base_position,
        w.cop_centring,
        w.upper_body_centring,
        w.jerk,
    )
