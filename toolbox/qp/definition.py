"""Symbolic QP definition and its condensation into CasADi Functions, built once per MPC.

An MPC describes itself as a :class:`QpDefinition`: a decision vector ``x``, a parameter vector ``p``
(measured state and references), a quadratic objective, groups of affine constraints and named
output trajectories, all CasADi ``SX`` expressions. :func:`condense` turns it into

    minimise ½ xᵀ H x + q(p)ᵀ x   s.t.  lba(p) ≤ A(p) x ≤ uba(p),  lbx(p) ≤ x ≤ ubx(p)

with ``H`` constant (checked) and one CasADi Function ``qp_data(p) → (q, A, lba, uba, lbx, ubx)``,
never rebuilt per control step. Constraint groups marked ``soft`` get one slack variable per row in
the *soft* variant of the same problem (the first fallback of the solver layer): a row
``lb ≤ e(x) ≤ ub`` becomes ``lb − s ≤ e(x) ≤ ub + s``, ``s ≥ 0``, with the cost ``w (½ s² + s)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import casadi as ca
import numpy as np

from toolbox.exceptions import ModelError

INF = np.inf

FACTORISATION_TOLERANCE = 1e-12
"""Largest relative backward error ``max|RᵀR − H| / max|H|`` of the Cholesky factor for which the
identity-Hessian form (:func:`_precondition`) is used; a successful Cholesky factorisation gives about
1e-16 (measured: 8e-18 to 3e-16 over the tilt sweep of ``tests/test_conditioning.py``)."""

HESSIAN_CONDITION_LIMIT = 1e16
"""Largest condition number of a QP Hessian accepted by :func:`condense`: beyond ≈ 1/ε (ε = 2.2e-16)
the Hessian is not positive definite in double precision and no factorisation of it is meaningful."""


@dataclass
class ConstraintGroup:
    """Rows ``lb ≤ expr ≤ ub`` (affine in the decision variables).

    ``lb``/``ub`` are SX expressions of the parameters (or numbers) with the size of ``expr``, or
    ``None`` for an absent side. ``soft`` groups are relaxed in the soft fallback problem.
    """

    name: str
    expr: ca.SX
    lb: ca.SX | float | None
    ub: ca.SX | float | None
    soft: bool = False

    @property
    def size(self) -> int:
        return int(self.expr.numel())

    def bound(self, side: str) -> ca.SX | None:
        b = self.lb if side == "lb" else self.ub
        if b is None:
            return None
        b = ca.SX(b) if not isinstance(b, ca.SX) else b
        if b.numel() == 1 and self.size > 1:
            b = ca.repmat(b, self.size, 1)
        return ca.vec(b)


@dataclass
class QpDefinition:
    """A parametric QP written with CasADi symbols; see the module docstring."""

    name: str
    x: ca.SX
    p: ca.SX
    objective: ca.SX
    constraints: list[ConstraintGroup]
    outputs: dict[str, ca.SX]
    lbx: ca.SX | None = None
    ubx: ca.SX | None = None
    soft_weight: float = 1e6
    x_decision: ca.SX | None = None  # the original decision symbol of a soft variant


@dataclass
class CondensedQp:
    """A QP condensed once: constant Hessian and CasADi Functions of the parameters.

    Attributes:
        H: constant Hessian (n × n).
        qp_data: ``p → (q, A, lba, uba, lbx, ubx)``; absent bounds are ±inf.
        outputs: ``(x, p) → traj``, the named output trajectories stacked in one vector.
        output_slices: name → (slice into ``traj``, shape) of each output.
        has_lb, has_ub: which constraint rows have a finite lower/upper bound (structural).
        is_equality: rows whose two bounds are the same expression.
        n_x, n_p, n_g: sizes of decision vector, parameters and constraints.
        n_decision: number of the original decision variables (before slacks).
        group_slices: name → row slice of each constraint group.
        A_sparsity: sparsity of the constraint matrix.
        x_from_z: ``R⁻¹`` of the identity-Hessian form (``x = R⁻¹ z``), None for a general Hessian.
        hessian: 'identity' (preconditioned, ``H`` is the identity) or 'general'.
        condition_number: condition number of the Hessian in the original variables ``x``.
    """

    name: str
    H: np.ndarray
    qp_data: ca.Function
    outputs: ca.Function
    output_slices: dict[str, tuple[slice, tuple[int, ...]]]
    has_lb: np.ndarray
    has_ub: np.ndarray
    is_equality: np.ndarray
    has_lbx: np.ndarray
    has_ubx: np.ndarray
    n_x: int
    n_p: int
    n_g: int
    n_decision: int
    group_slices: dict[str, slice] = field(default_factory=dict)
    A_sparsity: ca.Sparsity | None = None
    x_from_z: np.ndarray | None = None
    hessian: Literal["identity", "general"] = "general"
    condition_number: float = 1.0


def _side(groups: list[ConstraintGroup], side: str, inf: float) -> tuple[ca.SX, np.ndarray]:
    parts, mask = [], []
    for g in groups:
        b = g.bound(side)
        if b is None:
            parts.append(ca.SX(np.full((g.size, 1), inf)))
            mask.append(np.zeros(g.size, bool))
        else:
            parts.append(b)
            mask.append(np.ones(g.size, bool))
    if not parts:
        return ca.SX(0, 1), np.zeros(0, bool)
    return ca.vertcat(*parts), np.concatenate(mask)


def _soften(d: QpDefinition) -> QpDefinition:
    """The soft variant of ``d``: slacks on the rows of its soft groups."""
    n_s = sum(g.size for g in d.constraints if g.soft)
    s = ca.SX.sym("slack", n_s)
    x = ca.vertcat(d.x, s)
    groups: list[ConstraintGroup] = []
    k = 0
    for g in d.constraints:
        if not g.soft:
            groups.append(g)
            continue
        sg = s[k : k + g.size]
        k += g.size
        if g.lb is not None:
            groups.append(ConstraintGroup(g.name + "_lb", g.expr + sg, g.bound("lb"), None))
        if g.ub is not None:
            groups.append(ConstraintGroup(g.name + "_ub", g.expr - sg, None, g.bound("ub")))
    w = d.soft_weight
    objective = d.objective + w * (0.5 * ca.sumsqr(s) + ca.sum1(s))
    lbx = ca.vertcat(d.lbx if d.lbx is not None else ca.SX(np.full((d.x.numel(), 1), -INF)), ca.SX.zeros(n_s))
    ubx = ca.vertcat(
        d.ubx if d.ubx is not None else ca.SX(np.full((d.x.numel(), 1), INF)), ca.SX(np.full((n_s, 1), INF))
    )
    return QpDefinition(d.name + "_soft", x, d.p, objective, groups, d.outputs, lbx, ubx, w, x_decision=d.x)


def _constant_hessian(d: QpDefinition) -> np.ndarray:
    """The Hessian of ``d``'s objective; ValueError unless it is constant (a QP)."""
    H = ca.hessian(d.objective, d.x)[0]
    if ca.depends_on(H, d.x) or ca.depends_on(H, d.p):
        raise ValueError(f"{d.name}: the objective must be quadratic in x with a constant Hessian")
    return np.array(ca.Function("H", [], [H])()["o0"].full())


