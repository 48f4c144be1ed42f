"""The tilt disturbance observer and the tilt MPC's prediction of the disturbance (``tilt.disturbance``)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from toolbox.control.disturbance import TiltDisturbanceObserver
from toolbox.exceptions import ConfigError
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import parse_scenario
from toolbox.model.config import AXIS_NAMES, parse_controller, read_yaml
from toolbox.model.equations import tilt_relation_residual
from toolbox.mpc.solve_mpc import build_mpc
from toolbox.mpc.state import MpcState

from .conftest import ROBOT_YAML, ROOT

RECOVERY = ROOT / "configs/controllers/recovery.yaml"


def _ctrl(**disturbance):
    data = read_yaml(RECOVERY)
    data["tilt"]["disturbance"] = disturbance or None
    if not disturbance:  # tilt_exit_push reads the disturbance estimate
        data["supervisor"]["tilt_exit_push"] = None
    return parse_controller(data)


def test_residual_is_the_tilt_relation_about_every_axis(robot):
    """The observer's residual (constants written out, for the C export) against (7) as the model
    writes it (CasADi expression), on random states and yaws about each axis, the accelerations along
    the tilt direction clipped to the robot's base acceleration limit."""
    obs = TiltDisturbanceObserver(robot, _ctrl(hold=0.2))
    rng = np.random.default_rng(3)
    for axis in AXIS_NAMES:
        for _ in range(20):
            b, c = rng.normal(size=(2, 3)), rng.normal(size=(2, 3)) * 4.0  # some beyond the limit
            yaw, psi, psi_dd = rng.uniform(-3, 3), rng.uniform(0, 0.3), rng.normal(scale=10)
            phi = yaw + robot.axis(axis).normal_angle
            u = np.array([math.cos(phi), math.sin(phi)])
            bu, cu = u @ b, u @ c
            amax = robot.limits.base_acceleration
            bu[2], cu[2] = np.clip(bu[2], -amax, amax), np.clip(cu[2], -amax, amax)
            expected = float(
                tilt_relation_residual(
                    robot.params, robot.axis(axis).d, bu[0], cu[0], bu[2], cu[2], psi, psi_dd
                )
            )
            assert obs.residual(axis, yaw, b, c, psi, psi_dd) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_filter_is_first_order_and_restarts_on_a_new_axis(robot):
    obs = TiltDisturbanceObserver(robot, _ctrl(hold=0.2, filter_time_constant=0.05, gain=0.5))
    z = np.zeros((2, 3))
    r0 = obs.residual("front", 0.0, z, z, 0.0, 0.0)
    r1 = obs.residual("front", 0.0, z, z, 0.0, -3.0)
    dt, tau = 0.02, 0.05
    assert obs.update("front", 0.0, z, z, 0.0, 0.0, dt) == pytest.approx(0.5 * r0)  # first sample: raw
    for n in range(1, 6):
        v = obs.update("front", 0.0, z, z, 0.0, -3.0, dt)
        alpha = dt / (tau + dt)
        assert v == pytest.approx(0.5 * (r1 + (r0 - r1) * (1 - alpha) ** n), rel=1e-12)
    r_left = obs.residual("left", 0.0, z, z, 0.0, -3.0)
    assert obs.update("left", 0.0, z, z, 0.0, -3.0, dt) == pytest.approx(0.5 * r_left)
    assert obs.update(None, 0.0, z, z, 0.0, -3.0, dt) == 0.0


@pytest.mark.parametrize("hold", [0.08, 0.3])
def test_tilt_plan_satisfies_the_relation_with_the_disturbance_at_its_samples(robot, hold):
    """The linear tilt MPC's plan: at each sample t_k = kT ≤ hold, (7)'s residual along the plan equals
    the disturbance δ given in the state, and 0 after (computed from the plan's trajectories with the
    model's relation, not with the prediction matrices)."""
    ctrl = _ctrl(hold=hold)
    mpc = build_mpc(robot, ctrl, "tilt", axis="front")
    b, c = np.zeros((2, 3)), np.zeros((2, 3))
    delta = -6.0  # kg m: a 65 N push at 0.9 m
    plan = mpc.solve(MpcState(b=b, c=c, psi=[0.05, 0.6, 3.0], tilt_disturbance=delta))
    tr = plan.trajectories
    d = robot.axis("front").d
    res = np.array(
        [
            float(
                tilt_relation_residual(
                    robot.params,
                    d,
                    *(tr[k][i] for k in ("b_pos", "c_pos", "b_acc", "c_acc")),
                    tr["psi"][i],
                    tr["psi_ddot"][i],
                )
            )
            for i in range(ctrl.horizon)
        ]
    )
    T = ctrl.sampling_period
    expected = np.array([delta if (k + 1) * T <= hold + 1e-9 or k == 0 else 0.0 for k in range(ctrl.horizon)])
    np.testing.assert_allclose(res, expected, atol=1e-6)
    plain = build_mpc(robot, _ctrl(), "tilt", axis="front").solve(MpcState(b=b, c=c, psi=[0.05, 0.6, 3.0]))
    assert plain.trajectories["b_acc"][0] != pytest.approx(tr["b_acc"][0], abs=1e-3)


