"""Per-step solve time of the nonlinear tilt MPC (real-time iteration and converged) beside the linear
tilt MPC, on the states of closed loops.

Usage: python benchmarks/bench_nonlinear.py [--scenarios medium_push,front_push,...] [--repeat 20]
                                            [--integration-steps N] [--converged-iterations 50]

States: the measured states the tilt MPC received during the tilt phases of closed-loop runs of the
scenarios (each with ``tilt: {model: nonlinear}`` merged into its controller overrides) on the reduced
backend, whatever backend the scenario names. Each MPC then replays every run's sequence of states from
a reset, so that the real-time iteration is warm-started along it as in the loop, ``--repeat`` times.
Times are per solve (state in → plan out, fallbacks included); the ratios are to the linear tilt MPC on
the same states.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np
import yaml

from toolbox.control.controller import build_mpcs
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import Scenario, deep_merge, parse_scenario
from toolbox.model.config import parse_controller
from toolbox.model.robot import Robot
from toolbox.mpc.solve_mpc import build_mpc
from toolbox.mpc.state import MpcState
from toolbox.mpc.tilt_nonlinear import NonlinearTiltMpc

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = "medium_push,front_push,side_push,driving_push"


def nonlinear_scenario(name: str, steps: int | None) -> Scenario:
    """The scenario ``name`` with the nonlinear tilt MPC (and ``integration_steps`` if given)."""
    path = ROOT / "scenarios" / f"{name}.yaml"
    data = yaml.safe_load(path.read_text())
    tilt: dict = {"model": "nonlinear"}
    if steps is not None:
        tilt["nonlinear"] = {"integration_steps": steps}
    data["controller_overrides"] = deep_merge(data.get("controller_overrides") or {}, {"tilt": tilt})
    return parse_scenario(data, path)


def record_tilt_states(scenario: Scenario) -> tuple[Robot, list[tuple[str, list[MpcState]]]]:
    """Run ``scenario`` in closed loop; the tilt MPC's input states, as contiguous (axis, states) runs."""
    robot = Robot(scenario.robot_config)
    mpcs = build_mpcs(robot, scenario.controller_config)
    calls: list[tuple[int, str, MpcState]] = []
    counter = [0]  # controller steps with an MPC solve, to split the tilt phases
    for (mode, axis), mpc in mpcs.items():

        def recording(state, refs=None, _solve=mpc.solve, _mode=mode, _axis=axis):
            counter[0] += 1
            if _mode == "tilt":
                calls.append((counter[0], _axis, state))
            return _solve(state, refs)

        mpc.solve = recording
    run_scenario(scenario, backend="reduced", mpcs=mpcs)
    runs: list[tuple[str, list[MpcState]]] = []
    last = None
    for step, axis, state in calls:
        if last is None or step != last[0] + 1 or axis != last[1]:
            runs.append((axis, []))
        runs[-1][1].append(state)
        last = (step, axis)
    return robot, runs


def replay(mpc, runs_of_axis: list[list[MpcState]], repeat: int) -> tuple[np.ndarray, list]:
    """Solve times (s) and plans of ``mpc`` over the state sequences, each from a reset."""
    times, plans = [], []
    for r in range(repeat):
        for states in runs_of_axis:
            mpc.reset()
            for s in states:
                t0 = time.perf_counter()
                plan = mpc.solve(s)
                times.append(time.perf_counter() - t0)
                if r == 0:
                    plans.append(plan)
    return np.array(times), plans


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=SCENARIOS)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--integration-steps", type=int, default=None)
    ap.add_argument("--converged-iterations", type=int, default=50)
    args = ap.parse_args()
    by_axis: dict[str, list[list[MpcState]]] = {}
    robot = ctrl = None
    for name in args.scenarios.split(","):
        sc = nonlinear_scenario(name, args.integration_steps)
        robot, runs = record_tilt_states(sc)
        ctrl = sc.controller_config
        for axis, states in runs:
            by_axis.setdefault(axis, []).append(states)
        print(f"{name}: {sum(len(s) for _, s in runs)} tilt steps in {len(runs)} phase(s)")
    assert robot is not None and ctrl is not None
    n_states = sum(len(s) for runs in by_axis.values() for s in runs)
    opts = ctrl.tilt.nonlinear
    print(
        f"N = {ctrl.horizon}, T = {ctrl.sampling_period} s, RK4 sub-steps {opts.integration_steps}, "
        f"Hessian {opts.hessian}, {n_states} states x {args.repeat} repeats"
    )
    linear_cfg = parse_controller(deep_merge(ctrl.model_dump(), {"tilt": {"model": "linear"}}))
    results: dict[str, list[np.ndarray]] = {"linear": [], "nonlinear RTI": [], "nonlinear converged": []}
    attempts: Counter = Counter()
    jerk_gap, iterations = [], []
    for axis, runs in by_axis.items():
        linear = build_mpc(robot, linear_cfg, "tilt", axis)
        rti = NonlinearTiltMpc(robot, ctrl, axis, sqp_iterations=1)
        conv = NonlinearTiltMpc(robot, ctrl, axis, sqp_iterations=args.converged_iterations)
        t_lin, _ = replay(linear, runs, args.repeat)
        t_rti, p_rti = replay(rti, runs, args.repeat)
        t_conv, p_conv = replay(conv, runs, args.repeat)
        results["linear"].append(t_lin)
        results["nonlinear RTI"].append(t_rti)
        results["nonlinear converged"].append(t_conv)
        for a, b in zip(p_rti, p_conv, strict=True):
            jerk_gap.append(
                abs(a.decision[0] - b.decision[0]) + abs(a.decision[ctrl.horizon] - b.decision[ctrl.horizon])
            )
        # statistics of one pass: the attempts of the RTI, the iterations of the converged SQP
        for states in runs:
            rti.reset()
            conv.reset()
            for s in states:
                rti.solve(s)
                attempts[tuple(f"{k}/{w}/{st}" for k, w, st in rti.attempts)] += 1
                conv.solve(s)
                iterations.append(conv.stats.iterations)
    base = np.median(np.concatenate(results["linear"]))
    print(f"{'tilt MPC':<22}{'median [ms]':>12}{'p90 [ms]':>10}{'max [ms]':>10}{'median/linear':>15}")
    for name, parts in results.items():
        t = np.concatenate(parts)
        med = float(np.median(t))
        print(
            f"{name:<22}{med * 1e3:>12.3f}{np.percentile(t, 90) * 1e3:>10.3f}{t.max() * 1e3:>10.3f}"
            f"{med / base:>15.1f}"
        )
    print(f"converged SQP iterations per solve: median {np.median(iterations):.0f}, max {max(iterations)}")
    print(
        f"RTI first jerks vs converged (|Δb⃛₀| + |Δc⃛₀|): median {np.median(jerk_gap):.2e}, "
        f"max {max(jerk_gap):.2e} m/s³"
    )
    print("RTI attempts per solve:", dict(attempts))


if __name__ == "__main__":
    main()
