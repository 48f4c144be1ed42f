"""The rigid-body tilt (pivot at the wheel axle, bodies' rotational inertia) and its viability limit.

Each check compares with an independent computation: the two-mass model when the additions are zero,
Newton–Euler about the whole CoM of a rigid pendulum, moments about the axle with finite-difference
accelerations, a passive pendulum in closed form, and the whole body's inertia summed link by link.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from toolbox.exceptions import ConfigError
from toolbox.model.config import load_controller, load_robot
from toolbox.model.equations import tilt_dynamics_along_direction
from toolbox.model.kinematics import base_geometry, forward_kinematics, load_link_table
from toolbox.model.rigid_tilt import (
    RigidBodyParameters,
    group_inertia,
    rigid_body_parameters,
    rigid_tilt_dynamics_along_direction,
    rigid_tilt_rotation,
)
from toolbox.model.robot import Robot
from toolbox.viability import ViabilityLimits, max_recoverable_rate

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))


def _states(n: int = 12, seed: int = 3) -> np.ndarray:
    """Random (b̄, b̄̇, b̄̈, k, k̇, k̈, ψ, ψ̇)."""
    rng = np.random.default_rng(seed)
    lo = np.array([-0.5, -2.0, -4.0, -0.1, -0.5, -5.0, 0.0, -3.0])
    hi = np.array([0.5, 2.0, 4.0, 0.1, 0.5, 5.0, 0.6, 3.0])
    return lo + (hi - lo) * rng.random((n, 8))


def _psi_dd(P, d, R, s) -> tuple[float, float]:
    dd, nf = rigid_tilt_dynamics_along_direction(P, d, R, *s)
    return float(dd), float(nf)


def test_zero_pivot_and_inertia_is_the_two_mass_model(robot):
    P, d = robot.params, robot.axis("front").d
    R0 = RigidBodyParameters(0.0, 0.0, 0.0)
    for s in _states():
        ours = _psi_dd(P, d, R0, s)
        ref = tilt_dynamics_along_direction(P, d, *s)
        assert ours[0] == pytest.approx(float(ref[0]), abs=1e-10)
        assert ours[1] == pytest.approx(float(ref[1]), abs=1e-8)


def _positions(P, d, r, s_pos):
    """(x, z) of the two CoMs for (b̄, k, ψ), the rotation written out by hand about (b̄ + d, r)."""
    b, k, psi = s_pos
    p = b + d
    out = []
    for xb, zb in ((b, P.l), (b + k, P.h)):
        dx, dz = xb - p, zb - r
        c, s_ = math.cos(psi), math.sin(psi)
        out.append(np.array([p + dx * c + dz * s_, r + dz * c - dx * s_]))
    return out


def test_newton_euler_about_the_whole_com(robot):
    """Upper body fixed on the base (k̇ = k̈ = 0): the robot is one rigid body turning about the axle
    A, which the base accelerates horizontally. Newton (F = M a_G) and Euler about G
    (I_G ψ̈ = moment of the contact force at the ground point below A) give ψ̈ by hand."""
    P, d = robot.params, robot.axis("front").d
    R = RigidBodyParameters(0.07, 0.22, 0.52)
    M, g = P.m_b + P.m_c, P.g
    for b, bd, bdd, k, _, _, psi, psid in _states():
        B, C = _positions(P, d, R.pivot_height, (b, k, psi))
        G = (P.m_b * B + P.m_c * C) / M
        I_G = R.inertia_base + R.inertia_upper + P.m_b * np.sum((B - G) ** 2) + P.m_c * np.sum((C - G) ** 2)
        A = np.array([b + d, R.pivot_height])
        rel = G - A
        # a_G = a_A + ψ̈ ŷ × (G − A) − ψ̇² (G − A), with ŷ × (x, z) = (z, −x)
        a0 = np.array([bdd, 0.0]) - psid**2 * rel
        a1 = np.array([rel[1], -rel[0]])
        Pc = np.array([b + d, 0.0])  # contact point
        lever = Pc - G
        # Euler about G along y: I_G ψ̈ = lever_z F_x − lever_x F_z, F = M (a_G + g ẑ)
        f0 = M * (a0 + np.array([0.0, g]))
        f1 = M * a1
        c0 = lever[1] * f0[0] - lever[0] * f0[1]
        c1 = lever[1] * f1[0] - lever[0] * f1[1]
        psi_dd = c0 / (I_G - c1)
        ours = _psi_dd(P, d, R, (b, bd, bdd, k, 0.0, 0.0, psi, psid))
        assert ours[0] == pytest.approx(psi_dd, rel=1e-9, abs=1e-9)
        assert ours[1] == pytest.approx(f0[1] + f1[1] * psi_dd, rel=1e-9)


def _axle_residual(P, d, R, s, psi_dd, eps=1e-4) -> float:
    """Moment balance about the axle line A of the state ``s`` with tilt acceleration ``psi_dd``: the
    CoM accelerations by central differences of the hand-written positions along
    q(t) = q + q̇ t + q̈ t²/2, the contact force Σ m (a + g) at the ground point r below A."""
    b, bd, bdd, k, kd, kdd, psi, psid = s
    q0, q1, q2 = np.array([b, k, psi]), np.array([bd, kd, psid]), np.array([bdd, kdd, psi_dd])
    pts = [_positions(P, d, R.pivot_height, q0 + q1 * t + q2 * t * t / 2) for t in (-eps, 0.0, eps)]
    acc = [(pts[2][i] - 2 * pts[1][i] + pts[0][i]) / eps**2 for i in range(2)]
    A = np.array([b + d, R.pivot_height])
    F = sum(m * (a + [0.0, P.g]) for m, a in zip((P.m_b, P.m_c), acc, strict=True))
    mom = (R.inertia_base + R.inertia_upper) * psi_dd
    for m, X, a in zip((P.m_b, P.m_c), pts[1], acc, strict=True):
        r_ = X - A
        mom += r_[1] * m * a[0] - r_[0] * m * (a[1] + P.g)  # (r × m (a + g))_y
    lever = np.array([0.0, -R.pivot_height])  # contact point − A
    return float(mom - (lever[1] * F[0] - lever[0] * F[1]))


def test_moments_about_the_axle_with_finite_differences(robot):
    """Upper body moving: moments about the axle line (not the contact line), accelerations by finite
    differences (:func:`_axle_residual`), solved for ψ̈ (the residual is affine in it)."""
    P, d = robot.params, robot.axis("left").d
    R = RigidBodyParameters(0.07, 0.23, 0.58)
    for s in _states(seed=5):
        ours, _ = _psi_dd(P, d, R, s)
        r0, r1 = _axle_residual(P, d, R, s, 0.0), _axle_residual(P, d, R, s, 1.0)
        assert ours == pytest.approx(-r0 / (r1 - r0), rel=1e-5, abs=1e-5)


def test_passive_pendulum_closed_form(robot):
    """Ground pivot, base still, bodies fixed: ψ̈ = −M g ℓ sin(ψ* − ψ) / (I_G + M ℓ²)."""
    P, d = robot.params, robot.axis("front").d
    R = RigidBodyParameters(0.0, 0.22, 0.52)
    M = P.m_b + P.m_c
    zG = (P.m_b * P.l + P.m_c * P.h) / M
    ell = math.hypot(d, zG)
    top = math.atan2(d, zG)
    I_G = R.inertia_base + R.inertia_upper + P.m_b * (P.l - zG) ** 2 + P.m_c * (P.h - zG) ** 2
    for psi in (0.0, 0.05, 0.11, 0.3, 0.6):
        expected = -M * P.g * ell * math.sin(top - psi) / (I_G + M * ell**2)
        ours, _ = _psi_dd(P, d, R, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, psi, 1.3))
        assert ours == pytest.approx(expected, rel=1e-10)


def test_rotation_keeps_the_axle_line_and_distances():
    x, z = rigid_tilt_rotation(0.3, 0.07, 0.3, 0.07, 0.4)  # a point on the axle stays
    assert float(x) == pytest.approx(0.3) and float(z) == pytest.approx(0.07)
    x, z = rigid_tilt_rotation(0.0, 0.5, 0.1, 0.07, 0.3)
    assert math.hypot(float(x) - 0.1, float(z) - 0.07) == pytest.approx(math.hypot(-0.1, 0.43))


def test_inertias_sum_to_the_whole_body(robot):
    """The whole body's tensor about its CoM summed link by link equals the two bodies' tensors plus
    the parallel-axis terms of the two body CoMs (independent sums over different groupings)."""
    table = load_link_table()
    geo = base_geometry(table)
    frames = forward_kinematics(table, geo.posture)
    base = list(table.base_links())
    upper = [n for n in table.links if n not in base]
    m_b, B, I_b = group_inertia(table, frames, base)
    m_c, C, I_c = group_inertia(table, frames, upper)
    M, G, I_all = group_inertia(table, frames, list(table.links))
    assert m_b == pytest.approx(geo.m_b) and m_c == pytest.approx(geo.m_c)
    par = np.zeros((3, 3))
    for m, X in ((m_b, B), (m_c, C)):
        r = X - G
        par += m * (r @ r * np.eye(3) - np.outer(r, r))
    np.testing.assert_allclose(I_b + I_c + par, I_all, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(I_b) > 0) and np.all(np.linalg.eigvalsh(I_c) > 0)
    # the axis directions: front axis along y, so the front value is I_yy
    Rf = rigid_body_parameters(robot, "front")
    assert Rf.inertia_base == pytest.approx(I_b[1, 1], rel=1e-9)
    assert Rf.inertia_upper == pytest.approx(I_c[1, 1], rel=1e-9)
    assert Rf.pivot_height == pytest.approx(table.mobile_base.wheel_radius)
    # radii of gyration of a humanoid's bodies: 0.05–0.3 m
    for I, m in ((Rf.inertia_base, m_b), (Rf.inertia_upper, m_c)):
        assert 0.05 < math.sqrt(I / m) < 0.3


def test_bad_parameters_and_foreign_robot(robot):
    with pytest.raises(ConfigError, match="pivot_height"):
        RigidBodyParameters(-0.01, 0.1, 0.1)
    with pytest.raises(ConfigError, match="inertia_upper"):
        RigidBodyParameters(0.0, 0.1, math.nan)
    cfg = robot.config.model_copy(update={"base": robot.config.base.model_copy(update={"mass": 30.0})})
    with pytest.raises(ConfigError, match="base.mass"):
        rigid_body_parameters(Robot(cfg), "front")
    with pytest.raises(ConfigError, match="axis"):
        rigid_body_parameters(robot, "back")


def test_viability_rigid_with_zero_additions_is_exact(robot):
    """The OCP with model 'rigid' and zero pivot height and inertias gives the 'exact' limit to 1e-6;
    with the link table's values it differs (the additions act)."""
    lim = ViabilityLimits.from_configs(robot, load_controller(ROOT / "configs/controllers/paper.yaml"))
    kw = dict(intervals=40, touchdown_time_bounds=(0.3, 0.8), base_velocity=0.3)
    exact = max_recoverable_rate(robot, "front", lim, 0.035, model="exact", **kw)
    zero = max_recoverable_rate(
        robot, "front", lim, 0.035, model="rigid", rigid=RigidBodyParameters(0.0, 0.0, 0.0), **kw
    )
    assert exact.status == zero.status == "optimal"
    assert zero.psi_dot_max == pytest.approx(exact.psi_dot_max, abs=1e-6)
    rigid = max_recoverable_rate(robot, "front", lim, 0.035, model="rigid", **kw)
    assert rigid.ok and rigid.certification_residual < 1e-3
    assert abs(rigid.psi_dot_max - exact.psi_dot_max) > 0.02
    with pytest.raises(ConfigError, match="rigid"):
        max_recoverable_rate(robot, "front", lim, 0.035, model="exact", rigid=RigidBodyParameters(0, 0, 0))


def test_cli_model_rigid(capsys):
    import json

    from toolbox.cli import main

    argv = [
        "viability",
        "--robot",
        str(ROOT / "configs/robots/pepper.yaml"),
        "--controller",
        str(ROOT / "configs/controllers/paper.yaml"),
        "--psi",
        "0.035",
        "--model",
        "rigid",
        "--intervals",
        "100",
        "--json",
    ]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"] == "rigid" and out["status"] in ("optimal", "acceptable")
    assert out["rigid"]["pivot_height"] == pytest.approx(0.07)
    assert out["touchdown_rate"] >= -out["limits"]["psi_dot_impact_limit"] - 1e-6
