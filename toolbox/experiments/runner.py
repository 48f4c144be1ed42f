"""Run a scenario: the closed loop of a plant backend and the controller, its log and its summary.

:func:`run_scenario` steps the loop at the controller's ``resolve_period``: observe → controller step
→ plant step (with the pushes). Everything is logged at the control rate (truth and what the
controller saw, side by side); :func:`summarize` reduces the log to the figures of the paper's Fig. 8
and more. :func:`write_results` writes ``summary.json``, ``log.npz`` and the plots atomically.

Summary fields (SI units):

* ``fell``: the plant's truth, never the controller's opinion: the robot is lying (the plant's own
  criterion, latched: the reduced plant at ψ ≥ ``ReducedPlantConfig.fallen_angle``, π/2 − 0.05 rad by
  default; PyBullet: a body other than the wheels on the ground or the base tilted beyond
  ``PybulletPlantConfig.fallen_angle``, 1 rad by default), or the run ends tilted in a state from
  which no recovery is left: outside the passive region
  (:func:`~toolbox.control.recovery_bound.passive_bound`) once the supervisor has given up (the base
  is stopped), else outside the actuated outer bound
  (:func:`~toolbox.control.recovery_bound.actuated_outer_bound`); ``fell_reason`` ('lying',
  'unrecoverable_at_end' or null) and ``fell_t`` (s, the plant's fall event or the run's end);
* ``supervisor_gave_up``: null, or ``{"t", "reason"}`` of the supervisor's transition to 'fallen' (its
  decision, reported apart from ``fell``);
* ``recovered``: not ``fell``, and the run ends on three wheels in the supervisor state 'no_tilt' (so a
  run whose supervisor gave up is never recovered, even if the robot stands), and the run is not
  ``invalid``;
* ``invalid``: null, or why the run cannot count as a recovery whatever its end state: non-finite
  states or commands in the log, or every MPC solve of the run failed (:func:`run_invalid_reason`);
* ``non_finite_commands``: how many control steps sent a command with a non-finite component (a fault
  of its own, counted by campaign reports; such a run is also ``invalid``);
* ``outcome``: one word for the above: 'recovered', 'fell', 'gave_up_standing' (the supervisor gave up,
  the robot did not fall) or 'not_recovered' (the run ends tilting or landing);
* ``states``: supervisor states visited, in order, with entry times;
* ``tilt_axis``: the edge the robot tilted most about (at ``psi_max``; null if it never tilted beyond
  the supervisor's detection angle); ``tilt_axes``: the edges of the tilt episodes beyond that angle,
  in order (plant truth);
* ``psi_dot_d``: true tilt rate at the end of the disturbance (last push end), rad/s;
* ``t_d``: duration of the disturbance (first push start to last push end), s;
* ``l_r``: travelled length of the base from the push start to the end of the run, m;
* ``b_dot_max``: largest base speed after the push start, m/s;
* ``psi_max``: largest tilt angle, rad;
* ``psi_dot_impact``: tilt rate just before the largest-rate touchdown after the push, rad/s (≤ 0),
  null if the robot never came back down;
* ``fallbacks``: count of MPC solves by fallback kind; ``solve_time_s``: median, p90, max of the
  controller step (supervisor + MPC + commands);
* ``realtime_factor``: simulated time over wall time of the loop; ``time_split_s``: wall time spent in
  the plant's physics (``step``), its estimation (``observe``), the controller and the logging.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolbox import atomic
from toolbox.control.controller import Controller, MpcSet
from toolbox.control.recovery_bound import actuated_outer_bound, passive_bound
from toolbox.control.supervisor import STATES
from toolbox.control.types import Command
from toolbox.exceptions import ConfigError, ToolboxError
from toolbox.experiments.scenario import Scenario
from toolbox.model.config import AXIS_NAMES, PERIOD_RATIO_TOLERANCE
from toolbox.model.robot import Robot
from toolbox.mpc.plan import FALLBACKS
from toolbox.mpc.state import References
from toolbox.plants.registry import make_plant  # noqa: F401  (the backends by name)

AXIS_CODE = {None: -1, **{a: i for i, a in enumerate(AXIS_NAMES)}}
STATE_CODE = {s: i for i, s in enumerate(STATES)}
FALLBACK_CODE = {f: i for i, f in enumerate(FALLBACKS)}


@dataclass
class RunResult:
    """Outcome of one run: the summary and the log (arrays indexed by control step)."""

    summary: dict[str, Any]
    log: dict[str, np.ndarray]
    fine_log: dict[str, np.ndarray] | None = None
    frames: list[np.ndarray] | None = None
    """Camera pictures of the robot (RGB, ``camera_fps`` a second) when asked and the plant has a camera."""


def plant_robot(scenario: Scenario) -> Robot:
    """The robot the plant simulates: the scenario's, with ``plant.robot_overrides`` if any."""
    return Robot(scenario.simulated_robot_config)


