"""Bad input never crashes and never passes silently; campaigns never serve stale or colliding results.

* a table of bad inputs (YAML configs, scenarios, campaigns, ``--state`` JSON, command-line options):
  each exits with status 2 and one line naming the offending field or option;
* a campaign rerun after its controller config was edited redoes its runs (the outcome changes);
* grid values that differ only by sign get different run names; a collision is refused before any run;
* a campaign killed by SIGKILL while writing resumes: finished runs reused, no ``*.tmp`` left;
* an invalid ``summary.json`` (empty list, non-UTF-8 bytes) is redone, not a crash;
* output files follow the umask; stale temporaries and export staging folders are removed, live ones
  and foreign files are not.
"""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from toolbox import atomic
from toolbox.cli import main
from toolbox.exceptions import ConfigError

from .conftest import CONTROLLER_YAML, ROBOT_YAML, ROOT

NAN, INF = float("nan"), float("inf")
ROBOT = yaml.safe_load(ROBOT_YAML.read_text())
CONTROLLER = yaml.safe_load(CONTROLLER_YAML.read_text())
SCENARIO = {
    "name": "bad",
    "robot": str(ROBOT_YAML),
    "controller": str(CONTROLLER_YAML),
    "backend": "reduced",
    "duration": 0.3,
    "pushes": [{"force": [60.0, 0.0, 0.0], "height": 0.9, "start": 0.1, "duration": 0.1}],
}
STATE = {"b": {"x": [0, 0, 0], "y": [0, 0, 0]}, "c": {"x": [0, 0, 0], "y": [0, 0, 0]}}


def _with(base: dict, path: str, value) -> dict:
    """A copy of ``base`` with the dotted ``path`` (integer parts index lists) set to ``value``."""
    d = copy.deepcopy(base)
    node = d
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
    if isinstance(node, list):
        node[int(parts[-1])] = value
    else:
        node[parts[-1]] = value
    return d


def _shifted_robot(dx: float) -> dict:
    """The robot with its wheels moved by ``dx`` along x and each d recomputed from the new geometry,
    so that only the position of the CoM relative to the support triangle changes."""
    import math

    d = copy.deepcopy(ROBOT)
    pos = {k: [x + dx, y] for k, (x, y) in d["wheels"]["positions"].items()}
    d["wheels"]["positions"] = pos
    for axis in d["tilt_axes"].values():
        (x1, y1), (x2, y2) = (pos[w] for w in axis["wheels"])
        axis["d"] = abs(x1 * y2 - x2 * y1) / math.hypot(x2 - x1, y2 - y1)
    return d


