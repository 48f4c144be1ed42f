"""Scenario files: validation (one-line errors, no traceback) and the files a run writes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from toolbox import atomic
from toolbox.cli import main
from toolbox.exceptions import ConfigError
from toolbox.experiments.runner import run_scenario, write_results
from toolbox.experiments.scenario import deep_merge, load_scenario
from toolbox.plants.base import Push

from .conftest import SCENARIOS

SHIPPED = sorted(SCENARIOS.glob("*.yaml"))


def _write(tmp_path: Path, data: dict) -> Path:
    """A scenario file beside the shipped ones' config paths (absolute, so the tmp folder works)."""
    d = yaml.safe_load((SCENARIOS / "medium_push.yaml").read_text())
    d["robot"] = str((SCENARIOS / d["robot"]).resolve())
    d["controller"] = str((SCENARIOS / d["controller"]).resolve())
    d = deep_merge(d, data) if data else d
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_scenario_is_valid(path, capsys):
    assert main(["validate", str(path)]) == 0
    assert "valid scenario" in capsys.readouterr().out


BAD = [
    (
        {"pushes": [{"force": [1, 0, 0], "height": 0.9, "start": 0.1, "duration": 0.2, "colour": "red"}]},
        "pushes.0.colour",
        "unknown key",
    ),
    ({"duration": -1.0}, "duration", "greater than 0"),
    ({"controller": "/nonexistent/paper.yaml"}, "controller", "not found"),
    (
        {"pushes": [{"force": [1, 0, 0], "height": 0.9, "start": 0.1, "duration": 0.0}]},
        "pushes.0.duration",
        "greater than 0",
    ),
    ({"backend": "mujoco"}, "backend", "must be one of ['reduced', 'pybullet']"),
    ({"controller_overrides": {"horizon": 1}}, "horizon", "greater than or equal to 2"),
]


@pytest.mark.parametrize("change,field,needle", BAD, ids=[b[1] for b in BAD])
def test_malformed_scenarios_are_rejected_in_one_line_by_validate_and_run(tmp_path, change, field, needle):
    path = _write(tmp_path, change)
    for cmd in (["validate", str(path)], ["run", str(path), "--out", str(tmp_path / "out"), "--no-progress"]):
        proc = subprocess.run([sys.executable, "-m", "toolbox.cli", *cmd], capture_output=True, text=True)
        assert proc.returncode == 2, proc.stderr
        assert field in proc.stderr and needle in proc.stderr, proc.stderr
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()  # nothing written for a rejected scenario


def test_push_profiles_have_the_closed_form_impulse():
    F, T = 50.0, 0.3
    for profile, impulse in (("constant", F * T), ("ramp", F * T / 2), ("half_sine", 2 * F * T / np.pi)):
        p = Push(force=(F, 0.0, 0.0), height=0.9, start=1.0, duration=T, profile=profile)
        ts = np.linspace(0.9, 1.5, 600001)
        fx = np.array([p.force_at(t)[0] for t in ts[::100]])
        assert np.trapezoid(fx, ts[::100]) == pytest.approx(impulse, rel=2e-3)


def test_run_writes_summary_log_and_plots(tmp_path, paper_mpcs):
    scenario = load_scenario(SCENARIOS / "weak_push.yaml")
    result = run_scenario(scenario, backend="reduced", mpcs=paper_mpcs)
    paths = write_results(result, scenario, tmp_path / "weak")
    summary = json.loads(paths["summary"].read_text())
    for key in (
        "recovered",
        "fell",
        "states",
        "psi_dot_d",
        "t_d",
        "l_r",
        "b_dot_max",
        "psi_max",
        "psi_dot_impact",
        "fallbacks",
        "solve_time_s",
    ):
        assert key in summary
    assert summary["t_d"] == pytest.approx(0.2)
    log = np.load(paths["log"])
    assert log["t"].shape[0] == int(round(2.0 / 0.02)) + 1
    assert paths["plots"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the logged psi_dot_d is the true tilt rate at the end of the push (t = 0.4 s)
    k = int(np.argmin(np.abs(log["t"] - 0.4)))
    assert summary["psi_dot_d"] == pytest.approx(float(log["psi_dot"][k]))


def test_a_failed_write_leaves_the_previous_summary_intact(tmp_path, monkeypatch, paper_mpcs):
    scenario = load_scenario(SCENARIOS / "weak_push.yaml")
    result = run_scenario(scenario, backend="reduced", mpcs=paper_mpcs)
    out = tmp_path / "weak"
    write_results(result, scenario, out)
    before = (out / "summary.json").read_bytes()

    def broken_plot(*args, **kwargs):
        raise RuntimeError("disk full while plotting")

    monkeypatch.setattr("toolbox.reports.plots.plot_run", broken_plot)
    result.summary["psi_max"] = 99.0
    with pytest.raises(RuntimeError):
        write_results(result, scenario, out)
    assert (out / "summary.json").read_bytes() == before
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_atomic_write_does_not_replace_on_failure(tmp_path):
    target = tmp_path / "f.json"
    atomic.write_json(target, {"a": 1})
    with pytest.raises(ValueError):
        atomic.write_json(target, {"a": float("nan")})  # JSON has no NaN: refused before replacing
    assert json.loads(target.read_text()) == {"a": 1}


def test_unknown_key_in_scenario_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="unknown key"):
        load_scenario(_write(tmp_path, {"speed": 3}))
