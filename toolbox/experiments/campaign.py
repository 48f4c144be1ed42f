"""Campaigns: many runs of one scenario, on a process pool, resumable, with a report.

A scenario file becomes a campaign when it has a ``campaign`` section::

    campaign:
      workers: null                 # processes (default: the machine's cores)
      report: fig8                  # 'table' (generic) or 'fig8' (side by side with the paper)
      runs:                         # explicit runs, each deep-merged into the scenario
        - name: weak_1
          overrides: {pushes: [{force: [1, 0, 0], height: 0.9, start: 0.2, duration: 0.2}]}
          calibrate: {target: 0.30}  # bisection on the force of push 0 to reach psi_dot_d = 0.30 rad/s
          paper: {psi_dot_d: 0.30, t_d: 0.2, l_r: 0.0, b_dot_max: 0.0, psi_max: 0.06, psi_dot_impact: 0.38}
      grid:                         # or/and a Cartesian product of values at dotted paths
        pushes.0.force: [[40, 0, 0], [60, 0, 0]]
        pushes.0.duration: [0.2, 0.4]
      open_loop: false              # true: every run also measures its push with the controller off
      recovery_map: null            # or the cells of a recovery map (report: recovery_map), see
                                    # toolbox.experiments.recovery_map

Each finished run is written at once to ``<out>/runs/<run name>/`` (summary, log, plots; the summary
last, with the run's resume key, :func:`resume_key`). Re-running the campaign reuses the runs whose
summary is valid and has the same key, so an interrupted campaign resumes without redoing finished
runs; the key covers the run, the scenario, the content of the robot and controller configs (after
overrides) and of the region files they name, the backend, the toolbox version and a hash of its code,
so an edited config or code redoes the runs. The report says
which runs were reused (``reused`` in ``results.json``). Run names are unique (a grid value -90
is ``m90``), and a campaign whose names would still collide is refused before anything runs.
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


def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``data[path]`` for a dotted ``path`` whose integer parts index lists ('pushes.0.force')."""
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
                raise ConfigError(f"campaign.grid path '{path}': no list element '{key}'") from None
        elif isinstance(node, dict):
            if last:
                node[key] = value
            else:
                if key not in node:
                    node[key] = {}
                node = node[key]
        else:
            raise ConfigError(f"campaign.grid path '{path}': '{key}' is not inside a mapping or list")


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


def resume_key(run: RunSpec, scenario: dict[str, Any], backend: str, resolved: Any = None) -> str:
    """The hash a finished run is reused under: the run's specification, its scenario as written, the
    backend, the toolbox version and the content hash of its code
    (:func:`~toolbox.experiments.provenance.code_fingerprint`) and, with ``resolved`` (a parsed
    :class:`~toolbox.experiments.scenario.Scenario`), the content of the robot and controller configs
    it names (after the overrides) and of the region files they name, so that editing a config file,
    a region file or the code redoes the runs that use it."""
    from toolbox import __version__
    from toolbox.experiments.provenance import code_fingerprint, input_files_fingerprint

    blob: dict[str, Any] = {
        "run": run.model_dump(mode="json"),
        "scenario": scenario,
        "backend": backend,
        "toolbox": __version__,
        "code": code_fingerprint(),  # any edit of the package's files, not only a new version string
    }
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


# --------------------------------------------------------------------------------------------------
# Worker side (runs in the process pool)
# --------------------------------------------------------------------------------------------------



def calibrate_force(data: dict[str, Any], path: Path, cal: CalibrateSpec, backend: str) -> dict[str, Any]:
    """Bisection on the force magnitude of push ``cal.push`` until ψ̇_d is within the tolerance.

    Each trial runs only until shortly after the end of the pushes; a trial in which the robot falls
    counts as too strong. Returns the force found, the achieved value, the number of trials and
    whether the tolerance was met.
    """
    from toolbox.experiments.runner import run_scenario
    from toolbox.experiments.scenario import parse_scenario

    pushes = data.get("pushes") or []
    if not pushes:
        raise ConfigError("calibrate needs a scenario with at least one push")
    end = max(p["start"] + p["duration"] for p in pushes)
    short = min(float(data["duration"]), end + 0.06)

    def measure(force: float) -> float:
        """ψ̇_d with this force; a robot that falls, or whose supervisor gives up, before the push ends
        counts as too strong (+inf)."""
        sc = parse_scenario(with_push_force(data, cal.push, force, short), path)
        s = run_scenario(sc, backend=backend, mpcs=mpcs_for(sc)).summary
        return math.inf if s["fell"] or s.get("supervisor_gave_up") else float(s["psi_dot_d"])

    lo, hi = cal.force_min, cal.force_max
    v_lo, v_hi = measure(lo), measure(hi)
    trials = 2
    if not (v_lo <= cal.target <= v_hi):
        best = lo if abs(v_lo - cal.target) < abs(v_hi - cal.target) else hi
        return {"force": best, "achieved": v_lo if best == lo else v_hi, "trials": trials, "converged": False}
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
    }


