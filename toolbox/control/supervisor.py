"""The tilt supervisor of Fig. 4 and section V-C: which controller runs, from the measured tilt state.

States:

* ``'no_tilt'``: firmly on three wheels, the MPC of reference [1];
* ``'tilt'``: tilting about two wheels, the tilt MPC of section IV;
* ``'landing'``: the lifted wheel is coming back under gravity, the landing MPC of section V-A;
* ``'fallen'``: the supervisor gives up (rule 1); absorbing until :meth:`Supervisor.reset`. This is the
  controller's decision, not the plant's truth: the run summary reports it as ``supervisor_gave_up``,
  apart from ``fell`` (the robot lying, see :mod:`toolbox.experiments.runner`).

Inputs of :meth:`Supervisor.update` at each control step: the time ``t`` (s, non-decreasing), the tilt
angle ``psi`` (rad, ≥ 0) and rate ``psi_dot`` (rad/s, > 0 tilting further) about the tilt axis
``axis`` ('front' | 'left' | 'right', or None when the base is flat), e.g. from
:func:`toolbox.control.tilt_axis.select_tilt_axis` and :func:`toolbox.control.tilt_axis.tilt_rate_about`.

Rules (thresholds of :class:`~toolbox.model.config.SupervisorConfig`; ψ̇_l = ``psi_dot_direct``, ψ̇_lim =
``psi_dot_impact_limit``; "unsafe" = the impact estimator of the axis predicts no touchdown, or a
touchdown rate with |ψ̇_td| above the limit):

1. any state → 'fallen', checked first, 'fallen' is absorbing. ``fallen_criterion`` 'angle' (the
   paper's controller): when ψ > ``fallen_angle``. 'region': when the state about the measured (or the
   episode's) axis lies outside the recoverable region of that axis, ψ̇ > ψ̇_max(ψ) +
   ``fallen_rate_margin`` (:class:`~toolbox.control.recovery_bound.RecoveryBound`), at every update
   for at least ``fallen_confirm_time`` s (the timer starts at the first such update and restarts
   at any update inside, or with the base flat).
2. ``enabled`` False (the baseline controller of [1]): stay in 'no_tilt' (only rule 1 applies).
3. 'no_tilt': a tilt is detected when ``axis`` is not None and (ψ > ``tilt_detection_angle`` or
   ψ̇ > ``tilt_detection_rate``). Then ψ̇ > ψ̇_l → 'tilt'; otherwise the estimator decides: unsafe
   (|ψ̇_td| > ψ̇_lim) → 'tilt', else → 'landing'.
   3b. The estimators assume gravity alone. If the measured ψ̈ is given and exceeds the estimator's
   gravity-only tilt acceleration by more than ``external_force_margin``, an external force (the push)
   is still acting: the safe landing is not concluded yet and the state stays 'no_tilt' (an unsafe
   prediction still goes to 'tilt'). Without this, a push detected early goes no_tilt → landing → tilt.
4. 'tilt' → 'landing' when ψ̇ ≤ ψ̇_l (``tilt_exit_rate`` if set) and the estimator predicts a
   touchdown with |ψ̇_td| ≤ ψ̇_lim; with ``tilt_exit_push`` set, not while the push estimate δ given to
   :meth:`Supervisor.update` (kg·m, the tilt MPC's ``tilt.disturbance``, negative when the push tips the
   robot further) is below −``tilt_exit_push``: a long push that the base is holding at ψ̇ ≈ 0 still
   acts, and landing (which holds the base) would let it tip the robot again.
5. 'landing' → 'tilt' (hysteresis) when ψ > ``tilt_detection_angle`` and (ψ̇ > ψ̇_l, or no touchdown,
   or |ψ̇_td| > ψ̇_lim + ``retilt_rate_margin``, by default ``tilt_detection_rate``).
6. 'landing' → 'no_tilt' once ψ ≤ ``landed_angle`` has held continuously for ``settle_time`` s (the
   timer starts at the first such sample, including the one that entered 'landing', and restarts
   whenever ψ > ``landed_angle``). Rule 5 is checked before rule 6.

Hysteresis of rule 5: leaving 'landing' needs both a clear tilt (the detection angle, so that impacts
and bounces close to the ground never re-engage the tilt MPC) and an impact rate beyond the limit by
a margin (the detection rate, the rate resolution the supervisor trusts), so that estimates that drift
across ψ̇_lim during a passive fall (the paper's estimator is not energy-conserving: its Δ grows as the
robot falls) do not switch tilt ↔ landing at every control step.

While tilting or landing the supervisor keeps the axis of the episode: an update with ``axis`` None
(base flat) is evaluated about that axis, an update with another axis switches to it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from toolbox.control.impact import ImpactEstimator, ImpactPrediction
from toolbox.control.recovery_bound import RecoveryBound
from toolbox.exceptions import StateError
from toolbox.model.config import AXIS_NAMES, SupervisorConfig

NO_TILT = "no_tilt"
TILT = "tilt"
LANDING = "landing"
FALLEN = "fallen"
STATES: tuple[str, ...] = (NO_TILT, TILT, LANDING, FALLEN)
"""The supervisor states of Fig. 4, plus 'fallen'."""

_TIME_EPS = 1e-9  # s: tolerance of the settle-time comparison (sums of control periods)
TIME_EPS: float = _TIME_EPS
"""Tolerance of the settle-time comparison, s (public: the C export uses the same)."""


@dataclass(frozen=True)
class Transition:
    """One logged state change: time ``t`` (s), the states, and a human-readable reason."""

    t: float
    from_state: str
    to_state: str
    reason: str


@dataclass(frozen=True)
class SupervisorDecision:
    """Result of :meth:`Supervisor.update`.

    Attributes:
        state: the state after this update (one of :data:`STATES`).
        axis: the tilt axis the decision refers to (the episode's axis while tilting or landing), or None.
        impact: the impact prediction evaluated at this update, or None if none was needed.
        changed: True if this update changed the state.
        reason: why the state changed, or why it stayed.
    """

    state: str
    axis: str | None
    impact: ImpactPrediction | None
    changed: bool
    reason: str


def _describe(pred: ImpactPrediction) -> str:
    if not pred.touchdown:
        return "no touchdown predicted"
    return f"predicted touchdown rate {pred.touchdown_rate:.2f}"


class Supervisor:
    """Finite-state supervisor of Fig. 4 (see the module docstring for the exact rules).

    Args:
        cfg: the supervisor thresholds.
        estimator_factory: ``axis -> estimator`` (each axis has its own distance d); called once per
            axis, the estimator is cached. E.g.
            ``lambda axis: make_impact_estimator(cfg.impact_estimator, robot, axis)``.
        retilt_rate_margin: the hysteresis margin of rule 5 on ψ̇_lim, rad/s (default:
            ``cfg.tilt_detection_rate``).
        bound_factory: ``axis -> RecoveryBound`` for ``fallen_criterion`` 'region' (called once per
            axis, all three at construction), e.g. :func:`toolbox.control.recovery_bound.supervisor_bound`
            with the robot; required with that criterion.
    """

    def __init__(
        self,
        cfg: SupervisorConfig,
        estimator_factory: Callable[[str], ImpactEstimator],
        retilt_rate_margin: float | None = None,
        bound_factory: Callable[[str], RecoveryBound] | None = None,
    ):
        self.cfg = cfg
        self.estimator_factory = estimator_factory
        if cfg.fallen_criterion == "region" and bound_factory is None:
            raise ValueError("fallen_criterion 'region' needs a bound_factory (axis -> RecoveryBound)")
        self.bound_factory = bound_factory
        self._bounds: dict[str, RecoveryBound] = {}
        if cfg.fallen_criterion == "region":  # at construction: a missing or stale region fails here
            for a in AXIS_NAMES:
                self.bound(a)
        margin = cfg.tilt_detection_rate if retilt_rate_margin is None else float(retilt_rate_margin)
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ValueError(
                f"retilt_rate_margin must be a finite number >= 0 rad/s, got {retilt_rate_margin!r}"
            )
        self.retilt_rate_margin = margin
        self._estimators: dict[str, ImpactEstimator] = {}
        self.transitions: list[Transition] = []
        self.reset()

    # ------------------------------------------------------------------------------------------------

    def reset(self) -> None:
        """Back to 'no_tilt' with an empty transition log (the only way out of 'fallen')."""
        self.state: str = NO_TILT
        self.axis: str | None = None
        self.transitions.clear()
        self._landed_since: float | None = None
        self._last_t: float | None = None
        self._psi = 0.0
        self._outside_since: float | None = None

    def estimator(self, axis: str) -> ImpactEstimator:
        """The (cached) impact estimator of ``axis``."""
        if axis not in self._estimators:
            self._estimators[axis] = self.estimator_factory(axis)
        return self._estimators[axis]

    def bound(self, axis: str) -> RecoveryBound:
        """The (cached) recoverable region of ``axis`` (``fallen_criterion`` 'region')."""
        if axis not in self._bounds:
            if self.bound_factory is None:
                raise ValueError("this supervisor has no bound_factory")
            self._bounds[axis] = self.bound_factory(axis)
        return self._bounds[axis]

    def _gives_up(self, t: float, psi: float, psi_dot: float, axis: str | None) -> str | None:
        """Rule 1: the reason to go to 'fallen' now, or None."""
        cfg = self.cfg
        if cfg.fallen_criterion == "angle":
            return f"psi {psi:.4f} > fallen_angle {cfg.fallen_angle:.4f}" if psi > cfg.fallen_angle else None
        if axis is None:
            self._outside_since = None
            return None
        bound = self.bound(axis)
        margin = cfg.fallen_rate_margin
        if bound.contains(psi, psi_dot, margin):
            self._outside_since = None
            return None
        if self._outside_since is None:
            self._outside_since = t
        held = t - self._outside_since
        if held < cfg.fallen_confirm_time - _TIME_EPS:
            return None
        top = bound.psi_dot_max_at(psi)
        where = (
            f"psi {psi:.4f} beyond the region's last angle {bound.psi_last:.4f}"
            if math.isinf(top)
            else f"psi_dot {psi_dot:.2f} > psi_dot_max({psi:.4f}) {top:.2f} + margin {margin:.2f}"
        )
        return f"{axis}: {where} for {held:.3f} s ({bound.source})"

    # ------------------------------------------------------------------------------------------------

    def update(
        self,
        t: float,
        psi: float,
        psi_dot: float,
        axis: str | None,
        psi_ddot: float | None = None,
        push_estimate: float | None = None,
    ) -> SupervisorDecision:
        """One supervisor step at time ``t`` (s) with the tilt state (ψ rad, ψ̇ rad/s) about ``axis``.

        ``psi_ddot`` (rad/s², optional) is the measured tilt acceleration; when given, a safe landing is
        not concluded from 'no_tilt' while it shows an external force (rule 3b). ``push_estimate``
        (kg·m, optional) is the tilt MPC's estimate δ of the external moment about the edge over g (the
        last tilt period's; negative tips the robot further); with ``tilt_exit_push`` it holds 'tilt'
        (rule 4).
        """
        t, psi, psi_dot = float(t), float(psi), float(psi_dot)
        if not (math.isfinite(t) and math.isfinite(psi) and math.isfinite(psi_dot)):
            raise StateError(
                f"supervisor inputs must be finite, got t={t!r}, psi={psi!r}, psi_dot={psi_dot!r}"
            )
        if axis is not None and axis not in AXIS_NAMES:
            raise StateError(f"axis must be one of {list(AXIS_NAMES)} or None, got {axis!r}")
        if self._last_t is not None and t < self._last_t:
            raise StateError(f"supervisor time must not decrease: t={t} s after t={self._last_t} s")
        self._last_t = t
        self._psi = psi

        if self.state == FALLEN:
            return self._stay(None, "fallen: absorbing until reset()")
        gave_up = self._gives_up(t, psi, psi_dot, axis or self.axis)
        if gave_up is not None:
            return self._go(t, FALLEN, axis or self.axis, None, gave_up)

        if self.state == NO_TILT:
            return self._from_no_tilt(t, psi, psi_dot, axis, psi_ddot)
        if axis is not None:
            self.axis = axis
        if self.state == TILT:
            return self._from_tilt(t, psi, psi_dot, push_estimate)
        return self._from_landing(t, psi, psi_dot, psi_ddot)

    # ------------------------------------------------------------------------------------------------

    def _from_no_tilt(
        self, t: float, psi: float, psi_dot: float, axis: str | None, psi_ddot: float | None
    ) -> SupervisorDecision:
        cfg = self.cfg
        if not cfg.enabled:
            return self._stay(None, "supervisor disabled: baseline controller of [1]", axis)
        if axis is None:
            return self._stay(None, "no tilt axis (base flat)", axis)
        if psi > cfg.tilt_detection_angle:
            detected = f"psi {psi:.4f} > tilt_detection_angle {cfg.tilt_detection_angle:.4f}"
        elif psi_dot > cfg.tilt_detection_rate:
            detected = f"psi_dot {psi_dot:.2f} > tilt_detection_rate {cfg.tilt_detection_rate:.2f}"
        else:
            return self._stay(None, "no tilt detected", axis)
        pushed = self._pushed(axis, psi, psi_ddot, cfg.tilt_push_margin, "tilt_push_margin")
        if pushed is not None:
            return self._go(t, TILT, axis, None, f"{axis}: {detected}, {pushed}: pushed over")
        if psi_dot > cfg.psi_dot_direct:
            return self._go(
                t, TILT, axis, None, f"{axis}: psi_dot {psi_dot:.2f} > psi_dot_l {cfg.psi_dot_direct:.2f}"
            )
        pred = self.estimator(axis).predict(psi, psi_dot)
        lim = cfg.psi_dot_impact_limit
        if not pred.touchdown:
            return self._go(t, TILT, axis, pred, f"{axis}: {detected}, {_describe(pred)}")
        if abs(pred.touchdown_rate) > lim:
            return self._go(
                t, TILT, axis, pred, f"{axis}: {detected}, {_describe(pred)}, |.| > psi_dot_lim {lim:.2f}"
            )
        pushed = self._pushed(axis, psi, psi_ddot, cfg.external_force_margin, "external_force_margin")
        if pushed is not None:
            return self._stay(
                pred,
                f"{axis}: {detected}, {_describe(pred)} but {pushed}: still pushed, landing not decided",
                axis,
            )
        return self._go(
            t, LANDING, axis, pred, f"{axis}: {detected}, {_describe(pred)}, |.| <= psi_dot_lim {lim:.2f}"
        )

    def _pushed(
        self, axis: str, psi: float, psi_ddot: float | None, margin: float | None, name: str
    ) -> str | None:
        """Why a push still acts — ψ̈ (rad/s²) above the estimator's gravity-only tilt acceleration at ψ
        by more than ``margin`` (the config field ``name``) — or None (not so, or not checked: no margin
        or no measured ψ̈)."""
        if margin is None or psi_ddot is None:
            return None
        passive = self.estimator(axis).tilt_acceleration(psi)
        if psi_ddot > passive + margin:
            return f"psi_ddot {psi_ddot:.2f} > passive {passive:.2f} + {name} {margin:.2f}"
        return None

    def _from_tilt(
        self, t: float, psi: float, psi_dot: float, push_estimate: float | None = None
    ) -> SupervisorDecision:
        cfg = self.cfg
        if self.axis is None:  # cannot happen: tilt is entered with an axis
            return self._stay(None, "tilt without axis")
        pred = self.estimator(self.axis).predict(psi, psi_dot)
        if psi_dot > cfg.exit_rate:
            name = "psi_dot_l" if cfg.tilt_exit_rate is None else "tilt_exit_rate"
            return self._stay(pred, f"psi_dot {psi_dot:.2f} > {name} {cfg.exit_rate:.2f}")
        pushing = cfg.tilt_exit_push is not None and push_estimate is not None
        if pushing and push_estimate < -cfg.tilt_exit_push:
            return self._stay(
                pred, f"push estimate {push_estimate:.2f} < -tilt_exit_push {cfg.tilt_exit_push:.2f} kg m"
            )
        lim = cfg.psi_dot_impact_limit
        if pred.touchdown and abs(pred.touchdown_rate) <= lim:
            return self._go(
                t, LANDING, self.axis, pred, f"{self.axis}: {_describe(pred)}, |.| <= psi_dot_lim {lim:.2f}"
            )
        return self._stay(
            pred, f"{_describe(pred)}" + ("" if not pred.touchdown else f", |.| > psi_dot_lim {lim:.2f}")
        )

    def _from_landing(
        self, t: float, psi: float, psi_dot: float, psi_ddot: float | None = None
    ) -> SupervisorDecision:
        cfg = self.cfg
        pred = self.estimator(self.axis).predict(psi, psi_dot) if self.axis is not None else None
        if psi > cfg.tilt_detection_angle and pred is not None:
            bound = cfg.psi_dot_impact_limit + self.retilt_rate_margin
            gate = f"psi {psi:.4f} > tilt_detection_angle {cfg.tilt_detection_angle:.4f}"
            pushed = self._pushed(self.axis, psi, psi_ddot, cfg.tilt_push_margin, "tilt_push_margin")
            if pushed is not None:
                why = f"{pushed}: pushed over"
            elif psi_dot > cfg.psi_dot_direct:
                why = f"psi_dot {psi_dot:.2f} > psi_dot_l {cfg.psi_dot_direct:.2f}"
            elif not pred.touchdown:
                why = _describe(pred)
            elif abs(pred.touchdown_rate) > bound:
                why = f"{_describe(pred)}, |.| > psi_dot_lim + margin {bound:.2f}"
            else:
                why = None
            if why is not None:
                return self._go(t, TILT, self.axis, pred, f"{self.axis}: {gate}, {why}")
        if psi <= cfg.landed_angle:
            if self._landed_since is None:
                self._landed_since = t
            held = t - self._landed_since
            if held >= cfg.settle_time - _TIME_EPS:
                return self._go(
                    t,
                    NO_TILT,
                    None,
                    pred,
                    f"psi <= landed_angle {cfg.landed_angle:.4f} for {held:.3f} s "
                    f">= settle_time {cfg.settle_time:.3f} s",
                )
            return self._stay(pred, f"on three wheels for {held:.3f} s < settle_time {cfg.settle_time:.3f} s")
        self._landed_since = None
        return self._stay(pred, f"landing: psi {psi:.4f} > landed_angle {cfg.landed_angle:.4f}")

    # ------------------------------------------------------------------------------------------------

    def _stay(
        self, pred: ImpactPrediction | None, reason: str, axis: str | None = None
    ) -> SupervisorDecision:
        shown = self.axis if self.state in (TILT, LANDING, FALLEN) else axis
        return SupervisorDecision(self.state, shown, pred, False, reason)

    def _go(
        self, t: float, to_state: str, axis: str | None, pred: ImpactPrediction | None, reason: str
    ) -> SupervisorDecision:
        self.transitions.append(Transition(t, self.state, to_state, reason))
        self.state = to_state
        self.axis = axis if to_state in (TILT, LANDING, FALLEN) else None
        self._landed_since = None
        if to_state == LANDING and self._psi <= self.cfg.landed_angle:
            self._landed_since = t
        return SupervisorDecision(to_state, self.axis, pred, True, reason)