def _precondition(d: QpDefinition, H: np.ndarray) -> tuple[QpDefinition, np.ndarray] | None:
    """Rewrite ``d`` in the variables ``z = R x`` where ``H = Rᵀ R`` (Cholesky), so that its Hessian
    is the identity; None when the factorisation fails or is not accurate (see below).

    Active-set solvers that factorise the Hessian and form ``A R⁻¹`` at every call (DAQP does) then
    skip most of their set-up. Simple bounds on ``x`` become constraint rows. The constants of
    ``A R⁻¹`` are folded by CasADi when the expressions are built, so the per-step cost is unchanged.
    Returns the new definition and ``R⁻¹`` (``x = R⁻¹ z``); ``H`` is the Hessian of ``d``.

    The identity Hessian in ``z`` is the exact Hessian of the problem with ``H`` replaced by ``RᵀR``, so
    the form is exact to the factorisation's backward error ``max|RᵀR − H| / max|H|``, accepted up to
    :data:`FACTORISATION_TOLERANCE`. The deviation of the *computed* ``R⁻ᵀ H R⁻¹`` from the identity
    (≈ ε·cond(H), 4e-8 at N = 24 for the tilt QP) is no error of this form: it is the rounding that
    any double-precision solve of the same QP amplifies by cond(H), the general-Hessian path included
    (measured in ``tests/test_conditioning.py``: the two paths agree with clarabel, this one closer).
    """
    n = int(d.x.numel())
    try:
        R = np.linalg.cholesky(H).T
    except np.linalg.LinAlgError:
        return None
    backward = float(np.abs(R.T @ R - H).max()) / max(float(np.abs(H).max()), 1e-300)
    if not np.isfinite(backward) or backward > FACTORISATION_TOLERANCE:
        return None
    Rinv = np.linalg.solve(R, np.eye(n))
    Rinv[np.abs(Rinv) < 1e-300] = 0.0
    z = ca.SX.sym("z", n)
    x_of_z = ca.mtimes(ca.DM(Rinv), z)

    def sub(e):
        return ca.substitute(e, d.x, x_of_z)

    groups = [ConstraintGroup(g.name, sub(g.expr), g.lb, g.ub, g.soft) for g in d.constraints]
    for side, bounds in (("lb", d.lbx), ("ub", d.ubx)):
        if bounds is None:
            continue
        finite = np.isfinite(np.array(ca.evalf(ca.substitute(bounds, d.p, ca.DM.zeros(d.p.numel())))).ravel())
        idx = np.where(finite)[0].tolist()
        if idx:
            b = bounds[idx]
            groups.append(
                ConstraintGroup(
                    f"bound_{side}", x_of_z[idx], b if side == "lb" else None, b if side == "ub" else None
                )
            )
    outputs = d.outputs  # still functions of the original x: the backend maps z back first
    pre = QpDefinition(
        d.name + "_pre",
        z,
        d.p,
        sub(d.objective),
        groups,
        outputs,
        None,
        None,
        d.soft_weight,
        x_decision=d.x_decision if d.x_decision is not None else d.x,
    )
    return pre, Rinv


