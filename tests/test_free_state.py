"""The free state of a run and the rigid-body recovery ratio (toolbox.viability.free_state)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from toolbox.exceptions import ConfigError
from toolbox.model.config import load_controller, load_robot
from toolbox.model.robot import Robot
from toolbox.viability import ViabilityLimits, max_recoverable_rate
from toolbox.viability.free_state import free_state, free_state_index, rigid_recovery_ratio

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))


def _log(psi_dot, axis=0, yaw=0.0, dt=0.02):
    n = len(psi_dot)
    psi_dot = np.asarray(psi_dot, float)
    return {
        "t": np.arange(n) * dt,
        "psi": np.cumsum(psi_dot) * dt,
        "psi_dot": psi_dot,
        "tilt_axis": np.array([axis if v != 0.0 else -1 for v in psi_dot]),
        "yaw": np.full(n, yaw),
        "b": np.zeros((n, 2, 3)),
        "c": np.zeros((n, 2, 3)),
    }


def test_free_state_index_cases():
    # push ends at 0.1 s (sample 5); the rate keeps rising to sample 8 (the knee), drops at 9
    log = _log([0, 0.2, 0.4, 0.6, 0.8, 0.9, 1.0, 1.2, 1.5, 0.7, 0.6, 0.5])
    assert free_state_index(log, 0.1) == 9
    # the rate already falls at the push end sample: that sample
    log = _log([0, 0.2, 0.4, 0.6, 0.8, 0.7, 0.6, 0.5])
    assert free_state_index(log, 0.1) == 5
    # still on three wheels at the push end: followed to the lift-off, then to the first fall
    log = _log([0, 0, 0, 0, 0, 0, 0.3, 0.5, 0.4])
    assert free_state_index(log, 0.1) == 8
    with pytest.raises(ConfigError, match="free state"):  # never stops rising within the log
        free_state_index(_log([0, 0.2, 0.4, 0.6, 0.8]), 0.04)
    with pytest.raises(ConfigError, match="push_end"):
        free_state_index(_log([0, 0.2, 0.1]), 5.0)


def test_free_state_projects_on_the_tilt_direction(robot):
    """World vectors projected on the axis normal rotated by the yaw, computed by hand."""
    log = _log([0, 0.5, 1.0, 0.8, 0.6], axis=1, yaw=0.7)  # the left axis
    k = 3
    log["b"][k] = [[0.1, 0.4, 1.5], [0.2, -0.3, 2.5]]  # rows x, y; columns pos, vel, acc
    log["c"][k] = [[0.13, 0.6, 0.0], [0.22, -0.1, 0.0]]
    n_base = robot.axis("left").normal
    ang = math.atan2(n_base[1], n_base[0]) + 0.7
    n = np.array([math.cos(ang), math.sin(ang)])
    st = free_state(log, robot, 0.04)
    assert st.index == k and st.axis == "left" and st.psi_dot == pytest.approx(0.8)
    assert st.base_velocity == pytest.approx(0.4 * n[0] - 0.3 * n[1])
    assert st.base_acceleration == pytest.approx(1.5 * n[0] + 2.5 * n[1])
    assert st.offset == pytest.approx(0.03 * n[0] + 0.02 * n[1])
    assert st.offset_velocity == pytest.approx(0.2 * n[0] + 0.2 * n[1])
    a_lim, k_lim = 0.5 * abs(st.base_acceleration), 0.5 * abs(st.offset)
    limits = ViabilityLimits(2.0, a_lim, None, (-k_lim, k_lim), 0.8)
    clipped = free_state(log, robot, 0.04, limits)
    assert set(clipped.clipped) == {"base_acceleration", "offset"}
    assert abs(clipped.base_acceleration) == pytest.approx(a_lim)
    assert abs(clipped.offset) == pytest.approx(k_lim)


def test_ratio_is_rate_over_the_rigid_limit_at_that_state(robot):
    """The ratio's denominator is the rigid OCP from the free state, solved here separately."""
    log = _log([0, 0.5, 1.0, 1.2, 1.1, 1.0], axis=0)
    k = 4
    log["b"][k] = [[0.0, 0.3, 1.0], [0.0, 0.0, 0.0]]
    log["c"][k] = [[0.0, 0.3, 1.0], [0.0, 0.0, 0.0]]  # the upper body moving with the base
    limits = ViabilityLimits.from_configs(robot, load_controller(ROOT / "configs/controllers/paper.yaml"))
    r = rigid_recovery_ratio(log, robot, 0.05, lambda axis: limits)
    ref = max_recoverable_rate(
        robot,
        "front",
        limits,
        float(log["psi"][k]),
        base_velocity=0.3,
        base_acceleration=1.0,
        model="rigid",
        intervals=100,
        touchdown_time_bounds=(0.3, 2.0),
    )
    assert r.state.index == k and r.limit.ok
    assert r.limit.psi_dot_max == pytest.approx(ref.psi_dot_max, abs=1e-6)
    assert r.ratio == pytest.approx(1.1 / ref.psi_dot_max)


@pytest.mark.slow
def test_pybullet_recovered_push_ratio_below_one():
    """A recovered PyBullet run (paper.yaml, 380 N for 0.05 s from behind): its free state comes after
    the push end, with ψ̇ below the rigid-body limit from there (a recovered run above 1 would say the
    model is not the body's)."""
    import sys

    pytest.importorskip("pybullet")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_recovery_limit as bench

    ctrl = ROOT / "configs/controllers/paper.yaml"
    ok, _, _, log = bench.trial(ctrl, "behind", 0.05, 380.0, "pybullet", 4.0)
    assert ok
    q = bench.rigid_ratio(ctrl, 0.05, log)
    assert q["delay"] >= 0.0 and q["status"] != "failed"
    assert 0.3 < q["ratio"] < 1.0
