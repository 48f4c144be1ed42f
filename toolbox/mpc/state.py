"""Measured state, references, and the parameter vector shared by every MPC.

Conventions (SI units, world frame unless stated):

* ``b``, ``c``: base and upper-body CoMs, arrays of shape (2, 3): rows x, y; columns position,
  velocity, acceleration. When the robot tilts they are the **"bar" positions** of the paper (where
  the CoMs would be if the base had not tilted), which is what the tilt MPC of (5)–(21) uses.
* ``psi``: tilt angle, rate, acceleration (rad, rad/s, rad/s²) about the active tilt axis, ψ ≥ 0.
* ``yaw``, ``yaw_rate``: heading of the base frame in the world, rad and rad/s; the yaw over the
  horizon is predicted as ``yaw + yaw_rate · t`` (a known input, so every constraint stays linear).
* ``tilt_disturbance``: an estimate δ of the external moment about the active tilt axis, in the units
  of the tilt relation (7) (kg·m: a moment divided by g), added to its right side; the tilt MPC
  predicts it over ``tilt.disturbance.hold`` (:mod:`toolbox.control.disturbance` estimates it).
* references: base velocity and position in the world frame; CoP and upper-body offsets relative
  to the base CoM in the *base* frame (usually zero).

Every MPC takes the same parameter vector (:data:`PARAMETER_LAYOUT`), so a controller packs the
state once whatever the mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from toolbox.exceptions import StateError

PARAMETER_LAYOUT: dict[str, int] = {
    "b": 6,  # [x, ẋ, ẍ, y, ẏ, ÿ] of the base CoM
    "c": 6,  # same for the upper-body CoM
    "psi": 3,  # [ψ, ψ̇, ψ̈]
    "yaw": 1,
    "yaw_rate": 1,
    "base_velocity_ref": 2,
    "base_position_ref": 2,
    "cop_offset_ref": 2,
    "upper_body_offset_ref": 2,
    "tilt_disturbance": 1,  # δ of the tilt relation (7), kg·m (0 unless tilt.disturbance is set)
}
N_PARAMETERS = sum(PARAMETER_LAYOUT.values())


def parameter_symbols() -> tuple[ca.SX, dict[str, ca.SX]]:
    """One SX vector ``p`` for :data:`PARAMETER_LAYOUT` and a dict of its named slices."""
    p = ca.SX.sym("p", N_PARAMETERS)
    parts, k = {}, 0
    for name, n in PARAMETER_LAYOUT.items():
        parts[name] = p[k : k + n]
        k += n
    return p, parts


@dataclass
class References:
    """References of the no-tilt MPC (world frame unless stated).

    Attributes:
        base_velocity: (vx, vy) m/s.
        base_position: (x, y) m at the current time; the position reference over the horizon moves
            with ``base_velocity``. ``None``: the current base position.
        cop_offset: CoP minus base CoM, base frame, m.
        upper_body_offset: upper-body CoM minus base CoM, base frame, m.
    """

    base_velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    base_position: np.ndarray | None = None
    cop_offset: np.ndarray = field(default_factory=lambda: np.zeros(2))
    upper_body_offset: np.ndarray = field(default_factory=lambda: np.zeros(2))


@dataclass
class MpcState:
    """The measured state an MPC starts from; see the module docstring for frames and units."""

    b: np.ndarray
    c: np.ndarray
    psi: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    yaw_rate: float = 0.0
    tilt_disturbance: float = 0.0

    def __post_init__(self) -> None:
        self.b = _array(self.b, (2, 3), "b")
        self.c = _array(self.c, (2, 3), "c")
        self.psi = _array(self.psi, (3,), "psi")
        for name in ("yaw", "yaw_rate", "tilt_disturbance"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise StateError(f"state key '{name}' must be a finite number, got {v}")
            setattr(self, name, v)


def _array(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise StateError(f"state key '{name}' must be numbers of shape {shape}") from None
    if a.shape != shape:
        raise StateError(f"state key '{name}' must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise StateError(f"state key '{name}' must be finite, got {a.tolist()}")
    return a


def pack_parameters(
    state: MpcState, refs: References | None = None, out: np.ndarray | None = None
) -> np.ndarray:
    """The parameter vector of :data:`PARAMETER_LAYOUT` for ``state`` and ``refs``."""
    refs = refs or References()
    p = np.empty(N_PARAMETERS) if out is None else out
    p[0:6] = state.b.ravel()
    p[6:12] = state.c.ravel()
    p[12:15] = state.psi
    p[15] = state.yaw
    p[16] = state.yaw_rate
    p[17:19] = refs.base_velocity
    p[19:21] = state.b[:, 0] if refs.base_position is None else refs.base_position
    p[21:23] = refs.cop_offset
    p[23:25] = refs.upper_body_offset
    p[25] = state.tilt_disturbance
    return p


def _axis_triplet(d: Any, key: str) -> np.ndarray:
    if not isinstance(d, dict) or set(d) != {"x", "y"}:
        raise StateError(f"state key '{key}' must be an object with keys 'x' and 'y'")
    return np.array([_user_array(d["x"], 3, f"{key}.x"), _user_array(d["y"], 3, f"{key}.y")])


USER_STATE_BOUNDS: dict[str, tuple[float, float]] = {
    "position": (-1e4, 1e4),  # m
    "velocity": (-20.0, 20.0),  # m/s
    "acceleration": (-1e3, 1e3),  # m/s²
    "psi": (0.0, math.pi / 2),  # rad: ψ ≥ 0 about the active axis, beyond π/2 the robot lies on the floor
    "psi_dot": (-1e3, 1e3),  # rad/s
    "psi_ddot": (-1e5, 1e5),  # rad/s²
    "yaw": (-1e3, 1e3),  # rad
    "yaw_rate": (-100.0, 100.0),  # rad/s
    "tilt_disturbance": (-1e3, 1e3),  # kg·m: a moment about the tilt axis over g (1e3: 9.8 kN·m)
}
"""Ranges of the numbers of a ``toolbox plan`` state (JSON): finite and physically possible."""

_TRIPLET = ("position", "velocity", "acceleration")


def _user_array(value: Any, n: int, key: str, kinds: tuple[str, ...] = _TRIPLET) -> list[float]:
    """``n`` numbers of a JSON state (booleans and strings refused), each in its kind's range."""
    if not isinstance(value, list) or len(value) != n:
        raise StateError(f"state key '{key}' must have shape ({n},) (a list of {n} numbers), got {value!r}")
    out = []
    for i, (v, kind) in enumerate(zip(value, kinds if len(kinds) == n else kinds[:1] * n, strict=True)):
        out.append(_number(v, f"{key}[{i}]", kind))
    return out


