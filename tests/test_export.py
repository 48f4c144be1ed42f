"""``toolbox export``: the C library of a configuration, verified against the Python controller.

Default run: the bad requests (nothing is written), and a full export of the paper controller with a
short horizon (N = 6, so that it compiles in seconds: the CasADi-generated files grow as N²) built with
the hand-written templates at -O2 -Werror and the generated code at -O0 (IEEE arithmetic is the same),
compared step by step with the Python controller through ctypes.

Slow (``-m slow``): the paper configuration itself (N = 16) built at -O2 by its Makefile and by CMake
with no warning, its example, the ≥ 1000-state comparison of ``--verify``, and valgrind memcheck.
"""

from __future__ import annotations

import ctypes
import json
import math
import shutil
import subprocess

import numpy as np
import pytest
import yaml

from toolbox.cli import main
from toolbox.control.controller import build_mpcs
from toolbox.control.impact import IMPACT_ESTIMATOR_KINDS
from toolbox.experiments.scenario import Scenario, load_scenario
from toolbox.export import export_controller
from toolbox.export.cabi import AXIS_CODES, ExportedLibrary, fill_input
from toolbox.export.codegen import MANIFEST
from toolbox.export.verify import (
    compare,
    example_scenario,
    record_scenarios,
    run_make,
    stress_recording,
    turning_scenario,
    verify_export,
    write_output_csv,
    write_state_csv,
)

from .conftest import CONTROLLER_YAML, ROBOT_YAML, SCENARIOS

TOLERANCE = 1e-8
needs_cc = pytest.mark.skipif(
    shutil.which("cc") is None or shutil.which("make") is None, reason="no C toolchain"
)


def _controller_yaml(tmp_path, name: str = "ctrl.yaml", **changes) -> str:
    data = yaml.safe_load(CONTROLLER_YAML.read_text())
    for key, value in changes.items():
        section, _, leaf = key.partition("__")
        if leaf:
            data[section][leaf] = value
        else:
            data[section] = value
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _export_cli(out, controller=str(CONTROLLER_YAML), *extra):
    return main(["export", "--robot", str(ROBOT_YAML), "--controller", controller, "--out", str(out), *extra])


# --------------------------------------------------------------------------------------------------
# Bad requests: one line on stderr, exit status 2, nothing written
# --------------------------------------------------------------------------------------------------


def _assert_one_line_error(capsys, rc, needle):
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_unknown_controller_key_is_refused_before_writing(capsys, tmp_path):
    ctrl = tmp_path / "bad.yaml"
    ctrl.write_text(CONTROLLER_YAML.read_text() + "\nturbo: true\n")
    out = tmp_path / "out"
    _assert_one_line_error(capsys, _export_cli(out, str(ctrl)), "field 'turbo': unknown key")
    assert not out.exists()


