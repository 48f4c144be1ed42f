"""Recovery maps: the largest push each controller recovers, and how close that is to the physical limit.

A campaign with a ``recovery_map`` section (see :class:`RecoveryMapSpec`) makes one run per **cell**
(push duration × push direction × initial speed, once per campaign variant). A cell's run:

1. finds, by a bracket search and a bisection on the force magnitude (:func:`largest_recovered`),
   the largest constant push the closed loop recovers (``recovered`` of the runner's summary); the
   bracket search checks forces above the first failure and reports a **non-monotonic** outcome
   instead of assuming it away;
2. measures that push **open loop** (:func:`toolbox.experiments.open_loop.open_loop_push`: the same
   push with the controller off, the actuators holding the pre-push command), so that every
   controller is judged on the same push-end state, and records the peak of ψ̇ shortly after;
3. divides the open-loop tilt rate at the push end by the viability limit at that push-end state
   (:func:`recovery_ratio`: the largest recoverable ψ̇ at the push-end ψ with the push-end base and
   upper-body motion, from :mod:`toolbox.viability`, the exact two-mass model with the configured
   limits): the **recovery ratio** (1 = the controller recovers everything the robot could). For
   long pushes the controller acts during the push, so the open-loop push-end state can lie beyond
   the viable region and the ratio exceed 1 (the report says so): it is the yardstick of short pushes
   (the report's "short-push ratio");
4. computes the push-inclusive limit F_lim of the cell's push (:func:`cell_push_limit`,
   :mod:`toolbox.viability.push`: the largest push of that shape some admissible control survives from
   the same start; one solve per push shape, cached in ``<out>/push_limits/``) and the **force ratio**
   F* / F_lim, valid for every duration (``recovery_map.push_limit: false`` skips it);
5. writes the recovered run at the largest force to ``<out>/runs/<cell>__<variant>/`` (summary with a
   ``recovery_map`` entry, log, plots); resume and the process pool are the campaign's.

Scenario file::

    campaign:
      report: recovery_map
      variants: {paper: {}, nonlinear: {controller: ../configs/controllers/paper_nonlinear.yaml}}
      recovery_map:
        durations: [0.05, 0.2, 0.5]       # s
        directions: [behind, side, diagonal]
        speeds: [0.0, 0.5]                # m/s, forward, initial and reference velocity
        search: {tolerance: 5.0, relative_tolerance: 0.02}
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolbox.exceptions import ConfigError
from toolbox.experiments.recovery_map_spec import (  # noqa: F401  (the map's specs, re-exported)
    DIRECTIONS,
    CellSpec,
    DirectionName,
    RecoveryMapSpec,
    SearchSpec,
)


def cells(spec: RecoveryMapSpec, yaw: float = 0.0) -> list[tuple[str, dict[str, Any], CellSpec]]:
    """(run name, scenario overrides, cell) for every cell of the map, the robot heading ``yaw`` (rad).

    The overrides set the one push (unit direction × the first trial force), the initial base
    velocity and the no-tilt reference (``speed`` along the heading).
    """
    out = []
    for direction in spec.directions:
        for duration in spec.durations:
            for speed in spec.speeds:
                az = math.radians(DIRECTIONS[direction]) + yaw
                f0 = _clamp(spec.search.impulse_start / duration, spec.search)
                velocity = [speed * math.cos(yaw), speed * math.sin(yaw)]
                overrides = {
                    "pushes": [
                        {
                            "force": [f0 * math.cos(az), f0 * math.sin(az), 0.0],
                            "height": spec.height,
                            "start": spec.start,
                            "duration": duration,
                            "profile": spec.profile,
                        }
                    ],
                    "initial": {"base_velocity": velocity},
                    "reference": {"base_velocity": velocity},
                }
                cell = CellSpec(
                    duration=duration,
                    direction=direction,
                    speed=speed,
                    peak_window=spec.peak_window,
                    viability_model=spec.viability_model,
                    viability_intervals=spec.viability_intervals,
                    push_limit=spec.push_limit,
                    search=spec.search,
                )
                out.append((f"{direction}_t{duration:g}_v{speed:g}", overrides, cell))
    return out


# --------------------------------------------------------------------------------------------------
# The search
# --------------------------------------------------------------------------------------------------


@dataclass
class SearchResult:
    """Outcome of :func:`largest_recovered` (forces in N).

    Attributes:
        largest_recovered: the largest force found recovered (None: not even ``force_min``).
        smallest_failed: the smallest force above it found not recovered (None: recovered up to
            ``force_max``, the bracket is open).
        trials: every (force, recovered) tried, in order.
        non_monotonic: forces above ``smallest_failed`` that were recovered (empty: none seen).
        converged: the bracket is closed and no wider than the tolerance.
    """

    largest_recovered: float | None
    smallest_failed: float | None
    trials: list[tuple[float, bool]] = field(default_factory=list)
    non_monotonic: list[float] = field(default_factory=list)
    converged: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {
            "largest_recovered": self.largest_recovered,
            "smallest_failed": self.smallest_failed,
            "trials": [[f, ok] for f, ok in self.trials],
            "non_monotonic": list(self.non_monotonic),
            "converged": self.converged,
        }


def _clamp(force: float, search: SearchSpec) -> float:
    return min(max(force, search.force_min), search.force_max)


def largest_recovered(outcome: Callable[[float], bool], search: SearchSpec, start: float) -> SearchResult:
    """The largest force ``f`` with ``outcome(f)`` True (recovered), by bracket search and bisection.

    ``start`` is the first trial (clamped to the search range). See :class:`SearchSpec`. The outcome is
    not assumed monotonic: forces above the first failure are tried and any recovered one is
    reported in ``non_monotonic`` (the bisection then still refines the first bracket, the one
    starting from the small forces).
    """
    trials: list[tuple[float, bool]] = []

    def trial(force: float) -> bool:
        ok = bool(outcome(force))
        trials.append((force, ok))
        return ok

    lo: float | None = None
    hi: float | None = None
    f = _clamp(start, search)
    if trial(f):
        lo = f
        while hi is None and lo < search.force_max and len(trials) < search.max_trials:
            f = _clamp(lo * search.growth, search)
            if trial(f):
                lo = f
            else:
                hi = f
    else:
        hi = f
        while lo is None and hi > search.force_min and len(trials) < search.max_trials:
            f = _clamp(hi / search.growth, search)
            if trial(f):
                lo = f
            else:
                hi = f
    if lo is None or hi is None:  # nothing recovered, or recovered up to force_max (or out of trials)
        return SearchResult(lo, hi, trials, [], False)
    non_monotonic = []
    f = hi
    for _ in range(search.check_above):
        f = _clamp(f * search.growth, search)
        if len(trials) >= search.max_trials or f <= hi or any(abs(f - g) < 1e-9 for g, _ in trials):
            break
        if trial(f):
            non_monotonic.append(f)

    def width_ok(a: float, b: float) -> bool:
        return b - a <= min(search.tolerance, search.relative_tolerance * a)

    while not width_ok(lo, hi) and len(trials) < search.max_trials:
        mid = 0.5 * (lo + hi)
        if trial(mid):
            lo = mid
        else:
            hi = mid
    return SearchResult(lo, hi, trials, non_monotonic, width_ok(lo, hi))


# --------------------------------------------------------------------------------------------------
# The ratio
# --------------------------------------------------------------------------------------------------

LimitFunction = Callable[..., tuple[float | None, str]]


def viability_limit(
    robot,
    controller_config,
    axis: str,
    psi: float,
    *,
    base_velocity: float = 0.0,
    base_acceleration: float = 0.0,
    upper_body_offset: float = 0.0,
    upper_body_velocity: float = 0.0,
    model: str = "exact",
    intervals: int | None = None,
) -> tuple[float | None, str]:
    """(largest recoverable ψ̇ in rad/s or None, status) at this state, from :mod:`toolbox.viability`.

    The limits are the robot's (:meth:`ViabilityLimits.from_configs` about ``axis``: base velocity and
    acceleration, the reach box along the tilt direction, the supervisor's touchdown bound). The motion
    arguments are along the tilt direction of ``axis`` (see
    :func:`toolbox.experiments.open_loop.state_along_axis`). A 'failed' solve, or no viability package,
    gives None with the status (the report shows no ratio rather than a made-up one). Each solve
    takes tens of seconds: results are kept per process for identical arguments.
    """
    try:
        from toolbox.viability import ViabilityLimits, max_recoverable_rate
    except ImportError as exc:
        return None, f"unavailable ({exc})"
    motion = {
        "base_velocity": float(base_velocity),
        "base_acceleration": float(base_acceleration),
        "upper_body_offset": float(upper_body_offset),
        "upper_body_velocity": float(upper_body_velocity),
    }
    key = json.dumps(
        [robot.config.model_dump(mode="json"), controller_config.supervisor.psi_dot_impact_limit, axis]
        + [float(psi), motion, model, intervals],
        sort_keys=True,
    )
    if key in _LIMIT_CACHE:
        return _LIMIT_CACHE[key]
    limits = ViabilityLimits.from_configs(robot, controller_config, axis=axis)
    extra = {} if intervals is None else {"intervals": intervals}
    try:
        result = max_recoverable_rate(robot, axis, limits, float(psi), **motion, model=model, **extra)
    except ConfigError as exc:  # a state outside the problem's range (e.g. |b̄̈| above the limit)
        return None, f"not posed: {exc}"
    _LIMIT_CACHE[key] = _limit_of(result)
    return _LIMIT_CACHE[key]


_LIMIT_CACHE: dict[str, tuple[float | None, str]] = {}


def _limit_of(result) -> tuple[float | None, str]:
    value = result.psi_dot_max
    status = str(result.status)
    if status == "failed" or value is None or not math.isfinite(float(value)):
        return None, status
    return float(value), status


def recovery_ratio(
    open_loop: dict[str, Any],
    robot,
    controller_config,
    *,
    fallback_axis: str | None = None,
    model: str = "exact",
    limit: LimitFunction = viability_limit,
    limit_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The recovery ratio of a push measured open loop (by
    :func:`~toolbox.experiments.open_loop.open_loop_push`).

    ``ratio`` = ψ̇ at the push end / the viability limit at the push-end state (ψ, base and upper-body
    motion along the tilt direction); ``ratio_peak`` the same at the open-loop peak of ψ̇. The axis is
    the one tilted about at the push end (else at the peak, else ``fallback_axis``, e.g. the
    closed-loop run's). ``limit`` is :func:`viability_limit` or any function with its signature
    (``limit_options``: more keyword arguments for it). The peak's limit is not solved again when the
    peak is the push-end state. A limit that is missing, not positive or not finite gives ratio None
    with its status. ``limit_time_s``: wall time spent in ``limit``.
    """
    clock = time.perf_counter()
    axis = open_loop.get("axis_end") or open_loop.get("axis_peak") or fallback_axis
    out: dict[str, Any] = {"axis": axis, "limit": None, "limit_status": None, "ratio": None}
    out.update({"limit_peak": None, "limit_peak_status": None, "ratio_peak": None, "limit_time_s": 0.0})
    if axis is None:
        out["limit_status"] = "no tilt axis (the push never lifted the base)"
        return out
    opts = {"model": model, **(limit_options or {})}
    motion = {k: open_loop.get(k, 0.0) for k in _MOTION}
    value, status = limit(robot, controller_config, axis, float(open_loop["psi_end"]), **motion, **opts)
    out["limit"], out["limit_status"] = value, status
    if value is not None and value > 0.0:
        out["ratio"] = float(open_loop["psi_dot_end"]) / value
    axis_p = open_loop.get("axis_peak") or axis
    if open_loop.get("psi_dot_peak") is not None and open_loop.get("peak_state"):
        if open_loop.get("t_peak") == open_loop.get("t_end") and axis_p == axis:
            out["limit_peak"], out["limit_peak_status"], out["ratio_peak"] = value, status, out["ratio"]
        else:
            psi_p = float(open_loop["psi_at_peak"])
            value, status = limit(robot, controller_config, axis_p, psi_p, **open_loop["peak_state"], **opts)
            out["limit_peak"], out["limit_peak_status"] = value, status
            if value is not None and value > 0.0:
                out["ratio_peak"] = float(open_loop["psi_dot_peak"]) / value
    out["limit_time_s"] = time.perf_counter() - clock
    return out


