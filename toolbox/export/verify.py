"""Verification of an export: the C step against the Python controller on recorded closed-loop states.

1. **Record**: run scenarios in closed loop with :func:`toolbox.experiments.runner.run_scenario` (Python
controller,
   reduced-model plant) and rebuild, from the run's log, the measured state the controller saw at each
   step (:func:`recording_from_run`; the reduced plant observes its true state, and its yaw rate is the
   last commanded one). :func:`stress_recording` adds a copy of a run with states perturbed so that
   the QPs fail (upper body beyond its reach: soft fallback; base faster than its limit: previous-plan
   and zero-jerk fallbacks).
2. **Replay in lockstep** (:func:`compare`): a fresh Python :class:`~toolbox.control.controller.Controller`
and
   the C step (through :mod:`ctypes`), both reset at the start of each recording, get the same
   measured state at each step; their supervisor decisions (state, axis, transitions, impact
   prediction, QP status, fallback) must be identical and their commands within a tolerance.
   With ``tilt.model: nonlinear`` the replay goes through the nonlinear tilt MPC's warm-started
   real-time iterations, its cold starts and its fallbacks exactly as the closed loop did (both sides
   keep their warm starts from step to step); :class:`Comparison` counts the tilt steps, their
   fallbacks and the SQP attempts Python made (``nonlinear_attempts``).

Frames and units: as :mod:`toolbox.export.cabi` (SI, world frame).
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolbox.control.controller import Controller, ControlOutput, MpcSet
from toolbox.control.supervisor import NO_TILT, TILT
from toolbox.control.types import PlantState
from toolbox.exceptions import ToolboxError
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import Scenario, ScenarioSpec, load_scenario
from toolbox.export.cabi import (
    AXIS_CODES,
    FALLBACK_CODES,
    INPUT_CSV_COLUMNS,
    N_DECISION_COLUMNS,
    OUTPUT_CSV_COLUMNS,
    STATE_CODES,
    STATUS_CODES,
    ExportedLibrary,
    fill_input,
)
from toolbox.model.config import AXIS_NAMES, ControllerConfig, RobotConfig
from toolbox.model.robot import Robot
from toolbox.mpc.state import References

DECISION_COLUMNS: tuple[str, ...] = OUTPUT_CSV_COLUMNS[:N_DECISION_COLUMNS]
"""Output columns compared exactly (the supervisor's and the MPC layer's decisions)."""
NUMBER_COLUMNS: tuple[str, ...] = OUTPUT_CSV_COLUMNS[N_DECISION_COLUMNS:]
"""Output columns compared within the tolerance (rad/s, rad, m/s)."""
COMMAND_COLUMNS: tuple[str, ...] = ("base_vx", "base_vy", "yaw_rate", "ub_vx", "ub_vy")
SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
"""The shipped scenarios (``scenarios/*.yaml`` of the repository)."""


@dataclass
class Recording:
    """Measured states of one run, in order, and the no-tilt references it ran with.

    Attributes:
        name: where it comes from (scenario name, or a description).
        states: what the controller saw at each control step.
        references: the no-tilt MPC's references (world frame).
        yaw_rate_reference: rad/s.
        logged_commands: the base velocity commands of the closed loop (k, 2), m/s, when recorded
            with the export's own configuration (a replay must reproduce them), else None.
    """

    name: str
    states: list[PlantState]
    references: References = field(default_factory=References)
    yaw_rate_reference: float = 0.0
    logged_commands: np.ndarray | None = None


def example_scenario(robot_config: RobotConfig, controller_config: ControllerConfig) -> Scenario:
    """The paper's medium push (Fig. 6) for the given configs: the example data of an export."""
    spec = ScenarioSpec.model_validate(
        {
            "name": "example_medium_push",
            "description": "Standing still, a medium push from behind (Fig. 6)",
            "robot": "-",
            "controller": "-",
            "duration": 3.0,
            "pushes": [
                {
                    "force": [80.0, 0.0, 0.0],
                    "height": 0.9,
                    "start": 0.2,
                    "duration": 0.2,
                    "profile": "half_sine",
                }
            ],
        }
    )
    return Scenario(spec, Path("<export example>"), robot_config, controller_config)


def turning_scenario(robot_config: RobotConfig, controller_config: ControllerConfig) -> Scenario:
    """Driving while turning (non-zero yaw and yaw rate), pushed from the side: exercises the yaw terms."""
    spec = ScenarioSpec.model_validate(
        {
            "name": "turning_side_push",
            "description": "Driving at (0.2, 0.1) m/s while turning at 0.3 rad/s, pushed from the side",
            "robot": "-",
            "controller": "-",
            "duration": 2.0,
            "initial": {"base_velocity": [0.2, 0.1], "yaw": 0.4},
            "reference": {"base_velocity": [0.2, 0.1], "yaw_rate": 0.3},
            "pushes": [
                {
                    "force": [20.0, 75.0, 0.0],
                    "height": 0.9,
                    "start": 0.3,
                    "duration": 0.2,
                    "profile": "half_sine",
                }
            ],
        }
    )
    return Scenario(spec, Path("<turning>"), robot_config, controller_config)


def recording_from_run(scenario: Scenario, log: dict[str, np.ndarray], same_config: bool) -> Recording:
    """The measured states of a run of ``scenario`` rebuilt from its log (see the module docstring).

    The log holds, at each control step k, the plant's true state (what the reduced plant's
    ``observe()`` returns) except its yaw rate, which the reduced plant reports as the last commanded
    one: 0 at k = 0, then the scenario's yaw-rate reference after a 'no_tilt' step, else 0 (and 0 once
    the plant has fallen).
    """
    spec = scenario.spec
    n = len(log["t"]) - 1  # the last row is the final state, after the last command
    yaw_ref = float(spec.reference.yaw_rate)
    states: list[PlantState] = []
    no_tilt = STATE_CODES[NO_TILT]
    for k in range(n):
        code = int(log["tilt_axis"][k])
        if k == 0 or bool(log["fallen"][k]):
            yaw_rate = 0.0
        else:
            yaw_rate = yaw_ref if int(log["state"][k - 1]) == no_tilt else 0.0
        states.append(
            PlantState(
                t=float(log["t"][k]),
                b=np.array(log["b"][k], float),
                c=np.array(log["c"][k], float),
                yaw=float(log["yaw"][k]),
                yaw_rate=yaw_rate,
                tilt_axis=None if code < 0 else AXIS_NAMES[code],
                psi=float(log["psi"][k]),
                psi_dot=float(log["psi_dot"][k]),
                psi_ddot=float(log["psi_ddot"][k]),
                fallen=bool(log["fallen"][k]),
            )
        )
    refs = References(base_velocity=np.array(spec.reference.base_velocity, float))
    logged = np.array(log["command_base_velocity"][:n], float) if same_config else None
    return Recording(spec.name, states, refs, yaw_ref, logged)


def record_scenarios(
    scenarios: list[Scenario],
    robot_config: RobotConfig,
    controller_config: ControllerConfig,
    mpcs: MpcSet | None = None,
    progress=None,
) -> list[Recording]:
    """Run each scenario in closed loop (:func:`run_scenario`) and rebuild its measured states.

    ``mpcs`` (built for ``robot_config`` and ``controller_config``) is reused for the scenarios of that
    configuration; the others (e.g. the baseline with the supervisor disabled) build their own.
    """
    out = []
    for sc in scenarios:
        same = sc.robot_config == robot_config and sc.controller_config == controller_config
        if progress:
            progress(f"recording {sc.name} (closed loop, reduced model)")
        result = run_scenario(sc, backend="reduced", mpcs=mpcs if same else None)
        out.append(recording_from_run(sc, result.log, same))
    return out


def shipped_scenarios(folder: str | Path | None = None) -> list[Scenario]:
    """The scenarios of ``scenarios/*.yaml`` (default: the repository's folder)."""
    folder = Path(folder) if folder is not None else SCENARIOS
    paths = sorted(folder.glob("*.yaml"))
    if not paths:
        raise ToolboxError(f"no scenario files in {folder}")
    return [load_scenario(p) for p in paths]


def stress_recording(base: Recording, robot: Robot) -> Recording:
    """``base`` with states perturbed so that every fallback of the MPC layer occurs.

    * the upper body beyond its reach (``c`` shifted by 3× the reach box along x): the hard QP is
      infeasible, the soft one not (fallback 'soft');
    * both CoMs moving at 1.5× the base velocity limit along x: hard and soft infeasible, hence the
      previous plan shifted, or zero jerks for an MPC that has no previous plan yet (its first solve).

    The perturbed steps are: the very first (zero jerk), a few in the first no-tilt phase, the first
    steps of the first tilt phase, and a few later ones; the tilt angles are unchanged, so the
    supervisor goes through the same states.
    """
    vmax = robot.limits.base_velocity
    reach = robot.config.limits.upper_body_reach[0]
    n = len(base.states)
    tilt_steps = [k for k, s in enumerate(base.states) if s.tilt_axis is not None]
    k_tilt = tilt_steps[0] if tilt_steps else n // 3
    too_fast = {0, 1, 2, 25, 26, k_tilt, k_tilt + 1, k_tilt + 2, n - 10, n - 9}
    out_of_reach = {10, 11, 12, k_tilt + 4, k_tilt + 5, n - 20, n - 19}
    states = []
    for k, s in enumerate(base.states):
        b, c = s.b.copy(), s.c.copy()
        if k in too_fast:
            b[0, 1] = c[0, 1] = 1.5 * vmax
        if k in out_of_reach:
            c[0, 0] = b[0, 0] + 3.0 * reach
        states.append(
            PlantState(
                s.t, b, c, s.yaw, s.yaw_rate, s.tilt_axis, s.psi, s.psi_dot, s.psi_ddot, fallen=s.fallen
            )
        )
    return Recording(f"{base.name}_stressed", states, base.references, base.yaw_rate_reference, None)


def tilt_stress_recording(
    base: Recording, robot: Robot, ctrl: ControllerConfig, mpcs: MpcSet
) -> Recording | None:
    """``base`` with the steps the Python controller spends in the tilt state perturbed, so that the
    tilt MPC's whole chain occurs there (with a nonlinear tilt MPC: its warm-started real-time
    iterations, cold restarts after a rejected iterate, the soft NLP warm and cold, the previous plan
    and zero jerks). Over the tilt steps, in order, repeating: both CoMs too fast (hard and soft
    infeasible: zero jerk the first time, then the previous plan), too fast again, as recorded, the
    upper body out of reach twice (soft), as recorded twice. The tilt angles are unchanged, so the
    supervisor goes through the same states. None if ``base`` has fewer than two tilt steps."""
    rows = python_replay(robot, ctrl, base, mpcs)
    tilt = [k for k, r in enumerate(rows) if r["state"] == STATE_CODES[TILT]]
    if len(tilt) < 2:
        return None
    vmax = robot.limits.base_velocity
    reach = robot.config.limits.upper_body_reach[0]
    pattern = ("fast", "fast", "", "reach", "reach", "", "")
    kinds = {k: pattern[i % len(pattern)] for i, k in enumerate(tilt)}
    states = []
    for k, s in enumerate(base.states):
        b, c = s.b.copy(), s.c.copy()
        if kinds.get(k) == "fast":
            b[0, 1] = c[0, 1] = 1.5 * vmax
        elif kinds.get(k) == "reach":
            c[0, 0] = b[0, 0] + 3.0 * reach
        states.append(
            PlantState(
                s.t, b, c, s.yaw, s.yaw_rate, s.tilt_axis, s.psi, s.psi_dot, s.psi_ddot, fallen=s.fallen
            )
        )
    return Recording(f"{base.name}_tilt_stressed", states, base.references, base.yaw_rate_reference, None)


# --------------------------------------------------------------------------------------------------
# Output rows (one per step) from the Python controller and from the C library
# --------------------------------------------------------------------------------------------------


def python_row(out: ControlOutput, changed: bool) -> dict[str, Any]:
    """The output row (:data:`OUTPUT_CSV_COLUMNS`) of one Python :class:`ControlOutput`."""
    imp = out.impact
    plan = out.plan
    return {
        "state": STATE_CODES[out.state],
        "axis": AXIS_CODES[out.axis],
        "changed": int(changed),
        "status": STATUS_CODES[plan.status if plan is not None else None],
        "fallback": FALLBACK_CODES[plan.fallback if plan is not None else None],
        "impact_evaluated": int(imp is not None),
        "touchdown": int(imp is not None and imp.touchdown),
        "touchdown_rate": math.nan if imp is None or not imp.touchdown else float(imp.touchdown_rate),
        "frame_angle": math.nan if plan is None else float(plan.frame_angle),
        "base_vx": float(out.command.base_velocity[0]),
        "base_vy": float(out.command.base_velocity[1]),
        "yaw_rate": float(out.command.yaw_rate),
        "ub_vx": float(out.command.upper_body_velocity[0]),
        "ub_vy": float(out.command.upper_body_velocity[1]),
    }


def c_row(o) -> dict[str, Any]:
    """The output row of one C ``<prefix>_output`` (a :class:`~toolbox.export.cabi.COutput`)."""
    return {
        "state": int(o.state),
        "axis": int(o.axis),
        "changed": int(o.changed),
        "status": int(o.status),
        "fallback": int(o.fallback),
        "impact_evaluated": int(o.impact_evaluated),
        "touchdown": int(o.touchdown),
        "touchdown_rate": float(o.touchdown_rate),
        "frame_angle": float(o.frame_angle),
        "base_vx": float(o.base_velocity[0]),
        "base_vy": float(o.base_velocity[1]),
        "yaw_rate": float(o.yaw_rate),
        "ub_vx": float(o.upper_body_velocity[0]),
        "ub_vy": float(o.upper_body_velocity[1]),
    }


def new_controller(robot: Robot, ctrl: ControllerConfig, rec: Recording, mpcs: MpcSet) -> Controller:
    """A fresh Python controller for ``rec`` (its references; the shared MPCs are reset)."""
    return Controller(
        robot, ctrl, references=rec.references, yaw_rate_reference=rec.yaw_rate_reference, mpcs=mpcs
    )


def python_replay(robot: Robot, ctrl: ControllerConfig, rec: Recording, mpcs: MpcSet) -> list[dict[str, Any]]:
    """The Python controller's output rows for the measured states of ``rec``, from a fresh start."""
    controller = new_controller(robot, ctrl, rec, mpcs)
    rows = []
    for s in rec.states:
        before = len(controller.supervisor.transitions)
        out = controller.step(s.t, s)
        rows.append(python_row(out, len(controller.supervisor.transitions) > before))
    return rows


def input_row(s: PlantState, rec: Recording, reset: bool) -> list[float]:
    """One row of the state CSV (:data:`INPUT_CSV_COLUMNS`)."""
    r = rec.references
    pos = r.base_position
    row = [
        1 if reset else 0,
        s.t,
        *np.asarray(s.b, float).ravel(),
        *np.asarray(s.c, float).ravel(),
        s.psi,
        s.psi_dot,
        s.psi_ddot,
        AXIS_CODES[s.tilt_axis],
        s.yaw,
        s.yaw_rate,
        *np.asarray(r.base_velocity, float),
        0 if pos is None else 1,
        *(np.zeros(2) if pos is None else np.asarray(pos, float)),
        *np.asarray(r.cop_offset, float),
        *np.asarray(r.upper_body_offset, float),
        rec.yaw_rate_reference,
    ]
    assert len(row) == len(INPUT_CSV_COLUMNS)
    return row


def _fmt(v: Any) -> str:
    if isinstance(v, int | np.integer):
        return str(int(v))
    v = float(v)
    return "nan" if math.isnan(v) else repr(v)


def write_state_csv(path: Path, recordings: list[Recording]) -> int:
    """Write the measured states of ``recordings`` (one after the other, ``reset`` = 1 at each start)."""
    n = 0
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(INPUT_CSV_COLUMNS)
        for rec in recordings:
            for k, s in enumerate(rec.states):
                w.writerow([_fmt(v) for v in input_row(s, rec, k == 0)])
                n += 1
    return n


def write_output_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write output rows (:data:`OUTPUT_CSV_COLUMNS`)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(OUTPUT_CSV_COLUMNS)
        for r in rows:
            w.writerow([_fmt(r[c]) for c in OUTPUT_CSV_COLUMNS])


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
