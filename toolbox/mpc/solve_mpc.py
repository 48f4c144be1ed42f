"""One MPC ready to solve: its condensed QPs (hard and soft), a backend for each, and the fallbacks.

:func:`build_mpc` condenses the chosen problem once. :meth:`Mpc.solve` then takes a measured state
and references and returns a :class:`~toolbox.mpc.plan.Plan`, trying in turn the hard QP, its soft
version, the previous plan shifted by one sample, and zero jerks. It never raises for a solver
failure and never returns a non-finite number.
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np

from toolbox.model.config import AXIS_NAMES, ControllerConfig
from toolbox.model.robot import Robot
from toolbox.mpc.landing import landing_definition
from toolbox.mpc.no_tilt import no_tilt_definition
from toolbox.mpc.plan import Plan, assess_validity
from toolbox.mpc.state import MpcState, References, pack_parameters
from toolbox.mpc.tilt import tilt_definition
from toolbox.qp.backend import QpBackend, checked, max_violation
from toolbox.qp.casadi_conic import CasadiConicBackend
from toolbox.qp.clarabel_backend import ClarabelBackend
from toolbox.qp.definition import CondensedQp, QpDefinition, condense

Mode = Literal["no_tilt", "tilt", "landing"]
MODES: tuple[str, ...] = ("no_tilt", "tilt", "landing")
BACKENDS: tuple[str, ...] = ("daqp", "clarabel", "qpoases")


def make_backend(qp: CondensedQp, name: str, ctrl: ControllerConfig) -> QpBackend:
    """The backend ``name`` ('daqp', 'clarabel' or 'qpoases') bound to ``qp``."""
    if name in ("daqp", "qpoases"):
        return CasadiConicBackend(qp, name, ctrl.solver)
    if name == "clarabel":
        return ClarabelBackend(qp, ctrl.solver)
    raise ValueError(f"backend must be one of {list(BACKENDS)}, got {name!r}")


def definition(robot: Robot, ctrl: ControllerConfig, mode: str, axis: str | None = None) -> QpDefinition:
    """The symbolic QP of ``mode``; ``axis`` is required for tilt and landing."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {list(MODES)}, got {mode!r}")
    if mode == "no_tilt":
        return no_tilt_definition(robot, ctrl)
    if axis not in AXIS_NAMES:
        raise ValueError(f"axis must be one of {list(AXIS_NAMES)} for mode '{mode}', got {axis!r}")
    return tilt_definition(robot, ctrl, axis) if mode == "tilt" else landing_definition(robot, ctrl, axis)


class Mpc:
    """An MPC of one mode (and axis) with its backend and fallbacks; build with :func:`build_mpc`."""

    def __init__(
        self,
        robot: Robot,
        ctrl: ControllerConfig,
        mode: str,
        axis: str | None,
        backend: str,
        precondition: bool = True,
    ):
        self.robot, self.ctrl = robot, ctrl
        self.mode, self.axis = mode, axis if mode != "no_tilt" else None
        d = definition(robot, ctrl, mode, axis)
        self.backend_name = backend
        # DAQP re-factorises the Hessian at every call: give it the problem in Cholesky variables
        # (condense keeps the general Hessian when the factorisation is not accurate)
        pre = backend == "daqp" and precondition
        #: the condensed hard QP as the backend solves it (in z = R x when preconditioned)
        self.hard = condense(d, precondition=pre)
        self._hard = make_backend(self.hard, backend, ctrl)
        self._soft = make_backend(condense(d, soft=True, precondition=pre), backend, ctrl)
        self.frame_angle_offset = robot.axis(axis).normal_angle if mode == "tilt" else None
        self.N, self.T = ctrl.horizon, ctrl.sampling_period
        self._tol = ctrl.solver.feasibility_check
        self._previous: np.ndarray | None = None
        self._p = np.empty(self.hard.n_p)

    def reset(self) -> None:
        """Forget the previous plan (used by the ``previous_plan`` fallback)."""
        self._previous = None

    def solve(self, state: MpcState, refs: References | None = None) -> Plan:
        """Solve for ``state`` and ``refs``; see the module docstring for the fallbacks."""
        t0 = time.perf_counter()
        p = pack_parameters(state, refs, self._p)
        hard = checked(self._hard.solve(p), self._tol)
        status = hard.status
        if hard.success:
            x, traj, fallback, viol = hard.x, hard.traj, "none", hard.violation
        else:
            soft = checked(self._soft.solve(p), self._tol)
            if soft.success:
                x = soft.x[: self.hard.n_decision]
                traj, fallback = soft.traj, "soft"
            else:
                if self._previous is not None:
                    x, fallback = self._shift(self._previous), "previous_plan"
                else:
                    x, fallback = np.zeros(self.hard.n_decision), "zero_jerk"
                traj = self.hard.outputs(x, p).full().ravel()
            viol = self._hard_violation(x, p)
        self._previous = x.copy()
        yaw = state.yaw
        frame_angle = 0.0 if self.frame_angle_offset is None else yaw + self.frame_angle_offset
        plan = Plan(
            mode=self.mode,
            axis=self.axis,
            frame_angle=float(frame_angle),
            status=status,
            fallback=fallback,
            solver=self.backend_name,
            solve_time_s=time.perf_counter() - t0,
            decision=x,
            trajectories=_unstack(traj, self.hard.output_slices),
            violation=float(viol),
            sampling_period=self.T,
        )
        return assess_validity(plan, state.psi[0], self.ctrl.supervisor.fallen_angle)

    def _shift(self, x: np.ndarray) -> np.ndarray:
        """Shift each jerk sequence of the decision vector by one sample, appending a zero jerk."""
        seqs = x.reshape(-1, self.N)
        return np.hstack([seqs[:, 1:], np.zeros((seqs.shape[0], 1))]).ravel()

    def _hard_violation(self, x: np.ndarray, p: np.ndarray) -> float:
        q, A, lba, uba, lbx, ubx = self.hard.qp_data(p)
        if self.hard.x_from_z is not None:
            x = np.linalg.solve(self.hard.x_from_z, x)  # the QP's own variables z = R x
        return max_violation(
            x, A.full(), lba.full().ravel(), uba.full().ravel(), lbx.full().ravel(), ubx.full().ravel()
        )


def _unstack(traj: np.ndarray, slices: dict) -> dict[str, np.ndarray]:
    out = {}
    for name, (sl, shape) in slices.items():
        v = traj[sl]
        # CasADi stacks column-major: an (N, 2) output is [x-column; y-column]
        out[name] = v.reshape(shape[::-1]).T if len(shape) == 2 else v
    return out


def build_mpc(
    robot: Robot,
    ctrl: ControllerConfig,
    mode: str,
    axis: str | None = None,
    backend: str | None = None,
    precondition: bool = True,
) -> Mpc:
    """Condense the MPC of ``mode`` (and ``axis``) once and bind the backend (default: the config's).

    ``precondition=False`` gives DAQP the general Hessian instead of the identity-Hessian form (the
    path :func:`~toolbox.qp.definition.condense` also takes when the Cholesky factorisation fails).
    """
    backend = backend or ctrl.solver.backend
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    return Mpc(robot, ctrl, mode, axis, backend, precondition)
