"""How far the reduced plant is from the rigid body (PyBullet), per mechanics option of the reduced plant.

The pushes of issue 16, paper controller (``configs/controllers/paper.yaml``), robot standing, pushes
from behind (+x) on the robot's line at the given height, starting at t = 0.2 s, runs of ``--duration``
s (default 4):

* **limit**: the largest recovered 0.05 s constant push at 0.9 m, by bisection on the force (bracket
  narrower than ``--tolerance`` N, default 10; the bracket is widened if its ends do not recover / fall);
* **low**: a 250 N half-sine of 0.15 s at 0.4 m;
* **medium**: a 100 N half-sine of 0.2 s at 0.9 m.

Each row is run on the reduced plant once per ``ReducedPlantConfig.model`` (``ideal``: the paper's two
point masses about the ground edge; ``inertia``: plus the bodies' rotational inertias; ``axle``: the
pivot at the wheel axle instead; ``rigid``: both) and on PyBullet (``--no-pybullet`` to skip it).
Printed: the largest recovered force and the smallest fallen one, or per push ψ_max (true tilt, rad),
the peak true ψ̇ (rad/s) and its time (s), ψ̇ at the push end, the outcome and the supervisor's states;
then the real-time factor of each option: of the closed loop (the medium push, best of the runs of the
table) and of the plant alone (zero command, the medium push, 2 s of 10 ms steps, best of three;
target ≥ 10×).

    nice -n 10 python benchmarks/bench_plant_agreement.py                   # everything (25–45 s)
    nice -n 10 python benchmarks/bench_plant_agreement.py --rows low,medium --no-pybullet
    nice -n 10 python benchmarks/bench_plant_agreement.py --models ideal --pybullet-options \
        '{"joint_effort_scale": 50}'                  # one effect switched on PyBullet: stiff hips

``--open-loop`` runs the pushes with the controller off instead (the 'limit' row at 300 N) and prints
ψ/ψ̇ at the push end and 0.1 s, 0.2 s later: the plants' mechanics without the closed loop.
``--grid`` runs instead the push grid of issue 16 (160 constant pushes from behind and from the side,
heights 0.3–1.1 m, durations 0.02–0.5 s, force · height · duration 4–16 N·m·s) on each model and on
PyBullet, and prints per model the share of pushes with PyBullet's outcome and, where both recover,
of ψ_max within 20 % (the issue's targets: 90 % and within 20 %), then the disagreeing pushes.
A model ``MODEL+yield`` (e.g. ``rigid+yield``) is the model with the leg joints' effort limits
(``upper_body_joints: effort_limited``: the upper body yields as a pendulum when a hip or knee saturates);
``+wheels`` (e.g. ``rigid+yield+wheels``) adds the wheels' velocity loop with its force caps and the
traction limit μN (``base_drive: wheel_loop``: the base yields to the pushes as on PyBullet);
``--reduced-options`` adds ReducedPlantConfig fields to every reduced column.
``--pybullet-options`` passes PybulletPlantConfig fields to the PyBullet column (the
``plant: {pybullet: ...}`` section of the runs' scenario), to switch one effect at a time there.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from toolbox.experiments.runner import run_scenario  # noqa: E402
from toolbox.experiments.scenario import mpcs_for, parse_scenario  # noqa: E402

MODELS = ("ideal", "inertia", "axle", "rigid")
YIELD_SUFFIX = "+yield"  # e.g. 'rigid+yield': the model with upper_body_joints: effort_limited
WHEELS_SUFFIX = "+wheels"  # e.g. 'rigid+yield+wheels': and with base_drive: wheel_loop
START = 0.2  # s
PUSHES = {  # name: (duration s, height m, profile, force N or None for the bisection)
    "limit": (0.05, 0.9, "constant", None),
    "low": (0.15, 0.4, "half_sine", 250.0),
    "medium": (0.2, 0.9, "half_sine", 100.0),
}
BRACKET = (200.0, 500.0)  # N, first bracket of the bisection


PYBULLET_OPTIONS: dict = {}
"""PybulletPlantConfig fields of the PyBullet column (``--pybullet-options``)."""
REDUCED_OPTIONS: dict = {}
"""ReducedPlantConfig fields added to every reduced-plant column (``--reduced-options``)."""


def reduced_options(name: str) -> dict:
    """ReducedPlantConfig fields of a reduced-plant column: ``MODEL`` with optional suffixes ``+yield``
    (the leg joints' effort limits, ``upper_body_joints: effort_limited``) and ``+wheels`` (the wheels'
    velocity loop, ``base_drive: wheel_loop``), plus ``--reduced-options``."""
    base, *suffixes = name.split("+")
    out = {"model": base, **REDUCED_OPTIONS}
    if YIELD_SUFFIX[1:] in suffixes:
        out["upper_body_joints"] = "effort_limited"
    if WHEELS_SUFFIX[1:] in suffixes:
        out["base_drive"] = "wheel_loop"
    return out


def model_base(name: str) -> str | None:
    """The model of a column name ``MODEL[+yield][+wheels]``, or None if a suffix is unknown."""
    base, *suffixes = name.split("+")
    return base if set(suffixes) <= {YIELD_SUFFIX[1:], WHEELS_SUFFIX[1:]} else None


def run(row: str, force: float, backend: str, model: str | None, run_time: float) -> dict:
    """One run of a row's push: the summary, plus the peak true ψ̇ and its time."""
    duration, height, profile, _ = PUSHES[row]
    return run_push((force, 0.0), height, duration, profile, backend, model, run_time)