_MOTION = ("base_velocity", "base_acceleration", "upper_body_offset", "upper_body_velocity")

PUSH_LIMIT_FORCE_SCALES: tuple[float, ...] = (1.0,)
"""The impulse-guess starts of :func:`cell_push_limit`'s push-limit solve (``force_scales`` of
:func:`toolbox.viability.push.push_limit`). A driving cell starts instead from the standing cell's
optimum (its base motion shifted to the initial velocity), and from these only if that fails: from the
side the impulse guess stopped at 360 N after ~3000 iterations (15 min on a loaded machine), the warm
start found 490.6 N in 59 (13 s); from behind both gave 386.1 N."""


# --------------------------------------------------------------------------------------------------
# The push-inclusive limit of a cell's push (the force ratio's denominator)
# --------------------------------------------------------------------------------------------------


def cell_push_limit(
    robot,
    controller_config,
    *,
    direction: str,
    duration: float,
    height: float,
    profile: str,
    speed: float,
    cache: Path | None = None,
) -> dict[str, Any]:
    """F_lim of a cell's push (:func:`toolbox.viability.push.push_limit`): the largest push of this shape
    (direction in the base frame, duration s, height m, profile) that some admissible control survives
    from standing at ``speed`` m/s forward, about the edge the push lifts the robot about
    (:func:`~toolbox.viability.push.liftoff_axis`), with the limits of
    :meth:`~toolbox.viability.ViabilityLimits.from_configs`.

    Returns a JSON-ready dict: ``force`` (N, None if the solve failed or the push is not posed), ``status``,
    ``axis``, ``gain``, ``base_velocity`` (along the tilt direction, m/s), the result's fields
    (``push_end`` state, ``liftoff_time``, ``touchdown_time``, ``certification_residual``, ``solve_time_s``)
    and ``cached``. With ``cache`` (a folder), the result is stored there as ``<sha256 of the problem>.json``
    and read back by every later call with the same problem (one solve per push shape, not per variant).
    """
    import hashlib

    from toolbox import atomic
    from toolbox.viability import ViabilityLimits
    from toolbox.viability.push import PushLimitResult, liftoff_axis, push_limit

    axis, gain = liftoff_axis(robot, math.radians(DIRECTIONS[direction]))
    limits = ViabilityLimits.from_configs(robot, controller_config, axis=axis)
    v_along = float(speed) * float(robot.axis(axis).normal[0])  # forward speed along the tilt direction
    problem = {
        "robot": robot.config.model_dump(mode="json"),
        "limits": limits.to_dict(),
        "axis": axis,
        "gain": gain,
        "duration": float(duration),
        "height": float(height),
        "profile": profile,
        "base_velocity": v_along,
        # how it is solved (older single-start results are not reused): the impulse-guess starts, a
        # driving cell from the standing optimum first
        "starts": {"force_scales": list(PUSH_LIMIT_FORCE_SCALES), "warm_start": "standing", "posed": "along"},
    }
    key = hashlib.sha256(json.dumps(problem, sort_keys=True).encode()).hexdigest()[:20]
    path = None if cache is None else Path(cache) / f"{key}.json"
    if path is not None and path.is_file():
        try:
            return {**json.loads(path.read_text()), "cached": True}
        except json.JSONDecodeError:
            pass  # a damaged cache entry: solve again
    clock = time.perf_counter()
    warm = None
    if float(speed) != 0.0:  # the same push from standing, one more start (its base motion shifted)
        shape = {"direction": direction, "duration": duration, "height": height, "profile": profile}
        standing = cell_push_limit(robot, controller_config, speed=0.0, cache=cache, **shape)
        if standing.get("trajectory") and standing.get("force") is not None:
            warm = PushLimitResult.from_dict(standing)
    try:
        kw = {"profile": profile, "gain": gain, "base_velocity": v_along}
        solve = functools.partial(push_limit, robot, axis, limits, duration, height, **kw)
        res = solve(force_scales=(), warm_start=warm) if warm is not None else None
        if res is None or not res.ok:  # standing, or the warm start failed: the impulse-guess starts
            res = solve(force_scales=PUSH_LIMIT_FORCE_SCALES)
    except ConfigError as exc:
        out = {"force": None, "status": f"not posed: {exc}", "axis": axis, "gain": gain}
    else:
        out = res.to_dict(trajectory=True)
        out["force"] = res.force_max if res.ok else None
        out["wall_time_s"] = time.perf_counter() - clock
    out["base_velocity"] = v_along
    if path is not None:
        atomic.write_json(path, out)
    return {**out, "cached": False}


