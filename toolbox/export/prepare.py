"""The export request, checked: configs, prefix, output folder, the MPCs and estimators built in memory.

:func:`prepare_export` raises every error a user can cause as a one-line
:class:`~toolbox.exceptions.ToolboxError` before anything is written (see :mod:`toolbox.export.codegen`).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca

from toolbox import atomic
from toolbox.control.controller import MpcSet, build_mpcs
from toolbox.control.impact import (
    IMPACT_ESTIMATOR_KINDS,
    make_impact_estimator,
)
from toolbox.control.recovery_bound import supervisor_bound
from toolbox.control.supervisor import Supervisor
from toolbox.exceptions import ToolboxError
from toolbox.model.config import AXIS_NAMES, ControllerConfig, RobotConfig, load_controller, load_robot
from toolbox.model.robot import Robot
from toolbox.mpc.solve_mpc import Mpc
from toolbox.mpc.state import PARAMETER_LAYOUT
from toolbox.mpc.tilt_nonlinear import NonlinearTiltMpc
from toolbox.qp.casadi_conic import CasadiConicBackend

MANIFEST = "toolbox_export.json"
"""The file that marks a folder as an export (and describes it)."""

DEFAULT_PREFIX = "tilt_mpc"
NL_KINDS = ("hard", "soft")
"""The NLPs of a nonlinear tilt MPC, in the order of the C tables."""
_PREFIX_RE = re.compile(r"^[a-z][a-z0-9_]{0,30}$")
_EXPECTED_LAYOUT = {
    "b": 6,
    "c": 6,
    "psi": 3,
    "yaw": 1,
    "yaw_rate": 1,
    "base_velocity_ref": 2,
    "base_position_ref": 2,
    "cop_offset_ref": 2,
    "upper_body_offset_ref": 2,
    "tilt_disturbance": 1,
}


def qp_functions(mpc: Mpc) -> tuple[ca.Function, ca.Function]:
    """The composed CasADi Functions ``p → (x, traj, violation)`` of ``mpc``'s hard and soft QPs: the
    very objects its DAQP backends evaluate in Python (``Mpc.backends``: hard, soft)."""
    backends = mpc.backends  # what Mpc.solve calls
    for b in backends:
        if not isinstance(b, CasadiConicBackend) or b.name != "daqp":
            raise ToolboxError(
                f"the C export supports linear MPCs on the DAQP backend only; {type(mpc).__name__} "
                f"{getattr(mpc, 'mode', '?')} has backend {getattr(b, 'name', b)!r}"
            )
    return backends[0].function, backends[1].function


def casadi_folder() -> Path:
    """The installed casadi package's folder (DAQP headers and static library live there)."""
    return Path(ca.__file__).resolve().parent


def daqp_files() -> tuple[list[Path], Path, Path | None]:
    """(DAQP headers, host static library, DAQP licence) shipped with the casadi wheel."""
    root = casadi_folder()
    headers = sorted((root / "include" / "daqp").glob("*.h"))
    lib = root / "libdaqpstat.a"
    lic = root / "include" / "licenses" / "daqp-external" / "LICENSE"
    if not headers or not lib.is_file():
        raise ToolboxError(
            f"the casadi package in {root} has no DAQP headers (include/daqp/*.h) or static library "
            "(libdaqpstat.a): cannot export"
        )
    return headers, lib, lic if lic.is_file() else None


@dataclass
class MpcExport:
    """One MPC of the export: where it sits in the C table and what is generated for it.

    Attributes:
        slot: index in the C table (0 no tilt, 1 + axis tilt, 4 + axis landing).
        tag: e.g. 'no_tilt', 'tilt_front'.
        mpc: the Python MPC (its backends' Functions are generated).
        hard, soft: the composed QP Functions of a linear MPC (None for a nonlinear one).
        outputs: ``(x, p) → traj`` (a nonlinear MPC's also returns its violation, not used in C).
        sqp: a nonlinear tilt MPC's ``{'hard': (iteration, check), 'soft': ...}``
            (:func:`toolbox.mpc.tilt_nonlinear.sqp_functions`), else None.
    """

    slot: int
    tag: str
    mpc: Mpc | NonlinearTiltMpc
    hard: ca.Function | None
    soft: ca.Function | None
    outputs: ca.Function
    sqp: dict[str, tuple[ca.Function, ca.Function]] | None = None

    @property
    def name(self) -> str:
        """The MPC's name in Python (its QP's, or ``tilt_nonlinear_<axis>``)."""
        return self.mpc.hard_nlp.name if self.sqp is not None else self.mpc.hard.name

    @property
    def n_decision(self) -> int:
        return self.mpc.n_decision if self.sqp is not None else self.mpc.hard.n_decision

    @property
    def n_traj(self) -> int:
        return self.outputs.nnz_out(0) if self.sqp is not None else self.hard.nnz_out(1)


@dataclass
class PreparedExport:
    """A checked export request with everything built in memory; nothing is written yet."""

    robot_path: Path
    controller_path: Path
    robot_config: RobotConfig
    controller_config: ControllerConfig
    robot: Robot
    mpcs: MpcSet
    out: Path
    prefix: str
    force: bool
    exports: list[MpcExport]
    estimators: dict[str, dict[str, Any]]
    supervisor: Supervisor
    daqp_headers: list[Path]
    daqp_lib: Path
    daqp_license: Path | None


