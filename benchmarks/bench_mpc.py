"""Time of one full MPC step (state in → plan out, QP data evaluation included) per mode and backend.

Usage: python benchmarks/bench_mpc.py [--states 1000] [--robot FILE] [--controller FILE]

The states are random feasible ones (toolbox.mpc.sampling.random_state, kept when DAQP solves the
hard QP). Every backend solves the same states in the same run; ratios are to DAQP in this run.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from toolbox.model.config import load_controller, load_robot
from toolbox.model.robot import Robot
from toolbox.mpc.sampling import random_state
from toolbox.mpc.solve_mpc import build_mpc

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=1000)
    ap.add_argument("--robot", default=str(ROOT / "configs/robots/pepper.yaml"))
    ap.add_argument("--controller", default=str(ROOT / "configs/controllers/paper.yaml"))
    ap.add_argument("--backends", default="daqp,clarabel,qpoases")
    args = ap.parse_args()
    robot = Robot(load_robot(args.robot))
    ctrl = load_controller(args.controller)
    backends = args.backends.split(",")
    print(f"horizon N = {ctrl.horizon}, T = {ctrl.sampling_period} s, {args.states} feasible states per mode")
    print(
        f"{'mode':<14}{'backend':<10}{'median [ms]':>12}{'p90 [ms]':>10}{'max [ms]':>10}{'median/daqp':>13}"
    )
    for mode, axis in (("no_tilt", None), ("tilt", "front"), ("landing", "front")):
        mpcs = {b: build_mpc(robot, ctrl, mode, axis, b) for b in backends}
        rng = np.random.default_rng(0)
        states = []
        while len(states) < args.states:
            s, r = random_state(rng, mode)
            mpcs["daqp"].reset()
            if mpcs["daqp"].solve(s, r).fallback == "none":
                states.append((s, r))
        medians = {}
        for b, mpc in mpcs.items():
            for s, r in states[:20]:  # warm-up
                mpc.solve(s, r)
            times = []
            for s, r in states:
                t0 = time.perf_counter()
                mpc.solve(s, r)
                times.append(time.perf_counter() - t0)
            t = np.array(times) * 1e3
            medians[b] = statistics.median(t)
            ratio = medians[b] / medians["daqp"] if "daqp" in medians else float("nan")
            label = mode if axis is None else f"{mode}/{axis}"
            print(
                f"{label:<14}{b:<10}{medians[b]:>12.3f}{np.percentile(t, 90):>10.3f}{t.max():>10.3f}"
                f"{ratio:>13.2f}"
            )


if __name__ == "__main__":
    main()
