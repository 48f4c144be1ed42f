"""The reduced plant's rigid-body options (``ReducedPlantConfig.model``) against closed forms.

The robot released at rest while tilted, the wheels holding (zero command: the axle line stays), is a
rigid body turning about a fixed line A (the ground edge, or the wheel axle at height r above it). By
hand: Newton (F = M a_G) and Euler about the whole CoM G (I_G ψ̈ = moment of the contact force at the
ground point below A and of the push), with a_G = ψ̈ ŷ × (G − A) at rest, give

    ψ̈ = [((P − G) × (M g ẑ − F))_y + ((Q − G) × F)_y] / (I_G + M (|ρ|² + r ρ_z))

(:func:`released_psi_dd`), ρ = G − A, P the contact point below A, Q the push point, F the push.
The tip angle where ψ̈ = 0 without a push is where G is above the contact point:
tan ψ* = d / (z_G − r), whatever the inertia. The inertias are the link table's
(:func:`toolbox.model.rigid_tilt.rigid_body_parameters`, itself checked link by link in
``tests/test_rigid_tilt.py``); everything else is computed here from the robot parameters.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolbox.model.rigid_tilt import rigid_body_parameters
from toolbox.plants import Command, Push, ReducedPlant, ReducedPlantConfig

MODELS = ("ideal", "inertia", "axle", "rigid")


@pytest.fixture(scope="module")
def plants(robot):
    return {m: ReducedPlant(robot, ReducedPlantConfig(model=m)) for m in MODELS}


def _effects(robot, model: str, axis: str) -> tuple[float, float]:
    """(pivot height r, I_b + I_c) the model should use."""
    full = rigid_body_parameters(robot, axis)
    r = full.pivot_height if model in ("axle", "rigid") else 0.0
    inertia = full.inertia_base + full.inertia_upper if model in ("inertia", "rigid") else 0.0
    return r, inertia


def released_psi_dd(robot, d: float, r: float, inertia: float, psi: float, push=0.0, height=0.9) -> float:
    """ψ̈ of the rigid body (base and upper body centred, no offset) released at rest at ψ, turning
    about the fixed line A = (d, r) (x along the edge's outward normal), a horizontal push ``push`` (N,
    along x) on the body's line through the base CoM at bar height ``height``."""
    P = robot.params
    M = P.m_b + P.m_c
    c, s = math.cos(psi), math.sin(psi)
    A = np.array([d, r])

    def rotate(x_bar, z_bar):
        dx, dz = x_bar - d, z_bar - r
        return A + np.array([dx * c + dz * s, dz * c - dx * s])

    B, C, Q = rotate(0.0, P.l), rotate(0.0, P.h), rotate(0.0, height)
    G = (P.m_b * B + P.m_c * C) / M
    I_G = inertia + P.m_b * np.sum((B - G) ** 2) + P.m_c * np.sum((C - G) ** 2)
    rho, lever, arm = G - A, np.array([d, 0.0]) - G, Q - G
    # Euler about G along y, (u × f)_y = u_z f_x − u_x f_z; contact force = M (a_G + g ẑ) − push,
    # a_G = ψ̈ (ρ_z, −ρ_x)
    f_push = np.array([push, 0.0])
    const = lever[1] * (-f_push[0]) - lever[0] * M * P.g + (arm[1] * f_push[0] - arm[0] * f_push[1])
    coeff = M * (lever[1] * rho[1] + lever[0] * rho[0])  # lever × M a_G per unit ψ̈
    return const / (I_G - coeff)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("axis", ["front", "left"])
def test_release_acceleration(robot, plants, model, axis):
    plant = plants[model]
    d = float(robot.support_polygon.offsets[["front", "left", "right"].index(axis)])
    r, inertia = _effects(robot, model, axis)
    n = np.asarray(robot.axis(axis).normal, float)
    for psi in (0.0, 0.05, 0.15, 0.3):
        state = plant.reset(tilt_axis=axis, psi=psi)
        assert state.psi_ddot == pytest.approx(released_psi_dd(robot, d, r, inertia, psi), rel=1e-9)
        for force in (150.0, -80.0):
            push = Push(force=(force * n[0], force * n[1], 0.0), height=0.9, start=0.0, duration=1.0)
            state = plant.step(Command(), 0.0, [push])  # no time passes: the push's ψ̈ at release
            expected = released_psi_dd(robot, d, r, inertia, psi, push=force, height=0.9)
            assert state.psi_ddot == pytest.approx(expected, rel=1e-9)


