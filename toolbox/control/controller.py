"""The closed-loop controller: supervisor, the active MPC, and the commands of one control period.

Each control period (``resolve_period``) :meth:`Controller.step` takes a measured state (a
:class:`~toolbox.control.types.PlantState`: "bar" CoM positions and velocities, tilt angle/rate/
acceleration about the tilt axis, yaw), runs the supervisor, solves the MPC of its state and returns
a :class:`ControlOutput` with the commands:

* the base velocity (world frame, x/y) and yaw rate;
* the upper-body CoM velocity relative to the base (world frame).

Like the robot, the controller keeps its own reference motion of the two CoMs (position, velocity,
acceleration per world axis) and integrates the first optimal jerk of each plan over one control
period; the velocity of that reference is the command. The MPC starts from the *measured* positions
and velocities and the reference's acceleration (accelerations are not measured on the robot).

Mode specifics:

* 'no_tilt', 'landing': x and y from the plan (world frame);
* 'tilt': the plan is along the tilt direction; the motion along the tilt axis is held still (its
  velocity command is brought to zero at the acceleration limit); with ``command.tilt_acceleration:
  first_sample`` the reference along the tilt direction takes the plan's acceleration at its first
  sample (t + T) at once, held over the period, instead of integrating the first jerk;
* 'fallen': no MPC; the base is stopped at the acceleration limit and the upper body held.

With ``command.upper_body_source: reference`` the MPCs start from the measured base and the reference's
upper-body offset c̄ − b̄ (position and velocity) instead of the measured upper body.

With ``command.base_velocity_time_constant`` τ > 0 the base velocity command of the MPC modes is not the
reference's velocity but the command that makes a first-order velocity loop of time constant τ reach
it at the end of the period from the measured velocity (:func:`toolbox.control.lag.lag_command`); the
upper-body command stays the reference's offset velocity.

With ``tilt.disturbance`` the tilt MPC's state carries ``tilt_disturbance``, the estimate of the external
moment about the tilt axis of :class:`~toolbox.control.disturbance.TiltDisturbanceObserver` (reset in
every other state, and when the plant reports another axis than the supervisor's).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from toolbox.control.disturbance import TiltDisturbanceObserver
from toolbox.control.impact import ImpactPrediction, make_impact_estimator
from toolbox.control.lag import lag_command
from toolbox.control.recovery_bound import supervisor_bound
from toolbox.control.supervisor import FALLEN, LANDING, NO_TILT, TILT, Supervisor
from toolbox.control.types import Command, PlantState
from toolbox.model.config import AXIS_NAMES, ControllerConfig
from toolbox.model.robot import Robot
from toolbox.mpc.plan import Plan
from toolbox.mpc.solve_mpc import Mpc, build_mpc
from toolbox.mpc.state import MpcState, References


@dataclass
class ControlOutput:
    """What one control period produced.

    Attributes:
        t: time of the measurement, s.
        command: the commands for the next period.
        state: supervisor state after the update ('no_tilt', 'tilt', 'landing', 'fallen').
        axis: tilt axis of the active MPC (None for no-tilt and fallen).
        plan: the MPC plan (None when fallen).
        impact: the impact estimator's prediction at this step (None when not evaluated).
        step_time_s: wall time of the whole step (supervisor, MPC, commands), s.
    """

    t: float
    command: Command
    state: str
    axis: str | None
    plan: Plan | None
    impact: ImpactPrediction | None
    step_time_s: float


@dataclass
class _Reference:
    """The controller's own reference motion of one CoM: rows x, y; columns pos, vel, acc (world)."""

    x: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))


def _integrate(x0: np.ndarray, jerk: np.ndarray, dt: float) -> np.ndarray:
    """Exact triple integration of a constant jerk over ``dt`` (rows are axes)."""
    p, v, a = x0[:, 0], x0[:, 1], x0[:, 2]
    return np.stack(
        [p + v * dt + a * dt**2 / 2 + jerk * dt**3 / 6, v + a * dt + jerk * dt**2 / 2, a + jerk * dt], axis=1
    )


MpcSet = dict[tuple[str, str | None], Mpc]
"""The MPCs of a controller, keyed by (mode, axis): ('no_tilt', None), ('tilt', 'front'), …"""


def build_mpcs(robot: Robot, config: ControllerConfig, backend: str | None = None) -> MpcSet:
    """Condense every MPC a controller of ``config`` may use (about 4 s for the paper config).

    The result can be passed to several :class:`Controller` objects of the same robot and config
    that run one after the other (each controller resets the MPCs' previous plans when it starts).
    With ``config.tilt.model == 'nonlinear'`` the tilt MPCs are
    :class:`~toolbox.mpc.tilt_nonlinear.NonlinearTiltMpc` (same interface, solved by SQP).
    """
    mpcs: MpcSet = {("no_tilt", None): build_mode_mpc(robot, config, "no_tilt", None, backend)}
    if config.supervisor.enabled:
        for axis in AXIS_NAMES:
            mpcs[("tilt", axis)] = build_mode_mpc(robot, config, "tilt", axis, backend)
            mpcs[("landing", axis)] = build_mode_mpc(robot, config, "landing", axis, backend)
    return mpcs


