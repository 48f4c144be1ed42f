"""The nonlinear tilt MPC (toolbox.mpc.tilt_nonlinear) against independent computations.

The reference dynamics here are written from first principles, independently of toolbox.model.equations: two
point masses rotated by (3) about a pivot line on the ground that moves with the base, whose moment
balance about the pivot gives ψ̈ in closed form (:func:`exact_psi_dd`); trajectories come from
scipy's solve_ivp (DOP853, tight tolerances) with the CoM jerks piecewise constant.

Run with ``-s`` to see the measured prediction differences between the linear and nonlinear models.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from toolbox.exceptions import ConfigError
from toolbox.model.config import parse_controller
from toolbox.model.equations import tilt_dynamics_along_direction, tilt_relation_coefficients
from toolbox.model.prediction import tilt_prediction
from toolbox.mpc import tilt_nonlinear
from toolbox.mpc.solve_mpc import build_mpc
from toolbox.mpc.state import MpcState, pack_parameters
from toolbox.mpc.tilt_nonlinear import NonlinearTiltMpc, build_nonlinear_tilt_mpc, kkt_residuals

from .conftest import CONTROLLER_YAML, SCENARIOS

AXIS = "front"  # its normal is the base x axis: with yaw 0 the tilt frame is the world frame


# --------------------------------------------------------------------------------------------------
# Independent reference model
# --------------------------------------------------------------------------------------------------


def exact_psi_dd(P, d, b_dd, o, o_d, o_dd, psi, psi_d):
    """ψ̈ (rad/s²) of the two point masses pivoting about the edge at ``b̄ + d`` (tilt frame, no push).

    A point with bar coordinates ``(a, z̄)`` relative to the pivot (``a = x̄ − p``) is at
    ``X = a cos ψ + z̄ sin ψ``, ``Z = z̄ cos ψ − a sin ψ`` (3); its world acceleration is
    ``(b̄̈ + Ẍ, Z̈)`` because the pivot moves with the base. The contact forces have no moment about the
    pivot line: ``Σ m [X (Z̈ + g) − Z (b̄̈ + Ẍ)] = 0``, affine in ψ̈ with coefficient ``−Σ m (a² + z̄²)``.
    Base: ``a = −d``, ``z̄ = l``; upper body: ``a = o − d`` (``o = c̄ − b̄``), ``z̄ = h``.
    """
    s, c = math.sin(psi), math.cos(psi)
    num = den = 0.0
    for m, a, a_d, a_dd, zb in ((P.m_b, -d, 0.0, 0.0, P.l), (P.m_c, o - d, o_d, o_dd, P.h)):
        X, Z = a * c + zb * s, zb * c - a * s
        X_dd = a_dd * c - 2 * a_d * psi_d * s - psi_d**2 * X  # without the ψ̈ terms
        Z_dd = -a_dd * s - 2 * a_d * psi_d * c - psi_d**2 * Z
        num += m * (X * (Z_dd + P.g) - Z * (b_dd + X_dd))
        den += m * (a * a + zb * zb)
    return num / den


def cubic(x0, jerk, t):
    """(pos, vel, acc) after ``t`` s of constant ``jerk`` from ``x0``."""
    p, v, a = x0
    return np.array([p + v * t + a * t * t / 2 + jerk * t**3 / 6, v + a * t + jerk * t * t / 2, a + jerk * t])


def sample_states(x0, jerks, T):
    xs = [np.asarray(x0, float)]
    for j in jerks:
        xs.append(cubic(xs[-1], j, T))
    return xs


def integrate(accel, b0, c0, jb, jc, z0, T, delta=0.0):
    """(ψ, ψ̇) at samples 1..N by solve_ivp of ``ψ̈ = accel(b̄̈, o, ȯ, ö, ψ, ψ̇)`` (+ ``δ (1 − t/T)`` over
    the first sample), sample by sample; also the CoM states at the samples."""
    bs, cs = sample_states(b0, jb, T), sample_states(c0, jc, T)
    z, out = np.asarray(z0, float), []
    for k in range(len(jb)):

        def rhs(t, y, k=k):
            b, c = cubic(bs[k], jb[k], t), cubic(cs[k], jc[k], t)
            extra = delta * (1 - t / T) if k == 0 else 0.0
            return [y[1], accel(b[2], c[0] - b[0], c[1] - b[1], c[2] - b[2], y[0], y[1]) + extra]

        z = solve_ivp(rhs, (0.0, T), z, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        out.append(z.copy())
    return np.array(out), bs, cs


def tilt_state(b_x, c_x, psi):
    """A state with motion along the front axis' normal only (world x), yaw 0."""
    b, c = np.zeros((2, 3)), np.zeros((2, 3))
    b[0], c[0] = b_x, c_x
    return MpcState(b=b, c=c, psi=psi)