# --------------------------------------------------------------------------------------------------
# The campaign worker and the report writer
# --------------------------------------------------------------------------------------------------


def execute_cell(payload: dict[str, Any], cell: CellSpec) -> dict[str, Any]:
    """Search, measure and write one cell of the map (a campaign worker's job); returns its summary."""
    from toolbox.experiments.open_loop import open_loop_push
    from toolbox.experiments.runner import run_scenario, write_results
    from toolbox.experiments.scenario import mpcs_for, parse_scenario, with_push_force
    from toolbox.model.robot import Robot

    data, path, backend = payload["scenario"], Path(payload["path"]), payload["backend"]
    results: dict[float, Any] = {}

    def scenario_at(force: float):
        return parse_scenario(with_push_force(data, 0, force, None), path)

    def outcome(force: float) -> bool:
        sc = scenario_at(force)
        results[force] = run_scenario(sc, backend=backend, mpcs=mpcs_for(sc))
        return bool(results[force].summary["recovered"])

    start = cell.search.impulse_start / cell.duration
    search = largest_recovered(outcome, cell.search, start)
    force = search.largest_recovered
    shown = force if force is not None else min(results)  # nothing recovered: the weakest push tried
    scenario = scenario_at(shown)
    result = results[shown]
    summary = result.summary
    entry: dict[str, Any] = {
        "cell": payload["run"]["name"].rsplit("__", 1)[0],
        "duration": cell.duration,
        "direction": cell.direction,
        "speed": cell.speed,
        "search": search.as_dict(),
        "largest_force": force,
        "open_loop": None,
        "ratio": None,
        "push_limit": None,
        "force_ratio": None,
    }
    if cell.push_limit:
        push = scenario.data["pushes"][0]
        cache = Path(payload["out"]).parent.parent / "push_limits"
        entry["push_limit"] = limit = cell_push_limit(
            Robot(scenario.robot_config),
            scenario.controller_config,
            direction=cell.direction,
            duration=cell.duration,
            height=float(push["height"]),
            profile=str(push.get("profile", "constant")),
            speed=cell.speed,
            cache=cache,
        )
        limit.pop("trajectory", None)  # kept in the cache (a driving cell's warm start), not the summary
        f_lim = limit.get("force")
        if force is not None and f_lim is not None and f_lim > 0.0:
            entry["force_ratio"] = force / f_lim
    if force is not None:
        ol = open_loop_push(scenario, backend, peak_window=cell.peak_window)
        entry["open_loop"] = ol
        entry["ratio"] = recovery_ratio(
            ol,
            Robot(scenario.robot_config),
            scenario.controller_config,
            fallback_axis=summary.get("tilt_axis"),
            model=cell.viability_model,
            limit=viability_limit,
            limit_options={} if cell.viability_intervals is None else {"intervals": cell.viability_intervals},
        )
    summary["run"] = payload["run"]["name"]
    summary["spec_hash"] = payload["hash"]
    summary["calibration"] = None
    summary["push_force"] = [list(p["force"]) for p in scenario.data.get("pushes", [])]
    summary["paper"] = {}
    summary["recovery_map"] = entry
    write_results(result, scenario, Path(payload["out"]))
    return summary


def write_report(summaries: list[dict[str, Any]], scenario: dict[str, Any], out: Path) -> None:
    """``report.md``, ``report.html`` and ``report.png`` of a recovery map (``results.json`` is the
    campaign's)."""
    from toolbox import atomic
    from toolbox.reports.html import markdown_html
    from toolbox.reports.recovery_map_report import recovery_map_report

    md, png = recovery_map_report(summaries, scenario)
    atomic.write_bytes(out / "report.png", png)
    atomic.write_text(out / "report.html", markdown_html(md, {"report.png": png}))
    atomic.write_text(out / "report.md", md)
