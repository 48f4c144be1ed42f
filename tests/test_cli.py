"""``toolbox plan``: JSON output for every mode and axis; one-line errors with a non-zero exit."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
import yaml

from toolbox.cli import main

from .conftest import CONTROLLER_YAML, ROBOT_YAML

STATE = {
    "b": {"x": [0.0, 0.0, 0.0], "y": [0.0, 0.0, 0.0]},
    "c": {"x": [0.0, 0.0, 0.0], "y": [0.0, 0.0, 0.0]},
    "psi": [0.05, 1.0, 0.0],
}
BASE = ["plan", "--robot", str(ROBOT_YAML), "--controller", str(CONTROLLER_YAML)]


def _plan(capsys, *extra, state=STATE):
    rc = main([*BASE, *extra, "--state", json.dumps(state), "--json"])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize(
    "mode,axis",
    [
        ("no_tilt", None),
        ("tilt", "front"),
        ("tilt", "left"),
        ("tilt", "right"),
        ("landing", "front"),
        ("landing", "left"),
        ("landing", "right"),
    ],
)
def test_plan_json_for_every_mode_and_axis(capsys, controller, mode, axis):
    extra = ["--mode", mode] + (["--axis", axis] if axis else [])
    rc, out, err = _plan(capsys, *extra)
    assert rc == 0, err
    d = json.loads(out)
    N = controller.horizon
    for key in ("status", "fallback", "solver", "solve_time_s", "jerk_b", "jerk_c"):
        assert key in d
    assert d["solver"] == "daqp" and d["solve_time_s"] > 0
    if mode == "tilt":
        assert len(d["psi"]) == N and len(d["psi_dot"]) == N and len(d["jerk_b"]) == N
        assert d["fallback"] == "none" and min(d["psi"]) >= -1e-9
        assert all(math.isfinite(v) for v in d["psi"])
    else:
        assert len(d["cop"]["x"]) == N and len(d["jerk_b"]["y"]) == N


@pytest.mark.parametrize(
    "extra,state,needle",
    [
        (["--mode", "tilt"], STATE, "--axis is required"),
        (["--mode", "no_tilt"], {"c": STATE["c"]}, "state key 'b' is missing"),
        (["--mode", "no_tilt"], {**STATE, "psi": [0.1, 0.2]}, "state key 'psi' must have shape (3,)"),
        (["--mode", "no_tilt"], {**STATE, "b": {"x": [0, 0, 0]}}, "keys 'x' and 'y'"),
        (["--mode", "no_tilt"], {**STATE, "velocity": 1}, "unknown state key"),
    ],
)
def test_bad_input_exits_non_zero_with_one_line(capsys, extra, state, needle):
    rc, out, err = _plan(capsys, *extra, state=state)
    assert rc == 2 and out == ""
    assert needle in err and err.count("\n") == 1


def test_sampling_period_near_critical_is_refused(capsys, tmp_path):
    ctrl = yaml.safe_load(CONTROLLER_YAML.read_text())
    ctrl["sampling_period"] = 0.64  # 32 control periods of 0.02 s
    path = tmp_path / "near_crit.yaml"
    path.write_text(yaml.safe_dump(ctrl))
    rc = main(
        [
            "plan",
            "--robot",
            str(ROBOT_YAML),
            "--controller",
            str(path),
            "--mode",
            "tilt",
            "--axis",
            "front",
            "--state",
            json.dumps(STATE),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "T_crit = 0.629" in err and err.count("\n") == 1


def test_unknown_mode_is_rejected_by_the_console_script():
    proc = subprocess.run(
        [sys.executable, "-m", "toolbox.cli", *BASE, "--mode", "hover", "--state", "{}"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert (
        proc.returncode == 2 and "invalid choice: 'hover'" in proc.stderr and "Traceback" not in proc.stderr
    )


def test_plan_follows_the_tilt_model_of_the_controller(capsys, robot):
    """With ``tilt.model: nonlinear`` the tilt plan is the nonlinear MPC's (same jerks as solving it
    directly), and it differs from the linear MPC's on a large tilt."""
    import numpy as np

    from toolbox.model.config import load_controller
    from toolbox.mpc.state import state_from_json
    from toolbox.mpc.tilt_nonlinear import NonlinearTiltMpc

    nonlinear_yaml = CONTROLLER_YAML.with_name("paper_nonlinear.yaml")
    state = {**STATE, "psi": [0.25, 0.8, 0.0]}
    rc = main(
        [
            "plan",
            "--robot",
            str(ROBOT_YAML),
            "--controller",
            str(nonlinear_yaml),
            "--mode",
            "tilt",
            "--axis",
            "front",
            "--state",
            json.dumps(state),
            "--json",
        ]
    )
    out, err = capsys.readouterr()
    assert rc == 0, err
    d = json.loads(out)
    assert d["solver"].startswith("sqp_")
    direct = NonlinearTiltMpc(robot, load_controller(nonlinear_yaml), "front").solve(
        state_from_json(state)[0]
    )
    assert np.allclose(d["jerk_b"], direct.trajectories["jerk_b"], rtol=0, atol=1e-9)
    rc, out, _ = _plan(capsys, "--mode", "tilt", "--axis", "front", state=state)
    linear = json.loads(out)
    assert linear["solver"] == "daqp"
    assert np.max(np.abs(np.array(linear["psi"]) - np.array(d["psi"]))) > 1e-3
