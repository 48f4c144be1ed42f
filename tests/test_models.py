"""The chain of models (1) → (2), (3) → (4), (5) + (6) → (7), checked numerically with CasADi."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from toolbox.model import equations as models

RNG = np.random.default_rng(7)


def _params(robot):
    return robot.params


def test_linear_cop_2_is_general_cop_1_under_the_stated_assumptions(robot):
    P = _params(robot)
    for _ in range(50):
        bxy, cxy = RNG.uniform(-1, 1, 2), RNG.uniform(-1, 1, 2)
        bdd, cdd = RNG.uniform(-3, 3, 2), RNG.uniform(-3, 3, 2)
        # assumptions of section II: b^z = l, c^z = h, no vertical acceleration, no angular momentum
        b = np.r_[bxy, P.l]
        c = np.r_[cxy, P.h]
        p1 = np.array(models.cop_general(P, b, c, np.r_[bdd, 0], np.r_[cdd, 0], np.zeros(3))).ravel()
        p2 = np.array(models.cop_linear(P, bxy, cxy, bdd, cdd), float).ravel()
        assert np.allclose(p1, p2, atol=1e-12)


def test_general_cop_1_differs_when_the_assumptions_do_not_hold(robot):
    """Vertical acceleration and angular momentum move the CoP: (1) keeps them, (2) does not."""
    P = _params(robot)
    b, c = np.array([0.0, 0, P.l]), np.array([0.05, 0, P.h])
    base = np.array(models.cop_general(P, b, c, np.zeros(3), np.zeros(3), np.zeros(3))).ravel()
    with_L = np.array(models.cop_general(P, b, c, np.zeros(3), np.zeros(3), np.array([0, 2.0, 0]))).ravel()
    # moment balance about the CoP: L̇_y = −(p_x − x̄)·M·g  ⇒  Δp_x = −L̇_y / (M g)
    assert with_L[0] - base[0] == pytest.approx(-2.0 / (P.total_mass * P.g), rel=1e-12)


def test_residual_of_1_vanishes_at_the_cop_it_defines(robot):
    P = _params(robot)
    b, c = np.r_[RNG.uniform(-1, 1, 2), 0.2], np.r_[RNG.uniform(-1, 1, 2), 0.7]
    bdd, cdd, L = RNG.uniform(-2, 2, 3), RNG.uniform(-2, 2, 3), RNG.uniform(-1, 1, 3)
    p = np.array(models.cop_general(P, b, c, bdd, cdd, L)).ravel()
    r = np.array(models.cop_moment_residual(P, np.r_[p, 0], b, c, bdd, cdd, L)).ravel()
    assert np.allclose(r[:2], 0, atol=1e-12)


def test_rotation_4_is_the_first_order_expansion_of_3():
    psi, xb, zb, px = ca.SX.sym("psi"), ca.SX.sym("xb"), ca.SX.sym("zb"), ca.SX.sym("px")
    x3, z3 = models.tilt_rotation(xb, zb, px, psi)
    x4, z4 = models.tilt_rotation_linear(xb, zb, psi)
    f = ca.Function(
        "f",
        [psi, xb, zb, px],
        [
            x3,
            ca.jacobian(x3, psi),
            z3,
            ca.jacobian(z3, psi),
            x4,
            ca.jacobian(x4, psi),
            z4,
            ca.jacobian(z4, psi),
        ],
    )
    for _ in range(20):
        xb_, zb_, px_ = RNG.uniform(-0.3, 0.3), RNG.uniform(0.05, 1.0), RNG.uniform(-0.3, 0.3)
        x3_0, dx3, z3_0, dz3, x4_0, dx4, z4_0, dz4 = (float(v) for v in f(0.0, xb_, zb_, px_))
        # horizontal: same value and same first derivative at ψ = 0
        assert x4_0 == pytest.approx(x3_0, abs=1e-14) and dx4 == pytest.approx(dx3, abs=1e-14)
        # vertical: same value; (4) drops the first-order height change −(x̄ − p^x)ψ on purpose
        assert z4_0 == pytest.approx(z3_0, abs=1e-14)
        assert dz3 == pytest.approx(-(xb_ - px_), abs=1e-14) and dz4 == 0.0


def test_tilt_relation_7_follows_from_5_and_6(robot):
    P = _params(robot)
    d = robot.axis("front").d
    for _ in range(50):
        bb, cb, bdd, cdd, psi, psidd = RNG.uniform(-1, 1, 6)
        # choose ψ̈ so that the CoP of (5) lies on the tilt axis (6): (5) is affine in ψ̈
        p_at = [float(models.cop_tilt_linear(P, bb, cb, bdd, cdd, psi, s)) for s in (0.0, 1.0)]
        target = float(models.cop_on_tilt_axis(bb, d))
        psidd = (target - p_at[0]) / (p_at[1] - p_at[0])
        r = float(models.tilt_relation_residual(P, d, bb, cb, bdd, cdd, psi, psidd))
        assert abs(r) < 1e-11
        # and off the axis (6 violated) the residual of (7) is M·(p − b̄ − d), not zero
        p_off = float(models.cop_tilt_linear(P, bb, cb, bdd, cdd, psi, psidd + 0.5))
        r_off = float(models.tilt_relation_residual(P, d, bb, cb, bdd, cdd, psi, psidd + 0.5))
        assert r_off == pytest.approx(P.total_mass * (p_off - target), rel=1e-9)


def test_tilt_relation_coefficients_reproduce_the_residual(robot):
    P = _params(robot)
    d = robot.axis("left").d
    co = models.tilt_relation_coefficients(P, d)
    for _ in range(20):
        bb, cb, bdd, cdd, psi, psidd = RNG.uniform(-1, 1, 6)
        lhs = co.a * psi - co.beta * psidd
        rhs = co.kappa + co.k_b * bb + co.k_c * cb + co.k_bdd * bdd + co.k_cdd * cdd
        assert lhs - rhs == pytest.approx(
            float(models.tilt_relation_residual(P, d, bb, cb, bdd, cdd, psi, psidd)), abs=1e-12
        )


def test_gravity_only_tilt_acceleration_of_7_matches_the_reference_value():
    """tilt_qp_notes item 7: at ψ = 0, CoMs still, (7) gives ψ̈ ≈ −3.41 rad/s² with the parameters of
    that independent implementation (m_b 16.34, l 0.126, m_c 12.34, h 0.762, d 0.090)."""
    co = models.tilt_relation_coefficients(models.TwoMassParameters(16.34, 0.126, 12.34, 0.762), 0.090)
    psidd = -co.kappa / co.beta  # a·0 − β ψ̈ = κ
    assert psidd == pytest.approx(-3.41, abs=0.01)