def scenario_plant_options(
    scenario: Scenario, backend: str, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The plant factory's options: the scenario's ``plant`` section for ``backend``, then ``extra``
    (a caller's options, e.g. ``gui``) on top. A backend without options in the section gets ``extra``."""
    options = scenario.spec.plant.options(backend)  # {} for a backend the section has no options for
    if scenario.spec.plant.robot_overrides and backend not in ("reduced", "pybullet"):
        raise ConfigError(f"plant.robot_overrides: backend {backend!r} does not take them")
    if backend == "pybullet" and scenario.plant_robot_config is not None:
        options = {**options, **_body_scaling(scenario, options)}
    return {**options, **(extra or {})}


def _body_scaling(scenario: Scenario, options: dict[str, Any]) -> dict[str, Any]:
    """The PyBullet plant's config with the two bodies scaled and lifted as the plant's robot config
    differs from the model's (masses as ratios, CoM heights as differences), and its wheels placed at
    the plant's wheel positions when they differ from the model's."""
    from toolbox.plants.pybullet.options import PybulletPlantConfig

    model, plant = scenario.robot_config, scenario.plant_robot_config
    config = options.get("config") or PybulletPlantConfig()
    wheels = plant.wheels.positions
    moved = {w: tuple(float(v) for v in xy) for w, xy in wheels.items()}
    return {
        "config": config.replaced(
            base_mass_scale=plant.base.mass / model.base.mass,
            base_com_shift=plant.base.com_height - model.base.com_height,
            upper_body_mass_scale=plant.upper_body.mass / model.upper_body.mass,
            upper_body_com_shift=plant.upper_body.com_height - model.upper_body.com_height,
            wheel_positions=None if wheels == model.wheels.positions else moved,
        )
    }


def _check_physics_step(plant: Any, dt: float) -> None:
    """A plant with a fixed physics step (PyBullet's ``config.timestep``) rounds each control period to
    whole steps: refuse a control period that is not a whole number of them (0.0125 s at 1 ms would
    simulate 12 ms per period, the plant's clock drifting 4 % behind the controller's)."""
    step = getattr(getattr(plant, "config", None), "timestep", None)
    if step is None:
        return
    ratio = dt / step
    if abs(ratio - round(ratio)) > PERIOD_RATIO_TOLERANCE * ratio:
        raise ConfigError(
            f"resolve_period = {dt} s must be a whole number of the plant's physics steps (timestep = "
            f"{step} s), got {ratio:.6g} steps"
        )


def run_scenario(
    scenario: Scenario,
    backend: str | None = None,
    progress: bool = False,
    plant_options: dict[str, Any] | None = None,
    mpcs: MpcSet | None = None,
    fine_substeps: int = 1,
    camera_fps: float | None = None,
) -> RunResult:
    """Run ``scenario`` on ``backend`` (default: the scenario's); see the module docstring.

    ``mpcs`` (from :func:`toolbox.control.controller.build_mpcs` for the scenario's robot and controller
    config) skips building the MPCs, e.g. for many runs of one configuration. With ``fine_substeps``
    > 1 the plant is stepped that many times per control period (the command held) and its true state
    is also recorded at each sub-step (``RunResult.fine_log``: t, b, c, yaw, psi, psi_dot, tilt_axis,
    fallen), for analyses that need the motion between control steps. With ``camera_fps`` the plant's
    ``camera_image()`` (the PyBullet plant's 3-D view) is taken that many times a second of simulated
    time into ``RunResult.frames``; a plant without a camera is a ToolboxError before the run.
    """
    if fine_substeps < 1:
        raise ToolboxError(f"fine_substeps must be an integer >= 1, got {fine_substeps!r}")
    if camera_fps is not None and not (math.isfinite(camera_fps) and 0.0 < camera_fps <= 100.0):
        raise ToolboxError(f"camera_fps must be in (0, 100] frames/s, got {camera_fps!r}")
    spec = scenario.spec
    robot = Robot(scenario.robot_config)
    ctrl_cfg = scenario.controller_config
    backend = backend or spec.backend
    options = scenario_plant_options(scenario, backend, plant_options)  # refused before any build
    pushes = list(spec.pushes)
    refs = References(base_velocity=np.array(spec.reference.base_velocity, float))
    controller = Controller(
        robot, ctrl_cfg, references=refs, yaw_rate_reference=spec.reference.yaw_rate, mpcs=mpcs
    )
    dt = ctrl_cfg.resolve_period
    n = int(round(spec.duration / dt))
    plant = make_plant(backend, plant_robot(scenario), **options)
    if camera_fps is not None and not callable(getattr(plant, "camera_image", None)):
        plant.close()
        raise ToolboxError(f"a 3-D view needs a plant with a camera (the pybullet backend), not {backend!r}")
    frames: list[np.ndarray] | None = [] if camera_fps is not None else None
    frame_every = max(1, int(round(1.0 / (camera_fps * dt)))) if camera_fps is not None else 0
    # plant.control_delay: the plant receives the command of ``delay`` periods earlier; until the
    # first one arrives it holds the initial base velocity (what a robot standing or driving does)
    delay = spec.plant.control_delay
    dropout = spec.plant.observation_dropout
    dropouts = np.random.default_rng(spec.plant.seed)
    previous_seen = None
    in_flight: deque[Command] = deque(
        Command(base_velocity=np.array(spec.initial.base_velocity, float)) for _ in range(delay)
    )
    try:  # the plant is closed (its simulator released) whatever happens in the loop
        _check_physics_step(plant, dt)
        plant.reset(base_velocity=np.array(spec.initial.base_velocity, float), yaw=spec.initial.yaw)
        log = _Log(n + 1)
        fine = _FineLog(n * fine_substeps + 1) if fine_substeps > 1 else None
        if fine is not None:
            fine.record(0, plant.truth())
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n, desc=spec.name, unit="step", leave=False)
        clock = time.perf_counter
        split = {"physics": 0.0, "estimation": 0.0, "controller": 0.0, "logging": 0.0}
        wall0 = clock()
        out = None
        for k in range(n):
            t = k * dt
            t0 = clock()
            if frames is not None and k % frame_every == 0:
                frames.append(plant.camera_image())
            seen = plant.observe()
            if dropout > 0.0 and k > 0 and dropouts.random() < dropout:
                seen = previous_seen  # the observation is lost: the controller gets the last one again
            previous_seen = seen
            t1 = clock()
            out = controller.step(t, seen)
            t2 = clock()
            log.record(k, t, plant.truth(), seen, out)
            t3 = clock()
            in_flight.append(out.command)
            applied = in_flight.popleft()
            if fine is None:
                plant.step(applied, dt, pushes)
            else:
                for s in range(fine_substeps):
                    plant.step(applied, dt / fine_substeps, pushes)
                    fine.record(k * fine_substeps + s + 1, plant.truth())
            t4 = clock()
            split["estimation"] += t1 - t0
            split["controller"] += t2 - t1
            split["logging"] += t3 - t2
            split["physics"] += t4 - t3
            if bar is not None:
                bar.update(1)
        wall = clock() - wall0
        final = plant.truth()
        log.record(n, n * dt, final, plant.observe(), out)
        if bar is not None:
            bar.close()
    finally:
        plant.close()
    arrays = log.arrays()
    impacts = [e for e in getattr(plant, "events", []) if getattr(e, "kind", "") == "touchdown"]
    summary = summarize(scenario, backend, arrays, controller, impacts, wall)
    summary["time_split_s"] = split
    return RunResult(summary, arrays, None if fine is None else fine.a, frames)


class _Log:
    """Preallocated arrays for the control-rate log."""

    def __init__(self, n: int):
        z = np.zeros
        self.a: dict[str, np.ndarray] = {
            "t": z(n),
            "b": z((n, 2, 3)),
            "c": z((n, 2, 3)),
            "yaw": z(n),
            "psi": z(n),
            "psi_dot": z(n),
            "psi_ddot": z(n),
            "tilt_axis": np.full(n, -1, int),
            "wheels_in_contact": z(n, int),
            "cop": z((n, 2)),
            "push_force": z((n, 3)),
            "fallen": z(n, bool),
            "observed_psi": z(n),
            "observed_psi_dot": z(n),
            "observed_tilt_axis": np.full(n, -1, int),
            "state": z(n, int),
            "controller_axis": np.full(n, -1, int),
            "impact_rate_estimate": np.full(n, np.nan),
            "command_base_velocity": z((n, 2)),
            "command_upper_body_velocity": z((n, 2)),
            "fallback": np.full(n, -1, int),
            "step_time_s": np.full(n, np.nan),
        }

    def record(self, k: int, t: float, truth, seen, out) -> None:
        a = self.a
        a["t"][k] = t
        a["b"][k], a["c"][k] = truth.b, truth.c
        a["yaw"][k] = truth.yaw
        a["psi"][k], a["psi_dot"][k], a["psi_ddot"][k] = truth.psi, truth.psi_dot, truth.psi_ddot
        a["tilt_axis"][k] = AXIS_CODE[truth.tilt_axis]
        a["wheels_in_contact"][k] = len(truth.wheels_in_contact)
        a["cop"][k], a["push_force"][k], a["fallen"][k] = truth.cop, truth.push_force, truth.fallen
        a["observed_psi"][k], a["observed_psi_dot"][k] = seen.psi, seen.psi_dot
        a["observed_tilt_axis"][k] = AXIS_CODE[seen.tilt_axis]
        if out is None:
            return
        a["state"][k] = STATE_CODE[out.state]
        a["controller_axis"][k] = AXIS_CODE[out.axis]
        if out.impact is not None and out.impact.touchdown:
            a["impact_rate_estimate"][k] = out.impact.touchdown_rate
        a["command_base_velocity"][k] = out.command.base_velocity
        a["command_upper_body_velocity"][k] = out.command.upper_body_velocity
        if out.plan is not None:
            a["fallback"][k] = FALLBACK_CODE[out.plan.fallback]
        a["step_time_s"][k] = out.step_time_s

    def arrays(self) -> dict[str, np.ndarray]:
        return self.a


class _FineLog:
    """The true motion at every plant sub-step (see ``fine_substeps``)."""

    def __init__(self, n: int):
        z = np.zeros
        self.a = {
            "t": z(n),
            "b": z((n, 2, 3)),
            "c": z((n, 2, 3)),
            "yaw": z(n),
            "psi": z(n),
            "psi_dot": z(n),
            "tilt_axis": np.full(n, -1, int),
            "fallen": z(n, bool),
        }

    def record(self, k: int, truth) -> None:
        a = self.a
        a["t"][k], a["b"][k], a["c"][k], a["yaw"][k] = truth.t, truth.b, truth.c, truth.yaw
        a["psi"][k], a["psi_dot"][k] = truth.psi, truth.psi_dot
        a["tilt_axis"][k], a["fallen"][k] = AXIS_CODE[truth.tilt_axis], truth.fallen


def _touchdowns_from_log(a: dict[str, np.ndarray]) -> list[tuple[float, float]]:
    """(t, rate just before) for every tilted → flat transition of the true contact state."""
    tilted = a["tilt_axis"] >= 0
    idx = np.where(tilted[:-1] & ~tilted[1:])[0]
    return [(float(a["t"][i + 1]), float(min(a["psi_dot"][i], 0.0))) for i in idx if not a["fallen"][i + 1]]


FAILED_FALLBACKS = ("previous_plan", "zero_jerk")
"""Fallbacks that mean both the hard and the soft QP failed: the command did not come from a solve."""

_FINITE_LOG_KEYS = (
    "b",
    "c",
    "yaw",
    "psi",
    "psi_dot",
    "psi_ddot",
    "cop",
    "observed_psi",
    "observed_psi_dot",
    "command_base_velocity",
    "command_upper_body_velocity",
)


_COMMAND_LOG_KEYS = ("command_base_velocity", "command_upper_body_velocity")
"""The log's commands (what the controller sent the plant), counted by ``non_finite_commands``."""


def non_finite_command_steps(a: dict[str, np.ndarray]) -> int:
    """How many logged control steps sent the plant a command with a non-finite component."""
    commands = [np.asarray(a[k]).reshape(len(a[k]), -1) for k in _COMMAND_LOG_KEYS if k in a]
    if not commands:
        return 0
    return int(np.count_nonzero(~np.all(np.isfinite(np.hstack(commands)), axis=1)))


def run_invalid_reason(a: dict[str, np.ndarray]) -> str | None:
    """Why the log ``a`` of a run cannot count as a recovery, or None: non-finite states or commands,
    or no MPC solve that succeeded (every control step fell back to the previous plan or zero jerk)."""
    bad = [k for k in _FINITE_LOG_KEYS if k in a and not np.all(np.isfinite(a[k]))]
    if bad:
        return f"non-finite values in the log ({', '.join(bad)})"
    fb = a["fallback"][a["fallback"] >= 0]
    failed = {FALLBACK_CODE[f] for f in FAILED_FALLBACKS}
    if fb.size and all(int(c) in failed for c in fb):
        return f"every one of the {fb.size} MPC solves failed (fallback {' or '.join(FAILED_FALLBACKS)})"
    return None


def _plant_fell(
    a: dict[str, np.ndarray], robot: Robot, gave_up: bool
) -> tuple[bool, str | None, float | None]:
    """(fell, reason, t) of the ``fell`` summary field (module docstring) from the true log."""
    lying = np.nonzero(a["fallen"])[0]
    if lying.size:
        return True, "lying", float(a["t"][lying[0]])
    code = int(a["tilt_axis"][-1])
    if code < 0:
        return False, None, None
    axis = AXIS_NAMES[code]
    bound = passive_bound(robot, axis) if gave_up else actuated_outer_bound(robot, axis)
    if bound.contains(float(a["psi"][-1]), float(a["psi_dot"][-1])):
        return False, None, None
    return True, "unrecoverable_at_end", float(a["t"][-1])


def summarize(
    scenario: Scenario,
    backend: str,
    a: dict[str, np.ndarray],
    controller: Controller,
    impacts: list,
    wall_time: float,
) -> dict[str, Any]:
    """The summary of a run (see the module docstring for the fields)."""
    spec = scenario.spec
    t = a["t"]
    if spec.pushes:
        push_start = min(p.start for p in spec.pushes)
        push_end = max(p.start + p.duration for p in spec.pushes)
    else:
        push_start = push_end = 0.0
    after = t >= push_start
    final_state = controller.supervisor.state
    transitions = controller.supervisor.transitions
    gave_up = next(
        ({"t": round(float(tr.t), 6), "reason": tr.reason} for tr in transitions if tr.to_state == "fallen"),
        None,
    )
    fell, fell_reason, fell_t = _plant_fell(a, controller.robot, gave_up is not None)
    recovered = (not fell) and final_state == "no_tilt" and a["tilt_axis"][-1] < 0
    invalid = run_invalid_reason(a)
    recovered = recovered and invalid is None
    non_finite_commands = non_finite_command_steps(a)
    if recovered:
        outcome = "recovered"
    elif fell:
        outcome = "fell"
    elif gave_up is not None:
        outcome = "gave_up_standing"
    else:
        outcome = "not_recovered"
    states = [{"state": "no_tilt", "t": 0.0}] + [
        {"state": tr.to_state, "t": round(float(tr.t), 6), "reason": tr.reason} for tr in transitions
    ]
    # tilt episodes: contiguous samples about one axis; only those above the detection angle count
    # (a rigid-body robot rocks by tenths of a milliradian about other edges after a touchdown)
    detect = controller.config.supervisor.tilt_detection_angle
    axes: list[str] = []
    codes, psis = a["tilt_axis"], a["psi"]
    k = 0
    while k < len(codes):
        j = k
        while j + 1 < len(codes) and codes[j + 1] == codes[k]:
            j += 1
        if (
            codes[k] >= 0
            and psis[k : j + 1].max() > detect
            and (not axes or axes[-1] != AXIS_NAMES[codes[k]])
        ):
            axes.append(AXIS_NAMES[codes[k]])
        k = j + 1
    k_max = int(np.argmax(psis))
    main_axis = AXIS_NAMES[codes[k_max]] if codes[k_max] >= 0 and psis[k_max] > detect else None
    k_end = int(np.searchsorted(t, push_end, side="left"))
    k_end = min(k_end, len(t) - 1)
    pos = a["b"][:, :, 0]
    steps = np.linalg.norm(np.diff(pos[after], axis=0), axis=1) if after.sum() > 1 else np.zeros(0)
    speed = np.linalg.norm(a["b"][:, :, 1], axis=1)
    if impacts:
        rates = [(e.t, e.psi_dot) for e in impacts if e.t >= push_start]
    else:
        rates = [(tt, r) for tt, r in _touchdowns_from_log(a) if tt >= push_start]
    impact = min((r for _, r in rates), default=None)
    fb = a["fallback"][a["fallback"] >= 0]
    counts = Counter(FALLBACKS[i] for i in fb)
    st = a["step_time_s"][np.isfinite(a["step_time_s"])]
    sim_time = float(t[-1])
    return {
        "scenario": spec.name,
        "backend": backend,
        "recovered": bool(recovered),
        "fell": fell,
        "fell_reason": fell_reason,
        "fell_t": fell_t,
        "supervisor_gave_up": gave_up,
        "outcome": outcome,
        "final_state": final_state,
        "states": states,
        "tilt_axis": main_axis,
        "tilt_axes": axes,
        "psi_dot_d": float(a["psi_dot"][k_end]),
        "t_d": float(push_end - push_start),
        "l_r": float(steps.sum()),
        "b_dot_max": float(speed[after].max()) if after.any() else 0.0,
        "psi_max": float(a["psi"].max()),
        "psi_dot_impact": None if impact is None else float(impact),
        "fallbacks": {k: int(counts.get(k, 0)) for k in FALLBACKS},
        "solve_time_s": {
            "median": float(np.median(st)) if st.size else None,
            "p90": float(np.percentile(st, 90)) if st.size else None,
            "max": float(st.max()) if st.size else None,
        },
        "duration_s": sim_time,
        "wall_time_s": float(wall_time),
        "realtime_factor": float(sim_time / wall_time) if wall_time > 0 else math.inf,
        "invalid": invalid,
        "non_finite_commands": non_finite_commands,
        "psi_dot_impact_limit": controller.config.supervisor.psi_dot_impact_limit,
        "base_velocity_limit": controller.robot.limits.base_velocity,
    }


def _nonfinite_to_null(value: Any) -> Any:
    """``value`` with every NaN or ±inf float replaced by None (JSON null), recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nonfinite_to_null(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_nonfinite_to_null(v) for v in value]
    return value


def write_results(
    result: RunResult, scenario: Scenario, out_dir: str | Path, plots: bool = True
) -> dict[str, Path]:
    """Write ``summary.json``, ``log.npz`` and (with ``plots``) ``plots.png`` into ``out_dir``
    (atomically each). Without plots a campaign run costs about half the time (the figure is most of a
    short reduced-plant run's cost); the log holds everything the plot shows."""
    from toolbox.reports.plots import plot_run

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic.remove_stale_temporaries(out, recursive=False)  # of a killed write into this folder
    paths = {"log": out / "log.npz", "summary": out / "summary.json"}
    atomic.write_npz(paths["log"], result.log)
    if plots:
        paths["plots"] = out / "plots.png"
        atomic.write_bytes(paths["plots"], plot_run(result.log, result.summary, scenario))
    # last: its presence means the run is complete; JSON has no NaN (an invalid run may hold some)
    atomic.write_json(paths["summary"], _nonfinite_to_null(result.summary))
    return paths