# (case id, kind of file, its content or a raw byte string, the text the one-line message must contain)
YAML_CASES = [
    ("wheel-nan", "robot", _with(ROBOT, "wheels.positions.back", [NAN, 0.0]), "wheels.positions.back.0"),
    ("mass-inf", "robot", _with(ROBOT, "base.mass", INF), "'base.mass'"),
    ("gravity-bool", "robot", _with(ROBOT, "gravity", True), "'gravity'"),
    ("mass-string", "robot", _with(ROBOT, "base.mass", "12"), "'base.mass'"),
    ("reach-nan", "robot", _with(ROBOT, "limits.upper_body_reach", [0.1, NAN]), "limits.upper_body_reach.1"),
    ("jerk-bound-inf", "robot", _with(ROBOT, "limits.base_jerk", INF), "limits.base_jerk"),
    ("com-outside-support", "robot", _shifted_robot(0.2), "outside the support triangle"),
    (
        "soft-weight-inf",
        "controller",
        _with(CONTROLLER, "solver.soft_constraint_weight", INF),
        "solver.soft_constraint_weight",
    ),
    (
        "fallen-below-detection",
        "controller",
        _with(CONTROLLER, "supervisor.fallen_angle", 0.005),
        "fallen_angle",
    ),
    (
        "landed-above-detection",
        "controller",
        _with(CONTROLLER, "supervisor.landed_angle", 0.02),
        "landed_angle",
    ),
    (
        "fallen-beyond-horizontal",
        "controller",
        _with(CONTROLLER, "supervisor.fallen_angle", 2.0),
        "supervisor.fallen_angle",
    ),
    ("horizon-float", "controller", _with(CONTROLLER, "horizon", 16.5), "'horizon'"),
    ("horizon-bool", "controller", _with(CONTROLLER, "horizon", True), "'horizon'"),
    ("period-nan", "controller", _with(CONTROLLER, "sampling_period", NAN), "'sampling_period'"),
    ("weight-minus-inf", "controller", _with(CONTROLLER, "tilt.weights.jerk", -INF), "tilt.weights.jerk"),
    ("enabled-int", "controller", _with(CONTROLLER, "supervisor.enabled", 1), "supervisor.enabled"),
    (
        "cond-inf",
        "controller",
        _with(CONTROLLER, "solver.max_condition_number", INF),
        "solver.max_condition_number",
    ),
    ("force-nan", "scenario", _with(SCENARIO, "pushes.0.force", [NAN, 0, 0]), "pushes.0.force.0"),
    ("force-inf", "scenario", _with(SCENARIO, "pushes.0.force", [0, INF, 0]), "pushes.0.force.1"),
    ("force-huge", "scenario", _with(SCENARIO, "pushes.0.force", [1e9, 0, 0]), "pushes.0.force.0"),
    (
        "reference-nan",
        "scenario",
        _with(SCENARIO, "reference.base_velocity", [NAN, 0]),
        "reference.base_velocity.0",
    ),
    (
        "initial-velocity-nan",
        "scenario",
        _with(SCENARIO, "initial.base_velocity", [0, NAN]),
        "initial.base_velocity.1",
    ),
    ("yaw-inf", "scenario", _with(SCENARIO, "initial.yaw", INF), "initial.yaw"),
    ("duration-bool", "scenario", _with(SCENARIO, "duration", True), "'duration'"),
    ("start-nan", "scenario", _with(SCENARIO, "pushes.0.start", NAN), "pushes.0.start"),
    ("override-nan", "scenario", _with(SCENARIO, "controller_overrides", {"horizon": NAN}), "'horizon'"),
    (
        "override-bool",
        "scenario",
        _with(SCENARIO, "controller_overrides", {"supervisor": {"psi_dot_direct": True}}),
        "supervisor.psi_dot_direct",
    ),
    (
        "grid-nan",
        "scenario",
        _with(SCENARIO, "campaign", {"grid": {"pushes.0.force": [[NAN, 0, 0]]}}),
        "campaign run 'grid_forcenan-0-0'",
    ),
    (
        "campaign-workers",
        "scenario",
        _with(SCENARIO, "campaign", {"grid": {"duration": [0.2]}, "workers": -3}),
        "campaign.workers",
    ),
    (
        "run-override-inf",
        "scenario",
        _with(SCENARIO, "campaign", {"runs": [{"name": "a", "overrides": {"duration": INF}}]}),
        "campaign run 'a'",
    ),
    (
        "calibrate-nan",
        "scenario",
        _with(SCENARIO, "campaign", {"runs": [{"name": "a", "calibrate": {"target": NAN}}]}),
        "campaign.runs.0.calibrate.target",
    ),
    (
        "names-collide",
        "scenario",
        _with(SCENARIO, "campaign", {"runs": [{"name": "grid_duration0.2"}], "grid": {"duration": [0.2]}}),
        "both named 'grid_duration0.2'",
    ),
    (
        "duplicate-key",
        "controller",
        CONTROLLER_YAML.read_bytes() + b"horizon: 20\n",
        "duplicate key 'horizon'",
    ),
    ("not-utf8", "scenario", b"name: caf\xe9\nduration: 1\n", "not UTF-8"),
    ("deep-nesting", "scenario", b"name: x\nd: " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested deeper"),
    ("recursive-alias", "scenario", b"name: x\nduration: 1\nd: &a [*a]\n", "contains itself"),
    (
        "alias-bomb",
        "scenario",
        b"a: &a [1,1,1,1,1,1,1,1,1,1]\n"
        + b"".join(
            f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 10)}]\n".encode()
            for i in range(6)
        ),
        "through YAML aliases",
    ),
    (
        "variant-separator",
        "scenario",
        _with(SCENARIO, "campaign", {"grid": {"duration": [0.2]}, "variants": {"a__b": {}}}),
        "no '__'",
    ),
    ("empty-file", "scenario", b"", "top level must be a mapping"),
    (
        "resolve-not-dividing",
        "controller",
        _with(CONTROLLER, "resolve_period", 0.03),
        "resolve_period = 0.03 s must divide sampling_period",
    ),
    (
        "override-resolve-not-dividing",
        "scenario",
        _with(SCENARIO, "controller_overrides", {"resolve_period": 0.015}),
        "must divide sampling_period",
    ),
    (
        "upper-body-below-base",
        "robot",
        _with(ROBOT, "upper_body.com_height", 0.1),
        "upper_body.com_height = 0.1 m must be > base.com_height",
    ),
    ("wheels-overlap", "robot", _with(ROBOT, "wheels.radius", 0.2), "wheels.radius = 0.2 m must be <"),
    (
        "reach-beyond-body",
        "robot",
        _with(ROBOT, "limits.upper_body_reach", [1e300, 0.06]),
        "limits.upper_body_reach.0 = 1e+300 m must be <",
    ),
    ("height-negative", "robot", _with(ROBOT, "base.com_height", -0.1), "base.com_height"),
    ("mass-zero", "robot", _with(ROBOT, "upper_body.mass", 0.0), "upper_body.mass"),
    (
        "duration-below-period",
        "scenario",
        {**SCENARIO, "pushes": [], "duration": 0.001},
        "field 'duration': 0.001 s is shorter than one control period",
    ),
    (
        "grid-duration-below-period",
        "scenario",
        _with({**SCENARIO, "pushes": []}, "campaign", {"grid": {"duration": [0.2, 0.001]}}),
        "campaign run 'grid_duration0.001'",
    ),
    (
        "calibrate-missing-push",
        "scenario",
        _with(SCENARIO, "campaign", {"runs": [{"name": "a", "calibrate": {"target": 0.3, "push": 3}}]}),
        "campaign run 'a': calibrate.push = 3: the scenario has 1 push(es)",
    ),
    (
        "calibrate-zero-force",
        "scenario",
        _with(
            _with(SCENARIO, "pushes.0.force", [0.0, 0.0, 0.0]),
            "campaign",
            {"runs": [{"name": "a", "calibrate": {"target": 0.3}}]},
        ),
        "calibrate.push = 0: the push force must give a direction",
    ),
    (
        "region-file-missing",
        "scenario",
        _with(
            SCENARIO,
            "controller_overrides",
            {"supervisor": {"fallen_criterion": "region", "fallen_region": {"front": "/nonexistent/f.json"}}},
        ),
        "supervisor.fallen_region.front: /nonexistent/f.json: region file not found",
    ),
    (
        "period-near-critical",
        "scenario",
        _with(SCENARIO, "controller_overrides", {"sampling_period": 0.64}),
        "T_crit",
    ),
    (
        "tilt-ill-conditioned",
        "scenario",
        _with(SCENARIO, "controller_overrides", {"horizon": 40}),
        "horizon = 40, sampling_period = 0.1 s make the tilt matrix of (16) ill-conditioned",
    ),
]


