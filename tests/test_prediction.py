"""Prediction layer: (8)–(14) against a step-by-step simulation, (16)–(21) against (7), (17), (18)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolbox.exceptions import ModelError
from toolbox.model.equations import tilt_relation_coefficients
from toolbox.model.prediction import (
    check_sampling_period,
    critical_period,
    prediction_matrices,
    tilt_prediction,
)

RNG = np.random.default_rng(3)


def _simulate(x0, jerks, T):
    """Exact integration of a piecewise-constant jerk, written out independently of (8)."""
    x = np.array(x0, float)
    out = []
    for j in jerks:
        p, v, a = x
        x = np.array([p + v * T + a * T**2 / 2 + j * T**3 / 6, v + a * T + j * T**2 / 2, a + j * T])
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize("N,T", [(16, 0.1), (5, 0.3), (30, 0.02)])
def test_prediction_matrices_match_simulation(N, T):
    pm = prediction_matrices(N, T)
    for _ in range(5):
        x0, jerks = RNG.normal(size=3), RNG.normal(size=N) * 10
        sim = _simulate(x0, jerks, T)
        assert np.allclose(pm.U_pos @ jerks + pm.S_pos @ x0, sim[:, 0], atol=1e-12)
        assert np.allclose(pm.U_vel @ jerks + pm.S_vel @ x0, sim[:, 1], atol=1e-12)
        assert np.allclose(pm.U_acc @ jerks + pm.S_acc @ x0, sim[:, 2], atol=1e-12)


def test_tilt_matrix_is_lower_triangular_with_diagonal_17(robot):
    P, d = robot.params, robot.axis("front").d
    T = 0.1
    tp = tilt_prediction(P, d, 16, T)
    assert np.allclose(np.triu(tp.M, 1), 0.0)
    expected = (P.m_b * P.l + P.m_c * P.h) * T**3 / 6 - (P.m_b * P.l**2 / P.g + P.m_c * P.h**2 / P.g) * T
    assert np.allclose(np.diag(tp.M), expected, rtol=1e-12)


def test_critical_period_18_zeroes_the_diagonal(robot):
    P = robot.params
    Tc = critical_period(P)
    a = P.m_b * P.l + P.m_c * P.h
    beta = P.m_b * P.l**2 / P.g + P.m_c * P.h**2 / P.g
    assert a * Tc**3 / 6 - beta * Tc == pytest.approx(0.0, abs=1e-14)
    # pepper_parameters.md: 0.63 s with the configured values (not the paper's 542 ms)
    assert Tc == pytest.approx(0.629, abs=0.001)


def test_sampling_period_near_critical_is_refused_with_T_crit_in_the_message(robot):
    P = robot.params
    Tc = critical_period(P)
    with pytest.raises(ModelError, match=f"T_crit = {Tc:.4f}"):
        check_sampling_period(P, 1.03 * Tc)
    check_sampling_period(P, 0.94 * Tc)  # outside the 5 % band: accepted
    with pytest.raises(ModelError):
        tilt_prediction(P, 0.09, 4, Tc)


def test_ill_conditioned_horizon_is_refused(robot):
    with pytest.raises(ModelError, match="ill-conditioned"):
        tilt_prediction(robot.params, 0.09, 40, 0.2, max_condition_number=1e9)


def test_predicted_tilt_19_21_satisfies_7_sample_by_sample(robot):
    """Ψ from (19) with random jerks: substituting Ψ, Ψ̈ and the CoM trajectories into (7) gives 0."""
    P, d, N, T = robot.params, robot.axis("front").d, 16, 0.1
    tp = tilt_prediction(P, d, N, T)
    co = tilt_relation_coefficients(P, d)
    pm = prediction_matrices(N, T)
    for _ in range(10):
        jb, jc = RNG.normal(size=N) * 5, RNG.normal(size=N) * 5
        b0, c0 = RNG.normal(size=3) * 0.1, RNG.normal(size=3) * 0.1
        psi0 = np.array([0.05, 0.5, 0.1])

        def q(k, jb=jb, jc=jc, b0=b0, c0=c0, psi0=psi0):
            return (
                tp.U_b[k] @ jb
                + tp.U_c[k] @ jc
                + tp.S_b[k] @ b0
                + tp.S_c[k] @ c0
                + tp.S_psi[k] @ psi0
                + tp.const[k]
            )

        Psi, Psi_dd = q("pos"), q("acc")
        B, Bdd = pm.U_pos @ jb + pm.S_pos @ b0, pm.U_acc @ jb + pm.S_acc @ b0
        C, Cdd = pm.U_pos @ jc + pm.S_pos @ c0, pm.U_acc @ jc + pm.S_acc @ c0
        res = (
            co.a * Psi
            - co.beta * Psi_dd
            - (co.kappa + co.k_b * B + co.k_c * C + co.k_bdd * Bdd + co.k_cdd * Cdd)
        )
        assert np.abs(res).max() < 1e-9
        # Ψ, Ψ̇, Ψ̈ are the triple integral of one jerk sequence (8)
        jpsi = np.linalg.solve(pm.U_acc, Psi_dd - pm.S_acc @ psi0)
        assert np.allclose(pm.U_pos @ jpsi + pm.S_pos @ psi0, Psi, atol=1e-9)
        assert np.allclose(pm.U_vel @ jpsi + pm.S_vel @ psi0, q("vel"), atol=1e-9)


def test_condition_number_grows_with_the_unstable_tilt_mode(robot):
    """tilt_qp_notes item 3: cond ≈ 2e3 at N=16, T=0.1 and ≈ 1e7 at N=32, T=0.1."""
    P, d = robot.params, robot.axis("front").d
    assert 1e3 < tilt_prediction(P, d, 16, 0.1).condition_number < 5e3
    assert 3e6 < tilt_prediction(P, d, 32, 0.1, max_condition_number=1e12).condition_number < 3e7
    assert math.isfinite(tilt_prediction(P, d, 16, 0.1).diagonal)
