"""The push-inclusive limit (toolbox.viability.push) against independent computations.

Fast tests check the model pieces (closed forms) and the argument checks; the optimal control tests
use N2 = 60 recovery intervals with a recovery of at most 1.5 s (h ≤ 25 ms) and are slow (each solve
takes 10–60 s on a loaded 2-core machine).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from toolbox.cli import main
from toolbox.exceptions import ConfigError
from toolbox.model.config import load_controller, load_robot
from toolbox.model.robot import Robot
from toolbox.viability import ViabilityLimits, max_recoverable_rate, rigid_pendulum
from toolbox.viability.ocp import dynamics
from toolbox.viability.push import back_extent, liftoff_axis, push_dynamics, push_limit, replay

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "configs/robots/pepper.yaml"
CTRL = ROOT / "configs/controllers/paper.yaml"
FAST = {"intervals": 60, "recovery_time_max": 1.5}
HEIGHT = 0.9


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot(load_robot(ROBOT))


@pytest.fixture(scope="module")
def limits(robot) -> ViabilityLimits:
    return ViabilityLimits.from_configs(robot, load_controller(CTRL))


# -- the model pieces ----------------------------------------------------------------------------


def test_push_dynamics_is_the_rigid_pendulum_at_rest_and_the_viability_model_without_push(robot):
    """At rest on the edge, ψ̈ = (F h − m g d) / I (the push's moment about the edge against gravity, the
    point masses' inertia about it); without a push, the tilted dynamics equal the viability problem's."""
    P, d = robot.params, robot.axis("front").d
    f = push_dynamics(P, d)
    inertia = rigid_pendulum(robot, "front").inertia
    for F in (0.0, 100.0, 400.0):
        psi_dd = float(f(np.zeros(8), [0, 0], F, HEIGHT * F)[0][1])
        assert psi_dd == pytest.approx((F * HEIGHT - P.total_mass * P.g * d) / inertia, rel=1e-9)
    ref = dynamics(P, d, "exact")
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = rng.uniform([0, -2, -1, -2, -4, -0.1, -1, -3], [0.6, 2, 1, 2, 4, 0.1, 1, 3])
        u = rng.uniform(-50, 50, 2)
        np.testing.assert_allclose(np.asarray(f(x, u, 0.0, 0.0)[0]), np.asarray(ref(x, u)[0]), atol=1e-10)
        np.testing.assert_allclose(float(f(x, u, 0.0, 0.0)[1]), float(ref(x, u)[1]), rtol=1e-10)


def test_rigid_push_dynamics_at_rest_on_the_edge_is_the_axle_pendulum(robot):
    """Rigid body ('rigid': pivot at the axle line at height r above the edge, inertias I_b, I_c), at rest
    at ψ = 0 with the push F at height h: the moment balance about the ground contact line, the points
    turning about the axle (acceleration ψ̈ (z − r, d) of a CoM at height z, d behind the edge), gives
    ψ̈ = (F h − m g d) / (Σ m_i (z_i (z_i − r) + d²) + I_b + I_c); r = 0 and no inertia give the
    two-mass model's push dynamics."""
    from toolbox.model.rigid_tilt import RigidBodyParameters, rigid_body_parameters

    P, d = robot.params, robot.axis("front").d
    R = rigid_body_parameters(robot, "front")
    f = push_dynamics(P, d, R)
    r = R.pivot_height
    denom = sum(m * (z * (z - r) + d**2) for m, z in ((P.m_b, P.l), (P.m_c, P.h)))
    denom += R.inertia_base + R.inertia_upper
    for F in (0.0, 150.0, 450.0):
        psi_dd = float(f(np.zeros(8), [0, 0], F, HEIGHT * F)[0][1])
        assert psi_dd == pytest.approx((F * HEIGHT - P.total_mass * P.g * d) / denom, rel=1e-9)
    flat = push_dynamics(P, d, RigidBodyParameters(0.0, 0.0, 0.0))
    ref = push_dynamics(P, d)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.uniform([0, -2, -1, -2, -4, -0.1, -1, -3], [0.6, 2, 1, 2, 4, 0.1, 1, 3])
        u, F = rng.uniform(-50, 50, 2), float(rng.uniform(0, 300))
        for a, b in zip(flat(x, u, F, HEIGHT * F), ref(x, u, F, HEIGHT * F), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-9)


def test_three_wheel_cop_is_the_zmp_with_the_push_moment(robot):
    """On three wheels, the CoP along x relative to the base centre is the ZMP of the two point masses at
    their bar heights, shifted forward by h F / (m g) for a push F at height h (moment balance)."""
    P, d = robot.params, robot.axis("front").d
    f = push_dynamics(P, d)
    m = P.m_b + P.m_c
    for k, bdd, kdd, F in ((0.0, 0.0, 0.0, 50.0), (0.05, 2.0, -1.0, 120.0), (-0.08, -3.0, 2.5, 0.0)):
        x = np.array([0, 0, 0.3, 0.5, bdd, k, 0.2, kdd])
        zmp = (P.m_c * P.g * k - P.m_b * P.l * bdd - P.m_c * P.h * (bdd + kdd) + HEIGHT * F) / (m * P.g)
        assert float(f(x, [0, 0], F, HEIGHT * F)[3]) == pytest.approx(zmp, abs=1e-12)
        assert np.all(np.asarray(f(x, [1.0, 2.0], F, HEIGHT * F)[2])[:2] == 0.0)  # ψ held on the ground


def test_liftoff_axis_and_triangle_extent_from_the_wheel_positions(robot):
    """A push from behind lifts the robot about the front edge with gain 1; a push to the left about the
    left edge (back – front-left wheels), with gain its normal's y; the triangle reaches back to the
    back wheel."""
    assert liftoff_axis(robot, 0.0) == ("front", pytest.approx(1.0))
    back, fl = np.array([-0.1725, 0.0]), np.array([0.0875, 0.155])
    edge = (fl - back) / np.linalg.norm(fl - back)
    normal = np.array([-edge[1], edge[0]])
    axis, gain = liftoff_axis(robot, math.pi / 2)
    assert axis == "left" and gain == pytest.approx(normal[1], abs=1e-3)
    assert back_extent(robot, "front") == pytest.approx(0.1725, abs=1e-3)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"duration": 0.0}, "push duration"),
        ({"height": -1.0}, "push height"),
        ({"profile": "box"}, "push profile"),
        ({"gain": 0.0}, "gain"),
        ({"model": "linear"}, "model"),
        ({"base_velocity": 3.0}, "base_velocity"),
        ({"intervals": 5}, "intervals"),
    ],
)
def test_bad_arguments_are_one_line_config_errors(robot, limits, kw, message):
    args = {"duration": 0.05, "height": HEIGHT, **kw}
    with pytest.raises(ConfigError, match=message) as exc:
        push_limit(robot, "front", limits, args.pop("duration"), args.pop("height"), **args)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--push-duration", "0.05"], "--push-height"),
        (["--push-duration", "-1", "--push-height", "0.9"], "push duration"),
        (["--push-duration", "0.05", "--push-height", "0.9", "--push-direction", "up"], "--push-direction"),
        (["--push-duration", "0.05", "--push-height", "0.9", "--psi", "0.1"], "do not apply"),
        (["--push-profile", "half_sine", "--psi", "0.1"], "need --push-duration"),
    ],
)
def test_cli_bad_push_arguments_exit_2_with_one_line(capsys, extra, message):
    code = main(["viability", "--robot", str(ROBOT), "--controller", str(CTRL), *extra])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and "\n" not in err