def write_case_file(folder: Path, case: str, content: dict | bytes) -> Path:
    """The file of a :data:`YAML_CASES` row in ``folder`` (YAML of the dict, or the raw bytes)."""
    path = folder / f"{case}.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(yaml.safe_dump(content))
    return path


@pytest.mark.parametrize("case,kind,content,needle", YAML_CASES, ids=[c[0] for c in YAML_CASES])
def test_bad_file_is_exit_2_and_one_line_naming_the_field(tmp_path, capsys, case, kind, content, needle):
    path = write_case_file(tmp_path, case, content)
    rc = main(["validate", str(path)])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "", (out, err)
    assert err.startswith("toolbox: error: ") and err.count("\n") == 1, err
    assert needle in err, err
    if kind == "scenario" and not isinstance(content, bytes):  # `run` refuses it too, before running
        rc = main(["run", str(path), "--no-progress", "--out", str(tmp_path / "out")])
        assert rc == 2 and needle in capsys.readouterr().err
        assert not (tmp_path / "out").exists()


def _state(**changes) -> str:
    return json.dumps({**STATE, **changes})


PLAN = ["plan", "--robot", str(ROBOT_YAML), "--controller", str(CONTROLLER_YAML), "--mode", "no_tilt"]
CLI_CASES = [
    (
        "state-nan",
        [
            *PLAN,
            "--state",
            '{"b": {"x": [NaN, 0, 0], "y": [0, 0, 0]}, "c": {"x": [0, 0, 0], "y": [0, 0, 0]}}',
        ],
        "NaN is not a number",
    ),
    ("state-yaw-infinity", [*PLAN, "--state", _state()[:-1] + ', "yaw": Infinity}'], "Infinity"),
    ("state-psi-negative", [*PLAN, "--state", _state(psi=[-0.1, 0, 0])], "'psi[0]'"),
    ("state-psi-bool", [*PLAN, "--state", _state(psi=[True, 0, 0])], "'psi[0]' must be a number"),
    ("state-string", [*PLAN, "--state", _state(b={"x": ["1", 0, 0], "y": [0, 0, 0]})], "'b.x[0]'"),
    ("state-huge-position", [*PLAN, "--state", _state(b={"x": [1e200, 0, 0], "y": [0, 0, 0]})], "'b.x[0]'"),
    ("state-yaw-huge", [*PLAN, "--state", _state(yaw=1e308)], "'yaw'"),
    (
        "state-reference-huge",
        [*PLAN, "--state", _state(references={"base_velocity": [1e300, 0]})],
        "references.base_velocity[0]",
    ),
    ("state-repeated-key", [*PLAN, "--state", '{"b": 1, ' + _state()[1:]], "key 'b' is repeated"),
    ("state-deep-nesting", [*PLAN, "--state", "[" * 5000 + "]" * 5000], "nested too deeply"),
    ("workers-negative", ["run", "$SCENARIO", "--workers", "-3"], "--workers"),
    ("video-suffix", ["run", "$SCENARIO", "--video", "$TMP/v.avi"], "--video"),
    ("video-under-a-file", ["run", "$SCENARIO", "--video", "$SCENARIO/v.gif"], "--video"),
    (
        "tolerance-negative",
        [
            "export",
            "--robot",
            str(ROBOT_YAML),
            "--controller",
            str(CONTROLLER_YAML),
            "--out",
            "$TMP/export",
            "--verify",
            "--tolerance",
            "-1",
        ],
        "--tolerance",
    ),
    (
        "tolerance-nan",
        [
            "export",
            "--robot",
            str(ROBOT_YAML),
            "--controller",
            str(CONTROLLER_YAML),
            "--out",
            "$TMP/export",
            "--verify",
            "--tolerance",
            "nan",
        ],
        "--tolerance",
    ),
    (
        "jobs-zero",
        [
            "export",
            "--robot",
            str(ROBOT_YAML),
            "--controller",
            str(CONTROLLER_YAML),
            "--out",
            "$TMP/export",
            "--verify",
            "--jobs",
            "0",
        ],
        "--jobs",
    ),
    ("compare-horizon-nan", ["compare", "$SCENARIO", "--horizon", "nan"], "--horizon"),
    ("workers-not-int", ["run", "$SCENARIO", "--workers", "abc"], "argument --workers: invalid int value"),
    ("backend-choice", ["run", "$SCENARIO", "--backend", "gazebo"], "argument --backend: invalid choice"),
    ("missing-argument", ["compare"], "compare: the following arguments are required: scenario"),
    ("workers-single-run", ["run", "$SCENARIO", "--workers", "2"], "--workers applies to a campaign"),
    ("dask-single-run", ["run", "$SCENARIO", "--dask", "tcp://127.0.0.1:1"], "--dask applies to a campaign"),
    ("scenario-a-folder", ["run", "$TMP"], "is a folder, not a config file"),
    ("state-file-a-folder", [*PLAN, "--state", "@$TMP"], "is a folder, not a JSON file"),
    (
        "viability-out-a-file",
        [
            "viability",
            "--robot",
            str(ROBOT_YAML),
            "--controller",
            str(CONTROLLER_YAML),
            "--psi-grid",
            "0:0.1:3",
            "--out",
            "$SCENARIO",
        ],
        "--out",
    ),
]