def controller_with(tilt_overrides: dict):
    data = yaml.safe_load(CONTROLLER_YAML.read_text())
    data["tilt"].update(tilt_overrides)
    return parse_controller(data)


@pytest.fixture(scope="module")
def nonlinear(robot, controller):
    """The nonlinear tilt MPC with the shipped options (real-time iteration)."""
    return NonlinearTiltMpc(robot, controller, AXIS)


@pytest.fixture(scope="module")
def linear(robot, controller):
    return build_mpc(robot, controller, "tilt", AXIS)


def linear_psi(mpc, state, jerks):
    """The linear tilt MPC's predicted Ψ for fixed ``jerks`` (its own output Function)."""
    traj = mpc.hard.outputs(jerks, pack_parameters(state)).full().ravel()
    return traj[mpc.hard.output_slices["psi"][0]]


# --------------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------------


def test_independent_dynamics_agree_with_the_model(robot):
    """The hand-derived ψ̈ equals models.tilt_dynamics_along_direction (⇒ tilt_dynamics_exact) to
    rounding, at random states up to ψ = 0.4 rad; at rest upright it is −3.3 rad/s² (notes item 7)."""
    P, d = robot.params, robot.axis(AXIS).d
    rng = np.random.default_rng(0)
    for _ in range(50):
        v = rng.uniform(-1, 1, 8) * [1.0, 1.0, 3.0, 0.1, 0.5, 3.0, 0.4, 2.0]
        model = float(tilt_dynamics_along_direction(P, d, *v)[0])
        assert model == pytest.approx(exact_psi_dd(P, d, v[2], v[3], v[4], v[5], v[6], v[7]), abs=1e-12)
    assert -3.5 < exact_psi_dd(P, d, 0, 0, 0, 0, 0, 0) < -3.1


def test_predicted_tilt_equals_an_independent_integration_of_the_exact_dynamics(robot, nonlinear):
    """Plan's Ψ, Ψ̇, Ψ̈ = solve_ivp of the exact dynamics driven by the optimal jerks, from a falling
    state whose measured ψ̈₀ is 1.5 rad/s² above the model's (the fading δ over the first sample).

    RK4 with 2 sub-steps: ~1e-6 rad over the first samples, growing with the unstable mode e^{ωt}
    (ω ≈ 3.9 s⁻¹) to ~1e-3 rad at the end of the 1.6 s horizon; 4 sub-steps are 16× closer.
    """
    P, d = robot.params, robot.axis(AXIS).d
    b0, c0, z0 = np.array([0.0, 0.2, 0.5]), np.array([0.02, 0.3, -0.4]), np.array([0.15, 0.8])
    delta = 1.5
    psi_dd0 = exact_psi_dd(P, d, b0[2], c0[0] - b0[0], c0[1] - b0[1], c0[2] - b0[2], *z0) + delta
    nonlinear.reset()
    plan = nonlinear.solve(tilt_state(b0, c0, [z0[0], z0[1], psi_dd0]))
    assert plan.fallback == "none" and plan.status == "optimal"
    tr = plan.trajectories

    def accel(*a):
        return exact_psi_dd(P, d, *a)

    ref, bs, cs = integrate(accel, b0, c0, tr["jerk_b"], tr["jerk_c"], z0, nonlinear.T, delta)
    err = np.abs(tr["psi"] - ref[:, 0])
    t = nonlinear.T * np.arange(1, nonlinear.N + 1)
    assert np.all(err <= 2e-5 * np.exp(3.9 * t)), err
    assert np.all(np.abs(tr["psi_dot"] - ref[:, 1]) <= 1e-4 * np.exp(3.9 * t))
    acc = [
        exact_psi_dd(P, d, b[2], c[0] - b[0], c[1] - b[1], c[2] - b[2], psi, psid)
        for b, c, psi, psid in zip(bs[1:], cs[1:], tr["psi"], tr["psi_dot"], strict=True)
    ]
    assert np.allclose(tr["psi_ddot"], acc, atol=1e-9)
    # the CoMs follow the jerk integrator (8) exactly
    assert np.allclose(tr["b_vel"], [b[1] for b in bs[1:]], atol=1e-12)
    assert np.allclose(tr["c_pos"], [c[0] for c in cs[1:]], atol=1e-12)
    # RK4 converges at fourth order: 4 sub-steps per sample are ≥ 10× closer
    fine = NonlinearTiltMpc(robot, controller_with({"nonlinear": {"integration_steps": 4}}), AXIS)
    tr4, _ = fine.simulate(plan.decision, pack_parameters(tilt_state(b0, c0, [z0[0], z0[1], psi_dd0])))
    assert np.max(np.abs(tr4["psi"] - ref[:, 0])) < np.max(err) / 10