_STATE_KEYS = {"b", "c", "psi", "yaw", "yaw_rate", "tilt_disturbance", "references"}
_REF_KEYS = {"base_velocity", "base_position", "cop_offset", "upper_body_offset"}


def state_from_json(data: Any) -> tuple[MpcState, References]:
    """Parse the JSON state of ``toolbox plan``; raises :class:`StateError` with a one-line message.

    Keys: ``b``, ``c`` (required): ``{"x": [pos, vel, acc], "y": [...]}``; ``psi``: ``[angle, rate,
    acc]`` (default zeros); ``yaw``, ``yaw_rate`` (default 0); ``tilt_disturbance`` (kg·m, default 0;
    used by a tilt MPC with ``tilt.disturbance``); ``references``: ``{"base_velocity":
    [vx, vy], "base_position": [x, y], "cop_offset": [x, y], "upper_body_offset": [x, y]}``.
    """
    if not isinstance(data, dict):
        raise StateError("state must be a JSON object")
    unknown = set(data) - _STATE_KEYS
    if unknown:
        raise StateError(f"unknown state key(s) {sorted(unknown)}; allowed: {sorted(_STATE_KEYS)}")
    for k in ("b", "c"):
        if k not in data:
            raise StateError(f"state key '{k}' is missing")
    state = MpcState(
        b=_axis_triplet(data["b"], "b"),
        c=_axis_triplet(data["c"], "c"),
        psi=_user_array(data.get("psi", [0.0, 0.0, 0.0]), 3, "psi", ("psi", "psi_dot", "psi_ddot")),
        yaw=_number(data.get("yaw", 0.0), "yaw", "yaw"),
        yaw_rate=_number(data.get("yaw_rate", 0.0), "yaw_rate", "yaw_rate"),
        tilt_disturbance=_number(data.get("tilt_disturbance", 0.0), "tilt_disturbance", "tilt_disturbance"),
    )
    r = data.get("references", {})
    if not isinstance(r, dict):
        raise StateError("state key 'references' must be an object")
    unknown = set(r) - _REF_KEYS
    if unknown:
        raise StateError(f"unknown references key(s) {sorted(unknown)}; allowed: {sorted(_REF_KEYS)}")
    def ref(key: str, kind: str) -> np.ndarray:
        return np.array(_user_array(r.get(key, [0.0, 0.0]), 2, f"references.{key}", (kind,)))

    refs = References(
        base_velocity=ref("base_velocity", "velocity"),
        base_position=None if "base_position" not in r else ref("base_position", "position"),
        cop_offset=ref("cop_offset", "position"),
        upper_body_offset=ref("upper_body_offset", "position"),
    )
    return state, refs


def _number(v: Any, key: str, kind: str | None = None) -> float:
    """A number of a JSON state: not a boolean or a string, finite, and in ``USER_STATE_BOUNDS[kind]``."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise StateError(f"state key '{key}' must be a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise StateError(f"state key '{key}' must be a finite number, got {x}")
    if kind is not None:
        lo, hi = USER_STATE_BOUNDS[kind]
        if not lo <= x <= hi:
            raise StateError(f"state key '{key}' ({kind}) must be in [{lo:g}, {hi:g}], got {x:g}")
    return x