def _check_output_folder(out: Path, force: bool) -> None:
    """Refuse an output folder that cannot be written, or that holds files (without --force)."""
    if out.exists() and not out.is_dir():
        raise ToolboxError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise ToolboxError(f"--out {out}: folder is not empty (use --force to replace it)")
        if not (out / MANIFEST).is_file():
            raise ToolboxError(
                f"--out {out}: folder is not empty and is not a previous export (no {MANIFEST}): "
                "refusing to replace it even with --force"
            )
    probe = out if out.exists() else out.parent
    while not probe.exists():
        probe = probe.parent
    target = out if out.exists() else probe
    if not target.is_dir() or not os.access(target, os.W_OK | os.X_OK):
        raise ToolboxError(f"--out {out}: not a writable folder ({target} is not writable)")
    why = atomic.cannot_create_in(target)
    if why is not None:
        raise ToolboxError(f"--out {out}: not a writable folder ({target}: {why})")
    if out.exists() and not os.access(out.parent, os.W_OK | os.X_OK):
        raise ToolboxError(f"--out {out}: its parent {out.parent} is not writable (the folder is replaced)")


def _mpc_slot(mode: str, axis: str | None) -> int:
    if mode == "no_tilt":
        return 0
    i = AXIS_NAMES.index(axis)
    return 1 + i if mode == "tilt" else 4 + i


def prepare_export(
    robot: str | Path,
    controller: str | Path,
    out: str | Path,
    prefix: str = DEFAULT_PREFIX,
    force: bool = False,
    mpcs: MpcSet | None = None,
) -> PreparedExport:
    """Check an export request and build what it needs in memory (MPCs, estimators): every error a
    user can cause is raised here as a one-line :class:`ToolboxError`, before anything is written.

    Args:
        robot, controller: the robot and controller configs (YAML).
        out: the output folder (created; an existing non-empty one only with ``force``).
        prefix: the C symbol prefix (lower-case identifier, ≤ 31 characters).
        force: replace an existing export in ``out``.
        mpcs: prebuilt MPCs of :func:`build_mpcs` for these configs (default: built here, ~4 s).
    """
    robot_path, controller_path, out = Path(robot), Path(controller), Path(out)
    robot_cfg = load_robot(robot_path)
    ctrl_cfg = load_controller(controller_path)
    if not _PREFIX_RE.match(prefix):
        raise ToolboxError(f"--prefix {prefix!r}: must be a lower-case C identifier of at most 31 characters")
    if ctrl_cfg.solver.backend != "daqp":
        raise ToolboxError(
            f"{controller_path}: field 'solver.backend' is {ctrl_cfg.solver.backend!r}; the C export "
            "generates the DAQP backend only (set it to 'daqp')"
        )
    nl = ctrl_cfg.tilt.nonlinear
    if ctrl_cfg.tilt.model == "nonlinear" and nl.hessian != "gauss_newton":
        raise ToolboxError(
            f"{controller_path}: field 'tilt.nonlinear.hessian' is {nl.hessian!r}; the C export generates "
            "the Gauss-Newton SQP of the nonlinear tilt MPC only (set it to 'gauss_newton')"
        )
    dist = ctrl_cfg.tilt.disturbance
    if dist is not None and dist.accelerations != "reference":
        raise ToolboxError(
            f"{controller_path}: field 'tilt.disturbance.accelerations' is {dist.accelerations!r}; the C "
            "export's input has no measured accelerations (set it to 'reference')"
        )
    if dict(PARAMETER_LAYOUT) != _EXPECTED_LAYOUT:
        raise RuntimeError("toolbox.mpc.state.PARAMETER_LAYOUT changed: update templates/step.c.in")
    _check_output_folder(out, force)
    headers, lib, lic = daqp_files()
    model = Robot(robot_cfg)
    if mpcs is None:
        try:
            mpcs = build_mpcs(model, ctrl_cfg, backend="daqp")
        except ToolboxError:
            raise
        except ValueError as exc:  # e.g. a (N, T) pair refused by the prediction layer
            raise ToolboxError(str(exc)) from None
    exports = []
    for (mode, axis), m in mpcs.items():
        tag = mode if axis is None else f"{mode}_{axis}"
        if isinstance(m, NonlinearTiltMpc):
            if m.backend_name != "daqp":
                raise ToolboxError(
                    f"the C export supports the nonlinear tilt MPC on DAQP only, got {m.backend_name!r}"
                )
            exports.append(
                MpcExport(_mpc_slot(mode, axis), tag, m, None, None, m.output_function, dict(m.sqp_functions))
            )
            continue
        hard, soft = qp_functions(m)
        exports.append(MpcExport(_mpc_slot(mode, axis), tag, m, hard, soft, m.hard.outputs))
    exports.sort(key=lambda e: e.slot)
    if [e.slot for e in exports] != list(range(len(exports))):
        raise RuntimeError(f"unexpected set of MPCs {[e.tag for e in exports]}")
    estimators = {
        kind: {axis: make_impact_estimator(kind, model, axis) for axis in AXIS_NAMES}
        for kind in IMPACT_ESTIMATOR_KINDS
    }
    sup = ctrl_cfg.supervisor
    supervisor = Supervisor(
        sup,
        lambda axis: make_impact_estimator(sup.impact_estimator, model, axis),
        bound_factory=lambda axis: supervisor_bound(ctrl_cfg, model, axis),
    )
    return PreparedExport(
        robot_path,
        controller_path,
        robot_cfg,
        ctrl_cfg,
        model,
        mpcs,
        out,
        prefix,
        force,
        exports,
        estimators,
        supervisor,
        headers,
        lib,
        lic,
    )
