"""Verification of an export: the C step against the Python controller on recorded closed-loop states.

1. **Record** (:mod:`toolbox.export.recordings`): run scenarios in closed loop with
   :func:`toolbox.experiments.runner.run_scenario` (Python controller, reduced-model plant) and
   rebuild, from the run's log, the measured state the controller saw at each step
   (:func:`recording_from_run`; the reduced plant observes its true state, and its yaw rate is the
   last commanded one). :func:`stress_recording` adds a copy of a run with states perturbed so that
   the QPs fail (upper body beyond its reach: soft fallback; base faster than its limit: previous-plan
   and zero-jerk fallbacks).
2. **Replay in lockstep** (:func:`compare`): a fresh Python
   :class:`~toolbox.control.controller.Controller` and the C step (through :mod:`ctypes`), both reset
   at the start of each recording, get the same measured state at each step; their supervisor
   decisions (state, axis, transitions, impact prediction, QP status, fallback) must be identical and
   their commands within a tolerance. With ``tilt.model: nonlinear`` the replay goes through the
   nonlinear tilt MPC's warm-started real-time iterations, its cold starts and its fallbacks exactly as
   the closed loop did (both sides keep their warm starts from step to step); :class:`Comparison`
   counts the tilt steps, their fallbacks and the SQP attempts Python made (``nonlinear_attempts``).

Frames and units: as :mod:`toolbox.export.cabi` (SI, world frame).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolbox.control.controller import MpcSet
from toolbox.control.supervisor import TILT
from toolbox.exceptions import ToolboxError
from toolbox.experiments.scenario import load_scenario
from toolbox.export.cabi import (
    N_DECISION_COLUMNS,
    OUTPUT_CSV_COLUMNS,
    ExportedLibrary,
    fill_input,
)
from toolbox.export.recordings import (  # noqa: F401  (the recordings' names, re-exported)
    SCENARIOS,
    Recording,
    _fmt,
    c_row,
    example_scenario,
    input_row,
    new_controller,
    python_replay,
    python_row,
    record_scenarios,
    recording_from_run,
    shipped_scenarios,
    stress_recording,
    tilt_stress_recording,
    turning_scenario,
    write_output_csv,
    write_state_csv,
)
from toolbox.model.config import ControllerConfig
from toolbox.model.robot import Robot

DECISION_COLUMNS: tuple[str, ...] = OUTPUT_CSV_COLUMNS[:N_DECISION_COLUMNS]
"""Output columns compared exactly (the supervisor's and the MPC layer's decisions)."""
NUMBER_COLUMNS: tuple[str, ...] = OUTPUT_CSV_COLUMNS[N_DECISION_COLUMNS:]
"""Output columns compared within the tolerance (rad/s, rad, m/s)."""
COMMAND_COLUMNS: tuple[str, ...] = ("base_vx", "base_vy", "yaw_rate", "ub_vx", "ub_vy")


# --------------------------------------------------------------------------------------------------
# Lockstep comparison
# --------------------------------------------------------------------------------------------------


@dataclass
class Comparison:
    """Outcome of the lockstep replay of recordings through Python and C.

    Attributes:
        n_states: number of steps compared.
        decisions_identical: True if every decision column matched at every step.
        max_command_difference: largest |C − Python| of a command (m/s, rad/s).
        max_number_difference: largest |C − Python| of any number column (commands, touchdown rate,
            frame angle).
        first_mismatches: descriptions of the first differing steps.
        states_visited: supervisor state → number of steps in it.
        fallbacks: fallback → number of steps that used it.
        replay_reproduces_log: largest |replayed − logged| base velocity command of the recordings made
            with the export's configuration (0 when the replay reproduces the closed loop), or None.
        per_recording: name → number of steps.
        tilt_steps: steps that ended in the tilt state (the tilt MPC solved).
        tilt_fallbacks: fallback → number of those steps that used it.
        tilt_max_command_difference: largest |C − Python| of a command over those steps.
        nonlinear_attempts: for a nonlinear tilt MPC (``tilt.model: nonlinear``), the sequence of SQP
            attempts Python made at a tilt step (``NonlinearTiltMpc.attempts``, e.g. 'hard warm optimal'
            for an accepted real-time iteration) → number of steps; empty for the linear one.
    """

    n_states: int = 0
    decisions_identical: bool = True
    max_command_difference: float = 0.0
    max_number_difference: float = 0.0
    first_mismatches: list[str] = field(default_factory=list)
    states_visited: dict[str, int] = field(default_factory=dict)
    fallbacks: dict[str, int] = field(default_factory=dict)
    replay_reproduces_log: float | None = None
    per_recording: dict[str, int] = field(default_factory=dict)
    tilt_steps: int = 0
    tilt_fallbacks: dict[str, int] = field(default_factory=dict)
    tilt_max_command_difference: float = 0.0
    nonlinear_attempts: dict[str, int] = field(default_factory=dict)
    python_rows: list[dict[str, Any]] = field(default_factory=list, repr=False)

    def ok(self, tolerance: float) -> bool:
        return self.decisions_identical and self.max_number_difference <= tolerance

    def summary(self) -> dict[str, Any]:
        return {
            "n_states": self.n_states,
            "decisions_identical": self.decisions_identical,
            "max_command_difference": _json_number(self.max_command_difference),
            "max_number_difference": _json_number(self.max_number_difference),
            "states_visited": self.states_visited,
            "fallbacks": self.fallbacks,
            "replay_reproduces_log": self.replay_reproduces_log,
            "recordings": self.per_recording,
            "tilt_steps": self.tilt_steps,
            "tilt_fallbacks": self.tilt_fallbacks,
            "tilt_max_command_difference": _json_number(self.tilt_max_command_difference),
            "nonlinear_attempts": self.nonlinear_attempts,
            "first_mismatches": self.first_mismatches,
        }


def _json_number(x: float) -> float | str:
    return x if math.isfinite(x) else str(x)


def _close(a: float, b: float) -> float:
    """|a − b|, 0 when both are NaN, inf when only one is."""
    if math.isnan(a) or math.isnan(b):
        return 0.0 if (math.isnan(a) and math.isnan(b)) else math.inf
    return abs(a - b)


def compare(
    lib: ExportedLibrary, robot: Robot, ctrl: ControllerConfig, mpcs: MpcSet, recordings: list[Recording]
) -> Comparison:
    """Replay ``recordings`` through the Python controller and the C library in lockstep."""
    from toolbox.control.supervisor import STATES
    from toolbox.mpc.plan import FALLBACKS
    from toolbox.mpc.tilt_nonlinear import NonlinearTiltMpc

    cmp = Comparison()
    inp = lib.input
    worst_log = None
    for rec in recordings:
        controller = new_controller(robot, ctrl, rec, mpcs)
        lib.reset()
        replayed = []
        for k, s in enumerate(rec.states):
            before = len(controller.supervisor.transitions)
            out = controller.step(s.t, s)
            py = python_row(out, len(controller.supervisor.transitions) > before)
            cmp.python_rows.append(py)
            replayed.append(out.command.base_velocity.copy())
            r = rec.references
            fill_input(
                inp,
                s.t,
                s.b,
                s.c,
                s.psi,
                s.psi_dot,
                s.psi_ddot,
                s.tilt_axis,
                s.yaw,
                s.yaw_rate,
                r.base_velocity,
                r.base_position,
                r.cop_offset,
                r.upper_body_offset,
                rec.yaw_rate_reference,
            )
            rc, o = lib.step(inp)
            if rc != 0:
                raise ToolboxError(f"{rec.name} step {k}: {lib.prefix}_step returned {rc}")
            cr = c_row(o)
            cmp.n_states += 1
            state_name = STATES[py["state"]]
            cmp.states_visited[state_name] = cmp.states_visited.get(state_name, 0) + 1
            fb = "no_plan" if py["fallback"] < 0 else FALLBACKS[py["fallback"]]
            cmp.fallbacks[fb] = cmp.fallbacks.get(fb, 0) + 1
            bad = [c for c in DECISION_COLUMNS if py[c] != cr[c]]
            tilting = out.state == TILT
            for c in NUMBER_COLUMNS:
                d = _close(py[c], cr[c])
                cmp.max_number_difference = max(cmp.max_number_difference, d)
                if c in COMMAND_COLUMNS:
                    cmp.max_command_difference = max(cmp.max_command_difference, d)
                    if tilting:
                        cmp.tilt_max_command_difference = max(cmp.tilt_max_command_difference, d)
            if tilting:
                cmp.tilt_steps += 1
                cmp.tilt_fallbacks[fb] = cmp.tilt_fallbacks.get(fb, 0) + 1
                mpc = mpcs[("tilt", out.axis)]
                if isinstance(mpc, NonlinearTiltMpc):
                    key = ", ".join(" ".join(a) for a in mpc.attempts)
                    cmp.nonlinear_attempts[key] = cmp.nonlinear_attempts.get(key, 0) + 1
            if bad:
                cmp.decisions_identical = False
                if len(cmp.first_mismatches) < 10:
                    cmp.first_mismatches.append(
                        f"{rec.name} step {k} (t = {s.t:.3f} s): "
                        + ", ".join(f"{c} python {py[c]} C {cr[c]}" for c in bad)
                    )
        cmp.per_recording[rec.name] = len(rec.states)
        if rec.logged_commands is not None and len(rec.states):
            d = float(np.max(np.abs(np.array(replayed) - rec.logged_commands)))
            worst_log = d if worst_log is None else max(worst_log, d)
    cmp.replay_reproduces_log = worst_log
    return cmp


# --------------------------------------------------------------------------------------------------
# Building and running the export's programs
# --------------------------------------------------------------------------------------------------


def default_jobs() -> int:
    return max(1, os.cpu_count() or 1)


def run_make(
    folder: Path,
    *targets: str,
    jobs: int | None = None,
    variables: dict[str, str] | None = None,
    timeout: float = 3600.0,
) -> subprocess.CompletedProcess:
    """``make -C folder -j jobs VAR=value… targets``; raises ToolboxError (with the compiler's output)."""
    if shutil.which("make") is None:
        raise ToolboxError("'make' is not installed: cannot build the export")
    cmd = ["make", "-C", str(folder), f"-j{jobs or default_jobs()}"]
    cmd += [f"{k}={v}" for k, v in (variables or {}).items()]
    cmd += list(targets)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-30:])
        raise ToolboxError(f"building {folder} failed ({' '.join(cmd)}):\n{tail}")
    return proc


