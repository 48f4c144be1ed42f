"""Real-time factor of a closed-loop run (physics + estimation + controller) and its time split.

Usage: python benchmarks/bench_sim.py [--scenario scenarios/medium_push.yaml] [--backends reduced,pybullet]
       [--repeat 3]

The MPCs are condensed once before timing (their build is reported separately); each backend runs
the same scenario ``--repeat`` times and the best run is reported (this machine is noisy).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from toolbox.controller import build_mpcs
from toolbox.robot import Robot
from toolbox.runner import run_scenario
from toolbox.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios/medium_push.yaml"))
    ap.add_argument("--backends", default="reduced,pybullet")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    scenario = load_scenario(args.scenario)
    t0 = time.perf_counter()
    mpcs = build_mpcs(Robot(scenario.robot_config), scenario.controller_config)
    print(f"MPC build (once): {time.perf_counter() - t0:.2f} s")
    print(
        f"scenario {scenario.name}: {scenario.spec.duration} s simulated, control period "
        f"{scenario.controller_config.resolve_period * 1e3:.0f} ms"
    )
    header = f"{'backend':<10}{'RTF':>8}{'wall [s]':>10}{'physics':>10}{'estim.':>10}{'control':>10}"
    header += f"{'log':>8}  outcome"
    print(header)
    for backend in args.backends.split(","):
        try:
            runs = [run_scenario(scenario, backend=backend, mpcs=mpcs) for _ in range(args.repeat)]
        except Exception as exc:  # a backend that is not available on this machine
            print(f"{backend:<10} not available: {exc}")
            continue
        best = max(runs, key=lambda r: r.summary["realtime_factor"]).summary
        sp, wall = best["time_split_s"], best["wall_time_s"]
        shares = [f"{100 * sp[k] / wall:>9.0f}%" for k in ("physics", "estimation", "controller")]
        outcome = "recovered" if best["recovered"] else ("fell" if best["fell"] else "not recovered")
        print(
            f"{backend:<10}{best['realtime_factor']:>8.1f}{wall:>10.3f}{''.join(shares)}"
            f"{100 * sp['logging'] / wall:>7.0f}%  {outcome}"
        )


if __name__ == "__main__":
    main()
