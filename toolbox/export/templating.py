"""The templated part of the export: ``templates/*.in`` filled from the configs (:class:`string.Template`).

:func:`render` fills one template; :func:`write_templates` writes the public header, the internal
header, the C sources of the supervisor, impact estimators, MPC fallbacks, nonlinear SQP loop, step
and tables, the example and benchmark programs and the build files (see :mod:`toolbox.export.codegen`).
"""

from __future__ import annotations

import hashlib
import string
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca

from toolbox.control.disturbance import residual_coefficients
from toolbox.control.impact import (
    IMPACT_ESTIMATOR_KINDS,
)
from toolbox.control.lag import BISECTION_STEPS as LAG_BISECTION_STEPS
from toolbox.control.supervisor import STATES, TIME_EPS, Supervisor
from toolbox.exceptions import ToolboxError
from toolbox.export import cabi
from toolbox.export.prepare import NL_KINDS as _NL_KINDS
from toolbox.export.prepare import PreparedExport
from toolbox.model.config import AXIS_NAMES, ControllerConfig
from toolbox.model.robot import Robot
from toolbox.mpc.plan import FALLBACKS
from toolbox.mpc.state import N_PARAMETERS, PARAMETER_LAYOUT
from toolbox.qp import sqp
from toolbox.qp.backend import STATUSES
from toolbox.qp.casadi_conic import DAQP_EXIT

TEMPLATES = Path(__file__).resolve().parent / "templates"
"""The C, make and CMake templates, beside this module."""

_TEMPLATE_FILES = ("step", "supervisor", "impact", "mpc", "tables", "daqp")


def c_double(x: float) -> str:
    """A C literal that reads back as exactly the double ``x`` (Python's shortest round-trip repr)."""
    x = float(x)
    if x != x or x in (float("inf"), float("-inf")):
        raise ToolboxError(f"cannot export the non-finite value {x!r}")
    s = repr(x)
    return s if any(ch in s for ch in ".en") else s + ".0"


def render(template: str, **values: Any) -> str:
    """``templates/<template>`` with its ``${...}`` placeholders filled (every one must be given)."""
    text = (TEMPLATES / template).read_text()
    try:
        return string.Template(text).substitute({k: str(v) for k, v in values.items()})
    except KeyError as exc:  # a template and this module out of step: a bug, not a user error
        raise RuntimeError(f"template {template}: no value for ${{{exc.args[0]}}}") from None


def _defines(pu: str, names, prefix_word: str = "", extra: dict[str, int] | None = None) -> str:
    lines = [f"#define {pu}_{prefix_word}{k} ({v})" for k, v in (extra or {}).items()]
    lines += [f"#define {pu}_{prefix_word}{n.upper()} {i}" for i, n in enumerate(names)]
    return "\n".join(lines)


def _name_cases(pu: str, names, prefix_word: str, none_name: str, none_value: str) -> str:
    lines = [f'    case {pu}_{prefix_word}{none_value}:\n        return "{none_name}";']
    lines += [f'    case {pu}_{prefix_word}{n.upper()}:\n        return "{n}";' for n in names]
    return "\n".join(lines)


def _nonlinear_fields(n_nl: int, max_nlx: int, max_nlg: int) -> str:
    """The workspace members of the nonlinear tilt MPCs (none without them)."""
    if not n_nl:
        return ""
    return f"""    /* nonlinear tilt MPCs (NonlinearTiltMpc): warm starts per MPC and NLP, scratch */
    int nl_has_warm[{n_nl}][2];
    double nl_x[{n_nl}][2][{max_nlx}];
    double nl_lx[{n_nl}][2][{max_nlx}];
    double nl_lg[{n_nl}][2][{max_nlg}];
    double nl_x0[{max_nlx}], nl_lx0[{max_nlx}], nl_lg0[{max_nlg}];
    double nl_x1[{max_nlx}], nl_lx1[{max_nlx}], nl_lg1[{max_nlg}];
    double nl_g[{max_nlg}];
    double nl_kkt[{len(sqp.KKT_OUTPUTS)}];
"""


def _exitflag_cases(PU: str, failed_for_optimal: bool = False) -> str:
    lines = []
    for flag, status in sorted(DAQP_EXIT.items()):
        if failed_for_optimal and status == "optimal":
            status = "failed"
        lines.append(f"    case {flag}:\n        return {PU}_STATUS_{status.upper()};")
    return "\n".join(lines)


