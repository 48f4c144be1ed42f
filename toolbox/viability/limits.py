"""Actuation limits of the recovery problem, and the passive (unactuated) recovery limit.

Frame: everything is along the *tilt direction* x of one tilt axis (its outward normal, see
:class:`~toolbox.model.robot.TiltAxisGeometry`); ψ ≥ 0 tilts the robot towards it. SI units.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from typing import Any

import casadi as ca

from toolbox.exceptions import ConfigError
from toolbox.model.config import AXIS_NAMES, ControllerConfig, RobotConfig
from toolbox.model.equations import TwoMassParameters, tilt_rotation
from toolbox.model.robot import Robot

DEFAULT_UPPER_BODY_JERK = 50.0
"""m/s³: bound on the upper-body offset's jerk used by :meth:`ViabilityLimits.from_configs` (the robot
config has none; the value of the independent reference computation)."""


def _finite(name: str, value: float, *, lo: float | None = None) -> float:
    v = float(value)
    if not math.isfinite(v) or (lo is not None and v < lo):
        rng = "a finite number" if lo is None else f"a finite number >= {lo}"
        raise ConfigError(f"ViabilityLimits.{name} must be {rng}, got {value!r}")
    return v


@dataclass(frozen=True)
class ViabilityLimits:
    """Limits of the recovery optimal control problem, along the tilt direction (SI).

    Attributes:
        base_velocity: bound on |b̄̇|, m/s.
        base_acceleration: bound on |b̄̈|, m/s².
        base_jerk: bound on |b̄⃛|, m/s³; ``None`` for no bound.
        reach: ``(min, max)`` of the upper-body bar offset ``c̄ − b̄`` along the tilt direction, m
            (``min ≤ 0 ≤ max``).
        psi_dot_impact_limit: touchdown bound ``ψ̇(T) ≥ −psi_dot_impact_limit``, rad/s.
        upper_body_jerk: bound on |k⃛| of the offset ``k = c̄ − b̄``, m/s³; ``None`` for no bound.
            Unbounded, the upper body may move as fast as the discretisation lets it: the limit then
            depends on the number of intervals N and the optimum may fail certification.
    """

    base_velocity: float
    base_acceleration: float
    base_jerk: float | None
    reach: tuple[float, float]
    psi_dot_impact_limit: float
    upper_body_jerk: float | None = None

    def __post_init__(self) -> None:
        _finite("base_velocity", self.base_velocity, lo=0.0)
        _finite("base_acceleration", self.base_acceleration, lo=0.0)
        if self.base_jerk is not None:
            _finite("base_jerk", self.base_jerk, lo=0.0)
        _finite("psi_dot_impact_limit", self.psi_dot_impact_limit, lo=0.0)
        if self.upper_body_jerk is not None:
            _finite("upper_body_jerk", self.upper_body_jerk, lo=0.0)
        if len(self.reach) != 2:
            raise ConfigError(f"ViabilityLimits.reach must be (min, max), got {self.reach!r}")
        lo, hi = (_finite("reach", r) for r in self.reach)
        if not lo <= 0.0 <= hi:
            raise ConfigError(f"ViabilityLimits.reach must satisfy min <= 0 <= max, got {self.reach!r}")
        object.__setattr__(self, "reach", (lo, hi))

    @classmethod
    def from_configs(
        cls,
        robot: RobotConfig | Robot,
        controller: ControllerConfig,
        axis: str = "front",
        *,
        upper_body_jerk: float | None = DEFAULT_UPPER_BODY_JERK,
    ) -> ViabilityLimits:
        """The physical limits of ``robot`` about ``axis``, and the controller's touchdown bound.

        Base velocity, acceleration and jerk: the robot config's per-axis limits, applied along the
        tilt direction (as the tilt MPC does). Reach: the robot's reach box along the tilt direction
        of ``axis``, symmetric (:meth:`~toolbox.model.robot.Robot.reach_along`). The controller's
        ``tilt.upper_body_reach_toward_tilt`` is deliberately *not* used: it restricts what the tilt
        MPC may plan, not what the robot can do, and the viability limit is the yardstick controllers
        are measured against. Touchdown: ``supervisor.psi_dot_impact_limit``. Upper-body jerk: the robot
        config has no upper-body rate limit; ``upper_body_jerk`` (m/s³, default
        :data:`DEFAULT_UPPER_BODY_JERK`) bounds it, because without a bound the problem is ill-posed
        (the optimum swings the upper body within one interval and fails certification).
        """
        rob = robot if isinstance(robot, Robot) else Robot(robot)
        geom = _axis(rob, axis)
        k = rob.reach_along(geom.normal)
        lim = rob.limits
        return cls(
            base_velocity=lim.base_velocity,
            base_acceleration=lim.base_acceleration,
            base_jerk=lim.base_jerk,
            reach=(-k, k),
            psi_dot_impact_limit=controller.supervisor.psi_dot_impact_limit,
            upper_body_jerk=upper_body_jerk,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (``base_jerk`` may be ``None``)."""
        d = asdict(self)
        d["reach"] = list(self.reach)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ViabilityLimits:
        """Inverse of :meth:`to_dict`; :class:`ConfigError` on missing or unknown keys."""
        keys = {"base_velocity", "base_acceleration", "base_jerk", "reach", "psi_dot_impact_limit"}
        if not isinstance(data, dict) or not keys <= set(data) <= keys | {"upper_body_jerk"}:
            got = sorted(data) if isinstance(data, dict) else type(data).__name__
            raise ConfigError(f"limits must have exactly the keys {sorted(keys)}, got {got}")
        return cls(
            base_velocity=data["base_velocity"],
            base_acceleration=data["base_acceleration"],
            base_jerk=data["base_jerk"],
            reach=tuple(data["reach"]),
            psi_dot_impact_limit=data["psi_dot_impact_limit"],
            upper_body_jerk=data.get("upper_body_jerk"),
        )


