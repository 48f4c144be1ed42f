"""The tilt MPC's bound on the upper body's acceleration relative to the base
(``tilt.upper_body_acceleration_limit``).

The state below was met on PyBullet (side push of 120 N for 0.2 s, controller ``recovery.yaml``): the
robot falls back about its right edge at −0.71 rad/s with the upper body 4.6 cm beyond its reach. The
hard tilt QP is infeasible (Ψ ≥ 0 and the reach cannot hold); without the bound its soft variant buys the
slacks with upper-body jerks of thousands of m/s³ — the only unbounded input — which the controller's
reference integrates into its acceleration state (the closed loop then diverged to 1e3 m/s of upper-body
velocity command within 0.1 s). With the bound the soft plan stays within it at every sample.
"""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.exceptions import ConfigError
from toolbox.model.config import parse_controller, read_yaml
from toolbox.mpc.solve_mpc import build_mpc
from toolbox.mpc.state import MpcState

from .conftest import ROOT

RECOVERY = ROOT / "configs/controllers/recovery.yaml"
AXIS = "right"


def _ctrl(limit: float | None):
    data = read_yaml(RECOVERY)
    data["tilt"]["upper_body_acceleration_limit"] = limit
    return parse_controller(data)


def _falling_back_state() -> MpcState:
    """Observed state at t = 1.42 s of that PyBullet run (world frame, SI; rows x, y)."""
    b = [[0.19716824, 0.47630585, -2.03991653], [0.92933260, 0.33655206, -1.74503889]]
    c = [[0.34276432, 0.57425352, -2.15061289], [0.88723735, 0.30234252, -2.09687591]]
    return MpcState(b=b, c=c, psi=[0.08683385, -0.70630973, -11.4197325], yaw=0.12812090, yaw_rate=-0.3092)


def _relative_acceleration(plan, state: MpcState, T: float) -> np.ndarray:
    """c̈ − b̈ along the tilt direction at samples 1..N from the plan's jerks and the initial state
    alone (the chain of integrators: acc_k = acc_0 + T Σ_{i<k} j_i), not from its predictions."""
    phi = plan.frame_angle
    u = np.array([np.cos(phi), np.sin(phi)])
    acc0 = u @ state.c[:, 2] - u @ state.b[:, 2]
    jerk = np.asarray(plan.trajectories["jerk_c"]) - np.asarray(plan.trajectories["jerk_b"])
    return acc0 + T * np.cumsum(jerk)


@pytest.mark.parametrize(("limit", "backend"), [(5.0, "daqp"), (5.0, "clarabel"), (20.0, "daqp")])
def test_the_tilt_plan_of_a_falling_back_state_stays_within_the_bound(robot, limit, backend):
    """Whatever the fallback (DAQP fails on the soft QP with 5 m/s² here and the chain takes zero
    jerks; clarabel and DAQP with 20 m/s² solve it), the executed plan stays within the bound, while
    the same solver without the bound plans jerks in the thousands."""
    state = _falling_back_state()
    plans, rel = {}, {}
    for bound in (None, limit):
        ctrl = _ctrl(bound)
        ctrl = ctrl.model_copy(update={"solver": ctrl.solver.model_copy(update={"backend": backend})})
        plans[bound] = build_mpc(robot, ctrl, "tilt", AXIS).solve(state)
        rel[bound] = _relative_acceleration(plans[bound], state, ctrl.sampling_period)
    assert plans[None].fallback == "soft" and plans[limit].fallback != "none"  # infeasible as posed
    # without the bound: jerks in the thousands, an acceleration no hip makes
    assert np.abs(plans[None].trajectories["jerk_c"]).max() > 1e3
    assert np.abs(rel[None]).max() > 50.0
    # with it: every sample within the bound, the jerks an order of magnitude smaller
    assert np.all(np.isfinite(plans[limit].decision))
    assert np.abs(rel[limit]).max() <= limit + 1e-6
    jerk_free = np.abs(plans[None].trajectories["jerk_c"]).max()
    assert np.abs(plans[limit].trajectories["jerk_c"]).max() < 0.5 * jerk_free
    if backend == "clarabel" or limit > 5.0:
        assert plans[limit].fallback == "soft"
        assert np.abs(rel[limit]).max() == pytest.approx(limit, rel=1e-3)  # the bound is what binds


def test_an_inactive_bound_changes_no_plan(robot):
    """A standing robot just tipped by a push (upper body over the base): the plan with a bound far
    above what it uses is the plan without it (same jerks to solver precision)."""
    b, c = np.zeros((2, 3)), np.zeros((2, 3))
    state = MpcState(b=b, c=c, psi=[0.03, 0.9, 0.0], yaw=0.0, yaw_rate=0.0)
    free = build_mpc(robot, _ctrl(None), "tilt", "front").solve(state)
    bounded = build_mpc(robot, _ctrl(50.0), "tilt", "front").solve(state)
    assert free.fallback == "none" and bounded.fallback == "none"
    T = _ctrl(None).sampling_period
    assert np.abs(_relative_acceleration(free, state, T)).max() < 50.0
    assert np.allclose(free.decision, bounded.decision, atol=1e-6)


@pytest.mark.parametrize(
    ("tilt", "needle"),
    [
        ({"upper_body_acceleration_limit": -1.0}, "upper_body_acceleration_limit"),
        ({"upper_body_acceleration_limit": 0.0}, "upper_body_acceleration_limit"),
        (
            {"upper_body_acceleration_limit": 5.0, "model": "nonlinear", "disturbance": None},
            "tilt.upper_body_acceleration_limit is implemented for tilt.model 'linear' only",
        ),
    ],
)
def test_bad_bounds_are_one_line_errors(tilt, needle):
    data = read_yaml(RECOVERY)
    data["tilt"].update(tilt)
    with pytest.raises(ConfigError, match=needle) as err:
        parse_controller(data, "x.yaml")
    assert "\n" not in str(err.value)
