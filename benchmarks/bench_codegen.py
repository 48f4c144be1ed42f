"""Time of one controller step, exported C (pure C loop) against the Python controller, per mode.

Usage: python benchmarks/bench_codegen.py [--export DIR] [--repeat 20] [--python-repeat 3]
                                          [--robot FILE] [--controller FILE | --nonlinear]
                                          [--adversarial 400] [--jobs N] [--json FILE]

Both replay the same measured states: those of the shipped scenarios (``scenarios/*.yaml``) and of a
turning run, recorded in closed loop with the Python controller on the reduced model. The C side is
``build/bench`` of the export (``clock_gettime`` around each ``<prefix>_step`` call, the states
replayed ``--repeat`` times); ``build/bench_alloc`` counts the heap calls inside the step. The Python
side times ``Controller.step`` with ``time.perf_counter``. A step is filed under the supervisor state
it ends in (the MPC it solved; 'fallen' solves none). Without ``--export`` the configs are exported
into a temporary folder and built with ``-O2`` first (a few minutes).

Per mode it prints the C median, p99, the largest time of any call, the worst state (the largest, over
the states, of a state's fastest call over the repeats: its own cost, without the machine's
preemptions), the most DAQP iterations of one step, and the heap calls per step. The worst case is
also searched over adversarial states (``--adversarial N``): N random falling/tilting and N random
no-tilt states of :func:`toolbox.mpc.sampling.random_state` (each after a reset), and the recorded runs
with their CoM positions and velocities perturbed (the supervisor goes through the same states); the
states that took the most DAQP iterations are listed.

``--nonlinear`` benchmarks ``configs/controllers/paper_nonlinear.yaml`` (``tilt.model: nonlinear``):
the 'tilt' row is then the nonlinear tilt MPC's step (real-time iteration SQP, its cold starts and
fallbacks), C against Python.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from toolbox.control.controller import build_mpcs
from toolbox.control.supervisor import STATES
from toolbox.export import export_controller
from toolbox.export.verify import (
    Recording,
    new_controller,
    record_scenarios,
    run_make,
    shipped_scenarios,
    turning_scenario,
    write_state_csv,
)
from toolbox.model.config import AXIS_NAMES, load_controller, load_robot
from toolbox.model.robot import Robot
from toolbox.mpc.sampling import random_state
from toolbox.plants.base import PlantState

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


def adversarial_recordings(recordings: list, n_random: int, seed: int = 14) -> list:
    """Candidates for the worst case: ``n_random`` random tilting states (ψ ∈ [0, 0.2] rad, ψ̇ ∈
    [-0.5, 1.2] rad/s, any axis) and as many no-tilt states, each its own run (after a reset), and
    every recorded run with its CoM positions (σ 3 cm) and velocities (σ 0.15 m/s) perturbed."""
    rng = np.random.default_rng(seed)
    out = []
    for mode in ("tilt", "no_tilt"):
        for i in range(n_random):
            st, ref = random_state(rng, mode)
            axis = AXIS_NAMES[rng.integers(3)] if mode == "tilt" else None
            psi = st.psi if mode == "tilt" else np.zeros(3)
            s = PlantState(0.0, st.b, st.c, st.yaw, st.yaw_rate, axis, psi[0], psi[1], psi[2])
            out.append(Recording(f"random_{mode}_{i}", [s], ref))
    for rec in recordings:
        states = []
        for s in rec.states:
            b, c = np.array(s.b, float), np.array(s.c, float)
            for m in (b, c):
                m[:, 0] += rng.normal(0, 0.03, 2)
                m[:, 1] += rng.normal(0, 0.15, 2)
            states.append(
                PlantState(
                    s.t, b, c, s.yaw, s.yaw_rate, s.tilt_axis, s.psi, s.psi_dot, s.psi_ddot, fallen=s.fallen
                )
            )
        out.append(Recording(f"{rec.name}_perturbed", states, rec.references, rec.yaw_rate_reference))
    return out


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
    ap.add_argument("--adversarial", type=int, default=400, help="random states per kind (0: none)")
    ap.add_argument(
        "--no-warm-start",
        action="store_true",
        help="skip the comparison with a build seeding each QP with its previous active set (WARM_START=1)",
    )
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
    if not args.no_warm_start:
        # the same objects, src/<prefix>_daqp.c alone rebuilt with WARM_START=1
        warm_dir = folder / "build-warm"
        if warm_dir.exists():
            shutil.rmtree(warm_dir)
        shutil.copytree(folder / "build", warm_dir, symlinks=True)
        (warm_dir / "src" / f"{prefix}_daqp.o").unlink()
        for stale in ("bench", "bench_alloc", "example", f"lib{prefix}.a", f"lib{prefix}.so"):
            (warm_dir / stale).unlink(missing_ok=True)
        run_make(
            folder, "build-warm/bench", jobs=args.jobs, variables={"BUILD": "build-warm", "WARM_START": "1"}
        )

    scenarios = [*shipped_scenarios(), turning_scenario(robot_cfg, ctrl)]
    recordings = record_scenarios(scenarios, robot_cfg, ctrl, mpcs)
    states_csv = folder / "build" / "bench_states.csv"
    n = write_state_csv(states_csv, recordings)

    def run(exe: str, repeat: int, csv: Path = states_csv, *extra: str, build: str = "build") -> dict:
        proc = subprocess.run(
            [str(folder / build / exe), str(csv), str(repeat), *extra],
            capture_output=True,
            text=True,
            check=True,
        )
        return json.loads(proc.stdout)

    c = run("bench", args.repeat)["modes"]
    allocs = run("bench_alloc", 1)["modes"]
    stack = json.loads(
        subprocess.run(
            [str(folder / "build" / "bench"), str(states_csv), "--stack"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    warm = None if args.no_warm_start else run("bench", args.repeat, build="build-warm")["modes"]
    adv, top, adv_warm = {}, [], None
    if args.adversarial > 0:
        adv_csv, per_step = folder / "build" / "adversarial_states.csv", folder / "build" / "adversarial.csv"
        n_adv = write_state_csv(adv_csv, adversarial_recordings(recordings, args.adversarial))
        adv = run("bench", 3, adv_csv, "--per-step", str(per_step))["modes"]
        adv_warm = None if warm is None else run("bench", 3, adv_csv, build="build-warm")["modes"]
        rows = [ln.split(",") for ln in per_step.read_text().splitlines()[1:]]
        top = sorted(rows, key=lambda r: -int(r[3]))[:8]
    py = python_times(robot, ctrl, mpcs, recordings, args.python_repeat)

    print(
        f"{prefix}: N = {ctrl.horizon}, T = {ctrl.sampling_period} s, tilt model {ctrl.tilt.model}; "
        f"{n} recorded states "
        f"({len(recordings)} runs), C x{args.repeat}, Python x{args.python_repeat}"
    )
    head = (
        f"{'mode':<9}{'steps':>7}{'C median':>10}{'C p99':>9}{'C max':>9}{'worst':>9}{'iter':>6}"
        f"{'Py median':>11}{'ratio':>8}{'allocs/step':>13}"
    )
    print(head + "\n" + f"{'':<16}{'[us]':>10}{'[us]':>9}{'[us]':>9}{'[us]':>9}{'':>6}{'[us]':>11}")
    figures = {
        "prefix": prefix,
        "horizon": ctrl.horizon,
        "tilt_model": ctrl.tilt.model,
        "states": n,
        "modes": {},
        "adversarial": {},
    }
    for mode in STATES:
        if mode not in c or not py[mode]:
            continue
        cm = c[mode]
        pm, p90 = float(np.median(py[mode])) * 1e6, float(np.percentile(py[mode], 90)) * 1e6
        ratio = pm / cm["median_us"]
        a = allocs.get(mode, {}).get("allocs_per_step", float("nan"))
        print(
            f"{mode:<9}{cm['n'] // args.repeat:>7}{cm['median_us']:>10.1f}{cm['p99_us']:>9.1f}"
            f"{cm['max_us']:>9.1f}{cm['worst_state_us']:>9.1f}{cm['max_qp_iterations']:>6}"
            f"{pm:>11.1f}{ratio:>7.1f}x{a:>13.1f}"
        )
        figures["modes"][mode] = {
            "c_median_us": cm["median_us"],
            "c_p90_us": cm["p90_us"],
            "c_p99_us": cm["p99_us"],
            "c_max_us": cm["max_us"],
            "c_worst_state_us": cm["worst_state_us"],
            "max_qp_iterations": cm["max_qp_iterations"],
            "python_median_us": pm,
            "python_p90_us": p90,
            "ratio_median": ratio,
            "mallocs_per_step": a,
            "frees_per_step": allocs.get(mode, {}).get("frees_per_step"),
        }
    if adv:
        print(f"adversarial: {n_adv} states (C x3): worst state [us] and most DAQP iterations of a step")
        for mode, m in adv.items():
            print(
                f"  {mode:<9}{m['n'] // 3:>7} steps  median {m['median_us']:.1f}  p99 {m['p99_us']:.1f}  "
                f"worst state {m['worst_state_us']:.1f}  max iterations {m['max_qp_iterations']}"
            )
            figures["adversarial"][mode] = m
        print("  most iterations: " + ", ".join(f"{r[1]} {r[3]} it {r[2]} us" for r in top))
        figures["adversarial_top"] = [
            {"row": int(r[0]), "state": r[1], "best_us": float(r[2]), "qp_iterations": int(r[3])} for r in top
        ]
    print(f"stack used by {prefix}_step over the recorded states: {stack['step_stack_bytes']} bytes")
    figures["step_stack_bytes"] = stack["step_stack_bytes"]
    if warm is not None:
        print("warm starts (WARM_START=1) against cold, C [us] (ratio cold / warm):")
        figures["warm_start"] = {}
        sets = [("recorded", c, warm)] + ([("adversarial", adv, adv_warm)] if adv else [])
        for label, cold_m, warm_m in sets:
            for mode in ("no_tilt", "tilt", "landing"):
                if mode not in cold_m or mode not in warm_m:
                    continue
                a, b = cold_m[mode], warm_m[mode]
                cells = "  ".join(
                    f"{q} {a[q + '_us']:.1f} / {b[q + '_us']:.1f} ({a[q + '_us'] / b[q + '_us']:.2f})"
                    for q in ("median", "p90", "p99", "worst_state")
                )
                print(
                    f"  {label:<12}{mode:<9}{cells}  iterations {a['max_qp_iterations']} / "
                    f"{b['max_qp_iterations']}"
                )
                figures["warm_start"][f"{label}_{mode}"] = {"cold": a, "warm": b}
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
