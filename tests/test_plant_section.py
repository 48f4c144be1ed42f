"""The ``plant`` section of a scenario: the plant differs from the controller's model (robot overrides,
options per backend), commands arrive ``control_delay`` periods late; bad sections are one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.exceptions import ConfigError
from toolbox.experiments.open_loop import open_loop_push
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import mpcs_for, parse_scenario
from toolbox.plants import registry
from toolbox.plants.reduced import ReducedPlant

from .conftest import ROOT

PUSH_HEIGHT = 0.9  # m


def _scenario(plant=None, force=60.0, duration=1.0, push_duration=0.5, backend="reduced", **extra):
    data = {
        "name": "plant",
        "robot": str(ROOT / "configs/robots/pepper.yaml"),
        "controller": str(ROOT / "configs/controllers/paper.yaml"),
        "backend": backend,
        "duration": duration,
        "pushes": [
            {
                "force": [force, 0, 0],
                "height": PUSH_HEIGHT,
                "start": 0.1,
                "duration": push_duration,
                "profile": "constant",
            }
        ],
        **extra,
    }
    if plant is not None:
        data["plant"] = plant
    return parse_scenario(data, ROOT / "scenarios" / "plant.yaml")


def _run(scenario):
    return run_scenario(scenario, mpcs=mpcs_for(scenario))  # the MPCs condensed once for the module


def _static_tilt_force(robot_config) -> float:
    """Statics: standing still (wheels holding, upper body over the base), a horizontal push at height
    h tips the robot about its front edge once F h exceeds g (m_b + m_c) d."""
    rc = robot_config
    mass = rc.base.mass + rc.upper_body.mass
    return rc.gravity * mass * rc.tilt_axes["front"].d / PUSH_HEIGHT


@pytest.mark.parametrize("scale", [1.2, 0.8])
def test_an_overridden_plant_tips_at_its_own_static_threshold_not_the_models(scale):
    model = _scenario().robot_config
    mass = model.upper_body.mass * scale
    plant = {"robot_overrides": {"upper_body": {"mass": mass}}}
    sc = _scenario(plant)
    assert sc.robot_config == model  # the controller keeps its model
    assert sc.simulated_robot_config.upper_body.mass == pytest.approx(mass)
    f_plant, f_model = _static_tilt_force(sc.simulated_robot_config), _static_tilt_force(model)
    assert abs(f_plant / f_model - 1) > 0.03  # the two thresholds are told apart by the pushes below
    for factor, tilts in ((0.985, False), (1.015, True)):
        result = open_loop_push(_scenario(plant, force=factor * f_plant), "reduced")
        assert (result["axis_end"] == "front") is tilts, (factor, result)
    between = 0.5 * (f_plant + f_model)
    lighter_tilts = open_loop_push(_scenario(force=between), "reduced")["axis_end"] == "front"
    assert lighter_tilts is (scale > 1)


class _Recording(ReducedPlant):
    """The reduced plant, recording the base velocity set-point of every command it receives."""

    received: list[np.ndarray] = []

    def step(self, command, duration, pushes):
        type(self).received.append(np.array(command.base_velocity, float))
        return super().step(command, duration, pushes)


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_commands_reach_the_plant_exactly_delay_periods_late(monkeypatch, delay):
    monkeypatch.setitem(registry._FACTORIES, "recording", lambda robot, **o: _Recording(robot, **o))
    _Recording.received = []
    sc = _scenario(
        {"control_delay": delay},
        force=120.0,
        duration=0.6,
        push_duration=0.2,
        initial={"base_velocity": [0.3, 0.0]},
    )
    result = run_scenario(sc, backend="recording", mpcs=mpcs_for(sc))
    sent = result.log["command_base_velocity"][:-1]  # the last row is the final state, no step follows
    got = np.array(_Recording.received)
    assert got.shape == sent.shape
    assert np.array_equal(got[delay:], sent[: len(sent) - delay])
    assert np.allclose(got[:delay], [0.3, 0.0])  # the initial base velocity held until the first arrives
    assert np.ptp(sent[:, 0]) > 0.05  # the commands vary: a shift would show


def test_plant_options_reach_the_reduced_plant(monkeypatch):
    """plant.reduced reaches the plant the runner builds: its wheel loop has the configured time
    constant (a velocity step answered as 1 − e^(−t/τ))."""
    from toolbox.control.types import Command

    built = []

    def factory(robot, **options):
        built.append(ReducedPlant(robot, **options))
        return built[-1]

    monkeypatch.setitem(registry._FACTORIES, "reduced", factory)
    sc = _scenario({"reduced": {"base_velocity_time_constant": 0.1}}, duration=0.12, force=10.0)
    run_scenario(sc, backend="reduced", mpcs=mpcs_for(sc))
    plant = built[0]
    plant.reset()
    v_set, tau = 0.1, 0.1  # m/s, s: a v_set / tau = 1 m/s² acceleration, below the 4 m/s² limit
    for _ in range(10):
        state = plant.step(Command(base_velocity=np.array([v_set, 0.0])), 0.01, [])
    assert state.b[0, 1] == pytest.approx(v_set * (1 - np.exp(-0.1 / tau)), rel=1e-3)


@pytest.mark.parametrize(
    ("plant", "needle"),
    [
        ({"control_delay": -1}, "plant.control_delay"),
        ({"control_delay": 1.5}, "plant.control_delay"),
        (
            {"reduced": {"base_velocity_time_constant": -1}},
            "field 'plant': reduced: ReducedPlantConfig: field 'base_velocity_time_constant'",
        ),
        ({"reduced": {"frobnicate": 1}}, "frobnicate"),
        ({"pybullet": {"friction": 0}}, "pybullet: PybulletPlantConfig"),
        ({"pybullet": {"estimator": {"nope": 1}}}, "estimator: unknown field(s) ['nope']"),
        ({"pybullet": {"estimator": 3}}, "or be false (the true state)"),
        ({"robot_overrides": {"upper_body": {"mass": -3}}}, "with plant.robot_overrides of"),
        ({"wind": 3}, "wind"),
    ],
)
def test_bad_plant_sections_are_one_line_errors(plant, needle):
    with pytest.raises(ConfigError) as err:
        _scenario(plant)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_pybullet_plant_takes_mass_and_com_overrides_and_refuses_the_rest():
    """Overridden masses and CoM heights reach PyBullet's bodies: standing still, the wheels carry the
    overridden weight (contact forces, not the config), and the two-mass split of the plant's link table
    is the overridden one; other overrides are refused at load."""
    pytest.importorskip("pybullet")
    from toolbox.control.types import Command
    from toolbox.experiments.runner import plant_robot, scenario_plant_options

    model = _scenario().robot_config
    overrides = {
        "upper_body": {"mass": model.upper_body.mass * 1.2, "com_height": model.upper_body.com_height + 0.02}
    }
    sc = _scenario({"robot_overrides": overrides}, backend="pybullet")
    plant = registry.make_plant(
        "pybullet", plant_robot(sc), estimator=False, **scenario_plant_options(sc, "pybullet")
    )
    try:
        plant.reset()
        for _ in range(25):
            plant.step(Command(), 0.02, [])
        weight = sum(plant.wheel_normal_forces.values())
        geometry = plant.geometry
    finally:
        plant.close()
    mass = model.base.mass + 1.2 * model.upper_body.mass
    assert weight == pytest.approx(mass * model.gravity, rel=2e-3)  # the link table's masses ≈ the config's
    assert geometry.m_c == pytest.approx(1.2 * 12.3389, rel=1e-6)  # the table's upper body, scaled
    assert geometry.h == pytest.approx(0.7627902 + 0.02, abs=1e-6)
    with pytest.raises(ConfigError, match="the pybullet backend takes overrides of base and upper_body"):
        _scenario({"robot_overrides": {"wheels": {"radius": 0.08}}}, backend="pybullet")


def test_pybullet_estimator_false_gives_the_controller_the_true_state():
    """``plant.pybullet.estimator: false``: the plant's observation is its truth (no IMU noise, no
    odometry) during a push that tilts the robot; with the default estimator it is not."""
    pytest.importorskip("pybullet")
    from toolbox.control.types import Command
    from toolbox.experiments.runner import plant_robot, scenario_plant_options
    from toolbox.plants.base import Push

    push = [Push(force=(200.0, 0.0, 0.0), height=PUSH_HEIGHT, start=0.0, duration=0.1)]
    gaps = {}
    for estimator in (False, True):
        sc = _scenario({"pybullet": {"estimator": estimator}}, backend="pybullet")
        options = scenario_plant_options(sc, "pybullet")
        assert (options.get("estimator") is False) == (estimator is False)
        plant = registry.make_plant("pybullet", plant_robot(sc), **options)
        try:
            plant.reset()
            for _ in range(8):
                plant.step(Command(), 0.02, push)
            truth, seen = plant.truth(), plant.observe()
        finally:
            plant.close()
        assert truth.psi > 0.01  # tilted: the estimate has something to get wrong
        gaps[estimator] = abs(seen.psi - truth.psi) + float(np.abs(seen.b - truth.b).max())
    assert gaps[False] == 0.0
    assert gaps[True] > 1e-4


def test_pybullet_plant_stands_on_overridden_wheel_positions():
    """Wheels moved for the plant (by up to 1 cm) are where PyBullet's wheels touch the ground: after
    settling, each contact point PyBullet reports, relative to the simulated base CoM (the base body's
    inertial origin: Tibia and the three wheels lumped) in the base frame, is the overridden position,
    and the contact normal forces carry the weight with their centre of pressure under the whole-body
    CoM of PyBullet's bodies (statics); the controller's model keeps its wheels."""
    pytest.importorskip("pybullet")
    from toolbox.experiments.runner import plant_robot, scenario_plant_options

    moved = {"front_left": [0.0975, 0.155], "front_right": [0.0875, -0.163], "back": [-0.1725, 0.01]}
    sc = _scenario({"robot_overrides": {"wheels": {"positions": moved}}}, backend="pybullet")
    assert sc.robot_config.wheels.positions["front_left"] == (0.0875, 0.155)
    plant = registry.make_plant(
        "pybullet", plant_robot(sc), estimator=False, **scenario_plant_options(sc, "pybullet")
    )
    try:
        plant.reset()
        p, cid = plant._p, plant._cid
        com, _ = p.getBasePositionAndOrientation(plant._body, physicsClientId=cid)
        R = plant._base_link_pose()[:3, :3]  # the base (Tibia) frame: yaw 0, flat
        contacts = p.getContactPoints(plant._body, plant._plane, physicsClientId=cid)
        points = [np.asarray(c[6]) for c in contacts if c[9] > 1e-6]  # on the ground, loaded
        forces = [c[9] for c in contacts if c[9] > 1e-6]
        links = range(-1, p.getNumJoints(plant._body, physicsClientId=cid))
        masses = [p.getDynamicsInfo(plant._body, i, physicsClientId=cid)[0] for i in links]
        coms = [
            np.asarray(com if i == -1 else p.getLinkState(plant._body, i, physicsClientId=cid)[0])
            for i in links
        ]
        whole = sum(m * c for m, c in zip(masses, coms, strict=True)) / sum(masses)  # PyBullet's bodies
    finally:
        plant.close()
    found = [(R.T @ (q - np.asarray(com)))[:2] for q in points]
    assert len(found) >= 3
    for name, xy in moved.items():  # every contact lies at one of the three wheels (same sphere: one point)
        near = [f for f in found if np.linalg.norm(f - xy) < 0.01]
        assert near, (name, found)
        assert np.linalg.norm(np.mean(near, axis=0) - xy) < 5e-4, (name, near)
    assert all(min(np.linalg.norm(f - np.array(xy)) for xy in moved.values()) < 5e-4 for f in found)
    weight = sum(forces)
    model = sc.simulated_robot_config
    assert weight == pytest.approx((model.base.mass + model.upper_body.mass) * model.gravity, rel=3e-3)
    centre = sum(f * q for f, q in zip(forces, found, strict=True)) / weight  # centre of pressure
    assert np.linalg.norm(centre - (R.T @ (whole - np.asarray(com)))[:2]) < 1e-3  # under the whole CoM


def test_observation_dropouts_repeat_the_previous_observation_at_the_given_rate(monkeypatch):
    """With observation_dropout p, the controller gets the previous observation again on a fraction p of
    the periods (binomial bounds), and the same seed drops the same periods."""
    import toolbox.experiments.runner as runner

    given: list[list[object]] = []

    class Recording(runner.Controller):
        def step(self, t, seen):
            given[-1].append(seen)
            return super().step(t, seen)

    monkeypatch.setattr(runner, "Controller", Recording)
    p, n_runs = 0.3, 2
    for _ in range(n_runs):
        given.append([])
        _run(_scenario({"observation_dropout": p, "seed": 5}, duration=2.0, force=10.0))
    first, second = given
    repeats = [first[k] is first[k - 1] for k in range(1, len(first))]
    n = len(repeats)
    assert abs(sum(repeats) - p * n) < 4 * np.sqrt(n * p * (1 - p))
    assert [second[k] is second[k - 1] for k in range(1, len(second))] == repeats  # seeded
    given.append([])
    _run(_scenario(duration=0.4, force=10.0))
    assert not any(given[-1][k] is given[-1][k - 1] for k in range(1, len(given[-1])))