def test_at_small_tilts_the_prediction_converges_quadratically_to_the_linearised_exact_model(
    robot, controller, nonlinear, linear
):
    """States and jerks scaled by s about the balance point (CoM over the axis, at rest, ψ = 0, where
    both models are in equilibrium), the same fixed jerks for both MPCs.

    * against the linearisation of the exact model (independent: finite differences of
      :func:`exact_psi_dd`, integrated by solve_ivp), the nonlinear prediction's difference shrinks at
      least quadratically (its nonlinearity is O(s²));
    * against the linear tilt MPC the difference is of first order: (4) drops the height change
      (x̄ − p)ψ, i.e. the inertia Σ m (x̄ − p)² ψ̈ about the pivot (≈ 4 % of the total for Pepper), and
      (15) holds only at the samples. The relative difference tends to a constant, printed here.
    """
    P, d, T, N = robot.params, robot.axis(AXIS).d, controller.sampling_period, controller.horizon
    o_eq = P.total_mass * d / P.m_c  # c̄ − b̄ putting the CoM over the axis
    co = tilt_relation_coefficients(P, d)
    db, dc, dz = np.array([0.0, 0.01, 0.03]), np.array([0.001, 0.015, -0.02]), np.array([0.005, 0.03])
    # fixed jerks: the unconstrained optimum of the linear model (19)–(24) for the s = 1 state
    tp = tilt_prediction(P, d, N, T)
    w = controller.tilt.weights
    x0_lin = dict(b=db, c=dc + [o_eq, 0, 0], psi=np.append(dz, 0.0))
    rows, rhs = [], []
    for q, wq in (("pos", w.tilt_angle), ("vel", w.tilt_rate)):
        A = np.hstack([tp.U_b[q], tp.U_c[q]])
        free = tp.S_b[q] @ x0_lin["b"] + tp.S_c[q] @ x0_lin["c"] + tp.S_psi[q] @ x0_lin["psi"] + tp.const[q]
        rows.append(math.sqrt(wq) * A)
        rhs.append(-math.sqrt(wq) * free)
    rows.append(math.sqrt(w.jerk) * np.eye(2 * N))
    rhs.append(np.zeros(2 * N))
    J1 = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]

    # the linearisation of the exact model at the balance point, by central differences
    eq = np.array([0.0, o_eq, 0.0, 0.0, 0.0, 0.0])
    grad = []
    for i in range(6):
        e = np.zeros(6)
        e[i] = 1e-6
        grad.append((exact_psi_dd(P, d, *(eq + e)) - exact_psi_dd(P, d, *(eq - e))) / 2e-6)
    grad = np.array(grad)

    def linearised(b_dd, o, o_d, o_dd, psi, psi_d):
        return float(grad @ (np.array([b_dd, o, o_d, o_dd, psi, psi_d]) - eq))

    def states(s):
        b_x, c_x = s * db, s * dc + [o_eq, 0, 0]
        z = s * dz
        psi_dd_exact = exact_psi_dd(P, d, b_x[2], c_x[0] - b_x[0], c_x[1] - b_x[1], c_x[2] - b_x[2], *z)
        rhs7 = co.kappa + co.k_b * b_x[0] + co.k_c * c_x[0] + co.k_bdd * b_x[2] + co.k_cdd * c_x[2]
        psi_dd_7 = (co.a * z[0] - rhs7) / co.beta  # consistent with (7)
        return b_x, c_x, z, psi_dd_exact, psi_dd_7

    scales = [1.0, 0.5, 0.25, 0.125, 0.0625]
    e_lin_model, e_paper = [], []
    for s in scales:
        b_x, c_x, z, pdd_exact, pdd_7 = states(s)
        J = s * J1
        nl = nonlinear.simulate(J, pack_parameters(tilt_state(b_x, c_x, [*z, pdd_exact])))[0]["psi"]
        ref, _, _ = integrate(linearised, b_x, c_x, J[:N], J[N:], z, T)
        lin = linear_psi(linear, tilt_state(b_x, c_x, [*z, pdd_7]), J)
        e_lin_model.append(np.max(np.abs(nl - ref[:, 0])))
        e_paper.append(np.max(np.abs(nl - lin)) / np.max(np.abs(lin)))
        early = np.max(np.abs(nl - lin)[:5]) / np.max(np.abs(lin[:5]))
        print(
            f"s = {s:6.4f}: max|Ψ| {np.max(np.abs(nl)):.2e} rad; nonlinear − linearised exact "
            f"{e_lin_model[-1]:.2e} rad; nonlinear vs linear MPC (7): {100 * e_paper[-1]:.2f} % of max|Ψ| "
            f"over 1.6 s, {100 * early:.2f} % over 0.5 s"
        )
    ratios = np.array(e_lin_model[:-1]) / np.array(e_lin_model[1:])
    assert np.all(ratios >= 3.5), ratios  # at least quadratic: ×4 per halving
    assert e_lin_model[-1] < 1e-3 * np.max(np.abs(nl))
    # against (7): a first-order difference, the same fraction of Ψ at every small scale
    assert 0.005 < e_paper[-1] < 0.2
    assert abs(e_paper[-1] - e_paper[-2]) < 0.05 * e_paper[-1]


