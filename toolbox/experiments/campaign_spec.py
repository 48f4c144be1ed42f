"""The ``campaign`` section of a scenario file, validated (see :mod:`toolbox.experiments.campaign`).

Its own module so that :mod:`toolbox.experiments.scenario` can validate a whole scenario file without
importing the campaign machinery (which runs scenarios).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, ValidationError, model_validator

from toolbox.exceptions import ConfigError
from toolbox.experiments.random_spec import RandomSpec
from toolbox.experiments.recovery_map_spec import CellSpec, RecoveryMapSpec
from toolbox.model.config import _format_validation_error, validate_strict
from toolbox.model.strict import Strict as _Strict

CALIBRATION_QUANTITIES = ("psi_dot_d",)


class CalibrateSpec(_Strict):
    """Find the magnitude of one push's force that gives a target end-of-push tilt rate (bisection).

    The direction of the force is kept; the magnitude is searched in [force_min, force_max] N.
    """

    quantity: Literal["psi_dot_d"] = Field(default="psi_dot_d", description="Quantity to match.")
    target: float = Field(gt=0.0, le=10.0, description="Target value (rad/s for psi_dot_d).")
    push: int = Field(default=0, ge=0, description="Index of the push whose force is searched.")
    force_min: float = Field(default=1.0, gt=0.0, description="Lower end of the search, N.")
    force_max: float = Field(
        default=600.0, gt=0.0, le=1e4, description="Upper end of the search, N (≤ 1e4, a push's bound)."
    )
    tolerance: float = Field(default=0.01, gt=0.0, description="Accepted |error| of the quantity.")
    max_iterations: int = Field(default=30, ge=1, le=100, description="Bisection steps at most.")
    measure: Literal["closed_loop", "open_loop"] = Field(
        default="closed_loop",
        description="How ψ̇_d is measured during the search: 'closed_loop' with a controller running (the "
        "paper's measure), 'open_loop' with the controller off (toolbox.experiments.open_loop: wheels "
        "holding their pre-push velocity, upper body held).",
    )
    controller: str | None = Field(
        default=None,
        min_length=1,
        description="measure closed_loop only: the controller config the search runs, path relative to the "
        "scenario file, instead of the run's own (with the run's controller_overrides) — so that variants "
        "with different controllers are calibrated on the same pushes.",
    )
    controller_overrides: dict[str, Any] = Field(
        default_factory=dict,
        description="Deep-merged into 'controller' (needs 'controller'); the run's controller_overrides "
        "are not applied to it.",
    )

    @model_validator(mode="after")
    def _range(self) -> CalibrateSpec:
        if self.force_min >= self.force_max:
            raise ValueError(f"force_min = {self.force_min} N must be < force_max = {self.force_max} N")
        if self.measure == "open_loop" and self.controller is not None:
            raise ValueError("controller is for measure: closed_loop (open_loop runs no controller)")
        if self.controller_overrides and self.controller is None:
            raise ValueError("controller_overrides needs controller (the config they are merged into)")
        return self


class RunSpec(_Strict):
    """One run of a campaign."""

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$", description="Run name (a folder name).")
    overrides: dict[str, Any] = Field(default_factory=dict, description="Deep-merged into the scenario.")
    calibrate: CalibrateSpec | None = Field(default=None, description="Force calibration before the run.")
    paper: dict[str, float | None] = Field(default_factory=dict, description="Reference numbers for reports.")
    open_loop: bool = Field(
        default=False,
        description="Also measure the push with the controller off (summary 'open_loop', "
        "'psi_dot_d_open_loop'; see toolbox.experiments.open_loop).",
    )
    recovery: CellSpec | None = Field(default=None, description="A recovery-map cell (set by recovery_map).")
    sampled: dict[str, Any] | None = Field(
        default=None, description="A random run's drawn values, path → value (set by campaign.random)."
    )
    seed: list[int] | None = Field(
        default=None, description="A random run's seed: [campaign seed, run index] (set by campaign.random)."
    )


class CampaignSpec(_Strict):
    """The ``campaign`` section of a scenario file."""

    runs: list[RunSpec] = Field(default_factory=list)
    grid: dict[str, list[Any]] = Field(default_factory=dict, description="Dotted path → values.")
    workers: int | None = Field(default=None, ge=1, le=256, description="Processes (default: cores).")
    dask: str | None = Field(
        default=None,
        description="Address of a Dask distributed scheduler (e.g. 'tcp://host:8786'): the runs go to that "
        "cluster instead of the local process pool (needs the 'distributed' package: pip install "
        "'toolbox[dask]'); the workers must see the scenario's config files and the output folder.",
    )
    variants: dict[str, dict[str, Any]] = Field(
        default_factory=dict,
        description="Controller (or any) variants: every run is made once per variant, its overrides "
        "deep-merged last (e.g. {linear: {}, baseline: {controller_overrides: {supervisor: "
        "{enabled: false}}}}).",
    )
    report: Literal["table", "fig8", "comparison", "recovery_map", "robustness"] = Field(
        default="table", description="The campaign report (robustness: for random campaigns)."
    )
    open_loop: bool = Field(
        default=False, description="Every run also measures its push open loop (RunSpec.open_loop)."
    )
    run_plots: bool = Field(
        default=True,
        description="Write each run's plots.png (false: summary and log only, about half a short run's "
        "cost; large sampled campaigns).",
    )
    random: RandomSpec | None = Field(
        default=None,
        description="Seeded random runs: {runs: N, seed: S, sample: {dotted.path: distribution}} "
        "(see toolbox.experiments.random_spec).",
    )
    recovery_map: RecoveryMapSpec | None = Field(
        default=None,
        description="Largest recovered push per duration × direction × speed and the recovery ratio "
        "(see toolbox.experiments.recovery_map); use with report: recovery_map.",
    )

    @model_validator(mode="after")
    def _not_empty(self) -> CampaignSpec:
        if not self.runs and not self.grid and self.recovery_map is None and self.random is None:
            raise ValueError("campaign needs 'runs', 'grid' or 'random' (or 'recovery_map')")
        if (self.report == "recovery_map") != (self.recovery_map is not None):
            raise ValueError("report: recovery_map and a recovery_map section go together")
        for path, values in self.grid.items():
            if not values:
                raise ValueError(f"campaign.grid.{path} must list at least one value")
        names = [r.name for r in self.runs]
        if len(set(names)) != len(names):
            raise ValueError("campaign.runs names must be unique")
        return self


def load_campaign_spec(data: dict[str, Any], source: str) -> CampaignSpec:
    """``data`` (the ``campaign`` section read from ``source``) validated; one-line
    :class:`~toolbox.exceptions.ConfigError` when wrong."""
    try:
        return validate_strict(CampaignSpec, data)
    except ValidationError as err:
        raise ConfigError(_format_validation_error(f"{source}: campaign", err)) from None
