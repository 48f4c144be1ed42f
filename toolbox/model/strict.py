"""The one base of every validated option model (robot and controller configs, scenarios, campaigns,
plant options, pushes).

Unknown keys are errors, instances are frozen, defaults are validated like given values, so a wrong
value names its field and allowed range in one line (see :func:`toolbox.model.config.read_yaml` and
the CLI, which turn these errors into :class:`~toolbox.exceptions.ConfigError`).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

STRICT_CONFIG = ConfigDict(extra="forbid", frozen=True, validate_default=True)
"""The pydantic settings shared by every strict model."""


class Strict(BaseModel):
    """Base of every config section: unknown keys are errors, values are validated, instances frozen."""

    model_config = STRICT_CONFIG