def test_cell_push_limit_solves_once_per_push_shape(tmp_path, robot, monkeypatch):
    """The map caches F_lim per problem (robot, limits, axis, push shape, start speed): a second variant
    with the same touchdown bound reads it, another touchdown bound solves again."""
    import toolbox.viability.push as push_module
    from toolbox.experiments.recovery_map import cell_push_limit

    calls = []

    def fake(robot, axis, limits, duration, height, **kw):
        calls.append((axis, limits.psi_dot_impact_limit, kw["gain"], kw["base_velocity"]))
        raise ConfigError("fake: not solved")

    monkeypatch.setattr(push_module, "push_limit", fake)
    ctrl = load_controller(CTRL)
    kw = {"direction": "side", "duration": 0.2, "height": HEIGHT, "profile": "constant", "speed": 0.5}
    a = cell_push_limit(robot, ctrl, cache=tmp_path, **kw)
    b = cell_push_limit(robot, ctrl, cache=tmp_path, **kw)
    # the driving cell first solves (and caches) the same push from standing, its warm start
    assert len(calls) == 2 and not a["cached"] and b["cached"] and b["force"] is None
    assert calls[0][3] == 0.0
    axis, _, gain, v = calls[1]
    assert axis == "left" and v == pytest.approx(0.5 * robot.axis("left").normal[0])
    assert cell_push_limit(robot, ctrl, cache=tmp_path, **{**kw, "speed": 0.0})["cached"]
    other = ctrl.model_copy(
        update={"supervisor": ctrl.supervisor.model_copy(update={"psi_dot_impact_limit": 0.5})}
    )
    cell_push_limit(robot, other, cache=tmp_path, **kw)
    assert len(calls) == 4 and calls[3][1] == 0.5


