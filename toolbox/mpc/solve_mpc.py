"""One MPC ready to solve: its condensed QPs (hard and soft), a backend for each, and the fallbacks.

:func:`build_mpc` condenses the chosen problem once. :meth:`Mpc.solve` then takes a measured state
and references and returns a :class:`~toolbox.mpc.plan.Plan`, trying in turn the hard QP, its soft
version, the previous plan shifted by one sample, and zero jerks (the chain of
:class:`toolbox.qp.fallback.FallbackChain`). It never raises for a solver
failure and never returns a non-finite number.
"""

from __future__ import annotations

import time
from typing import Any, Literal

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
from toolbox.qp.fallback import FallbackChain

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
        self._fallback = FallbackChain(self.hard.n_decision, self.N)
        self._p = np.empty(self.hard.n_p)

    @property
    def backends(self) -> tuple[QpBackend, QpBackend]:
        """The backends of the hard and the soft QP (what :meth:`solve` calls; the C export generates
        their composed Functions)."""
        return self._hard, self._soft

    @property
    def soft_qp(self) -> CondensedQp:
        """The condensed soft QP (slacks on the constraints that may be softened)."""
        return self._soft.qp

    def reset(self) -> None:
        """Forget the previous plan (used by the ``previous_plan`` fallback)."""
        self._fallback.reset()

    def solve(self, state: MpcState, refs: References | None = None) -> Plan:
        """Solve for ``state`` and ``refs``; see the module docstring for the fallbacks."""
        t0 = time.perf_counter()
        p = pack_parameters(state, refs, self._p)
        found: dict[str, Any] = {}  # the accepted attempt's trajectories and violation, the hard status

        def hard_attempt() -> np.ndarray | None:
            hard = checked(self._hard.solve(p), self._tol)
            found["status"] = hard.status
            if not hard.success:
                return None
            found["traj"], found["violation"] = hard.traj, hard.violation
            return hard.x

        def soft_attempt() -> np.ndarray | None:
            soft = checked(self._soft.solve(p), self._tol)
            if not soft.success:
                return None
            found["traj"] = soft.traj
            return soft.x[: self.hard.n_decision]

        x, fallback = self._fallback.decide(hard_attempt, soft_attempt)
        status = found["status"]
        if fallback in ("previous_plan", "zero_jerk"):
            found["traj"] = self.hard.outputs(x, p).full().ravel()
        traj = found["traj"]
        viol = found["violation"] if fallback == "none" else self._hard_violation(x, p)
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
