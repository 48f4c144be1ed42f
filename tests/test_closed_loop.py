"""Closed-loop scenarios on the reduced-model plant: the outcomes the paper reports (Figs. 5–7)."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import load_scenario

from .conftest import SCENARIOS
from .outcomes import log_is_finite, visited_states


def _run(name, mpcs=None):
    scenario = load_scenario(SCENARIOS / f"{name}.yaml")
    return run_scenario(scenario, backend="reduced", mpcs=mpcs)


def test_weak_push_recovers_passively_with_the_base_nearly_still(paper_mpcs):
    r = _run("weak_push", paper_mpcs)
    s = r.summary
    assert s["recovered"] and not s["fell"]
    assert set(visited_states(s)) <= {"no_tilt", "landing"}
    assert s["psi_max"] > 0.02  # it did tilt: a wheel lifted because the CoP left the triangle
    assert s["b_dot_max"] < 0.1 and s["l_r"] < 0.05


def test_medium_push_goes_through_tilt_and_landing_and_lands_within_the_limit(paper_mpcs):
    r = _run("medium_push", paper_mpcs)
    s = r.summary
    assert visited_states(s) == ["no_tilt", "tilt", "landing", "no_tilt"]
    assert s["recovered"] and s["tilt_axis"] == "front"
    lim = s["psi_dot_impact_limit"]
    assert s["psi_dot_impact"] is not None and -(lim + 0.05) <= s["psi_dot_impact"] < 0.0
    assert s["fallbacks"]["previous_plan"] == 0 and s["fallbacks"]["zero_jerk"] == 0
    assert log_is_finite(r.log)


def test_strong_push_falls_and_the_supervisor_reaches_fallen(paper_mpcs):
    r = _run("strong_push", paper_mpcs)
    s = r.summary
    assert s["fell"] and not s["recovered"] and "fallen" in visited_states(s)
    assert "tilt" in visited_states(s)  # the tilt MPC tried first
    assert log_is_finite(r.log)


def test_baseline_controller_falls_where_the_supervisor_recovers(paper_mpcs):
    full = _run("medium_push", paper_mpcs).summary
    baseline = _run("medium_push_baseline").summary
    assert full["recovered"]
    assert baseline["fell"] and visited_states(baseline) == ["no_tilt", "fallen"]


@pytest.mark.parametrize("name,axis", [("side_push", "left"), ("front_push", "right")])
def test_side_and_front_pushes_recover_about_the_expected_edge(paper_mpcs, name, axis):
    s = _run(name, paper_mpcs).summary
    assert s["recovered"] and s["tilt_axis"] == axis and s["tilt_axes"] == [axis]


def test_push_while_driving_is_recovered_and_the_drive_resumes(paper_mpcs):
    r = _run("driving_push", paper_mpcs)
    s = r.summary
    assert s["recovered"] and s["tilt_axis"] == "front"
    v_end = r.log["b"][-1, :, 1]
    assert np.allclose(v_end, [0.3, 0.0], atol=0.02)  # back on its velocity reference