def _render_nonlinear(prep: PreparedExport) -> str:
    ctrl = prep.controller_config
    nl = next(e.mpc for e in prep.exports if e.sqp is not None)
    if sqp.KKT_OUTPUTS != ("primal", "dual", "linear", "continuity"):
        raise RuntimeError("toolbox.qp.sqp.KKT_OUTPUTS changed: update templates/nonlinear.c.in")
    return render(
        "nonlinear.c.in",
        P=prep.prefix,
        PU=prep.prefix.upper(),
        sqp_iterations=nl.sqp_iterations,
        cold_start_iterations=nl.cold_start_iterations,
        shift_fraction=c_double(nl.shift_fraction),
        tolerance=c_double(ctrl.tilt.nonlinear.tolerance),
        min_step_size=c_double(sqp.MIN_STEP_SIZE),
        small_step_infeasibility=c_double(sqp.SMALL_STEP_INFEASIBILITY),
        continuity_acceptance=c_double(sqp.CONTINUITY_ACCEPTANCE),
        exitflag_cases=_exitflag_cases(prep.prefix.upper(), failed_for_optimal=True),
    )


@dataclass
class WorkspaceSizes:
    """Sizes of the C workspace: the CasADi work vectors (``sz`` of the MPC Functions, ``isz`` of the
    impact Functions), the largest vectors of the MPC table and the byte estimate."""

    sz: dict[str, int]
    isz: dict[str, int]
    max_decision: int
    max_x: int
    max_traj: int
    n_nl: int
    max_nlx: int
    max_nlg: int
    n_mpc: int
    ws_bytes: int


def workspace_sizes(
    prep: PreparedExport, sizes: dict[str, dict[str, int]], impact_sizes: dict[str, dict[str, int]]
) -> WorkspaceSizes:
    """The workspace of the generated library from the sizes of its generated Functions."""
    nl_exports = [e for e in prep.exports if e.sqp is not None]
    qp_sizes = [s for fn, s in sizes.items() if fn not in impact_sizes]
    sz = {k: max(s.get(k, 0) for s in qp_sizes) for k in ("ARG", "RES", "IW", "W")}
    isz = {k: max(max(s.get(k, 0) for s in impact_sizes.values()), 1) for k in ("ARG", "RES", "IW", "W")}
    max_decision = max(e.n_decision for e in prep.exports)
    max_x = max(
        max(e.soft.nnz_out(0), e.hard.nnz_out(0)) if e.sqp is None else e.n_decision for e in prep.exports
    )
    max_traj = max(e.n_traj for e in prep.exports)
    n_nl = len(nl_exports)
    max_nlx = max((e.sqp[k][0].nnz_in(0) for e in nl_exports for k in _NL_KINDS), default=0)
    max_nlg = max((e.sqp[k][0].nnz_in(2) for e in nl_exports for k in _NL_KINDS), default=0)
    n_mpc = len(prep.exports)
    ws_bytes = (
        8
        * (
            sz["W"]
            + sz["IW"]
            + sz["ARG"]
            + sz["RES"]
            + max_x
            + max_traj
            + N_PARAMETERS
            + n_mpc * max_decision
            + n_nl * 2 * (2 * max_nlx + max_nlg)
            + 4 * max_nlx
            + 4 * max_nlg
            + len(sqp.KKT_OUTPUTS)
        )
        + 256
    )
    return WorkspaceSizes(sz, isz, max_decision, max_x, max_traj, n_nl, max_nlx, max_nlg, n_mpc, ws_bytes)


