"""The prediction layer shared by all MPCs: equations (8)–(21).

* :func:`jerk_integrator` is the third-order dynamics (8) as a CasADi Function;
* :class:`PredictionMatrices` are ``U_pos, U_vel, U_acc`` (N×N) and ``S_pos, S_vel, S_acc`` (N×3) of
  (9)–(14), *generated* from (8) by rolling it out symbolically over the horizon and differentiating
  (CasADi Jacobians), not typed in;
* :class:`TiltPrediction` is the lower-triangular system (16) with its diagonal (17), solved for the
  tilt jerks, which gives Ψ, Ψ̇, Ψ̈ as affine functions of the jerks of the two CoMs (19)–(21),
  including the constant term from ``(m_b + m_c) d`` that the paper's synthetic form drops;
* :func:`critical_period` is equation (18).

State vectors are ``[position, velocity, acceleration]`` of one axis; samples ``1..N`` are predicted
(sample 0 is the measured state). Units: SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from toolbox.exceptions import ModelError
from toolbox.model.equations import TiltRelationCoefficients, TwoMassParameters, tilt_relation_coefficients


def jerk_integrator(T: float) -> ca.Function:
    """Equation (8): ``x_k = A x_{k−1} + B j_{k−1}`` for ``x = [pos, vel, acc]`` and jerk ``j``."""
    x = ca.SX.sym("x", 3)
    j = ca.SX.sym("j")
    A = ca.DM([[1, T, T**2 / 2], [0, 1, T], [0, 0, 1]])
    B = ca.DM([T**3 / 6, T**2 / 2, T])
    return ca.Function("jerk_integrator", [x, j], [A @ x + B * j], ["x", "jerk"], ["x_next"])


@dataclass(frozen=True)
class PredictionMatrices:
    """Matrices of (9)–(11) for one axis: ``X = U @ jerks + S @ x0`` (rows are samples 1..N)."""

    N: int
    T: float
    U_pos: np.ndarray
    U_vel: np.ndarray
    U_acc: np.ndarray
    S_pos: np.ndarray
    S_vel: np.ndarray
    S_acc: np.ndarray


@lru_cache(maxsize=32)
def prediction_matrices(N: int, T: float) -> PredictionMatrices:
    """Roll out (8) over N samples with CasADi and take the Jacobians of the stacked states."""
    step = jerk_integrator(T)
    x0 = ca.SX.sym("x0", 3)
    jerks = ca.SX.sym("jerks", N)
    x = x0
    rows = []
    for k in range(N):
        x = step(x, jerks[k])
        rows.append(x.T)
    X = ca.vertcat(*rows)  # N × 3: pos, vel, acc
    f = ca.Function(
        "rollout_jac",
        [x0, jerks],
        [ca.jacobian(X[:, i], jerks) for i in range(3)] + [ca.jacobian(X[:, i], x0) for i in range(3)],
    )
    mats = [np.array(ca.DM(m).full()) for m in f(ca.DM.zeros(3), ca.DM.zeros(N))]
    return PredictionMatrices(N, T, *mats)


def critical_period(P: TwoMassParameters) -> float:
    """Equation (18): the sampling period at which the diagonal (17) of (16) vanishes, s."""
    return math.sqrt(6.0 * (P.m_b * P.l**2 / P.g + P.m_c * P.h**2 / P.g) / (P.m_b * P.l + P.m_c * P.h))


def check_sampling_period(P: TwoMassParameters, T: float, field: str = "sampling_period") -> None:
    """Refuse a sampling period within 5 % of the critical period (18)."""
    Tc = critical_period(P)
    if abs(T - Tc) <= 0.05 * Tc:
        raise ModelError(
            f"{field} = {T} s is within 5 % of the critical period T_crit = {Tc:.4f} s of equation (18); "
            f"choose T outside [{0.95 * Tc:.4f}, {1.05 * Tc:.4f}] s"
        )


TILT_CONDITION_LIMIT = 3e7
"""Largest condition number of the tilt matrix of (16) accepted whatever ``solver.max_condition_number``
says. Its inverse grows like e^{ωT} per sample (ω ≈ 3.9 s⁻¹), and the condensed tilt QP carries that
growth into its linear term (4e12 at N = 40, T = 0.1 s, for an optimal objective of 42): measured on a
falling state (``tests/test_conditioning.py``), DAQP and clarabel agree on the plan to 1e-5 rad up to
1.1e7 (N = 16, T = 0.2 s) and differ by 6e-2 rad at 4.5e8 (N = 40, T = 0.1 s)."""


@dataclass(frozen=True)
class TiltPrediction:
    """Tilt angle, rate and acceleration over the horizon as affine maps (19)–(21).

    For each of ``pos``, ``vel``, ``acc`` of ψ: ``Ψ = Ub @ B⃛ + Uc @ C⃛ + Sb @ b̂₀ + Sc @ ĉ₀ + Sψ @ ψ̂₀ + k``
    stored as ``U_b[q]``, ``U_c[q]``, ``S_b[q]``, ``S_c[q]``, ``S_psi[q]``, ``const[q]`` with q in
    {"pos", "vel", "acc"}. Positions are "bar" positions along the tilt direction. ``D[q]`` (N×N) maps
    a disturbance sequence δ₁..δ_N added to the right side of (7) at samples 1..N (kg·m: an external
    moment about the axis divided by g) to the same trajectory: ``Ψ += D[q] @ δ``.

    Attributes:
        M: the lower-triangular matrix of the left side of (16).
        diagonal: its constant diagonal (17).
        condition_number: 2-norm condition number of ``M``.
    """

    coefficients: TiltRelationCoefficients
    M: np.ndarray
    diagonal: float
    condition_number: float
    U_b: dict[str, np.ndarray]
    U_c: dict[str, np.ndarray]
    S_b: dict[str, np.ndarray]
    S_c: dict[str, np.ndarray]
    S_psi: dict[str, np.ndarray]
    const: dict[str, np.ndarray]
    D: dict[str, np.ndarray]


def tilt_prediction(
    P: TwoMassParameters, d: float, N: int, T: float, max_condition_number: float = 1e9
) -> TiltPrediction:
    """Build (16) from (7) and (12)–(14) and solve it for the tilt jerks (19)–(21).

    Raises :class:`ModelError` for T within 5 % of T_crit (18) or for a condition number of (16)
    above ``max_condition_number`` or above :data:`TILT_CONDITION_LIMIT`.
    """
    check_sampling_period(P, T)
    co = tilt_relation_coefficients(P, d)
    pm = prediction_matrices(N, T)
    # (16): (a Uψ − β Uψ̈) Ψ⃛ = κ + k_b B + k_c C + k_bdd B̈ + k_cdd C̈ − (a Sψ − β Sψ̈) ψ̂₀
    M = co.a * pm.U_pos - co.beta * pm.U_acc
    diagonal = float(M[0, 0])
    cond = float(np.linalg.cond(M))
    if not np.isfinite(cond) or cond > max_condition_number:
        raise ModelError(
            f"horizon = {N}, sampling_period = {T} s make the tilt matrix of (16) ill-conditioned "
            f"(condition number {cond:.2e} > solver.max_condition_number = {max_condition_number:.1e}); "
            "shorten the horizon N·T"
        )
    if cond > TILT_CONDITION_LIMIT:
        raise ModelError(
            f"horizon = {N}, sampling_period = {T} s make the tilt matrix of (16) ill-conditioned "
            f"(condition number {cond:.2e} > {TILT_CONDITION_LIMIT:.0e}, the limit of double precision for "
            "the tilt QP: beyond it two QP solvers no longer agree on the plan); shorten the horizon N·T"
        )
    Minv = np.linalg.solve(M, np.eye(N))
    # right side of (16) as maps from the jerks and initial states of b and c
    Rb_u = co.k_b * pm.U_pos + co.k_bdd * pm.U_acc
    Rc_u = co.k_c * pm.U_pos + co.k_cdd * pm.U_acc
    Rb_s = co.k_b * pm.S_pos + co.k_bdd * pm.S_acc
    Rc_s = co.k_c * pm.S_pos + co.k_cdd * pm.S_acc
    Rpsi_s = -(co.a * pm.S_pos - co.beta * pm.S_acc)
    r_const = co.kappa * np.ones(N)
    jerk_b, jerk_c = Minv @ Rb_u, Minv @ Rc_u
    jerk_sb, jerk_sc, jerk_spsi = Minv @ Rb_s, Minv @ Rc_s, Minv @ Rpsi_s
    jerk_const = Minv @ r_const
    U = {"pos": pm.U_pos, "vel": pm.U_vel, "acc": pm.U_acc}
    S = {"pos": pm.S_pos, "vel": pm.S_vel, "acc": pm.S_acc}
    return TiltPrediction(
        coefficients=co,
        M=M,
        diagonal=diagonal,
        condition_number=cond,
        U_b={q: U[q] @ jerk_b for q in U},
        U_c={q: U[q] @ jerk_c for q in U},
        S_b={q: U[q] @ jerk_sb for q in U},
        S_c={q: U[q] @ jerk_sc for q in U},
        S_psi={q: U[q] @ jerk_spsi + S[q] for q in U},
        const={q: U[q] @ jerk_const for q in U},
        D={q: U[q] @ Minv for q in U},
    )
