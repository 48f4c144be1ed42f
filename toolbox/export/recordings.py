"""The recordings an export is verified on: closed-loop runs of the Python controller turned back into
the measured states it saw (and stressed copies), replayed through a fresh Python controller, and the
CSV files of states and outputs the C example reads and writes (columns of :mod:`toolbox.export.cabi`).

See :mod:`toolbox.export.verify` for the lockstep comparison. Frames and units: SI, world frame.
"""

from __future__ import annotations

import csv
import math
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
    OUTPUT_CSV_COLUMNS,
    STATE_CODES,
    STATUS_CODES,
)
from toolbox.model.config import AXIS_NAMES, ControllerConfig, RobotConfig
from toolbox.model.robot import Robot
from toolbox.mpc.state import References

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
