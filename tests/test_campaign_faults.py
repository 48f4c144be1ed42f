"""Faults are results, not crashes: a run that raises, or whose worker process dies, is recorded in its
folder and in the report, and the campaign goes on (the other runs' results are the ones they get alone)."""

from __future__ import annotations

import json
import os

import pytest
import yaml

from toolbox.experiments.campaign import run_campaign
from toolbox.experiments.scenario import load_scenario
from toolbox.plants import registry
from toolbox.plants.reduced import ReducedPlant

from .conftest import ROOT

BAD_FORCE = 77.0  # N: the push the faulty plant cannot take


class _Faulty(ReducedPlant):
    """The reduced plant, which fails once a push of BAD_FORCE N acts on it: by raising (``kind='raise'``)
    or by killing its own process (``kind='die'``, like a crash in native code)."""

    kind = "raise"

    def step(self, command, duration, pushes):
        if any(abs(p.force[0] - BAD_FORCE) < 1e-9 for p in pushes):
            if type(self).kind == "die":
                os._exit(3)
            raise RuntimeError("contact solver diverged")
        return super().step(command, duration, pushes)


@pytest.fixture
def faulty(monkeypatch):
    monkeypatch.setitem(registry._FACTORIES, "faulty", lambda robot, **o: _Faulty(robot, **o))
    monkeypatch.setattr(_Faulty, "kind", "raise")
    return _Faulty


def _campaign(tmp_path, forces):
    data = {
        "name": "faults",
        "robot": str(ROOT / "configs/robots/pepper.yaml"),
        "controller": str(ROOT / "configs/controllers/paper.yaml"),
        "backend": "faulty",
        "duration": 1.0,
        "pushes": [{"force": [60.0, 0, 0], "height": 0.9, "start": 0.1, "duration": 0.1}],
        "campaign": {"grid": {"pushes.0.force": [[f, 0, 0] for f in forces]}},
    }
    path = tmp_path / "faults.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _run(path, out, workers):
    sc = load_scenario(path)
    return run_campaign(sc.data, path, sc.spec.campaign, out, "faulty", progress=False, workers=workers)


def test_an_exception_in_a_run_is_recorded_and_the_campaign_goes_on(tmp_path, faulty):
    path = _campaign(tmp_path, [40.0, BAD_FORCE, 50.0])
    out = tmp_path / "out"
    summaries = _run(path, out, workers=1)
    by = {s["run"]: s for s in summaries}
    assert len(by) == 3
    bad = next(s for s in summaries if s.get("error"))
    assert bad["error"] == "RuntimeError: contact solver diverged" and bad["outcome"] == "error"
    assert bad["recovered"] is False
    folder = out / "runs" / bad["run"]
    assert (
        "Traceback" in (folder / "error.txt").read_text()
        and "contact solver diverged" in (folder / "error.txt").read_text()
    )
    assert json.loads((folder / "summary.json").read_text())["error"] == bad["error"]
    good = [s for s in summaries if not s.get("error")]
    assert [s["outcome"] for s in good] == ["recovered", "recovered"]
    report = (out / "report.md").read_text()
    assert "Faults: 1 of 3 runs ended in an error" in report and bad["run"] in report
    # the same runs alone on the plain reduced plant give the same results as inside the faulty campaign
    alone = _run(_campaign(tmp_path / "..", [40.0, 50.0]), tmp_path / "alone", workers=1)
    assert [s["psi_max"] for s in alone] == [s["psi_max"] for s in good]
    # resumed: nothing redone, the fault included (same inputs, same code)
    again = _run(path, out, workers=1)
    assert all(s["reused"] for s in again)


def test_a_worker_that_dies_is_recorded_and_the_other_runs_finish(tmp_path, faulty):
    faulty.kind = "die"
    path = _campaign(tmp_path, [40.0, BAD_FORCE, 50.0])
    summaries = _run(path, tmp_path / "out", workers=2)
    errors = [s for s in summaries if s.get("error")]
    assert len(summaries) == 3 and len(errors) == 1
    assert "worker process died" in errors[0]["error"] and "force77" in errors[0]["run"]
    assert all(s["outcome"] == "recovered" for s in summaries if not s.get("error"))


