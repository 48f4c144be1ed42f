"""Impact estimators of section V-B: will a passive tilt come back to three wheels, and how fast?

An estimator looks at the current tilt state about one tilt axis, ``psi`` (rad, ≥ 0, about the axis,
positive toward the axis' outward normal as in Fig. 3) and ``psi_dot`` (rad/s), assumes the robot is
left to gravity (no control, no push) and predicts whether the tilt angle returns to zero
("touchdown" of the lifted wheel) and, if so, the tilt rate at that instant (rad/s, ≤ 0). The
supervisor of Fig. 4 (:mod:`toolbox.control.supervisor`) compares it with the safety limit ψ̇_lim.

Two estimators are provided:

* :class:`PaperImpactEstimator`: equations (28)–(31) exactly as the paper writes them.
* :class:`ExactRotationImpactEstimator`: the two point masses of the model rotated rigidly about the
  axis by the exact rotation (3), with energy conservation about the fixed pivot.

Known inconsistency (see the class docstrings): (28) uses ``g/l`` and ``atan(l/d)`` with ``l`` the
base CoM height; for Pepper (l = 0.126 m, d = 0.090 m) that is a tilt acceleration of −45 rad/s² at
ψ = 0, while the two-mass model (and the linear relation (7)) gives about −3.3 rad/s². The paper's
estimator therefore predicts much faster touchdowns than the robot would have.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import casadi as ca

from toolbox.exceptions import ConfigError, StateError
from toolbox.model.equations import TwoMassParameters, passive_tilt_acceleration_paper, tilt_rotation
from toolbox.model.robot import Robot

IMPACT_ESTIMATOR_KINDS: tuple[str, ...] = ("paper", "exact_rotation")
"""Allowed values of ``kind`` in :func:`make_impact_estimator` (and of the config's ``impact_estimator``)."""


@dataclass(frozen=True)
class ImpactPrediction:
    """Result of an impact estimator.

    Attributes:
        touchdown: True if the passive motion brings the tilt angle back to zero.
        touchdown_rate: tilt rate ψ̇ at touchdown, rad/s (≤ 0); None when ``touchdown`` is False.
    """

    touchdown: bool
    touchdown_rate: float | None

    def __post_init__(self) -> None:
        if self.touchdown:
            if self.touchdown_rate is None or not self.touchdown_rate <= 0.0:
                raise ValueError(
                    f"touchdown_rate must be a float <= 0 when touchdown, got {self.touchdown_rate!r}"
                )
        elif self.touchdown_rate is not None:
            raise ValueError(f"touchdown_rate must be None without touchdown, got {self.touchdown_rate!r}")


NO_TOUCHDOWN = ImpactPrediction(touchdown=False, touchdown_rate=None)
"""The prediction "the tilt angle will not come back to zero by itself"."""


class ImpactEstimator(Protocol):
    """Anything with ``predict(psi, psi_dot) -> ImpactPrediction`` (psi in rad, psi_dot in rad/s)."""

    def predict(self, psi: float, psi_dot: float) -> ImpactPrediction:
        """Predict the passive touchdown from the tilt state (ψ, ψ̇) about one axis."""
        ...

    def tilt_acceleration(self, psi: float) -> float:
        """The gravity-only tilt acceleration the estimator assumes at ψ, rad/s²."""
        ...


def _checked_state(psi: float, psi_dot: float) -> tuple[float, float]:
    """Validate (ψ, ψ̇); a negative ψ (sensor noise: the tilt angle is ≥ 0 by definition) becomes 0."""
    psi, psi_dot = float(psi), float(psi_dot)
    if not (math.isfinite(psi) and math.isfinite(psi_dot)):
        raise StateError(f"tilt state must be finite, got psi={psi!r} rad, psi_dot={psi_dot!r} rad/s")
    return max(psi, 0.0), psi_dot


def whole_body_com_height(params: TwoMassParameters) -> float:
    """Height of the whole-body CoM when not tilting, ``(m_b l + m_c h) / (m_b + m_c)``, m."""
    return (params.m_b * params.l + params.m_c * params.h) / params.total_mass


# --------------------------------------------------------------------------------------------------
# Equations (28)–(31)
# --------------------------------------------------------------------------------------------------


class PaperImpactEstimator:
    """Equations (28)–(31) of the paper, exactly as written.

    With θ = atan(l/d) and the acceleration (28) ``ψ̈ = −(g/l) cos(ψ + θ)`` frozen at ψ0,

    * (29) ``ψ(t) = ψ0 + ψ̇0 t − (g/2l) cos(ψ0 + θ) t²``;
    * (30) ``Δ = ψ̇0² + (2g/l) cos(ψ0 + θ) ψ0``; the tilt does **not** come back if Δ < 0, or if
      ``ψ0 ≥ π/2 − θ`` and ``ψ̇0 > 0``;
    * (31) otherwise the touchdown rate is ``ψ̇_td = −√Δ``.

    These are the roots of (29): its first positive root, when there is one, has rate −√Δ, and the two
    "no touchdown" cases are exactly the states for which (29) has no positive root.

    **Known inconsistency.** The paper's ``l`` is the base CoM height. For a body pivoting about the
    axis the gravity term is ``m g r cos(ψ + atan(z_G/d))`` over the pivot inertia, ``r = √(z_G² + d²)``
    with ``z_G`` the whole-body CoM height. With the base CoM height (Pepper: l = 0.126 m, d = 0.090 m),
    (28) gives −45 rad/s² at ψ = 0, an order of magnitude above the two-mass value (≈ −3.3 rad/s², and
    −3.4 rad/s² from the linear relation (7)); with the whole-body CoM height (all the mass lumped at
    the CoM) it gives −5.3 rad/s². The estimator implements the paper's formula for whatever ``l`` the
    caller passes: ``l = params.l`` reproduces the paper, ``l = whole_body_com_height(params)`` is the
    lumped-mass variant. :class:`ExactRotationImpactEstimator` does not have this problem.

    Args:
        l: the height used in (28)–(31), m (the paper: the base CoM height).
        d: distance from the base CoM projection to the tilt axis, m.
        g: gravity acceleration, m/s².
    """

    def __init__(self, l: float, d: float, g: float = 9.81):
        for name, value in (("l", l), ("d", d), ("g", g)):
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"PaperImpactEstimator: {name} must be a finite number > 0, got {value!r}")
        self.l, self.d, self.g = float(l), float(d), float(g)
        psi = ca.SX.sym("psi")
        self._acc = ca.Function(
            "acc28", [psi], [passive_tilt_acceleration_paper(psi, self.l, self.d, self.g)]
        )

    @property
    def acceleration_function(self) -> ca.Function:
        """The CasADi Function ``ψ (rad) → (28)`` (rad/s²) that :meth:`tilt_acceleration` evaluates."""
        return self._acc

    @property
    def tip_over_angle(self) -> float:
        """``π/2 − atan(l/d)``, rad: where the acceleration (28) changes sign."""
        return math.pi / 2 - math.atan2(self.l, self.d)

    def tilt_acceleration(self, psi: float) -> float:
        """Equation (28): gravity-only tilt acceleration at ψ (rad), rad/s²."""
        return float(self._acc(float(psi)))

    def delta(self, psi: float, psi_dot: float) -> float:
        """Equation (30): ``Δ = ψ̇0² + (2g/l) cos(ψ0 + atan(l/d)) ψ0``, rad²/s²."""
        psi, psi_dot = _checked_state(psi, psi_dot)
        # (2g/l) cos(ψ0 + atan(l/d)) = −2 × (28) at ψ0
        return psi_dot**2 - 2.0 * self.tilt_acceleration(psi) * psi

    def predict(self, psi: float, psi_dot: float) -> ImpactPrediction:
        """Touchdown prediction (30)–(31) from ψ0 = ``psi`` (rad, ≥ 0; negatives count as 0) and
        ψ̇0 = ``psi_dot`` (rad/s)."""
        psi, psi_dot = _checked_state(psi, psi_dot)
        delta = self.delta(psi, psi_dot)
        if delta < 0.0 or (psi >= self.tip_over_angle and psi_dot > 0.0):
            return NO_TOUCHDOWN
        return ImpactPrediction(touchdown=True, touchdown_rate=-math.sqrt(delta))


