"""The physical recovery limit (viability) of the tilt model: the largest recoverable tilt rate.

Stage between :mod:`toolbox.mpc` and :mod:`toolbox.control`; imports only :mod:`toolbox.model`,
:mod:`toolbox.exceptions` and :mod:`toolbox.atomic`.
"""

from toolbox.viability.limits import ViabilityLimits, passive_limit, rigid_pendulum, robot_config_hash
from toolbox.viability.ocp import ViabilityResult, max_recoverable_rate, simulate

__all__ = [
    "ViabilityLimits",
    "ViabilityResult",
    "max_recoverable_rate",
    "passive_limit",
    "rigid_pendulum",
    "robot_config_hash",
    "simulate",
]