# -- the optimal control problem -----------------------------------------------------------------


def _plant_recovers(robot: Robot, force: float, duration: float, limit: float, model: str = "ideal") -> bool:
    """The reduced plant (``model``) with the actuators holding still (zero commands) and the push from
    behind: not fallen, back on three wheels after 6 s, every touchdown at ψ̇ ≥ −limit."""
    from toolbox.plants.base import Command, Push
    from toolbox.plants.reduced import ReducedPlant, ReducedPlantConfig

    plant = ReducedPlant(robot, ReducedPlantConfig(model=model))
    plant.reset()
    push = Push(force=(force, 0.0, 0.0), height=HEIGHT, start=0.0, duration=duration)
    state = plant.truth()
    for _ in range(600):
        state = plant.step(Command(), 0.01, [push])
        if state.fallen:
            return False
    rates = [e.psi_dot for e in plant.events if e.kind == "touchdown"]
    return state.tilt_axis is None and all(r >= -limit for r in rates)


@pytest.mark.slow
def test_passive_push_limit_matches_the_bisection_of_the_unactuated_plant(robot):
    """No actuation (zero velocity, acceleration, reach and upper-body jerk): F_lim is the largest push
    the robot survives by itself, found independently by bisection of the reduced plant (its own
    three-wheel phase, lift-off and touchdown logic) with the push. Tolerance 1 %: the bisection stops at
    0.2 %, and the plant samples the push at the end of its last sub-step (force 0 there)."""
    limit = 0.5  # rad/s: a touchdown bound well below the top of the passive pendulum (0.83 rad/s)
    passive = ViabilityLimits(0.0, 0.0, None, (0.0, 0.0), limit, upper_body_jerk=0.0)
    duration = 0.1
    res = push_limit(robot, "front", passive, duration, HEIGHT, **FAST)
    assert res.ok and res.certification_residual < 1e-3
    lo, hi = 10.0, 1000.0
    assert _plant_recovers(robot, lo, duration, limit) and not _plant_recovers(robot, hi, duration, limit)
    while hi - lo > 0.002 * lo:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _plant_recovers(robot, mid, duration, limit) else (lo, mid)
    assert res.force_max == pytest.approx(0.5 * (lo + hi), rel=0.01)
    assert res.touchdown_rate == pytest.approx(-limit, abs=1e-3)  # the touchdown bound is what binds