def cli_argv(folder: Path, argv: list[str]) -> list[str]:
    """The command line of a :data:`CLI_CASES` row: ``$SCENARIO`` is a valid scenario written in
    ``folder``, ``$TMP`` the folder itself."""
    scenario = folder / "s.yaml"
    scenario.write_text(yaml.safe_dump(SCENARIO))
    return [a.replace("$SCENARIO", str(scenario)).replace("$TMP", str(folder)) for a in argv]


@pytest.mark.parametrize("case,argv,needle", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_bad_option_is_exit_2_and_one_line_naming_it(tmp_path, capsys, monkeypatch, case, argv, needle):
    import toolbox.experiments.runner as runner

    def never(*args, **kwargs):
        raise AssertionError("simulated although the input is invalid")

    monkeypatch.setattr(runner, "run_scenario", never)
    rc = main(cli_argv(tmp_path, argv))
    out, err = capsys.readouterr()
    assert rc == 2 and err.startswith("toolbox: error: ") and err.count("\n") == 1, (out, err)
    assert needle in err, err
    assert not (tmp_path / "export").exists()


def test_missing_ffmpeg_and_read_only_folder_are_refused_before_simulating(tmp_path, capsys, monkeypatch):
    import shutil

    import toolbox.experiments.runner as runner

    monkeypatch.setattr(runner, "run_scenario", lambda *a, **k: pytest.fail("simulated first"))
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(SCENARIO))
    real_which = shutil.which
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None if name == "ffmpeg" else real_which(name))
    rc = main(["run", str(scenario), "--no-progress", "--out", str(tmp_path / "o"), "--video", "v.mp4"])
    assert rc == 2 and "needs ffmpeg" in capsys.readouterr().err
    monkeypatch.undo()
    monkeypatch.setattr(runner, "run_scenario", lambda *a, **k: pytest.fail("simulated first"))
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with open(ro / "probe", "w"):
            writable = True  # root ignores the permissions: nothing to refuse then
    except OSError:
        writable = False
    if not writable:
        rc = main(
            [
                "run",
                str(scenario),
                "--no-progress",
                "--out",
                str(tmp_path / "o"),
                "--video",
                str(ro / "v.gif"),
            ]
        )
        assert rc == 2 and "--video" in capsys.readouterr().err
    ro.chmod(0o755)