# --------------------------------------------------------------------------------------------------
# Exact rotation (3) of the two point masses, energy conservation
# --------------------------------------------------------------------------------------------------


class ExactRotationImpactEstimator:
    """Passive rigid rotation of the two point masses about the tilt axis, from the exact rotation (3).

    Both bodies keep their bar positions (no control): along the tilt direction the base CoM is at
    ``b̄ = 0`` with height ``l`` and the upper-body CoM at ``c̄ = upper_body_offset`` with height ``h``;
    the axis is at ``p^x = b̄ + d`` (6). Each point follows (3)
    (:func:`toolbox.model.equations.tilt_rotation`),
    so its distance ``r_i`` to the axis is constant and the system is a rigid pendulum about a fixed
    pivot:

    * kinetic energy ``½ I ψ̇²`` with ``I = Σ m_i r_i²`` (kg·m²);
    * potential energy ``V(ψ) = Σ m_i g z_i(ψ)`` (J), ``z_i`` from (3), built symbolically in CasADi;
    * gravity-only acceleration ``ψ̈ = −V'(ψ) / I`` (:meth:`tilt_acceleration`).

    **Top of the potential.** Every ``z_i`` of (3) is ``z̄_i cos ψ − (x̄_i − p^x) sin ψ``, so
    ``V(ψ) = V(0) cos ψ + V'(0) sin ψ`` and its maximum is at ``ψ* = atan2(V'(0), V(0))``, i.e.
    ``atan(e_G / z_G)`` with ``z_G`` the whole-body CoM height and ``e_G`` its horizontal distance to
    the axis (``d`` when ``upper_body_offset = 0``): the angle at which the whole-body CoM is above
    the axis (Pepper front axis: ≈ 0.22 rad).

    **Touchdown.** With ``E = ½ I ψ̇0² + V(ψ0)`` the motion reaches ψ = 0 if and only if

    * ψ̇0 > 0: ``ψ0 < ψ*`` and ``E < V(ψ*)`` (it turns back before the top);
    * ψ̇0 = 0: ``ψ0 < ψ*`` (it starts to fall back; ψ0 = ψ* is the unstable equilibrium);
    * ψ̇0 < 0: ``E > max V`` over the way down, i.e. ``E > V(ψ*)`` if ``0 < ψ* < ψ0`` (a state beyond
      the top moving back fast enough to cross it), ``E > V(0)`` if ``ψ* ≤ 0``, always if ``ψ* ≥ ψ0``.

    Equality (reaching a maximum with zero speed) takes infinite time and counts as no touchdown.
    The rate at touchdown is then ``ψ̇_td = −√(ψ̇0² + 2 (V(ψ0) − V(0)) / I)``. A state already on the
    ground (ψ0 = 0, ψ̇0 ≤ 0) is a touchdown at ψ̇0.

    Args:
        params: the two-mass parameters (m_b, l, m_c, h, g).
        d: distance from the base CoM projection to the tilt axis, m.
        upper_body_offset: ``c̄ − b̄`` along the tilt direction, m (0: upper body above the base centre).
    """

    def __init__(self, params: TwoMassParameters, d: float, upper_body_offset: float = 0.0):
        if not (math.isfinite(d) and d > 0.0):
            raise ConfigError(f"ExactRotationImpactEstimator: d must be a finite number > 0, got {d!r}")
        if not math.isfinite(upper_body_offset):
            raise ConfigError("ExactRotationImpactEstimator: upper_body_offset must be finite")
        self.params, self.d, self.upper_body_offset = params, float(d), float(upper_body_offset)
        P = params
        psi = ca.SX.sym("psi")
        p_x = self.d  # axis position along the tilt direction, with b̄ = 0
        masses = ((P.m_b, 0.0, P.l), (P.m_c, self.upper_body_offset, P.h))
        V = 0
        inertia = 0.0
        for m, x_bar, z_bar in masses:
            _, z = tilt_rotation(x_bar, z_bar, p_x, psi)
            V = V + m * P.g * z
            x0, z0 = tilt_rotation(x_bar, z_bar, p_x, 0.0)  # r_i² = (x − p)² + z², invariant under (3)
            inertia += m * (float(x0 - p_x) ** 2 + float(z0) ** 2)
        self.inertia = inertia
        dV = ca.jacobian(V, psi)
        self._V = ca.Function("V", [psi], [V])
        self._dV = ca.Function("dV", [psi], [dV])
        self._V0 = float(self._V(0.0))
        self.top_angle = math.atan2(float(self._dV(0.0)), self._V0)
        """ψ*, rad: the maximum of the potential (whole-body CoM above the axis)."""
        self._V_top = float(self._V(self.top_angle))

    @property
    def potential_functions(self) -> tuple[ca.Function, ca.Function]:
        """The CasADi Functions ``ψ (rad) → V(ψ)`` (J) and ``ψ → V'(ψ)`` (J/rad) the estimator evaluates."""
        return self._V, self._dV

    @property
    def potential_at_rest(self) -> float:
        """``V(0)``, J."""
        return self._V0

    @property
    def potential_at_top(self) -> float:
        """``V(ψ*)`` at :attr:`top_angle`, J: the energy barrier of a fall."""
        return self._V_top

    def potential(self, psi: float) -> float:
        """Potential energy ``V(ψ) = Σ m_i g z_i(ψ)`` at the tilt angle ψ (rad), J."""
        return float(self._V(float(psi)))

    def tilt_acceleration(self, psi: float) -> float:
        """Gravity-only tilt acceleration ``−V'(ψ) / I`` at ψ (rad), rad/s²."""
        return -float(self._dV(float(psi))) / self.inertia

    def predict(self, psi: float, psi_dot: float) -> ImpactPrediction:
        """Touchdown prediction from ψ0 = ``psi`` (rad, ≥ 0; negatives count as 0) and ψ̇0 = ``psi_dot``
        (rad/s), by energy conservation (see the class docstring for the cases)."""
        psi, psi_dot = _checked_state(psi, psi_dot)
        if psi == 0.0 and psi_dot <= 0.0:
            return ImpactPrediction(touchdown=True, touchdown_rate=psi_dot)
        V_psi = self.potential(psi)
        energy = 0.5 * self.inertia * psi_dot**2 + V_psi
        top = self.top_angle
        if psi_dot > 0.0:
            comes_back = psi < top and energy < self._V_top
        elif psi_dot == 0.0:
            comes_back = psi < top
        else:
            highest = min(max(top, 0.0), psi)  # where V is largest on the way down [0, ψ0]
            comes_back = highest == psi or energy > self.potential(highest)
        if not comes_back:
            return NO_TOUCHDOWN
        rate2 = psi_dot**2 + 2.0 * (V_psi - self._V0) / self.inertia
        return ImpactPrediction(touchdown=True, touchdown_rate=-math.sqrt(max(rate2, 0.0)))


# --------------------------------------------------------------------------------------------------
# Factory
# --------------------------------------------------------------------------------------------------


def make_impact_estimator(
    kind: str, robot: Robot, axis: str, *, paper_l: float | None = None
) -> PaperImpactEstimator | ExactRotationImpactEstimator:
    """The impact estimator ``kind`` ('paper' or 'exact_rotation') for the tilt axis ``axis`` of ``robot``.

    'paper' uses the paper's ``l`` (the base CoM height ``robot.params.l``) unless ``paper_l`` (m) is
    given, e.g. :func:`whole_body_com_height`. Raises ConfigError (a ValueError) for an unknown kind or
    axis.
    """
    if kind not in IMPACT_ESTIMATOR_KINDS:
        raise ConfigError(
            f"impact estimator kind must be one of {list(IMPACT_ESTIMATOR_KINDS)}, got {kind!r}"
        )
    geometry = robot.axis(axis)
    P = robot.params
    if kind == "paper":
        return PaperImpactEstimator(P.l if paper_l is None else paper_l, geometry.d, P.g)
    return ExactRotationImpactEstimator(P, geometry.d)