def build_mode_mpc(
    robot: Robot, config: ControllerConfig, mode: str, axis: str | None, backend: str | None = None
) -> Mpc:
    """The MPC of one mode as the controller builds it: the tilt MPC follows ``config.tilt.model``
    (:class:`~toolbox.mpc.tilt_nonlinear.NonlinearTiltMpc` for 'nonlinear', same interface)."""
    if mode == "tilt" and config.tilt.model == "nonlinear":
        from toolbox.mpc.tilt_nonlinear import build_nonlinear_tilt_mpc

        if axis is None:
            raise ValueError("axis must be one of ['front', 'left', 'right'] for mode 'tilt', got None")
        return build_nonlinear_tilt_mpc(robot, config, axis, backend)
    return build_mpc(robot, config, mode, axis, backend)


class Controller:
    """Supervisor + MPCs for one robot and controller config.

    Args:
        robot: the robot model.
        config: the controller config.
        backend: QP backend name (default: ``config.solver.backend``).
        references: references of the no-tilt MPC (base velocity and position, world frame); they can
            be changed between steps with :meth:`set_references`.
        yaw_rate_reference: yaw rate commanded with three wheels on the ground, rad/s.
        mpcs: prebuilt MPCs from :func:`build_mpcs` for the same robot, config and backend (their
            previous plans are reset here); by default they are built.
    """

    def __init__(
        self,
        robot: Robot,
        config: ControllerConfig,
        backend: str | None = None,
        references: References | None = None,
        yaw_rate_reference: float = 0.0,
        mpcs: MpcSet | None = None,
    ):
        self.robot, self.config = robot, config
        self.period = config.resolve_period
        sup = config.supervisor
        self.supervisor = Supervisor(
            sup,
            lambda axis: make_impact_estimator(sup.impact_estimator, robot, axis),
            bound_factory=lambda axis: supervisor_bound(config, robot, axis),
        )
        self.mpcs = build_mpcs(robot, config, backend) if mpcs is None else mpcs
        for m in self.mpcs.values():
            m.reset()
        self.references = references or References()
        self.yaw_rate_reference = yaw_rate_reference
        self._b = _Reference()
        self._c = _Reference()
        self._initialised = False
        self.disturbance = (
            TiltDisturbanceObserver(robot, config) if config.tilt.disturbance is not None else None
        )

    def set_references(self, references: References, yaw_rate_reference: float | None = None) -> None:
        """Change the references of the no-tilt MPC from the next step on."""
        self.references = references
        if yaw_rate_reference is not None:
            self.yaw_rate_reference = yaw_rate_reference

    def reset(self) -> None:
        """Forget the supervisor history, the previous plans and the reference motion."""
        self.supervisor.reset()
        for m in self.mpcs.values():
            m.reset()
        self._initialised = False
        if self.disturbance is not None:
            self.disturbance.reset()

    def step(self, t: float, measured: PlantState) -> ControlOutput:
        """One control period; see the module docstring."""
        t0 = time.perf_counter()
        if not self._initialised:
            self._b.x[:, :2] = measured.b[:, :2]
            self._c.x[:, :2] = measured.c[:, :2]
            self._b.x[:, 2] = 0.0
            self._c.x[:, 2] = 0.0
            self._initialised = True
        axis = measured.tilt_axis
        push = self.disturbance.value if self.disturbance is not None else None  # last tilt period's
        decision = self.supervisor.update(t, measured.psi, measured.psi_dot, axis, measured.psi_ddot, push)
        state = decision.state
        axis = decision.axis if state in (TILT, LANDING) else None
        dt = self.period
        plan = None
        if self.disturbance is not None and state != TILT:
            self.disturbance.reset()
        if state == FALLEN:
            command = self._stop(dt)
        else:
            mpc_state = self._mpc_state(measured)
            if state == NO_TILT:
                plan = self.mpcs[("no_tilt", None)].solve(mpc_state, self.references)
                command = self._apply_xy(plan, mpc_state, dt, self.yaw_rate_reference)
            elif state == LANDING:
                plan = self.mpcs[("landing", axis)].solve(mpc_state, References())
                command = self._apply_xy(plan, mpc_state, dt, 0.0)
            else:
                if self.disturbance is not None:
                    mpc_state.tilt_disturbance = self._disturbance(axis, measured, mpc_state, dt)
                plan = self.mpcs[("tilt", axis)].solve(mpc_state)
                command = self._apply_tilt(plan, mpc_state, dt)
            command = self._compensate_lag(command, mpc_state.b[:, 1], dt)
        return ControlOutput(t, command, state, axis, plan, decision.impact, time.perf_counter() - t0)

    # ----------------------------------------------------------------------------------------------

    def _mpc_state(self, measured: PlantState) -> MpcState:
        """Measured positions and velocities, the reference's accelerations (with
        ``command.upper_body_source: reference`` the upper body at the reference's offset from the
        measured base)."""
        b = np.array(measured.b, float)
        c = np.array(measured.c, float)
        b[:, 2] = self._b.x[:, 2]
        c[:, 2] = self._c.x[:, 2]
        if self.config.command.upper_body_source == "reference":  # the commanded offset c - b
            c[:, :2] = b[:, :2] + (self._c.x[:, :2] - self._b.x[:, :2])
        psi = [measured.psi, measured.psi_dot, measured.psi_ddot] if measured.tilt_axis else [0.0, 0.0, 0.0]
        return MpcState(b=b, c=c, psi=psi, yaw=measured.yaw, yaw_rate=measured.yaw_rate)

    def _disturbance(self, axis: str, measured: PlantState, s: MpcState, dt: float) -> float:
        """The observer's estimate δ (kg·m) about ``axis`` (0 if the plant reports another axis)."""
        assert self.disturbance is not None
        if measured.tilt_axis != axis:
            self.disturbance.reset()
            return 0.0
        b, c = s.b, s.c  # positions as the MPC has them; accelerations per tilt.disturbance
        if self.config.tilt.disturbance.accelerations == "measured":
            b, c = b.copy(), c.copy()
            b[:, 2], c[:, 2] = measured.b[:, 2], measured.c[:, 2]
        return self.disturbance.update(axis, s.yaw, b, c, s.psi[0], s.psi[2], dt)

    def _apply_xy(self, plan: Plan, s: MpcState, dt: float, yaw_rate: float) -> Command:
        jb, jc = plan.trajectories["jerk_b"][0], plan.trajectories["jerk_c"][0]
        self._b.x = _integrate(s.b, jb, dt)
        self._c.x = _integrate(s.c, jc, dt)
        return self._command(yaw_rate)

    def _apply_tilt(self, plan: Plan, s: MpcState, dt: float) -> Command:
        phi = plan.frame_angle
        u = np.array([math.cos(phi), math.sin(phi)])  # tilt direction (world)
        w = np.array([-u[1], u[0]])  # along the tilt axis
        amax = self.robot.limits.base_acceleration
        first_sample = self.config.command.tilt_acceleration == "first_sample"
        new = []
        for x0, jerk in ((s.b, plan.trajectories["jerk_b"][0]), (s.c, plan.trajectories["jerk_c"][0])):
            xu = u @ x0
            if first_sample:  # the plan's acceleration at t + T, held over the period
                acc = xu[2] + jerk * self.config.sampling_period
                along_u = np.array([xu[0] + xu[1] * dt + acc * dt**2 / 2, xu[1] + acc * dt, acc])
            else:
                along_u = _integrate(xu[None, :], np.array([jerk]), dt)[0]
            # along the axis: hold still, i.e. bring the velocity to zero at the acceleration limit
            pw, vw = w @ x0[:, 0], w @ x0[:, 1]
            dv = -math.copysign(min(abs(vw), amax * dt), vw)
            along_w = np.array([pw + (vw + dv / 2) * dt, vw + dv, dv / dt])
            new.append(np.outer(u, along_u) + np.outer(w, along_w))
        self._b.x, self._c.x = new
        return self._command(0.0)

    def _stop(self, dt: float) -> Command:
        amax = self.robot.limits.base_acceleration
        v = self._b.x[:, 1]
        speed = float(np.linalg.norm(v))
        dv = -v if speed <= amax * dt else -v / speed * amax * dt
        self._b.x[:, 0] += (v + dv / 2) * dt
        self._b.x[:, 1] = v + dv
        self._b.x[:, 2] = dv / dt
        self._c.x = self._b.x.copy() + (self._c.x - self._b.x) * np.array([1.0, 0.0, 0.0])
        return self._command(0.0)

    def _compensate_lag(self, command: Command, v0: np.ndarray, dt: float) -> Command:
        """The base command that reaches the reference's velocity through the wheels' loop (τ > 0)."""
        tau = self.config.command.base_velocity_time_constant
        if tau <= 0.0:
            return command
        amax = self.robot.limits.base_acceleration
        target = command.base_velocity
        vb = np.array([lag_command(float(v0[i]), float(target[i]), dt, tau, amax) for i in range(2)])
        return Command(
            base_velocity=vb, yaw_rate=command.yaw_rate, upper_body_velocity=command.upper_body_velocity
        )

    def _command(self, yaw_rate: float) -> Command:
        vb = self._b.x[:, 1].copy()
        return Command(base_velocity=vb, yaw_rate=yaw_rate, upper_body_velocity=self._c.x[:, 1] - vb)
