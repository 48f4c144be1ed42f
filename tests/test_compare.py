"""Open-loop model comparison: on the reduced plant (whose physics is the exact model) the exact model
must reproduce the recorded tilt, and the linear model (7) must not, more so at larger tilts."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.experiments.compare import compare_logs, summarize_comparison, write_comparison
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import load_scenario
from toolbox.model.robot import Robot

from .conftest import SCENARIOS


@pytest.fixture(scope="module")
def medium_result(paper_mpcs):
    sc = load_scenario(SCENARIOS / "medium_push.yaml")
    run = run_scenario(sc, backend="reduced", mpcs=paper_mpcs, fine_substeps=10)
    pushes = list(sc.spec.pushes)
    robot = Robot(sc.robot_config)
    return robot, run, compare_logs(robot, {"medium": (run.fine_log, pushes)}, horizon=0.3)


def test_fine_log_records_the_motion_between_control_steps(medium_result):
    _, run, _ = medium_result
    fine, coarse = run.fine_log, run.log
    assert len(fine["t"]) == 10 * (len(coarse["t"]) - 1) + 1
    assert np.allclose(fine["t"][::10], coarse["t"])
    assert np.allclose(fine["psi"][::10], coarse["psi"], atol=1e-12)


def test_exact_model_reproduces_the_reduced_plant_and_the_linear_one_does_not(medium_result):
    _, _, result = medium_result
    s = summarize_comparison(result)
    assert s["windows"] >= 10
    exact, linear = s["models"]["exact"]["psi_end"], s["models"]["linear"]["psi_end"]
    assert exact["max"] < 1e-4  # same physics, driven by the same recorded inputs
    assert linear["median"] > 10 * exact["median"]
    assert linear["max"] > 5e-4  # the linearisation (4) and the neglected pivot inertia show


def test_exact_rotation_estimator_beats_the_paper_formula_at_touchdown(medium_result):
    _, _, result = medium_result
    s = summarize_comparison(result)["impacts"]
    assert s["n"] >= 1
    assert s["exact_rotation"]["median"] < s["paper"]["median"]


def test_report_files_are_written(medium_result, tmp_path):
    _, _, result = medium_result
    paths = write_comparison(result, tmp_path, "medium", "reduced")
    md = paths["report"].read_text()
    assert "| linear |" in md and "| exact |" in md and "What the numbers say" in md
    html = paths["html"].read_text()
    assert html.count("data:image/png;base64,") == 2 and "<table>" in html


def test_compare_on_a_campaign_with_variants_writes_one_report_with_both_loops(tmp_path):
    import yaml

    from toolbox.experiments.compare import run_comparison

    from .conftest import ROOT

    data = {
        "name": "cmp",
        "robot": str(ROOT / "configs/robots/pepper.yaml"),
        "controller": str(ROOT / "configs/controllers/paper.yaml"),
        "backend": "reduced",
        "duration": 1.5,
        "pushes": [
            {"force": [100.0, 0.0, 0.0], "height": 0.9, "start": 0.2, "duration": 0.2, "profile": "half_sine"}
        ],
        "campaign": {
            "report": "comparison",
            "grid": {"pushes.0.duration": [0.2]},
            "variants": {
                "full": {},
                "baseline": {"controller_overrides": {"supervisor": {"enabled": False}}},
            },
        },
    }
    path = tmp_path / "cmp.yaml"
    path.write_text(yaml.safe_dump(data))
    paths = run_comparison(load_scenario(path), backend="reduced", out=tmp_path / "out", progress=False)
    md = paths["report"].read_text()
    assert "| linear |" in md and "## Closed loop" in md
    assert "| full | 1 | 1 (100 %)" in md and "| baseline | 1 | 0 (0 %)" in md  # 100 N: recovered vs fell
    assert paths["html"].read_text().count("data:image/png;base64,") == 3


def test_model_difference_by_initial_tilt(medium_result, paper_mpcs, tmp_path):
    """The table by ψ₀ (weak and medium pushes on the reduced plant): windows counted in the bin of their
    ψ₀, and the models' difference is the linear model's error there (the exact model is the truth, to
    1e-4)."""
    from toolbox.experiments.compare import PSI0_BINS

    robot, medium, _ = medium_result
    runs = {}
    for name, run in (("medium", medium), ("weak", None)):
        sc = load_scenario(SCENARIOS / f"{name}_push.yaml")
        if run is None:
            run = run_scenario(sc, backend="reduced", mpcs=paper_mpcs, fine_substeps=10)
        pushes = list(sc.spec.pushes)
        runs[name] = (run.fine_log, pushes)
    result = compare_logs(robot, runs, horizon=0.3)
    bins = summarize_comparison(result)["by_psi0"]
    psi0 = np.array([w["psi0"] for w in result["windows"]])
    edges = [lo for lo, _ in PSI0_BINS[1:]]
    counts = np.bincount(np.digitize(psi0, edges), minlength=len(PSI0_BINS))
    assert [b["windows"] for b in bins] == counts.tolist()
    assert bins[0]["windows"] >= 1 and bins[1]["windows"] >= 3
    for b in bins[:2]:
        assert abs(b["linear_minus_exact"]["median"] - b["linear"]["median"]) < 1e-4
        assert b["linear"]["median"] > 1e-3  # the linearisation shows at both tilts
    md = write_comparison(result, tmp_path, "medium", "reduced")["report"].read_text()
    assert "| 0.1 – 0.2 |" in md and "linear − exact" in md
