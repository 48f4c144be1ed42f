"""Where a tilt can still be recovered: a bound ψ̇_max(ψ) about one tilt axis, as a table.

The supervisor's region criterion for 'fallen' (:class:`~toolbox.model.config.SupervisorConfig`
``fallen_criterion: region``) and the run summary's plant-truth check
(:func:`toolbox.experiments.runner.summarize`) ask one question: can the tilt state (ψ rad, ψ̇ rad/s,
> 0 tilting further) about an edge still be brought back on three wheels? Both answer it with a
:class:`RecoveryBound`: a piecewise-linear ``ψ̇_max(ψ)`` on a grid of ψ (rad, from 0); a state is
*inside* when ``ψ̇ ≤ ψ̇_max(ψ)`` (``ψ̇_max`` < 0 beyond the angle where the robot can no longer be held:
there it must already be coming back that fast). Beyond the grid's last angle every state is outside.

Two sources of the table:

* :func:`actuated_outer_bound` (closed form, milliseconds, the default): an **outer** estimate, i.e. a
  state outside it cannot be recovered even by the best control (so 'fallen' is never declared on a
  robot the actuators could still save), on the exact rotation (3) of the two point masses
  (:func:`toolbox.model.equations.tilt_dynamics_along_direction`). Relaxations, each one enlarging the
  region: the base accelerates at ``±base_acceleration`` toward the best side from the start; the
  base velocity limit, the touchdown-rate limit and the positive normal force are ignored; the
  upper-body offset ``c̄ − b̄`` holds the most favourable value of the reach box; a fast offset motion
  (the model bounds its range only) rotates the rigid body by at most ``δ = m_c h · (2 k) / I``
  (angular momentum about the pivot; ``k`` the reach along the tilt direction, ``I`` the smallest pivot
  inertia over the reach box), so the table is shifted by δ toward larger ψ. With the base at the
  fixed best acceleration ψ̈ does not depend on ψ̇ (checked numerically in the tests), and energy along
  ψ gives ``ψ̇_max(ψ)² = 2 ∫_ψ^{ψ_h} −ψ̈_min dψ'`` up to the hold angle ψ_h where ``ψ̈_min = 0``, and
  ``−√(2 ∫_{ψ_h}^ψ ψ̈_min dψ')`` beyond it. It is not the viability limit (the velocity and touchdown
  bounds make the true region smaller), only a bound no recoverable state crosses within the model.
* :func:`passive_bound`: no actuation (base and upper body held), the exact-rotation energy of
  :class:`~toolbox.control.impact.ExactRotationImpactEstimator`: the robot comes back by itself iff
  inside. Used for the run summary once the supervisor has given up (the base stopped).
* a precomputed region file of :mod:`toolbox.viability` (``supervisor.fallen_region``), loaded by
  :func:`region_bound` (the table of ``ViabilityRegion.psi`` / ``psi_dot_max``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.control.impact import ExactRotationImpactEstimator
from toolbox.exceptions import ConfigError
from toolbox.model.config import AXIS_NAMES, ControllerConfig
from toolbox.model.equations import tilt_dynamics_along_direction
from toolbox.model.robot import Robot
from toolbox.viability import ViabilityLimits, ViabilityRegion

_PSI_LAST = math.pi / 2  # rad: the grid ends here (lying)
_PROJECT_ROOT = Path(__file__).resolve().parents[2]
REGENERATE = (
    "regenerate: toolbox viability --robot configs/robots/pepper.yaml --controller "
    "configs/controllers/paper.yaml --axis <axis> --psi-grid 0:0.8:17 --out <dir>, then copy "
    "<dir>/viability.json to configs/viability/pepper_<axis>.json"
)
"""The command that writes the shipped region files ``configs/viability/pepper_<axis>.json``."""


@dataclass(frozen=True)
class RecoveryBound:
    """A bound ψ̇_max(ψ) about one tilt axis (see the module docstring).

    Attributes:
        axis: 'front' | 'left' | 'right'.
        psi: increasing grid of tilt angles, rad, ``psi[0] = 0``.
        psi_dot_max: the largest recoverable tilt rate at each grid angle, rad/s (negative: the robot
            must already be coming back at least that fast).
        source: where the table comes from ('actuated_outer', 'passive' or the region file).
    """

    axis: str
    psi: np.ndarray
    psi_dot_max: np.ndarray
    source: str

    def __post_init__(self) -> None:
        psi, top = np.asarray(self.psi, float), np.asarray(self.psi_dot_max, float)
        if self.axis not in AXIS_NAMES:
            raise ConfigError(f"RecoveryBound.axis must be one of {list(AXIS_NAMES)}, got {self.axis!r}")
        if psi.ndim != 1 or psi.shape != top.shape or psi.size < 2:
            raise ConfigError("RecoveryBound: psi and psi_dot_max must be 1-D arrays of one length >= 2")
        if not (np.all(np.isfinite(psi)) and np.all(np.isfinite(top))):
            raise ConfigError("RecoveryBound: psi and psi_dot_max must be finite")
        if psi[0] != 0.0 or np.any(np.diff(psi) <= 0.0):
            raise ConfigError("RecoveryBound.psi must start at 0 rad and increase strictly")
        object.__setattr__(self, "psi", psi)
        object.__setattr__(self, "psi_dot_max", top)

    @property
    def psi_last(self) -> float:
        """The grid's last angle, rad: every state beyond it is outside."""
        return float(self.psi[-1])

    def psi_dot_max_at(self, psi: float) -> float:
        """ψ̇_max at ``psi`` (rad; linear interpolation, negatives count as 0), rad/s; −inf beyond the grid."""
        psi = max(float(psi), 0.0)
        if psi > self.psi_last:
            return -math.inf
        return float(np.interp(psi, self.psi, self.psi_dot_max))

    def contains(self, psi: float, psi_dot: float, margin: float = 0.0) -> bool:
        """True if (ψ rad, ψ̇ rad/s) is inside, with ``margin`` rad/s added to ψ̇_max."""
        return float(psi_dot) <= self.psi_dot_max_at(psi) + margin


