"""Behaviour of the three MPCs, checked against independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from toolbox.model.config import parse_controller
from toolbox.model.equations import tilt_relation_coefficients
from toolbox.mpc.sampling import random_state
from toolbox.mpc.solve_mpc import build_mpc
from toolbox.mpc.state import MpcState, References

from .conftest import CONTROLLER_YAML


def _forward_simulate_tilt(co, T, b0, c0, psi0, jb, jc):
    """Integrate b and c with their jerks and ψ so that (7) holds at every sample (independent of (16))."""
    a, beta = co.a, co.beta
    b, c, psi = np.array(b0, float), np.array(c0, float), np.array(psi0, float)
    out = []

    def step(x, j):
        p, v, acc = x
        return np.array([p + v * T + acc * T**2 / 2 + j * T**3 / 6, v + acc * T + j * T**2 / 2, acc + j * T])

    for k in range(len(jb)):
        b, c = step(b, jb[k]), step(c, jc[k])
        rhs = co.kappa + co.k_b * b[0] + co.k_c * c[0] + co.k_bdd * b[2] + co.k_cdd * c[2]
        p, v, acc = psi
        # a(ψ + Tψ̇ + T²/2 ψ̈ + T³/6 j) − β(ψ̈ + T j) = rhs  → j
        j = (rhs - a * (p + T * v + T**2 / 2 * acc) + beta * acc) / (a * T**3 / 6 - beta * T)
        psi = step(psi, j)
        out.append(psi.copy())
    return np.array(out)


@pytest.mark.parametrize("axis", ["front", "left", "right"])
def test_predicted_psi_equals_forward_simulation_of_7(robot, controller, axis):
    mpc = build_mpc(robot, controller, "tilt", axis)
    co = tilt_relation_coefficients(robot.params, robot.axis(axis).d)
    rng = np.random.default_rng(5)
    for _ in range(20):
        state, refs = random_state(rng, "tilt")
        plan = mpc.solve(state, refs)
        assert plan.fallback in ("none", "soft")
        phi = plan.frame_angle
        u = np.array([math.cos(phi), math.sin(phi)])
        b0, c0 = u @ state.b, u @ state.c  # initial states along the tilt direction
        tr = plan.trajectories
        sim = _forward_simulate_tilt(co, plan.sampling_period, b0, c0, state.psi, tr["jerk_b"], tr["jerk_c"])
        assert np.allclose(sim[:, 0], tr["psi"], atol=1e-9, rtol=1e-9)
        assert np.allclose(sim[:, 1], tr["psi_dot"], atol=1e-9, rtol=1e-9)


@pytest.mark.parametrize("axis", ["front", "left", "right"])
@pytest.mark.parametrize("yaw", [0.0, 1.0])
def test_falling_robot_moves_its_base_toward_the_tilt_axis(robot, controller, robot_config, axis, yaw):
    """ψ̇ = 1.0 rad/s from ψ = 0.05 tips over without help (tilt_qp_notes item 5): the base must move
    along the outward normal of the tilt edge, computed here from the wheel positions."""
    w1, w2 = (np.array(robot_config.wheels.positions[w]) for w in robot_config.tilt_axes[axis].wheels)
    t = (w2 - w1) / np.linalg.norm(w2 - w1)
    n = np.array([t[1], -t[0]])
    n = n if n @ w1 > 0 else -n
    R = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    n_world = R @ n
    state = MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)), psi=[0.05, 1.0, 0.0], yaw=yaw)
    plan = build_mpc(robot, controller, "tilt", axis).solve(state)
    assert plan.fallback == "none"
    u = np.array([math.cos(plan.frame_angle), math.sin(plan.frame_angle)])
    assert u @ n_world == pytest.approx(1.0, abs=1e-12)
    vel = plan.trajectories["b_vel"]
    assert vel[:5].min() > 0.0 and vel.max() > 0.2
    assert plan.trajectories["psi"].min() >= -1e-9
    assert abs(vel).max() <= robot_config.limits.base_velocity + 1e-9


def _paper_reach_controller():
    """The shipped controller with the paper's symmetric reach (26) in the tilt MPC."""
    data = yaml.safe_load(CONTROLLER_YAML.read_text())
    data["tilt"]["upper_body_reach_toward_tilt"] = None
    return parse_controller(data)


def test_landing_state_slows_the_base_backward(robot):
    """tilt_qp_notes item 5 (the paper's QP, symmetric reach): from ψ = 0.05, ψ̇ = 0.4 (falls back by
    itself) the optimum moves backward."""
    state = MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)), psi=[0.05, 0.4, 0.0])
    plan = build_mpc(robot, _paper_reach_controller(), "tilt", "front").solve(state)
    assert plan.fallback == "none" and plan.trajectories["b_vel"][:3].max() < 0.0