def test_at_the_paper_largest_tilts_the_models_differ_by(robot, nonlinear, linear):
    """ψ ≈ 0.3 rad (the paper's largest tilts, Fig. 8): the predictions of both models for the same
    state and the same jerks (the nonlinear MPC's optimum), and the first jerks of both optima."""
    P, d = robot.params, robot.axis(AXIS).d
    print()
    early = {}
    for psi, psi_d in ((0.3, 0.0), (0.3, 0.5), (0.01, 0.0)):
        b0, c0 = np.zeros(3), np.zeros(3)
        pdd = exact_psi_dd(P, d, 0.0, 0.0, 0.0, 0.0, psi, psi_d)  # the true ψ̈ of this state
        state = tilt_state(b0, c0, [psi, psi_d, pdd])
        nonlinear.reset()
        linear.reset()
        pn, pl = nonlinear.solve(state), linear.solve(state)
        assert pn.fallback == "none" and pl.fallback == "none"
        psi_nl = pn.trajectories["psi"]
        psi_lin = linear_psi(linear, state, pn.decision)
        diff = np.abs(psi_nl - psi_lin)
        print(
            f"ψ₀ = {psi:.2f} rad, ψ̇₀ = {psi_d:.1f} rad/s, same jerks: max|ΔΨ| = {diff[:5].max():.4f} rad "
            f"over 0.5 s, {diff.max():.4f} rad over 1.6 s (max Ψ {psi_nl.max():.3f}); optimal first jerks "
            f"b⃛₀, c⃛₀: nonlinear {pn.decision[0]:.2f}, {pn.decision[nonlinear.N]:.2f}, linear "
            f"{pl.decision[0]:.2f}, {pl.decision[nonlinear.N]:.2f} m/s³"
        )
        assert np.all(np.isfinite(diff))
        early[(psi, psi_d)] = diff[:5].max()
    assert early[(0.01, 0.0)] < early[(0.3, 0.0)]  # the models agree better near ψ = 0


# --------------------------------------------------------------------------------------------------
# The SQP
# --------------------------------------------------------------------------------------------------


def test_more_sqp_iterations_converge(robot, nonlinear):
    """From the cold start, each SQP iteration reduces the KKT residuals and the step (Gauss–Newton:
    fast linear convergence); 4 iterations reach the tolerance."""
    p = pack_parameters(tilt_state(np.zeros(3), np.zeros(3), [0.05, 1.0, -2.4]))
    xs, kkt = [np.zeros(nonlinear.hard_nlp.n_x)], []
    for k in range(1, 6):
        r = nonlinear.run_sqp(p, k)
        assert r.accepted and r.status == "optimal"
        xs.append(r.x)
        kkt.append(kkt_residuals(nonlinear.hard_nlp, p, r.x, r.lam_x, r.lam_g))
    steps = [np.max(np.abs(b - a)) for a, b in zip(xs[:-1], xs[1:], strict=True)]
    primal, dual = np.array(kkt).T
    print("\nSQP iterations 1..5: primal", primal, "dual", dual, "step", steps)
    assert np.all(np.diff(steps[:4]) < 0) and steps[3] < 1e-3 * steps[0]
    assert np.all(np.diff(primal[:3]) < 0) and np.all(np.diff(dual[:3]) < 0)
    assert primal[3] < 1e-10 and dual[3] < 1e-6


