"""The paper's experiments on the rigid-body robot (PyBullet backend, the controller seeing the
estimator's state): slow, run with ``python -m pytest -m slow``."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.runner import run_scenario
from toolbox.scenario import load_scenario

from .conftest import SCENARIOS

pytestmark = pytest.mark.slow


def _run(name, mpcs):
    scenario = load_scenario(SCENARIOS / f"{name}.yaml")
    assert scenario.spec.backend == "pybullet"
    return run_scenario(scenario, mpcs=mpcs)


def _states(s):
    return [x["state"] for x in s["states"]]


def _finite(log):
    return all(np.all(np.isfinite(v)) for k, v in log.items() if k != "impact_rate_estimate")


def test_weak_push_recovers_without_the_tilt_mpc(paper_mpcs):
    r = _run("weak_push", paper_mpcs)
    s = r.summary
    assert s["recovered"] and "tilt" not in _states(s)
    assert s["psi_max"] > 0.01  # a wheel really lifted (contact forces), then came back


def test_medium_push_goes_through_tilt_and_landing(paper_mpcs):
    r = _run("medium_push", paper_mpcs)
    s = r.summary
    assert _states(s)[:4] == ["no_tilt", "tilt", "landing", "no_tilt"] and s["recovered"]
    assert s["psi_dot_impact"] is not None and s["psi_dot_impact"] >= -(s["psi_dot_impact_limit"] + 0.05)
    assert _finite(r.log)


def test_strong_push_falls_and_the_supervisor_reaches_fallen(paper_mpcs):
    r = _run("strong_push", paper_mpcs)
    s = r.summary
    assert s["fell"] and "fallen" in _states(s) and _finite(r.log)


def test_baseline_falls_where_the_supervisor_recovers_on_pybullet():
    s = _run("medium_push_baseline", None).summary
    assert s["fell"]


@pytest.mark.parametrize(
    "name,axis", [("side_push", "left"), ("driving_push", "front"), ("front_push", "right")]
)
def test_side_front_and_driving_pushes_recover_about_their_edge(paper_mpcs, name, axis):
    r = _run(name, paper_mpcs)
    s = r.summary
    assert _finite(r.log) and s["recovered"] and s["tilt_axis"] == axis