def hessian_condition_number(H: np.ndarray) -> float:
    """2-norm condition number of a symmetric Hessian (inf unless positive definite)."""
    ev = np.linalg.eigvalsh(0.5 * (H + H.T))
    return float(ev[-1] / ev[0]) if ev.size and ev[0] > 0 else (1.0 if not ev.size else np.inf)


def condense(d: QpDefinition, soft: bool = False, precondition: bool = False) -> CondensedQp:
    """Condense ``d`` (or its soft variant) into a :class:`CondensedQp`.

    With ``precondition`` the QP is posed in the variables ``z = R x`` (identity Hessian, see
    :func:`_precondition`) when the Cholesky factorisation of its Hessian is accurate;
    ``CondensedQp.x_from_z`` then maps a solution back and ``CondensedQp.hessian`` is 'identity'.
    Otherwise (or without ``precondition``) the QP keeps its general Hessian ('general').

    Raises ValueError if the objective is not quadratic with a constant Hessian, or a constraint is
    not affine in the decision variables; :class:`~toolbox.exceptions.ModelError` if the Hessian's
    condition number exceeds :data:`HESSIAN_CONDITION_LIMIT`.
    """
    n_decision = int(d.x.numel())
    if soft:
        d = _soften(d)
    x_from_z = None
    H_num = _constant_hessian(d)
    cond = hessian_condition_number(H_num)
    if not cond <= HESSIAN_CONDITION_LIMIT:
        raise ModelError(
            f"{d.name}: the QP Hessian's condition number {cond:.1e} exceeds {HESSIAN_CONDITION_LIMIT:.0e}, "
            "beyond which it is not positive definite in double precision; raise the jerk weight or "
            "lower the tracking weights"
        )
    hessian: Literal["identity", "general"] = "general"
    pre = _precondition(d, H_num) if precondition else None
    if pre is not None:
        d, x_from_z = pre
        H_num = np.eye(int(d.x.numel()))
        hessian = "identity"
    x, p = d.x, d.p
    n = int(x.numel())
    grad0 = ca.substitute(ca.gradient(d.objective, x), x, ca.DM.zeros(n))

    g_all = ca.vertcat(*[g.expr for g in d.constraints]) if d.constraints else ca.SX(0, 1)
    A = ca.jacobian(g_all, x)
    if ca.depends_on(A, x):
        raise ValueError(f"{d.name}: every constraint must be affine in the decision variables")
    g0 = ca.substitute(g_all, x, ca.DM.zeros(n))
    lb, has_lb = _side(d.constraints, "lb", -INF)
    ub, has_ub = _side(d.constraints, "ub", INF)
    is_eq = (
        np.concatenate(
            [np.full(g.size, g.lb is not None and g.ub is not None and g.lb is g.ub) for g in d.constraints]
        )
        if d.constraints
        else np.zeros(0, bool)
    )
    lba, uba = lb - g0, ub - g0
    lbx = d.lbx if d.lbx is not None else ca.SX(np.full((n, 1), -INF))
    ubx = d.ubx if d.ubx is not None else ca.SX(np.full((n, 1), INF))
    has_lbx = np.isfinite(np.array(ca.evalf(ca.substitute(lbx, p, ca.DM.zeros(p.numel())))).ravel())
    has_ubx = np.isfinite(np.array(ca.evalf(ca.substitute(ubx, p, ca.DM.zeros(p.numel())))).ravel())
    qp_data = ca.Function(
        f"{d.name}_qp_data",
        [p],
        [grad0, A, lba, uba, lbx, ubx],
        ["p"],
        ["q", "A", "lba", "uba", "lbx", "ubx"],
    )
    slices: dict[str, tuple[slice, tuple[int, ...]]] = {}
    parts, k = [], 0
    xo = d.x_decision if d.x_decision is not None else d.x
    for name, e in d.outputs.items():
        m = int(e.numel())
        slices[name] = (slice(k, k + m), (e.size1(), e.size2()) if e.size2() > 1 else (m,))
        parts.append(ca.vec(e))
        k += m
    outputs = ca.Function(f"{d.name}_outputs", [xo, p], [ca.vertcat(*parts)], ["x", "p"], ["traj"])
    if x_from_z is not None:
        n_decision = int(xo.numel())
    group_slices, r = {}, 0
    for g in d.constraints:
        group_slices[g.name] = slice(r, r + g.size)
        r += g.size
    return CondensedQp(
        name=d.name,
        H=H_num,
        qp_data=qp_data,
        outputs=outputs,
        output_slices=slices,
        has_lb=has_lb,
        has_ub=has_ub,
        is_equality=is_eq,
        has_lbx=has_lbx,
        has_ubx=has_ubx,
        n_x=n,
        n_p=int(p.numel()),
        n_g=int(g_all.numel()),
        n_decision=n_decision,
        group_slices=group_slices,
        A_sparsity=A.sparsity(),
        x_from_z=x_from_z,
        hessian=hessian,
        condition_number=cond,
    )
