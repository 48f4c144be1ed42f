"""How often the tilt QP as posed (all constraints hard) is feasible on random falling states.

States: :func:`toolbox.mpc.sampling.random_state` (mode 'tilt'), kept when they are *falling*: with zero
jerks the MPC's own prediction of ψ never comes back to 0 over the horizon and ends above ψ₀ (the robot
tips over without help). For each controller config the tilt MPC about the front axis solves the same
states; a state counts as feasible when the hard QP is solved (``plan.fallback == 'none'``), else the
controller takes the soft fallback.

    python benchmarks/bench_tilt_feasibility.py [--states 300] [--controllers FILE ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from toolbox.model.config import load_controller, load_robot
from toolbox.model.robot import Robot
from toolbox.mpc.sampling import random_state
from toolbox.mpc.solve_mpc import build_mpc
from toolbox.mpc.state import pack_parameters

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=300, help="random tilt states drawn (falling ones kept)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--controllers",
        nargs="+",
        type=Path,
        default=[ROOT / "configs/controllers/paper.yaml", ROOT / "configs/controllers/recovery.yaml"],
    )
    args = ap.parse_args(argv)
    robot = Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))
    print(f"{'controller':<16}{'falling states':>15}{'hard feasible':>15}{'share':>8}")
    for path in args.controllers:
        mpc = build_mpc(robot, load_controller(path), "tilt", "front")
        rng = np.random.default_rng(args.seed)
        falling = feasible = 0
        for _ in range(args.states):
            state, _refs = random_state(rng, "tilt")
            p = pack_parameters(state, None, np.empty(mpc.hard.n_p))
            traj = mpc.hard.outputs(np.zeros(mpc.hard.n_decision), p).full().ravel()
            psi = traj[mpc.hard.output_slices["psi"][0]]
            if psi.min() <= 0.0 or psi[-1] <= state.psi[0]:
                continue
            falling += 1
            mpc.reset()
            feasible += mpc.solve(state).fallback == "none"
        share = feasible / falling if falling else float("nan")
        print(f"{path.stem:<16}{falling:>15d}{feasible:>15d}{share:>8.1%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