def test_unwritable_folder_is_refused(capsys, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    _assert_one_line_error(capsys, _export_cli(blocker / "out"), "not a writable folder")
    _assert_one_line_error(capsys, _export_cli(blocker), "exists and is not a folder")
    assert blocker.read_text() == "not a folder"


def test_sampling_period_near_critical_is_refused(capsys, tmp_path):
    out = tmp_path / "out"
    _assert_one_line_error(
        capsys, _export_cli(out, _controller_yaml(tmp_path, sampling_period=0.64)), "T_crit"
    )
    assert not out.exists()


def test_non_empty_folder_needs_force_and_force_needs_an_export(capsys, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    _assert_one_line_error(capsys, _export_cli(out), "not empty (use --force")
    _assert_one_line_error(capsys, _export_cli(out, str(CONTROLLER_YAML), "--force"), "not a previous export")
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]


def test_other_backends_models_and_bad_prefixes_are_refused(capsys, tmp_path):
    out = tmp_path / "out"
    _assert_one_line_error(
        capsys, _export_cli(out, _controller_yaml(tmp_path, solver__backend="clarabel")), "'solver.backend'"
    )
    _assert_one_line_error(capsys, _export_cli(out, str(CONTROLLER_YAML), "--prefix", "9lives"), "--prefix")
    tilt = {
        **yaml.safe_load(CONTROLLER_YAML.read_text())["tilt"],
        "model": "nonlinear",
        "nonlinear": {"hessian": "exact"},
    }
    _assert_one_line_error(
        capsys, _export_cli(out, _controller_yaml(tmp_path, tilt=tilt)), "'tilt.nonlinear.hessian'"
    )
    assert not out.exists()


# --------------------------------------------------------------------------------------------------
# A short-horizon export, built fast, against the Python controller
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_export(tmp_path_factory):
    """The paper controller with N = 6, exported and built (templates -O2 -Werror, generated -O0)."""
    if shutil.which("cc") is None or shutil.which("make") is None:
        pytest.skip("no C toolchain")
    tmp = tmp_path_factory.mktemp("short_export")
    ctrl_yaml = _controller_yaml(tmp, "short.yaml", horizon=6)
    out = tmp / "export"
    result, prep = export_controller(ROBOT_YAML, ctrl_yaml, out, prefix="tbx")
    proc = run_make(out, "lib", "build/example", variables={"CASADI_OPT": "-O0"})
    assert "warning" not in (proc.stdout + proc.stderr).lower()
    lib = ExportedLibrary(out / "build" / "libtbx.so", "tbx")
    return out, prep, lib, result


def test_export_layout_and_manifest(short_export):
    out, prep, _, result = short_export
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["prefix"] == "tbx" and len(manifest["mpcs"]) == 7
    assert {m["tag"] for m in manifest["mpcs"]} == {
        "no_tilt",
        *(f"{mode}_{a}" for mode in ("tilt", "landing") for a in ("front", "left", "right")),
    }
    for rel in (
        "include/tbx.h",
        "Makefile",
        "CMakeLists.txt",
        "example/main.c",
        "example/states.csv",
        "bench/bench.c",
        "third_party/daqp/lib/libdaqpstat.a",
        "third_party/daqp/include/daqp/api.h",
        "gen/tbx_qp_tilt_front_hard.c",
        "gen/tbx_impact_gen.c",
        "README.md",
    ):
        assert (out / rel).is_file(), rel
    header = (out / "include" / "tbx.h").read_text()
    for needle in (
        "int tbx_step(const tbx_input* in, tbx_output* out, tbx_workspace* ws);",
        "#define TBX_HORIZON 6",
        "double base_velocity[2];",
        "m/s",
    ):
        assert needle in header
    # the generated QP code is CasADi's, for the Python backends' very Functions (QP data as its A and
    # the rest, after the solve); DAQP is called directly between them, without CasADi's interface
    gen = (out / "gen" / "tbx_qp_tilt_front_hard.c").read_text()
    assert "automatically generated by CasADi" in gen
    assert "tilt_front_pre_qp_a" in gen and "tilt_front_pre_qp_rest" in gen
    assert "tilt_front_pre_post_daqp" in gen and "setup_daqp" not in gen
    readme = (out / "README.md").read_text()
    assert "src/api.c src/auxiliary.c src/bnb.c src/daqp.c" in readme


def test_short_export_matches_python_step_by_step(short_export):
    out, prep, lib, _ = short_export
    rc, cc = prep.robot_config, prep.controller_config
    shipped = [load_scenario(SCENARIOS / f"{name}.yaml") for name in ("strong_push", "side_push")]
    scenarios = [
        example_scenario(rc, cc),
        *(Scenario(s.spec, s.path, rc, cc) for s in shipped),
        turning_scenario(rc, cc),
    ]
    recs = record_scenarios(scenarios, rc, cc, prep.mpcs)
    recs.append(stress_recording(recs[0], prep.robot))
    cmp = compare(lib, prep.robot, cc, prep.mpcs, recs)
    assert cmp.decisions_identical, cmp.first_mismatches
    assert cmp.max_number_difference == 0.0  # DAQP called directly: the same bits as CasADi's interface
    assert set(cmp.states_visited) == {"no_tilt", "tilt", "landing", "fallen"}
    assert {"none", "soft", "previous_plan", "zero_jerk"} <= set(cmp.fallbacks)
    assert cmp.replay_reproduces_log == 0.0  # the Python replay is the closed loop itself


def _qp_iterations(lib: ExportedLibrary) -> int:
    f = lib.lib.tbx_qp_iterations_total
    f.restype = ctypes.c_long
    return int(f())


def test_warm_start_build_matches_python_within_1e_9(short_export):
    """`make WARM_START=1`: each QP starts from its previous optimal active set; DAQP's iterates change
    (fewer iterations), the supervisor decisions and fallbacks do not, the commands stay within 1e-9."""
    out, prep, lib, _ = short_export
    rc, cc = prep.robot_config, prep.controller_config
    recs = record_scenarios([example_scenario(rc, cc), turning_scenario(rc, cc)], rc, cc, prep.mpcs)
    recs.append(stress_recording(recs[0], prep.robot))
    warm_dir = out / "build-warm"
    shutil.rmtree(warm_dir, ignore_errors=True)
    shutil.copytree(out / "build", warm_dir)
    for stale in ("src/tbx_daqp.o", "libtbx.a", "libtbx.so"):
        (warm_dir / stale).unlink(missing_ok=True)
    run_make(
        out, "build-warm/libtbx.so", variables={"BUILD": "build-warm", "WARM_START": "1", "CASADI_OPT": "-O0"}
    )
    warm = ExportedLibrary(warm_dir / "libtbx.so", "tbx")
    i0 = _qp_iterations(lib)
    cold_cmp = compare(lib, prep.robot, cc, prep.mpcs, recs)
    i1, w0 = _qp_iterations(lib), _qp_iterations(warm)
    warm_cmp = compare(warm, prep.robot, cc, prep.mpcs, recs)
    cold_iterations, warm_iterations = i1 - i0, _qp_iterations(warm) - w0
    assert cold_cmp.max_number_difference == 0.0
    assert warm_cmp.decisions_identical, warm_cmp.first_mismatches
    assert warm_cmp.fallbacks == cold_cmp.fallbacks
    assert warm_cmp.max_number_difference <= 1e-9
    assert 0 < warm_iterations < cold_iterations


def test_example_program_reads_and_writes_csv(short_export, tmp_path):
    out, prep, _, _ = short_export
    proc = subprocess.run(["make", "-C", str(out), "check"], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "decisions identical" in proc.stdout
    lines = (out / "build" / "commands.csv").read_text().splitlines()
    assert lines[0].startswith("state,axis,changed,status,fallback") and len(lines) == 151


def test_check_alloc_finds_no_heap_call_in_the_step(short_export):
    """`make check-alloc`: the benchmark linked with counting malloc/calloc/realloc/free wrappers
    (GNU ld --wrap) replays the example states; the step makes no heap call (DAQP runs on static
    workspaces). The benchmark itself mallocs outside the step, so the wrappers are live."""
    out, _, _, _ = short_export
    proc = subprocess.run(
        ["make", "-C", str(out), "check-alloc", "CASADI_OPT=-O0"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "0 heap calls (malloc, calloc, realloc, free) in 150 steps" in proc.stderr
    modes = json.loads(next(ln for ln in proc.stdout.splitlines() if ln.startswith("{")))["modes"]
    assert {"no_tilt", "tilt", "landing"} <= set(modes)
    assert all(m["allocs_per_step"] == 0.0 and m["frees_per_step"] == 0.0 for m in modes.values())


def test_impact_estimators_match_python(short_export):
    _, prep, lib, _ = short_export
    rng = np.random.default_rng(3)
    states = [(0.0, 0.0), (0.0, -0.3), (0.0, 0.2), (-1e-3, 0.5)] + [
        (rng.uniform(0, 0.5), rng.uniform(-2, 2)) for _ in range(300)
    ]
    for k, kind in enumerate(IMPACT_ESTIMATOR_KINDS):
        for axis in ("front", "left", "right"):
            est = prep.estimators[kind][axis]
            for psi, psi_dot in states:
                pred = est.predict(psi, psi_dot)
                rc, touchdown, rate = lib.impact_predict(k, AXIS_CODES[axis], psi, psi_dot)
                assert rc == 0 and touchdown == pred.touchdown
                assert (math.isnan(rate) and pred.touchdown_rate is None) or rate == pred.touchdown_rate
                assert lib.impact_tilt_acceleration(k, AXIS_CODES[axis], psi) == est.tilt_acceleration(psi)
    assert lib.impact_predict(0, 3, 0.1, 0.1)[0] == -1 and lib.impact_predict(0, 0, math.nan, 0.1)[0] == -1


def test_bad_inputs_are_rejected_without_side_effects(short_export):
    _, prep, lib, _ = short_export
    lib.reset()
    inp = lib.input
    b = np.zeros((2, 3))
    fill_input(inp, 0.1, b, b, 0.0, 0.0, 0.0, None, 0.0, 0.0)
    assert lib.step(inp)[0] == 0
    fill_input(inp, 0.12, b, b, math.nan, 0.0, 0.0, None, 0.0, 0.0)
    assert lib.step(inp)[0] == -1
    fill_input(inp, 0.05, b, b, 0.0, 0.0, 0.0, None, 0.0, 0.0)
    assert lib.step(inp)[0] == -2  # before the last accepted time
    fill_input(inp, 0.12, b, b, 0.0, 0.0, 0.0, None, 0.0, 0.0)
    inp.tilt_axis = 7
    assert lib.step(inp)[0] == -1
    fill_input(inp, 0.12, b, b, 0.0, 0.0, 0.0, None, 0.0, 0.0)
    rc, o = lib.step(inp)
    assert rc == 0 and o.state == 0 and o.fallback == 0


# --------------------------------------------------------------------------------------------------
# The paper configuration (slow: the full -O2 builds take minutes)
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_export(tmp_path_factory):
    if shutil.which("cc") is None or shutil.which("make") is None:
        pytest.skip("no C toolchain")
    out = tmp_path_factory.mktemp("paper_export") / "export"
    result, prep = export_controller(ROBOT_YAML, CONTROLLER_YAML, out)
    return out, prep


@pytest.mark.slow
@needs_cc
def test_paper_export_builds_without_warnings_and_matches_python(paper_export):
    out, prep = paper_export
    proc = run_make(out)  # make -C DIR: everything at -O2, -Wall -Wextra -Werror
    assert "warning" not in (proc.stdout + proc.stderr).lower()
    check = subprocess.run(["make", "-C", str(out), "check"], capture_output=True, text=True, check=False)
    assert check.returncode == 0 and "decisions identical" in check.stdout
    report = verify_export(out, prep, tolerance=TOLERANCE, valgrind=shutil.which("valgrind") is not None)
    c = report.comparison
    assert c.n_states >= 1000 and c.decisions_identical, c.first_mismatches
    assert c.max_number_difference <= TOLERANCE
    assert set(c.states_visited) == {"no_tilt", "tilt", "landing", "fallen"}
    assert {"none", "soft", "previous_plan", "zero_jerk"} <= set(c.fallbacks)
    assert report.ok, report.summary()
    if report.valgrind is not None:
        assert "ERROR SUMMARY: 0 errors" in report.valgrind
    # no heap call in the step over the verification's recorded states (make check-alloc)
    alloc = subprocess.run(
        ["make", "-C", str(out), "check-alloc", "STATES=verify/states.csv"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert alloc.returncode == 0, alloc.stdout[-2000:] + alloc.stderr[-2000:]
    assert f"0 heap calls (malloc, calloc, realloc, free) in {c.n_states} steps" in alloc.stderr


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is not installed")
def test_paper_export_builds_with_cmake_without_warnings(paper_export):
    out, _ = paper_export
    build = out / "build-cmake"
    configure = subprocess.run(
        ["cmake", "-S", str(out), "-B", str(build)], capture_output=True, text=True, check=False
    )
    assert configure.returncode == 0, configure.stderr
    proc = subprocess.run(
        ["cmake", "--build", str(build), "-j4"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "warning" not in (proc.stdout + proc.stderr).lower()
    run = subprocess.run(
        [
            str(build / "tilt_mpc_example"),
            str(out / "example" / "states.csv"),
            str(build / "commands.csv"),
            str(out / "example" / "commands_python.csv"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0 and "decisions identical" in run.stdout


@pytest.mark.slow
@needs_cc
def test_cli_export_verify_of_the_baseline_controller(tmp_path, capsys):
    """Supervisor disabled (reference [1]'s controller): only the no-tilt MPC is generated."""
    ctrl = _controller_yaml(
        tmp_path, supervisor={**yaml.safe_load(CONTROLLER_YAML.read_text())["supervisor"], "enabled": False}
    )
    rc = _export_cli(tmp_path / "baseline", ctrl, "--verify", "--no-example")
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "decisions identical" in out and "verify: OK" in out
    manifest = json.loads((tmp_path / "baseline" / MANIFEST).read_text())
    assert [m["tag"] for m in manifest["mpcs"]] == ["no_tilt"]


def test_state_and_command_csv_round_trip(tmp_path):
    """The CSV writers use exact round-trip reprs (the C example parses them with strtod)."""
    from toolbox.export.verify import Recording
    from toolbox.plants.base import PlantState

    s = PlantState(0.1, np.full((2, 3), 1 / 3), np.full((2, 3), 2 / 3), 0.7, 0.1, "left", 0.01, 0.2, -3.0)
    write_state_csv(tmp_path / "s.csv", [Recording("r", [s])])
    row = (tmp_path / "s.csv").read_text().splitlines()[1].split(",")
    assert float(row[2]) == 1 / 3 and row[17] == "1" and row[0] == "1"
    write_output_csv(
        tmp_path / "o.csv",
        [
            dict.fromkeys(
                ("state", "axis", "changed", "status", "fallback", "impact_evaluated", "touchdown"), 0
            )
            | {
                "touchdown_rate": math.nan,
                "frame_angle": 0.1,
                "base_vx": 1 / 3,
                "base_vy": 0.0,
                "yaw_rate": 0.0,
                "ub_vx": 0.0,
                "ub_vy": 0.0,
            }
        ],
    )
    assert (tmp_path / "o.csv").read_text().splitlines()[
        1
    ] == "0,0,0,0,0,0,0,nan,0.1,0.3333333333333333,0.0,0.0,0.0,0.0"


@pytest.fixture(scope="module")
def short_command_export(tmp_path_factory):
    """N = 6 with the command options (lag compensation, first-sample tilt acceleration, upper body from
    the reference offset), recovery.yaml's reach cap delay and upper-body acceleration bound, no
    external-force margin, its tilt push margin, exit rate and exit push, and the tilt disturbance
    observer (filtered)."""
    if shutil.which("cc") is None or shutil.which("make") is None:
        pytest.skip("no C toolchain")
    tmp = tmp_path_factory.mktemp("short_command_export")
    command = {
        "base_velocity_time_constant": 0.02,
        "tilt_acceleration": "first_sample",
        "upper_body_source": "reference",
    }
    ctrl_yaml = _controller_yaml(
        tmp,
        "short_command.yaml",
        horizon=6,
        command=command,
        tilt__upper_body_reach_cap_delay=1,
        tilt__upper_body_acceleration_limit=5.0,
        tilt__disturbance={"hold": 0.2, "filter_time_constant": 0.02, "gain": 0.9},
        supervisor__external_force_margin=None,
        supervisor__psi_dot_direct=0.4,
        supervisor__tilt_push_margin=7.5,
        supervisor__tilt_exit_rate=0.1,
        supervisor__tilt_exit_push=2.0,
    )
    out = tmp / "export"
    _, prep = export_controller(ROBOT_YAML, ctrl_yaml, out, prefix="tbx")
    proc = run_make(out, "lib", "build/example", variables={"CASADI_OPT": "-O0"})
    assert "warning" not in (proc.stdout + proc.stderr).lower()
    return prep, ExportedLibrary(out / "build" / "libtbx.so", "tbx")


def test_short_export_of_the_command_options_matches_python(short_command_export):
    prep, lib = short_command_export
    rc, cc = prep.robot_config, prep.controller_config
    assert cc.command.base_velocity_time_constant == 0.02 and cc.command.tilt_acceleration == "first_sample"
    assert cc.command.upper_body_source == "reference"
    assert cc.tilt.upper_body_reach_cap_delay == 1 and cc.supervisor.external_force_margin is None
    assert cc.tilt.upper_body_acceleration_limit == 5.0 and cc.supervisor.tilt_exit_push == 2.0
    shipped = [load_scenario(SCENARIOS / "strong_push.yaml")]
    scenarios = [example_scenario(rc, cc), *(Scenario(s.spec, s.path, rc, cc) for s in shipped)]
    recs = record_scenarios(scenarios, rc, cc, prep.mpcs)
    cmp = compare(lib, prep.robot, cc, prep.mpcs, recs)
    assert cmp.decisions_identical, cmp.first_mismatches
    assert cmp.max_number_difference <= TOLERANCE
    assert {"no_tilt", "tilt"} <= set(cmp.states_visited)
    # the disturbance estimate changes the commands: Python without it does not match the library
    plain = cc.model_copy(update={"tilt": cc.tilt.model_copy(update={"disturbance": None})})
    mpcs = build_mpcs(prep.robot, plain, backend="daqp")
    assert compare(lib, prep.robot, plain, mpcs, recs).max_number_difference > 1e-3
