"""The C interface of an exported controller: one description, rendered to the C header and to ctypes.

The fields of ``<prefix>_input`` and ``<prefix>_output`` are listed once here (:data:`INPUT_FIELDS`,
:data:`OUTPUT_FIELDS`); :func:`c_struct_body` renders them into the generated header and
:func:`ctypes_struct` into the matching :mod:`ctypes` structures used by the verification, so the two
cannot drift apart.

Units and frames (SI): positions m, velocities m/s, accelerations m/s², angles rad, rates rad/s, time s.
"World" is the world frame (x, y horizontal, z up); "base frame" is x forward, y left, rotated by the
yaw. ``b`` and ``c`` are the "bar" CoM motions of :mod:`toolbox.control.types` (rows x, y; columns
position, velocity, acceleration).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from toolbox.control.supervisor import STATES
from toolbox.model.config import AXIS_NAMES
from toolbox.mpc.plan import FALLBACKS
from toolbox.qp.backend import STATUSES


@dataclass(frozen=True)
class Field:
    """One member of a C struct.

    Attributes:
        name: the C member name.
        ctype: 'double' or 'int'.
        shape: array dimensions, () for a scalar.
        doc: what it is, with its unit and frame.
    """

    name: str
    ctype: str
    shape: tuple[int, ...]
    doc: str


INPUT_FIELDS: tuple[Field, ...] = (
    Field("t", "double", (), "time of the measurement, s (must not decrease between calls)"),
    Field(
        "b",
        "double",
        (2, 3),
        'base CoM "bar" motion, world frame: rows x, y; columns position m, velocity m/s, '
        "acceleration m/s^2 (the acceleration is not used: the controller keeps its own)",
    ),
    Field("c", "double", (2, 3), 'upper-body CoM "bar" motion, world frame, same layout as b'),
    Field(
        "psi",
        "double",
        (),
        "tilt angle about tilt_axis, rad (>= 0; 0 when flat); the supervisor reads it whatever "
        "tilt_axis, the MPCs only when tilt_axis != AXIS_NONE",
    ),
    Field("psi_dot", "double", (), "tilt rate about tilt_axis, rad/s (> 0: tilting further)"),
    Field("psi_ddot", "double", (), "tilt acceleration about tilt_axis, rad/s^2"),
    Field(
        "tilt_axis", "int", (), "edge the base pivots about: AXIS_FRONT, AXIS_LEFT, AXIS_RIGHT or AXIS_NONE"
    ),
    Field("yaw", "double", (), "base heading in the world, rad"),
    Field("yaw_rate", "double", (), "measured base yaw rate, rad/s"),
    Field("base_velocity_ref", "double", (2,), "no-tilt reference of the base velocity, world frame, m/s"),
    Field(
        "has_base_position_ref",
        "int",
        (),
        "1: base_position_ref is used; 0: the reference is the measured base position",
    ),
    Field("base_position_ref", "double", (2,), "no-tilt reference of the base position now, world frame, m"),
    Field("cop_offset_ref", "double", (2,), "no-tilt reference of CoP minus base CoM, base frame, m"),
    Field(
        "upper_body_offset_ref",
        "double",
        (2,),
        "no-tilt reference of upper-body CoM minus base CoM, base frame, m",
    ),
    Field("yaw_rate_ref", "double", (), "yaw rate commanded on three wheels (state NO_TILT), rad/s"),
)
"""Members of ``<prefix>_input``: the measured state of one control period and the references."""

OUTPUT_FIELDS: tuple[Field, ...] = (
    Field("base_velocity", "double", (2,), "base velocity command (wheels' set-point), world frame, m/s"),
    Field("yaw_rate", "double", (), "base yaw rate command, rad/s"),
    Field(
        "upper_body_velocity",
        "double",
        (2,),
        "upper-body CoM velocity relative to the base CoM, world frame, m/s",
    ),
    Field("state", "int", (), "supervisor state after this step: NO_TILT, TILT, LANDING or FALLEN"),
    Field("axis", "int", (), "tilt axis of the active MPC (tilt, landing), else AXIS_NONE"),
    Field("changed", "int", (), "1 if the supervisor changed state at this step"),
    Field("status", "int", (), "what DAQP said of the hard QP (STATUS_*), STATUS_NONE when fallen"),
    Field(
        "fallback", "int", (), "plan used: FALLBACK_NONE, _SOFT, _PREVIOUS_PLAN, _ZERO_JERK; -1 when fallen"
    ),
    Field(
        "frame_angle",
        "double",
        (),
        "world angle of the MPC frame, rad (0, or the tilt direction); NaN when fallen",
    ),
    Field("impact_evaluated", "int", (), "1 if the impact estimator was evaluated at this step"),
    Field("touchdown", "int", (), "1 if it predicts a passive touchdown"),
    Field("touchdown_rate", "double", (), "predicted tilt rate at touchdown, rad/s (<= 0); NaN if none"),
)
"""Members of ``<prefix>_output``: the commands of the next period and what the controller decided."""


def _c_decl(f: Field) -> str:
    dims = "".join(f"[{n}]" for n in f.shape)
    return f"{f.ctype} {f.name}{dims};"


def c_struct_body(fields: tuple[Field, ...], indent: str = "    ") -> str:
    """The members of a C struct, one per line with its documentation as a comment."""
    width = max(len(_c_decl(f)) for f in fields)
    return "\n".join(f"{indent}{_c_decl(f):<{width}}  /* {f.doc} */" for f in fields)


def _ctype_of(f: Field):
    t = ctypes.c_double if f.ctype == "double" else ctypes.c_int
    for n in reversed(f.shape):
        t = t * n
    return t


def ctypes_struct(name: str, fields: tuple[Field, ...]) -> type[ctypes.Structure]:
    """A :class:`ctypes.Structure` with the layout of the C struct of ``fields``."""
    return type(name, (ctypes.Structure,), {"_fields_": [(f.name, _ctype_of(f)) for f in fields]})


CInput = ctypes_struct("CInput", INPUT_FIELDS)
COutput = ctypes_struct("COutput", OUTPUT_FIELDS)

AXIS_CODES: dict[str | None, int] = {None: -1, **{a: i for i, a in enumerate(AXIS_NAMES)}}
STATE_CODES: dict[str, int] = {s: i for i, s in enumerate(STATES)}
STATUS_CODES: dict[str | None, int] = {None: -1, **{s: i for i, s in enumerate(STATUSES)}}
FALLBACK_CODES: dict[str | None, int] = {None: -1, **{f: i for i, f in enumerate(FALLBACKS)}}

INPUT_CSV_COLUMNS: tuple[str, ...] = (
    "reset",
    "t",
    *(f"{body}_{ax}_{q}" for body in ("b", "c") for ax in ("x", "y") for q in ("pos", "vel", "acc")),
    "psi",
    "psi_dot",
    "psi_ddot",
    "tilt_axis",
    "yaw",
    "yaw_rate",
    "ref_vx",
    "ref_vy",
    "ref_has_pos",
    "ref_px",
    "ref_py",
    "ref_cop_x",
    "ref_cop_y",
    "ref_ub_x",
    "ref_ub_y",
    "ref_yaw_rate",
)
"""Columns of the state CSV read by the example and the benchmark (``reset`` = 1 starts a new run)."""

OUTPUT_CSV_COLUMNS: tuple[str, ...] = (
    "state",
    "axis",
    "changed",
    "status",
    "fallback",
    "impact_evaluated",
    "touchdown",
    "touchdown_rate",
    "frame_angle",
    "base_vx",
    "base_vy",
    "yaw_rate",
    "ub_vx",
    "ub_vy",
)
"""Columns of the command CSV written by the example (and by the Python reference)."""

N_DECISION_COLUMNS = 7
"""The first columns of :data:`OUTPUT_CSV_COLUMNS` are decisions (compared exactly), the others numbers."""


class ExportedLibrary:
    """An exported controller loaded with :mod:`ctypes` (the shared library built by its Makefile).

    Args:
        path: the shared library, e.g. ``DIR/build/lib<prefix>.so``.
        prefix: the symbol prefix of the export.
    """

    def __init__(self, path: str | Path, prefix: str):
        self.path = Path(path)
        self.prefix = prefix
        self.lib = ctypes.CDLL(str(self.path))
        lib, p = self.lib, prefix
        self._step = getattr(lib, f"{p}_step")
        self._step.argtypes = [ctypes.POINTER(CInput), ctypes.POINTER(COutput), ctypes.c_void_p]
        self._step.restype = ctypes.c_int
        self._init = getattr(lib, f"{p}_init")
        self._init.argtypes = [ctypes.c_void_p]
        self._reset = getattr(lib, f"{p}_reset")
        self._reset.argtypes = [ctypes.c_void_p]
        size = getattr(lib, f"{p}_workspace_size")
        size.restype = ctypes.c_size_t
        self._ws = ctypes.create_string_buffer(int(size()))
        self._predict = getattr(lib, f"{p}_impact_predict")
        self._predict.argtypes = [
            ctypes.c_int,
            ctypes.c_int,
            ctypes.c_double,
            ctypes.c_double,
            ctypes.POINTER(ctypes.c_int),
            ctypes.POINTER(ctypes.c_double),
        ]
        self._predict.restype = ctypes.c_int
        self._acc = getattr(lib, f"{p}_impact_tilt_acceleration")
        self._acc.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_double]
        self._acc.restype = ctypes.c_double
        self._init(self._ws)
        self.input, self.output = CInput(), COutput()

    def reset(self) -> None:
        """``<prefix>_reset``: forget the supervisor history, previous plans and reference motion."""
        self._reset(self._ws)

    def step(self, inp: CInput | None = None) -> tuple[int, COutput]:
        """``<prefix>_step`` on ``inp`` (default: :attr:`input`); returns the code and :attr:`output`."""
        rc = self._step(ctypes.byref(inp or self.input), ctypes.byref(self.output), self._ws)
        return int(rc), self.output

    def impact_predict(self, kind: int, axis: int, psi: float, psi_dot: float) -> tuple[int, bool, float]:
        """``<prefix>_impact_predict``: (return code, touchdown, touchdown rate rad/s or NaN)."""
        td, rate = ctypes.c_int(), ctypes.c_double()
        rc = self._predict(kind, axis, psi, psi_dot, ctypes.byref(td), ctypes.byref(rate))
        return int(rc), bool(td.value), float(rate.value)

    def impact_tilt_acceleration(self, kind: int, axis: int, psi: float) -> float:
        """``<prefix>_impact_tilt_acceleration``: the gravity-only tilt acceleration, rad/s²."""
        return float(self._acc(kind, axis, psi))


def fill_input(
    inp: CInput,
    t: float,
    b: np.ndarray,
    c: np.ndarray,
    psi: float,
    psi_dot: float,
    psi_ddot: float,
    tilt_axis: str | None,
    yaw: float,
    yaw_rate: float,
    base_velocity_ref=(0.0, 0.0),
    base_position_ref=None,
    cop_offset_ref=(0.0, 0.0),
    upper_body_offset_ref=(0.0, 0.0),
    yaw_rate_ref: float = 0.0,
) -> CInput:
    """Set every member of ``inp`` (SI units, world frame; see :data:`INPUT_FIELDS`)."""
    inp.t = float(t)
    for i in range(2):
        for j in range(3):
            inp.b[i][j] = float(b[i][j])
            inp.c[i][j] = float(c[i][j])
    inp.psi, inp.psi_dot, inp.psi_ddot = float(psi), float(psi_dot), float(psi_ddot)
    inp.tilt_axis = AXIS_CODES[tilt_axis]
    inp.yaw, inp.yaw_rate = float(yaw), float(yaw_rate)
    inp.base_velocity_ref[0], inp.base_velocity_ref[1] = (float(v) for v in base_velocity_ref)
    inp.has_base_position_ref = 0 if base_position_ref is None else 1
    pos = (0.0, 0.0) if base_position_ref is None else base_position_ref
    inp.base_position_ref[0], inp.base_position_ref[1] = (float(v) for v in pos)
    inp.cop_offset_ref[0], inp.cop_offset_ref[1] = (float(v) for v in cop_offset_ref)
    inp.upper_body_offset_ref[0], inp.upper_body_offset_ref[1] = (float(v) for v in upper_body_offset_ref)
    inp.yaw_rate_ref = float(yaw_rate_ref)
    return inp
