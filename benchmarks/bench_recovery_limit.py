"""The largest push each controller recovers, side by side, found by bisection on the force.

For every controller config given (default: ``configs/controllers/paper.yaml`` and
``configs/controllers/recovery.yaml``) and every case (a constant push at 0.9 m on a standing robot,
starting at t = 0.2 s; duration and direction per case), the force magnitude is bisected between a
recovered and a fallen run until the bracket is narrower than ``--tolerance`` N. Printed per case and
controller: the largest recovered force, ψ̇ at the end of that push (the run's ``psi_dot_d``, controller
running), the touchdown rate of that run, the smallest force that is not recovered, the recovery
ratio ψ̇_d / ψ̇_viable, and the open-loop ψ̇ at the end of that push (controller off, the wheels
holding: the same number for every controller at the same force; a push measure only, no ratio: the
closed loop already acts during the push, so this state is not the one the limit starts from).

ψ̇_viable is the largest recoverable tilt rate of the exact two-mass model from the push-end state. It
is known here only for the 0.05 s push from behind: **2.05 rad/s**, an offline optimal-control result
(ψ = 0.035 rad, robot at rest, ``pepper.yaml``, v 2 m/s, a 4 m/s², no base-jerk bound, reach ±0.10 m,
touchdown ≤ 0.8 rad/s; ``toolbox viability --psi 0.035 --intervals 100`` gives 2.07), kept as a
constant of the reduced plant's runs; the other cases, and every PyBullet case, print no such ratio
(the recovery maps compute the push-inclusive limit per cell; PyBullet gets the rigid ratio below).

On PyBullet (``--backend pybullet``) each controller's largest recovered push is also measured against
the **rigid-body limit**: the log of that run is read at its free state (the first control sample at
which the push no longer drives the base: the push end, or later while the true ψ̇ still rises after
it; :mod:`toolbox.viability.free_state`), and ψ̇ there is divided by the largest recoverable ψ̇ of the
viability problem with ``model='rigid'`` (the exact rotation about the wheel axle line, r = 0.07 m, plus
the two bodies' rotational inertia from the link table: the PyBullet body; N = 100, touchdown ≤ 2 s)
from that state (ψ, base velocity and acceleration, upper-body offset and rate along the tilt
direction; the limits of ``ViabilityLimits.from_configs`` for the tilt axis). Printed per case and
controller: t_free − t_end, ψ and ψ̇ at the free state, ψ̇_max(rigid) and the **rigid ratio**.

A run counts as recovered when the summary says so (not fallen, back in 'no_tilt' on three wheels at the
end). Runs last ``--duration`` s (default 4).

    python benchmarks/bench_recovery_limit.py                       # reduced plant, 0.05 s from behind
    python benchmarks/bench_recovery_limit.py --cases all           # + 0.2/0.5 s, side, diagonal
    python benchmarks/bench_recovery_limit.py --backend pybullet    # the behind case on PyBullet
    python benchmarks/bench_recovery_limit.py --backend pybullet --cases side_0.05 --grid 240 280 320

``--grid`` runs a list of forces once each instead of the bisection (on PyBullet the outcome is not
monotonic in the force: a bisection finds one boundary among several).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from toolbox.experiments.runner import run_scenario  # noqa: E402
from toolbox.experiments.scenario import mpcs_for, parse_scenario  # noqa: E402

VIABLE_BEHIND_005 = 2.05
"""rad/s: offline optimal-control limit from the end of the 0.05 s push from behind (module docstring)."""

DIRECTIONS = {"behind": (1.0, 0.0), "side": (0.0, 1.0), "diagonal": (math.sqrt(0.5), math.sqrt(0.5))}
CASES = {
    "behind_0.05": ("behind", 0.05),
    "behind_0.2": ("behind", 0.2),
    "behind_0.5": ("behind", 0.5),
    "side_0.05": ("side", 0.05),
    "side_0.2": ("side", 0.2),
    "side_0.5": ("side", 0.5),
    "diagonal_0.05": ("diagonal", 0.05),
    "diagonal_0.2": ("diagonal", 0.2),
    "diagonal_0.5": ("diagonal", 0.5),
}
START, HEIGHT = 0.2, 0.9


def scenario_data(controller: Path, direction: str, duration: float, force: float, run_time: float) -> dict:
    """The scenario of one trial (standing, one constant push at 0.9 m from ``START``)."""
    ux, uy = DIRECTIONS[direction]
    return {
        "name": f"limit_{direction}_{duration:g}",
        "robot": str(ROOT / "configs/robots/pepper.yaml"),
        "controller": str(controller.resolve()),
        "duration": run_time,
        "pushes": [
            {"force": [force * ux, force * uy, 0.0], "height": HEIGHT, "start": START, "duration": duration}
        ],
    }


def run_result(
    controller: Path, direction: str, duration: float, force: float, backend: str, run_time: float
):
    """The :class:`~toolbox.experiments.runner.RunResult` of one trial."""
    sc = parse_scenario(scenario_data(controller, direction, duration, force, run_time), ROOT / "scenarios")
    return run_scenario(sc, backend=backend, mpcs=mpcs_for(sc))


def run_summary(
    controller: Path, direction: str, duration: float, force: float, backend: str, run_time: float
):
    """The run summary of one trial."""
    return run_result(controller, direction, duration, force, backend, run_time).summary


def trial(controller: Path, direction: str, duration: float, force: float, backend: str, run_time: float):
    """(recovered, psi_dot_d, psi_dot_impact, log) of one run."""
    r = run_result(controller, direction, duration, force, backend, run_time)
    s = r.summary
    return bool(s["recovered"]), float(s["psi_dot_d"]), s["psi_dot_impact"], r.log


def grid(
    controller: Path, direction: str, duration: float, forces: list[float], backend: str, run_time: float
):
    """Each force of ``forces`` once: 'R' recovered, 'F' fell, 'n' neither (not recovered), and the
    largest touchdown rate |ψ̇_i| of the recovered runs (rad/s, nan if none)."""
    marks, worst = [], math.nan
    for f in forces:
        s = run_summary(controller, direction, duration, f, backend, run_time)
        marks.append("R" if s["recovered"] else ("F" if s["fell"] else "n"))
        if s["recovered"] and s["psi_dot_impact"] is not None:
            worst = abs(s["psi_dot_impact"]) if math.isnan(worst) else max(worst, abs(s["psi_dot_impact"]))
    return marks, worst


def open_loop_psi_dot(direction: str, duration: float, force: float, backend: str) -> float:
    """ψ̇ at the end of the same push with the controller off (zero commands: the wheels hold), rad/s."""
    from toolbox.experiments.runner import make_plant
    from toolbox.model.config import load_robot
    from toolbox.model.robot import Robot
    from toolbox.plants.base import Command, Push

    robot = Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))
    options = {"estimator": False} if backend == "pybullet" else {}
    plant = make_plant(backend, robot, **options)
    ux, uy = DIRECTIONS[direction]
    pushes = [Push(force=(force * ux, force * uy, 0.0), height=HEIGHT, start=START, duration=duration)]
    plant.reset()
    dt = 0.01
    for _ in range(int(round((START + duration) / dt))):
        plant.step(Command(), dt, pushes)
    return float(plant.truth().psi_dot)


def bisect(
    controller: Path,
    direction: str,
    duration: float,
    backend: str,
    lo: float,
    hi: float,
    tolerance: float,
    run_time: float,
) -> dict:
    """Largest recovered force in [lo, hi] by bisection (lo must recover, hi must not; else widened)."""
    ok_lo = trial(controller, direction, duration, lo, backend, run_time)
    n = 1
    while not ok_lo[0] and lo > 5.0:
        hi, lo = lo, lo / 2
        ok_lo = trial(controller, direction, duration, lo, backend, run_time)
        n += 1
    bad_hi = trial(controller, direction, duration, hi, backend, run_time)
    n += 1
    while bad_hi[0] and hi < 5000.0:
        lo, ok_lo, hi = hi, bad_hi, hi * 1.5
        bad_hi = trial(controller, direction, duration, hi, backend, run_time)
        n += 1
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        r = trial(controller, direction, duration, mid, backend, run_time)
        n += 1
        if r[0]:
            lo, ok_lo = mid, r
        else:
            hi, bad_hi = mid, r
    return {
        "force": lo,
        "psi_dot_d": ok_lo[1],
        "impact": ok_lo[2],
        "fails_at": hi,
        "fails_psi_dot_d": bad_hi[1],
        "trials": n,
        "recovered_lo": ok_lo[0],
        "log": ok_lo[3],
    }


def rigid_ratio(controller: Path, duration: float, log) -> dict:
    """The rigid-body recovery ratio of the run ``log`` (:mod:`toolbox.viability.free_state`)."""
    from toolbox.model.config import load_controller, load_robot
    from toolbox.model.robot import Robot
    from toolbox.viability import ViabilityLimits
    from toolbox.viability.free_state import rigid_recovery_ratio

    robot = Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))
    ctrl = load_controller(controller)
    r = rigid_recovery_ratio(
        log, robot, START + duration, lambda axis: ViabilityLimits.from_configs(robot, ctrl, axis)
    )
    st = r.state
    return {
        "delay": st.t - st.push_end,
        "psi": st.psi,
        "psi_dot": st.psi_dot,
        "base_velocity": st.base_velocity,
        "limit": r.limit.psi_dot_max,
        "status": r.limit.status,
        "touchdown_time": r.limit.touchdown_time,
        "ratio": r.ratio,
        "clipped": ",".join(st.clipped) or "-",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--controllers",
        nargs="+",
        type=Path,
        default=[ROOT / "configs/controllers/paper.yaml", ROOT / "configs/controllers/recovery.yaml"],
    )
    ap.add_argument("--backend", default="reduced", choices=["reduced", "pybullet"])
    ap.add_argument(
        "--cases", nargs="+", default=["behind_0.05"], help=f"cases among {sorted(CASES)} or 'all'"
    )
    ap.add_argument("--tolerance", type=float, default=5.0, help="width of the final force bracket, N")
    ap.add_argument("--low", type=float, default=150.0, help="first recovered guess, N")
    ap.add_argument("--high", type=float, default=600.0, help="first fallen guess, N")
    ap.add_argument("--duration", type=float, default=4.0, help="simulated time of each run, s")
    ap.add_argument(
        "--grid",
        nargs="+",
        type=float,
        default=None,
        help="instead of the bisection, run each of these forces (N) once per case and controller and "
        "print R (recovered), F (fell) or n (neither): the outcome need not be monotonic in the force",
    )
    args = ap.parse_args(argv)
    cases = sorted(CASES) if args.cases == ["all"] else args.cases
    for c in cases:
        if c not in CASES:
            ap.error(f"--cases: {c!r} is not one of {sorted(CASES)} or 'all'")
    print(
        f"backend {args.backend}; constant pushes at {HEIGHT} m from {START} s; bracket {args.tolerance} N"
    )
    print(
        f"viability limit: {VIABLE_BEHIND_005} rad/s for behind_0.05 on the reduced plant (two-mass OCP "
        "constant; on PyBullet the rigid ratio)"
    )
    if args.grid is not None:
        print(f"force grid [N]: {' '.join(f'{f:g}' for f in args.grid)}")
        for case in cases:
            direction, duration = CASES[case]
            for ctrl in args.controllers:
                marks, worst = grid(ctrl, direction, duration, args.grid, args.backend, args.duration)
                best = max((f for f, m in zip(args.grid, marks, strict=True) if m == "R"), default=math.nan)
                print(
                    f"{case:<14} {ctrl.stem:<18} {' '.join(marks)}  largest recovered {best:g} N, "
                    f"max |psi_dot_i| {worst:.2f} rad/s",
                    flush=True,
                )
        return 0
    rigid = args.backend == "pybullet"
    header = (
        f"{'case':<14} {'controller':<14} {'F_rec [N]':>9} {'psi_dot_d':>9} {'ratio':>6} "
        f"{'impact':>7} {'F_fail [N]':>10} {'psi_d_ol':>8} {'trials':>6} {'wall [s]':>8}"
    )
    if rigid:
        header += (
            f" | {'t_free':>6} {'psi_free':>8} {'psid_free':>9} {'v_free':>6} {'lim_rigid':>9} "
            f"{'T_lim':>5} {'rigid_ratio':>11} clipped"
        )
    print(header)
    print("-" * len(header))
    for case in cases:
        direction, duration = CASES[case]
        # 0.05 s pushes need forces ~5x those of 0.2-0.5 s pushes
        scale = 1.0 if duration <= 0.05 else 0.25
        for ctrl in args.controllers:
            t0 = time.perf_counter()
            r = bisect(
                ctrl,
                direction,
                duration,
                args.backend,
                args.low * scale,
                args.high * scale,
                args.tolerance * (1.0 if scale == 1.0 else 0.5),
                args.duration,
            )
            wall = time.perf_counter() - t0
            # the constant is the two-mass model's: a ratio of the reduced plant's runs only
            reduced_behind = case == "behind_0.05" and args.backend == "reduced"
            ratio = r["psi_dot_d"] / VIABLE_BEHIND_005 if reduced_behind else float("nan")
            impact = "-" if r["impact"] is None else f"{r['impact']:.2f}"
            ol = open_loop_psi_dot(direction, duration, r["force"], args.backend)
            line = (
                f"{case:<14} {ctrl.stem:<14} {r['force']:9.1f} {r['psi_dot_d']:9.3f} {ratio:6.3f} "
                f"{impact:>7} {r['fails_at']:10.1f} {ol:8.3f} {r['trials']:6d} {wall:8.1f}"
            )
            if rigid and r["recovered_lo"]:
                from toolbox.exceptions import ConfigError

                try:
                    q = rigid_ratio(ctrl, duration, r["log"])
                except ConfigError as exc:  # e.g. the tilt axis changes before the rate falls
                    print(f"{line} | no rigid ratio: {exc}", flush=True)
                    continue
                line += (
                    f" | {q['delay']:6.2f} {q['psi']:8.3f} {q['psi_dot']:9.3f} {q['base_velocity']:6.2f} "
                    f"{q['limit']:9.3f} {q['touchdown_time']:5.2f} {q['ratio']:11.3f} {q['clipped']}"
                    + ("" if q["status"] != "failed" else " (limit failed)")
                )
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
