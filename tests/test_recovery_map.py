"""Recovery maps: the force search, the open-loop push measure, the recovery ratio and the report."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from toolbox.exceptions import ConfigError
from toolbox.experiments.campaign import expand_runs, load_campaign_spec
from toolbox.experiments.open_loop import open_loop_push
from toolbox.experiments.recovery_map import (
    RecoveryMapSpec,
    SearchSpec,
    cells,
    largest_recovered,
    recovery_ratio,
)
from toolbox.experiments.scenario import parse_scenario
from toolbox.plants.base import Command, Push
from toolbox.plants.reduced import ReducedPlant

from .conftest import ROOT

SCENARIO = ROOT / "scenarios" / "recovery_map.yaml"


def _scenario(force, duration=0.05, speed=0.0, t_end=1.0, start=0.2):
    data = {
        "name": "ol",
        "robot": "../configs/robots/pepper.yaml",
        "controller": "../configs/controllers/paper.yaml",
        "duration": t_end,
        "initial": {"base_velocity": [speed, 0.0]},
        "reference": {"base_velocity": [speed, 0.0]},
        "pushes": [{"force": list(force), "height": 0.9, "start": start, "duration": duration}],
    }
    return parse_scenario(data, SCENARIO)


# -- the search --------------------------------------------------------------------------------


@pytest.mark.parametrize("start", [20.0, 173.0, 900.0])
def test_bisection_finds_the_threshold_of_a_monotone_outcome(start):
    threshold = 173.21
    search = SearchSpec()
    res = largest_recovered(lambda f: f <= threshold, search, start)
    assert res.largest_recovered <= threshold < res.smallest_failed
    assert res.smallest_failed - res.largest_recovered <= min(5.0, 0.02 * res.largest_recovered) + 1e-12
    assert res.converged and not res.non_monotonic
    assert all((f <= threshold) == ok for f, ok in res.trials)


def test_a_second_recovered_window_above_the_failure_is_reported():
    # recovered below 100 N and again between 180 and 220 N: from 60 N the bracket is [90, 135] and
    # the check above the failure tries 202.5 N
    res = largest_recovered(lambda f: f < 100.0 or 180.0 < f < 220.0, SearchSpec(), 60.0)
    assert res.non_monotonic == [pytest.approx(202.5)]
    assert res.largest_recovered < 100.0 <= res.smallest_failed


def test_open_and_empty_brackets_are_not_converged():
    search = SearchSpec(force_min=5.0, force_max=400.0)
    always = largest_recovered(lambda f: True, search, 50.0)
    assert always.largest_recovered == 400.0 and always.smallest_failed is None and not always.converged
    never = largest_recovered(lambda f: False, search, 50.0)
    assert never.largest_recovered is None and never.smallest_failed == 5.0 and not never.converged


# -- the cells and the section ------------------------------------------------------------------


def test_cells_cover_the_map_with_unit_directions():
    spec = RecoveryMapSpec()
    out = cells(spec)
    assert len(out) == 3 * 3 * 2 and len({name for name, _, _ in out}) == 18
    by = {name: (ov, c) for name, ov, c in out}
    ov, cell = by["diagonal_t0.2_v0.5"]
    f = np.array(ov["pushes"][0]["force"])
    assert f[:2] / np.linalg.norm(f) == pytest.approx([math.sqrt(0.5), math.sqrt(0.5)])
    assert ov["initial"]["base_velocity"] == [0.5, 0.0] and ov["reference"]["base_velocity"] == [0.5, 0.0]
    assert cell.duration == 0.2 and ov["pushes"][0]["duration"] == 0.2


def test_recovery_map_section_is_validated_like_the_rest():
    import yaml

    data = yaml.safe_load(SCENARIO.read_text())
    spec = load_campaign_spec(data["campaign"], "x.yaml")
    runs = expand_runs(data, spec)
    assert len(runs) == 18 * len(spec.variants) and all(r.recovery is not None for r, _ in runs)
    bad = dict(data["campaign"], recovery_map={"directions": ["up"]})
    with pytest.raises(ConfigError, match=r"directions") as err:
        load_campaign_spec(bad, "x.yaml")
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="force_min"):
        load_campaign_spec(
            dict(data["campaign"], recovery_map={"search": {"force_min": 50, "force_max": 40}}), "x"
        )
    with pytest.raises(ConfigError, match="recovery_map"):
        load_campaign_spec(dict(data["campaign"], report="table"), "x.yaml")


# -- the open-loop measure ----------------------------------------------------------------------


def test_open_loop_push_equals_the_plant_holding_its_command(robot):
    """The controller-off measure against the reduced plant stepped directly with the held command."""
    # the push edges away from the plant's sub-step ends and mid-points (1 ms steps): there, the force
    # sampled depends on how the time was accumulated (one long step or many short ones)
    force, speed = (250.0, 0.0, 0.0), 0.5
    sc = _scenario(force, speed=speed, start=0.2033)
    ol = open_loop_push(sc, "reduced", peak_window=0.1)
    plant = ReducedPlant(robot)
    plant.reset(base_velocity=np.array([speed, 0.0]))
    push = [Push(force=force, height=0.9, start=0.2033, duration=0.05)]
    t_end = 0.26  # first control instant (50 Hz) at or after the push end, 0.2533 s
    state = plant.step(Command(base_velocity=np.array([speed, 0.0])), t_end, push)
    assert state.tilt_axis == ol["axis_end"] == "front"
    assert ol["t_end"] == pytest.approx(t_end)
    assert ol["psi_end"] == pytest.approx(state.psi, abs=1e-9)
    assert ol["psi_dot_end"] == pytest.approx(state.psi_dot, abs=1e-9)
    assert ol["psi_dot_end"] > 0.5
    # front axis: the tilt direction is +x, the base keeps its 0.5 m/s (the pushes do not move it)
    assert ol["base_velocity"] == pytest.approx(speed, abs=1e-9)
    plant.step(Command(base_velocity=np.array([speed, 0.0])), 0.1, push)
    peak_direct = max(state.psi_dot, plant.truth().psi_dot)
    assert ol["psi_dot_peak"] >= peak_direct - 1e-9


# -- the ratio ----------------------------------------------------------------------------------


def test_ratio_divides_by_the_limit_at_the_push_end_state(robot, controller):
    calls = []

    def fake_limit(robot_, cfg, axis, psi, *, model, **motion):
        calls.append((axis, psi, motion))
        return 2.5 - 3.0 * psi - 0.4 * motion["base_velocity"], "ok"

    sc = _scenario((220.0, 0.0, 0.0), speed=0.5)
    ol = open_loop_push(sc, "reduced")
    r = recovery_ratio(ol, robot, controller, limit=fake_limit)
    axis, psi, motion = calls[0]
    assert axis == "front" and psi == ol["psi_end"] and motion["base_velocity"] == pytest.approx(0.5)
    assert r["limit"] == pytest.approx(2.5 - 3.0 * ol["psi_end"] - 0.2)
    assert r["ratio"] == pytest.approx(ol["psi_dot_end"] / (2.5 - 3.0 * ol["psi_end"] - 0.2))
    # on the reduced plant the tilt rate falls after the push: the peak is the push end, not solved again
    assert ol["t_peak"] == ol["t_end"] and len(calls) == 1 and r["ratio_peak"] == r["ratio"]
    # a later peak (as on the rigid body) gets the limit at its own state
    later = dict(ol, t_peak=ol["t_end"] + 0.1, psi_at_peak=0.2, psi_dot_peak=1.9, axis_peak="front")
    later["peak_state"] = dict(ol["peak_state"], base_velocity=1.0)
    r = recovery_ratio(later, robot, controller, limit=fake_limit)
    assert calls[-1][:2] == ("front", 0.2) and calls[-1][2]["base_velocity"] == 1.0
    assert r["ratio_peak"] == pytest.approx(1.9 / (2.5 - 0.6 - 0.4))


def test_no_limit_gives_no_ratio(robot, controller):
    ol = {"axis_end": "front", "psi_end": 0.05, "psi_dot_end": 1.4, "psi_dot_peak": None}
    r = recovery_ratio(ol, robot, controller, limit=lambda *a, **k: (None, "failed"))
    assert r["ratio"] is None and r["limit_status"] == "failed"


# -- the report ---------------------------------------------------------------------------------


def _summary(cell: str, variant: str, force: float | None, ratio: float | None) -> dict:
    direction, dur, speed = cell.split("_")
    return {
        "run": f"{cell}__{variant}",
        "recovered": force is not None,
        "fell": force is None,
        "psi_dot_d": 1.3,
        "psi_dot_impact": -0.7,
        "psi_dot_impact_limit": 0.8,
        "recovery_map": {
            "cell": cell,
            "direction": direction,
            "duration": float(dur[1:]),
            "speed": float(speed[1:]),
            "largest_force": force,
            "search": {
                "largest_recovered": force,
                "smallest_failed": 300.0,
                "trials": [[100.0, True], [300.0, False]],
                "non_monotonic": [450.0] if variant == "b" else [],
                "converged": True,
            },
            "open_loop": {"psi_dot_end": 1.4, "psi_end": 0.05, "base_velocity": 0.0},
            "ratio": {"ratio": ratio, "limit": None if ratio is None else 1.4 / ratio, "limit_status": "ok"},
            "push_limit": {"force": 400.0, "status": "optimal", "liftoff_time": 0.0, "push_end": {}},
            "force_ratio": None if force is None else force / 400.0,
        },
    }


def test_report_lists_every_variant_side_by_side():
    from toolbox.reports.recovery_map_report import recovery_map_report

    rows = [
        _summary("behind_t0.05_v0", "a", 270.0, 0.66),
        _summary("behind_t0.05_v0", "b", 290.0, 0.71),
        _summary("side_t0.2_v0.5", "a", 90.0, 0.8),
        _summary("side_t0.2_v0.5", "b", None, None),
    ]
    md, png = recovery_map_report(rows, {"name": "m", "description": "d"})
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    side = [line for line in md.splitlines() if line.startswith("| behind, t_d 0.05 s")]
    assert "a: F* [N]" in md and "b: F* [N]" in md
    assert "| 400.0 | 270.0 | 0.68 | 0.66 |" in side[0] and "| 290.0 | 0.72 | 0.71 |" in side[0]
    assert sum(1 for line in md.splitlines() if line.startswith("| side, t_d 0.2 s, v 0.5 m/s | ")) == 3
    assert "**non-monotonic**" in md and "not even the weakest push" in md


def test_recovery_map_campaign_end_to_end_with_a_fake_limit(tmp_path, monkeypatch):
    """One cell, one variant through the campaign machinery (in process): the run folder, the search,
    the ratio from the (fake) limit at the open-loop push-end state, the report files, and resume."""
    import yaml

    import toolbox.experiments.recovery_map as rm
    from toolbox.experiments.campaign import run_campaign

    monkeypatch.setattr(rm, "viability_limit", lambda *a, model, **k: (2.0, "ok"))
    monkeypatch.setattr(rm, "cell_push_limit", lambda *a, **k: {"force": 500.0, "status": "fake"})
    data = yaml.safe_load(SCENARIO.read_text())
    data["duration"] = 3.0
    data["campaign"]["variants"] = {"paper": {}}
    data["campaign"]["recovery_map"].update(
        durations=[0.05], directions=["behind"], speeds=[0.0], search={"relative_tolerance": 0.1}
    )
    spec = load_campaign_spec(data["campaign"], "x")
    out = tmp_path / "map"
    [s] = run_campaign(data, SCENARIO, spec, out, "reduced", progress=False, workers=1)
    e = s["recovery_map"]
    assert s["recovered"] and 150.0 < e["largest_force"] < 400.0
    assert e["search"]["smallest_failed"] - e["largest_force"] <= 0.1 * e["largest_force"] + 1e-9
    assert e["ratio"]["ratio"] == pytest.approx(e["open_loop"]["psi_dot_end"] / 2.0)
    assert e["force_ratio"] == pytest.approx(e["largest_force"] / 500.0)
    assert np.linalg.norm(s["push_force"][0]) == pytest.approx(e["largest_force"])
    for name in ("report.md", "report.html", "report.png", "results.json"):
        assert (out / name).is_file()
    assert json.loads((out / "runs" / "behind_t0.05_v0__paper" / "summary.json").read_text())["recovered"]
    monkeypatch.setattr(rm, "execute_cell", lambda *a: pytest.fail("a finished cell was redone"))
    run_campaign(data, SCENARIO, spec, out, "reduced", progress=False, workers=1)


@pytest.mark.slow
def test_quick_map_end_to_end(tmp_path):
    """The shipped quick map on the reduced plant: both cells recover a push of the size the issue
    measured (270 N from behind) and the report is written."""
    from toolbox.experiments.campaign import run_campaign
    from toolbox.experiments.scenario import load_scenario

    path = ROOT / "scenarios" / "recovery_map_quick.yaml"
    sc = load_scenario(path)
    # the 0.05 s cells of the paper controller only (the shipped file also has 0.2 s and recovery.yaml)
    data = dict(sc.data)
    data["campaign"] = {**data["campaign"], "variants": {"paper": {}}}
    data["campaign"]["recovery_map"] = {**data["campaign"]["recovery_map"], "durations": [0.05]}
    spec = load_campaign_spec(data["campaign"], str(path))
    rows = run_campaign(data, path, spec, tmp_path, "reduced", progress=False, workers=1)
    assert len(rows) == 2 and all(r["recovered"] for r in rows)
    behind = next(r for r in rows if r["run"].startswith("behind"))
    assert 240.0 < behind["recovery_map"]["largest_force"] < 300.0
    assert (tmp_path / "report.md").is_file() and (tmp_path / "report.html").is_file()


def test_fig8_rows_also_report_the_push_measured_open_loop(tmp_path):
    """campaign.open_loop: every run's summary carries ψ̇_d with the controller off, which equals the
    reduced plant stepped with the held command, and the Fig. 8 report shows it beside ψ̇_d."""
    import yaml

    from toolbox.experiments.campaign import run_campaign

    data = yaml.safe_load((ROOT / "scenarios" / "fig8.yaml").read_text())
    assert data["campaign"]["open_loop"] is True
    push = {"force": [60.0, 0.0, 0.0], "height": 0.9, "start": 0.2033, "duration": 0.4}
    data.update(duration=1.5, pushes=[push])
    data["campaign"]["runs"] = [{"name": "long", "overrides": {}}]
    spec = load_campaign_spec(data["campaign"], "x")
    [s] = run_campaign(
        data, ROOT / "scenarios" / "fig8.yaml", spec, tmp_path, "reduced", progress=False, workers=1
    )
    from toolbox.model.config import load_robot
    from toolbox.model.robot import Robot

    plant = ReducedPlant(Robot(load_robot(ROOT / "configs" / "robots" / "pepper.yaml")))
    plant.reset()
    push = Push(force=(60.0, 0.0, 0.0), height=0.9, start=0.2033, duration=0.4)
    direct = plant.step(Command(), 0.62, [push])
    assert s["psi_dot_d_open_loop"] == pytest.approx(direct.psi_dot, abs=1e-9)
    # the controller works against a long push: less tilt rate at its end than with the controller off
    assert s["psi_dot_d"] < s["psi_dot_d_open_loop"] - 0.05
    row = next(
        line for line in (tmp_path / "report.md").read_text().splitlines() if line.startswith("| long")
    )
    assert f"| {s['psi_dot_d_open_loop']:.2f} |" in row
