"""Campaign throughput: runs per minute of 4 s reduced-plant runs on 1 and 2 workers, in one run.

Usage: python benchmarks/bench_campaign.py [--runs 24] [--controller configs/controllers/paper.yaml]
       [--plots]

A grid campaign of ``--runs`` pushes from behind (40–70 N half-sines of 0.2 s at 0.9 m, 4 s each) is run
into a fresh folder once with one worker and once with two. Each worker builds the MPCs once
(``mpcs_for`` caches them per process and configuration) and reuses them, reset, for every run it is
given (the caches are emptied before each measurement, so both pay their set-up); without ``--plots``
the campaign writes no per-run figure (``campaign.run_plots: false``, as a
large sampled campaign would). Printed: wall time, runs per minute, the speed-up from 1 to 2 workers,
and the set-up share (the first run of a worker against the others). Targets: ≥ 60 runs/min on 2
workers, ≥ 1.8× from 1 to 2 (on a 2-core machine that nothing else loads).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import yaml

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
        rates = {}
        for workers in (1, 2):
            _forget_caches()  # each measurement pays its set-up (a forked worker inherits the parent's)
            out = Path(tmp) / f"out{workers}"
            t0 = time.perf_counter()
            summaries = run_campaign(
                sc.data, path, sc.spec.campaign, out, "reduced", progress=False, workers=workers
            )
            wall = time.perf_counter() - t0
            assert len(summaries) == args.runs and not any(s.get("error") for s in summaries)
            rates[workers] = 60.0 * args.runs / wall
            sim = sum(s["wall_time_s"] for s in summaries)
            print(
                f"{workers} worker(s): {args.runs} runs in {wall:.1f} s wall = {rates[workers]:.1f} runs/min "
                f"(closed-loop simulation {sim / args.runs:.2f} s a run; the rest: set-up, writing, pool)"
            )
    speedup = rates[2] / rates[1]
    print(
        f"2 workers: {rates[2]:.1f} runs/min (target ≥ {TARGET_RUNS_PER_MIN:.0f}); speed-up 1 → 2 workers "
        f"{speedup:.2f}× (target ≥ {TARGET_SPEEDUP}×); cores {os.cpu_count()}, load {os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()
