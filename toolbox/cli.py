"""The ``toolbox`` command line.

Subcommands:

* ``toolbox plan``: one MPC solve, inspectable (``--json`` for a machine-readable plan).

Every user error (bad config, malformed state, unknown mode, sampling period near T_crit) prints one
line ``toolbox: error: …`` on stderr and exits with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .exceptions import ToolboxError

EXIT_USAGE = 2


def _load_state_arg(text: str):
    """``--state`` is inline JSON or ``@FILE`` (a JSON file)."""
    from .exceptions import StateError

    if text.startswith("@"):
        path = Path(text[1:])
        if not path.is_file():
            raise StateError(f"--state file {path} not found")
        text = path.read_text()
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise StateError(f"--state is not valid JSON ({exc.msg} at position {exc.pos})") from None


def cmd_plan(args: argparse.Namespace) -> int:
    from .config import load_controller, load_robot
    from .mpc.solve_mpc import build_mpc
    from .mpc.state import state_from_json
    from .robot import Robot

    robot = Robot(load_robot(args.robot))
    ctrl = load_controller(args.controller)
    if args.mode in ("tilt", "landing") and args.axis is None:
        raise ToolboxError(f"--axis is required for mode '{args.mode}' (front, left or right)")
    if args.mode == "no_tilt" and args.axis is not None:
        raise ToolboxError("--axis applies to modes tilt and landing only")
    state, refs = state_from_json(_load_state_arg(args.state))
    try:
        mpc = build_mpc(robot, ctrl, args.mode, args.axis, args.backend)
    except ValueError as exc:  # e.g. a (N, T) pair refused by the prediction layer
        raise ToolboxError(str(exc)) from None
    plan = mpc.solve(state, refs)
    if args.json:
        json.dump(plan.to_dict(), sys.stdout)
        sys.stdout.write("\n")
    else:
        _print_plan(plan)
    return 0


def _print_plan(plan) -> None:
    tr = plan.trajectories
    axis = f" about the {plan.axis} axis" if plan.axis else ""
    print(
        f"mode {plan.mode}{axis}: status {plan.status}, fallback {plan.fallback}, solver {plan.solver}, "
        f"{plan.solve_time_s * 1e3:.3f} ms"
    )
    T = plan.sampling_period
    if "psi" in tr:
        print("  t [s]   psi [rad]  psi_dot [rad/s]  base vel [m/s]  jerk_b [m/s^3]")
        for k in range(len(tr["psi"])):
            print(
                f"  {T * (k + 1):5.2f}  {tr['psi'][k]:9.4f}  {tr['psi_dot'][k]:15.4f}  "
                f"{tr['b_vel'][k]:14.4f}  "
                f"{tr['jerk_b'][k]:14.3f}"
            )
    else:
        print("  t [s]   cop x [m]  cop y [m]  base vx [m/s]  base vy [m/s]")
        for k in range(tr["cop"].shape[0]):
            print(
                f"  {T * (k + 1):5.2f}  {tr['cop'][k, 0]:9.4f}  {tr['cop'][k, 1]:9.4f}  "
                f"{tr['b_vel'][k, 0]:13.4f}  "
                f"{tr['b_vel'][k, 1]:13.4f}"
            )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="toolbox", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("plan", help="solve one MPC problem and print the plan")
    p.add_argument("--robot", required=True, help="robot config (YAML), e.g. configs/robots/pepper.yaml")
    p.add_argument(
        "--controller", required=True, help="controller config (YAML), e.g. configs/controllers/paper.yaml"
    )
    p.add_argument("--mode", required=True, choices=["no_tilt", "tilt", "landing"], help="which MPC")
    p.add_argument(
        "--axis", choices=["front", "left", "right"], help="tilt axis (required for tilt and landing)"
    )
    p.add_argument("--state", required=True, help="initial state as JSON, or @FILE.json (see README)")
    p.add_argument(
        "--backend", choices=["daqp", "clarabel", "qpoases"], help="QP solver (default: the config's)"
    )
    p.add_argument("--json", action="store_true", help="print the plan as one JSON object")
    p.set_defaults(func=cmd_plan)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ToolboxError as exc:
        print(f"toolbox: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("toolbox: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`: not an error of ours
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
