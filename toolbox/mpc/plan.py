"""The result of one MPC solve: the optimal jerks, the predicted trajectories and how they were got.

Fallbacks, in the order the solver layer tries them:

* ``"none"``: the QP was solved as posed;
* ``"soft"``: the hard QP failed; its soft version (slacks on the CoP, reach and Ψ ≥ 0 constraints,
  heavily weighted) was solved instead;
* ``"previous_plan"``: both failed; the previous plan of the same MPC, shifted by one sample (its last
  jerk repeated as zero), re-predicted from the current state;
* ``"zero_jerk"``: both failed and there was no previous plan: zero jerks from the current state.

Whatever the fallback, every number in a plan is finite. The chain is
:class:`toolbox.qp.fallback.FallbackChain`.

A finite plan may still lie outside what its model describes: :func:`assess_validity` marks a tilt plan
``validity = "outside_model"`` (with the reason) when the measured or a predicted tilt angle exceeds
``supervisor.fallen_angle`` (0.45 rad in the shipped configs): there the linearised rotation (4) of the
paper's tilt MPC misplaces the CoM heights by 1 − cos ψ ≥ 10 %, the robot is past any tilt it can
recover from (the paper's largest recovered tilt is 0.32 rad), and the controller declares a fall.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolbox.qp.fallback import FALLBACKS  # noqa: F401  (the chain that decides them)

VALIDITIES = ("ok", "outside_model")


@dataclass
class Plan:
    """One MPC solution.

    Attributes:
        mode: 'no_tilt', 'tilt' or 'landing'.
        axis: tilt axis name for tilt and landing, else None.
        frame_angle: world angle of the x axis of the MPC's frame, rad (0 for no-tilt and landing,
            the tilt direction for tilt).
        status: what the solver said of the hard QP: 'optimal', 'infeasible', 'max_iterations',
            'numerical_error', 'constraint_violation' or 'failed'.
        fallback: one of :data:`FALLBACKS`.
        solver: backend name.
        solve_time_s: wall time of the whole solve (parameters in, plan out, fallbacks included), s.
        decision: the decision vector (jerks) actually used, m/s³.
        trajectories: named predictions over the horizon (samples 1..N): ``jerk_b``, ``jerk_c``,
            ``b_pos``, ``b_vel``, ``b_acc``, ``c_pos``, ``c_vel``, ``c_acc`` and, by mode, ``cop``,
            ``cop_base_frame`` (no-tilt, landing) or ``psi``, ``psi_dot``, ``psi_ddot`` (tilt).
            Shapes (N, 2) for x/y (world frame) and (N,) along the tilt direction.
        violation: largest constraint violation of the *hard* constraints by this plan.
        sampling_period: T of the plan, s.
        validity: one of :data:`VALIDITIES` (see the module docstring).
        validity_reason: why the plan is outside the model ('' when it is not).
    """

    mode: str
    axis: str | None
    frame_angle: float
    status: str
    fallback: str
    solver: str
    solve_time_s: float
    decision: np.ndarray
    trajectories: dict[str, np.ndarray] = field(repr=False)
    violation: float = 0.0
    sampling_period: float = 0.0
    validity: str = "ok"
    validity_reason: str = ""

    @property
    def ok(self) -> bool:
        """True when the QP was solved as posed (no fallback)."""
        return self.fallback == "none"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: scalars and trajectories as (nested) lists."""
        d: dict[str, Any] = {
            "mode": self.mode,
            "axis": self.axis,
            "frame_angle": self.frame_angle,
            "status": self.status,
            "fallback": self.fallback,
            "solver": self.solver,
            "solve_time_s": self.solve_time_s,
            "sampling_period": self.sampling_period,
            "violation": self.violation,
            "validity": self.validity,
            "validity_reason": self.validity_reason,
        }
        for k, v in self.trajectories.items():
            d[k] = _axes(v) if v.ndim == 2 else v.tolist()
        return d


def assess_validity(plan: Plan, psi_measured: float, psi_limit: float) -> Plan:
    """Mark a tilt ``plan`` 'outside_model' when the measured tilt ``psi_measured`` or a predicted one
    exceeds ``psi_limit`` (rad, the supervisor's fallen angle); other modes predict no tilt and are left
    'ok'. Returns ``plan`` (changed in place)."""
    psi = plan.trajectories.get("psi")
    if plan.mode != "tilt" or psi is None:
        return plan
    worst = max(abs(float(psi_measured)), float(np.max(np.abs(psi), initial=0.0)))
    if not worst <= psi_limit:
        k = int(np.argmax(np.abs(psi))) if psi.size else -1
        where = (
            "measured"
            if abs(float(psi_measured)) >= worst
            else f"predicted at t = {(k + 1) * plan.sampling_period:.2f} s"
        )
        plan.validity = "outside_model"
        plan.validity_reason = (
            f"tilt angle {worst:.3g} rad ({where}) exceeds supervisor.fallen_angle = {psi_limit} rad: beyond "
            "the linearised rotation (4) and any recoverable tilt"
        )
    return plan


def _axes(a: np.ndarray) -> dict[str, list[float]]:
    return {"x": a[:, 0].tolist(), "y": a[:, 1].tolist()}
