"""The ``toolbox`` command line.

Subcommands:

* ``toolbox plan``: one MPC solve, inspectable (``--json`` for a machine-readable plan);
* ``toolbox run SCENARIO``: a closed-loop scenario; summary, log and plots to ``reports/<name>/``;
* ``toolbox validate FILE``: check a scenario (and the configs it names) or a config file;
* ``toolbox viability``: the largest recoverable tilt rate (the physical limit), at one ψ or over a grid.

Every user error (bad config, malformed state, unknown mode, sampling period near T_crit) prints one
line ``toolbox: error: …`` on stderr and exits with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from toolbox.exceptions import ToolboxError

EXIT_USAGE = 2
CAMPAIGN_OUTPUTS = ("report.md", "report.html", "report.png", "robustness.png", "worst.gif", "results.json")
"""The files a campaign may write beside its ``runs/`` folder (which ones depends on its report)."""
VIDEO_FPS_3D = 12.5  # frames/s of a --view 3d video (one picture every 4 control periods of 20 ms)


def _load_state_arg(text: str):
    """``--state`` is inline JSON or ``@FILE`` (a JSON file)."""
    from toolbox.exceptions import StateError

    if text.startswith("@"):
        path = Path(text[1:])
        if path.is_dir():
            raise StateError(f"--state file {path} is a folder, not a JSON file")
        if not path.is_file():
            raise StateError(f"--state file {path} not found")
        try:
            text = path.read_bytes().decode("utf-8")
        except UnicodeDecodeError:
            raise StateError(f"--state file {path} is not UTF-8 text") from None
        except OSError as exc:
            raise StateError(f"--state file {path}: cannot read it ({exc.strerror})") from None
    try:
        return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise StateError(f"--state is not valid JSON ({exc.msg} at position {exc.pos})") from None
    except RecursionError:
        raise StateError("--state is nested too deeply to be a state") from None


def _reject_constant(name: str) -> float:
    """JSON has no NaN or Infinity; Python's reader accepts them unless told not to."""
    from toolbox.exceptions import StateError

    raise StateError(f"--state: {name} is not a number (JSON has no NaN or Infinity)")


def _unique_keys(pairs: list[tuple[str, object]]) -> dict[str, object]:
    """A JSON object whose keys are all different (Python's reader keeps the last of a repeated key)."""
    from toolbox.exceptions import StateError

    out: dict[str, object] = {}
    for k, v in pairs:
        if k in out:
            raise StateError(f"--state: key '{k}' is repeated in one object")
        out[k] = v
    return out


def _check_positive_int(value: int | None, option: str, high: int) -> None:
    """ToolboxError unless ``value`` (a command-line option) is None or an integer in [1, high]."""
    if value is not None and not 1 <= value <= high:
        raise ToolboxError(f"{option} must be an integer in [1, {high}], got {value}")


def _check_video(path: str) -> None:
    """Everything --video needs, checked before the simulation: the suffix, a writable folder, ffmpeg."""
    import shutil

    video = Path(path)
    if video.suffix.lower() not in (".gif", ".mp4"):
        raise ToolboxError(f"--video {video}: the file must end in .gif or .mp4")
    if video.is_dir():
        raise ToolboxError(f"--video {video}: is a folder, give a file name ending in .gif or .mp4")
    _check_writable(video.parent, f"--video {video}: folder")
    if video.exists() and not os.access(video, os.W_OK):
        raise ToolboxError(f"--video {video}: the file exists and is not writable")
    if video.suffix.lower() == ".mp4" and shutil.which("ffmpeg") is None:
        raise ToolboxError(f"--video {video}: MP4 needs ffmpeg, which is not installed here; use a .gif name")


def cmd_plan(args: argparse.Namespace) -> int:
    from toolbox.control.controller import build_mode_mpc
    from toolbox.model.config import load_controller, load_robot
    from toolbox.model.robot import Robot
    from toolbox.mpc.state import state_from_json

    robot = Robot(load_robot(args.robot))
    ctrl = load_controller(args.controller)
    if args.mode in ("tilt", "landing") and args.axis is None:
        raise ToolboxError(f"--axis is required for mode '{args.mode}' (front, left or right)")
    if args.mode == "no_tilt" and args.axis is not None:
        raise ToolboxError("--axis applies to modes tilt and landing only")
    state, refs = state_from_json(_load_state_arg(args.state))
    try:
        mpc = build_mode_mpc(robot, ctrl, args.mode, args.axis, args.backend)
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
    if plan.validity != "ok":
        print(f"  warning: {plan.validity}: {plan.validity_reason}")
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


