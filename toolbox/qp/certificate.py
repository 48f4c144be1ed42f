"""An optimality certificate of a QP answer computed from the QP data alone (no second solver).

For the convex QP of :mod:`toolbox.qp.definition`

    minimise f(x) = ½ xᵀ H x + qᵀ x   s.t.  l ≤ C x ≤ u,   C = [A; I],  l = [lba; lbx],  u = [uba; ubx]

and a candidate ``x̂`` (a solver's answer), :func:`certify` checks

1. **primal feasibility**: the largest violation of ``l ≤ C x̂ ≤ u`` (constraint units);
2. **multipliers** ``λ_u, λ_l ≥ 0`` on the finite sides of the rows that are active at ``x̂`` (slack
   below the activity threshold), fitted to the stationarity condition
   ``H x̂ + q + Cᵀ(λ_u − λ_l) = 0`` by a non-negative least-squares fit (dual feasibility holds by
   construction; an equality row gets both sides, i.e. a free sign);
3. **complementarity** ``Σ λ_u (u − C x̂) + Σ λ_l (C x̂ − l)`` (only active rows carry multipliers);
4. the **objective gap** against the dual bound: by weak duality, for any ``λ ≥ 0`` the Lagrange dual
   ``g(λ) = min_x L(x, λ)`` is a lower bound of the optimal value ``f*``; writing
   ``s = H x̂ + q + Cᵀ(λ_u − λ_l)`` (the stationarity residual) it is exactly
   ``g(λ) = f(x̂) − complementarity − ½ sᵀ H⁻¹ s``. So ``f(x̂) − f* ≤ f(x̂) − g(λ) = gap``: a small gap
   proves ``x̂`` optimal to within ``gap`` in the objective, whatever solver produced it.

Tolerances (stated, scaled to the problem's size and magnitude; ε = 2.2e-16, n variables, m rows):

* feasibility: each side ``violation ≤ primal_tolerance · max(1, |bound|)``, default
  ``primal_tolerance`` 1e-6 (the ``solver.feasibility_check`` the controllers accept);
* activity threshold: a side is active when its slack is below the same tolerance times 1, 1e-2, 1e-4
  or 1e-6 (:data:`ACTIVITY_SHRINK`): each gives multipliers and a valid dual bound, the smallest gap is
  kept;
* gap: ``gap ≤ gap_tolerance · max(1, ρ) + r``, default ``gap_tolerance`` 1e-9, with
  ``ρ = ½ ∇f(x̂)ᵀ H⁻¹ ∇f(x̂) = f(x̂) − min_x f`` the objective's rise above its unconstrained minimum
  (a scale free of constants and of large linear terms: a condensed QP's ``f`` carries the linear term
  of the eliminated states, −5.9e10 for the tilt QP at N = 32, T = 0.1 s, whose objective with its
  constant is ≈ 40; when that objective is a sum of squares, ρ is below it, so the tolerance is
  relative to a lower bound of it) and ``r`` the rounding of the gap itself, with γ = 10 (n + m) ε:
  ``r = γ Σ λ (|C||x̂| + |bound|) + γ |s|ᵀ|H⁻¹ e| + ½ γ² eᵀH⁻¹e``, ``e = |H||x̂| + |q| + |C|ᵀλ``.
  The gap is summed directly (complementarity + ½ sᵀH⁻¹s), never as the difference of two objective
  values, so no cancellation enters it.

A point that is not optimal has ``gap ≥ f(x̂) − f*`` and is refused once that exceeds the tolerance;
a point outside the feasible set is refused on the violation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_triangular
from scipy.optimize import nnls

EPS = float(np.finfo(float).eps)
ACTIVITY_SHRINK = (1.0, 1e-2, 1e-4, 1e-6)
"""The activity thresholds tried, as fractions of the feasibility tolerance (the smallest gap is kept)."""


@dataclass(frozen=True)
class Certificate:
    """The outcome of :func:`certify` (objective in the QP's units, violations in constraint units).

    Attributes:
        ok: feasible and the gap within its tolerance.
        reason: why not (empty when ``ok``).
        objective: ``f(x̂)``.
        dual_bound: ``g(λ)``, a lower bound of the optimal value.
        gap: ``f(x̂) − g(λ)``.
        gap_tolerance: the gap accepted (see the module docstring).
        violation: largest constraint violation of ``x̂``.
        violation_ratio: largest violation of a side over its tolerance (≤ 1 when feasible).
        stationarity: ``max|s|`` of the fitted multipliers, relative to ``max|H x̂ + q|`` (or 1).
        complementarity: ``Σ λ·slack`` over the active rows.
        n_active: number of active sides carrying a multiplier.
        min_multiplier: smallest fitted multiplier (≥ 0 by construction; 0 when none is active).
    """

    ok: bool
    reason: str
    objective: float
    dual_bound: float
    gap: float
    gap_tolerance: float
    violation: float
    violation_ratio: float
    stationarity: float
    complementarity: float
    n_active: int
    min_multiplier: float


def certify(
    H: np.ndarray,
    q: np.ndarray,
    A: np.ndarray,
    lba: np.ndarray,
    uba: np.ndarray,
    lbx: np.ndarray,
    ubx: np.ndarray,
    x: np.ndarray,
    primal_tolerance: float = 1e-6,
    gap_tolerance: float = 1e-9,
) -> Certificate:
    """Certify ``x`` optimal for the QP ``(H, q, A, lba, uba, lbx, ubx)`` (see the module docstring).

    ``H`` must be symmetric positive definite (the QPs of this toolbox are: ``condense`` refuses any
    other); absent bounds are ±inf. Never raises on a bad point: the answer says what fails.
    """
    H = np.asarray(H, float)
    q, x = np.ravel(q).astype(float), np.ravel(x).astype(float)
    n = x.size
    A = np.asarray(A, float).reshape(-1, n)
    C = np.vstack([A, np.eye(n)])
    lo = np.concatenate([np.ravel(lba), np.ravel(lbx)]).astype(float)
    up = np.concatenate([np.ravel(uba), np.ravel(ubx)]).astype(float)
    m = C.shape[0]
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(H)) and np.all(np.isfinite(q))):
        return _refused("the point or the objective is not finite", n_active=0)
    Cx = C @ x
    # each side's tolerance relative to its own bound: primal_tolerance · max(1, |bound|)
    tol_lo = primal_tolerance * np.maximum(1.0, np.abs(np.where(np.isfinite(lo), lo, 0.0)))
    tol_up = primal_tolerance * np.maximum(1.0, np.abs(np.where(np.isfinite(up), up, 0.0)))
    slack_lo = np.where(np.isfinite(lo), Cx - lo, np.inf)  # ≥ 0 when feasible
    slack_up = np.where(np.isfinite(up), up - Cx, np.inf)
    violation = float(max(0.0, -slack_lo.min(initial=np.inf), -slack_up.min(initial=np.inf)))
    worst = float(max(0.0, (-slack_lo / tol_lo).max(initial=0.0), (-slack_up / tol_up).max(initial=0.0)))
    gx = H @ x + q
    f = float(0.5 * x @ H @ x + q @ x)
    try:
        factor = cho_factor(0.5 * (H + H.T))
    except np.linalg.LinAlgError:
        return _refused("the Hessian is not positive definite", n_active=0)
    # any λ ≥ 0 gives a valid bound: fit it on the sides active at several thresholds (a side whose slack
    # is within tolerance but that the solver left inactive would otherwise carry a spurious λ·slack)
    # and keep the smallest gap
    best = None
    for shrink in ACTIVITY_SHRINK:
        act_up = np.where(slack_up <= shrink * tol_up)[0]
        act_lo = np.where(slack_lo <= shrink * tol_lo)[0]
        # stationarity gx + C_upᵀ λ_u − C_loᵀ λ_l = 0 with λ ≥ 0: NNLS on unit-norm columns
        cols = np.hstack([C[act_up].T, -C[act_lo].T]) if act_up.size + act_lo.size else np.zeros((n, 0))
        if cols.shape[1]:
            norms = np.linalg.norm(cols, axis=0)
            norms[norms == 0] = 1.0
            mu, _ = nnls(cols / norms, -gx, maxiter=50 * max(cols.shape))
            lam = mu / norms
        else:
            lam = np.zeros(0)
        res = gx + cols @ lam
        comp_k = float(lam[: act_up.size] @ slack_up[act_up] + lam[act_up.size :] @ slack_lo[act_lo])
        gap_k = comp_k + 0.5 * float(res @ cho_solve(factor, res))  # = f − g(λ), summed directly
        if best is None or gap_k < best[0]:
            best = (gap_k, comp_k, act_up, act_lo, cols, lam, res)
    gap, comp, act_up, act_lo, cols, lam, s = best
    dual_bound = f - gap
    # scale: the objective's rise above its unconstrained minimum, ½ ∇fᵀ H⁻¹ ∇f (≥ 0, free of any
    # constant or large linear term; ≤ the objective with its constant when that is a sum of squares)
    rise = 0.5 * float(gx @ cho_solve(factor, gx))
    # rounding of the summed gap: slacks to γ (|C x̂| + |bound|) on the active rows, the residual to γ e
    gamma = 10.0 * (n + m) * EPS
    Cabs_x = np.abs(C) @ np.abs(x)
    bounds_act = np.concatenate([np.abs(up[act_up]), np.abs(lo[act_lo])])
    rows_act = np.concatenate([Cabs_x[act_up], Cabs_x[act_lo]])
    e = np.abs(H) @ np.abs(x) + np.abs(q) + np.abs(cols) @ lam
    He = cho_solve(factor, e)
    floor = gamma * float(lam @ (rows_act + bounds_act)) + gamma * float(np.abs(s) @ np.abs(He))
    floor += 0.5 * gamma**2 * float(e @ He)
    g_tol = gap_tolerance * max(1.0, rise) + floor
    stationarity = float(np.abs(s).max(initial=0.0)) / max(1.0, float(np.abs(gx).max(initial=0.0)))
    reason = ""
    if not worst <= 1.0:
        reason = (
            f"infeasible: a constraint is violated by {violation:.1e} (tolerance {primal_tolerance:.0e} "
            "· max(1, |bound|))"
        )
    elif not gap <= g_tol:
        reason = f"not optimal: objective gap to the dual bound {gap:.1e} (tolerance {g_tol:.1e})"
    return Certificate(
        ok=not reason,
        reason=reason,
        objective=f,
        dual_bound=float(dual_bound),
        gap=float(gap),
        gap_tolerance=float(g_tol),
        violation=violation,
        violation_ratio=worst,
        stationarity=stationarity,
        complementarity=comp,
        n_active=int(lam.size),
        min_multiplier=float(lam.min(initial=0.0)),
    )


def _refused(reason: str, n_active: int) -> Certificate:
    nan = float("nan")
    return Certificate(False, reason, nan, nan, nan, nan, nan, nan, nan, nan, n_active, nan)


def certify_condensed(qp, p: np.ndarray, x: np.ndarray, **tolerances: float) -> Certificate:
    """:func:`certify` on a :class:`~toolbox.qp.definition.CondensedQp` at the parameters ``p``.

    ``x`` is an answer as the backends return it (``QpResult.x``: the original variables, slacks
    included for a soft QP); for the identity-Hessian form it is mapped back to the QP's own variables
    ``z = R x`` by a triangular solve with ``x_from_z = R⁻¹`` (upper triangular).
    """
    x = np.ravel(x).astype(float)
    if qp.x_from_z is not None:
        x = solve_triangular(qp.x_from_z, x, lower=False)
    q, A, lba, uba, lbx, ubx = (v.full() for v in qp.qp_data(p))
    return certify(qp.H, q, A, lba, uba, lbx, ubx, x, **tolerances)