def run_push(
    force_xy: tuple[float, float],
    height: float,
    duration: float,
    profile: str,
    backend: str,
    model: str | None,
    run_time: float,
) -> dict:
    """One run of one push (world force (fx, fy) N at ``height`` m from ``START`` for ``duration`` s):
    the summary, plus the peak true ψ̇ (rad/s) and its time (s)."""
    data = {
        "name": "agreement",
        "robot": str(ROOT / "configs/robots/pepper.yaml"),
        "controller": str(ROOT / "configs/controllers/paper.yaml"),
        "duration": run_time,
        "pushes": [
            {
                "force": [float(force_xy[0]), float(force_xy[1]), 0.0],
                "height": height,
                "start": START,
                "duration": duration,
                "profile": profile,
            }
        ],
    }
    if model is not None:
        data["plant"] = {"reduced": reduced_options(model)}
    elif PYBULLET_OPTIONS:
        data["plant"] = {"pybullet": dict(PYBULLET_OPTIONS)}
    sc = parse_scenario(data, ROOT / "scenarios")
    result = run_scenario(sc, backend=backend, mpcs=mpcs_for(sc))
    s = dict(result.summary)
    k = int(np.argmax(result.log["psi_dot"]))
    s["psi_dot_peak"], s["t_psi_dot_peak"] = float(result.log["psi_dot"][k]), float(result.log["t"][k])
    return s


GRID_HEIGHTS = (0.3, 0.5, 0.7, 0.9, 1.1)  # m
GRID_DURATIONS = (0.02, 0.05, 0.2, 0.5)  # s
GRID_MOMENT_IMPULSES = (4.0, 8.0, 12.0, 16.0)  # N·m·s: F = this / (height · duration), constant pushes
GRID_DIRECTIONS = {"behind": (1.0, 0.0), "side": (0.0, 1.0)}
PSI_TOLERANCE = 0.2  # relative ψ_max agreement where both plants recover