def write_templates(
    prep: PreparedExport,
    root: Path,
    ws: WorkspaceSizes,
    table_rows: list[str],
    nl_rows: list[str],
    prototypes: list[str],
    wrappers: list[dict[str, str]],
    names: dict[str, list[str]],
    toolbox_version: str,
    qp_entries: list[dict[str, Any]] | None = None,
) -> None:
    """Fill every template into ``root`` (include/, src/, example/, bench/, Makefile, CMakeLists.txt).

    ``qp_entries``: the QPs that call DAQP directly (:func:`toolbox.export.cgen.generate_mpcs`)."""
    P, PU = prep.prefix, prep.prefix.upper()
    qp_entries = qp_entries or []
    ctrl, robot = prep.controller_config, prep.robot
    sup = ctrl.supervisor
    sz, isz, max_decision, max_x, max_traj = ws.sz, ws.isz, ws.max_decision, ws.max_x, ws.max_traj
    n_nl, max_nlx, max_nlg, n_mpc, ws_bytes = ws.n_nl, ws.max_nlx, ws.max_nlg, ws.n_mpc, ws.ws_bytes
    digest = hashlib.sha256(
        (prep.robot_path.read_text() + "\n" + prep.controller_path.read_text()).encode()
    ).hexdigest()[:16]
    estimator_defines = _defines(PU, IMPACT_ESTIMATOR_KINDS, "ESTIMATOR_")
    estimator_defines += f"\n#define {PU}_IMPACT_ESTIMATOR {PU}_ESTIMATOR_{sup.impact_estimator.upper()}"
    common = {"P": P, "PU": PU}
    header = render(
        "header.h.in",
        **common,
        robot_name=prep.robot_config.name,
        controller_file=prep.controller_path.name,
        config_digest=digest,
        toolbox_version=toolbox_version,
        casadi_version=ca.__version__,
        workspace_kib=(ws_bytes + 1023) // 1024,
        N=ctrl.horizon,
        T=c_double(ctrl.sampling_period),
        dt=c_double(ctrl.resolve_period),
        supervisor_enabled=int(sup.enabled),
        axis_defines=_defines(PU, AXIS_NAMES, "AXIS_", {"NONE": -1}),
        state_defines=_defines(PU, STATES),
        status_defines=_defines(PU, STATUSES, "STATUS_", {"NONE": -1}),
        fallback_defines=_defines(PU, FALLBACKS, "FALLBACK_", {"NO_PLAN": -1}),
        estimator_defines=estimator_defines,
        input_fields=cabi.c_struct_body(cabi.INPUT_FIELDS),
        output_fields=cabi.c_struct_body(cabi.OUTPUT_FIELDS),
        N_MPC=n_mpc,
        MAX_DECISION=max_decision,
        N_PARAM=N_PARAMETERS,
        MAX_X=max_x,
        MAX_TRAJ=max_traj,
        SZ_ARG=max(sz["ARG"], 2),
        SZ_RES=max(sz["RES"], 3),
        SZ_IW=max(sz["IW"], 1),
        SZ_W=max(sz["W"], 1),
        nonlinear_fields=_nonlinear_fields(n_nl, max_nlx, max_nlg),
        nonlinear_alloc_note=(
            "; the nonlinear tilt MPC's SQP Functions still call DAQP through CasADi's generated\n"
            " * interface, whose set-up allocates and frees at every QP solve"
            if n_nl
            else ""
        ),
    )
    (root / "include" / f"{P}.h").write_text(header)

    offsets, k = [], 0
    for name, n in PARAMETER_LAYOUT.items():
        offsets.append(f"#define {PU}_PAR_{name.upper()} {k}")
        k += n
    margin = sup.external_force_margin
    fallen_tables = _fallen_tables(prep.supervisor)
    internal = render(
        "internal.h.in",
        **common,
        psi_dot_direct=c_double(sup.psi_dot_direct),
        psi_dot_impact_limit=c_double(sup.psi_dot_impact_limit),
        tilt_detection_angle=c_double(sup.tilt_detection_angle),
        tilt_detection_rate=c_double(sup.tilt_detection_rate),
        landed_angle=c_double(sup.landed_angle),
        settle_time=c_double(sup.settle_time),
        fallen_angle=c_double(sup.fallen_angle),
        fallen_region=int(sup.fallen_criterion == "region"),
        fallen_rate_margin=c_double(sup.fallen_rate_margin),
        fallen_confirm_time=c_double(sup.fallen_confirm_time),
        fallen_n=len(fallen_tables[0][0]),
        has_margin=int(margin is not None),
        external_force_margin=c_double(0.0 if margin is None else margin),
        tilt_exit_rate=c_double(sup.exit_rate),
        has_push_margin=int(sup.tilt_push_margin is not None),
        tilt_push_margin=c_double(0.0 if sup.tilt_push_margin is None else sup.tilt_push_margin),
        has_exit_push=int(sup.tilt_exit_push is not None),
        tilt_exit_push=c_double(0.0 if sup.tilt_exit_push is None else sup.tilt_exit_push),
        retilt_rate_margin=c_double(prep.supervisor.retilt_rate_margin),
        time_eps=c_double(TIME_EPS),
        dt=c_double(ctrl.resolve_period),
        base_acceleration=c_double(robot.limits.base_acceleration),
        sampling_period=c_double(ctrl.sampling_period),
        has_lag=int(ctrl.command.base_velocity_time_constant > 0.0),
        lag_tau=c_double(ctrl.command.base_velocity_time_constant),
        lag_bisection_steps=LAG_BISECTION_STEPS,
        tilt_first_sample=int(ctrl.command.tilt_acceleration == "first_sample"),
        upper_body_reference=int(ctrl.command.upper_body_source == "reference"),
        feasibility_check=c_double(ctrl.solver.feasibility_check),
        **_disturbance_fields(robot, ctrl),
        N_PARAM=N_PARAMETERS,
        param_defines="\n".join(offsets),
        N_MPC=n_mpc,
        casadi_prototypes="\n".join(prototypes),
        daqp_max_a=max([q["n"] * q["na"] for q in qp_entries] + [1]),
        N_NL=n_nl,
        nl_extern=f"extern const {P}_nl_def {P}_NL[{PU}_N_NL];" if n_nl else "",
    )
    (root / "src" / f"{P}_internal.h").write_text(internal)
    (root / "src" / f"{P}_daqp.h").write_text(
        render(
            "daqp.h.in",
            **common,
            warm_start=int(bool(getattr(prep, "warm_start", False))),
            iter_cap=getattr(prep, "iteration_cap", None) or ctrl.solver.max_iterations,
        )
    )

    exact = prep.estimators["exact_rotation"]
    paper = prep.estimators["paper"]
    sources = {
        "supervisor": render(
            "supervisor.c.in",
            **common,
            fallen_len=", ".join(str(n) for n in fallen_tables[2]),
            fallen_psi=", ".join("{" + ", ".join(map(c_double, x)) + "}" for x in fallen_tables[0]),
            fallen_psi_dot_max=", ".join("{" + ", ".join(map(c_double, y)) + "}" for y in fallen_tables[1]),
        ),
        "impact": render(
            "impact.c.in",
            **common,
            exact_inertia=", ".join(c_double(exact[a].inertia) for a in AXIS_NAMES),
            exact_top_angle=", ".join(c_double(exact[a].top_angle) for a in AXIS_NAMES),
            exact_v0=", ".join(c_double(exact[a].potential_at_rest) for a in AXIS_NAMES),
            exact_v_top=", ".join(c_double(exact[a].potential_at_top) for a in AXIS_NAMES),
            exact_v_functions=", ".join(names["V"]),
            exact_dv_functions=", ".join(names["dV"]),
            paper_tip_over_angle=", ".join(c_double(paper[a].tip_over_angle) for a in AXIS_NAMES),
            paper_acc_functions=", ".join(names["acc28"]),
            impact_sz_arg=isz["ARG"],
            impact_sz_res=isz["RES"],
            impact_sz_iw=isz["IW"],
            impact_sz_w=isz["W"],
        ),
        "mpc": render(
            "mpc.c.in",
            **common,
            exitflag_cases="\n".join(
                f"    case {flag}:\n        return {PU}_STATUS_{status.upper()};"
                for flag, status in sorted(DAQP_EXIT.items())
            ),
        ),
        "step": render("step.c.in", **common),
        "daqp": render(
            "daqp.c.in", **common, qp_list=", ".join(f"&{q['entry']}_qp" for q in qp_entries) or "NULL"
        ),
        **({"nonlinear": _render_nonlinear(prep)} if n_nl else {}),
        "tables": render(
            "tables.c.in",
            **common,
            mpc_table="\n".join(table_rows),
            nl_table=(
                f"\nconst {P}_nl_def {P}_NL[{PU}_N_NL] = {{\n" + "\n".join(nl_rows) + "\n};\n" if n_nl else ""
            ),
            state_names="\n".join(f'    case {PU}_{s.upper()}:\n        return "{s}";' for s in STATES),
            axis_names=_name_cases(PU, AXIS_NAMES, "AXIS_", "none", "NONE"),
            status_names=_name_cases(PU, STATUSES, "STATUS_", "no_qp", "NONE"),
            fallback_names=_name_cases(PU, FALLBACKS, "FALLBACK_", "no_plan", "NO_PLAN"),
        ),
    }
    for stem, text in sources.items():
        (root / "src" / f"{P}_{stem}.c").write_text(text)

    csv_h = render(
        "csv_io.h.in",
        **common,
        input_csv_header=",".join(cabi.INPUT_CSV_COLUMNS),
        output_csv_header=",".join(cabi.OUTPUT_CSV_COLUMNS),
        n_input_columns=len(cabi.INPUT_CSV_COLUMNS),
        n_output_columns=len(cabi.OUTPUT_CSV_COLUMNS),
        n_decision_columns=cabi.N_DECISION_COLUMNS,
    )
    (root / "example" / f"{P}_csv.h").write_text(csv_h)
    (root / "example" / "main.c").write_text(render("main.c.in", **common))
    (root / "bench" / "bench.c").write_text(render("bench.c.in", **common))

    template_sources = [f"src/{P}_{stem}.c" for stem in (*_TEMPLATE_FILES, *(("nonlinear",) if n_nl else ()))]
    casadi_sources = [w["file"] for w in wrappers] + [f"gen/{P}_impact_gen.c"]
    (root / "Makefile").write_text(
        render(
            "Makefile.in",
            P=P,
            PU=PU,
            template_sources=" \\\n    ".join(template_sources),
            casadi_sources=" \\\n    ".join(casadi_sources),
            casadi_generated=" \\\n    ".join(f"gen/{w['gen']}.c" for w in wrappers),
            casadi_wrapper_deps="\n".join(
                f"$(BUILD)/{w['file'][:-2]}.o: gen/{w['gen']}.c gen/{w['gen']}.h" for w in wrappers
            ),
        )
    )
    (root / "CMakeLists.txt").write_text(
        render(
            "CMakeLists.txt.in",
            P=P,
            PU=PU,
            cmake_template_sources="\n".join(f"  {s}" for s in template_sources),
            cmake_casadi_sources="\n".join(f"  {s}" for s in casadi_sources),
        )
    )


