"""The physical recovery limit (viability) of the tilt model: the largest recoverable tilt rate.

Stage between :mod:`toolbox.mpc` and :mod:`toolbox.control`; imports only :mod:`toolbox.model`,
:mod:`toolbox.exceptions` and :mod:`toolbox.atomic`.

* :func:`passive_limit`: closed form, no actuation (rigid two-mass pendulum about the edge);
* :func:`max_recoverable_rate`: free-final-time optimal control from one state (IPOPT);
* :func:`viability_region`: ψ̇_max(ψ) over a grid, :class:`ViabilityRegion` with JSON persistence;
* :func:`push_limit`: the largest push of a given shape some admissible control survives from rest
  (:mod:`toolbox.viability.push`).
"""

from toolbox.viability.limits import (
    DEFAULT_UPPER_BODY_JERK,
    ViabilityLimits,
    passive_limit,
    rigid_pendulum,
    robot_config_hash,
)
from toolbox.viability.ocp import ViabilityResult, max_recoverable_rate, simulate
from toolbox.viability.push import PushLimitResult, push_limit
from toolbox.viability.region import ViabilityRegion, parse_grid, viability_region

__all__ = [
    "DEFAULT_UPPER_BODY_JERK",
    "PushLimitResult",
    "ViabilityLimits",
    "ViabilityRegion",
    "ViabilityResult",
    "max_recoverable_rate",
    "parse_grid",
    "passive_limit",
    "push_limit",
    "rigid_pendulum",
    "robot_config_hash",
    "simulate",
    "viability_region",
]
