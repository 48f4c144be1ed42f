"""How often the tilt QP as posed (all constraints hard) is feasible on random falling states.

States: :func:`toolbox.mpc.sampling.random_state` (mode 'tilt'), kept when they are *falling*: with zero
jerks the MPC's own prediction of ψ never comes back to 0 over the horizon and ends above ψ₀ (the robot
tips over without help). For each controller config the tilt MPC about the front axis solves the same
states; a state counts as feasible when the hard QP is solved (``plan.fallback == 'none'``), else the
controller takes the soft fallback.

``--classify`` says, for each state not solved hard, which constraints make it infeasible: the rows
(group and sample) a linear program violates when it minimises the total violation of all rows with
jerks bounded by ``--jerk`` m/s³ (the hard QP's rows from :func:`toolbox.mpc.tilt.tilt_definition`),
with the upper body's offset towards the tilt at the start.

    python benchmarks/bench_tilt_feasibility.py [--states 300] [--controllers FILE ...] [--classify]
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
from toolbox.mpc.tilt import tilt_definition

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
    ap.add_argument("--classify", action="store_true", help="name the violated rows of each infeasible state")
    ap.add_argument("--jerk", type=float, default=1e3, help="jerk bound of --classify, m/s^3")
    args = ap.parse_args(argv)
    robot = Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))
    print(f"{'controller':<16}{'falling states':>15}{'hard feasible':>15}{'share':>8}")
    for path in args.controllers:
        ctrl = load_controller(path)
        mpc = build_mpc(robot, ctrl, "tilt", "front")
        rows = _rows(robot, ctrl) if args.classify else None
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
            ok = mpc.solve(state).fallback == "none"
            feasible += ok
            if rows is not None and not ok:
                print(f"  {path.stem}: {_classify(rows, p, args.jerk, robot, state)}")
        share = feasible / falling if falling else float("nan")
        print(f"{path.stem:<16}{falling:>15d}{feasible:>15d}{share:>8.1%}")
    return 0


def _rows(robot, ctrl):
    """Per constraint group of the hard tilt QP: a Function p -> (A, a0, lb, ub) of its rows A x + a0."""
    import casadi as ca

    d = tilt_definition(robot, ctrl, "front")
    zero = ca.DM.zeros(d.x.numel())
    out = {}
    for g in d.constraints:
        lb, ub = g.bound("lb"), g.bound("ub")
        inf = ca.SX(ca.DM.ones(g.size) * np.inf)
        out[g.name] = ca.Function(
            g.name,
            [d.p],
            [
                ca.jacobian(g.expr, d.x),
                ca.substitute(g.expr, d.x, zero),
                -inf if lb is None else lb,
                inf if ub is None else ub,
            ],
        )
    return out


def _classify(rows, p, jerk: float, robot, state) -> str:
    """The rows violated by the least total violation with |jerks| <= jerk (an LP), and the initial
    offset c - b towards the tilt (m) and its rate (m/s)."""
    from scipy.optimize import linprog

    A_rows, b_rows, names = [], [], []
    for name, f in rows.items():
        J, a0, lb, ub = (np.array(v.full()) for v in f(p))
        for i in range(J.shape[0]):
            if np.isfinite(ub[i, 0]):
                A_rows.append(J[i]), b_rows.append(ub[i, 0] - a0[i, 0]), names.append(f"{name}[{i + 1}]")
            if np.isfinite(lb[i, 0]):
                A_rows.append(-J[i]), b_rows.append(a0[i, 0] - lb[i, 0]), names.append(f"{name}[{i + 1}]")
    A, m = np.array(A_rows), len(A_rows)
    n = A.shape[1]
    res = linprog(
        np.r_[np.zeros(n), np.ones(m)],
        A_ub=np.hstack([A, -np.eye(m)]),
        b_ub=np.array(b_rows),
        bounds=[(-jerk, jerk)] * n + [(0, None)] * m,
        method="highs",
    )
    if res.status != 0:
        return f"LP status {res.status}"
    slack = res.x[n:]
    viol = ", ".join(f"{names[k]} by {slack[k] * 1e3:.1f} mm" for k in np.flatnonzero(slack > 1e-7))
    phi = state.yaw + robot.axis("front").normal_angle
    u = np.array([np.cos(phi), np.sin(phi)])
    rel = u @ (state.c[:, 0] - state.b[:, 0])
    rate = u @ (state.c[:, 1] - state.b[:, 1])
    return f"c - b {rel * 100:+.1f} cm at {rate:+.2f} m/s towards the tilt; violated: {viol or 'none'}"


if __name__ == "__main__":
    raise SystemExit(main())
