"""``toolbox export`` of the nonlinear tilt MPC (``tilt.model: nonlinear``) against the Python step.

The reference is the Python controller itself (``Controller.step`` with
:class:`~toolbox.mpc.tilt_nonlinear.NonlinearTiltMpc`), run in lockstep with the C step on recorded
closed-loop states: never stored output. The SQP of both is the same CasADi Functions (Python
evaluates them, the C is generated from them), so the commands are compared to the export tolerance
1e-8 (they are bit-identical where measured).

All slow (``-m slow``): a short-horizon export (N = 6) built by its Makefile at -O2 with
``-Wall -Wextra -Werror`` and compared on the medium push, a turning run and a stressed copy (every
fallback of the tilt MPC); and the ``--verify`` comparison of
``configs/controllers/paper_nonlinear.yaml`` (N = 16, ≥ 1000 states).
"""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest
import yaml

from toolbox.export import export_controller
from toolbox.export.cabi import ExportedLibrary
from toolbox.export.codegen import MANIFEST
from toolbox.export.verify import (
    compare,
    example_scenario,
    record_scenarios,
    run_example,
    run_make,
    stress_recording,
    tilt_stress_recording,
    turning_scenario,
    verify_export,
    write_state_csv,
)
from toolbox.mpc.tilt_nonlinear import NonlinearTiltMpc

from .conftest import ROBOT_YAML, ROOT

NONLINEAR_YAML = ROOT / "configs" / "controllers" / "paper_nonlinear.yaml"
TOLERANCE = 1e-8
needs_cc = pytest.mark.skipif(
    shutil.which("cc") is None or shutil.which("make") is None, reason="no C toolchain"
)


def test_the_shipped_nonlinear_config_is_paper_yaml_with_the_nonlinear_model():
    data = yaml.safe_load(NONLINEAR_YAML.read_text())
    paper = yaml.safe_load((ROOT / "configs" / "controllers" / "paper.yaml").read_text())
    assert data["tilt"].pop("model") == "nonlinear"
    data["tilt"].pop("nonlinear")
    assert data == paper


@pytest.fixture(scope="module")
def short_nonlinear_export(tmp_path_factory):
    """paper_nonlinear.yaml with N = 6, exported and built by its Makefile (-O2, -Wall -Wextra -Werror)."""
    if shutil.which("cc") is None or shutil.which("make") is None:
        pytest.skip("no C toolchain")
    tmp = tmp_path_factory.mktemp("nonlinear_export")
    data = yaml.safe_load(NONLINEAR_YAML.read_text())
    data["horizon"] = 6
    ctrl_yaml = tmp / "short_nonlinear.yaml"
    ctrl_yaml.write_text(yaml.safe_dump(data))
    out = tmp / "export"
    result, prep = export_controller(ROBOT_YAML, ctrl_yaml, out, prefix="tnl")
    proc = run_make(out, "lib", "build/example")
    assert "-Wall -Wextra -Werror" in proc.stdout and "warning" not in (proc.stdout + proc.stderr).lower()
    return out, prep, ExportedLibrary(out / "build" / "libtnl.so", "tnl"), result


@pytest.mark.slow
@needs_cc
def test_nonlinear_export_layout(short_nonlinear_export):
    out, prep, _, result = short_nonlinear_export
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["tilt_model"] == "nonlinear"
    nl = [m for m in manifest["mpcs"] if m.get("model") == "nonlinear"]
    assert [m["tag"] for m in nl] == ["tilt_front", "tilt_left", "tilt_right"]
    assert all(m["n_x_hard"] == 4 * 6 and m["n_decision"] == 12 for m in nl)
    for rel in ("gen/tnl_nl_tilt_front_hard.c", "gen/tnl_nl_tilt_left_soft.c", "src/tnl_nonlinear.c"):
        assert (out / rel).is_file(), rel
    gen = (out / "gen" / "tnl_nl_tilt_front_hard.c").read_text()
    assert "tilt_nonlinear_front_sqp_iteration" in gen and "daqp_solve" in gen
    assert "The nonlinear tilt MPC" in (out / "README.md").read_text()
    assert all(isinstance(prep.mpcs[("tilt", a)], NonlinearTiltMpc) for a in ("front", "left", "right"))


