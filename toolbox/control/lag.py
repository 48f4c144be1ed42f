"""Compensation of the wheels' velocity loop in the base velocity command (one control period).

The robot's wheels do not realise a commanded base velocity at once: their velocity loop is, to first
order, ``b̄̈ = clip((v_cmd − b̄̇) / τ, ±a_max)`` per world axis (τ the loop's time constant, a_max the
base acceleration limit; the reduced plant's actuator model, :mod:`toolbox.plants.reduced`). The
controller re-anchors its plan on the *measured* velocity every control period ``dt`` and holds the
command over the period, so with ``v_cmd`` equal to the planned velocity only ``1 − e^(−dt/τ)`` of the
planned change is realised (63 % for τ = dt).

:func:`lag_command` inverts that loop: the constant command that, held over ``dt`` from the measured
velocity ``v0``, brings the velocity exactly to the planned ``v_target`` at the end of the period
(closed form while the acceleration stays below a_max; with the clip, a one-dimensional monotone
equation solved by a fixed number of bisection steps, so that the C export can repeat it operation
for operation). A target beyond ``v0 ± a_max·dt`` cannot be reached in one period: the command is the
smallest that keeps the acceleration at the limit over the whole period, ``v0 ± a_max (dt + τ)``.
:func:`lag_response` is the forward model (the velocity reached), in closed form.

Units: m/s, s, m/s².
"""

from __future__ import annotations

import math

BISECTION_STEPS = 60
"""Bisection steps of the clipped case (the bracket [0, dt] shrinks to dt·2⁻⁶⁰: exact to rounding)."""


def lag_response(v0: float, v_cmd: float, dt: float, tau: float, a_max: float) -> float:
    """Velocity after ``dt`` of ``v̇ = clip((v_cmd − v)/τ, ±a_max)`` from ``v0``, command held, m/s.

    Closed form: at the limit until ``|v_cmd − v| = a_max τ``, then the exponential approach.
    """
    err = v_cmd - v0
    sign = 1.0 if err >= 0.0 else -1.0
    err = abs(err)
    t_clip = max(0.0, (err - a_max * tau) / a_max)  # time spent at the acceleration limit
    if t_clip >= dt:
        return v0 + sign * a_max * dt
    e0 = min(err, a_max * tau)  # error when the loop leaves the limit
    return v0 + sign * (a_max * t_clip + e0 * (1.0 - math.exp(-(dt - t_clip) / tau)))


def lag_command(v0: float, v_target: float, dt: float, tau: float, a_max: float) -> float:
    """The command, held over ``dt`` from ``v0``, that makes the first-order loop reach ``v_target``.

    Args:
        v0: measured velocity at the start of the period, m/s.
        v_target: planned velocity at the end of the period, m/s.
        dt: control period, s (> 0).
        tau: time constant of the velocity loop, s (> 0).
        a_max: acceleration limit of the loop, m/s² (> 0).

    Returns:
        The velocity command, m/s (see the module docstring for the unreachable case).
    """
    dv = v_target - v0
    sign = 1.0 if dv >= 0.0 else -1.0
    dv = abs(dv)
    decay = 1.0 - math.exp(-dt / tau)
    if dv <= a_max * tau * decay:  # the acceleration (dv/decay)/τ stays within the limit
        return v0 + sign * (dv / decay)
    if dv >= a_max * dt:
        return v0 + sign * (a_max * (dt + tau))
    # at the limit for t1, then exponential from the error a_max·τ: a_max (t1 + τ (1 − e^(−(dt−t1)/τ))) = dv
    lo, hi = 0.0, dt
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if a_max * (mid + tau * (1.0 - math.exp(-(dt - mid) / tau))) < dv:
            lo = mid
        else:
            hi = mid
    return v0 + sign * (a_max * (0.5 * (lo + hi) + tau))