def _energy_table(psi: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """ψ̇_max on the grid ``psi`` from the least tilt acceleration ``acc`` (rad/s²) at each angle.

    The hold angle ψ_h is the first zero of ``acc`` (linear between grid points); trapezoidal
    integration of ``acc`` from ψ_h, signed as in the module docstring.
    """
    above = np.nonzero(acc >= 0.0)[0]
    if above.size == 0:  # decelerates everywhere up to the last angle
        k = psi.size - 1
        psi_h = float(psi[-1])
    else:
        k = int(above[0])
        if k == 0:
            psi_h = 0.0
        else:
            a0, a1 = acc[k - 1], acc[k]
            psi_h = float(psi[k - 1] + (psi[k] - psi[k - 1]) * (-a0) / (a1 - a0))
    # integral of acc from psi_h to each grid angle (acc linear in between)
    x = np.concatenate([psi[:k], [psi_h], psi[k:]])
    y = np.concatenate([acc[:k], [0.0], acc[k:]])
    seg = 0.5 * (y[1:] + y[:-1]) * np.diff(x)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    integral = cum - cum[k]  # ∫_{ψ_h}^{x} acc
    integral = np.delete(integral, k)
    # below ψ_h: ½ψ̇_max² = ∫_ψ^{ψ_h} −acc = integral; beyond: ½ψ̇² must exceed ∫_{ψ_h}^ψ acc = integral
    root = np.sqrt(np.maximum(2.0 * integral, 0.0))
    return np.where(psi <= psi_h, root, -root)


def actuated_outer_bound(robot: Robot, axis: str, n: int = 158) -> RecoveryBound:
    """The closed-form outer bound of the recoverable states about ``axis`` (module docstring), on
    ``n`` grid angles from 0 to π/2."""
    geom = robot.axis(axis)
    P, lim = robot.params, robot.limits
    k = robot.reach_along(geom.normal)
    psi_s, a_s, o_s = ca.SX.sym("psi"), ca.SX.sym("a"), ca.SX.sym("o")
    acc_expr, _ = tilt_dynamics_along_direction(P, geom.d, 0.0, 0.0, a_s, o_s, 0.0, 0.0, psi_s, 0.0)
    acc_f = ca.Function("acc", [psi_s, a_s, o_s], [acc_expr])
    grid = np.linspace(0.0, _PSI_LAST, n)
    offsets = np.linspace(-k, k, 9)
    cases = [(a, o) for a in (-lim.base_acceleration, lim.base_acceleration) for o in offsets]
    pp = np.repeat(grid, len(cases))
    aa = np.tile([a for a, _ in cases], n)
    oo = np.tile([o for _, o in cases], n)
    values = np.asarray(acc_f.map(pp.size)(pp, aa, oo)).reshape(n, len(cases))
    acc = values.min(axis=1)
    table = _energy_table(grid, acc)
    inertia = min(P.m_b * (P.l**2 + geom.d**2) + P.m_c * (P.h**2 + (geom.d - o) ** 2) for o in offsets)
    delta = P.m_c * P.h * 2.0 * k / inertia
    shifted = np.interp(grid - delta, grid, table, left=float(table[0]))
    # the first δ of the grid: states that an offset motion brings down to ψ = 0 (at most ψ̇_max(0))
    return RecoveryBound(axis, grid, shifted, f"actuated_outer(delta={delta:.3f} rad)")


def passive_bound(robot: Robot, axis: str, n: int = 158) -> RecoveryBound:
    """The passive region about ``axis``: base and upper body held (upper body above the base centre),
    energy of the exact rotation (3); inside iff the robot comes back by itself."""
    est = ExactRotationImpactEstimator(robot.params, robot.axis(axis).d)
    grid = np.linspace(0.0, _PSI_LAST, n)
    acc = np.array([est.tilt_acceleration(p) for p in grid])
    return RecoveryBound(axis, grid, _energy_table(grid, acc), "passive")


def region_path(path: str | Path) -> Path:
    """Where the region file ``path`` of ``supervisor.fallen_region`` is read from: a relative path from
    the current directory if it is a file there, else from the project root."""
    p = Path(path)
    if not p.is_absolute() and not p.is_file():
        p = _PROJECT_ROOT / p
    return p


def region_bound(path: str | Path, robot: Robot, config: ControllerConfig, axis: str) -> RecoveryBound:
    """The table of a precomputed viability region file (``toolbox viability``'s JSON) about ``axis``.

    The file is checked against ``robot`` and the limits of ``config`` by ``ViabilityRegion.from_json``
    (a stale region raises its one-line error naming the regenerate command). ConfigError if the file
    is missing or the viability package is not installed. A relative ``path`` is taken from the
    current directory, else from the project root.
    """
    p = region_path(path)
    if not p.is_file():
        raise ConfigError(f"supervisor.fallen_region.{axis}: {path}: region file not found")
    limits = ViabilityLimits.from_configs(robot, config, axis)
    try:
        region = ViabilityRegion.from_json(p, robot=robot, limits=limits)
    except ConfigError as exc:  # stale: name the command that regenerates it
        raise ConfigError(f"supervisor.fallen_region.{axis}: {exc} ({REGENERATE})") from None
    if region.axis != axis:
        raise ConfigError(f"supervisor.fallen_region.{axis}: {path} is the region of axis {region.axis!r}")
    if region.failed:
        raise ConfigError(
            f"supervisor.fallen_region.{axis}: {path} has failed grid points at psi {region.failed} rad: "
            f"recompute it ({REGENERATE})"
        )
    psi = np.asarray(region.psi, float)
    top = np.asarray(region.psi_dot_max, float)
    if psi[0] > 0.0:  # the region's first angle holds down to ψ = 0 (ψ̇_max decreases with ψ)
        psi, top = np.concatenate([[0.0], psi]), np.concatenate([[top[0]], top])
    return RecoveryBound(axis, psi, top, str(path))


def supervisor_bound(config: ControllerConfig, robot: Robot, axis: str) -> RecoveryBound:
    """The region of ``axis`` for the supervisor's ``fallen_criterion`` 'region': the file of
    ``config.supervisor.fallen_region`` for that axis, else :func:`actuated_outer_bound`."""
    files = config.supervisor.fallen_region or {}
    if axis in files:
        return region_bound(files[axis], robot, config, axis)
    return actuated_outer_bound(robot, axis)
