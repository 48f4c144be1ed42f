"""Real-time factor of a closed-loop run (physics + estimation + controller) and its time split.

Usage: python benchmarks/bench_sim.py [--scenario scenarios/medium_push.yaml] [--backends reduced,pybullet]
       [--repeat 3]

The MPCs are condensed once before timing (their build is reported separately); each backend runs
the same scenario ``--repeat`` times and the best run is reported (this machine is noisy), with its
ratio to the closed-loop target (≥ 5× real time, goal 10×). With the pybullet backend, PyBullet's
``stepSimulation`` alone is also timed (CPU time of this process, best of three), standing and in a
tilt (target ≥ 20× and ≥ 10×): what the physics costs before any Python control.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from toolbox.control.controller import build_mpcs
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import load_scenario
from toolbox.model.robot import Robot
from toolbox.plants.base import Command, Push

ROOT = Path(__file__).resolve().parents[1]
CLOSED_LOOP_TARGET = 5.0  # × real time (goal 10×)
STEPPING_TARGETS = {"standing": 20.0, "tilting": 10.0}  # × real time, stepSimulation alone


def stepping_rtf(robot: Robot) -> dict[str, float]:
    """Real-time factor of PyBullet's ``stepSimulation`` alone (CPU time of this process, best of
    three), standing still and tilted about the front edge after a push from behind."""
    import pybullet

    from toolbox.experiments.runner import make_plant

    plant = make_plant("pybullet", robot)

    def rtf(n: int) -> float:
        t0 = time.process_time()
        for _ in range(n):
            pybullet.stepSimulation(physicsClientId=plant._cid)
        return n * plant.config.timestep / (time.process_time() - t0)

    plant.reset()
    standing = max(rtf(1000) for _ in range(3))
    plant.reset()
    plant.step(Command(), 0.2, [Push(force=(60.0, 0.0, 0.0), height=0.9, start=0.0, duration=0.15)])
    if plant.truth().tilt_axis != "front":
        raise RuntimeError("the push did not tilt the robot about its front edge")
    state = pybullet.saveState(physicsClientId=plant._cid)
    tilting = []
    for _ in range(3):
        pybullet.restoreState(state, physicsClientId=plant._cid)
        tilting.append(rtf(150))
    plant.close()
    return {"standing": standing, "tilting": max(tilting)}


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
            f"{100 * sp['logging'] / wall:>7.0f}%  {outcome}  "
            f"({best['realtime_factor'] / CLOSED_LOOP_TARGET:.2f}× the {CLOSED_LOOP_TARGET:g}× target)"
        )
        if backend == "pybullet":
            for case, value in stepping_rtf(Robot(scenario.robot_config)).items():
                target = STEPPING_TARGETS[case]
                print(
                    f"  stepSimulation alone, {case}: {value:.1f}× real time "
                    f"({value / target:.2f}× the {target:g}× target)"
                )


if __name__ == "__main__":
    main()