def _disturbance_fields(robot: Robot, ctrl: ControllerConfig) -> dict[str, Any]:
    """The template values of ``tilt.disturbance`` (from
    :func:`~toolbox.control.disturbance.residual_coefficients`)."""
    dist = ctrl.tilt.disturbance
    co = [residual_coefficients(robot, a) for a in AXIS_NAMES]
    return {
        "has_disturbance": int(dist is not None),
        "dist_filter_tau": c_double(0.0 if dist is None else dist.filter_time_constant),
        "dist_gain": c_double(1.0 if dist is None else dist.gain),
        "dist_max_abs": c_double(1.0 if dist is None else dist.max_abs),
        "dist_tipping_only": int(dist is not None and dist.tipping_only),
        "dist_max_acc": c_double(co[0].max_acceleration),
        "dist_A": c_double(co[0].A),
        "dist_B": c_double(co[0].B),
        "dist_m_c": c_double(co[0].m_c),
        "dist_k_b": c_double(co[0].k_b),
        "dist_k_c": c_double(co[0].k_c),
        "dist_K": ", ".join(c_double(k.K) for k in co),
        "dist_normal": ", ".join(c_double(k.normal_angle) for k in co),
    }


def _fallen_tables(supervisor: Supervisor) -> tuple[list[list[float]], list[list[float]], list[int]]:
    """The supervisor's region tables by axis (``fallen_criterion`` 'region'), padded to one length
    with their last point: (psi rows, psi_dot_max rows, true lengths); one zero point each otherwise."""
    if supervisor.cfg.fallen_criterion != "region":
        return [[0.0]] * 3, [[0.0]] * 3, [1] * 3
    bounds = [supervisor.bound(a) for a in AXIS_NAMES]
    n = max(b.psi.size for b in bounds)
    pad = lambda v: [float(x) for x in v] + [float(v[-1])] * (n - v.size)  # noqa: E731
    return [pad(b.psi) for b in bounds], [pad(b.psi_dot_max) for b in bounds], [b.psi.size for b in bounds]