def push_grid(models: list[str], run_time: float) -> int:
    """The push grid on each reduced-plant model and on PyBullet: per model the share of pushes with the
    same outcome (recovered or not) as PyBullet and, where both recover, the share with ψ_max within
    20 %; then the pushes where the outcome differs."""
    cells = [
        (direction, h, dur, m_imp / (h * dur))
        for direction in GRID_DIRECTIONS
        for h in GRID_HEIGHTS
        for dur in GRID_DURATIONS
        for m_imp in GRID_MOMENT_IMPULSES
    ]
    results: dict[str, list[dict]] = {name: [] for name in (*models, "pybullet")}
    for direction, h, dur, force in cells:
        ux, uy = GRID_DIRECTIONS[direction]
        f = (force * ux, force * uy)
        for name in results:
            backend, model = ("pybullet", None) if name == "pybullet" else ("reduced", name)
            results[name].append(run_push(f, h, dur, "constant", backend, model, run_time))
    truth = results["pybullet"]
    print(
        f"push grid: {len(cells)} constant pushes (from behind and from the side; heights {GRID_HEIGHTS} m,"
    )
    print(f"durations {GRID_DURATIONS} s, force · height · duration {GRID_MOMENT_IMPULSES} N·m·s)")
    print(f"PyBullet recovers {sum(bool(s['recovered']) for s in truth)} of {len(cells)}")
    print("| reduced model | recovered | same outcome as PyBullet | ψ_max within 20 % (both recover) |")
    print("| --- | --- | --- | --- |")
    for model in models:
        ours = results[model]
        same = sum(bool(a["recovered"]) == bool(b["recovered"]) for a, b in zip(ours, truth, strict=True))
        both = [(a, b) for a, b in zip(ours, truth, strict=True) if a["recovered"] and b["recovered"]]
        close = sum(abs(a["psi_max"] - b["psi_max"]) <= PSI_TOLERANCE * b["psi_max"] for a, b in both)
        rec = sum(bool(a["recovered"]) for a in ours)
        print(
            f"| {model} | {rec} | {same} of {len(cells)} ({same / len(cells):.0%}) | "
            f"{close} of {len(both)} ({close / max(len(both), 1):.0%}) |"
        )
    print()
    print("pushes with another outcome than PyBullet's (direction, height m, duration s, force N: PyBullet /")
    print("models; R recovered, F fell, g the supervisor gave up standing, n not recovered)")

    def mark(s: dict) -> str:
        return {"recovered": "R", "fell": "F", "gave_up_standing": "g"}.get(s["outcome"], "n")

    for i, (direction, h, dur, force) in enumerate(cells):
        marks = [mark(results[m][i]) for m in models]
        p = mark(truth[i])
        if any((m == "R") != (p == "R") for m in marks):
            print(f"  {direction} {h:g} {dur:g} {force:.0f}: {p} / " + " ".join(marks))
    return 0


def bisect(backend: str, model: str | None, tolerance: float, run_time: float) -> dict:
    """Largest recovered force of the 'limit' push (lo recovers, hi does not)."""
    lo, hi = BRACKET
    n = 0

    def ok(force: float) -> bool:
        nonlocal n
        n += 1
        return bool(run("limit", force, backend, model, run_time)["recovered"])

    while not ok(lo) and lo > 20.0:
        hi, lo = lo, lo / 1.5
    while ok(hi) and hi < 3000.0:
        lo, hi = hi, hi * 1.5
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return {"recovered": lo, "fails": hi, "trials": n}


LIMIT_OPEN_LOOP_FORCE = 300.0  # N, the 'limit' push's force in the open-loop table


def open_loop(row: str, backend: str, model: str | None) -> str:
    """The push of ``row`` with the controller off (zero command: the wheels hold, the upper body
    stays): ψ (rad) and ψ̇ (rad/s) at the push end and 0.1 s, 0.2 s after it (true state)."""
    from toolbox.experiments.runner import make_plant
    from toolbox.model.config import load_robot
    from toolbox.model.robot import Robot
    from toolbox.plants.base import Command, Push

    robot = Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))
    if backend == "reduced":
        from toolbox.plants.reduced import ReducedPlantConfig

        plant = make_plant("reduced", robot, config=ReducedPlantConfig(**reduced_options(model)))
    else:
        from toolbox.plants.pybullet.options import PybulletPlantConfig

        plant = make_plant("pybullet", robot, estimator=False, config=PybulletPlantConfig(**PYBULLET_OPTIONS))
    duration, height, profile, force = PUSHES[row]
    force = LIMIT_OPEN_LOOP_FORCE if force is None else force
    pushes = [Push(force=(force, 0.0, 0.0), height=height, start=START, duration=duration, profile=profile)]
    plant.reset()
    dt, marks, out = 0.01, [START + duration + k * 0.1 for k in range(3)], []
    for mark in marks:
        while plant.truth().t < mark - 1e-9:
            plant.step(Command(), dt, pushes)
        s = plant.truth()
        out.append(f"{s.psi:.3f}/{s.psi_dot:.2f}")
    plant.close()
    return " ".join(out)


