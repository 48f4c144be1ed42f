"""The designs of issue 13's table: does the tilt MPC build, which Hessian form does DAQP get, how fast is
it against the general-Hessian form, and how far is each from clarabel.

Usage: python benchmarks/bench_conditioning.py [--states 200] [--mode tilt] [--axis front]

For each change to ``configs/controllers/paper.yaml``: the condition numbers of the tilt matrix (16) and of
the QP Hessian, the Hessian form of the default DAQP build ('identity' = Cholesky variables, the fast
path), the median full step (state in → plan out) of the default build and of
``build_mpc(precondition=False)`` (the general Hessian passed to DAQP) over random states of
:func:`toolbox.mpc.sampling.random_state` that DAQP solves, and the largest difference of the predicted ψ
(tilt) or base velocity (other modes) to clarabel's over the same states.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np

from toolbox.exceptions import ModelError
from toolbox.model.config import ControllerConfig, load_controller, load_robot
from toolbox.model.robot import Robot
from toolbox.mpc.sampling import random_state
from toolbox.mpc.solve_mpc import build_mpc

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = [
    ("paper.yaml", {}),
    ("horizon: 24", {"horizon": 24}),
    ("horizon: 32", {"horizon": 32}),
    ("sampling_period: 0.2", {"sampling_period": 0.2}),
    ("tilt.weights.jerk: 1e-5", {"jerk": 1e-5}),
    ("tilt.weights.jerk: 1e-6", {"jerk": 1e-6}),
    ("horizon: 3, sampling_period: 0.665", {"horizon": 3, "sampling_period": 0.665}),
    ("horizon: 40", {"horizon": 40}),
]


def variant(base: ControllerConfig, change: dict) -> ControllerConfig:
    """``base`` with the horizon, sampling period or tilt jerk weight of ``change``."""
    d = base.model_dump()
    for k, v in change.items():
        if k == "jerk":
            d["tilt"]["weights"]["jerk"] = v
        else:
            d[k] = v
    # the control period must divide T: the largest one not above the base config's
    d["resolve_period"] = d["sampling_period"] / math.ceil(d["sampling_period"] / d["resolve_period"] - 1e-9)
    return ControllerConfig.model_validate(d)


def _median_ms(mpc, states) -> float:
    times = []
    for s, r in states:
        mpc.reset()
        t0 = time.perf_counter()
        mpc.solve(s, r)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=200)
    ap.add_argument("--mode", default="tilt", choices=("no_tilt", "tilt", "landing"))
    ap.add_argument("--axis", default="front")
    args = ap.parse_args()
    robot = Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))
    base = load_controller(ROOT / "configs/controllers/paper.yaml")
    axis = None if args.mode == "no_tilt" else args.axis
    key = "psi" if args.mode == "tilt" else "b_vel"
    print(f"mode {args.mode}, {args.states} random states solved by DAQP per design")
    print(f"diff = max |{key} − clarabel's| over them; ratio = general / fast median step")
    print(
        f"{'design':<36}{'cond H':>9}{'form':>10}{'fast [ms]':>11}{'general [ms]':>14}{'ratio':>7}"
        f"{'diff fast':>11}{'diff gen':>10}"
    )
    for label, change in DESIGNS:
        ctrl = variant(base, change)
        try:
            fast = build_mpc(robot, ctrl, args.mode, axis, "daqp")
        except ModelError as exc:
            print(f"{label:<36}refused: {exc}")
            continue
        general = build_mpc(robot, ctrl, args.mode, axis, "daqp", precondition=False)
        reference = build_mpc(robot, ctrl, args.mode, axis, "clarabel")
        rng = np.random.default_rng(0)
        states, tries = [], 0
        while len(states) < args.states and tries < 20 * args.states:
            tries += 1
            s, r = random_state(rng, args.mode)
            fast.reset()
            if fast.solve(s, r).fallback == "none":
                states.append((s, r))
        diffs = {"fast": 0.0, "general": 0.0}
        for s, r in states:
            ref = reference.solve(s, r)
            reference.reset()
            for name, mpc in (("fast", fast), ("general", general)):
                plan = mpc.solve(s, r)
                mpc.reset()
                if plan.fallback == ref.fallback:
                    d = float(np.abs(plan.trajectories[key] - ref.trajectories[key]).max())
                    diffs[name] = max(diffs[name], d)
                else:
                    diffs[name] = np.inf
        t_fast, t_gen = _median_ms(fast, states), _median_ms(general, states)
        print(
            f"{label:<36}{fast.hard.condition_number:9.1e}{fast.hard.hessian:>10}{t_fast:11.3f}{t_gen:14.3f}"
            f"{t_gen / t_fast:7.2f}{diffs['fast']:11.1e}{diffs['general']:10.1e}"
            + ("" if len(states) == args.states else f"  ({len(states)} states)")
        )


if __name__ == "__main__":
    main()
