"""Impact estimators against independent computations: hand-derived closed forms of (29)–(31), a
numerical root of (29), and a forward integration of the two-mass pendulum derived here from
Newton–Euler (torque of gravity about the pivot) with a rotation built by Rodrigues' formula."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, minimize_scalar

from toolbox.control.impact import (
    ExactRotationImpactEstimator,
    ImpactPrediction,
    PaperImpactEstimator,
    make_impact_estimator,
    whole_body_com_height,
)
from toolbox.model.config import load_robot
from toolbox.model.equations import TwoMassParameters, tilt_relation_coefficients
from toolbox.model.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
G = 9.81


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot(load_robot(ROOT / "configs" / "robots" / "pepper.yaml"))


# --------------------------------------------------------------------------------------------------
# Paper estimator, (28)–(31)
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("l", [0.126, 0.40])
@pytest.mark.parametrize("psi_dot0", [0.05, 0.5, 2.0])
def test_paper_zero_angle_touches_down_at_minus_initial_rate(l: float, psi_dot0: float) -> None:
    # ψ0 = 0 in (30): Δ = ψ̇0² > 0, so (31) gives −ψ̇0 (a symmetric parabola (29)).
    pred = PaperImpactEstimator(l, 0.09, G).predict(0.0, psi_dot0)
    assert pred.touchdown
    assert pred.touchdown_rate == pytest.approx(-psi_dot0, rel=1e-12)


def test_paper_negative_delta_means_no_touchdown() -> None:
    l, d = 0.40, 0.09
    theta = math.atan(l / d)
    psi0 = 0.30  # beyond π/2 − atan(l/d) ≈ 0.221: the frozen acceleration pushes away
    est = PaperImpactEstimator(l, d, G)
    for psi_dot0 in (0.0, -0.1, -0.5):
        delta = psi_dot0**2 + 2 * G / l * math.cos(psi0 + theta) * psi0
        assert delta < 0.0  # by hand: 2·24.5·cos(1.649)·0.3 ≈ −1.16
        assert est.delta(psi0, psi_dot0) == pytest.approx(delta, rel=1e-12)
        assert est.predict(psi0, psi_dot0) == ImpactPrediction(False, None)


def test_paper_beyond_tip_angle_moving_away_never_comes_back_even_with_positive_delta() -> None:
    l, d = 0.40, 0.09
    theta = math.atan(l / d)
    est = PaperImpactEstimator(l, d, G)
    assert est.tip_over_angle == pytest.approx(math.pi / 2 - theta, rel=1e-12)
    psi0, psi_dot0 = 0.30, 2.0
    delta = psi_dot0**2 + 2 * G / l * math.cos(psi0 + theta) * psi0
    assert delta > 0.0
    assert not est.predict(psi0, psi_dot0).touchdown
    # exactly at the tip angle and moving away: the second clause of (30) as well
    assert not est.predict(math.pi / 2 - theta, 0.1).touchdown
    # beyond the tip angle but moving back fast enough: Δ > 0 and (31) applies
    pred = est.predict(psi0, -psi_dot0)
    assert pred.touchdown and pred.touchdown_rate == pytest.approx(-math.sqrt(delta), rel=1e-12)


def _psi29(t, psi0: float, psi_dot0: float, l: float, d: float):
    """(29) at the time(s) t, s."""
    return psi0 + psi_dot0 * t - G / (2 * l) * math.cos(psi0 + math.atan(l / d)) * t**2


@pytest.mark.parametrize("l", [0.126, 0.40])
def test_paper_rate_is_the_derivative_of_29_at_its_first_root(l: float) -> None:
    d = 0.09
    est = PaperImpactEstimator(l, d, G)
    rng = np.random.default_rng(7)
    grid = np.concatenate([[0.0], np.geomspace(1e-6, 1e4, 20000)])
    n_touch = n_none = 0
    for _ in range(60):
        psi0 = float(rng.uniform(1e-3, 0.7))
        psi_dot0 = float(rng.uniform(-3.0, 3.0))
        values = _psi29(grid, psi0, psi_dot0, l, d)
        below = np.nonzero(values <= 0.0)[0]
        pred = est.predict(psi0, psi_dot0)
        if below.size == 0:
            assert not pred.touchdown, (psi0, psi_dot0)
            n_none += 1
            continue
        k = int(below[0])
        t_td = brentq(_psi29, grid[k - 1], grid[k], args=(psi0, psi_dot0, l, d), xtol=1e-14, rtol=1e-14)
        h = 1e-6 * max(1.0, t_td)
        rate = (_psi29(t_td + h, psi0, psi_dot0, l, d) - _psi29(t_td - h, psi0, psi_dot0, l, d)) / (2 * h)
        assert pred.touchdown, (psi0, psi_dot0)
        assert pred.touchdown_rate == pytest.approx(rate, rel=1e-6, abs=1e-7)
        n_touch += 1
    assert n_touch > 10 and n_none > 3  # both branches exercised


def test_paper_acceleration_inconsistency_for_pepper(robot: Robot) -> None:
    P, d = robot.params, robot.axis("front").d
    # (28) at ψ = 0 with cos(atan x) = 1/√(1 + x²): −(g/l)·d/√(l² + d²)
    est = make_impact_estimator("paper", robot, "front")
    expected = -P.g / P.l * d / math.hypot(P.l, d)
    assert est.tilt_acceleration(0.0) == pytest.approx(expected, rel=1e-12)
    assert -46.0 < est.tilt_acceleration(0.0) < -44.0  # the −45 rad/s² of tilt_qp_notes item 7
    z_G = (P.m_b * P.l + P.m_c * P.h) / (P.m_b + P.m_c)
    assert whole_body_com_height(P) == pytest.approx(z_G, rel=1e-12)
    lumped = make_impact_estimator("paper", robot, "front", paper_l=z_G)
    assert lumped.l == z_G
    assert -5.6 < lumped.tilt_acceleration(0.0) < -5.0  # the −5.3 rad/s² of item 7


def test_paper_input_handling() -> None:
    est = PaperImpactEstimator(0.126, 0.09, G)
    assert est.predict(-1e-9, 0.3) == est.predict(0.0, 0.3)  # ψ ≥ 0 by definition
    with pytest.raises(ValueError):
        est.predict(float("nan"), 0.0)
    with pytest.raises(ValueError):
        PaperImpactEstimator(0.0, 0.09, G)


# --------------------------------------------------------------------------------------------------
# Exact-rotation estimator against an independent pendulum
# --------------------------------------------------------------------------------------------------


class Pendulum:
    """Two point masses rigidly rotated about the tilt axis (the world y axis through the pivot).

    Positions relative to the pivot in the (x, z) plane at ψ = 0: base (−d, l), upper body
    (offset − d, h). The rotation about +y by ψ (Rodrigues) moves +z toward +x (the tilt direction).
    Newton–Euler about the fixed pivot: I ψ̈ = ŷ · Σ r_i × (−m_i g ẑ), I = Σ m_i |r_i|².
    """

    def __init__(self, P: TwoMassParameters, d: float, offset: float = 0.0):
        self.m = np.array([P.m_b, P.m_c])
        self.r0 = np.array([[-d, 0.0, P.l], [offset - d, 0.0, P.h]])
        self.g = P.g
        self.inertia = float(np.sum(self.m * np.sum(self.r0**2, axis=1)))

    @staticmethod
    def rotation(psi: float) -> np.ndarray:
        k = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])  # skew(ŷ)
        return np.eye(3) + math.sin(psi) * k + (1 - math.cos(psi)) * k @ k

    def potential(self, psi: float) -> float:
        z = (self.r0 @ self.rotation(psi).T)[:, 2]
        return float(self.g * np.sum(self.m * z))

    def acceleration(self, psi: float) -> float:
        r = self.r0 @ self.rotation(psi).T
        torque = sum(
            np.cross(ri, np.array([0.0, 0.0, -mi * self.g])) for ri, mi in zip(r, self.m, strict=True)
        )
        return float(torque[1]) / self.inertia

    def simulate(self, psi0: float, psi_dot0: float, t_max: float = 20.0) -> float | None:
        """Touchdown rate, or None if ψ reaches 1.2 rad (over the top) first."""

        def touchdown(t, y):
            return y[0]

        touchdown.terminal, touchdown.direction = True, -1

        def over(t, y):
            return y[0] - 1.2

        over.terminal = True
        sol = solve_ivp(
            lambda t, y: [y[1], self.acceleration(y[0])],
            (0.0, t_max),
            [psi0, psi_dot0],
            events=[touchdown, over],
            rtol=1e-10,
            atol=1e-12,
        )
        if sol.t_events[0].size:
            return float(sol.y_events[0][0][1])
        if sol.t_events[1].size:
            return None
        raise AssertionError(f"neither touchdown nor tip-over within {t_max} s from {psi0, psi_dot0}")


@pytest.mark.parametrize("offset", [0.0, 0.03])
def test_exact_touchdown_rate_matches_integration(robot: Robot, offset: float) -> None:
    P, d = robot.params, robot.axis("front").d
    est = ExactRotationImpactEstimator(P, d, upper_body_offset=offset)
    pend = Pendulum(P, d, offset)
    rng = np.random.default_rng(3)
    seen = {True: 0, False: 0}
    for _ in range(12):
        psi0 = float(rng.uniform(0.0, 0.35))
        psi_dot0 = float(rng.uniform(-1.2, 1.2))
        expected = pend.simulate(psi0, psi_dot0)
        pred = est.predict(psi0, psi_dot0)
        assert pred.touchdown == (expected is not None), (psi0, psi_dot0)
        if expected is not None:
            assert pred.touchdown_rate == pytest.approx(expected, rel=1e-6, abs=1e-8)
        seen[pred.touchdown] += 1
    assert seen[True] >= 3 and seen[False] >= 3


def test_exact_top_angle_and_energy_threshold(robot: Robot) -> None:
    P, d = robot.params, robot.axis("front").d
    est = ExactRotationImpactEstimator(P, d)
    pend = Pendulum(P, d)
    # the top: numerical maximum of the independent potential, and the CoM above the axis
    top = minimize_scalar(
        lambda s: -pend.potential(s), bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-10}
    )
    z_G = (P.m_b * P.l + P.m_c * P.h) / (P.m_b + P.m_c)
    assert est.top_angle == pytest.approx(top.x, abs=1e-7)
    assert est.top_angle == pytest.approx(math.atan(d / z_G), rel=1e-12)
    assert est.potential(0.1) == pytest.approx(pend.potential(0.1), rel=1e-12)
    # separatrix rate from ψ0 = 0.1 computed from the independent potential
    psi0 = 0.1
    sep = math.sqrt(2 * (pend.potential(top.x) - pend.potential(psi0)) / pend.inertia)
    assert not est.predict(psi0, 1.02 * sep).touchdown
    assert pend.simulate(psi0, 1.02 * sep) is None
    below = est.predict(psi0, 0.98 * sep)
    assert below.touchdown
    assert below.touchdown_rate == pytest.approx(pend.simulate(psi0, 0.98 * sep), rel=1e-6)
    # beyond the top: at rest or moving away never comes back; moving back fast enough does
    beyond = top.x + 0.05
    assert not est.predict(beyond, 0.0).touchdown
    assert not est.predict(beyond, 0.3).touchdown
    back = -1.1 * math.sqrt(2 * (pend.potential(top.x) - pend.potential(beyond)) / pend.inertia)
    pred = est.predict(beyond, back)
    assert pred.touchdown and pred.touchdown_rate == pytest.approx(pend.simulate(beyond, back), rel=1e-6)
    assert not est.predict(beyond, 0.9 * back).touchdown
    assert pend.simulate(beyond, 0.9 * back) is None


def test_exact_gravity_acceleration_matches_pendulum_and_relation_7(robot: Robot) -> None:
    P = robot.params
    for name in ("front", "left"):
        d = robot.axis(name).d
        est = make_impact_estimator("exact_rotation", robot, name)
        pend = Pendulum(P, d)
        for psi in (0.0, 0.1, 0.3):
            assert est.tilt_acceleration(psi) == pytest.approx(pend.acceleration(psi), rel=1e-10)
        # (7) at ψ = 0 with the bar CoMs both at the base centre (c̄ = b̄ = 0, so the k_b b̄ + k_c c̄
        # term vanishes) and no bar accelerations: −β ψ̈ = κ, i.e. ψ̈ = −κ/β = −g M d / Σ m_i z̄_i².
        # The pendulum's pivot inertia also has the Σ m_i d² part, so it is ≈ 3 % smaller in magnitude.
        c = tilt_relation_coefficients(P, d)
        psi_dd_7 = (c.a * 0.0 - c.kappa - c.k_b * 0.0 - c.k_c * 0.0) / c.beta
        assert psi_dd_7 == pytest.approx(
            -P.g * (P.m_b + P.m_c) * d / (P.m_b * P.l**2 + P.m_c * P.h**2), rel=1e-12
        )
        acc = est.tilt_acceleration(0.0)
        assert acc == pytest.approx(psi_dd_7, rel=0.05)
        assert abs(acc) < abs(psi_dd_7)
    # tilt_qp_notes item 7, front axis, with that implementation's parameters (m_b 16.34, l 0.126,
    # m_c 12.34, h 0.762, d 0.090): −3.31 (two masses) and −3.41 rad/s² (relation (7))
    notes = ExactRotationImpactEstimator(TwoMassParameters(16.34, 0.126, 12.34, 0.762), 0.090)
    assert notes.tilt_acceleration(0.0) == pytest.approx(-3.31, abs=0.01)


def test_exact_on_the_ground() -> None:
    est = ExactRotationImpactEstimator(TwoMassParameters(16.0, 0.13, 12.0, 0.75), 0.09)
    assert est.predict(0.0, -0.4) == ImpactPrediction(True, -0.4)
    assert est.predict(0.0, 0.0) == ImpactPrediction(True, 0.0)


# --------------------------------------------------------------------------------------------------
# Factory
# --------------------------------------------------------------------------------------------------


def test_factory(robot: Robot) -> None:
    paper = make_impact_estimator("paper", robot, "left")
    assert isinstance(paper, PaperImpactEstimator)
    assert (paper.l, paper.d, paper.g) == (robot.params.l, robot.axis("left").d, robot.params.g)
    exact = make_impact_estimator("exact_rotation", robot, "right")
    assert isinstance(exact, ExactRotationImpactEstimator) and exact.d == robot.axis("right").d
    with pytest.raises(ValueError, match="paper") as info:
        make_impact_estimator("lumped", robot, "front")
    message = str(info.value)
    assert "exact_rotation" in message and "lumped" in message and "\n" not in message
    with pytest.raises(ValueError):
        make_impact_estimator("paper", robot, "back")


def test_prediction_invariants() -> None:
    with pytest.raises(ValueError):
        ImpactPrediction(True, 0.5)
    with pytest.raises(ValueError):
        ImpactPrediction(False, -0.5)
