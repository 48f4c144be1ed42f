"""The robustness report: Wilson intervals against SciPy's, and a small paired random campaign end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from scipy.stats import binomtest

from toolbox.experiments.campaign import run_campaign
from toolbox.experiments.scenario import load_scenario
from toolbox.reports.robustness_report import wilson_interval

from .conftest import ROOT


@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (517, 1000), (1, 2)])
def test_wilson_interval_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_a_paired_random_campaign_reports_rates_factors_and_replays(tmp_path):
    data = yaml.safe_load((ROOT / "scenarios/robustness.yaml").read_text())
    data["robot"] = str(ROOT / "configs/robots/pepper.yaml")
    data["controller"] = str(ROOT / "configs/controllers/paper.yaml")
    data["duration"] = 1.2
    data["campaign"]["random"]["runs"] = 3
    path = tmp_path / "rob.yaml"
    path.write_text(yaml.safe_dump(data))
    sc = load_scenario(path)
    out = tmp_path / "out"
    summaries = run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=1)
    names = sorted(s["run"] for s in summaries)
    assert names == sorted(f"random_000{i}__{v}" for i in range(3) for v in ("mismatch", "nominal"))
    by = {s["run"]: s for s in summaries}
    for i in range(3):
        mis, nom = by[f"random_000{i}__mismatch"], by[f"random_000{i}__nominal"]
        assert mis["push_force"] == nom["push_force"]  # the same push
        assert "plant.control_delay" in mis["sampled"] and "plant.control_delay" not in nom["sampled"]
    report = (out / "report.md").read_text()
    assert "| mismatch | 3 |" in report and "| nominal | 3 |" in report
    assert "plant.robot_overrides.upper_body.mass" in report and "pushes.0.force azimuth [deg]" in report
    assert (out / "report.html").is_file() and (out / "robustness.png").read_bytes()[:4] == b"\x89PNG"
    not_recovered = [s for s in summaries if not s["recovered"]]
    for s in not_recovered:
        assert f"--only {s['run']}" in report
    assert len(json.loads((out / "results.json").read_text())) == 6


def test_a_reduced_plant_robustness_campaign_animates_its_worst_run(tmp_path):
    """Reduced plant (no camera): the worst run (largest tilt among those not recovered) is drawn in the
    side view from its own log into worst.gif, one frame every 2 control periods of 20 ms (25 frames/s),
    and both reports link it."""
    from PIL import Image

    data = yaml.safe_load((ROOT / "scenarios/robustness.yaml").read_text())
    data["robot"] = str(ROOT / "configs/robots/pepper.yaml")
    data["controller"] = str(ROOT / "configs/controllers/paper.yaml")
    data["duration"] = 1.5
    random = data["campaign"]["random"]
    random.update(runs=2, paired_nominal=False)
    random["sample"]["pushes.0.force"]["polar"]["magnitude"] = {"uniform": [150.0, 160.0]}  # beyond the limit
    path = tmp_path / "rob.yaml"
    path.write_text(yaml.safe_dump(data))
    sc = load_scenario(path)
    out = tmp_path / "out"
    summaries = run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=1)
    failed = [s for s in summaries if not s["recovered"]]
    assert failed, "a push of 150 N for 0.2 s must not be recovered"
    worst = max(failed, key=lambda s: s["psi_max"])
    with Image.open(out / "worst.gif") as gif:
        n_frames = gif.n_frames
    with np.load(out / "runs" / worst["run"] / "log.npz") as log:
        samples = len(log["t"])
    assert n_frames > 1 and n_frames == len(range(0, samples, 2))
    report = (out / "report.md").read_text()
    assert f"**{worst['run']}**" in report and "[worst.gif](worst.gif)" in report
    assert '<a href="worst.gif">worst.gif</a>' in (out / "report.html").read_text()