def run_example(
    folder: Path,
    states: Path,
    commands: Path,
    reference: Path | None,
    tolerance: float,
    valgrind: bool = False,
    build: str = "build",
) -> subprocess.CompletedProcess:
    """Run the example program (optionally under valgrind memcheck, errors → exit status 99)."""
    exe = folder / build / "example"
    cmd = [str(exe), str(states), str(commands)]
    if reference is not None:
        cmd += [str(reference), repr(tolerance)]
    if valgrind:
        if shutil.which("valgrind") is None:
            raise ToolboxError("valgrind is not installed")
        cmd = [
            "valgrind",
            "--tool=memcheck",
            "--error-exitcode=99",
            "--leak-check=full",
            "--errors-for-leak-kinds=definite,indirect",
            "--track-origins=yes",
            *cmd,
        ]
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


# --------------------------------------------------------------------------------------------------
# The whole verification of an export
# --------------------------------------------------------------------------------------------------


@dataclass
class VerifyReport:
    """Outcome of :func:`verify_export`.

    Attributes:
        ok: decisions identical, numbers within the tolerance, the example (and valgrind) passed.
        tolerance: the absolute tolerance on commands and other numbers (SI units).
        comparison: the lockstep ctypes comparison.
        example: the example program's summary line on the same states (C only, against the Python
            commands written to CSV).
        valgrind: valgrind memcheck's verdict on that run, or None if not run.
        skipped_scenarios: scenario files that could not be loaded.
    """

    ok: bool
    tolerance: float
    comparison: Comparison
    example: str
    valgrind: str | None = None
    skipped_scenarios: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "tolerance": self.tolerance,
            **self.comparison.summary(),
            "example": self.example,
            "valgrind": self.valgrind,
            "skipped_scenarios": self.skipped_scenarios,
        }


