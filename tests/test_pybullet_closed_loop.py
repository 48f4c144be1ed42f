"""The paper's experiments on the rigid-body robot (PyBullet backend, the controller seeing the
estimator's state): slow, run with ``python -m pytest -m slow``."""

from __future__ import annotations

import pytest

from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import load_scenario

from .conftest import SCENARIOS
from .outcomes import log_is_finite, visited_states

pytestmark = pytest.mark.slow


def _run(name, mpcs):
    scenario = load_scenario(SCENARIOS / f"{name}.yaml")
    assert scenario.spec.backend == "pybullet"
    return run_scenario(scenario, mpcs=mpcs)


def test_weak_push_recovers_without_the_tilt_mpc(paper_mpcs):
    r = _run("weak_push", paper_mpcs)
    s = r.summary
    assert s["recovered"] and "tilt" not in visited_states(s)
    assert s["psi_max"] > 0.01  # a wheel really lifted (contact forces), then came back


def test_medium_push_goes_through_tilt_and_landing(paper_mpcs):
    r = _run("medium_push", paper_mpcs)
    s = r.summary
    assert visited_states(s)[:4] == ["no_tilt", "tilt", "landing", "no_tilt"] and s["recovered"]
    assert s["psi_dot_impact"] is not None and s["psi_dot_impact"] >= -(s["psi_dot_impact_limit"] + 0.05)
    assert log_is_finite(r.log)


def test_strong_push_falls_and_the_supervisor_reaches_fallen(paper_mpcs):
    r = _run("strong_push", paper_mpcs)
    s = r.summary
    assert s["fell"] and "fallen" in visited_states(s) and log_is_finite(r.log)


def test_baseline_falls_where_the_supervisor_recovers_on_pybullet():
    s = _run("medium_push_baseline", None).summary
    assert s["fell"]


@pytest.mark.parametrize(
    "name,axis", [("side_push", "left"), ("driving_push", "front"), ("front_push", "right")]
)
def test_side_front_and_driving_pushes_recover_about_their_edge(paper_mpcs, name, axis):
    r = _run(name, paper_mpcs)
    s = r.summary
    assert log_is_finite(r.log) and s["recovered"] and s["tilt_axis"] == axis
