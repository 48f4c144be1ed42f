"""How hard a push the PyBullet robot survives with its base at the acceleration limit from the push on.

A yardstick for the closed-loop recovery maps on ``backend: pybullet``: no controller, no estimator.
The robot stands; a constant push at 0.9 m starts at t = 0.2 s (duration and direction per case). From
``start + delay`` the base is commanded to the velocity limit along the push direction, so that the
wheels' set-point slews at the acceleration limit (``robot.limits``: 4 m/s², 2 m/s for ``pepper.yaml``)
from that instant on, and held there; the upper body is held (``--upper-body`` gives it a constant
offset velocity along the push direction for ``--upper-body-time`` s from the same instant). A trial
**survives** when the plant never falls (its own truth: a part other than the wheels on the ground or
the base beyond 1 rad) and the tilt comes back below 0.05 rad after its peak within ``--duration``
s. The largest surviving force is found by a bracket search and a bisection to ``--tolerance`` N.

What this measures: the earliest and strongest base-only reaction there is. A controller cannot act
before the push starts (delay 0) and reacts after detection (the paper's supervisor enters 'tilt' at
0.04–0.08 s after the push start on PyBullet), and it must brake afterwards, which this open loop does
not (it drives on at the velocity limit). It is not a proof of optimality: other base profiles and the
upper body are not searched (measured: ``--upper-body`` ±1 m/s for 0.1 s recovers less, not more).

    python benchmarks/bench_pybullet_bound.py                         # 4 cells, delay 0 and 0.04 s
    python benchmarks/bench_pybullet_bound.py --cases behind_0.05 --delays 0 0.02
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from toolbox.model.config import load_robot  # noqa: E402
from toolbox.model.robot import Robot  # noqa: E402
from toolbox.plants.base import Command, Push  # noqa: E402
from toolbox.plants.registry import make_plant  # noqa: E402

DIRECTIONS = {"behind": (1.0, 0.0), "side": (0.0, 1.0)}
CASES = {
    "behind_0.05": ("behind", 0.05),
    "behind_0.2": ("behind", 0.2),
    "side_0.05": ("side", 0.05),
    "side_0.2": ("side", 0.2),
}
START, HEIGHT, BACK_DOWN = 0.2, 0.9, 0.05
CONTROL_PERIOD = 0.01  # s: the command is updated this often (it only changes at start + delay)


def trial(
    robot: Robot,
    direction: str,
    duration: float,
    force: float,
    delay: float,
    run_time: float,
    upper_body: float = 0.0,
    upper_body_time: float = 0.1,
) -> tuple[bool, float]:
    """(survived, ψ_max in rad) of one open-loop trial (module docstring)."""
    ux, uy = DIRECTIONS[direction]
    v_max = float(robot.limits.base_velocity)
    pushes = [Push(force=(force * ux, force * uy, 0.0), height=HEIGHT, start=START, duration=duration)]
    plant = make_plant("pybullet", robot, estimator=False)
    t_on = START + delay
    psi_max, came_back, fell = 0.0, False, False
    try:
        plant.reset()
        for k in range(int(round(run_time / CONTROL_PERIOD))):
            t = k * CONTROL_PERIOD
            on = t >= t_on - 1e-9
            v = v_max if on else 0.0
            ub = upper_body if on and t < t_on + upper_body_time - 1e-9 else 0.0
            cmd = Command(
                base_velocity=np.array([v * ux, v * uy]), upper_body_velocity=np.array([ub * ux, ub * uy])
            )
            s = plant.step(cmd, CONTROL_PERIOD, pushes)
            if s.fallen:
                fell = True
                break
            psi_max = max(psi_max, s.psi)
            if t > START + duration and psi_max > BACK_DOWN and s.psi < BACK_DOWN:
                came_back = True
                break
            if t > START + duration and psi_max <= BACK_DOWN and s.psi_dot <= 0.0:
                came_back = True  # the push never tilted it beyond 0.05 rad
                break
    finally:
        plant.close()
    return (not fell and came_back), psi_max


def largest(robot: Robot, direction: str, duration: float, delay: float, args) -> tuple[float, float, int]:
    """(largest surviving force, smallest failing force, trials): bracket search, then bisection."""
    lo, hi, n = None, None, 0
    f = args.impulse / duration

    def survives(force: float) -> bool:
        ok, _ = trial(
            robot, direction, duration, force, delay, args.duration, args.upper_body, args.upper_body_time
        )
        return ok

    while hi is None or lo is None:
        ok = survives(f)
        n += 1
        if ok:
            lo, f = f, f * 1.3
        else:
            hi, f = f, f / 1.3
        if f < 1.0 or f > 1e4:
            break
    if lo is None or hi is None:
        return (math.nan if lo is None else lo), (math.nan if hi is None else hi), n
    while hi - lo > args.tolerance:
        mid = 0.5 * (lo + hi)
        n += 1
        lo, hi = (mid, hi) if survives(mid) else (lo, mid)
    return lo, hi, n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=sorted(CASES), help=f"among {sorted(CASES)}")
    ap.add_argument("--delays", nargs="+", type=float, default=[0.0, 0.04], help="s after the push start")
    ap.add_argument("--tolerance", type=float, default=5.0, help="final force bracket, N")
    ap.add_argument("--impulse", type=float, default=20.0, help="first trial's impulse, N s")
    ap.add_argument("--duration", type=float, default=2.5, help="simulated time of a trial, s")
    ap.add_argument("--upper-body", type=float, default=0.0, help="upper-body offset velocity, m/s")
    ap.add_argument("--upper-body-time", type=float, default=0.1, help="for this long, s")
    ap.add_argument("--robot", type=Path, default=ROOT / "configs/robots/pepper.yaml")
    args = ap.parse_args(argv)
    for c in args.cases:
        if c not in CASES:
            ap.error(f"--cases: {c!r} is not one of {sorted(CASES)}")
    if any(d < 0.0 for d in args.delays):
        ap.error("--delays must be >= 0 s")
    robot = Robot(load_robot(args.robot))
    lim = robot.limits
    print(
        f"PyBullet, open loop: base to {lim.base_velocity:g} m/s at the slew limit "
        f"{lim.base_acceleration:g} m/s² from push start + delay; pushes at {HEIGHT} m from {START} s; "
        f"bracket {args.tolerance:g} N"
    )
    header = (
        f"{'case':<12} {'delay [s]':>9} {'F_survived [N]':>14} {'F_fails [N]':>11} {'trials':>6} "
        f"{'wall [s]':>8}"
    )
    print(header)
    print("-" * len(header))
    for case in args.cases:
        direction, duration = CASES[case]
        for delay in args.delays:
            t0 = time.perf_counter()
            lo, hi, n = largest(robot, direction, duration, delay, args)
            print(
                f"{case:<12} {delay:9.3f} {lo:14.1f} {hi:11.1f} {n:6d} {time.perf_counter() - t0:8.1f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
