"""The one base of every validated option model (robot and controller configs, scenarios, campaigns,
plant options, pushes).

Unknown keys are errors, instances are frozen, defaults are validated like given values, so a wrong
value names its field and allowed range in one line (see :func:`toolbox.model.config.read_yaml` and
the CLI, which turn these errors into :class:`~toolbox.exceptions.ConfigError`).
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from toolbox.exceptions import ConfigError

STRICT_CONFIG = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)
"""The pydantic settings shared by every strict model."""


def _not_a_bool(value: Any) -> Any:
    if isinstance(value, bool):
        raise ValueError("must be a number, not a bool")
    return value


FiniteFloat = Annotated[float, BeforeValidator(_not_a_bool), Field(allow_inf_nan=False)]
"""A finite number (an int is accepted, a bool, NaN or an infinity is not)."""


class Strict(BaseModel):
    """Base of every config section: unknown keys are errors, every float is finite (NaN and ±inf are
    rejected with the field's path), values are validated, instances frozen."""

    model_config = STRICT_CONFIG


def format_validation_error(source: str, err: ValidationError) -> str:
    """One line: the file, the first offending field path, the message (which states the range)."""
    errors = err.errors(include_url=False)
    first = errors[0]
    loc = ".".join(str(p) for p in first["loc"])
    msg = first["msg"].removeprefix("Value error, ")
    got = ""
    if first["type"] not in ("missing", "value_error") and "input" in first:
        value = first["input"]
        if not isinstance(value, dict | list):
            got = f" (got {value!r})"
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    field = f"field '{loc}': " if loc else ""
    more = f" [and {len(errors) - 1} more error(s)]" if len(errors) > 1 else ""
    return f"{source}: {field}{msg}{got}{more}"


class StrictOptions(Strict):
    """A strict model built in code (plant options): a wrong value raises
    :class:`~toolbox.exceptions.ConfigError` in one line naming the class and the field."""

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as err:
            raise ConfigError(format_validation_error(type(self).__name__, err)) from None

    def replaced(self, **changes: Any) -> StrictOptions:
        """A copy with ``changes`` applied, validated like a new instance."""
        return type(self)(**{**{k: getattr(self, k) for k in type(self).model_fields}, **changes})
