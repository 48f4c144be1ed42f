"""The optimality certificate of :mod:`toolbox.qp.certificate`: it accepts known optima (a QP solved in
closed form, a landing MPC QP solved by DAQP and by clarabel) and refuses a feasible point that is not
optimal and an infeasible one; its gap bounds the true suboptimality."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.mpc.solve_mpc import build_mpc
from toolbox.mpc.state import pack_parameters
from toolbox.qp.certificate import certify, certify_condensed

from .test_conditioning import _state, variant

INF = np.inf

# minimise ½ (x₁² + 2 x₂²)  s.t.  x₁ + x₂ ≥ 1,  x₂ ≤ 5,  −10 ≤ x ≤ 10
# KKT: x = λ H⁻¹ (1, 1) with x₁ + x₂ = 1 → λ = 2/3, x* = (2/3, 1/3), f* = 1/3
H = np.diag([1.0, 2.0])
Q = np.zeros(2)
A = np.array([[1.0, 1.0], [0.0, 1.0]])
LBA, UBA = np.array([1.0, -INF]), np.array([INF, 5.0])
LBX, UBX = np.full(2, -10.0), np.full(2, 10.0)
X_STAR, F_STAR = np.array([2 / 3, 1 / 3]), 1 / 3


def _closed(x: np.ndarray, **tol):
    return certify(H, Q, A, LBA, UBA, LBX, UBX, x, **tol)


def _f(x: np.ndarray) -> float:
    return float(0.5 * x @ H @ x + Q @ x)


def test_closed_form_optimum_is_accepted_with_its_dual_bound():
    cert = _closed(X_STAR)
    assert cert.ok, cert
    assert cert.objective == pytest.approx(F_STAR, abs=1e-15)
    assert cert.dual_bound == pytest.approx(F_STAR, abs=1e-14)  # strong duality, λ = 2/3 fitted
    assert cert.n_active == 1 and cert.violation == 0.0


@pytest.mark.parametrize("t", [1e-3, 0.1, 1.0])
def test_feasible_point_that_is_not_optimal_is_refused_and_its_gap_bounds_the_loss(t):
    x = X_STAR + t * np.array([1.0, -1.0]) / np.sqrt(2)  # along the active constraint: stays feasible
    cert = _closed(x)
    loss = _f(x) - F_STAR  # the closed form's suboptimality, > 0
    assert not cert.ok and cert.reason.startswith("not optimal"), cert
    assert cert.violation <= 1e-15
    assert cert.gap >= loss * (1 - 1e-12)  # weak duality: the gap is never below the true loss


def test_a_tiny_suboptimality_within_the_stated_tolerance_is_accepted():
    x = X_STAR + 1e-6 * np.array([1.0, -1.0]) / np.sqrt(2)  # loss 7.5e-13 < gap tolerance 1e-9
    assert _closed(x).ok


@pytest.mark.parametrize(
    "x,why",
    [
        (0.9 * X_STAR, "x₁ + x₂ = 0.9 < 1"),
        (np.array([0.0, 11.0]), "x₂ above both of its upper bounds"),
    ],
)
def test_infeasible_point_is_refused(x, why):
    cert = _closed(x)
    assert not cert.ok and cert.reason.startswith("infeasible"), (why, cert)
    assert cert.violation == pytest.approx(max(1 - x.sum(), x[1] - 5.0, 0.0))


def test_non_finite_point_is_refused_without_raising():
    assert not _closed(np.array([np.nan, 0.0])).ok


def test_random_feasible_points_never_get_a_gap_below_their_loss():
    """A strictly convex box QP with a closed-form optimum (H diagonal: x* = clip(−q/h, lo, up))."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        h, q = rng.uniform(0.1, 10.0, 6), rng.normal(0, 5, 6)
        lo, up = -rng.uniform(0, 1, 6), rng.uniform(0, 1, 6)
        x_star = np.clip(-q / h, lo, up)
        Hd = np.diag(h)

        def f(x, Hd=Hd, q=q):
            return 0.5 * x @ Hd @ x + q @ x

        empty = np.zeros((0, 6))
        assert certify(Hd, q, empty, [], [], lo, up, x_star).ok
        x = rng.uniform(lo, up)
        cert = certify(Hd, q, empty, [], [], lo, up, x)
        assert cert.gap >= f(x) - f(x_star) - 1e-12
        assert cert.ok == (cert.gap <= cert.gap_tolerance)


@pytest.fixture(scope="module")
def landing(robot, controller):
    ctrl = variant(controller, 16, 0.1)
    state, refs = _state("landing")
    mpcs = {
        b: build_mpc(robot, ctrl, "landing", "front", b, precondition=False) for b in ("daqp", "clarabel")
    }
    p = pack_parameters(state, refs, np.empty(mpcs["daqp"].hard.n_p))
    return mpcs, p


def test_landing_qp_answers_of_two_solvers_are_accepted(landing):
    mpcs, p = landing
    qp = mpcs["daqp"].hard
    for name, mpc in mpcs.items():
        result = mpc.backends[0].solve(p)
        assert result.success, (name, result.status)
        cert = certify_condensed(qp, p, result.x)  # both answers on the same QP data
        assert cert.ok, (name, cert)
        assert cert.n_active > 0


def test_landing_qp_midpoint_with_another_feasible_point_is_refused(robot, controller, landing):
    """Another design with the same constraints (a jerk weight 100 times larger) has an optimum y that is
    feasible here; the midpoint of y and the optimum x* is feasible (convexity) and worse than x*."""
    mpcs, p = landing
    qp = mpcs["daqp"].hard
    x_star = mpcs["daqp"].backends[0].solve(p).x
    other = build_mpc(
        robot, variant(controller, 16, 0.1, ("landing", "jerk"), 100.0), "landing", "front", "daqp",
        precondition=False,
    )
    y = other.backends[0].solve(p).x
    mid = 0.5 * (x_star + y)
    q = qp.qp_data(p)[0].full().ravel()

    def f(x):
        return float(0.5 * x @ qp.H @ x + q @ x)

    cert = certify_condensed(qp, p, mid)
    assert cert.violation_ratio <= 1.0
    assert f(mid) - f(x_star) > 10 * cert.gap_tolerance  # a real loss, measured independently
    assert not cert.ok and cert.reason.startswith("not optimal"), cert
    assert cert.gap >= f(mid) - f(x_star) - cert.gap_tolerance
    shifted = x_star.copy()
    shifted[:] += 1.0  # every jerk 1 m/s³ larger: the velocity bounds break along the horizon
    bad = certify_condensed(qp, p, shifted)
    assert not bad.ok and bad.reason.startswith("infeasible"), bad