def cmd_run(args: argparse.Namespace) -> int:
    from toolbox.experiments.runner import run_scenario, write_results
    from toolbox.experiments.scenario import load_scenario
    from toolbox.reports.plots import OUTCOME_LABELS, run_outcome

    _check_positive_int(args.workers, "--workers", 256)
    scenario = load_scenario(args.scenario)
    default_out = Path("reports") / scenario.name
    if args.only is not None:
        scenario = _campaign_run(scenario, args.only)
        default_out = default_out / "replay" / scenario.name
    out = Path(args.out) if args.out else default_out
    _check_writable(out)
    if scenario.spec.campaign is not None:
        for flag, given in (("--video", args.video), ("--gui", args.gui)):
            if given:
                raise ToolboxError(f"{flag} applies to a single run, not to a campaign")
        return _run_campaign(scenario, out, args)
    for flag, given in (("--workers", args.workers is not None), ("--dask", args.dask)):
        if given:
            raise ToolboxError(f"{flag} applies to a campaign, not to a single run (the scenario has none)")
    backend = args.backend or scenario.spec.backend
    plant_options = {}
    if args.gui:
        if backend != "pybullet":
            raise ToolboxError("--gui needs the pybullet backend (--backend pybullet)")
        plant_options["gui"] = True
    if args.video:
        _check_video(args.video)
    if args.view == "3d" and not args.video:
        raise ToolboxError("--view 3d applies to --video")
    if args.view == "3d" and backend != "pybullet":
        raise ToolboxError("--view 3d needs the pybullet backend (its camera renders the robot itself)")
    result = run_scenario(
        scenario,
        backend=backend,
        progress=not args.no_progress,
        plant_options=plant_options,
        camera_fps=VIDEO_FPS_3D if args.view == "3d" else None,
    )
    paths = write_results(result, scenario, out)
    if args.video and args.view == "3d":
        from toolbox.reports.animation import write_frames

        paths["video"] = write_frames(result.frames or [], args.video, VIDEO_FPS_3D)
    elif args.video:
        from toolbox.model.robot import Robot
        from toolbox.reports.animation import render_video

        paths["video"] = render_video(result.log, result.summary, Robot(scenario.robot_config), args.video)
    s = result.summary
    outcome = OUTCOME_LABELS[run_outcome(s)]
    if s.get("supervisor_gave_up"):
        g = s["supervisor_gave_up"]
        outcome += f" (supervisor gave up at {g['t']:.2f} s: {g['reason']})"
    if s.get("invalid"):
        outcome += f" (invalid run: {s['invalid']})"
    states = " -> ".join(f"{x['state']}@{x['t']:.2f}s" for x in s["states"])
    impact = "none" if s["psi_dot_impact"] is None else f"{s['psi_dot_impact']:.3f} rad/s"
    print(f"{scenario.name} [{s['backend']}]: {outcome}; states {states}; tilt axes {s['tilt_axes'] or '-'}")
    print(
        f"  psi_max {s['psi_max']:.3f} rad, psi_dot_d {s['psi_dot_d']:.3f} rad/s, impact {impact}, "
        f"l_r {s['l_r']:.2f} m, b_dot_max {s['b_dot_max']:.2f} m/s, "
        f"{s['realtime_factor']:.1f}x real time"
    )
    print("  wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def _campaign_run(scenario, name: str):
    """The run ``name`` of a campaign scenario, as a scenario of its own (``toolbox run FILE --only``)."""
    from toolbox.experiments.campaign import expand_runs
    from toolbox.experiments.scenario import parse_scenario

    if scenario.spec.campaign is None:
        raise ToolboxError(f"--only {name}: {scenario.path} is not a campaign (it has no campaign section)")
    runs = expand_runs(scenario.data, scenario.spec.campaign)
    match = [(run, data) for run, data in runs if run.name == name]
    if not match:
        import difflib

        close = difflib.get_close_matches(name, [r.name for r, _ in runs], n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else f" (it has {len(runs)} runs)"
        raise ToolboxError(f"--only {name}: no run of that name in {scenario.path}{hint}")
    run, data = match[0]
    if run.calibrate is not None or run.recovery is not None:
        raise ToolboxError(
            f"--only {name}: this run searches its push force (calibrate / recovery map); "
            "run the campaign to replay it"
        )
    if run.sampled is not None:
        print(f"{name}: seed {run.seed}, sampled {json.dumps(run.sampled)}")
    return parse_scenario(data, scenario.path)


def _run_campaign(scenario, out: Path, args: argparse.Namespace) -> int:
    from toolbox.experiments.campaign import run_campaign
    from toolbox.reports.plots import OUTCOME_LABELS, run_outcome

    backend = args.backend or scenario.spec.backend
    summaries = run_campaign(
        scenario.data,
        scenario.path,
        scenario.spec.campaign,
        out,
        backend,
        progress=not args.no_progress,
        workers=args.workers,
        dask=args.dask,
    )
    recovered = sum(1 for s in summaries if s["recovered"])
    faults = [s for s in summaries if s.get("error")]
    fault_text = f", {len(faults)} faulted (see report.md)" if faults else ""
    print(f"{scenario.name} [{backend}]: {len(summaries)} runs, {recovered} recovered{fault_text}")
    for s in summaries:
        if s.get("error"):
            print(f"  {s['run']:<24} error: {s['error']}")
            continue
        impact = "-" if s["psi_dot_impact"] is None else f"{s['psi_dot_impact']:.2f}"
        outcome = OUTCOME_LABELS[run_outcome(s)] if run_outcome(s) != "gave_up_standing" else "gave up"
        if s.get("invalid"):
            outcome += " (invalid)"
        name = s["run"] + (" (reused)" if s.get("reused") else "")
        print(
            f"  {name:<24} {outcome:<13} psi_dot_d {_num(s['psi_dot_d'], '.2f')} psi_max "
            f"{_num(s['psi_max'], '.3f')} impact {impact} l_r {_num(s['l_r'], '.2f')}"
        )
        cell = s.get("recovery_map")
        if cell:
            force = "-" if cell["largest_force"] is None else f"{cell['largest_force']:.1f} N"
            ratio = (cell.get("ratio") or {}).get("ratio")
            ratio_text = "-" if ratio is None else f"{ratio:.2f}"
            print(f"  {'':<24} largest recovered push {force}, recovery ratio {ratio_text}")
    written = [out / n for n in CAMPAIGN_OUTPUTS if (out / n).exists()]  # the report kind's own files
    print(f"  wrote {', '.join(str(f) for f in written)}, {out / 'runs'}/")
    return 0


def _num(value: float | None, spec: str) -> str:
    """``value`` formatted with ``spec``; '-' for None (a non-finite number of an invalid run)."""
    return "-" if value is None else format(value, spec)


def _check_writable(folder: Path, option: str = "--out") -> None:
    """Fail before running if ``folder`` cannot be created or written: its nearest existing ancestor must
    be a folder in which a file can really be created (permissions alone miss read-only mounts, and
    root passes every permission check)."""
    from toolbox import atomic

    probe = folder
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise ToolboxError(f"{option} {folder}: not a writable folder ({probe} is not writable)")
    why = atomic.cannot_create_in(probe)
    if why is not None:
        raise ToolboxError(f"{option} {folder}: not a writable folder ({probe}: {why})")


def cmd_validate(args: argparse.Namespace) -> int:
    from toolbox.experiments.scenario import load_scenario
    from toolbox.model.config import load_controller, load_robot, read_yaml

    path = Path(args.file)
    try:
        data = read_yaml(path)
    except ToolboxError:
        data = None  # load_scenario below reports the file's problem in one line
    keys = set(data) if isinstance(data, dict) else set()
    if {"robot", "controller"} <= keys:
        s = load_scenario(path)
        runs = ""
        if s.spec.campaign is not None:
            from toolbox.experiments.campaign import expand_runs, resolve_runs

            n = len(resolve_runs(expand_runs(s.data, s.spec.campaign), path))
            runs = f", a campaign of {n} valid runs"
        print(
            f"{path}: valid scenario '{s.name}' ({len(s.spec.pushes)} push(es), {s.spec.duration} s, "
            f"backend {s.spec.backend}{runs})"
        )
    elif "horizon" in keys:
        load_controller(path)
        print(f"{path}: valid controller config")
    elif "wheels" in keys:
        load_robot(path)
        print(f"{path}: valid robot config")
    else:
        load_scenario(path)  # reports the missing fields of a scenario, or the file/YAML error
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``toolbox export``: the controller of a robot and controller config as a C library."""
    from toolbox.export import prepare_export, write_export

    _check_positive_int(args.jobs, "--jobs", 256)
    if not (math.isfinite(args.tolerance) and 0.0 < args.tolerance <= 1.0):
        raise ToolboxError(f"--tolerance must be a number in (0, 1], got {args.tolerance}")

    def say(msg: str) -> None:
        print(f"toolbox export: {msg}", file=sys.stderr, flush=True)

    prep = prepare_export(args.robot, args.controller, args.out, args.prefix, args.force)  # checks first
    result = write_export(prep, example=not args.no_example, progress=say)
    print(
        f"wrote {len(result.files)} files to {result.out} (C prefix '{result.prefix}'); "
        f"build: make -C {result.out} -j"
    )
    if not args.verify:
        return 0
    from toolbox.export.verify import verify_export

    report = verify_export(
        result.out, prep, jobs=args.jobs, tolerance=args.tolerance, valgrind=args.valgrind, progress=say
    )
    c = report.comparison
    print(
        f"verify: {c.n_states} recorded states, supervisor decisions "
        f"{'identical' if c.decisions_identical else 'DIFFER'}, max |command difference| "
        f"{c.max_command_difference:.3g} (other numbers {c.max_number_difference:.3g}; tolerance "
        f"{report.tolerance:g}); states {c.states_visited}; fallbacks {c.fallbacks}"
    )
    print(
        f"verify: {c.tilt_steps} tilt steps, max |command difference| {c.tilt_max_command_difference:.3g}; "
        f"fallbacks {c.tilt_fallbacks}"
    )
    if c.nonlinear_attempts:
        print(f"verify: nonlinear tilt MPC, SQP attempts per tilt step: {c.nonlinear_attempts}")
    print(f"verify: example program: {report.example}")
    if report.valgrind is not None:
        print(f"verify: valgrind memcheck: {report.valgrind}")
    for line in c.first_mismatches:
        print(f"verify: mismatch: {line}", file=sys.stderr)
    print(f"verify: {'OK' if report.ok else 'FAILED'}; report in {result.out / 'verify' / 'report.json'}")
    return 0 if report.ok else 1


def cmd_compare(args: argparse.Namespace) -> int:
    from toolbox.experiments.compare import run_comparison
    from toolbox.experiments.scenario import load_scenario

    if not 0.0 < args.horizon <= 2.0:
        raise ToolboxError(f"--horizon must be in (0, 2] s, got {args.horizon}")
    scenario = load_scenario(args.scenario)
    out = Path(args.out) if args.out else Path("reports") / scenario.name / "compare"
    _check_writable(out)
    paths = run_comparison(
        scenario, backend=args.backend, horizon=args.horizon, out=out, progress=not args.no_progress
    )
    print(Path(paths["report"]).read_text().split("## What the numbers say")[1].split("![")[0].strip())
    print("  wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def cmd_robot_import(args: argparse.Namespace) -> int:
    import yaml

    from toolbox import atomic
    from toolbox.model.config import parse_robot
    from toolbox.model.urdf_import import import_urdf

    wheels = [w for w in args.wheels.split(",") if w]
    names = [n for n in args.wheel_names.split(",") if n] if args.wheel_names else list(wheels)
    if len(names) != len(wheels) or len(set(names)) != len(names):
        raise ToolboxError(f"--wheel-names: give {len(wheels)} distinct names, one per --wheels link")
    posture = {}
    for item in (args.posture or "").split(","):
        if not item:
            continue
        joint, sep, value = item.partition("=")
        try:
            number = float(value) if sep and joint.strip() else math.nan
        except ValueError:
            number = math.nan
        if not math.isfinite(number):
            raise ToolboxError(f"--posture {item!r}: expected JOINT=VALUE with a finite value (rad or m)")
        posture[joint.strip()] = number
    out = Path(args.out)
    _check_writable(out)
    table, robot = import_urdf(args.urdf, args.base, wheels, posture, args.wheel_radius)
    rename = dict(zip(wheels, names, strict=True))
    table["mobile_base"]["wheels"] = {rename[w]: j for w, j in table["mobile_base"]["wheels"].items()}
    robot["wheels"]["positions"] = {rename[w]: p for w, p in robot["wheels"]["positions"].items()}
    for axis in robot["tilt_axes"].values():
        axis["wheels"] = [rename[w] for w in axis["wheels"]]
    name = robot["name"]
    parse_robot(robot, f"{name}.yaml (imported)")  # the checks every robot config gets
    links_path, robot_path = out / f"{name}_links.yaml", out / f"{name}.yaml"
    header = (
        f"# {name}: imported from {Path(args.urdf).name} (base {args.base}, wheels {', '.join(wheels)}).\n"
        "# The two-mass split is the forward kinematics of the link table in its 'Import' posture; the\n"
        "# limits are defaults (Pepper's): set the robot's own.\n"
    )
    atomic.write_text(links_path, yaml.safe_dump(table, sort_keys=False))
    atomic.write_text(robot_path, header + yaml.safe_dump(robot, sort_keys=False))
    print(
        f"{name}: m_b {robot['base']['mass']:.3f} kg at l {robot['base']['com_height']:.4f} m, "
        f"m_c {robot['upper_body']['mass']:.3f} kg at h {robot['upper_body']['com_height']:.4f} m; edges "
        + ", ".join(f"{k} d {v['d']:.4f} m" for k, v in robot["tilt_axes"].items())
    )
    print(f"  wrote {links_path}, {robot_path}")
    return 0


def _cmd_push_limit(args: argparse.Namespace, robot, limits) -> int:
    """``toolbox viability --push-duration S --push-height M``: the push-inclusive limit F_lim."""
    import math
    import time

    from toolbox.experiments.recovery_map_spec import DIRECTIONS
    from toolbox.viability import ViabilityLimits
    from toolbox.viability.push import liftoff_axis, push_limit

    if args.push_duration is None or args.push_height is None:
        raise ToolboxError("give both --push-duration S and --push-height M for the push limit")
    if args.psi is not None or args.psi_grid is not None or args.out is not None:
        raise ToolboxError("--psi, --psi-grid and --out do not apply to the push limit (it starts at rest)")
    if args.model not in ("exact", "rigid"):
        raise ToolboxError(
            "--model must be exact or rigid for the push limit (relation (7) has no push term)"
        )
    axis, gain = args.axis, 1.0
    if args.push_direction is not None:
        if args.push_direction not in DIRECTIONS:
            raise ToolboxError(
                f"--push-direction must be one of {list(DIRECTIONS)}, got {args.push_direction!r}"
            )
        axis, gain = liftoff_axis(robot, math.radians(DIRECTIONS[args.push_direction]))
        ctrl_limits = limits.to_dict()
        k = robot.reach_along(robot.axis(axis).normal)
        ctrl_limits["reach"] = [-k, k]
        limits = ViabilityLimits.from_dict(ctrl_limits)
    clock = time.perf_counter()
    res = push_limit(
        robot,
        axis,
        limits,
        args.push_duration,
        args.push_height,
        profile=args.push_profile or "constant",
        gain=gain,
        base_velocity=args.base_velocity,
        intervals=args.intervals,
        model=args.model,
    )
    wall = time.perf_counter() - clock
    out = res.to_dict()
    out["limits"] = limits.to_dict()
    out["wall_time_s"] = wall
    plant = None
    if args.certify_plant and res.ok:
        from toolbox.experiments.viability_check import certify_push_on_plant
        from toolbox.plants.reduced import ReducedPlantConfig

        # the reduced plant with the limit's mechanics ('rigid': the plant's model 'rigid')
        plant_config = ReducedPlantConfig(model="rigid" if args.model == "rigid" else "ideal")
        parts = []
        az = None if args.push_direction is None else math.radians(DIRECTIONS[args.push_direction])
        for scale in (0.98, 1.0, 1.02):
            c = certify_push_on_plant(
                robot, res, limits, azimuth=az, force=res.force_max * scale, config=plant_config
            )
            parts.append(
                f"{scale:g} x: {'recovered' if c.recovered else 'NOT recovered'} "
                f"(touchdown {c.touchdown_rate:.3f} rad/s, psi max {c.psi_max:.3f} rad, "
                f"psi residual {c.psi_residual:.2e} rad)"
            )
        plant = (
            f"reduced plant (model {plant_config.model}), the optimum's motion replayed open loop with the "
            "push: " + "; ".join(parts)
        )
    if args.json:
        if plant is not None:
            out["plant_certification"] = plant
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
        return 0 if res.ok else 1
    e = res.push_end
    print(
        f"axis {axis}, push {args.push_duration:g} s {res.profile} at {args.push_height:g} m "
        f"(gain n.u {gain:.3f}), base velocity {args.base_velocity:g} m/s, model {res.model}: largest "
        f"survivable push F_lim {res.force_max:.1f} N (status {res.status})"
    )
    print(
        f"  push end (optimal control): psi {e['psi']:.4f} rad, psi_dot {e['psi_dot']:.4f} rad/s, "
        f"base {e['b_vel']:.3f} m/s {e['b_acc']:.2f} m/s^2, upper-body offset {e['offset']:.3f} m; "
        f"lift-off at {res.liftoff_time:.3f} s"
    )
    print(
        f"  touchdown {res.touchdown_time:.3f} s after the push at {res.touchdown_rate:.3f} rad/s; "
        f"certification residual {res.certification_residual:.2e} rad; {res.iterations} IPOPT iterations, "
        f"solve {res.solve_time_s:.1f} s, wall {wall:.1f} s"
    )
    if plant is not None:
        print("  " + plant)
    return 0 if res.ok else 1


def cmd_viability(args: argparse.Namespace) -> int:
    import math

    from toolbox.model.config import load_controller, load_robot
    from toolbox.model.robot import Robot
    from toolbox.viability import (
        ViabilityLimits,
        max_recoverable_rate,
        parse_grid,
        passive_limit,
        viability_region,
    )

    robot = Robot(load_robot(args.robot))
    ctrl = load_controller(args.controller)
    if not (math.isfinite(args.upper_body_jerk) and args.upper_body_jerk > 0.0):
        raise ToolboxError(f"--upper-body-jerk must be a finite number > 0 m/s^3, got {args.upper_body_jerk}")
    limits = ViabilityLimits.from_configs(robot, ctrl, args.axis, upper_body_jerk=args.upper_body_jerk)
    if args.push_duration is not None or args.push_height is not None:
        return _cmd_push_limit(args, robot, limits)
    if args.push_profile is not None or args.push_direction is not None:
        raise ToolboxError("--push-profile and --push-direction need --push-duration and --push-height")
    if (args.psi is None) == (args.psi_grid is None):
        raise ToolboxError("give exactly one of --psi X and --psi-grid START:STOP:N")
    if args.psi is not None and not (math.isfinite(args.psi) and 0.0 <= args.psi < math.pi / 2):
        raise ToolboxError(f"--psi must be in [0, pi/2) rad, got {args.psi}")
    if args.out is not None and args.psi_grid is None:
        raise ToolboxError("--out applies to --psi-grid only")
    kw = dict(base_velocity=args.base_velocity, model=args.model, intervals=args.intervals)

    def plant_line(res) -> str:
        from toolbox.experiments.viability_check import certify_on_plant
        from toolbox.plants.reduced import ReducedPlantConfig

        # the reduced plant with the viability model's mechanics ('rigid': the plant's model 'rigid')
        plant_model = "rigid" if args.model == "rigid" else "ideal"
        plant_config = ReducedPlantConfig(model=plant_model)

        def outcome(scale: float) -> str:
            c = certify_on_plant(robot, args.axis, res, psi_dot=res.psi_dot_max * scale, config=plant_config)
            if not c.touched_down:
                return f"{scale:g} x: no touchdown"
            return (
                f"{scale:g} x: touchdown at {c.touchdown_rate:.3f} rad/s "
                f"(psi residual {c.psi_residual:.2e} rad)"
            )

        return f"reduced plant (model {plant_model}), open-loop replay from psi_dot_max " + "; ".join(
            outcome(s) for s in (0.98, 1.0, 1.02)
        )

    if args.psi is not None:
        res = max_recoverable_rate(robot, args.axis, limits, args.psi, **kw)
        out = res.to_dict(trajectory=False)
        out["passive_limit"] = passive_limit(robot, args.axis, args.psi)  # the two-mass model's
        out["limits"] = limits.to_dict()
        out["model"] = args.model
        if args.model == "rigid":
            from toolbox.model.rigid_tilt import rigid_body_parameters

            out["rigid"] = rigid_body_parameters(robot, args.axis).to_dict()
        plant = plant_line(res) if args.certify_plant and res.ok else None
        if args.json:
            if plant is not None:
                out["plant_certification"] = plant
            json.dump(out, sys.stdout)
            sys.stdout.write("\n")
        else:
            print(
                f"axis {args.axis}, psi {args.psi:g} rad, base velocity {args.base_velocity:g} m/s, "
                f"model {args.model}: largest recoverable psi_dot {res.psi_dot_max:.4f} rad/s "
                f"(status {res.status}; passive limit of the two-mass model {out['passive_limit']:.4f} rad/s)"
            )
            print(
                f"  touchdown after {res.touchdown_time:.3f} s at {res.touchdown_rate:.3f} rad/s; "
                f"certification residual {res.certification_residual:.2e} rad; "
                f"{res.iterations} IPOPT iterations, {res.solve_time_s:.1f} s"
            )
            if plant is not None:
                print("  " + plant)
        return 0 if res.ok else 1

    grid = parse_grid(args.psi_grid)
    out_dir = Path(args.out) if args.out else Path("reports") / "viability"
    _check_writable(out_dir)  # before the grid's optimisations (minutes), not after

    def progress(i, res) -> None:
        if not args.json:
            print(
                f"  psi {res.psi:.4f} rad: psi_dot_max {res.psi_dot_max:.4f} rad/s, {res.status}, "
                f"{res.solve_time_s:.1f} s",
                flush=True,
            )

    import time

    t0 = time.perf_counter()
    region = viability_region(robot, args.axis, limits, grid, progress=progress, **kw)
    wall = time.perf_counter() - t0
    from toolbox import atomic
    from toolbox.reports.viability_plot import plot_region

    region.to_json(out_dir / "viability.json")
    atomic.write_bytes(out_dir / "viability.png", plot_region(region, robot))
    if args.json:
        json.dump(region.to_dict(), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(
            f"{len(grid)} points in {wall:.1f} s, {len(region.failed)} failed; wrote "
            f"{out_dir / 'viability.json'}, {out_dir / 'viability.png'}"
        )
    return 0 if not region.failed else 1


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors as one line ``toolbox: error: …`` (exit 2), like every other error
    (``--help`` still prints the usage)."""

    def error(self, message: str):  # type: ignore[override]
        command = self.prog.removeprefix("toolbox").strip()
        where = f"{command}: " if command else ""
        self.exit(EXIT_USAGE, f"toolbox: error: {where}{message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from toolbox.plants.registry import plant_names  # the backends a user may name

    parser = _Parser(prog="toolbox", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("plan", help="solve one MPC problem and print the plan")
    p.add_argument("--robot", required=True, help="robot config (YAML), e.g. configs/robots/pepper.yaml")
    p.add_argument(
        "--controller",
        required=True,
        help="controller config (YAML), e.g. configs/controllers/paper.yaml",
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

    p = sub.add_parser("run", help="run a scenario (closed loop) and write its report")
    p.add_argument("scenario", help="scenario file (YAML), e.g. scenarios/medium_push.yaml")
    p.add_argument("--backend", choices=plant_names(), help="simulation backend (default: the scenario's)")
    p.add_argument("--out", help="output folder (default: reports/<scenario name>/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--workers", type=int, help="processes for a campaign (default: the machine's cores)")
    p.add_argument(
        "--dask", metavar="ADDRESS", help="run a campaign on this Dask scheduler (tcp://host:port)"
    )
    p.add_argument("--only", metavar="RUN", help="run only this run of a campaign, alone (e.g. random_0042)")
    p.add_argument("--gui", action="store_true", help="open the PyBullet window (pybullet backend)")
    p.add_argument(
        "--video", metavar="FILE", help="also render an animation of the run (.gif, or .mp4 with ffmpeg)"
    )
    p.add_argument(
        "--view",
        choices=["side", "3d"],
        default="side",
        help="--video's view: 'side' (the two-mass model along the tilt direction, any backend) or '3d' "
        "(the robot itself from PyBullet's software renderer, pybullet backend)",
    )
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("compare", help="open-loop comparison of the tilt models against a simulation")
    p.add_argument("scenario", help="scenario or campaign file (YAML)")
    p.add_argument(
        "--backend",
        choices=plant_names(),
        default="pybullet",
        help="ground truth (default: pybullet)",
    )
    p.add_argument("--horizon", type=float, default=0.3, help="prediction horizon, s (default 0.3)")
    p.add_argument("--out", help="output folder (default: reports/<scenario name>/compare/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("validate", help="validate a scenario or config file")
    p.add_argument("file", help="scenario, robot config or controller config (YAML)")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("export", help="generate the controller as a self-contained C library")
    p.add_argument("--robot", required=True, help="robot config (YAML), e.g. configs/robots/pepper.yaml")
    p.add_argument(
        "--controller", required=True, help="controller config (YAML), e.g. configs/controllers/paper.yaml"
    )
    p.add_argument(
        "--out", required=True, help="output folder (must be empty, or a previous export with --force)"
    )
    p.add_argument("--force", action="store_true", help="replace a previous export in --out")
    p.add_argument(
        "--prefix", default="tilt_mpc", help="prefix of the C symbols and files (default: tilt_mpc)"
    )
    p.add_argument(
        "--verify",
        action="store_true",
        help="build it and compare its step with the Python controller on recorded closed-loop states",
    )
    p.add_argument("--valgrind", action="store_true", help="with --verify: also run the check under valgrind")
    p.add_argument(
        "--tolerance", type=float, default=1e-8, help="with --verify: command tolerance (SI units, 1e-8)"
    )
    p.add_argument("--jobs", type=int, help="with --verify: parallel compile jobs (default: CPU count)")
    p.add_argument("--no-example", action="store_true", help="do not record the example data (~3 s)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("robot", help="robot descriptions: 'toolbox robot import URDF ...'")
    robot_sub = p.add_subparsers(dest="robot_command", required=True)
    p = robot_sub.add_parser("import", help="a link table and a robot config from a URDF")
    p.add_argument("urdf", help="the URDF file")
    p.add_argument("--base", required=True, help="the link of the wheeled base (the floating base)")
    p.add_argument("--wheels", required=True, help="the three wheel links, comma-separated")
    p.add_argument("--wheel-names", help="names of the wheels in the configs (default: the link names)")
    p.add_argument("--posture", help="JOINT=VALUE,... standing posture (rad or m; other joints 0)")
    p.add_argument("--wheel-radius", type=float, help="m (default: the wheel links' sphere or cylinder)")
    p.add_argument("--out", required=True, help="output folder (<name>_links.yaml and <name>.yaml)")
    p.set_defaults(func=cmd_robot_import)

    p = sub.add_parser("viability", help="largest recoverable tilt rate (optimal control on the exact model)")
    p.add_argument("--robot", required=True, help="robot config (YAML), e.g. configs/robots/pepper.yaml")
    p.add_argument(
        "--controller",
        required=True,
        help="controller config (YAML): its supervisor.psi_dot_impact_limit bounds the touchdown",
    )
    p.add_argument("--axis", choices=["front", "left", "right"], default="front", help="tilt axis")
    p.add_argument("--psi", type=float, help="initial tilt, rad")
    p.add_argument("--psi-grid", metavar="START:STOP:N", help="grid of initial tilts, rad (N points)")
    p.add_argument(
        "--base-velocity", type=float, default=0.0, help="initial base velocity along the tilt direction, m/s"
    )
    p.add_argument(
        "--model",
        choices=["exact", "linear", "rigid"],
        default="exact",
        help="tilt model (default exact; rigid: pivot at the wheel axle, the bodies' inertias from "
        "configs/robots/pepper_links.yaml; the push limit takes exact or rigid)",
    )
    p.add_argument("--intervals", type=int, default=150, help="shooting intervals N (default 150)")
    p.add_argument(
        "--upper-body-jerk",
        type=float,
        default=50.0,
        help="bound on the upper-body offset's jerk, m/s^3 (default 50; the robot config has none)",
    )
    p.add_argument(
        "--push-duration",
        type=float,
        help="push limit: the push's duration, s (with --push-height; from rest on three wheels)",
    )
    p.add_argument("--push-height", type=float, help="push limit: height of the push above the ground, m")
    p.add_argument(
        "--push-profile", choices=["constant", "ramp", "half_sine"], help="push limit: profile (constant)"
    )
    p.add_argument(
        "--push-direction",
        help="push limit: behind, side, diagonal, front or side_right (sets the axis; default: the push "
        "along the tilt direction of --axis)",
    )
    p.add_argument("--out", help="with --psi-grid: output folder (default reports/viability/)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument(
        "--certify-plant",
        action="store_true",
        help="with --psi or the push limit: also replay the optimum open loop on the reduced plant "
        "(at 0.98, 1 and 1.02 x)",
    )
    p.set_defaults(func=cmd_viability)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (one line, status 2) or --help (status 0)
        return int(exc.code or 0)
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