def test_compare_without_a_tilt_says_so_and_leaves_no_folder(tmp_path, capsys):
    path = tmp_path / "still.yaml"
    path.write_text(yaml.safe_dump({**SCENARIO, "pushes": [], "duration": 0.2}))
    out = tmp_path / "cmp"
    rc = main(["compare", str(path), "--backend", "reduced", "--no-progress", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "nothing to compare" in err and err.count("\n") == 1
    assert not out.exists()


# --------------------------------------------------------------------------------------------------
# Campaigns
# --------------------------------------------------------------------------------------------------


def _campaign(tmp_path: Path, controller: Path, campaign: dict, **changes) -> Path:
    path = tmp_path / "camp.yaml"
    data = {**SCENARIO, "name": "camp", "controller": str(controller), **changes, "campaign": campaign}
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture
def no_plots(monkeypatch):
    """Runs write a placeholder instead of their plots (the plots are not what these tests check and
    take most of a short run's time)."""
    import toolbox.reports.plots as plots

    monkeypatch.setattr(plots, "plot_run", lambda *args, **kwargs: b"placeholder")


def _run(path: Path, out: Path) -> list[dict]:
    from toolbox.experiments.campaign import run_campaign
    from toolbox.experiments.scenario import load_scenario

    sc = load_scenario(path)
    return run_campaign(sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=1)


def test_editing_the_controller_config_redoes_the_runs(tmp_path, no_plots):
    """The paper controller survives a 120 N push for 0.6 s; without the supervisor (the baseline) the
    robot falls. Editing the config file the campaign names must redo both runs, not serve the old ones."""
    ctrl = tmp_path / "ctrl.yaml"
    ctrl.write_text(CONTROLLER_YAML.read_text())
    grid = {"grid": {"pushes.0.start": [0.1, 0.12]}}
    pushes = [{"force": [120.0, 0, 0], "height": 0.9, "start": 0.1, "duration": 0.2, "profile": "half_sine"}]
    path = _campaign(tmp_path, ctrl, grid, duration=0.6, pushes=pushes)
    out = tmp_path / "out"
    first = _run(path, out)
    assert [s["fell"] for s in first] == [False, False] and not any(s["reused"] for s in first)
    again = _run(path, out)  # nothing changed: both reused
    assert all(s["reused"] for s in again) and "2 of 2 runs reused" in (out / "report.md").read_text()
    ctrl.write_text(yaml.safe_dump(_with(CONTROLLER, "supervisor.enabled", False)))
    edited = _run(path, out)
    assert not any(s["reused"] for s in edited)
    assert [s["fell"] for s in edited] == [True, True]
    assert json.loads((out / "results.json").read_text())[0]["fell"] is True
    assert "All 2 runs were run by this invocation" in (out / "report.md").read_text()


def test_grid_values_of_opposite_sign_get_distinct_readable_names(tmp_path):
    from toolbox.experiments.campaign import CampaignSpec, expand_runs, value_label

    spec = CampaignSpec(grid={"pushes.0.force": [[90, 0, 0], [-90, 0, 0]], "pushes.0.start": [1e-5, 0.1]})
    names = [r.name for r, _ in expand_runs(SCENARIO, spec)]
    assert names == [
        "grid_force90-0-0_start1em05",
        "grid_force90-0-0_start0.1",
        "grid_forcem90-0-0_start1em05",
        "grid_forcem90-0-0_start0.1",
    ]
    assert (
        value_label(-0.5) == "m0.5" and value_label(True) == "true" and value_label([1, [-2, 3]]) == "1-m2-3"
    )
    # a collision that no naming avoids (an explicit run named like a grid run): refused before running
    path = _campaign(
        tmp_path, CONTROLLER_YAML, {"runs": [{"name": "grid_duration0.2"}], "grid": {"duration": [0.2]}}
    )
    with pytest.raises(ConfigError, match="both named 'grid_duration0.2'"):
        _run(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


_KILLED_CAMPAIGN = textwrap.dedent(
    """
    import os, sys, time
    calls = [0]
    real_fsync = os.fsync

    def fsync(fd):
        calls[0] += 1
        if calls[0] == 5:  # the second file of the second run: hang until killed, its .tmp written
            print("hanging", flush=True)
            time.sleep(600)
        real_fsync(fd)

    os.fsync = fsync
    from toolbox.cli import main
    sys.exit(main(sys.argv[1:]))
    """
)


def test_campaign_killed_while_writing_resumes_without_redoing_or_leftovers(tmp_path):
    path = _campaign(
        tmp_path,
        CONTROLLER_YAML,
        {"grid": {"initial.base_velocity": [[0, 0], [0.1, 0]]}},
        pushes=[],
        duration=0.2,
    )
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            _KILLED_CAMPAIGN,
            "run",
            str(path),
            "--out",
            str(out),
            "--no-progress",
            "--workers",
            "1",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = proc.stdout.readline()  # blocks until the hang (or the end of the process)
        assert line.strip() == "hanging", proc.stderr.read()
        assert list(out.rglob(".*.tmp")), "the killed write should have left its temporary file"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    first, second = "grid_base_velocity0-0", "grid_base_velocity0.1-0"
    assert (out / "runs" / first / "summary.json").is_file()
    assert not (out / "runs" / second / "summary.json").exists()
    stamp = (out / "runs" / first / "summary.json").stat().st_mtime_ns
    summaries = _run(path, out)
    assert [s["run"] for s in summaries] == [first, second]
    assert [s["reused"] for s in summaries] == [True, False]
    assert (out / "runs" / first / "summary.json").stat().st_mtime_ns == stamp
    assert not list(out.rglob("*.tmp"))
    for name in (first, second):
        assert {p.name for p in (out / "runs" / name).iterdir()} == {"log.npz", "plots.png", "summary.json"}
    # the second run really started at 0.1 m/s: its own log says so (not a copy of the first)
    import numpy as np

    log = np.load(out / "runs" / second / "log.npz")
    assert log["b"][0, 0, 1] == pytest.approx(0.1)


def test_invalid_summary_files_are_redone(tmp_path, no_plots):
    path = _campaign(
        tmp_path,
        CONTROLLER_YAML,
        {"grid": {"initial.base_velocity": [[0, 0], [0.1, 0], [0.2, 0]]}},
        pushes=[],
        duration=0.1,
    )
    out = tmp_path / "out"
    names = [s["run"] for s in _run(path, out)]
    (out / "runs" / names[0] / "summary.json").write_text("[]")
    (out / "runs" / names[1] / "summary.json").write_bytes(b'\xff\xfe{"run": 1}')
    summaries = _run(path, out)
    assert [s["reused"] for s in summaries] == [False, False, True]
    for name in names[:2]:
        assert json.loads((out / "runs" / name / "summary.json").read_text())["run"] == name


# --------------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_output_files_follow_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        atomic.write_json(tmp_path / "a.json", {"x": 1})
        # the mode a plain open() gives under the same umask (the independent reference)
        with open(tmp_path / "plain", "w"):
            pass
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == mode
    assert (tmp_path / "plain").stat().st_mode & 0o777 == mode


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_only_stale_temporaries_of_this_toolbox_are_removed(tmp_path):
    host = atomic.host_tag()
    dead, alive = _dead_pid(), os.getpid()
    (tmp_path / "sub").mkdir()
    stale = tmp_path / "sub" / f".summary.json.{host}-{dead}.abc_1234.tmp"
    live = tmp_path / f".log.npz.{host}-{alive}.abc_1234.tmp"
    other_host = tmp_path / f".log.npz.elsewhere-{dead}.abc_1234.tmp"
    foreign = tmp_path / ".notes.tmp"
    old = tmp_path / f".plots.png.elsewhere-{dead}.abc_1234.tmp"
    for p in (stale, live, other_host, foreign, old):
        p.write_text("x")
    day_ago = time.time() - atomic.STALE_AFTER_S - 60
    os.utime(old, (day_ago, day_ago))
    removed = atomic.remove_stale_temporaries(tmp_path)
    assert sorted(removed) == sorted([stale, old])
    assert live.exists() and other_host.exists() and foreign.exists()


def test_stale_export_staging_folders_are_removed(tmp_path):
    from toolbox.export.staging import MARKER, make_staging, remove_stale_staging

    script = f"from toolbox.export.staging import make_staging; print(make_staging({str(tmp_path)!r}))"
    killed = subprocess.run(
        [sys.executable, "-c", script],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        check=True,
    )
    left = Path(killed.stdout.strip())
    assert (left / MARKER).is_file()
    mine = make_staging(tmp_path)  # this process is alive: not stale
    unmarked = tmp_path / f"toolbox_export_{atomic.host_tag()}-{_dead_pid()}_zz"
    unmarked.mkdir()  # no marker: not provably ours
    assert remove_stale_staging(tmp_path) == [left]
    assert not left.exists() and mine.exists() and unmarked.exists()


def test_a_run_without_finite_values_or_successful_solves_is_invalid():
    import numpy as np

    from toolbox.experiments.runner import FALLBACK_CODE, run_invalid_reason

    n = 5
    log = {
        "b": np.zeros((n, 2, 3)),
        "command_base_velocity": np.zeros((n, 2)),
        "fallback": np.full(n, FALLBACK_CODE["none"]),
    }
    assert run_invalid_reason(log) is None
    log["fallback"][:] = [
        FALLBACK_CODE[f] for f in ("previous_plan", "zero_jerk", "zero_jerk", "previous_plan", "zero_jerk")
    ]
    assert "every one of the 5 MPC solves failed" in run_invalid_reason(log)
    log["fallback"][2] = FALLBACK_CODE["soft"]  # one solve succeeded (the relaxed QP)
    assert run_invalid_reason(log) is None
    log["command_base_velocity"][3, 1] = np.nan
    assert "command_base_velocity" in run_invalid_reason(log)


def test_non_finite_commands_are_counted_per_control_step():
    import numpy as np

    from toolbox.experiments.runner import non_finite_command_steps

    log = {"command_base_velocity": np.zeros((6, 2)), "command_upper_body_velocity": np.zeros((6, 2))}
    assert non_finite_command_steps(log) == 0
    log["command_base_velocity"][1] = [np.nan, np.inf]  # one step, two components
    log["command_upper_body_velocity"][4, 0] = -np.inf
    log["command_upper_body_velocity"][1, 1] = np.nan  # the same step as above
    assert non_finite_command_steps(log) == 2


def test_rewriting_a_file_removes_the_temporary_of_its_killed_write(tmp_path):
    host, dead = atomic.host_tag(), _dead_pid()
    mine = tmp_path / f".summary.json.{host}-{dead}.abc_1234.tmp"
    other = tmp_path / f".log.npz.{host}-{dead}.abc_1234.tmp"
    mine.write_text("half")
    other.write_text("half")
    atomic.write_json(tmp_path / "summary.json", {"ok": True})
    assert not mine.exists() and other.exists()  # only the rewritten file's leftovers
    assert json.loads((tmp_path / "summary.json").read_text()) == {"ok": True}


def test_a_summary_with_non_finite_numbers_is_written_as_json_nulls():
    from toolbox.experiments.runner import _nonfinite_to_null

    summary = {"psi_max": NAN, "solve_time_s": {"max": INF, "median": 1e-3}, "states": [{"t": -INF}], "ok": 1}
    out = _nonfinite_to_null(summary)
    assert json.loads(json.dumps(out, allow_nan=False)) == {
        "psi_max": None,
        "solve_time_s": {"max": None, "median": 1e-3},
        "states": [{"t": None}],
        "ok": 1,
    }


def test_a_control_period_that_is_not_whole_physics_steps_is_refused_before_simulating():
    """PyBullet rounds each control period to whole physics steps (timestep): 0.0125 s at 1 ms would
    simulate 12 ms per period. A plant without a fixed step (the reduced one) takes any period."""
    from toolbox.experiments.runner import _check_physics_step

    fixed = SimpleNamespace(config=SimpleNamespace(timestep=0.001))
    with pytest.raises(ConfigError, match=r"resolve_period = 0.0125 s must be a whole number.*12.5 steps"):
        _check_physics_step(fixed, 0.0125)
    _check_physics_step(fixed, 0.02)  # 20 steps (0.02 / 0.001 = 20.000000000000004)
    _check_physics_step(SimpleNamespace(config=SimpleNamespace(internal_step=0.001)), 0.0125)


def test_the_resume_key_covers_the_code_and_the_region_files(tmp_path, monkeypatch):
    """The key changes when any file of the package changes (not only the version string) and when a
    region file the controller names is regenerated; it stays the same otherwise."""
    from toolbox.experiments import provenance
    from toolbox.experiments.campaign import RunSpec, resume_key
    from toolbox.experiments.scenario import parse_scenario

    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "a.py").write_text("x = 1\n")
    (package / "sub" / "b.c.in").write_text("int f(void);\n")
    monkeypatch.setattr(provenance, "PACKAGE", package)
    provenance.code_fingerprint.cache_clear()
    run = RunSpec(name="r")
    scenario_path = tmp_path / "s.yaml"
    scenario_path.write_text(yaml.safe_dump(SCENARIO))
    sc = parse_scenario(SCENARIO, scenario_path)
    keys = [resume_key(run, SCENARIO, "reduced", sc)]
    provenance.code_fingerprint.cache_clear()
    keys.append(resume_key(run, SCENARIO, "reduced", sc))  # nothing changed
    (package / "sub" / "b.c.in").write_text("int f(void); /* edited */\n")  # a template, not a .py
    provenance.code_fingerprint.cache_clear()
    keys.append(resume_key(run, SCENARIO, "reduced", sc))
    assert keys[0] == keys[1] != keys[2]
    # a region file named by the controller: its content is in the key
    region = tmp_path / "front.json"
    region.write_text('{"v": 1}')
    fake = SimpleNamespace(
        robot_config=sc.robot_config,
        controller_config=SimpleNamespace(
            supervisor=SimpleNamespace(fallen_region={"front": str(region)}), model_dump=lambda **k: {}
        ),
    )
    before = resume_key(run, SCENARIO, "reduced", fake)
    region.write_text('{"v": 2}')
    assert resume_key(run, SCENARIO, "reduced", fake) != before
    provenance.code_fingerprint.cache_clear()


@pytest.mark.parametrize("T,t", [(0.3, 0.02), (0.1, 0.0125), (0.05, 0.05 / 3), (0.2, 0.02), (0.08, 0.02)])
def test_periods_that_divide_in_decimal_are_accepted_despite_binary_rounding(T, t):
    """0.3 / 0.02 is 14.999999999999998 in double precision: still a whole number of control periods."""
    from toolbox.model.config import parse_controller

    cfg = parse_controller({**CONTROLLER, "sampling_period": T, "resolve_period": t})
    assert cfg.sampling_period / cfg.resolve_period == pytest.approx(round(T / t), rel=1e-12)
    with pytest.raises(ConfigError, match=r"must divide sampling_period.*e\.g\. resolve_period = ") as err:
        parse_controller({**CONTROLLER, "sampling_period": T, "resolve_period": t * 1.01})
    import re

    suggested = float(re.search(r"e\.g\. resolve_period = ([0-9.e-]+) s", str(err.value)).group(1))
    assert suggested <= t * 1.01  # the largest dividing period not above the one given: accepted
    parse_controller({**CONTROLLER, "sampling_period": T, "resolve_period": T / round(T / suggested)})
