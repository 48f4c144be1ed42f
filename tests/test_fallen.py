"""Fallen means fallen: the recoverable-region bounds, the supervisor's region criterion, and the run
summary's plant truth (``fell``) reported apart from the supervisor giving up.

The bounds are checked against independent computations: the passive one against the energy test of
the exact-rotation impact estimator, the actuated one against an ODE integration of the exact tilt
dynamics (3)–(5) under the best constant action, bisected on the initial rate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from toolbox.control.impact import ExactRotationImpactEstimator, make_impact_estimator
from toolbox.control.recovery_bound import (
    RecoveryBound,
    actuated_outer_bound,
    passive_bound,
    supervisor_bound,
)
from toolbox.control.supervisor import FALLEN, TILT, Supervisor
from toolbox.exceptions import ConfigError
from toolbox.experiments.runner import _plant_fell, run_scenario
from toolbox.experiments.scenario import Scenario, load_scenario
from toolbox.model.config import load_controller, load_robot, parse_controller
from toolbox.model.equations import tilt_dynamics_along_direction
from toolbox.model.robot import Robot

from .conftest import CONTROLLER_YAML, ROBOT_YAML, ROOT, SCENARIOS


def _with_supervisor(**changes):
    cfg = load_controller(CONTROLLER_YAML)
    data = cfg.model_dump()
    data["supervisor"].update(changes)
    return parse_controller(data)


# ---- the bounds -------------------------------------------------------------------------------------


@pytest.mark.parametrize("axis", ["front", "left"])
def test_passive_bound_is_the_energy_test_of_the_exact_rotation(robot, axis):
    bound = passive_bound(robot, axis)
    est = ExactRotationImpactEstimator(robot.params, robot.axis(axis).d)
    checked = 0
    for psi in np.linspace(0.0, 0.6, 13):
        top = bound.psi_dot_max_at(psi)
        for rate in np.linspace(0.0, 2.0, 41):
            if abs(rate - top) < 0.01:  # the table's interpolation error is below 1e-2 rad/s
                continue
            assert bound.contains(psi, rate) == est.predict(psi, rate).touchdown, (psi, rate, top)
            checked += 1
    assert checked > 400


def _best_constant_action_recovers(robot, axis, psi0, rate0) -> bool:
    """Integrate ψ̈ of the exact model with the base at +a_max and the upper body at −k held (the action
    that decelerates the tilt most): True if ψ̇ reaches 0 while ψ̈ < 0 (it turns back)."""
    geom, P = robot.axis(axis), robot.params
    k, a = robot.reach_along(geom.normal), robot.limits.base_acceleration

    def exact(psi):
        return float(tilt_dynamics_along_direction(P, geom.d, 0, 0, a, -k, 0, 0, psi, 0)[0])

    # a rigid body about a pivot under constant gravity and pivot acceleration: ψ̈ = α cos ψ + β sin ψ
    alpha, beta = exact(0.0), exact(math.pi / 2)
    assert exact(0.7) == pytest.approx(alpha * math.cos(0.7) + beta * math.sin(0.7), abs=1e-9)

    def stop(t, y):
        return y[1]

    def over(t, y):
        return y[0] - 1.5

    stop.terminal, stop.direction, over.terminal = True, -1, True
    sol = solve_ivp(
        lambda t, y: [y[1], alpha * math.cos(y[0]) + beta * math.sin(y[0])],
        (0.0, 10.0),
        [psi0, rate0],
        events=(stop, over),
        rtol=1e-8,
        atol=1e-10,
    )
    if not sol.t_events[0].size:
        return False
    psi_stop = sol.y_events[0][0][0]
    return alpha * math.cos(psi_stop) + beta * math.sin(psi_stop) < 0.0


@pytest.mark.parametrize("axis", ["front", "right"])
def test_actuated_outer_bound_agrees_with_a_simulated_best_action(robot, axis):
    bound = actuated_outer_bound(robot, axis)
    delta = float(bound.source.split("delta=")[1].split(" ")[0])
    for psi0 in (0.0, 0.15, 0.3):
        lo, hi = 0.0, 4.0
        for _ in range(16):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _best_constant_action_recovers(robot, axis, psi0, mid) else (lo, mid)
        # the table is the fixed-action limit shifted by the offset allowance delta
        assert bound.psi_dot_max_at(psi0 + delta) == pytest.approx(lo, abs=0.02), psi0


def test_actuated_dynamics_do_not_depend_on_the_tilt_rate(robot):
    geom, P = robot.axis("front"), robot.params
    for psi, a, o in ((0.1, 4.0, -0.1), (0.4, -4.0, 0.05)):
        v = [float(tilt_dynamics_along_direction(P, geom.d, 0, 0, a, o, 0, 0, psi, r)[0]) for r in (0, 3)]
        assert v[0] == pytest.approx(v[1], abs=1e-9)


def test_outer_bound_contains_the_passive_region(robot):
    for axis in ("front", "left", "right"):
        outer, passive = actuated_outer_bound(robot, axis), passive_bound(robot, axis)
        grid = np.linspace(0.0, 1.5, 61)
        assert all(outer.psi_dot_max_at(p) >= passive.psi_dot_max_at(p) for p in grid)


def test_bad_tables_are_refused():
    with pytest.raises(ConfigError, match="start at 0"):
        RecoveryBound("front", np.array([0.1, 0.2]), np.array([1.0, 0.0]), "x")
    with pytest.raises(ConfigError, match="axis"):
        RecoveryBound("back", np.array([0.0, 0.2]), np.array([1.0, 0.0]), "x")


# ---- the supervisor ---------------------------------------------------------------------------------

_TABLE = RecoveryBound("front", np.array([0.0, 0.2, 0.4]), np.array([2.0, 1.0, -1.0]), "test table")


def _region_supervisor(confirm: float = 0.1, margin: float = 0.2) -> Supervisor:
    cfg = _with_supervisor(
        fallen_criterion="region", fallen_confirm_time=confirm, fallen_rate_margin=margin
    ).supervisor
    rob = Robot(load_robot(ROBOT_YAML))
    return Supervisor(
        cfg,
        lambda axis: make_impact_estimator(cfg.impact_estimator, rob, axis),
        bound_factory=lambda axis: RecoveryBound(axis, _TABLE.psi, _TABLE.psi_dot_max, "test table"),
    )


def test_region_criterion_fallen_outside_not_inside():
    # ψ̇_max(0.3) = 0 from the table: 0.15 rad/s is inside (with the 0.2 margin), 0.25 outside
    sup = _region_supervisor(confirm=0.0)
    assert sup.update(0.0, 0.3, 0.15, "front").state == TILT
    d = sup.update(0.02, 0.3, 0.25, "front")
    assert d.state == FALLEN and d.changed and "psi_dot_max" in d.reason and "test table" in d.reason
    sup = _region_supervisor(confirm=0.0)
    assert sup.update(0.0, 0.45, -2.0, "front").state == FALLEN  # beyond the table's last angle
    # the old angle is not used: 0.44 rad coming back at -1.5 rad/s is inside (ψ̇_max -1 + 0.2 margin)
    sup = _region_supervisor(confirm=0.0)
    assert sup.update(0.0, 0.39, -1.5, "front").state != FALLEN


def test_region_criterion_needs_the_state_outside_for_the_confirm_time():
    sup = _region_supervisor(confirm=0.1)
    states = [sup.update(0.02 * k, 0.1, 3.0, "front").state for k in range(5)]  # 0 .. 0.08 s outside
    assert FALLEN not in states
    assert sup.update(0.10, 0.1, 0.5, "front").state != FALLEN  # back inside: the timer restarts
    states = [sup.update(0.12 + 0.02 * k, 0.1, 3.0, "front").state for k in range(6)]
    assert states[:5] == [TILT] * 5 and states[5] == FALLEN  # 0.12 .. 0.22 s: 0.1 s outside
    assert sup.transitions[-1].t == pytest.approx(0.22)


def test_region_config_is_checked():
    with pytest.raises(ConfigError, match="fallen_region"):
        _with_supervisor(fallen_region={"front": "x.json"})
    with pytest.raises(ConfigError, match="fallen_criterion"):
        _with_supervisor(fallen_criterion="lookup")
    with pytest.raises(ConfigError, match="region file not found"):
        from toolbox.control.controller import Controller

        ctrl = _with_supervisor(
            fallen_criterion="region", fallen_region={"front": "nowhere/pepper_front.json"}
        )
        Controller(Robot(load_robot(ROBOT_YAML)), ctrl, mpcs={})


def test_paper_config_keeps_the_angle_criterion():
    cfg = load_controller(CONTROLLER_YAML).supervisor
    assert cfg.fallen_criterion == "angle" and cfg.fallen_angle == 0.45


# ---- the run summary: plant truth vs the supervisor ------------------------------------------------


def _reduced(name: str, **supervisor) -> Scenario:
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    ctrl = _with_supervisor(**supervisor) if supervisor else sc.controller_config
    spec = sc.spec.model_copy(update={"backend": "reduced"})
    return Scenario(spec, sc.path, sc.robot_config, ctrl)


def test_supervisor_giving_up_on_a_standing_robot_is_not_a_fall(paper_mpcs):
    # the weak push lands by itself (it never needs the tilt MPC); a supervisor giving up at 0.03 rad
    # stops the base, and the robot still comes back on three wheels
    r = run_scenario(_reduced("weak_push", fallen_angle=0.03), mpcs=paper_mpcs)
    s, a = r.summary, r.log
    assert not a["fallen"].any() and a["tilt_axis"][-1] < 0 and a["psi"].max() > 0.03  # the plant's log
    assert s["supervisor_gave_up"] is not None and "fallen_angle" in s["supervisor_gave_up"]["reason"]
    assert s["final_state"] == FALLEN
    assert not s["fell"] and s["fell_reason"] is None and not s["recovered"]
    assert s["outcome"] == "gave_up_standing"


def test_recovered_run_has_no_give_up(paper_mpcs):
    s = run_scenario(_reduced("medium_push"), mpcs=paper_mpcs).summary
    assert (
        s["recovered"] and not s["fell"] and s["supervisor_gave_up"] is None and s["outcome"] == "recovered"
    )


def test_a_robot_that_truly_falls_still_reports_fell_with_the_region_criterion(paper_mpcs):
    r = run_scenario(_reduced("strong_push", fallen_criterion="region"), mpcs=paper_mpcs)
    s, a = r.summary, r.log
    k = int(np.argmax(a["fallen"]))
    assert a["fallen"][k] and a["psi"][k] > 1.4  # the reduced plant lies at π/2 − 0.05
    assert s["fell"] and s["fell_reason"] == "lying" and s["fell_t"] == pytest.approx(a["t"][k])
    assert s["outcome"] == "fell" and not s["recovered"]
    gave_up = s["supervisor_gave_up"]
    assert gave_up is not None and "psi_dot_max" in gave_up["reason"] and gave_up["t"] < s["fell_t"]


def test_fell_at_the_end_of_a_run_from_an_unrecoverable_state(robot):
    n = 5
    log = {
        "t": np.arange(n) * 0.02,
        "fallen": np.zeros(n, bool),
        "tilt_axis": np.zeros(n, int),
        "psi": np.full(n, 0.3),
        "psi_dot": np.full(n, 0.5),
    }
    # 0.3 rad at 0.5 rad/s: past the passive top (ψ* ≈ 0.22 rad) but well inside the actuated bound
    assert _plant_fell(log, robot, gave_up=True) == (True, "unrecoverable_at_end", 0.08)
    assert _plant_fell(log, robot, gave_up=False) == (False, None, None)
    log["psi_dot"][-1] = 5.0
    assert _plant_fell(log, robot, gave_up=False)[:2] == (True, "unrecoverable_at_end")
    log["tilt_axis"][-1] = -1
    assert _plant_fell(log, robot, gave_up=True) == (False, None, None)
    assert not math.isnan(actuated_outer_bound(robot, "front").psi_dot_max_at(0.0))


@pytest.mark.slow
def test_pybullet_low_push_the_supervisor_gives_up_but_the_robot_stands(paper_mpcs):
    """Issue 11's case: 250 N half-sine for 0.15 s at 0.4 m throws the PyBullet base to ψ ≈ 0.5 rad; the
    paper's supervisor gives up at fallen_angle 0.45 rad, the robot comes back down by itself."""
    pytest.importorskip("pybullet")
    sc = load_scenario(SCENARIOS / "medium_push.yaml")
    push = {"force": (250.0, 0.0, 0.0), "height": 0.4, "start": 0.2, "duration": 0.15, "profile": "half_sine"}
    spec = sc.spec.model_copy(update={"name": "low_push", "pushes": [type(sc.spec.pushes[0])(**push)]})
    r = run_scenario(Scenario(spec, sc.path, sc.robot_config, sc.controller_config), mpcs=paper_mpcs)
    s, a = r.summary, r.log
    assert a["psi"].max() > 0.45  # beyond the paper's fallen_angle
    assert not a["fallen"].any() and a["tilt_axis"][-1] < 0 and a["wheels_in_contact"][-1] == 3
    assert s["supervisor_gave_up"] is not None and "fallen_angle" in s["supervisor_gave_up"]["reason"]
    assert not s["fell"] and s["outcome"] == "gave_up_standing" and not s["recovered"]


