"""The tilt MPC of section IV, for any of the three tilt axes of the support triangle.

The problem is written in the frame of the tilt axis: x along its outward normal (the tilt direction,
world angle ``yaw + normal_angle``), so that (3)–(21) hold as in the paper whichever edge the robot
tilts about. Decision variables ``[B⃛x; C⃛x]`` (2N jerks along the tilt direction, m/s³); motion
along the axis is held still (the controller commands zero velocity along it).

Objective ``w₁ O₁ + w₂ O₂ + w₃ O₃`` of (22)–(24). Constraints: (25) base velocity and acceleration
along x (hard), (26) upper-body reach along x (soft; towards the tilt direction at most
``tilt.upper_body_reach_toward_tilt`` from sample ``tilt.upper_body_reach_cap_delay`` + 1 on, see
:func:`~toolbox.mpc.horizon.tilt_reach_upper`), (27) Ψ ≥ 0 (soft); with
``tilt.upper_body_acceleration_limit``, ``|C̈x − B̈x| ≤`` it at every sample (hard).

With ``tilt.disturbance`` set, the parameter ``tilt_disturbance`` δ (an estimate of the external moment
about the axis, :mod:`toolbox.control.disturbance`) is added to the right side of (7) at the samples
within ``tilt.disturbance.hold``: Ψ gains ``D δ`` (:class:`~toolbox.model.prediction.TiltPrediction`).
"""

from __future__ import annotations

import math

import casadi as ca

from toolbox.model.config import ControllerConfig
from toolbox.model.prediction import prediction_matrices, tilt_prediction
from toolbox.model.robot import Robot
from toolbox.mpc.horizon import AxisMotion, rotate_to_frame, tilt_reach_bounds, tilt_reach_upper
from toolbox.mpc.state import parameter_symbols
from toolbox.qp.definition import ConstraintGroup, QpDefinition


def tilt_definition(robot: Robot, ctrl: ControllerConfig, axis: str) -> QpDefinition:
    """The tilt MPC about ``axis`` ('front', 'left' or 'right')."""
    geom = robot.axis(axis)
    N, T = ctrl.horizon, ctrl.sampling_period
    pm = prediction_matrices(N, T)
    tp = tilt_prediction(robot.params, geom.d, N, T, ctrl.solver.max_condition_number)
    p, par = parameter_symbols()
    x = ca.SX.sym("jerks", 2 * N)
    jb, jc = x[:N], x[N:]
    phi = par["yaw"] + geom.normal_angle
    b0 = rotate_to_frame(phi, par["b"][0:3], par["b"][3:6])[0]  # (pos, vel, acc) along the tilt direction
    c0 = rotate_to_frame(phi, par["c"][0:3], par["c"][3:6])[0]
    psi0 = par["psi"]
    b = AxisMotion.predict(pm, jb, b0)
    c = AxisMotion.predict(pm, jc, c0)

    def psi_of(q: str) -> ca.SX:
        """(19)–(21): Ψ, Ψ̇ or Ψ̈ as affine functions of the jerks and the initial states."""
        D = ca.DM
        return (
            ca.mtimes(D(tp.U_b[q]), jb)
            + ca.mtimes(D(tp.U_c[q]), jc)
            + ca.mtimes(D(tp.S_b[q]), b0)
            + ca.mtimes(D(tp.S_c[q]), c0)
            + ca.mtimes(D(tp.S_psi[q]), psi0)
            + D(tp.const[q])
        )

    dist = ctrl.tilt.disturbance
    if dist is not None:  # δ of (7) at the samples t_k = k T ≤ hold (at least the first), 0 after
        n_hold = max(1, min(N, int(math.floor(dist.hold / T + 1e-9))))
        profile = ca.DM([1.0] * n_hold + [0.0] * (N - n_hold))
        delta = par["tilt_disturbance"] * profile
    else:
        delta = None

    def with_disturbance(q: str) -> ca.SX:
        e = psi_of(q)
        return e if delta is None else e + ca.mtimes(ca.DM(tp.D[q]), delta)

    Psi, Psi_dot, Psi_ddot = with_disturbance("pos"), with_disturbance("vel"), with_disturbance("acc")
    w = ctrl.tilt.weights
    objective = 0.5 * (
        w.tilt_angle * ca.sumsqr(Psi) + w.tilt_rate * ca.sumsqr(Psi_dot) + w.jerk * ca.sumsqr(x)
    )
    vmax, amax = robot.limits.base_velocity, robot.limits.base_acceleration
    reach_lo, _ = tilt_reach_bounds(robot, ctrl, axis)
    reach_hi = ca.DM(tilt_reach_upper(robot, ctrl, axis))
    constraints = [
        ConstraintGroup("base_velocity", b.vel, -vmax, vmax),
        ConstraintGroup("base_acceleration", b.acc, -amax, amax),
        ConstraintGroup("reach", c.pos - b.pos, reach_lo, reach_hi, soft=True),
        ConstraintGroup("psi_nonnegative", Psi, 0.0, None, soft=True),
    ]
    a_rel = ctrl.tilt.upper_body_acceleration_limit
    if a_rel is not None:  # hard, also in the soft variant: its slacks cannot be bought with jerks
        constraints.append(ConstraintGroup("upper_body_acceleration", c.acc - b.acc, -a_rel, a_rel))
    lbx = ubx = None
    jmax = robot.limits.base_jerk
    if jmax is not None:
        lbx = ca.SX(ca.vertcat(ca.DM.ones(N) * -jmax, -ca.inf * ca.DM.ones(N)))
        ubx = ca.SX(ca.vertcat(ca.DM.ones(N) * jmax, ca.inf * ca.DM.ones(N)))
    outputs = {
        "jerk_b": jb,
        "jerk_c": jc,
        "b_pos": b.pos,
        "b_vel": b.vel,
        "b_acc": b.acc,
        "c_pos": c.pos,
        "c_vel": c.vel,
        "c_acc": c.acc,
        "psi": Psi,
        "psi_dot": Psi_dot,
        "psi_ddot": Psi_ddot,
    }
    return QpDefinition(
        name=f"tilt_{axis}",
        x=x,
        p=p,
        objective=objective,
        constraints=constraints,
        outputs=outputs,
        lbx=lbx,
        ubx=ubx,
        soft_weight=ctrl.solver.soft_constraint_weight,
    )
