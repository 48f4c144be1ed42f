"""Campaign calibrations with a named controller or open loop, shared by the variants of a run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from toolbox.exceptions import ConfigError
from toolbox.experiments.campaign import (
    calibration_key,
    expand_runs,
    resolve_calibration,
    resume_key,
    run_campaign,
)
from toolbox.experiments.open_loop import open_loop_push
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import load_scenario, mpcs_for, parse_scenario

from .conftest import ROOT

PAPER = str(ROOT / "configs/controllers/paper.yaml")
RECOVERY = str(ROOT / "configs/controllers/recovery.yaml")
PUSH = {"force": [30.0, 0.0, 0.0], "height": 0.9, "start": 0.2, "duration": 0.5, "profile": "constant"}
BASE = {
    "name": "cal",
    "robot": str(ROOT / "configs/robots/pepper.yaml"),
    "controller": PAPER,
    "backend": "reduced",
    "duration": 0.8,
    "pushes": [PUSH],
}
TARGET = 0.5  # rad/s at the end of a 0.5 s push: the controllers brake the tilt during it
TOL = 0.01  # rad/s


def _write(tmp_path, campaign, **top):
    path = tmp_path / "cal.yaml"
    path.write_text(yaml.safe_dump({**BASE, **top, "campaign": campaign}))
    return path


def _at(force: float, **changes) -> dict:
    """BASE with push 0 at ``force`` N (along x) and ``changes``, cut just after the push."""
    return {**BASE, "duration": 0.76, "pushes": [dict(PUSH, force=[force, 0.0, 0.0])], **changes}


def test_the_calibration_controller_is_the_one_used(tmp_path):
    """Three calibrations of the same push: with paper.yaml named, with recovery.yaml named (it brakes
    the tilt during the push: a stronger push for the same ψ̇_d) and open loop; each run with two
    variants (paper.yaml, and paper.yaml without its supervisor). The forces differ, and each is checked
    by an independent simulation of the push with that calibration's controller (or none); the variants
    of a row share one calibration (one file) and run on the same force."""
    nosup = {"supervisor": {"enabled": False}}
    search = {"target": TARGET, "tolerance": TOL, "force_min": 15.0, "force_max": 70.0}
    # recovery.yaml without its tilt_exit_push: with it the tilt MPC brakes the tilt below 0 by the end
    # of the push up to 70 N (ψ̇_d 0.03 rad/s there) and 90 N falls, so no force gives ψ̇_d = 0.5
    rec = yaml.safe_load(Path(RECOVERY).read_text())
    rec["supervisor"]["tilt_exit_push"] = None
    recovery = tmp_path / "recovery_no_exit_push.yaml"
    recovery.write_text(yaml.safe_dump(rec))
    campaign = {
        "report": "fig8",
        "variants": {"paper": {}, "baseline": {"controller_overrides": nosup}},
        "runs": [
            {"name": "named", "calibrate": {**search, "controller": PAPER}},
            {"name": "recovery", "calibrate": {**search, "controller": str(recovery)}},
            {"name": "open", "calibrate": {**search, "measure": "open_loop"}},
        ],
    }
    path = _write(tmp_path, campaign)
    sc = load_scenario(path)
    out = tmp_path / "out"
    rows = run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=1)
    by = {s["run"]: s for s in rows}
    assert len(rows) == 6 and len(list((out / "calibrations").glob("*.json"))) == 3
    force = {}
    for row in ("named", "recovery", "open"):
        a, b = by[f"{row}__paper"], by[f"{row}__baseline"]
        assert a["calibration"]["converged"] and a["calibration"] == b["calibration"]
        assert a["push_force"] == b["push_force"]
        force[row] = a["calibration"]["force"]
    # independent: the push at each force, simulated with the calibration's own controller (or none)
    for row, ctrl in (("named", PAPER), ("recovery", str(recovery))):
        s = parse_scenario(_at(force[row], controller=ctrl), path)
        assert run_scenario(s, mpcs=mpcs_for(s)).summary["psi_dot_d"] == pytest.approx(TARGET, abs=TOL), row
    ol = open_loop_push(parse_scenario(_at(force["open"]), path), "reduced", peak_window=0.0)
    assert ol["psi_dot_end"] == pytest.approx(TARGET, abs=TOL)
    assert force["recovery"] > force["named"] + 2.0 and force["recovery"] > force["open"] + 2.0
    # paper.yaml run at the force recovery.yaml was calibrated with: well above the target, i.e. the
    # force was not searched with the run's own controller
    assert by["recovery__paper"]["psi_dot_d"] > TARGET + 0.05
    md = (out / "report.md").read_text()
    assert "ψ̇_d open loop (controller off)" in md and "recovery_no_exit_push.yaml` running" in md


def test_calibration_key_covers_the_calibration_controllers_content(tmp_path):
    """Editing the file the calibration names changes its key and the run's resume key; the run's own
    controller does not enter the key of a named or open-loop calibration (variants share it)."""
    ctrl = tmp_path / "cal_ctrl.yaml"
    ctrl.write_text((ROOT / "configs/controllers/paper.yaml").read_text())
    campaign = {
        "variants": {"a": {}, "b": {"controller_overrides": {"supervisor": {"enabled": False}}}},
        "runs": [
            {"name": "named", "calibrate": {"target": 0.4, "controller": ctrl.name}},
            {"name": "open", "calibrate": {"target": 0.4, "measure": "open_loop"}},
            {"name": "own", "calibrate": {"target": 0.4}},
        ],
    }
    path = _write(tmp_path, campaign)

    def keys():
        sc = load_scenario(path)
        out = {}
        for run, data in expand_runs(sc.data, sc.spec.campaign):
            cal_sc = resolve_calibration(run, data, path)
            ck = calibration_key(run.calibrate, data, "reduced", cal_sc)
            out[run.name] = (ck, resume_key(run, data, "reduced", parse_scenario(data, path), ck))
        return out

    before = keys()
    assert before["named__a"][0] == before["named__b"][0]
    assert before["open__a"][0] == before["open__b"][0]
    assert before["own__a"][0] != before["own__b"][0]  # calibrated with each variant's controller
    data = yaml.safe_load(ctrl.read_text())
    data["tilt"]["weights"]["tilt_angle"] *= 2.0
    ctrl.write_text(yaml.safe_dump(data))
    after = keys()
    for name in ("named__a", "named__b"):
        assert after[name][0] != before[name][0] and after[name][1] != before[name][1]
    for name in ("open__a", "own__a", "own__b"):
        assert after[name] == before[name]


@pytest.mark.parametrize(
    "calibrate,match",
    [
        ({"target": 0.4, "measure": "open_loop", "controller": PAPER}, "is for measure: closed_loop"),
        ({"target": 0.4, "controller_overrides": {"horizon": 10}}, "controller_overrides needs controller"),
        ({"target": 0.4, "measure": "closed"}, "measure"),
        ({"target": 0.4, "controller": "missing.yaml"}, "campaign run 'r': calibrate.controller: config"),
        (
            {"target": 0.4, "controller": PAPER, "controller_overrides": {"horizon": 0}},
            "campaign run 'r': calibrate: .*horizon",
        ),
    ],
)
def test_bad_calibrations_are_one_line_errors(tmp_path, calibrate, match):
    path = _write(tmp_path, {"runs": [{"name": "r", "calibrate": calibrate}]})
    with pytest.raises(ConfigError, match=match) as err:
        sc = load_scenario(path)
        run_campaign(sc.data, path, sc.spec.campaign, tmp_path / "o", "reduced", progress=False, workers=1)
    assert "\n" not in str(err.value)
    assert not (tmp_path / "o" / "runs").exists()


def test_a_kept_calibration_is_reused_and_a_corrupt_one_redone(tmp_path):
    """The calibration file is reused by a later invocation whose runs changed (the force is not
    searched again: its trials are not rerun), and redone when it is not valid JSON."""
    search = {"target": 0.3, "measure": "open_loop", "force_min": 15.0, "force_max": 60.0, "tolerance": 0.02}
    campaign = {"runs": [{"name": "r", "calibrate": search}]}
    path = _write(tmp_path, campaign)
    sc = load_scenario(path)
    out = tmp_path / "out"
    [first] = run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=1)
    [kept] = list((out / "calibrations").glob("*.json"))
    doctored = {**json.loads(kept.read_text()), "force": 12.5}  # a marker the search would not give
    kept.write_text(json.dumps(doctored))
    path = _write(tmp_path, campaign, duration=0.9)  # the run changes, its trials (to 0.76 s) do not
    sc = load_scenario(path)
    [second] = run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=1)
    assert second["calibration"]["force"] == 12.5 and second["push_force"][0][0] == pytest.approx(12.5)
    kept.write_text("{not json")
    path = _write(tmp_path, campaign, duration=1.0)
    sc = load_scenario(path)
    [third] = run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=1)
    assert third["calibration"]["force"] == pytest.approx(first["calibration"]["force"])


def test_fig8_compare_has_the_rows_of_fig8():
    """scenarios/fig8_compare.yaml runs the paper's rows of fig8.yaml, calibrated with paper.yaml."""
    fig8 = yaml.safe_load((ROOT / "scenarios/fig8.yaml").read_text())["campaign"]["runs"]
    cmp_ = load_scenario(ROOT / "scenarios/fig8_compare.yaml")
    runs = [r.model_dump(mode="json") for r in cmp_.spec.campaign.runs]
    assert [r["name"] for r in runs] == [r["name"] for r in fig8]
    for ours, theirs in zip(runs, fig8, strict=True):
        assert ours["overrides"] == theirs["overrides"] and ours["paper"] == theirs["paper"]
        assert ours["calibrate"]["target"] == theirs["calibrate"]["target"]
        assert ours["calibrate"]["controller"] == "../configs/controllers/paper.yaml"
    assert set(cmp_.spec.campaign.variants) == {"paper", "recovery"}