@pytest.mark.parametrize("axis", ["front", "left"])
def test_tilt_upper_body_does_not_lean_towards_the_pivot(robot, controller, axis):
    """``tilt.upper_body_reach_toward_tilt: 0``: on a falling state the paper's QP leans the upper body
    towards the tilt by most of the reach; the shipped one keeps c̄ − b̄ ≤ 0 and moves the base forward."""
    state = MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)), psi=[0.05, 1.0, 0.0])
    k_n = robot.reach_along(robot.axis(axis).normal)
    paper = build_mpc(robot, _paper_reach_controller(), "tilt", axis).solve(state)
    shipped = build_mpc(robot, controller, "tilt", axis).solve(state)
    assert paper.fallback == "none" and shipped.fallback == "none"
    lean = lambda plan: plan.trajectories["c_pos"] - plan.trajectories["b_pos"]  # noqa: E731
    assert lean(paper).max() > 0.5 * k_n
    assert lean(shipped).max() <= 1e-9 and lean(shipped).min() >= -k_n - 1e-9
    assert shipped.trajectories["b_vel"][:3].min() > 0.0


def test_no_tilt_cop_stays_in_the_shrunk_support_triangle(robot, controller, robot_config):
    mpc = build_mpc(robot, controller, "no_tilt")
    P = robot.params
    wheels = np.array(list(robot_config.wheels.positions.values()))
    centroid = wheels.mean(axis=0)
    rng = np.random.default_rng(2)
    checked = 0
    for _ in range(60):
        state, refs = random_state(rng, "no_tilt")
        refs.base_velocity *= 2.5  # demanding references so that the CoP constraint is active
        plan = mpc.solve(state, refs)
        if plan.fallback != "none":
            continue
        checked += 1
        tr = plan.trajectories
        M = P.m_b + P.m_c
        cop = (
            P.m_b * (tr["b_pos"] - P.l / P.g * tr["b_acc"]) + P.m_c * (tr["c_pos"] - P.h / P.g * tr["c_acc"])
        ) / M
        for k in range(cop.shape[0]):
            th = state.yaw + state.yaw_rate * plan.sampling_period * (k + 1)
            R = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
            q = R @ (cop[k] - tr["b_pos"][k])
            for i in range(3):  # each edge, shrunk by the margin, with the outward normal by hand
                a, b = wheels[i], wheels[(i + 1) % 3]
                t = (b - a) / np.linalg.norm(b - a)
                nrm = np.array([t[1], -t[0]])
                nrm = nrm if nrm @ (a - centroid) > 0 else -nrm
                assert nrm @ (q - a) <= -robot_config.support_margin + 1e-6
    assert checked > 30


def test_no_tilt_tracks_the_velocity_reference(robot, controller):
    state = MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)))
    plan = build_mpc(robot, controller, "no_tilt").solve(
        state, References(base_velocity=np.array([0.3, -0.2]))
    )
    assert np.allclose(plan.trajectories["b_vel"][-1], [0.3, -0.2], atol=5e-3)
    assert np.allclose(plan.trajectories["c_vel"][-1], [0.3, -0.2], atol=5e-3)


@pytest.mark.parametrize("axis", ["front", "left", "right"])
def test_landing_keeps_motion_parallel_to_the_tilt_direction(robot, controller, axis):
    """No acceleration along the tilt axis at any sample; the velocity along it is then constant."""
    mpc = build_mpc(robot, controller, "landing", axis)
    rng = np.random.default_rng(9)
    solved = 0
    for _ in range(40):
        state, refs = random_state(rng, "landing")
        plan = mpc.solve(state, refs)
        if plan.fallback != "none":
            continue
        solved += 1
        th = state.yaw + robot.axis(axis).normal_angle
        for key in ("b", "c"):
            a = plan.trajectories[f"{key}_acc"]
            v = plan.trajectories[f"{key}_vel"]
            assert np.abs(-math.sin(th) * a[:, 0] + math.cos(th) * a[:, 1]).max() < 1e-7
            along = -math.sin(th) * v[:, 0] + math.cos(th) * v[:, 1]
            assert np.ptp(along) < 1e-7
    assert solved >= 5


@pytest.mark.parametrize("axis", ["front", "left"])
def test_landing_is_feasible_with_a_velocity_along_the_tilt_axis(robot, controller, axis):
    """A landing that starts with 0.3 m/s along the axis (the heading drifted on two wheels) is solved as
    posed: removing it within one sample would need more than the acceleration limit."""
    mpc = build_mpc(robot, controller, "landing", axis)
    th = robot.axis(axis).normal_angle
    along = np.array([-math.sin(th), math.cos(th)])
    normal = np.array([math.cos(th), math.sin(th)])
    v = 1.0 * normal + 0.3 * along  # m/s
    b = np.column_stack([[0.0, 0.0], v, -1.0 * normal])
    plan = mpc.solve(MpcState(b=b, c=b.copy()), References())
    assert plan.fallback == "none" and plan.status == "optimal"
    v_along = plan.trajectories["b_vel"] @ along
    # the velocity along the axis after sample 1: v0 + a0·T/2 + j·T²/2 with a0 + j·T = 0, a0·along = 0
    assert np.allclose(v_along, 0.3, atol=1e-9)


def test_mpc_rejects_unknown_mode_and_missing_axis(robot, controller):
    with pytest.raises(ValueError, match="mode must be one of"):
        build_mpc(robot, controller, "hover")
    with pytest.raises(ValueError, match="axis must be one of"):
        build_mpc(robot, controller, "tilt")
