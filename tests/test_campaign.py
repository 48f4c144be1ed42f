"""Campaigns: run expansion, force calibration, resume without redoing, a process pool."""

from __future__ import annotations

import json

import pytest
import yaml

from toolbox.exceptions import ConfigError
from toolbox.experiments.campaign import CampaignSpec, expand_runs, set_path
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import load_scenario, parse_scenario

from .conftest import ROOT

BASE = {
    "name": "camp",
    "robot": str(ROOT / "configs/robots/pepper.yaml"),
    "controller": str(ROOT / "configs/controllers/paper.yaml"),
    "backend": "reduced",
    "duration": 0.8,
    "pushes": [
        {"force": [60.0, 0.0, 0.0], "height": 0.9, "start": 0.2, "duration": 0.2, "profile": "half_sine"}
    ],
}


def _write(tmp_path, campaign):
    path = tmp_path / "camp.yaml"
    path.write_text(yaml.safe_dump({**BASE, "campaign": campaign}))
    return path


def test_set_path_indexes_lists_and_creates_mappings():
    d = {"pushes": [{"force": [1, 2, 3]}]}
    set_path(d, "pushes.0.force", [4, 5, 6])
    set_path(d, "reference.yaw_rate", 0.5)
    assert d == {"pushes": [{"force": [4, 5, 6]}], "reference": {"yaw_rate": 0.5}}
    with pytest.raises(ConfigError, match="no list element '3'"):
        set_path(d, "pushes.3.force", 1)


def test_grid_is_the_cartesian_product():
    spec = CampaignSpec(
        grid={"pushes.0.force": [[40, 0, 0], [50, 0, 0], [60, 0, 0]], "pushes.0.duration": [0.2, 0.4]}
    )
    runs = expand_runs(BASE, spec)
    assert len(runs) == 6 and len({r.name for r, _ in runs}) == 6
    combos = {(tuple(d["pushes"][0]["force"]), d["pushes"][0]["duration"]) for _, d in runs}
    assert combos == {((f, 0, 0), t) for f in (40, 50, 60) for t in (0.2, 0.4)}


def test_calibrated_force_reproduces_the_target_tilt_rate(tmp_path, paper_mpcs):
    from toolbox.experiments.campaign import run_campaign

    path = _write(tmp_path, {"runs": [{"name": "cal", "calibrate": {"target": 0.45, "tolerance": 0.005}}]})
    sc = load_scenario(path)
    [s] = run_campaign(
        sc.data, path, sc.spec.campaign, tmp_path / "out", "reduced", progress=False, workers=1
    )
    assert s["calibration"]["converged"]
    # an independent run at the found force (not the campaign's own numbers) gives the target
    data = {**BASE, "duration": 0.5}
    data["pushes"] = [dict(BASE["pushes"][0], force=s["push_force"][0])]
    check = run_scenario(parse_scenario(data, path), mpcs=paper_mpcs).summary
    assert check["psi_dot_d"] == pytest.approx(0.45, abs=0.005)


def test_finished_runs_are_not_redone_and_changed_runs_are(tmp_path):
    from toolbox.experiments.campaign import run_campaign

    campaign = {"runs": [{"name": "a"}, {"name": "b", "overrides": {"duration": 0.6}}]}
    path = _write(tmp_path, campaign)
    sc = load_scenario(path)
    out = tmp_path / "out"
    run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=1)
    stamp = {n: (out / "runs" / n / "summary.json").stat().st_mtime_ns for n in ("a", "b")}
    (out / "runs" / "a" / "summary.json").write_text(
        json.dumps({**json.loads((out / "runs" / "a" / "summary.json").read_text()), "marker": 1})
    )
    campaign["runs"][1]["overrides"]["duration"] = 0.7  # run b changed: redone; run a kept
    path = _write(tmp_path, campaign)
    sc = load_scenario(path)
    summaries = run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=1)
    by = {s["run"]: s for s in summaries}
    assert by["a"].get("marker") == 1  # loaded, not recomputed
    assert (out / "runs" / "b" / "summary.json").stat().st_mtime_ns != stamp["b"]
    assert by["b"]["duration_s"] == pytest.approx(0.7)
    assert (out / "report.md").is_file() and (out / "results.json").is_file()


def test_process_pool_gives_the_same_results_as_one_process(tmp_path):
    from toolbox.experiments.campaign import run_campaign

    campaign = {"grid": {"pushes.0.force": [[55, 0, 0], [75, 0, 0]]}}
    path = _write(tmp_path, campaign)
    sc = load_scenario(path)
    one = run_campaign(
        sc.data, path, sc.spec.campaign, tmp_path / "one", "reduced", progress=False, workers=1
    )
    two = run_campaign(
        sc.data, path, sc.spec.campaign, tmp_path / "two", "reduced", progress=False, workers=2
    )
    for a, b in zip(one, two, strict=True):
        assert a["run"] == b["run"] and a["psi_max"] == b["psi_max"] and a["states"] == b["states"]


def test_bad_campaigns_are_one_line_errors(tmp_path):
    with pytest.raises(ConfigError, match="campaign needs 'runs', 'grid' or 'random'"):
        load_scenario(_write(tmp_path, {}))
    with pytest.raises(ConfigError, match="force_min"):
        load_scenario(
            _write(
                tmp_path,
                {"runs": [{"name": "x", "calibrate": {"target": 0.3, "force_min": 9, "force_max": 5}}]},
            )
        )