def test_fig8_report_puts_variants_side_by_side():
    from toolbox.reports.campaign_report import fig8_report

    def row(run, force, recovered, impact):
        return {
            "run": run,
            "t_d": 0.7,
            "psi_dot_d": 0.6,
            "recovered": recovered,
            "fell": not recovered,
            "l_r": 1.0,
            "b_dot_max": 1.0,
            "psi_max": 0.3,
            "psi_dot_impact": impact,
            "psi_dot_impact_limit": 0.8,
            "base_velocity_limit": 2.0,
            "push_force": [[force, 0.0, 0.0]],
            "calibration": {"force": force, "achieved": 0.6, "converged": True, "measure": "closed_loop",
                            "controller": "p.yaml"},
            "paper": {"psi_dot_d": 0.61},
        }

    rows = [row("a__p", 30.0, True, -0.5), row("b__p", 40.0, False, None),
            row("a__r", 30.0, True, -0.9), row("b__r", 40.0, True, -0.6)]
    md, png = fig8_report(rows, {"description": "x"})
    assert "same pushes" in md and "`p.yaml` running" in md
    assert "| p | 1 / 2 | 1 / 1 | 0.50 | b |" in md
    assert "| r | 2 / 2 | 1 / 2 | 0.90 | — |" in md
    assert "| b | 0.70 | 0.61 | — | 40.0 | 0.60 | fell | — | 40.0 | 0.60 | recovered | 0.60 |" in md
    rows[3]["push_force"] = [[45.0, 0.0, 0.0]]
    assert "forces differ" in fig8_report(rows, {})[0]
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
@pytest.mark.parametrize("backend,least_paper,least_recovery", [("reduced", 9, 9), ("pybullet", 8, 9)])
def test_fig8_compare_recovers_every_row_with_the_recovery_controller(
    tmp_path, backend, least_paper, least_recovery
):
    """The shipped comparison, end to end: one calibration per row (with paper.yaml), both variants on
    that force; on the reduced plant both controllers recover all nine rows; on PyBullet paper.yaml all
    but strong_2 (base speed limit) and recovery.yaml all nine (with the paper's no-tilt velocity weight
    it lost strong_3, re-tilting while braking: README "Campaigns and Fig. 8"); recovered rows touch
    down within ψ̇_lim + 0.05."""
    path = ROOT / "scenarios" / "fig8_compare.yaml"
    sc = load_scenario(path)
    out = tmp_path / "cmp"
    rows = run_campaign(sc.data, path, sc.spec.campaign, out, backend, progress=False, workers=1)
    assert len(rows) == 18 and len(list((out / "calibrations").glob("*.json"))) == 9
    by = {s["run"]: s for s in rows}
    for name in {s["run"].rsplit("__", 1)[0] for s in rows}:
        assert by[f"{name}__paper"]["push_force"] == by[f"{name}__recovery"]["push_force"], name
    recovered = {
        v: [s for s in rows if s["run"].endswith(f"__{v}") and s["recovered"]] for v in ("paper", "recovery")
    }
    assert len(recovered["recovery"]) >= least_recovery, [s["run"] for s in rows if not s["recovered"]]
    assert len(recovered["paper"]) >= least_paper, [s["run"] for s in rows if not s["recovered"]]
    for s in recovered["paper"] + recovered["recovery"]:
        assert abs(s["psi_dot_impact"]) <= s["psi_dot_impact_limit"] + 0.05, s["run"]