def execute_run(payload: dict[str, Any]) -> dict[str, Any]:
    """Calibrate (if asked), run, and write one run's results; returns its summary (worker entry)."""
    from toolbox.experiments.runner import run_scenario, write_results
    from toolbox.experiments.scenario import parse_scenario

    run = RunSpec.model_validate(payload["run"])
    if run.recovery is not None:
        from toolbox.experiments.recovery_map import execute_cell

        return execute_cell(payload, run.recovery)
    data, path, backend = payload["scenario"], Path(payload["path"]), payload["backend"]
    calibration = None
    if run.calibrate is not None:
        calibration = calibrate_force(data, path, run.calibrate, backend)
        data = with_push_force(data, run.calibrate.push, calibration["force"], None)
    scenario = parse_scenario(data, path)
    result = run_scenario(scenario, backend=backend, mpcs=mpcs_for(scenario))
    result.summary["run"] = run.name
    result.summary["spec_hash"] = payload["hash"]
    result.summary["calibration"] = calibration
    result.summary["push_force"] = [list(p["force"]) for p in data.get("pushes", [])]
    result.summary["paper"] = dict(run.paper)
    if run.open_loop:
        from toolbox.experiments.open_loop import open_loop_push

        result.summary["open_loop"] = open_loop_push(scenario, backend)
        result.summary["psi_dot_d_open_loop"] = result.summary["open_loop"]["psi_dot_end"]
    write_results(result, scenario, Path(payload["out"]))
    return result.summary


# --------------------------------------------------------------------------------------------------
# Driver side
# --------------------------------------------------------------------------------------------------


def resolve_runs(runs: list[tuple[RunSpec, dict[str, Any]]], path: Path) -> list[Any]:
    """Each run's :class:`~toolbox.experiments.scenario.Scenario` (configs loaded and validated);
    :class:`ConfigError` naming the run at the first invalid one (a grid value, an override)."""
    from toolbox.experiments.scenario import parse_scenario

    resolved = []
    for run, data in runs:
        try:
            resolved.append(parse_scenario(data, path))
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

    Runs go to a local process pool of ``workers`` processes (default: the spec's, else the cores),
    or, with ``dask`` (or the spec's ``dask``) the address of a Dask scheduler, to that cluster.
    """
    runs = expand_runs(scenario_data, spec)  # run names unique, else ConfigError
    resolved = resolve_runs(runs, path)  # every run validated before any starts
    payloads, done = [], {}
    atomic.remove_stale_temporaries(out_dir)  # left by a killed campaign
    for (run, data), sc in zip(runs, resolved, strict=True):
        h = resume_key(run, data, backend, sc)
        run_out = out_dir / "runs" / run.name
        old = finished_summary(run_out / "summary.json", h, run.name)
        if old is not None:
            done[run.name] = {**old, "reused": True}
            continue
        payloads.append(
            {
                "run": run.model_dump(),
                "scenario": data,
                "path": str(path),
                "backend": backend,
                "hash": h,
                "out": str(run_out),
            }
        )
    n_workers = workers or spec.workers or os.cpu_count() or 1
    n_workers = max(1, min(n_workers, len(payloads))) if payloads else 1
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=len(done), desc=scenario_data.get("name", "campaign"), unit="run")
    address = dask or spec.dask
    try:
        if address is not None and payloads:
            for s in _run_on_dask(address, payloads):
                done[s["run"]] = s
                if bar is not None:
                    bar.update(1)
        elif n_workers == 1:
            for p in payloads:
                s = execute_run(p)
                done[s["run"]] = s
                if bar is not None:
                    bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=n_workers) as pool:
                pending = {pool.submit(execute_run, p) for p in payloads}
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        s = fut.result()
                        done[s["run"]] = s
                        if bar is not None:
                            bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    summaries = [{"reused": False, **done[run.name]} for run, _ in runs if run.name in done]
    write_campaign_report(summaries, spec, scenario_data, out_dir)
    return summaries


def _run_on_dask(address: str, payloads: list[dict[str, Any]]):
    """Submit the runs to the Dask scheduler at ``address``; yield their summaries as they finish."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ToolboxError("--dask needs the 'distributed' package: pip install 'toolbox[dask]'") from None
    try:
        client = Client(address, timeout="10s")
    except OSError as exc:
        raise ToolboxError(f"--dask {address}: cannot reach the scheduler ({exc})") from None
    try:
        futures = [client.submit(execute_run, p, pure=False) for p in payloads]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()


def write_campaign_report(
    summaries: list[dict[str, Any]], spec: CampaignSpec, scenario: dict, out: Path
) -> None:
    """``results.json``, ``report.md`` and ``report.png`` of a campaign."""
    from toolbox.reports.campaign_report import fig8_report, table_report

    out.mkdir(parents=True, exist_ok=True)
    atomic.write_json(out / "results.json", summaries)
    if spec.report == "recovery_map":
        from toolbox.experiments.recovery_map import write_report

        write_report(summaries, scenario, out)
        return
    if spec.report == "fig8":
        md, png = fig8_report(summaries, scenario)
    elif spec.report == "comparison":
        from toolbox.reports.campaign_report import comparison_report

        md, png = comparison_report(summaries, scenario)
    else:
        md, png = table_report(summaries, scenario)
    md += _reuse_note(summaries)
    atomic.write_bytes(out / "report.png", png)
    atomic.write_text(out / "report.md", md)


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