def test_campaign_on_a_local_dask_cluster_matches_the_process_pool(tmp_path):
    distributed = pytest.importorskip("distributed")
    from toolbox.experiments.campaign import run_campaign

    campaign = {"grid": {"pushes.0.force": [[55, 0, 0], [75, 0, 0]]}}
    path = _write(tmp_path, campaign)
    sc = load_scenario(path)
    local = run_campaign(
        sc.data, path, sc.spec.campaign, tmp_path / "pool", "reduced", progress=False, workers=1
    )
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        on_dask = run_campaign(
            sc.data,
            path,
            sc.spec.campaign,
            tmp_path / "dask",
            "reduced",
            progress=False,
            dask=cluster.scheduler_address,
        )
    assert [s["run"] for s in on_dask] == [s["run"] for s in local]
    for a, b in zip(local, on_dask, strict=True):
        assert a["psi_max"] == b["psi_max"] and a["states"] == b["states"]
    assert (tmp_path / "dask" / "report.md").is_file()


def test_unreachable_dask_scheduler_is_a_one_line_error(tmp_path):
    pytest.importorskip("distributed")
    from toolbox.exceptions import ToolboxError
    from toolbox.experiments.campaign import run_campaign

    path = _write(tmp_path, {"runs": [{"name": "a"}]})
    sc = load_scenario(path)
    with pytest.raises(ToolboxError, match="cannot reach the scheduler"):
        run_campaign(
            sc.data,
            path,
            sc.spec.campaign,
            tmp_path / "o",
            "reduced",
            progress=False,
            dask="tcp://127.0.0.1:1",
        )


def test_variants_run_every_grid_point_once_per_controller(tmp_path):
    from toolbox.experiments.campaign import run_campaign, variant_of

    campaign = {
        "grid": {"pushes.0.force": [[75, 0, 0]]},
        "report": "comparison",
        "variants": {"full": {}, "baseline": {"controller_overrides": {"supervisor": {"enabled": False}}}},
    }
    path = _write(tmp_path, {**campaign})
    sc = load_scenario(path)
    out = tmp_path / "out"
    summaries = run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=1)
    assert sorted(variant_of(s["run"]) for s in summaries) == ["baseline", "full"]
    by = {variant_of(s["run"]): s for s in summaries}
    # the baseline never leaves no_tilt except to fall; the full supervisor does engage
    assert {x["state"] for x in by["baseline"]["states"]} <= {"no_tilt", "fallen"}
    assert "tilt" in {x["state"] for x in by["full"]["states"]} or "landing" in {
        x["state"] for x in by["full"]["states"]
    }
    md = (out / "report.md").read_text()
    assert "| full | 1 |" in md and "| baseline | 1 |" in md


def _fig8_summary(run: str, recovered: bool, b_dot_max: float) -> dict:
    return {
        "run": run,
        "t_d": 0.7,
        "psi_dot_d": 0.61,
        "recovered": recovered,
        "fell": not recovered,
        "l_r": 1.8,
        "b_dot_max": b_dot_max,
        "psi_max": 0.3 if recovered else 1.79,
        "psi_dot_impact": -0.4 if recovered else None,
        "psi_dot_impact_limit": 0.8,
        "base_velocity_limit": 2.0,
        "push_force": [[54.8, 0.0, 0.0]],
        "calibration": {"force": 54.8, "achieved": 0.61, "trials": 5, "converged": True},
        "paper": {"psi_dot_d": 0.61, "t_d": 0.7, "l_r": 1.2, "b_dot_max": 1.5, "psi_max": 0.32,
                  "psi_dot_impact": 0.83},
    }


def test_fig8_report_names_the_rows_lost_at_the_velocity_limit():
    from toolbox.reports.campaign_report import fig8_report

    rows = [
        _fig8_summary("at_limit", False, 2.05),
        _fig8_summary("below_limit", False, 1.2),
        _fig8_summary("fine", True, 1.4),
    ]
    text, png = fig8_report(rows, {"description": "test"})
    notes = [line for line in text.splitlines() if line.startswith("- ")]
    assert any("at_limit" in n and "velocity limit (2.05 m/s, limit 2.00 m/s)" in n for n in notes)
    assert any("below_limit" in n and "not recovered" in n and "velocity limit" not in n for n in notes)
    assert not any("fine" in n for n in notes)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
@pytest.mark.parametrize("backend,least", [("reduced", 9), ("pybullet", 8)])
def test_fig8_campaign_recovers_the_paper_rows(tmp_path, backend, least):
    """The shipped Fig. 8 campaign, end to end: forces calibrated, rows run, report written. Every row
    recovers on the reduced plant; on PyBullet all but strong_2 (the base reaches its velocity limit,
    see README) — a guard against losing rows. Recovered rows land within ψ̇_lim + 0.05 and the weak
    rows end within 0.1 m of where they started."""
    import numpy as np

    from toolbox.experiments.campaign import run_campaign

    path = ROOT / "scenarios" / "fig8.yaml"
    sc = load_scenario(path)
    out = tmp_path / "fig8"
    rows = run_campaign(sc.data, path, sc.spec.campaign, out, backend, progress=False)
    assert (out / "report.md").is_file() and (out / "report.png").is_file()
    assert len(rows) == 9 and all(r["calibration"]["converged"] for r in rows)
    recovered = [r for r in rows if r["recovered"]]
    assert len(recovered) >= least, [r["run"] for r in rows if not r["recovered"]]
    for r in recovered:
        assert abs(r["psi_dot_impact"]) <= r["psi_dot_impact_limit"] + 0.05, r["run"]
    for r in rows:
        if r["run"].startswith("weak"):
            log = np.load(out / "runs" / r["run"] / "log.npz")
            assert np.linalg.norm(log["b"][-1, :, 0] - log["b"][0, :, 0]) < 0.1, r["run"]