def test_the_sqp_loop_takes_the_steps_of_casadis_sqpmethod(robot, nonlinear):
    """The composed SQP iteration (shared with the C export) against CasADi's own ``sqpmethod`` with
    full steps and the same Hessian, Jacobian and DAQP options on the same NLP: same iterates."""
    import casadi as ca

    from toolbox.qp.casadi_conic import conic_options

    nlp, ctrl = nonlinear.hard_nlp, nonlinear.ctrl
    p = pack_parameters(tilt_state(np.zeros(3), np.zeros(3), [0.05, 1.0, -2.4]))
    for k in (1, 3):
        qp_opts = {**conic_options("daqp", ctrl.solver), "print_time": False}
        opts = {
            "qpsol": "daqp",
            "qpsol_options": qp_opts,
            "max_iter": k,
            "max_iter_ls": 0,
            "tol_pr": ctrl.tilt.nonlinear.tolerance,
            "tol_du": ctrl.tilt.nonlinear.tolerance,
            "min_step_size": 1e-14,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
            "calc_lam_p": False,
            "hessian_approximation": "exact",
            "jac_fg": nlp.jac_fg,
            "hess_lag": nlp.hess_gn,
        }
        sqp = ca.nlpsol("reference_sqp", "sqpmethod", {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g}, opts)
        ref = sqp(x0=0, p=p, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
        ours = nonlinear.run_sqp(p, k)
        assert ours.accepted and ours.stats.iterations == sqp.stats()["iter_count"] == k
        assert np.max(np.abs(ours.x - ref["x"].full().ravel())) <= 1e-9 * (1 + np.max(np.abs(ours.x)))
        assert np.max(np.abs(ours.lam_g - ref["lam_g"].full().ravel())) <= 1e-6


def test_exact_hessian_converges_to_the_same_solution_more_slowly(robot, nonlinear):
    """The regularised exact Hessian converges linearly here (the regularisation CasADi adds to keep
    the QPs convex is large), Gauss–Newton in 4 iterations."""
    p = pack_parameters(tilt_state(np.zeros(3), np.zeros(3), [0.1, 0.6, -1.0]))
    # the paper's symmetric reach: the shipped bound at 0 towards the tilt is active here, and the
    # exact Hessian's convergence is about the curvature, not about an active set
    paper_reach = {"upper_body_reach_toward_tilt": None}
    exact = NonlinearTiltMpc(robot, controller_with({**paper_reach, "nonlinear": {"hessian": "exact"}}), AXIS)
    gn = NonlinearTiltMpc(robot, controller_with(paper_reach), AXIS).run_sqp(p, 8)
    assert gn.accepted and gn.stats.return_status == "Solve_Succeeded" and gn.stats.iterations <= 5
    dist = []
    for k in (4, 12, 30):
        r = exact.run_sqp(p, k)
        assert r.accepted
        dist.append(np.max(np.abs(r.x - gn.x)))
    print("\nexact Hessian after 4, 12, 30 iterations, distance to the Gauss–Newton solution:", dist)
    assert dist[0] > dist[1] > dist[2] and dist[2] < 1e-3


def test_real_time_iteration_approaches_the_converged_solution_in_closed_loop(robot, controller):
    """A closed loop on the exact model (solve_ivp), the RTI MPC starting from a single cold iteration:
    its first jerks approach those of a fully converged SQP on the same states within a few steps."""
    P, d, dt = robot.params, robot.axis(AXIS).d, controller.resolve_period
    paper_reach = {"upper_body_reach_toward_tilt": None}  # unconstrained reach: a smooth RTI contraction
    rti = NonlinearTiltMpc(
        robot, controller_with({**paper_reach, "nonlinear": {"cold_start_iterations": 1}}), AXIS
    )
    conv = NonlinearTiltMpc(robot, controller_with(paper_reach), AXIS, sqp_iterations=30)
    b, c, z = np.zeros(3), np.zeros(3), np.array([0.05, 1.0])
    gaps, residuals = [], []
    for _ in range(12):
        pdd = exact_psi_dd(P, d, b[2], c[0] - b[0], c[1] - b[1], c[2] - b[2], *z)
        state = tilt_state(b, c, [z[0], z[1], pdd])
        pr, pc = rti.solve(state), conv.solve(state)
        assert pr.fallback == "none" and pc.fallback == "none"
        residuals.append(rti.stats.primal_infeasibility)
        N = rti.N
        gaps.append(abs(pr.decision[0] - pc.decision[0]) + abs(pr.decision[N] - pc.decision[N]))
        jb, jc = pr.decision[0], pr.decision[N]  # the plant executes the RTI's first jerks
        z = integrate(lambda *a: exact_psi_dd(P, d, *a), b, c, [jb], [jc], z, dt)[0][-1]
        b, c = cubic(b, jb, dt), cubic(c, jc, dt)
    print("\nRTI − converged first jerks per step:", np.array(gaps), "continuity residuals", residuals)
    assert gaps[0] > 0.05  # one cold iteration is not converged ...
    assert max(gaps[6:]) < 0.01 * gaps[0]  # ... after a few real-time iterations the plan is
    assert max(residuals[6:]) < 1e-4


# --------------------------------------------------------------------------------------------------
# Failures and fallbacks
# --------------------------------------------------------------------------------------------------


def _finite(plan) -> bool:
    return (
        bool(np.all(np.isfinite(plan.decision)))
        and all(np.all(np.isfinite(v)) for v in plan.trajectories.values())
        and math.isfinite(plan.violation)
    )


def test_a_failing_solver_falls_back_to_zero_jerk_then_to_the_previous_plan(nonlinear, monkeypatch):
    state = tilt_state(np.zeros(3), np.zeros(3), [0.05, 1.0, -2.4])
    nonlinear.reset()
    real = tilt_nonlinear._Sqp.solve

    def failing(self, p, x0, lam_x0, lam_g0):
        return False, "failed"

    monkeypatch.setattr(tilt_nonlinear._Sqp, "solve", failing)
    first = nonlinear.solve(state)
    assert first.fallback == "zero_jerk" and first.status == "failed" and _finite(first)
    assert np.all(first.decision == 0.0)
    monkeypatch.setattr(tilt_nonlinear._Sqp, "solve", real)
    good = nonlinear.solve(state)
    assert good.fallback == "none" and good.status == "optimal"
    monkeypatch.setattr(tilt_nonlinear._Sqp, "solve", failing)
    plan = nonlinear.solve(state)
    N = nonlinear.N
    assert plan.fallback == "previous_plan" and _finite(plan)
    assert np.array_equal(plan.trajectories["jerk_b"][:-1], good.trajectories["jerk_b"][1:])
    assert np.array_equal(plan.trajectories["jerk_c"][:-1], good.trajectories["jerk_c"][1:])
    assert plan.trajectories["jerk_b"][N - 1] == 0.0
    assert [a[:2] for a in nonlinear.attempts] == [("hard", "warm"), ("hard", "cold"), ("soft", "cold")]


def test_an_exception_inside_casadi_is_a_status(nonlinear, monkeypatch):
    nonlinear.reset()

    def raising():
        raise RuntimeError("Error in Function::operator() for 'sqp' [Sqpmethod]\nqpsolver failed")

    for sqp in nonlinear._solvers.values():
        monkeypatch.setattr(sqp, "_evaluate", raising)
    plan = nonlinear.solve(tilt_state(np.zeros(3), np.zeros(3), [0.05, 1.0, -2.4]))
    assert plan.fallback == "zero_jerk" and plan.status == "failed" and _finite(plan)
    assert "qpsolver failed" in nonlinear.stats.return_status


def test_a_robot_about_to_land_is_infeasible_and_never_raises(nonlinear):
    """tilt_qp_notes item 6: ψ = 0.01, ψ̇ = −0.8: Ψ₁ ≥ 0 cannot hold. DAQP's failed QP steps are
    caught and the plan is a fallback with finite numbers."""
    nonlinear.reset()
    for _ in range(3):
        plan = nonlinear.solve(tilt_state(np.zeros(3), np.zeros(3), [0.01, -0.8, 0.0]))
        assert plan.status != "optimal" and plan.fallback != "none" and _finite(plan)


def test_states_far_outside_the_model_give_finite_plans(nonlinear):
    nonlinear.reset()
    for psi in ([1.4, 6.0, 30.0], [0.4, -5.0, 0.0], [0.0, 0.0, 0.0]):
        plan = nonlinear.solve(tilt_state([0.0, 1.9, 3.9], [0.09, -1.5, 0.0], psi))
        assert _finite(plan)


def test_interface_matches_the_linear_tilt_mpc(nonlinear, linear):
    state = tilt_state(np.zeros(3), np.zeros(3), [0.05, 1.0, -2.4])
    nonlinear.reset()
    a, b = nonlinear.solve(state), linear.solve(state)
    assert set(a.trajectories) == set(b.trajectories)
    for k, v in b.trajectories.items():
        assert a.trajectories[k].shape == v.shape, k
    assert (nonlinear.mode, nonlinear.axis, nonlinear.N, nonlinear.T) == ("tilt", AXIS, linear.N, linear.T)
    assert nonlinear.backend_name == "daqp" and a.decision.shape == b.decision.shape
    assert a.frame_angle == b.frame_angle and a.sampling_period == b.sampling_period
    assert a.violation <= 1e-6  # the plan satisfies (25)–(27) by its own simulated prediction


def test_only_casadi_qp_backends(robot, controller):
    with pytest.raises(ValueError, match="'daqp', 'qpoases'"):
        build_nonlinear_tilt_mpc(robot, controller, AXIS, "clarabel")


# --------------------------------------------------------------------------------------------------
# Configuration and closed loop
# --------------------------------------------------------------------------------------------------


def test_tilt_model_options_are_validated():
    assert controller_with({}).tilt.model == "linear"
    c = controller_with({"model": "nonlinear", "nonlinear": {"sqp_iterations": 5, "hessian": "exact"}})
    assert c.tilt.model == "nonlinear" and c.tilt.nonlinear.sqp_iterations == 5
    for bad, field in (
        ({"model": "quadratic"}, "tilt.model"),
        ({"nonlinear": {"sqp_iterations": 0}}, "tilt.nonlinear.sqp_iterations"),
        ({"nonlinear": {"hessian": "bfgs"}}, "tilt.nonlinear.hessian"),
        ({"nonlinear": {"tolerance": 1.0}}, "tilt.nonlinear.tolerance"),
        ({"nonlinear": {"integration_steps": 50}}, "tilt.nonlinear.integration_steps"),
        ({"nonlinear": {"line_search": True}}, "tilt.nonlinear.line_search"),
    ):
        with pytest.raises(ConfigError) as exc:
            controller_with(bad)
        msg = str(exc.value)
        assert f"field '{field}'" in msg and "\n" not in msg


def test_medium_push_with_the_nonlinear_tilt_mpc_recovers():
    """The paper's medium push (Fig. 6) with ``tilt: {model: nonlinear}`` on the reduced backend."""
    from toolbox.control.controller import build_mpcs
    from toolbox.experiments.runner import run_scenario
    from toolbox.experiments.scenario import load_scenario
    from toolbox.model.robot import Robot

    scenario = load_scenario(SCENARIOS / "medium_push_nonlinear.yaml")
    assert scenario.controller_config.tilt.model == "nonlinear"
    robot = Robot(scenario.robot_config)
    mpcs = build_mpcs(robot, scenario.controller_config)
    assert all(isinstance(m, NonlinearTiltMpc) for (mode, _), m in mpcs.items() if mode == "tilt")
    s = run_scenario(scenario, backend="reduced", mpcs=mpcs).summary
    print(
        f"\nmedium_push_nonlinear: {[x['state'] for x in s['states']]}, psi_max {s['psi_max']:.3f} rad, "
        f"impact {s['psi_dot_impact']:.3f} rad/s, l_r {s['l_r']:.2f} m, fallbacks {s['fallbacks']}"
    )
    assert s["recovered"] and not s["fell"]
    assert [x["state"] for x in s["states"]] == ["no_tilt", "tilt", "landing", "no_tilt"]
    lim = s["psi_dot_impact_limit"]
    assert s["psi_dot_impact"] is not None and -(lim + 0.05) <= s["psi_dot_impact"] < 0.0
    assert s["fallbacks"]["previous_plan"] == 0 and s["fallbacks"]["zero_jerk"] == 0