@pytest.mark.slow
@needs_cc
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_nonlinear_export_under_valgrind_and_asan(short_nonlinear_export, tmp_path):
    """The example program on the medium push and on its tilt-stressed copy (warm and cold SQP starts,
    every fallback). valgrind memcheck: no leak; the only error is DAQP's own (libdaqpstat.a of the
    casadi wheel, through CasADi's interface in the SQP): update_LDL_remove reads 8 bytes past the
    block allocate_daqp_workspace allocated, on the stressed states only (the linear QPs' static
    workspaces are padded by one element for it). AddressSanitizer and UBSan (our code instrumented,
    -O0 generated code, no recovery): clean, same commands."""
    out, prep, _, _ = short_nonlinear_export
    rc, ctrl = prep.robot_config, prep.controller_config
    recs = record_scenarios([example_scenario(rc, ctrl)], rc, ctrl, prep.mpcs)
    tilted = tilt_stress_recording(recs[0], prep.robot, ctrl, prep.mpcs)
    assert tilted is not None
    plain, stressed = tmp_path / "plain.csv", tmp_path / "stressed.csv"
    write_state_csv(plain, recs)
    write_state_csv(stressed, [*recs, tilted])
    vg = run_example(out, plain, tmp_path / "plain_out.csv", None, TOLERANCE, valgrind=True)
    assert vg.returncode == 0 and "ERROR SUMMARY: 0 errors" in vg.stderr, vg.stderr[-3000:]
    vg = run_example(out, stressed, tmp_path / "valgrind.csv", None, TOLERANCE, valgrind=True)
    assert "All heap blocks were freed -- no leaks are possible" in vg.stderr
    assert "from 1 contexts" in vg.stderr and vg.stderr.count("Invalid read of size 8") == 1, vg.stderr[
        -3000:
    ]
    context = vg.stderr[vg.stderr.index("Invalid read of size 8") :]
    assert "at 0x" in context and "update_LDL_remove" in context.splitlines()[1]
    assert "alloc'd" in context and "allocate_daqp_workspace" in context.split("alloc'd", 1)[1][:400]
    sanitize = "-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer"
    run_make(
        out,
        "build-asan/example",
        variables={"BUILD": "build-asan", "OPT": "-O1", "CASADI_OPT": "-O0", "CFLAGS": sanitize},
    )
    asan = run_example(out, stressed, tmp_path / "asan.csv", None, TOLERANCE, build="build-asan")
    assert asan.returncode == 0, asan.stderr[-3000:]
    assert (tmp_path / "asan.csv").read_text() == (tmp_path / "valgrind.csv").read_text()


@pytest.mark.slow
@needs_cc
def test_check_alloc_counts_the_heap_calls_of_the_nonlinear_tilt_mpc(short_nonlinear_export):
    """The nonlinear tilt MPC's generated SQP still calls DAQP through CasADi's interface (setup_daqp
    allocates): `make check-alloc` counts those heap calls and fails, the linear modes make none."""
    out, _, _, _ = short_nonlinear_export
    proc = subprocess.run(
        ["make", "-C", str(out), "check-alloc"], capture_output=True, text=True, check=False
    )
    assert proc.returncode != 0 and "heap calls" in proc.stderr
    modes = json.loads(next(ln for ln in proc.stdout.splitlines() if ln.startswith("{")))["modes"]
    assert modes["tilt"]["allocs_per_step"] > 0 and modes["tilt"]["frees_per_step"] > 0
    assert modes["no_tilt"]["allocs_per_step"] == 0.0 and modes["landing"]["allocs_per_step"] == 0.0


@pytest.mark.slow
@needs_cc
def test_nonlinear_c_step_matches_the_python_step_through_rti_and_fallbacks(short_nonlinear_export):
    out, prep, lib, _ = short_nonlinear_export
    rc, ctrl = prep.robot_config, prep.controller_config
    recs = record_scenarios([example_scenario(rc, ctrl), turning_scenario(rc, ctrl)], rc, ctrl, prep.mpcs)
    recs.append(stress_recording(recs[0], prep.robot))
    recs.append(tilt_stress_recording(recs[0], prep.robot, ctrl, prep.mpcs))
    cmp = compare(lib, prep.robot, ctrl, prep.mpcs, recs)
    print("\nnonlinear export N = 6:", json.dumps(cmp.summary(), default=str))
    assert cmp.decisions_identical, cmp.first_mismatches
    assert cmp.max_number_difference <= TOLERANCE
    assert cmp.tilt_steps >= 10
    # the tilt steps went through warm-started real-time iterations, cold starts and every fallback
    assert {"none", "soft", "previous_plan", "zero_jerk"} <= set(cmp.tilt_fallbacks)
    attempts = " | ".join(cmp.nonlinear_attempts)
    assert "hard warm optimal" in attempts and "hard cold" in attempts and "soft cold optimal" in attempts


@pytest.mark.slow
@needs_cc
def test_paper_nonlinear_export_verifies(tmp_path):
    """``--verify`` of the shipped nonlinear config (N = 16): the shipped scenarios, a turning run and
    a stressed copy of the medium push, ≥ 1000 states. The generated files are built at -O0 here (a
    full -O2 build of N = 16 takes tens of minutes on two cores; -ffp-contract=off keeps the
    arithmetic the same)."""
    out = tmp_path / "export"
    _, prep = export_controller(ROBOT_YAML, NONLINEAR_YAML, out, example=False)
    report = verify_export(out, prep, tolerance=TOLERANCE, make_variables={"CASADI_OPT": "-O0"})
    c = report.comparison
    print("\npaper_nonlinear --verify:", json.dumps(report.summary(), default=str))
    assert report.ok and c.decisions_identical, c.first_mismatches
    assert c.n_states >= 1000 and c.max_number_difference <= TOLERANCE
    assert c.tilt_steps > 50 and c.nonlinear_attempts
    assert {"none", "soft", "previous_plan"} <= set(c.tilt_fallbacks)
