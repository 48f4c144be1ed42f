"""The tilt MPC's reach cap towards the tilt from a later sample on (``tilt.upper_body_reach_cap_delay``).

A state whose upper body already leans towards the tilt beyond the cap cannot satisfy the cap from the
first sample on with any bounded jerk (the sampled kinematics below): the hard tilt QP is infeasible as
posed. With a delay of one sample the first sample is bounded by the robot's reach only, and the hard QP
is solved.
"""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.exceptions import ConfigError
from toolbox.model.config import load_controller, parse_controller, read_yaml
from toolbox.mpc.horizon import tilt_reach_bounds, tilt_reach_upper
from toolbox.mpc.solve_mpc import build_mpc
from toolbox.mpc.state import MpcState

from .conftest import ROOT

RECOVERY = ROOT / "configs/controllers/recovery.yaml"


def _ctrl(delay: int, model: str = "linear"):
    data = read_yaml(RECOVERY)
    data["tilt"]["upper_body_reach_cap_delay"] = delay
    data["tilt"]["model"] = model
    if model != "linear":
        data["tilt"]["disturbance"] = None  # the disturbance observer is the linear tilt MPC's
        data["supervisor"]["tilt_exit_push"] = None  # (it reads the observer's estimate)
        data["tilt"]["upper_body_acceleration_limit"] = None  # and so is this bound
    return parse_controller(data)


def _leaning_state() -> MpcState:
    """Standing base, upper body 4 cm towards the front edge moving at 0.1 m/s towards it, tilting."""
    b, c = np.zeros((2, 3)), np.zeros((2, 3))
    c[0, 0], c[0, 1] = 0.04, 0.1
    return MpcState(b=b, c=c, psi=[0.1, 0.8, 0.0], yaw=0.0, yaw_rate=0.0)


def _box_feasible(d0: float, v0: float, hi: np.ndarray, lo: float, T: float, jerk: float) -> bool:
    """Whether some jerk difference Δj (|Δj| ≤ ``jerk``, piecewise constant per sample) keeps the
    offset d of a triple integrator from (d0, v0, 0) in [lo, hi_k] at every sample k = 1..N — an LP on
    the closed-form kinematics, independent of the toolbox's QP:
    d_k = d0 + kT v0 + Σ_{i<k} ((k−i)³ − (k−i−1)³) T³/6 Δj_i."""
    from scipy.optimize import linprog

    N = len(hi)
    A = np.zeros((N, N))
    free = np.array([d0 + k * T * v0 for k in range(1, N + 1)])
    for k in range(1, N + 1):
        for i in range(k):
            m = k - i
            A[k - 1, i] = (m**3 - (m - 1) ** 3) * T**3 / 6
    res = linprog(
        np.zeros(N),
        A_ub=np.vstack([A, -A]),
        b_ub=np.concatenate([hi - free, free - lo]),
        bounds=[(-jerk, jerk)] * N,
        method="highs",
    )
    return res.status == 0


def test_the_cap_at_the_first_sample_needs_unbounded_jerks(robot):
    """The upper-body offset is a triple integrator of the jerk difference. Held in the reach box at
    every sample with the cap 0 from the first on, starting 4 cm beyond the cap and moving away from it
    at 0.1 m/s: no jerk sequence within ±1e6 m/s³ does it (the sampled triple integrator has a zero at
    −2 − √3, so the jerks needed grow about 3.7× per sample); with the cap from the second sample on,
    ±150 m/s³ suffice."""
    ctrl = _ctrl(0)
    N, T = ctrl.horizon, ctrl.sampling_period
    k_n = robot.reach_along(robot.axis("front").normal)
    cap = np.zeros(N)
    delayed = cap.copy()
    delayed[0] = k_n
    assert not _box_feasible(0.04, 0.1, cap, -k_n, T, 1e6)
    assert _box_feasible(0.04, 0.1, delayed, -k_n, T, 150.0)
    assert np.all(tilt_reach_upper(robot, _ctrl(1), "front") == delayed)
    assert np.all(tilt_reach_upper(robot, ctrl, "front") == cap)


@pytest.mark.parametrize("model", ["linear", "nonlinear"])
def test_a_delay_of_one_sample_makes_the_hard_tilt_qp_feasible(robot, model):
    state = _leaning_state()
    k_n = robot.reach_along(robot.axis("front").normal)
    plans = {}
    for delay in (0, 1):
        ctrl = _ctrl(delay, model)
        mpc = build_mpc(robot, ctrl, "tilt", "front")
        plans[delay] = mpc.solve(state)
    assert plans[0].fallback != "none"  # as posed with the cap at every sample: not solved hard
    plan = plans[1]
    assert plan.fallback == "none" and plan.validity == "ok"
    # the plan's own trajectories against the bounds, independently of the solver's report
    rel = plan.trajectories["c_pos"] - plan.trajectories["b_pos"]
    assert rel[0] <= k_n + 1e-6 and rel[0] > 0.0  # still leaning at the first sample
    assert np.all(rel[1:] <= 0.0 + 1e-6) and np.all(rel >= -k_n - 1e-6)
    assert np.all(np.abs(plan.trajectories["b_vel"]) <= robot.limits.base_velocity + 1e-6)


def test_reach_upper_bounds_per_sample(robot):
    ctrl = _ctrl(2)
    hi = tilt_reach_upper(robot, ctrl, "left")
    k_n = robot.reach_along(robot.axis("left").normal)
    assert hi.shape == (ctrl.horizon,)
    assert np.all(hi[:2] == k_n) and np.all(hi[2:] == tilt_reach_bounds(robot, ctrl, "left")[1])
    paper = load_controller(ROOT / "configs/controllers/paper.yaml")
    assert paper.tilt.upper_body_reach_cap_delay == 0  # the paper's controller: the cap at every sample
    assert np.all(tilt_reach_upper(robot, paper, "front") == tilt_reach_bounds(robot, paper, "front")[1])


def test_bad_delay_is_a_one_line_error():
    data = read_yaml(RECOVERY)
    data["tilt"]["upper_body_reach_cap_delay"] = -1
    with pytest.raises(ConfigError, match="upper_body_reach_cap_delay") as err:
        parse_controller(data, "x.yaml")
    assert "\n" not in str(err.value)