def _axis(robot: Robot, axis: str):
    if axis not in AXIS_NAMES:
        raise ConfigError(f"axis must be one of {list(AXIS_NAMES)}, got {axis!r}")
    return robot.axis(axis)


def robot_config_hash(robot: RobotConfig | Robot) -> str:
    """sha256 (hex) of the robot config's content (its validated fields as canonical JSON)."""
    cfg = robot.config if isinstance(robot, Robot) else robot
    blob = json.dumps(cfg.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


# --------------------------------------------------------------------------------------------------
# Passive limit: the rigid two-mass pendulum about the edge
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RigidPendulum:
    """The two point masses rigidly fixed to the base (bar positions b̄ = 0, c̄ = 0), rotating by (3)
    about the fixed axis at ``p^x = d``.

    Attributes:
        inertia: ``I = Σ m_i r_i²`` about the axis, kg·m².
        top_angle: ψ* where the potential is largest (whole-body CoM above the axis), rad.
        potential_0, potential_top: ``V(0)``, ``V(ψ*)``, J.
    """

    params: TwoMassParameters
    d: float
    inertia: float
    top_angle: float
    potential_0: float
    potential_top: float

    def potential(self, psi: float) -> float:
        """``V(ψ) = Σ m_i g z_i(ψ)`` with ``z_i`` from :func:`~toolbox.model.equations.tilt_rotation`, J."""
        P = self.params
        V = 0.0
        for m, z_bar in ((P.m_b, P.l), (P.m_c, P.h)):
            _, z = tilt_rotation(0.0, z_bar, self.d, float(psi))
            V += m * P.g * float(z)
        return V


def rigid_pendulum(robot: Robot, axis: str) -> RigidPendulum:
    """The unactuated robot about ``axis`` as a rigid pendulum (see :class:`RigidPendulum`).

    ``V(ψ) = V(0) cos ψ + V'(0) sin ψ`` because every height of (3) is ``z̄ cos ψ − (x̄ − p^x) sin ψ``,
    so ψ* = atan2(V'(0), V(0)); V'(0) is taken by CasADi from (3).
    """
    geom = _axis(robot, axis)
    P, d = robot.params, geom.d
    psi = ca.SX.sym("psi")
    V = 0
    inertia = 0.0
    for m, z_bar in ((P.m_b, P.l), (P.m_c, P.h)):
        _, z = tilt_rotation(0.0, z_bar, d, psi)
        V = V + m * P.g * z
        x0, z0 = tilt_rotation(0.0, z_bar, d, 0.0)
        inertia += m * ((float(x0) - d) ** 2 + float(z0) ** 2)
    fV = ca.Function("V", [psi], [V, ca.jacobian(V, psi)])
    V0, dV0 = (float(v) for v in fV(0.0))
    top = math.atan2(dV0, V0)
    return RigidPendulum(P, d, inertia, top, V0, float(fV(top)[0]))


def passive_limit(robot: Robot, axis: str, psi: float, *, psi_dot_impact_limit: float | None = None) -> float:
    """Largest ψ̇(0) (rad/s) from which the unactuated robot comes back to ψ = 0, in closed form.

    No actuation: both bodies fixed relative to the base, the base still; the robot is the rigid
    pendulum of :func:`rigid_pendulum`. Energy conservation ``½ I ψ̇² + V(ψ)``: from ψ < ψ* it comes
    back iff it does not go over the top, ``ψ̇(0) < √(2 (V(ψ*) − V(ψ)) / I)``; from ψ ≥ ψ* it comes
    back iff it moves back fast enough to cross the top, ``ψ̇(0) < −√(2 (V(ψ) − V(ψ*)) / I)`` (the
    returned value is negative then). The bound itself (reaching the top at zero speed) is the
    supremum, not attained.

    With ``psi_dot_impact_limit`` (rad/s) the touchdown rate must also satisfy
    ``ψ̇(T) ≥ −psi_dot_impact_limit``: ``ψ̇(0)² ≤ lim² − 2 (V(ψ) − V(0)) / I``; the result is the smaller
    of the two bounds. :class:`ConfigError` if ψ ∉ [0, π/2) or if no ψ̇(0) lands that softly.
    """
    psi = float(psi)
    if not (math.isfinite(psi) and 0.0 <= psi < math.pi / 2):
        raise ConfigError(f"psi must be in [0, pi/2) rad, got {psi!r}")
    pend = rigid_pendulum(robot, axis)
    V = pend.potential(psi)
    gap = math.sqrt(max(2.0 * (pend.potential_top - V) / pend.inertia, 0.0))
    top = gap if psi < pend.top_angle else -gap
    if psi_dot_impact_limit is None:
        return top
    lim = float(psi_dot_impact_limit)
    if not (math.isfinite(lim) and lim >= 0.0):
        raise ConfigError(f"psi_dot_impact_limit must be a finite number >= 0, got {psi_dot_impact_limit!r}")
    soft2 = lim**2 - 2.0 * (V - pend.potential_0) / pend.inertia
    if soft2 < 0.0 or (top < 0.0 and -math.sqrt(soft2) >= top):
        raise ConfigError(f"psi = {psi} rad: the passive robot cannot touch down at |psi_dot| <= {lim} rad/s")
    return min(top, math.sqrt(soft2))