def verification_recordings(
    prep, scenario_folder: str | Path | None = None, progress=None
) -> tuple[list[Recording], list[str]]:
    """The recordings of a verification: the shipped scenarios, a turning run and a stressed copy of
    the medium push (:func:`stress_recording`; with a nonlinear tilt MPC also
    :func:`tilt_stress_recording`); also the scenario files that failed to load."""
    from toolbox.exceptions import ConfigError

    folder = Path(scenario_folder) if scenario_folder is not None else SCENARIOS
    scenarios, skipped = [], []
    for p in sorted(folder.glob("*.yaml")):
        try:
            scenarios.append(load_scenario(p))
        except ConfigError as exc:
            skipped.append(f"{p.name}: {exc}")
    scenarios.append(turning_scenario(prep.robot_config, prep.controller_config))
    recs = record_scenarios(scenarios, prep.robot_config, prep.controller_config, prep.mpcs, progress)
    base = next((r for r in recs if r.name == "medium_push"), recs[0])
    recs.append(stress_recording(base, prep.robot))
    if prep.controller_config.tilt.model == "nonlinear":
        # not for the linear tilt MPC: these states make DAQP (libdaqpstat.a of the casadi wheel)
        # read 8 bytes past its workspace in update_LDL_remove (valgrind), results unaffected
        tilted = tilt_stress_recording(base, prep.robot, prep.controller_config, prep.mpcs)
        if tilted is not None:
            recs.append(tilted)
    return recs, skipped


