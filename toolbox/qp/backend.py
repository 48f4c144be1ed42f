"""The interface every QP backend answers, and the checks applied to every answer.

A backend is built once for a :class:`~toolbox.qp.definition.CondensedQp` and then called with the
parameter vector of each control step. It never raises on a solver failure: it returns a
:class:`QpResult` whose ``success`` is False and whose ``status`` says why.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from toolbox.qp.definition import CondensedQp

STATUSES = ("optimal", "infeasible", "max_iterations", "numerical_error", "constraint_violation", "failed")
"""What a backend may report: the first means success, the others are failures."""


@dataclass
class QpResult:
    """Outcome of one QP solve.

    Attributes:
        x: primal solution (decision variables and slacks), or None when nothing usable came back.
        traj: the problem's output trajectories stacked (see ``CondensedQp.output_slices``).
        status: one of :data:`STATUSES`.
        violation: largest constraint violation of ``x`` (constraint units), inf if unknown.
        iterations: solver iterations when the backend reports them, else -1.
    """

    x: np.ndarray | None
    traj: np.ndarray | None
    status: str
    violation: float
    iterations: int = -1

    @property
    def success(self) -> bool:
        return self.status == "optimal"


class QpBackend(Protocol):
    """A QP solver bound to one condensed problem."""

    name: str
    qp: CondensedQp

    def solve(self, p: np.ndarray) -> QpResult:
        """Solve the problem for the parameter vector ``p``; never raises on solver failure."""
        ...


def checked(result: QpResult, feasibility_tolerance: float) -> QpResult:
    """Turn a claimed success into a failure if the answer is not finite or violates constraints.

    Applied to every backend's answer, so that no NaN and no infeasible plan reaches a controller
    whatever a solver reports.
    """
    if result.x is None or result.traj is None:
        if result.success:
            result.status = "failed"
        return result
    if not (np.all(np.isfinite(result.x)) and np.all(np.isfinite(result.traj))):
        result.status = "numerical_error"
        result.violation = np.inf
        return result
    if result.success and not result.violation <= feasibility_tolerance:
        result.status = "constraint_violation"
    return result


def max_violation(x: np.ndarray, A: np.ndarray, lba, uba, lbx, ubx) -> float:
    """Largest violation of ``lba ≤ A x ≤ uba`` and ``lbx ≤ x ≤ ubx`` (0 when feasible)."""
    v = 0.0
    if A.shape[0]:
        Ax = A @ x
        v = max(v, float(np.max(lba - Ax, initial=0.0)), float(np.max(Ax - uba, initial=0.0)))
    v = max(v, float(np.max(lbx - x, initial=0.0)), float(np.max(x - ubx, initial=0.0)))
    return v