def _push_scenario(controller: dict, force: float, duration: float) -> dict:
    return {
        "name": "long_push",
        "robot": str(ROBOT_YAML),
        "controller": str(RECOVERY),
        "controller_overrides": controller,
        "backend": "reduced",
        "duration": 4.0,
        "pushes": [{"force": [force, 0.0, 0.0], "height": 0.9, "start": 0.2, "duration": duration}],
    }


def test_estimate_is_the_push_moment_on_the_reduced_plant(monkeypatch):
    """With the plant's own accelerations, the residual of (7) during a push while barely tilted is the
    push's moment about the edge over g, −F z / g (z = 0.9 m): the plant is the exact rotation (3)."""
    records = []
    update = TiltDisturbanceObserver.update

    def spy(self, axis, yaw, b, c, psi, psi_ddot, dt):
        v = update(self, axis, yaw, b, c, psi, psi_ddot, dt)
        records.append((psi, v))
        return v

    monkeypatch.setattr(TiltDisturbanceObserver, "update", spy)
    force = 70.0
    data = _push_scenario({"tilt": {"disturbance": {"hold": 0.2, "accelerations": "measured"}}}, force, 0.5)
    data["duration"] = 0.6
    run_scenario(parse_scenario(data, RECOVERY), backend="reduced")
    small = [v for psi, v in records if 0.0 < psi < 0.12]
    assert small, records[:5]
    np.testing.assert_allclose(small, -force * 0.9 / 9.81, rtol=0.03)


def test_long_push_recovered_with_the_disturbance_and_not_without():
    """A 0.5 s push of 68 N from behind at 0.9 m (reduced plant): the recovery controller with its
    disturbance estimate recovers; the same controller without it (tilt.disturbance null, and so
    supervisor.tilt_exit_push null, which reads it) falls."""
    ctrl = read_yaml(RECOVERY)
    assert ctrl["tilt"].get("disturbance") is not None
    with_it = run_scenario(parse_scenario(_push_scenario({}, 68.0, 0.5), RECOVERY), backend="reduced")
    without = run_scenario(
        parse_scenario(
            _push_scenario(
                {"tilt": {"disturbance": None}, "supervisor": {"tilt_exit_push": None}}, 68.0, 0.5
            ),
            RECOVERY,
        ),
        backend="reduced",
    )
    assert with_it.summary["outcome"] == "recovered"
    assert without.summary["outcome"] == "fell"


def test_disturbance_needs_the_linear_tilt_model():
    data = copy.deepcopy(read_yaml(RECOVERY))
    data["tilt"]["disturbance"] = {"hold": 0.2}
    data["tilt"]["model"] = "nonlinear"
    data["tilt"]["upper_body_acceleration_limit"] = None  # the other linear-only option of recovery.yaml
    with pytest.raises(ConfigError, match="tilt.disturbance is implemented for tilt.model 'linear' only"):
        parse_controller(data)
    data["tilt"]["model"] = "linear"
    data["tilt"]["disturbance"] = {"hold": 0.0}
    with pytest.raises(ConfigError, match="hold"):
        parse_controller(data)


def test_plan_state_takes_a_disturbance_in_range():
    from toolbox.exceptions import StateError
    from toolbox.mpc.state import state_from_json

    z = {"x": [0.0, 0.0, 0.0], "y": [0.0, 0.0, 0.0]}
    state, _ = state_from_json({"b": z, "c": z, "psi": [0.05, 0.5, 0.0], "tilt_disturbance": -6.0})
    assert state.tilt_disturbance == -6.0
    with pytest.raises(StateError, match=r"tilt_disturbance.*\[-1000, 1000\]"):
        state_from_json({"b": z, "c": z, "tilt_disturbance": 1e6})


def test_a_residual_beyond_max_abs_is_not_a_push(robot):
    """A residual larger than max_abs (a fallback plan's reference, a model failure) gives 0."""
    obs = TiltDisturbanceObserver(robot, _ctrl(hold=0.2, max_abs=10.0))
    z = np.zeros((2, 3))
    small = obs.residual("front", 0.0, z, z, 0.0, 5.0)
    big = obs.residual("front", 0.0, z, z, 0.0, 50.0)
    assert -10.0 < small < 0.0 and big < -10.0
    assert obs.update("front", 0.0, z, z, 0.0, 5.0, 0.02) == pytest.approx(small)
    assert obs.update("front", 0.0, z, z, 0.0, 50.0, 0.02) == 0.0


def test_a_restoring_residual_is_kept_only_without_tipping_only(robot):
    """ψ̈ below the model's (the robot tips less than the model says): δ > 0, which tipping_only (the
    default) drops and tipping_only: false keeps."""
    z = np.zeros((2, 3))
    both = TiltDisturbanceObserver(robot, _ctrl(hold=0.2, tipping_only=False))
    restoring = both.residual("front", 0.0, z, z, 0.0, -15.0)
    assert restoring > 0.0
    assert both.update("front", 0.0, z, z, 0.0, -15.0, 0.02) == pytest.approx(restoring)
    tipping = TiltDisturbanceObserver(robot, _ctrl(hold=0.2))
    assert tipping.update("front", 0.0, z, z, 0.0, -15.0, 0.02) == 0.0