def verify_export(
    folder: str | Path,
    prep,
    jobs: int | None = None,
    tolerance: float = 1e-8,
    valgrind: bool = False,
    scenario_folder: str | Path | None = None,
    make_variables: dict[str, str] | None = None,
    progress=None,
) -> VerifyReport:
    """Build the export in ``folder`` (its Makefile), load it with ctypes and compare its step with the
    Python controller of ``prep`` (a :class:`~toolbox.export.codegen.PreparedExport`) on the
    recordings of :func:`verification_recordings`; then run the example program on the same states
    (optionally under valgrind). Writes ``folder/verify/`` (states, Python commands, report.json)."""
    from toolbox import atomic

    say = progress or (lambda msg: None)
    folder = Path(folder)
    say(f"building {folder} (make lib example; the CasADi-generated files take a while)")
    run_make(folder, "lib", "build/example", jobs=jobs, variables=make_variables)
    lib = ExportedLibrary(folder / "build" / f"lib{prep.prefix}.so", prep.prefix)
    recs, skipped = verification_recordings(prep, scenario_folder, say)
    say(f"replaying {sum(len(r.states) for r in recs)} states through Python and C in lockstep")
    cmp = compare(lib, prep.robot, prep.controller_config, prep.mpcs, recs)
    vdir = folder / "verify"
    vdir.mkdir(exist_ok=True)
    states_csv, ref_csv, out_csv = vdir / "states.csv", vdir / "commands_python.csv", vdir / "commands_c.csv"
    write_state_csv(states_csv, recs)
    write_output_csv(ref_csv, cmp.python_rows)
    say("running the example program on the same states")
    proc = run_example(folder, states_csv, out_csv, ref_csv, tolerance)
    example = (proc.stdout.strip() or proc.stderr.strip()).splitlines()[-1:] or [""]
    ok = cmp.ok(tolerance) and proc.returncode == 0
    vg = None
    if valgrind:
        say("running the example program under valgrind memcheck")
        vproc = run_example(folder, states_csv, out_csv, ref_csv, tolerance, valgrind=True)
        err = [ln for ln in vproc.stderr.splitlines() if "ERROR SUMMARY" in ln or "total heap usage" in ln]
        vg = f"exit {vproc.returncode}; " + "; ".join(ln.split("== ", 1)[-1] for ln in err)
        ok = ok and vproc.returncode == 0
    report = VerifyReport(ok, tolerance, cmp, example[0], vg, skipped)
    atomic.write_json(vdir / "report.json", report.summary())
    return report