def test_effects_are_switched_as_documented(robot, plants):
    d = float(robot.support_polygon.offsets[0])
    values = {m: plants[m].reset(tilt_axis="front", psi=0.05).psi_ddot for m in MODELS}
    # the axle pivot raises the CoM's lever (tips earlier), the inertia slows the fall back
    assert values["axle"] < values["ideal"] < values["inertia"]
    assert values["axle"] < values["rigid"] < values["inertia"]
    assert released_psi_dd(robot, d, 0.0, 0.0, 0.05) == pytest.approx(values["ideal"], rel=1e-12)


@pytest.mark.parametrize("model", ["ideal", "rigid"])
def test_tip_angle_as_geometry_says(robot, plants, model):
    """Released at rest just below ψ* = atan(d / (z_G − r)) the robot comes back to three wheels, just
    above it it falls (the simulated plant, not only ψ̈ at release)."""
    P = robot.params
    d = float(robot.support_polygon.offsets[0])
    r, _ = _effects(robot, model, "front")
    z_G = (P.m_b * P.l + P.m_c * P.h) / (P.m_b + P.m_c)
    tip = math.atan2(d, z_G - r)
    plant = plants[model]
    assert plant.reset(tilt_axis="front", psi=tip).psi_ddot == pytest.approx(0.0, abs=1e-9)
    for psi0, comes_back in ((tip - 0.01, True), (tip + 0.01, False)):
        plant.reset(tilt_axis="front", psi=psi0)
        state = plant.step(Command(), 3.0, [])
        assert (state.tilt_axis is None) == comes_back
        assert state.fallen == (not comes_back)
        if comes_back:
            assert plant.events[-1].kind == "touchdown"


def test_ideal_is_the_default_and_three_wheels_are_unchanged(robot, plants):
    assert ReducedPlantConfig().model == "ideal"
    push = Push(force=(15.0, 5.0, 0.0), height=0.9, start=0.0, duration=0.3, profile="half_sine")
    cmd = Command(base_velocity=np.array([0.05, 0.0]))
    states = {}
    for m in MODELS:
        plants[m].reset()
        states[m] = plants[m].step(cmd, 0.3, [push])
        assert states[m].tilt_axis is None  # a small push: no lift-off
    for m in MODELS[1:]:
        np.testing.assert_array_equal(states[m].b, states["ideal"].b)
        np.testing.assert_allclose(states[m].cop, states["ideal"].cop, atol=1e-12)


def test_general_rigid_dynamics_without_the_additions_is_the_two_mass_model(robot):
    """Any bar motion, heading and pushes: r = 0 and zero inertias give tilt_dynamics_exact."""
    from toolbox.model.equations import tilt_dynamics_exact
    from toolbox.model.rigid_tilt import RigidBodyParameters, rigid_tilt_dynamics_exact

    P, d = robot.params, robot.axis("left").d
    rng = np.random.default_rng(11)
    for _ in range(10):
        q = rng.uniform(-0.5, 0.5, 6)
        q[5] = rng.uniform(0.0, 0.6)
        qd, qdd = rng.uniform(-2.0, 2.0, 6), rng.uniform(-4.0, 4.0, 5)
        F = rng.uniform(-200.0, 200.0, 3)
        G = F * rng.uniform(0.3, 1.2)
        ours = rigid_tilt_dynamics_exact(P, d, RigidBodyParameters(0.0, 0.0, 0.0), q, qd, qdd, F, G)
        ref = tilt_dynamics_exact(P, d, q, qd, qdd, F, G)
        for a, b in zip(ours, ref, strict=True):
            np.testing.assert_allclose(np.ravel(a.full()), np.ravel(b.full()), rtol=1e-10, atol=1e-9)