# ---- the shipped viability region file ----------------------------------------------------------

REGION_FRONT = "configs/viability/pepper_front.json"
SHIPPED_REGIONS = sorted(p.stem.split("_")[1] for p in (ROOT / "configs" / "viability").glob("pepper_*.json"))


@pytest.mark.parametrize("axis", SHIPPED_REGIONS)
def test_shipped_regions_load_and_lie_inside_the_outer_bound(robot, axis):
    path = f"configs/viability/pepper_{axis}.json"
    ctrl = _with_supervisor(fallen_criterion="region", fallen_region={axis: path})
    region = supervisor_bound(ctrl, robot, axis)
    outer = actuated_outer_bound(robot, axis)
    assert region.source == path and region.psi[-1] >= 0.6
    # the optimal-control limit is recoverable, so within the outer bound (to its 0.02 rad/s resolution)
    assert all(
        outer.psi_dot_max_at(p) >= v - 0.02 for p, v in zip(region.psi, region.psi_dot_max, strict=True)
    )
    # and the passive region is inside it
    passive = passive_bound(robot, "front")
    assert all(
        v >= passive.psi_dot_max_at(p) - 0.02 for p, v in zip(region.psi, region.psi_dot_max, strict=True)
    )


def test_a_stale_region_file_names_the_regenerate_command(robot):
    ctrl = _with_supervisor(
        fallen_criterion="region", fallen_region={"front": REGION_FRONT}, psi_dot_impact_limit=0.7
    )
    with pytest.raises(ConfigError, match="recompute the region.*regenerate: toolbox viability"):
        supervisor_bound(ctrl, robot, "front")
    ctrl = _with_supervisor(fallen_criterion="region", fallen_region={"left": REGION_FRONT})
    with pytest.raises(ConfigError):
        supervisor_bound(ctrl, robot, "left")
