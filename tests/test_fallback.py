"""Infeasible and failed solves come back as statuses with finite numbers, never as exceptions."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.mpc.solve_mpc import build_mpc
from toolbox.mpc.state import MpcState
from toolbox.qp.backend import QpResult


def _finite(plan) -> bool:
    return np.all(np.isfinite(plan.decision)) and all(
        np.all(np.isfinite(v)) for v in plan.trajectories.values()
    )


@pytest.mark.parametrize("backend", ["daqp", "clarabel", "qpoases"])
def test_robot_about_to_land_makes_psi_nonnegative_infeasible_and_falls_back_to_soft(
    robot, controller, backend
):
    """tilt_qp_notes item 6: ψ = 0.01, ψ̇ = −0.8: Ψ₁ ≥ 0 cannot hold whatever the jerks."""
    state = MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)), psi=[0.01, -0.8, 0.0])
    plan = build_mpc(robot, controller, "tilt", "front", backend).solve(state)
    assert plan.status == "infeasible" and plan.fallback == "soft" and _finite(plan)
    # the plan violates the hard problem (that is why it is a fallback) and says by how much
    assert plan.violation > 1e-3


def test_base_far_beyond_its_velocity_limit_uses_zero_jerk_then_previous_plan(robot, controller):
    """|ḃ| = 5 m/s with v_max = 2 m/s and a_max = 4 m/s²: no jerk brings Ḃ₁ within bounds, soft or not
    (the base limits are hard): ḃ₁ ≥ 5 − 0.2 > 2."""
    b = np.zeros((2, 3))
    b[0, 1] = 5.0
    state = MpcState(b=b, c=b.copy())
    mpc = build_mpc(robot, controller, "no_tilt")
    first = mpc.solve(state)
    assert first.fallback == "zero_jerk" and first.status == "infeasible" and _finite(first)
    assert np.all(first.decision == 0.0)
    second = mpc.solve(state)
    assert second.fallback == "previous_plan" and _finite(second)


def test_previous_plan_is_shifted_by_one_sample(robot, controller):
    mpc = build_mpc(robot, controller, "tilt", "front")
    good = mpc.solve(MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)), psi=[0.05, 1.0, 0.0]))
    assert good.fallback == "none"

    def failing(p):
        return QpResult(None, None, "failed", np.inf)

    mpc._hard.solve = failing
    mpc._soft.solve = failing
    plan = mpc.solve(MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)), psi=[0.05, 1.0, 0.0]))
    N = controller.horizon
    assert plan.fallback == "previous_plan" and plan.status == "failed"
    assert np.array_equal(plan.trajectories["jerk_b"][:-1], good.trajectories["jerk_b"][1:])
    assert np.array_equal(plan.trajectories["jerk_c"][:-1], good.trajectories["jerk_c"][1:])
    assert plan.trajectories["jerk_b"][N - 1] == 0.0


def test_a_nan_answer_claimed_optimal_is_rejected(robot, controller):
    mpc = build_mpc(robot, controller, "no_tilt")
    n = mpc.hard.n_decision

    def lying(p):
        return QpResult(np.full(n, np.nan), np.zeros(10), "optimal", 0.0)

    mpc._hard.solve = lying
    plan = mpc.solve(MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3))))
    assert plan.status == "numerical_error" and plan.fallback == "soft" and _finite(plan)


def test_nan_state_is_a_clear_error(robot, controller):
    from toolbox.exceptions import StateError

    with pytest.raises(StateError, match="'psi' must be finite"):
        MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)), psi=[np.nan, 0, 0])
