"""The ``recovery_map`` section of a campaign, validated (see :mod:`toolbox.experiments.recovery_map`).

Its own module so that the campaign's specs (:mod:`toolbox.experiments.campaign_spec`) can include it
without importing the machinery that runs the map.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from toolbox.model.strict import Strict as _Strict

# Azimuth of the push force in the robot's base frame at t = 0, degrees (x forward, y left): a push
# 'behind' comes from behind the robot and pushes it forward.
DIRECTIONS: dict[str, float] = {
    "behind": 0.0,
    "diagonal": 45.0,
    "side": 90.0,
    "front": 180.0,
    "side_right": -90.0,
}
DirectionName = Literal["behind", "diagonal", "side", "front", "side_right"]


class SearchSpec(_Strict):
    """Bracket search and bisection on the force magnitude of a cell's push (N).

    The first trial is ``impulse_start / duration`` clamped to [force_min, force_max]; the bracket is
    grown (or shrunk) by ``growth`` per trial until one force is recovered and the next is not; then
    ``check_above`` forces above the first failure (×growth each) are tried (any recovered one marks
    the cell non-monotonic); then the bracket is bisected until its width is at most the smaller of
    ``tolerance`` and ``relative_tolerance`` × the recovered force.
    """

    force_min: float = Field(default=5.0, gt=0.0, le=1e4, description="Smallest force tried, N.")
    force_max: float = Field(default=2000.0, gt=0.0, le=1e5, description="Largest force tried, N.")
    impulse_start: float = Field(
        default=12.0, gt=0.0, le=1e3, description="First trial force × push duration, N·s."
    )
    growth: float = Field(default=1.5, gt=1.0, le=4.0, description="Bracket growth factor per trial.")
    tolerance: float = Field(default=5.0, gt=0.0, le=1e3, description="Bracket width accepted, N.")
    relative_tolerance: float = Field(
        default=0.02, gt=0.0, le=0.5, description="Bracket width accepted, fraction of the force."
    )
    check_above: int = Field(
        default=1, ge=0, le=5, description="Forces tried above the first failure (non-monotonic check)."
    )
    max_trials: int = Field(default=40, ge=2, le=200, description="Closed-loop runs at most per cell.")

    @model_validator(mode="after")
    def _range(self) -> SearchSpec:
        if self.force_min >= self.force_max:
            raise ValueError(f"force_min = {self.force_min} N must be < force_max = {self.force_max} N")
        return self


class RecoveryMapSpec(_Strict):
    """The ``campaign.recovery_map`` section: the cells of the map and the search settings."""

    durations: list[float] = Field(default=[0.05, 0.2, 0.5], min_length=1, description="Push durations, s.")
    directions: list[DirectionName] = Field(
        default=["behind", "side", "diagonal"],
        min_length=1,
        description=f"Push directions {list(DIRECTIONS)}.",
    )
    speeds: list[float] = Field(
        default=[0.0, 0.5],
        min_length=1,
        description="Forward base speed before the push (initial state and no-tilt reference), m/s.",
    )
    height: float = Field(default=0.9, gt=0.0, le=3.0, description="Push height above the ground, m.")
    start: float = Field(default=0.2, ge=0.0, le=10.0, description="Push start, s.")
    profile: Literal["constant", "ramp", "half_sine"] = Field(default="constant", description="Push profile.")
    peak_window: float = Field(
        default=0.2, ge=0.0, le=2.0, description="Open loop: window after the push end for the ψ̇ peak, s."
    )
    viability_intervals: int | None = Field(
        default=None,
        ge=10,
        le=2000,
        description="Shooting intervals of the viability OCP (None: toolbox.viability's default); fewer "
        "solve faster and give a slightly lower limit.",
    )
    viability_model: str = Field(
        default="exact", description="Model of the viability limit (toolbox.viability)."
    )
    push_limit: bool = Field(
        default=True,
        description="Also compute the push-inclusive limit F_lim of each cell's push "
        "(toolbox.viability.push, one optimal control problem per push shape, cached in "
        "<out>/push_limits/) and the force ratio F* / F_lim.",
    )
    search: SearchSpec = Field(default_factory=SearchSpec)

    @model_validator(mode="after")
    def _values(self) -> RecoveryMapSpec:
        for i, d in enumerate(self.durations):
            if not 0.0 < d <= 10.0:
                raise ValueError(f"durations.{i} = {d} s must be in (0, 10]")
        for i, v in enumerate(self.speeds):
            if not -2.0 <= v <= 2.0:
                raise ValueError(f"speeds.{i} = {v} m/s must be in [-2, 2]")
        for name, values in (("durations", self.durations), ("directions", self.directions)):
            if len(set(values)) != len(values):
                raise ValueError(f"{name} must not repeat a value")
        if len(set(self.speeds)) != len(self.speeds):
            raise ValueError("speeds must not repeat a value")
        return self


class CellSpec(_Strict):
    """One cell of a recovery map (carried by the campaign's run spec)."""

    duration: float = Field(gt=0.0, description="Push duration, s.")
    direction: DirectionName
    speed: float = Field(description="Forward base speed before the push, m/s.")
    peak_window: float = Field(ge=0.0)
    viability_model: str = "exact"
    viability_intervals: int | None = None
    push_limit: bool = True
    search: SearchSpec = Field(default_factory=SearchSpec)
