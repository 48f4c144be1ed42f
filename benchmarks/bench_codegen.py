"""Time of one controller step, exported C (pure C loop) against the Python controller, per mode.

Usage: python benchmarks/bench_codegen.py [--export DIR] [--repeat 20] [--python-repeat 3]
                                          [--robot FILE] [--controller FILE | --nonlinear]
                                          [--jobs N] [--json FILE]

Both replay the same measured states: those of the shipped scenarios (``scenarios/*.yaml``) and of a
turning run, recorded in closed loop with the Python controller on the reduced model. The C side is
``build/bench`` of the export (``clock_gettime`` around each ``<prefix>_step`` call, the states
replayed ``--repeat`` times); ``build/bench_alloc`` counts the heap calls inside the step. The Python
side times ``Controller.step`` with ``time.perf_counter``. A step is filed under the supervisor state
it ends in (the MPC it solved; 'fallen' solves none). Without ``--export`` the configs are exported
into a temporary folder and built with ``-O2`` first (a few minutes).

``--nonlinear`` benchmarks ``configs/controllers/paper_nonlinear.yaml`` (``tilt.model: nonlinear``):
the 'tilt' row is then the nonlinear tilt MPC's step (real-time iteration SQP, its cold starts and
fallbacks), C against Python.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from toolbox.control.controller import build_mpcs
from toolbox.control.supervisor import STATES
from toolbox.export import export_controller
from toolbox.export.verify import (
    new_controller,
    record_scenarios,
    run_make,
    shipped_scenarios,
    turning_scenario,
    write_state_csv,
)
from toolbox.model.config import load_controller, load_robot
from toolbox.model.robot import Robot

ROOT = Path(__file__).resolve().parents[1]


def python_times(robot, ctrl, mpcs, recordings, repeat: int) -> dict[str, list[float]]:
    """Wall time of ``Controller.step`` (s) per supervisor state after the step."""
    times: dict[str, list[float]] = {s: [] for s in STATES}
    for _ in range(repeat):
        for rec in recordings:
            controller = new_controller(robot, ctrl, rec, mpcs)
            for s in rec.states:
                t0 = time.perf_counter()
                out = controller.step(s.t, s)
                times[out.state].append(time.perf_counter() - t0)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--export", help="an existing export folder (built with `make bench bench-alloc`)")
    ap.add_argument("--robot", default=str(ROOT / "configs/robots/pepper.yaml"))
    ap.add_argument("--controller", default=str(ROOT / "configs/controllers/paper.yaml"))
    ap.add_argument(
        "--nonlinear",
        action="store_true",
        help="the controller configs/controllers/paper_nonlinear.yaml (tilt.model: nonlinear)",
    )
    ap.add_argument("--repeat", type=int, default=20, help="passes of the C loop over the states")
    ap.add_argument("--python-repeat", type=int, default=3, help="passes of the Python loop")
    ap.add_argument("--jobs", type=int, help="parallel compile jobs")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    if args.nonlinear:
        args.controller = str(ROOT / "configs/controllers/paper_nonlinear.yaml")

    robot_cfg, ctrl = load_robot(args.robot), load_controller(args.controller)
    robot = Robot(robot_cfg)
    mpcs = build_mpcs(robot, ctrl)
    tmp = None
    if args.export:
        folder = Path(args.export)
        prefix = json.loads((folder / "toolbox_export.json").read_text())["prefix"]
    else:
        tmp = tempfile.TemporaryDirectory(prefix="bench_codegen_")
        folder = Path(tmp.name) / "export"
        result, _ = export_controller(args.robot, args.controller, folder, example=False, mpcs=mpcs)
        prefix = result.prefix
    print(f"building {folder} (make bench bench-alloc, -O2)", flush=True)
    run_make(folder, "build/bench", "build/bench_alloc", jobs=args.jobs)

    scenarios = [*shipped_scenarios(), turning_scenario(robot_cfg, ctrl)]
    recordings = record_scenarios(scenarios, robot_cfg, ctrl, mpcs)
    states_csv = folder / "build" / "bench_states.csv"
    n = write_state_csv(states_csv, recordings)

    def run(exe: str, repeat: int) -> dict:
        proc = subprocess.run(
            [str(folder / "build" / exe), str(states_csv), str(repeat)],
            capture_output=True,
            text=True,
            check=True,
        )
        return json.loads(proc.stdout)

    c = run("bench", args.repeat)["modes"]
    allocs = run("bench_alloc", 1)["modes"]
    py = python_times(robot, ctrl, mpcs, recordings, args.python_repeat)

    print(
        f"{prefix}: N = {ctrl.horizon}, T = {ctrl.sampling_period} s, tilt model {ctrl.tilt.model}; "
        f"{n} recorded states "
        f"({len(recordings)} runs), C x{args.repeat}, Python x{args.python_repeat}"
    )
    head = (
        f"{'mode':<9}{'steps':>7}{'C median':>10}{'C p90':>9}{'Py median':>11}{'Py p90':>9}"
        f"{'ratio':>8}{'mallocs/step':>14}"
    )
    print(head + "\n" + f"{'':<16}{'[us]':>10}{'[us]':>9}{'[us]':>11}{'[us]':>9}")
    figures = {
        "prefix": prefix,
        "horizon": ctrl.horizon,
        "tilt_model": ctrl.tilt.model,
        "states": n,
        "modes": {},
    }
    for mode in STATES:
        if mode not in c or not py[mode]:
            continue
        pm, p90 = float(np.median(py[mode])) * 1e6, float(np.percentile(py[mode], 90)) * 1e6
        ratio = pm / c[mode]["median_us"]
        a = allocs.get(mode, {}).get("allocs_per_step", float("nan"))
        print(
            f"{mode:<9}{c[mode]['n'] // args.repeat:>7}{c[mode]['median_us']:>10.1f}{c[mode]['p90_us']:>9.1f}"
            f"{pm:>11.1f}{p90:>9.1f}{ratio:>7.1f}x{a:>14.1f}"
        )
        figures["modes"][mode] = {
            "c_median_us": c[mode]["median_us"],
            "c_p90_us": c[mode]["p90_us"],
            "python_median_us": pm,
            "python_p90_us": p90,
            "ratio_median": ratio,
            "mallocs_per_step": a,
            "frees_per_step": allocs.get(mode, {}).get("frees_per_step"),
        }
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