@pytest.mark.slow
def test_passive_rigid_push_limit_matches_the_bisection_of_the_unactuated_rigid_plant(robot):
    """The same with ``model='rigid'`` (axle pivot, the link table's inertias) against the reduced plant's
    own rigid model (``plant: {reduced: {model: rigid}}``). (Measured: 57.8 N against 58.1 N for the
    two-mass model: for this passive push the axle pivot's longer lever and the inertias nearly cancel.)"""
    limit = 0.5
    passive = ViabilityLimits(0.0, 0.0, None, (0.0, 0.0), limit, upper_body_jerk=0.0)
    duration = 0.1
    res = push_limit(robot, "front", passive, duration, HEIGHT, model="rigid", **FAST)
    assert res.ok and res.model == "rigid" and res.certification_residual < 1e-3
    lo, hi = 10.0, 1000.0
    ok = _plant_recovers
    assert ok(robot, lo, duration, limit, "rigid") and not ok(robot, hi, duration, limit, "rigid")
    while hi - lo > 0.002 * lo:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(robot, mid, duration, limit, "rigid") else (lo, mid)
    assert res.force_max == pytest.approx(0.5 * (lo + hi), rel=0.01)


@pytest.fixture(scope="module")
def optimum(robot, limits):
    return push_limit(robot, "front", limits, 0.05, HEIGHT, **FAST)


@pytest.mark.slow
def test_replayed_inputs_recover_below_the_limit_and_fall_above_it(robot, limits, optimum):
    """The optimum's base and upper-body motion, replayed open loop on the reduced plant with the push
    (its own lift-off, 3-D dynamics, touchdown logic): recovers at 0.98 F_lim, falls at 1.02 F_lim. The
    same inputs cannot survive more: F_lim is a maximum for them. The fine RK4 replay of the problem's
    own phases reproduces the optimum."""
    from toolbox.experiments.viability_check import certify_push_on_plant

    assert optimum.ok and optimum.certification_residual < 1e-3
    fine = replay(robot, "front", optimum)
    assert abs(fine[-1, 0]) < 1e-3 and fine[-1, 1] >= -limits.psi_dot_impact_limit - 1e-3
    below = certify_push_on_plant(robot, optimum, limits, force=0.98 * optimum.force_max)
    at = certify_push_on_plant(robot, optimum, limits)
    above = certify_push_on_plant(robot, optimum, limits, force=1.02 * optimum.force_max)
    assert below.recovered and at.recovered
    assert not above.recovered
    assert at.psi_max == pytest.approx(float(np.max(optimum.trajectory["psi"])), abs=0.01)


@pytest.mark.slow
def test_short_push_impulse_matches_the_rest_start_limit(robot, limits):
    """For a 10 ms push the angular impulse F_lim D h about the edge gives ψ̇ = F_lim D h / I ≈ ψ̇_max(ψ=0)
    of the rest-start problem (toolbox.viability.ocp, same limits and recovery time bound). Tolerance
    5 %: during the push gravity and the actuation change the angular momentum by at most
    (m g d + (m_b l + m_c h) a_max) D / I ≈ 0.09 rad/s (4 % of ψ̇_max), and ψ ≈ 0.01 rad at its end.
    Sharper, by the principle of optimality: the optimum's push-end state lies on the boundary of the
    viable region, ψ̇_end ≈ ψ̇_max(push-end state) within 2 % (that problem starts with k̈ = 0)."""
    D = 0.01
    res = push_limit(robot, "front", limits, D, HEIGHT, push_intervals=10, **FAST)
    ref = max_recoverable_rate(robot, "front", limits, 0.0, intervals=60, touchdown_time_bounds=(0.3, 1.5))
    assert res.ok and ref.ok
    inertia = rigid_pendulum(robot, "front").inertia
    assert res.force_max * D * HEIGHT / inertia == pytest.approx(ref.psi_dot_max, rel=0.05)
    e = res.push_end
    at_end = max_recoverable_rate(
        robot,
        "front",
        limits,
        e["psi"],
        base_velocity=e["b_vel"],
        base_acceleration=float(np.clip(e["b_acc"], -limits.base_acceleration, limits.base_acceleration)),
        upper_body_offset=float(np.clip(e["offset"], *limits.reach)),  # IPOPT meets bounds to ~1e-8
        upper_body_velocity=e["offset_vel"],
        intervals=60,
        touchdown_time_bounds=(0.3, 1.5),
    )
    assert at_end.ok and e["psi_dot"] == pytest.approx(at_end.psi_dot_max, rel=0.02)


