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

Each finished run is written at once to ``<out>/runs/<run name>/`` (summary, log, plots; the summary
last, with a hash of the run's specification). Re-running the campaign skips the runs whose summary
exists with the same hash, so an interrupted campaign resumes without redoing finished runs.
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
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from toolbox import atomic
from toolbox.exceptions import ConfigError, ToolboxError

CALIBRATION_QUANTITIES = ("psi_dot_d",)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CalibrateSpec(_Strict):
    """Find the magnitude of one push's force that gives a target end-of-push tilt rate (bisection).

    The direction of the force is kept; the magnitude is searched in [force_min, force_max] N.
    """

    quantity: Literal["psi_dot_d"] = Field(default="psi_dot_d", description="Quantity to match.")
    target: float = Field(gt=0.0, le=10.0, description="Target value (rad/s for psi_dot_d).")
    push: int = Field(default=0, ge=0, description="Index of the push whose force is searched.")
    force_min: float = Field(default=1.0, gt=0.0, description="Lower end of the search, N.")
    force_max: float = Field(default=600.0, gt=0.0, description="Upper end of the search, N.")
    tolerance: float = Field(default=0.01, gt=0.0, description="Accepted |error| of the quantity.")
    max_iterations: int = Field(default=30, ge=1, le=100, description="Bisection steps at most.")

    @model_validator(mode="after")
    def _range(self) -> CalibrateSpec:
        if self.force_min >= self.force_max:
            raise ValueError(f"force_min = {self.force_min} N must be < force_max = {self.force_max} N")
        return self


class RunSpec(_Strict):
    """One run of a campaign."""

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$", description="Run name (a folder name).")
    overrides: dict[str, Any] = Field(default_factory=dict, description="Deep-merged into the scenario.")
    calibrate: CalibrateSpec | None = Field(default=None, description="Force calibration before the run.")
    paper: dict[str, float | None] = Field(default_factory=dict, description="Reference numbers for reports.")


class CampaignSpec(_Strict):
    """The ``campaign`` section of a scenario file."""

    runs: list[RunSpec] = Field(default_factory=list)
    grid: dict[str, list[Any]] = Field(default_factory=dict, description="Dotted path → values.")
    workers: int | None = Field(default=None, ge=1, le=256, description="Processes (default: cores).")
    dask: str | None = Field(
        default=None,
        description="Address of a Dask distributed scheduler (e.g. 'tcp://host:8786'): the runs go to that "
        "cluster instead of the local process pool (needs the 'distributed' package: pip install "
        "'toolbox[dask]'); the workers must see the scenario's config files and the output folder.",
    )
    variants: dict[str, dict[str, Any]] = Field(
        default_factory=dict,
        description="Controller (or any) variants: every run is made once per variant, its overrides "
        "deep-merged last (e.g. {linear: {}, baseline: {controller_overrides: {supervisor: "
        "{enabled: false}}}}).",
    )
    report: Literal["table", "fig8", "comparison"] = Field(default="table")

    @model_validator(mode="after")
    def _not_empty(self) -> CampaignSpec:
        if not self.runs and not self.grid:
            raise ValueError("campaign needs 'runs' or 'grid'")
        for path, values in self.grid.items():
            if not values:
                raise ValueError(f"campaign.grid.{path} must list at least one value")
        names = [r.name for r in self.runs]
        if len(set(names)) != len(names):
            raise ValueError("campaign.runs names must be unique")
        return self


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
    if spec.variants:
        expanded = []
        for vname, overrides in spec.variants.items():
            if not vname.replace("_", "").replace("-", "").isalnum():
                raise ConfigError(f"campaign.variants: name {vname!r} must be letters, digits, '_' or '-'")
            for run, d in out:
                dv = deep_merge(d, overrides)
                dv["name"] = f"{run.name}__{vname}"
                expanded.append((run.model_copy(update={"name": dv["name"]}), dv))
        out = expanded
    return out


def variant_of(run_name: str) -> str | None:
    """The variant a run name belongs to (``<run>__<variant>``), or None."""
    return run_name.rsplit("__", 1)[1] if "__" in run_name else None


def _label(path: str, value: Any) -> str:
    text = json.dumps(value, separators=(",", ":"))
    text = "".join(c if c.isalnum() or c in ".-" else "-" for c in text).strip("-")
    return f"{path.split('.')[-1]}{text}"


def _hash(run: RunSpec, scenario: dict[str, Any], backend: str) -> str:
    blob = json.dumps({"run": run.model_dump(), "scenario": scenario, "backend": backend}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------------------
# Worker side (runs in the process pool)
# --------------------------------------------------------------------------------------------------

_MPC_CACHE: dict[str, Any] = {}  # per worker process: MPCs condensed once per configuration


def mpcs_for(scenario, backend_mpc: str | None = None):
    """The MPCs of a scenario's robot and controller config, condensed once per process and config."""
    from toolbox.control.controller import build_mpcs
    from toolbox.model.robot import Robot

    key = scenario.robot_config.model_dump_json() + scenario.controller_config.model_dump_json()
    if key not in _MPC_CACHE:
        _MPC_CACHE[key] = build_mpcs(Robot(scenario.robot_config), scenario.controller_config, backend_mpc)
    return _MPC_CACHE[key]


def _with_force(data: dict[str, Any], push: int, magnitude: float, duration: float | None) -> dict[str, Any]:
    d = copy.deepcopy(data)
    pushes = d.get("pushes") or []
    if push >= len(pushes):
        raise ConfigError(f"calibrate.push = {push}: the scenario has {len(pushes)} push(es)")
    f = [float(v) for v in pushes[push]["force"]]
    norm = math.sqrt(sum(v * v for v in f))
    if norm == 0.0:
        raise ConfigError(f"calibrate.push = {push}: the push force must give a direction (non-zero)")
    pushes[push]["force"] = [v / norm * magnitude for v in f]
    if duration is not None:
        d["duration"] = duration
    return d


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
        sc = parse_scenario(_with_force(data, cal.push, force, short), path)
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
    data, path, backend = payload["scenario"], Path(payload["path"]), payload["backend"]
    calibration = None
    if run.calibrate is not None:
        calibration = calibrate_force(data, path, run.calibrate, backend)
        data = _with_force(data, run.calibrate.push, calibration["force"], None)
    scenario = parse_scenario(data, path)
    result = run_scenario(scenario, backend=backend, mpcs=mpcs_for(scenario))
    result.summary["run"] = run.name
    result.summary["spec_hash"] = payload["hash"]
    result.summary["calibration"] = calibration
    result.summary["push_force"] = [list(p["force"]) for p in data.get("pushes", [])]
    result.summary["paper"] = dict(run.paper)
    write_results(result, scenario, Path(payload["out"]))
    return result.summary


# --------------------------------------------------------------------------------------------------
# Driver side
# --------------------------------------------------------------------------------------------------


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
    from toolbox.experiments.scenario import parse_scenario

    runs = expand_runs(scenario_data, spec)
    payloads, done = [], {}
    for run, data in runs:
        parse_scenario(data, path)  # validate every run before starting any (one-line errors)
        h = _hash(run, data, backend)
        run_out = out_dir / "runs" / run.name
        summary_path = run_out / "summary.json"
        if summary_path.is_file():
            try:
                old = json.loads(summary_path.read_text())
            except json.JSONDecodeError:
                old = {}
            if old.get("spec_hash") == h:
                done[run.name] = old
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
    summaries = [done[run.name] for run, _ in runs if run.name in done]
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
    if spec.report == "fig8":
        md, png = fig8_report(summaries, scenario)
    elif spec.report == "comparison":
        from toolbox.reports.campaign_report import comparison_report

        md, png = comparison_report(summaries, scenario)
    else:
        md, png = table_report(summaries, scenario)
    atomic.write_bytes(out / "report.png", png)
    atomic.write_text(out / "report.md", md)


def load_campaign_spec(data: dict[str, Any], source: str) -> CampaignSpec:
    from pydantic import ValidationError

    from toolbox.model.config import _format_validation_error

    try:
        return CampaignSpec.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_validation_error(f"{source}: campaign", err)) from None


__all__ = ["CampaignSpec", "RunSpec", "CalibrateSpec", "run_campaign", "expand_runs", "ToolboxError"]