def plant_rtf(model: str) -> float:
    """Real-time factor of the reduced plant alone (zero command, the medium push, 2 s, best of three)."""
    from toolbox.model.config import load_robot
    from toolbox.model.robot import Robot
    from toolbox.plants.base import Command, Push
    from toolbox.plants.reduced import ReducedPlant, ReducedPlantConfig

    robot = Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))
    plant = ReducedPlant(robot, ReducedPlantConfig(**reduced_options(model)))
    duration, height, profile, force = PUSHES["medium"]
    push = [Push(force=(force, 0.0, 0.0), height=height, start=START, duration=duration, profile=profile)]
    best = 0.0
    for _ in range(3):
        plant.reset()
        t0 = time.perf_counter()
        for _ in range(200):
            plant.step(Command(), 0.01, push)
        best = max(best, 2.0 / (time.perf_counter() - t0))
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default="limit,low,medium", help="comma-separated rows of: limit, low, medium")
    ap.add_argument(
        "--models",
        default=",".join(MODELS),
        help="reduced-plant models, comma-separated, each optionally with '+yield' (joints' effort limits) "
        "and '+wheels' (the wheels' velocity loop)",
    )
    ap.add_argument(
        "--reduced-options",
        default="{}",
        help="ReducedPlantConfig fields of every reduced column, JSON ('{\"joint_effort_scale\": 2}')",
    )
    ap.add_argument("--no-pybullet", action="store_true", help="skip the PyBullet column")
    ap.add_argument(
        "--pybullet-options",
        default="{}",
        help="PybulletPlantConfig fields of the PyBullet column, JSON (e.g. '{\"joint_effort_scale\": 50}')",
    )
    ap.add_argument(
        "--open-loop",
        action="store_true",
        help="instead: each push with the controller off, ψ/ψ̇ at its end and 0.1, 0.2 s later",
    )
    ap.add_argument(
        "--grid",
        action="store_true",
        help="instead: the push grid (from behind and the side, heights 0.3–1.1 m, 0.02–0.5 s) on each "
        "model and on PyBullet, the share of the same outcomes and of ψ_max within 20 %%",
    )
    ap.add_argument("--tolerance", type=float, default=10.0, help="bisection tolerance, N")
    ap.add_argument("--duration", type=float, default=4.0, help="run duration, s")
    args = ap.parse_args(argv)
    rows = [r for r in args.rows.split(",") if r]
    models = [m for m in args.models.split(",") if m]
    bases = [model_base(m) for m in models]
    for name, allowed, given in (("--rows", PUSHES, rows), ("--models", MODELS, bases)):
        bad = [x for x in given if x not in allowed]
        if bad:
            print(f"{name}: unknown {bad}, allowed {list(allowed)}", file=sys.stderr)
            return 2
    PYBULLET_OPTIONS.update(json.loads(args.pybullet_options))
    REDUCED_OPTIONS.update(json.loads(args.reduced_options))
    if args.grid:
        return push_grid(models, args.duration)
    columns = [("reduced", m) for m in models] + ([] if args.no_pybullet else [("pybullet", None)])
    if args.open_loop:
        print("controller off; ψ [rad]/ψ̇ [rad/s] at the push end, +0.1 s, +0.2 s")
        print("| push | " + " | ".join(m or "pybullet" for _, m in columns) + " |")
        print("| --- |" + " --- |" * len(columns))
        for row in rows:
            duration, height, profile, force = PUSHES[row]
            force = LIMIT_OPEN_LOOP_FORCE if force is None else force
            cells = [open_loop(row, backend, model) for backend, model in columns]
            label = f"{row}: {force:g} N {profile} {duration:g} s at {height:g} m"
            print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
        return 0
    closed_rtf: dict[str, float] = {}
    t_start = time.perf_counter()
    print("| push | " + " | ".join(m or "pybullet" for _, m in columns) + " |")
    print("| --- |" + " --- |" * len(columns))
    for row in rows:
        cells = []
        for backend, model in columns:
            if PUSHES[row][3] is None:
                r = bisect(backend, model, args.tolerance, args.duration)
                cells.append(f"{r['recovered']:.0f} N ({r['fails']:.0f} N falls)")
            else:
                s = run(row, PUSHES[row][3], backend, model, args.duration)
                cells.append(
                    f"ψ_max {s['psi_max']:.3f}, ψ̇ peak {s['psi_dot_peak']:.2f} "
                    f"at {s['t_psi_dot_peak']:.2f} s, ψ̇ at push end {s['psi_dot_d']:.2f}, {s['outcome']}, "
                    + "→".join(x["state"] for x in s["states"])
                )
                if backend == "reduced" and row == "medium":
                    closed_rtf[model] = s["realtime_factor"]
        duration, height, profile, force = PUSHES[row]
        what = "bisection" if force is None else f"{force:g} N"
        label = f"{row}: {what} {profile} {duration:g} s at {height:g} m"
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    print()
    for model in models:
        loop = f"closed loop {closed_rtf[model]:.1f}×, " if model in closed_rtf else ""
        print(f"real-time factor, reduced plant '{model}': {loop}plant alone {plant_rtf(model):.0f}×")
    print(f"wall time {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
