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


def _silhouette_box(frame: np.ndarray) -> tuple[int, int, int, int]:
    """(left, top, right, bottom) pixels of what is neither the checkered floor nor the sky in a
    picture of PyBullet's TinyRenderer (those are three flat colours)."""
    robot = np.ones(frame.shape[:2], bool)
    for colour in ((239, 239, 239), (162, 186, 239), (255, 255, 255)):
        robot &= np.any(np.abs(frame.astype(int) - colour) > 3, axis=-1)
    rows, cols = np.nonzero(robot)
    return int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max())


def test_a_reduced_plant_robustness_campaign_animates_its_worst_run_in_3d(tmp_path):
    """Reduced plant (no camera): the worst run (largest tilt among those not recovered) is replayed
    from its own log with the PyBullet robot and camera into worst.gif, one frame every 2 control
    periods of 20 ms (0.04 s); the robot's silhouette moves between the standing first frame and the
    most tilted one; both reports link the animation."""
    pytest.importorskip("pybullet")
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
    with np.load(out / "runs" / worst["run"] / "log.npz") as log:
        samples, psi, axis = len(log["t"]), log["psi"], log["tilt_axis"]
        assert axis[0] < 0  # standing at first
        k_tilted = int(np.argmax(np.where(axis >= 0, psi, 0.0)[::2]))  # the most tilted frame
        assert psi[2 * k_tilted] > 0.2
    pictures, durations = [], []  # Pillow merges identical consecutive frames, adding their durations
    with Image.open(out / "worst.gif") as gif:
        assert gif.size == (320, 240)
        for k in range(gif.n_frames):
            gif.seek(k)
            pictures.append(np.asarray(gif.convert("RGB")))
            durations.append(gif.info["duration"])
    assert len(pictures) > 1 and sum(durations) == 40 * len(range(0, samples, 2))  # ms, 0.04 s a frame
    shown = np.searchsorted(np.cumsum(durations), 40 * k_tilted, side="right")  # the picture at that time
    boxes = [_silhouette_box(pictures[0]), _silhouette_box(pictures[shown])]
    (l0, t0, r0, b0), (l1, t1, r1, b1) = boxes
    # tilted by more than 0.2 rad the robot leans: its silhouette's box changes by tens of pixels
    assert max(abs(l1 - l0), abs(t1 - t0), abs(r1 - r0), abs(b1 - b0)) > 20
    report = (out / "report.md").read_text()
    assert f"**{worst['run']}**" in report and "animated in 3-D" in report
    assert "[worst.gif](worst.gif)" in report
    assert '<a href="worst.gif">worst.gif</a>' in (out / "report.html").read_text()