def test_mpcs_that_cannot_be_built_fault_their_runs_not_the_2_worker_campaign(tmp_path, monkeypatch):
    """The MPCs are condensed once in the campaign's process before a 2-worker pool forks; a
    configuration whose build raises faults its own runs (recorded, in the workers) and the others run."""
    from toolbox.exceptions import ModelError
    from toolbox.experiments import campaign

    built = campaign.mpcs_for

    def mpcs_for(scenario, *args):
        if scenario.spec.pushes[0].force[0] == BAD_FORCE:
            raise ModelError("the QP Hessian's condition number exceeds the limit")
        return built(scenario, *args)

    monkeypatch.setattr(campaign, "mpcs_for", mpcs_for)
    data = yaml.safe_load(_campaign(tmp_path, [40.0, BAD_FORCE, 50.0]).read_text())
    data["backend"] = "reduced"
    path = tmp_path / "build.yaml"
    path.write_text(yaml.safe_dump(data))
    sc = load_scenario(path)
    summaries = run_campaign(sc.data, path, sc.spec.campaign, tmp_path / "out", "reduced", False, workers=2)
    by = {s["run"]: s for s in summaries}
    assert len(by) == 3
    bad = [s for s in summaries if s.get("error")]
    assert [s["run"] for s in bad] == [r for r in by if "force77" in r]
    assert bad[0]["error"] == "ModelError: the QP Hessian's condition number exceeds the limit"
    assert all(s["outcome"] == "recovered" for s in summaries if not s.get("error"))


def test_a_random_campaign_interrupted_by_sigint_resumes_without_redoing_or_blaming(tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) stops a 2-worker random
    campaign; no run is recorded as a fault, and the rerun reuses every finished run and does the rest."""
    import signal
    import subprocess
    import sys
    import time

    data = {
        "name": "interrupted",
        "robot": str(ROOT / "configs/robots/pepper.yaml"),
        "controller": str(ROOT / "configs/controllers/paper.yaml"),
        "backend": "reduced",
        "duration": 1.0,
        "pushes": [{"force": [60.0, 0, 0], "height": 0.9, "start": 0.1, "duration": 0.1}],
        "campaign": {
            "run_plots": False,
            "random": {"runs": 8, "seed": 1, "sample": {"pushes.0.height": {"uniform": [0.6, 1.0]}}},
        },
    }
    path = tmp_path / "interrupted.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "toolbox.cli", "run", str(path), "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(
        [*cmd, "--workers", "2"],
        cwd=ROOT,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # as a terminal's (a CI job
        # started in the background inherits SIGINT ignored, and the toolbox respects that)
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 300
        while len(list(out.glob("runs/*/summary.json"))) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode != 0
    finished = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("runs/*/summary.json")}
    assert 2 <= len(finished) < 8
    assert not any(json.loads((out / "runs" / n / "summary.json").read_text()).get("error") for n in finished)
    sc = load_scenario(path)
    summaries = run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=2)
    assert len(summaries) == 8 and not any(s.get("error") for s in summaries)
    assert {s["run"] for s in summaries if s["reused"]} == set(finished)
    assert all((out / "runs" / n / "summary.json").stat().st_mtime_ns == t for n, t in finished.items())


def _interrupting_payload(tmp_path):
    return {"out": str(tmp_path / "run"), "run": {"name": "r"}, "hash": "h"}


@pytest.mark.parametrize("swallow", [False, True])
def test_an_interrupt_a_library_turns_into_an_error_or_swallows_is_not_a_fault(
    tmp_path, monkeypatch, swallow
):
    """SIGINT inside a run whose code (a native solver, a fallback chain) converts the
    KeyboardInterrupt into a RuntimeError, or swallows it and finishes: the campaign is interrupted,
    no fault is recorded and no summary is left (the run is redone on resume)."""
    import signal

    from toolbox.experiments import campaign

    def run(payload):
        try:
            os.kill(os.getpid(), signal.SIGINT)
        except KeyboardInterrupt:
            if not swallow:
                raise RuntimeError("solver interrupted") from None
        out = campaign.Path(payload["out"])
        (out / "summary.json").write_text(json.dumps({"run": "r", "outcome": "recovered"}))
        return {"run": "r"}

    monkeypatch.setattr(campaign, "execute_run", run)
    payload = _interrupting_payload(tmp_path)
    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal
    try:
        with pytest.raises(KeyboardInterrupt):
            campaign.execute_run_recorded(payload)
        restored = signal.getsignal(signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, before)
    out = tmp_path / "run"
    assert not (out / "summary.json").exists() and not (out / "error.txt").exists()
    assert not (out / campaign.RUNNING_MARKER).exists()
    assert restored is signal.default_int_handler


def test_an_error_without_an_interrupt_is_still_a_fault(tmp_path, monkeypatch):
    from toolbox.experiments import campaign

    def run(payload):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(campaign, "execute_run", run)
    summary = campaign.execute_run_recorded(_interrupting_payload(tmp_path))
    assert summary["error"] == "RuntimeError: solver exploded"
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["outcome"] == "error"


def test_an_ignored_sigint_stays_ignored_during_a_run(tmp_path, monkeypatch):
    """A process started with SIGINT ignored (nohup, a background job) is not made interruptible by a
    run: the watch installs no handler and the run finishes."""
    import signal

    from toolbox.experiments import campaign

    def run(payload):
        os.kill(os.getpid(), signal.SIGINT)  # ignored
        return {"run": "r", "outcome": "recovered"}

    monkeypatch.setattr(campaign, "execute_run", run)
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert campaign.execute_run_recorded(_interrupting_payload(tmp_path))["outcome"] == "recovered"
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