@pytest.mark.slow
def test_limit_decreases_with_duration_and_grows_with_each_limit(robot, limits, optimum):
    """F_lim of a 0.2 s push < that of a 0.05 s push; halving the base acceleration, a quarter of the base
    velocity, half the reach: each lowers F_lim. (An upper-body jerk bound of 10 m/s³ instead of 50 did
    not converge in IPOPT's 3000 iterations: status 'failed', not tested.)"""
    longer = push_limit(robot, "front", limits, 0.2, HEIGHT, **FAST)
    assert longer.ok and longer.force_max < optimum.force_max
    assert longer.force_max * 0.2 > optimum.force_max * 0.05  # but its impulse is larger (gravity, actuation)
    for change in (
        {"base_acceleration": 2.0},
        {"base_velocity": 0.5},
        {"reach": (-0.05, 0.05)},
    ):
        weaker = push_limit(robot, "front", dataclasses.replace(limits, **change), 0.05, HEIGHT, **FAST)
        assert weaker.ok, change
        assert weaker.force_max < optimum.force_max * 0.995, change


def _closed_loop_recovers(direction: str, duration: float, speed: float, force: float) -> bool:
    """recovery.yaml on the reduced plant, driving forward at ``speed`` m/s, a constant push of ``force``
    N at 0.9 m from ``direction`` (the recovery map's cell, start 0.2 s, 4 s run): recovered?"""
    from toolbox.experiments.recovery_map_spec import DIRECTIONS
    from toolbox.experiments.runner import run_scenario
    from toolbox.experiments.scenario import mpcs_for, parse_scenario

    a = math.radians(DIRECTIONS[direction])
    data = {
        "name": "cell",
        "description": "a recovery-map cell at one force",
        "robot": str(ROBOT),
        "controller": str(ROOT / "configs/controllers/recovery.yaml"),
        "backend": "reduced",
        "duration": 4.0,
        "initial": {"base_velocity": [speed, 0.0]},
        "reference": {"base_velocity": [speed, 0.0]},
        "pushes": [
            {
                "force": [force * math.cos(a), force * math.sin(a), 0.0],
                "height": HEIGHT,
                "start": 0.2,
                "duration": duration,
                "profile": "constant",
            }
        ],
    }
    sc = parse_scenario(data, ROOT / "scenarios" / "cell.yaml")
    return bool(run_scenario(sc, backend="reduced", mpcs=mpcs_for(sc)).summary["recovered"])


@pytest.mark.slow
@pytest.mark.parametrize("direction, force", [("diagonal", 510.0), ("side", 440.0)])
def test_cell_push_limit_is_above_a_push_the_closed_loop_recovers(robot, direction, force):
    """F_lim bounds every controller: the recovery-map cells (0.05 s, driving at 0.5 m/s) whose single
    IPOPT start failed (diagonal) or stopped at 360 N (side) while recovery.yaml on the reduced plant
    recovers 510 N / 440 N there (checked here, independently of the limit). With the push posed along
    the tilt direction and the map's starts, F_lim is at least that force; the diagonal push is the push
    from behind scaled by 1 / (n·û) (the same problem)."""
    from toolbox.experiments.recovery_map import cell_push_limit

    assert _closed_loop_recovers(direction, 0.05, 0.5, force)
    ctrl = load_controller(ROOT / "configs/controllers/recovery.yaml")
    kw = {"duration": 0.05, "height": HEIGHT, "profile": "constant", "speed": 0.5}
    lim = cell_push_limit(robot, ctrl, direction=direction, **kw)
    assert lim["force"] is not None and lim["force"] >= force, lim.get("starts")
    if direction == "diagonal":
        behind = cell_push_limit(robot, ctrl, direction="behind", **kw)
        assert lim["force"] * lim["gain"] == pytest.approx(behind["force"], rel=1e-6)
