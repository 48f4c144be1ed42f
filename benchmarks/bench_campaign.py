"""Campaign throughput: runs per minute of 4 s reduced-plant runs on 1 and 2 workers, in one run.

Usage: python benchmarks/bench_campaign.py [--runs 24] [--controller configs/controllers/paper.yaml]
       [--plots]

A grid campaign of ``--runs`` pushes from behind (40–70 N half-sines of 0.2 s at 0.9 m, 4 s each) is run
into a fresh folder once with one worker and once with two. Each worker builds the MPCs once
(``mpcs_for`` caches them per process and configuration) and reuses them, reset, for every run it is
given (the caches are emptied before each measurement, so both pay their set-up); without ``--plots``
the campaign writes no per-run figure (``campaign.run_plots: false``, as a
large sampled campaign would). Printed: wall time, runs per minute, the speed-up from 1 to 2 workers,
and where the wall time goes, from timestamps each worker takes around each run: the parent's part
before the first run starts (validating the runs, condensing the MPCs once, starting the pool), each
worker's runs (the first one against the others, CPU time against wall time: a wall time above the
CPU time is time the worker waited for a core), the gaps between its runs (result hand-over) and the
parent's part after the last run (the report). The set-up paid once per campaign is serial, so the
speed-up of a campaign is below that of its runs (Amdahl); both are printed. Targets: ≥ 60 runs/min on
2 workers, ≥ 1.8× from 1 to 2 (on a 2-core machine that nothing else loads).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import yaml

import toolbox.experiments.campaign as campaign
from toolbox.experiments.campaign import run_campaign
from toolbox.experiments.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
TARGET_RUNS_PER_MIN = 60.0
TARGET_SPEEDUP = 1.8


def _campaign_file(folder: Path, runs: int, controller: Path, plots: bool) -> Path:
    forces = [40.0 + 30.0 * i / max(runs - 1, 1) for i in range(runs)]
    data = {
        "name": "bench_campaign",
        "robot": str(ROOT / "configs/robots/pepper.yaml"),
        "controller": str(controller.resolve()),
        "backend": "reduced",
        "duration": 4.0,
        "pushes": [
            {"force": [60.0, 0, 0], "height": 0.9, "start": 0.2, "duration": 0.2, "profile": "half_sine"}
        ],
        "campaign": {"grid": {"pushes.0.force": [[round(f, 3), 0, 0] for f in forces]}, "run_plots": plots},
    }
    path = folder / "bench_campaign.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _forget_caches() -> None:
    """Empty the per-process caches (condensed MPCs, reduced-plant Functions, parsed YAML)."""
    import toolbox.experiments.scenario as scenario
    import toolbox.model.config as config
    import toolbox.plants.reduced as reduced

    scenario._MPC_CACHE.clear()
    reduced._FUNCTIONS.clear()
    config._PARSED.clear()


TIMELINE_ENV = "BENCH_CAMPAIGN_TIMELINE"
_run_recorded = campaign.execute_run_recorded


def _timed_run(payload: dict) -> dict:
    """The campaign's worker entry, with the run's start and end (epoch s), CPU time (s) and process
    appended as one JSON line to the file named by ``$BENCH_CAMPAIGN_TIMELINE``."""
    t0, c0 = time.time(), time.process_time()
    summary = _run_recorded(payload)
    t1, c1 = time.time(), time.process_time()
    with open(os.environ[TIMELINE_ENV], "a") as f:
        f.write(json.dumps({"pid": os.getpid(), "t0": t0, "t1": t1, "cpu": c1 - c0}) + "\n")
    return summary


# the pool pickles its function by name: the forked workers inherit this replacement
_timed_run.__module__, _timed_run.__qualname__ = campaign.__name__, "execute_run_recorded"
campaign.execute_run_recorded = _timed_run


def _timeline(path: Path, start: float, end: float) -> tuple[str, float]:
    """The lines on where the wall time went, and the steady-state rate (runs/min: the runs after each
    worker's first one, over the time from the last of those first runs' ends to the last run's end),
    from the workers' timestamps."""
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    first, last = min(r["t0"] for r in rows), max(r["t1"] for r in rows)
    pids = {r["pid"] for r in rows}
    warm = max(min(r["t1"] for r in rows if r["pid"] == pid) for pid in pids)
    steady = sum(1 for r in rows if r["t0"] >= warm - 1e-6)
    lines = [f"   before the first run {first - start:.2f} s, after the last {end - last:.2f} s (parent)"]
    for pid in sorted({r["pid"] for r in rows}):
        mine = sorted((r for r in rows if r["pid"] == pid), key=lambda r: r["t0"])
        head, rest = mine[0], mine[1:]
        wall = sum(r["t1"] - r["t0"] for r in rest) / max(len(rest), 1)
        cpu = sum(r["cpu"] for r in rest) / max(len(rest), 1)
        gaps = sum(b["t0"] - a["t1"] for a, b in zip(mine, mine[1:], strict=False))
        lines.append(
            f"   worker {pid}: {len(mine)} runs; first {head['t1'] - head['t0']:.2f} s wall / "
            f"{head['cpu']:.2f} s CPU, then {wall:.3f} s wall / {cpu:.3f} s CPU a run; gaps {gaps:.2f} s; "
            f"idle after its last run {last - mine[-1]['t1']:.2f} s"
        )
    return "\n".join(lines), 60.0 * steady / (last - warm)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=24, help="runs per campaign (default 24)")
    ap.add_argument("--controller", type=Path, default=ROOT / "configs/controllers/paper.yaml")
    ap.add_argument("--plots", action="store_true", help="also write each run's plots.png")
    args = ap.parse_args()
    if args.runs < 2:
        raise SystemExit("--runs must be ≥ 2")
    with tempfile.TemporaryDirectory() as tmp:
        path = _campaign_file(Path(tmp), args.runs, args.controller, args.plots)
        sc = load_scenario(path)
        rates, steady = {}, {}
        load = os.getloadavg()[0]
        for workers in (1, 2):
            _forget_caches()  # each measurement pays its set-up (a forked worker inherits the parent's)
            out = Path(tmp) / f"out{workers}"
            timeline = Path(tmp) / f"timeline{workers}.jsonl"
            os.environ[TIMELINE_ENV] = str(timeline)
            start, t0 = time.time(), time.perf_counter()
            summaries = run_campaign(
                sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=workers
            )
            wall, end = time.perf_counter() - t0, time.time()
            assert len(summaries) == args.runs and not any(s.get("error") for s in summaries)
            rates[workers] = 60.0 * args.runs / wall
            sim = sum(s["wall_time_s"] for s in summaries)
            print(
                f"{workers} worker(s): {args.runs} runs in {wall:.1f} s wall = {rates[workers]:.1f} runs/min "
                f"(closed-loop simulation {sim / args.runs:.2f} s a run; the rest: set-up, writing, pool)"
            )
            lines, steady[workers] = _timeline(timeline, start, end)
            print(lines)
    speedup = rates[2] / rates[1]
    print(
        f"2 workers: {rates[2]:.1f} runs/min (target ≥ {TARGET_RUNS_PER_MIN:.0f}); speed-up 1 → 2 workers "
        f"{speedup:.2f}× (target ≥ {TARGET_SPEEDUP}×); steady state (after each worker's first run) "
        f"{steady[1]:.0f} → {steady[2]:.0f} runs/min, {steady[2] / steady[1]:.2f}×; "
        f"cores {os.cpu_count()}, load {load:.1f} before, {os.getloadavg()[0]:.1f} after"
    )


if __name__ == "__main__":
    main()
