"""Exceptions raised by the toolbox.

Every error a user can cause (a bad config value, a malformed state, a sampling period that makes the
tilt prediction singular) is a :class:`ToolboxError` whose message is one line naming the field or
argument and the allowed range. The command-line interface prints that line and exits non-zero.
Solver failures are *not* exceptions: they are statuses carried by :class:`toolbox.mpc.plan.Plan`.
"""

from __future__ import annotations


class ToolboxError(Exception):
    """Base class of the errors the toolbox reports to its user as one line."""


class ConfigError(ToolboxError, ValueError):
    """A configuration file or value is invalid (unknown key, wrong type, value out of range)."""


class StateError(ToolboxError, ValueError):
    """A measured state or reference given to a controller is malformed (missing key, wrong length, NaN)."""


class ModelError(ToolboxError, ValueError):
    """The configured model cannot be used, e.g. a sampling period near the critical period (18)."""
