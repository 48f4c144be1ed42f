"""Campaigns: many runs of one scenario, on a process pool, resumable, with a report.

A scenario file becomes a campaign when it has a ``campaign`` section::

    campaign:
      workers: null                 # processes (default: the machine's cores)
      report: fig8                  # 'table' (generic) or 'fig8' (side by side with the paper)
      runs:                         # explicit runs, each deep-merged into the scenario
        - name: weak_1
          overrides: {pushes: [{force: [1, 0, 0], height: 0.9, start: 0.2, duration: 0.2}]}
          calibrate: {target: 0.30}  # bisection on the force of push 0 to reach psi_dot_d = 0.30 rad/s
                                     # (+ controller: <config> or measure: open_loop, see below)
          paper: {psi_dot_d: 0.30, t_d: 0.2, l_r: 0.0, b_dot_max: 0.0, psi_max: 0.06, psi_dot_impact: 0.38}
      grid:                         # or/and a Cartesian product of values at dotted paths
        pushes.0.force: [[40, 0, 0], [60, 0, 0]]
        pushes.0.duration: [0.2, 0.4]
      open_loop: false              # true: every run also measures its push with the controller off
      random:                       # or/and seeded random runs (toolbox.experiments.random_spec)
        {runs: 1000, seed: 7, sample: {pushes.0.height: {uniform: [0.4, 1.1]}}}
      run_plots: true               # false: no per-run plots.png (large campaigns)
      recovery_map: null            # or the cells of a recovery map (report: recovery_map), see
                                    # toolbox.experiments.recovery_map

Each finished run is written at once to ``<out>/runs/<run name>/`` (summary, log, plots; the summary
last, with the run's resume key, :func:`resume_key`). Re-running the campaign reuses the runs whose
summary is valid and has the same key, so an interrupted campaign resumes without redoing finished
runs; the key covers the run, the scenario, the content of the robot and controller configs (after
overrides) and of the region files they name, the backend, the toolbox version and a hash of its code,
so an edited config or code redoes the runs. The report says
which runs were reused (``reused`` in ``results.json``). A run that raises is a result, not a crash
(:func:`execute_run_recorded`: ``error.txt``, a summary with ``error``); a worker process that dies is
found by rerunning alone the runs it had started (:func:`_run_on_pool`). Run names are unique (a grid
value -90 is ``m90``), and a campaign whose names would still collide is refused before anything runs.

Calibrations (``calibrate``) are made first, each distinct one once: ψ̇_d measured with the run's own
controller (default), with a named controller (``calibrate: {target: 0.6, controller:
../configs/controllers/paper.yaml}``, optionally ``controller_overrides``) or with the controller off
(``measure: open_loop``). With a named controller or open loop the found force does not depend on the
run's controller, so the variants of a run share one calibration and run on *the same push*. Each is
kept in ``<out>/calibrations/<key>.json`` under its :func:`calibration_key` (the search, the scenario
without its controller, the content of the robot config and of the controller the search runs, the
backend, the toolbox version) and reused by later invocations; a run's resume key includes it.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from toolbox import atomic
from toolbox.exceptions import ConfigError, ToolboxError
from toolbox.experiments.campaign_spec import (
    CALIBRATION_QUANTITIES,
    CalibrateSpec,
    CampaignSpec,
    RunSpec,
    load_campaign_spec,
)
from toolbox.experiments.scenario import mpcs_for, with_push_force


def set_path(data: dict[str, Any], path: str, value: Any, where: str = "campaign.grid") -> None:
    """Set ``data[path]`` for a dotted ``path`` whose integer parts index lists ('pushes.0.force');
    a path that does not fit the data is a ConfigError naming ``where`` (the section it comes from)."""
    parts = path.split(".")
    node: Any = data
    for i, key in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, list):
            try:
                idx = int(key)
                if last:
                    node[idx] = value
                else:
                    node = node[idx]
            except (ValueError, IndexError):
                raise ConfigError(f"{where} path '{path}': no list element '{key}'") from None
        elif isinstance(node, dict):
            if last:
                node[key] = value
            else:
                if key not in node:
                    node[key] = {}
                node = node[key]
        else:
            raise ConfigError(f"{where} path '{path}': '{key}' is not inside a mapping or list")


def expand_runs(base: dict[str, Any], spec: CampaignSpec) -> list[tuple[RunSpec, dict[str, Any]]]:
    """Each run with its full scenario dict (campaign section removed)."""
    from toolbox.experiments.scenario import deep_merge

    base = {k: v for k, v in base.items() if k != "campaign"}
    out: list[tuple[RunSpec, dict[str, Any]]] = []
    for run in spec.runs:
        d = deep_merge(base, run.overrides)
        d["name"] = run.name
        out.append((run, d))
    if spec.grid:
        paths = list(spec.grid)
        for combo in itertools.product(*(spec.grid[p] for p in paths)):
            d = copy.deepcopy(base)
            label = []
            for p, v in zip(paths, combo, strict=True):
                set_path(d, p, copy.deepcopy(v))
                label.append(_label(p, v))
            name = "grid_" + "_".join(label)
            d["name"] = name
            out.append((RunSpec(name=name), d))
    if spec.random is not None:
        from toolbox.experiments.random_spec import draw_run, run_name

        for i in range(spec.random.runs):
            d = copy.deepcopy(base)
            values = draw_run(spec.random, i)
            for p, v in values.items():
                set_path(d, p, copy.deepcopy(v), where="campaign.random.sample")
            name = run_name(spec.random, i)
            seed = [spec.random.seed, i]
            if not spec.random.paired_nominal:
                d["name"] = name
                out.append((RunSpec(name=name, sampled=values, seed=seed), d))
                continue
            d["name"] = f"{name}__mismatch"
            out.append((RunSpec(name=d["name"], sampled=values, seed=seed), d))
            nominal = copy.deepcopy(base)
            nominal.pop("plant", None)
            kept = {p: v for p, v in values.items() if not p.startswith("plant.")}
            for p, v in kept.items():
                set_path(nominal, p, copy.deepcopy(v), where="campaign.random.sample")
            nominal["name"] = f"{name}__nominal"
            out.append((RunSpec(name=nominal["name"], sampled=kept, seed=seed), nominal))
    if spec.recovery_map is not None:
        from toolbox.experiments.recovery_map import cells

        yaw = float((base.get("initial") or {}).get("yaw", 0.0))
        for name, overrides, cell in cells(spec.recovery_map, yaw):
            d = deep_merge(base, overrides)
            d["name"] = name
            out.append((RunSpec(name=name, recovery=cell), d))
    if spec.open_loop:
        out = [(run.model_copy(update={"open_loop": True}), d) for run, d in out]
    if spec.variants:
        expanded = []
        for vname, overrides in spec.variants.items():
            if not vname.replace("_", "").replace("-", "").isalnum() or "__" in vname:
                raise ConfigError(
                    f"campaign.variants: name {vname!r} must be letters, digits, '_' or '-' (no '__', "
                    "which separates a run from its variant)"
                )
            for run, d in out:
                dv = deep_merge(d, overrides)
                dv["name"] = f"{run.name}__{vname}"
                expanded.append((run.model_copy(update={"name": dv["name"]}), dv))
        out = expanded
    _check_unique_names(out)
    return out


def variant_of(run_name: str) -> str | None:
    """The variant a run name belongs to (``<run>__<variant>``), or None."""
    return run_name.rsplit("__", 1)[1] if "__" in run_name else None


def _label(path: str, value: Any) -> str:
    """``<last path part><value>``, readable and a valid folder name: see :func:`value_label`."""
    return f"{path.split('.')[-1]}{value_label(value)}"


def value_label(value: Any) -> str:
    """A grid value as a run-name fragment (letters, digits, '.', '_', '-'), distinct for distinct
    numbers: a minus sign becomes 'm' (-90 → ``m90``, 1e-05 → ``1em05``), list items are joined by '-'
    ([90, 0, 0] → ``90-0-0``, [-90, 0, 0] → ``m90-0-0``), mapping items are ``key.value``. Other
    characters of strings become '.', so two different strings can still collide: :func:`expand_runs`
    refuses a campaign whose run names collide."""
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, int | float):
        text = repr(value) if isinstance(value, float) else str(value)
        text = text.replace("e-", "em").replace("e+", "e")
        return "m" + text[1:] if text.startswith("-") else text
    if isinstance(value, list | tuple):
        return "-".join(value_label(v) for v in value) or "empty"
    if isinstance(value, dict):
        return "-".join(f"{value_label(str(k))}.{value_label(v)}" for k, v in value.items()) or "empty"
    text = "".join(c if c.isalnum() or c in "._" else "." for c in str(value))
    return text or "empty"


def _check_unique_names(runs: list[tuple[RunSpec, dict[str, Any]]]) -> None:
    """ConfigError (before anything runs) if two runs of a campaign have the same name."""
    seen: dict[str, int] = {}
    for i, (run, _) in enumerate(runs):
        if run.name in seen:
            raise ConfigError(
                f"campaign: runs {seen[run.name] + 1} and {i + 1} are both named '{run.name}' (their "
                "results would overwrite each other); rename a run or change a grid value"
            )
        seen[run.name] = i


def resume_key(
    run: RunSpec, scenario: dict[str, Any], backend: str, resolved: Any = None, calibration: str | None = None
) -> str:
    """The hash a finished run is reused under: the run's specification, its scenario as written, the
    backend, the toolbox version and the content hash of its code
    (:func:`~toolbox.experiments.provenance.code_fingerprint`) and, with ``resolved`` (a parsed
    :class:`~toolbox.experiments.scenario.Scenario`), the content of the robot and controller configs
    it names (after the overrides) and of the region files they name, so that editing a config file,
    a region file or the code redoes the runs that use it; with ``calibration`` (its
    :func:`calibration_key`), the content of the calibration's controller too."""
    from toolbox import __version__
    from toolbox.experiments.provenance import code_fingerprint, input_files_fingerprint

    blob: dict[str, Any] = {
        "run": run.model_dump(mode="json"),
        "scenario": scenario,
        "backend": backend,
        "toolbox": __version__,
        "code": code_fingerprint(),  # any edit of the package's files, not only a new version string
    }
    if calibration is not None:
        blob["calibration"] = calibration
    if resolved is not None:
        blob["robot_config"] = resolved.robot_config.model_dump(mode="json")
        blob["controller_config"] = resolved.controller_config.model_dump(mode="json")
        blob["files"] = input_files_fingerprint(resolved)  # region files the configs name
    text = json.dumps(blob, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def finished_summary(summary_path: Path, key: str, name: str) -> dict[str, Any] | None:
    """The summary of a finished run at ``summary_path`` if it is valid and has resume key ``key``;
    None (the run is redone) if it is missing, unreadable, not UTF-8, not JSON, not an object, of
    another run or of another key."""
    try:
        old = json.loads(summary_path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(old, dict) or old.get("spec_hash") != key or old.get("run") != name:
        return None
    return old


# Keys of a scenario that do not change what a calibration measures (the controller is keyed by content).
_NOT_CALIBRATION = ("name", "description", "controller", "controller_overrides", "campaign")


def calibration_scenario(data: dict[str, Any], cal: CalibrateSpec) -> dict[str, Any]:
    """The scenario data the force search of ``cal`` runs: ``data`` itself, or with ``cal.controller``
    (and ``cal.controller_overrides``, not the run's) as its controller."""
    if cal.controller is None:
        return data
    d = copy.deepcopy(data)
    d["controller"] = cal.controller
    d["controller_overrides"] = copy.deepcopy(cal.controller_overrides)
    return d


def resolve_calibration(run: RunSpec, data: dict[str, Any], path: Path) -> Any:
    """The parsed scenario of run ``run``'s calibration (its controller loaded and validated), or None
    without one; one-line :class:`ConfigError` naming the run and ``calibrate.controller``."""
    from toolbox.experiments.scenario import parse_scenario

    cal = run.calibrate
    if cal is None:
        return None
    if cal.controller is not None and not (path.parent / cal.controller).resolve().is_file():
        raise ConfigError(
            f"campaign run '{run.name}': calibrate.controller: config file not found: "
            f"{(path.parent / cal.controller).resolve()} (a path relative to the scenario file)"
        )
    try:
        return parse_scenario(calibration_scenario(data, cal), path)
    except ConfigError as exc:
        raise ConfigError(f"campaign run '{run.name}': calibrate: {exc}") from None


def calibration_key(cal: CalibrateSpec, data: dict[str, Any], backend: str, resolved: Any) -> str:
    """The hash a calibration is kept under: the search ``cal``, the run's scenario without its name and
    controller, the backend, the toolbox version, the content of the robot config and of what the search
    depends on in the controller (``resolved``: :func:`resolve_calibration`): the whole config closed
    loop, the control period open loop. Runs (variants) with equal keys share one calibration."""
    from toolbox import __version__

    ctrl = resolved.controller_config
    scenario = {k: v for k, v in data.items() if k not in _NOT_CALIBRATION}
    scenario["duration"] = _trial_duration(data)  # what the trials simulate
    blob = {
        "calibrate": cal.model_dump(mode="json", exclude={"controller", "controller_overrides"}),
        "scenario": scenario,
        "backend": backend,
        "toolbox": __version__,
        "robot_config": resolved.robot_config.model_dump(mode="json"),
        "controller": (
            {"resolve_period": ctrl.resolve_period}
            if cal.measure == "open_loop"
            else ctrl.model_dump(mode="json")
        ),
    }
    text = json.dumps(blob, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _trial_duration(data: dict[str, Any]) -> float:
    """How long each trial of a calibration simulates, s: until 0.06 s after the last push ends (at most
    the scenario's duration)."""
    pushes = data.get("pushes") or []
    if not pushes:
        raise ConfigError("calibrate needs a scenario with at least one push")
    end = max(float(p["start"]) + float(p["duration"]) for p in pushes)
    return min(float(data["duration"]), end + 0.06)


def finished_calibration(path: Path, key: str) -> dict[str, Any] | None:
    """The calibration kept at ``path`` if it is valid and has key ``key``, else None (redone)."""
    try:
        old = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(old, dict) or old.get("key") != key or not isinstance(old.get("force"), float | int):
        return None
    return old


# --------------------------------------------------------------------------------------------------
# Worker side (runs in the process pool)
# --------------------------------------------------------------------------------------------------


def calibrate_force(data: dict[str, Any], path: Path, cal: CalibrateSpec, backend: str) -> dict[str, Any]:
    """Bisection on the force magnitude of push ``cal.push`` until ψ̇_d is within the tolerance.

    ψ̇_d is measured as ``cal.measure`` says: closed loop with the run's controller or
    ``cal.controller`` (:func:`calibration_scenario`), each trial run only until shortly after the end
    of the pushes, a trial in which the robot falls or the supervisor gives up counting as too strong;
    or open loop (:func:`~toolbox.experiments.open_loop.open_loop_push`, controller off), a trial in
    which the robot falls before the push ends counting as too strong. Returns the force found (N),
    the achieved value, the number of trials, whether the tolerance was met, the measure and the
    calibration's controller (None: the run's own).
    """
    from toolbox.experiments.runner import run_scenario
    from toolbox.experiments.scenario import parse_scenario

    short = _trial_duration(data)
    cal_data = calibration_scenario(data, cal)

    def measure(force: float) -> float:
        """ψ̇_d with this force (rad/s); too strong (see above): +inf."""
        sc = parse_scenario(with_push_force(cal_data, cal.push, force, short), path)
        if cal.measure == "open_loop":
            from toolbox.experiments.open_loop import open_loop_push

            ol = open_loop_push(sc, backend, peak_window=0.0)
            return math.inf if ol["fell"] else float(ol["psi_dot_end"])
        s = run_scenario(sc, backend=backend, mpcs=mpcs_for(sc)).summary
        return math.inf if s["fell"] or s.get("supervisor_gave_up") else float(s["psi_dot_d"])

    info = {"measure": cal.measure, "controller": cal.controller}

    lo, hi = cal.force_min, cal.force_max
    v_lo, v_hi = measure(lo), measure(hi)
    trials = 2
    if not (v_lo <= cal.target <= v_hi):
        best = lo if abs(v_lo - cal.target) < abs(v_hi - cal.target) else hi
        return {
            "force": best,
            "achieved": v_lo if best == lo else v_hi,
            "trials": trials,
            "converged": False,
            **info,
        }
    force, value = lo, v_lo
    for _ in range(cal.max_iterations):
        force = 0.5 * (lo + hi)
        value = measure(force)
        trials += 1
        if abs(value - cal.target) <= cal.tolerance:
            break
        if value < cal.target:
            lo = force
        else:
            hi = force
    return {
        "force": force,
        "achieved": value,
        "trials": trials,
        "converged": abs(value - cal.target) <= cal.tolerance,
        **info,
    }


def execute_calibration(payload: dict[str, Any]) -> dict[str, Any]:
    """One calibration (worker entry): :func:`calibrate_force` of the payload, with its key."""
    cal = CalibrateSpec.model_validate(payload["calibrate"])
    result = calibrate_force(payload["scenario"], Path(payload["path"]), cal, payload["backend"])
    return {**result, "key": payload["key"]}


def execute_run(payload: dict[str, Any]) -> dict[str, Any]:
    """Calibrate (if asked), run, and write one run's results; returns its summary (worker entry)."""
    from toolbox.experiments.runner import run_scenario, write_results
    from toolbox.experiments.scenario import parse_scenario

    run = RunSpec.model_validate(payload["run"])
    if run.recovery is not None:
        from toolbox.experiments.recovery_map import execute_cell

        return execute_cell(payload, run.recovery)
    data, path, backend = payload["scenario"], Path(payload["path"]), payload["backend"]
    calibration = payload.get("calibration")
    if run.calibrate is not None:
        if calibration is None:
            calibration = calibrate_force(data, path, run.calibrate, backend)
        data = with_push_force(data, run.calibrate.push, calibration["force"], None)
    scenario = parse_scenario(data, path)
    result = run_scenario(scenario, backend=backend, mpcs=mpcs_for(scenario))
    result.summary["run"] = run.name
    result.summary["spec_hash"] = payload["hash"]
    result.summary["calibration"] = calibration
    result.summary["push_force"] = [list(p["force"]) for p in data.get("pushes", [])]
    result.summary["paper"] = dict(run.paper)
    if run.sampled is not None:
        result.summary["sampled"] = run.sampled
        result.summary["seed"] = run.seed
    if run.open_loop:
        from toolbox.experiments.open_loop import open_loop_push

        result.summary["open_loop"] = open_loop_push(scenario, backend)
        result.summary["psi_dot_d_open_loop"] = result.summary["open_loop"]["psi_dot_end"]
    write_results(result, scenario, Path(payload["out"]), plots=payload.get("run_plots", True))
    return result.summary


def execute_run_recorded(payload: dict[str, Any]) -> dict[str, Any]:
    """:func:`execute_run`, with a fault recorded as the run's result instead of raised (worker entry).

    An exception inside the run (a solver crash, a non-finite force in a plant, a bug) writes the
    traceback to ``<run>/error.txt`` and a ``summary.json`` whose ``error`` is its one-line message and
    whose ``outcome`` is ``'error'``; the campaign goes on and its report counts the faults. The summary
    carries the run's resume key like any other, so a rerun reuses it (the same inputs and code fail the
    same way); changing a config or the code redoes it.

    An interrupt (SIGINT, Ctrl-C) is not a fault of the run: it stops the campaign. Native libraries may
    turn the ``KeyboardInterrupt`` raised inside them into another exception, or swallow it (a solver
    failure the fallback chain then handles), so the interrupt is noticed by a SIGINT handler of this
    call, not by the exception's type: an exception after it re-raises ``KeyboardInterrupt``, and a run
    that finished after it has its ``summary.json`` removed (it is redone on resume, never reused).
    """
    out = Path(payload["out"])
    marker = out / RUNNING_MARKER
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(f"{os.getpid()}\n")
    try:
        with SigintWatch() as sigint:
            try:
                summary = execute_run(payload)
            except Exception as exc:  # noqa: BLE001 -- recorded as the run's result, see the docstring
                if sigint.seen:
                    raise KeyboardInterrupt from exc
                import traceback

                return record_fault(payload, f"{type(exc).__name__}: {exc}", traceback.format_exc())
            if sigint.seen:
                (out / "summary.json").unlink(missing_ok=True)
                raise KeyboardInterrupt
            return summary
    finally:
        marker.unlink(missing_ok=True)


class SigintWatch:
    """Context manager: while active, SIGINT sets :attr:`seen` and raises ``KeyboardInterrupt`` (as
    Python's default handler does); the previous handler is restored on exit. Outside the main thread
    (a Dask worker's thread) no handler can be installed, and a process that ignores SIGINT (nohup, a
    background job) keeps ignoring it: :attr:`seen` stays ``False``."""

    def __init__(self) -> None:
        self.seen = False
        self._previous: Any = None
        self._installed = False

    def _handler(self, signum: int, frame: Any) -> None:
        self.seen = True
        raise KeyboardInterrupt

    def __enter__(self) -> SigintWatch:
        import signal
        import threading

        main = threading.current_thread() is threading.main_thread()
        if main and signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:  # an ignored SIGINT stays so
            self._previous = signal.signal(signal.SIGINT, self._handler)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        if self._installed:
            previous = self._previous
            signal.signal(signal.SIGINT, signal.default_int_handler if previous is None else previous)


def record_fault(payload: dict[str, Any], error: str, details: str) -> dict[str, Any]:
    """Write a faulted run's ``error.txt`` (``details``) and ``summary.json`` (``error``); its summary."""
    run = payload["run"]["name"]
    out = Path(payload["out"])
    out.mkdir(parents=True, exist_ok=True)
    line = " ".join(error.split()) or "unknown error"
    summary = {
        "run": run,
        "spec_hash": payload["hash"],
        "error": line,
        "outcome": "error",
        "recovered": False,
        "fell": None,
    }
    atomic.write_text(out / "error.txt", details if details.endswith("\n") else details + "\n")
    atomic.write_json(out / "summary.json", summary)  # last: the run is finished (with a fault)
    return summary


# --------------------------------------------------------------------------------------------------
# Driver side
# --------------------------------------------------------------------------------------------------


def resolve_runs(
    runs: list[tuple[RunSpec, dict[str, Any]]], path: Path, backend: str | None = None
) -> list[Any]:
    """Each run's :class:`~toolbox.experiments.scenario.Scenario` (configs loaded and validated);
    :class:`ConfigError` naming the run at the first invalid one (a grid value, an override)."""
    from toolbox.experiments.runner import scenario_plant_options
    from toolbox.experiments.scenario import parse_scenario

    resolved = []
    for run, data in runs:
        try:
            sc = parse_scenario(data, path)
            if backend is not None:
                scenario_plant_options(sc, backend)  # e.g. robot overrides the backend cannot take
            resolved.append(sc)
            if run.calibrate is not None:  # the push it searches exists and has a direction
                with_push_force(data, run.calibrate.push, run.calibrate.force_max, None)
        except ConfigError as exc:
            raise ConfigError(f"campaign run '{run.name}': {exc}") from None
    return resolved


def run_campaign(
    scenario_data: dict[str, Any],
    path: Path,
    spec: CampaignSpec,
    out_dir: Path,
    backend: str,
    progress: bool = True,
    workers: int | None = None,
    dask: str | None = None,
) -> list[dict[str, Any]]:
    """Run every run of the campaign (skipping finished ones), then write the campaign report.

    The calibrations the runs to do need are made first, each distinct one (:func:`calibration_key`)
    once, and kept in ``<out>/calibrations/``. Runs go to a local process pool of ``workers`` processes
    (default: the spec's, else the cores), or, with ``dask`` (or the spec's ``dask``) the address of a
    Dask scheduler, to that cluster.
    """
    runs = expand_runs(scenario_data, spec)  # run names unique, else ConfigError
    resolved = resolve_runs(runs, path, backend)  # every run validated before any starts
    cal_resolved = [resolve_calibration(run, data, path) for run, data in runs]
    payloads, done = [], {}
    cal_dir = out_dir / "calibrations"
    cal_jobs: dict[str, dict[str, Any]] = {}
    cal_done: dict[str, dict[str, Any]] = {}
    atomic.remove_stale_temporaries(out_dir)  # left by a killed campaign
    for (run, data), sc, cal_sc in zip(runs, resolved, cal_resolved, strict=True):
        ckey = None if run.calibrate is None else calibration_key(run.calibrate, data, backend, cal_sc)
        h = resume_key(run, data, backend, sc, ckey)
        run_out = out_dir / "runs" / run.name
        old = finished_summary(run_out / "summary.json", h, run.name)
        if old is not None:
            done[run.name] = {**old, "reused": True}
            continue
        if ckey is not None and ckey not in cal_done and ckey not in cal_jobs:
            kept = finished_calibration(cal_dir / f"{ckey}.json", ckey)
            if kept is not None:
                cal_done[ckey] = kept
            else:
                cal_jobs[ckey] = {
                    "calibrate": run.calibrate.model_dump(mode="json"),
                    "scenario": data,
                    "path": str(path),
                    "backend": backend,
                    "key": ckey,
                }
        payloads.append(
            {
                "run": run.model_dump(),
                "scenario": data,
                "path": str(path),
                "backend": backend,
                "hash": h,
                "out": str(run_out),
                "run_plots": spec.run_plots,
                "calibration_key": ckey,
            }
        )
    n_workers = workers or spec.workers or os.cpu_count() or 1
    address = dask or spec.dask
    _warm_mpcs(payloads, resolved, runs, n_workers, address)

    def store(c: dict[str, Any]) -> None:
        cal_done[c["key"]] = c
        atomic.write_json(cal_dir / f"{c['key']}.json", c)

    jobs = list(cal_jobs.values())
    _execute(execute_calibration, jobs, n_workers, address, store, progress, "calibrations")
    for p in payloads:
        if p["calibration_key"] is not None:
            p["calibration"] = cal_done[p["calibration_key"]]

    def record(s: dict[str, Any]) -> None:
        done[s["run"]] = s

    name = scenario_data.get("name", "campaign")
    _execute(execute_run_recorded, payloads, n_workers, address, record, progress, name, len(runs), len(done))
    summaries = [{"reused": False, **done[run.name]} for run, _ in runs if run.name in done]
    video_note = None
    if spec.report == "robustness":
        animate = _render_worst if backend == "pybullet" else _animate_worst
        (out_dir / WORST_VIDEO).unlink(missing_ok=True)  # a previous invocation's worst run
        video_note = animate(runs, resolved, summaries, backend, out_dir)
    write_campaign_report(summaries, spec, scenario_data, out_dir, source=path, note=video_note)
    return summaries


WORST_VIDEO = "worst.gif"


def _worst_run(summaries: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The worst run of a robustness campaign: the largest tilt ``psi_max`` (rad) among the runs not
    recovered, faults aside; None if every run recovered."""
    bad = [s for s in summaries if not s.get("recovered") and not s.get("error")]
    return max(bad, key=lambda s: s.get("psi_max") or 0.0) if bad else None


def _render_worst(runs, resolved, summaries: list[dict[str, Any]], backend: str, out: Path) -> str:
    """Re-run the worst run of a PyBullet robustness campaign (:func:`_worst_run`) with the plant's
    camera and write ``out/worst.gif`` (the robot itself, 3-D); the simulation is deterministic, so it
    is the run of the campaign. Returns the report's note."""
    from toolbox.experiments.runner import run_scenario
    from toolbox.reports.animation import write_frames

    worst = _worst_run(summaries)
    if worst is None:
        return "No run failed to recover: no worst-run animation."
    scenario = next(sc for (run, _), sc in zip(runs, resolved, strict=True) if run.name == worst["run"])
    fps = 12.5
    try:
        result = run_scenario(scenario, backend=backend, mpcs=mpcs_for(scenario), camera_fps=fps)
        write_frames(result.frames or [], out / WORST_VIDEO, fps)
    except Exception as exc:  # noqa: BLE001 -- the report says so; the campaign's results stand
        return f"The worst run ({worst['run']}) could not be animated: {type(exc).__name__}: {exc}"
    same = result.summary.get("psi_max") == worst.get("psi_max")
    return (
        f"Worst run **{worst['run']}** (ψ_max {worst.get('psi_max', 0):.3f} rad) animated in 3-D from "
        f"PyBullet's camera: [{WORST_VIDEO}]({WORST_VIDEO})"
        + ("" if same else " (the re-run differs from the campaign's run: the animation is indicative)")
        + "."
    )


def _animate_worst(runs, resolved, summaries: list[dict[str, Any]], backend: str, out: Path) -> str:
    """The 3-D animation of the worst run (:func:`_worst_run`) of a robustness campaign on a plant
    without a camera (the reduced plant), into ``out/worst.gif``: a kinematic replay of the run's own
    ``log.npz`` (re-run only when that log is missing) with PyBullet's robot posed from each logged
    state (base over b̄, tilted by ψ about the logged edge, hips placing the upper-body CoM at c̄ − b̄)
    and photographed by the PyBullet plant's camera, one frame every 0.04 s
    (:mod:`toolbox.plants.pybullet.replay`). The body is the plant's robot where PyBullet can take its
    overrides (masses, CoM heights, wheel positions), else the URDF's. Returns the report's note."""
    import numpy as np

    from toolbox.experiments.runner import _body_scaling, run_scenario
    from toolbox.model.robot import Robot
    from toolbox.plants.pybullet.replay import REPLAY_PERIOD, replay_frames
    from toolbox.reports.animation import write_frames

    worst = _worst_run(summaries)
    if worst is None:
        return "No run failed to recover: no worst-run animation."
    scenario = next(sc for (run, _), sc in zip(runs, resolved, strict=True) if run.name == worst["run"])
    log_path = out / "runs" / worst["run"] / "log.npz"
    body = "the plant's robot"
    try:
        if log_path.is_file():
            with np.load(log_path) as npz:
                log = {k: npz[k] for k in npz.files}
            source = "its log"
        else:
            log = run_scenario(scenario, backend=backend, mpcs=mpcs_for(scenario)).log
            source = "a re-run (its log was missing)"
        config = None
        if scenario.plant_robot_config is not None:
            try:
                config = _body_scaling(scenario, {})["config"]
            except (ConfigError, ValueError):
                body = "the URDF's robot (the plant's overrides are beyond the PyBullet body's)"
        frames = replay_frames(log, Robot(scenario.simulated_robot_config), config, REPLAY_PERIOD)
        write_frames(frames, out / WORST_VIDEO, 1.0 / REPLAY_PERIOD)
    except Exception as exc:  # noqa: BLE001 -- the report says so; the campaign's results stand
        return f"The worst run ({worst['run']}) could not be animated: {type(exc).__name__}: {exc}"
    return (
        f"Worst run **{worst['run']}** (ψ_max {worst.get('psi_max', 0):.3f} rad) animated in 3-D from "
        f"PyBullet's camera, {body} posed from {source} (a kinematic replay of the {backend} plant's "
        f"run: base, tilt about the logged edge, hips): [{WORST_VIDEO}]({WORST_VIDEO})."
    )


RUNNING_MARKER = ".running"
"""A run folder's marker while a worker runs it (removed at its end): after a worker process died,
it tells the runs that had started (suspects) from those that were only queued."""


def _warm_mpcs(payloads: list[dict[str, Any]], resolved, runs, n_workers: int, address: str | None) -> None:
    """Condense the MPCs of every configuration the payloads run, in this process, before a local pool
    of forked workers starts: the workers inherit them (copy-on-write), so the set-up is paid once per
    configuration instead of once per worker. Nothing to do for one worker (it runs here), on Dask, or
    where workers are spawned (they would not inherit). A configuration whose MPCs cannot be built
    (an exception) is left to its runs: each then fails in its worker and is recorded as a fault, as
    without this warm-up, instead of the exception stopping the campaign here."""
    import multiprocessing

    if n_workers < 2 or address is not None or len(payloads) < 2:
        return
    if multiprocessing.get_start_method(allow_none=True) not in (None, "fork"):
        return
    if multiprocessing.get_start_method() != "fork":
        return
    todo = {p["run"]["name"] for p in payloads}
    for (run, _), sc in zip(runs, resolved, strict=True):
        if run.name in todo and run.recovery is None:
            try:
                mpcs_for(sc)  # cached by configuration: one build per distinct robot and controller
            except Exception:  # noqa: BLE001 -- the runs' own builds fail again and record it as a fault
                continue


def _execute(
    fn: Any,
    payloads: list[dict[str, Any]],
    n_workers: int,
    address: str | None,
    on_result: Any,
    progress: bool,
    desc: str,
    total: int | None = None,
    initial: int = 0,
) -> None:
    """``on_result(fn(p))`` for every payload: on the Dask scheduler at ``address``, else on a process
    pool of ``n_workers`` (one process: in this one), with a progress bar of ``total`` items of which
    ``initial`` are already done."""
    if not payloads:
        return
    n_workers = max(1, min(n_workers, len(payloads)))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total or len(payloads), initial=initial, desc=desc, unit="run")
    try:
        if address is not None:
            results: Any = _run_on_dask(address, payloads, fn)
        elif n_workers == 1:
            results = (fn(p) for p in payloads)
        else:
            results = _run_on_pool(n_workers, payloads, fn)
        for r in results:
            on_result(r)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()


def _run_on_pool(n_workers: int, payloads: list[dict[str, Any]], fn: Any):
    """Run ``fn`` on the payloads on a local process pool; yield the results as they finish.

    A worker process that dies (killed, out of memory, a crash in native code) breaks the pool: every
    payload not finished fails with it. For runs (payloads with an ``out`` folder), the ones that had
    not started go to a fresh pool; the ones that had (their folder holds :data:`RUNNING_MARKER`) are
    rerun one at a time, each alone in its own process, and a run whose process dies alone is recorded
    as a fault (:func:`record_fault`): one bad run cannot stop the campaign, and no other run is blamed
    for it. Other payloads (calibrations) re-raise the broken pool.
    """
    from concurrent.futures.process import BrokenProcessPool

    todo = list(payloads)
    while todo:
        queued: list[dict[str, Any]] = []
        suspects: list[dict[str, Any]] = []
        with ProcessPoolExecutor(max_workers=min(n_workers, len(todo))) as pool:
            pending = {pool.submit(fn, p): p for p in todo}
            while pending:
                finished, _ = wait(set(pending), return_when=FIRST_COMPLETED)
                for fut in finished:
                    p = pending.pop(fut)
                    try:
                        yield fut.result()
                    except BrokenProcessPool:
                        if "out" not in p:
                            raise
                        started = (Path(p["out"]) / RUNNING_MARKER).exists()
                        (suspects if started else queued).append(p)
        for p in suspects:
            with ProcessPoolExecutor(max_workers=1) as alone:
                try:
                    yield alone.submit(fn, p).result()
                except BrokenProcessPool:
                    (Path(p["out"]) / RUNNING_MARKER).unlink(missing_ok=True)
                    yield record_fault(
                        p,
                        "the worker process died while running this run alone",
                        "The process running this run exited abnormally (killed, out of memory, or a "
                        "crash in native code), also when it ran alone.\n",
                    )
        todo = queued


def _run_on_dask(address: str, payloads: list[dict[str, Any]], fn: Any = None):
    """Submit ``fn`` (default :func:`execute_run_recorded`) on the payloads to the Dask scheduler at
    ``address``; yield the results as they finish."""
    fn = fn or execute_run_recorded
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ToolboxError("--dask needs the 'distributed' package: pip install 'toolbox[dask]'") from None
    try:
        client = Client(address, timeout="10s")
    except OSError as exc:
        raise ToolboxError(f"--dask {address}: cannot reach the scheduler ({exc})") from None
    try:
        futures = [client.submit(fn, p, pure=False) for p in payloads]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()


def write_campaign_report(
    summaries: list[dict[str, Any]],
    spec: CampaignSpec,
    scenario: dict,
    out: Path,
    source: Path | None = None,
    note: str | None = None,
) -> None:
    """``results.json``, ``report.md`` and ``report.png`` of a campaign."""
    from toolbox.reports.campaign_report import fig8_report, table_report

    out.mkdir(parents=True, exist_ok=True)
    atomic.write_json(out / "results.json", summaries)
    faults = [s for s in summaries if s.get("error")]
    summaries = [s for s in summaries if not s.get("error")]
    if spec.report == "recovery_map":
        from toolbox.experiments.recovery_map import write_report

        write_report(summaries, scenario, out)
        if faults:
            atomic.write_text(out / "faults.md", _fault_note(faults, len(summaries) + len(faults)))
        return
    if spec.report == "robustness":
        from toolbox.reports.html import markdown_html
        from toolbox.reports.robustness_report import robustness_report

        md, figs = robustness_report(summaries + faults, scenario, source=str(source or "FILE"))
        md += ("\n" + note + "\n" if note else "") + _reuse_note(summaries + faults)
        for name, data in figs.items():
            atomic.write_bytes(out / name, data)
        atomic.write_text(out / "report.md", md)
        atomic.write_text(out / "report.html", markdown_html(md, figs))
        return
    if spec.report == "fig8":
        md, png = fig8_report(summaries, scenario)
    elif spec.report == "comparison":
        from toolbox.reports.campaign_report import comparison_report

        md, png = comparison_report(summaries, scenario)
    else:
        md, png = table_report(summaries, scenario)
    md += _fault_note(faults, len(summaries) + len(faults)) + _non_finite_note(summaries)
    md += _reuse_note(summaries + faults)
    atomic.write_bytes(out / "report.png", png)
    atomic.write_text(out / "report.md", md)


def _fault_note(faults: list[dict[str, Any]], total: int) -> str:
    """The report's section on the runs that ended in a fault (an exception), or '' if none did."""
    if not faults:
        return ""
    lines = [
        "",
        f"## Faults: {len(faults)} of {total} runs ended in an error (not counted above)",
        "",
        "| run | error |",
        "| --- | --- |",
    ]
    for s in faults:
        lines.append(f"| {s['run']} | {s['error'].replace('|', '/')} |")
    lines += ["", "Each faulted run's traceback is in `runs/<run>/error.txt`.", ""]
    return "\n".join(lines)


def _non_finite_note(summaries: list[dict[str, Any]]) -> str:
    """The report's line on runs that sent non-finite commands (a fault of their own), or ''."""
    bad = [s for s in summaries if s.get("non_finite_commands")]
    if not bad:
        return ""
    names = ", ".join(f"`{s['run']}` ({s['non_finite_commands']} steps)" for s in bad)
    return f"\n**Non-finite commands** in {len(bad)} of {len(summaries)} runs (never recovered): {names}.\n"


def _reuse_note(summaries: list[dict[str, Any]]) -> str:
    """The report's note of which runs were reused from a previous invocation (same resume key)."""
    reused = [s["run"] for s in summaries if s.get("reused")]
    if not reused:
        return f"\nAll {len(summaries)} runs were run by this invocation.\n"
    names = ", ".join(f"`{n}`" for n in reused)
    return (
        f"\n{len(reused)} of {len(summaries)} runs reused from a previous invocation (same resume key: run, "
        f"scenario, resolved robot and controller configs, backend, toolbox version and code): {names}.\n"
    )


__all__ = [
    "CALIBRATION_QUANTITIES",
    "CalibrateSpec",
    "CampaignSpec",
    "RunSpec",
    "ToolboxError",
    "expand_runs",
    "load_campaign_spec",
    "run_campaign",
]
