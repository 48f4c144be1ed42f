"""The recoverable region over a grid of tilt angles: ψ̇_max(ψ), with JSON persistence.

The region is ``{(ψ, ψ̇): ψ̇ ≤ ψ̇_max(ψ)}`` for the given initial base velocity (base acceleration,
upper-body offset and velocity at 0): its upper boundary only. States moving back too fast to touch
down within ``psi_dot_impact_limit`` (the lower boundary) are not computed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolbox import atomic
from toolbox.exceptions import ConfigError, ToolboxError
from toolbox.model.robot import Robot
from toolbox.viability.limits import ViabilityLimits, robot_config_hash
from toolbox.viability.ocp import MODELS, ViabilityResult, max_recoverable_rate

FORMAT = "toolbox.viability_region/1"
"""Value of the ``format`` key of the JSON files."""


@dataclass(frozen=True)
class ViabilityRegion:
    """ψ̇_max(ψ) about one axis over a grid of initial tilts (rad, rad/s).

    Attributes:
        axis: 'front', 'left' or 'right'.
        model: 'exact', 'linear' or 'rigid' (:data:`~toolbox.viability.ocp.MODELS`).
        limits: the limits the region was computed with.
        base_velocity: initial base velocity along the tilt direction, m/s.
        psi: grid of initial tilts, strictly increasing, rad.
        psi_dot_max: the largest recoverable ψ̇(0) at each grid point, rad/s.
        results: the optimal control result of each grid point (their trajectories may be empty
            when read from a JSON file written without them).
        robot_hash: :func:`~toolbox.viability.limits.robot_config_hash` of the robot config.
        robot_name: the robot config's name.
    """

    axis: str
    model: str
    limits: ViabilityLimits
    base_velocity: float
    psi: np.ndarray
    psi_dot_max: np.ndarray
    results: list[ViabilityResult] = field(repr=False)
    robot_hash: str = ""
    robot_name: str = ""

    @property
    def failed(self) -> list[float]:
        """Grid points (ψ, rad) whose solve failed."""
        return [float(p) for p, r in zip(self.psi, self.results, strict=True) if not r.ok]

    def psi_dot_max_at(self, psi: float) -> float:
        """ψ̇_max at ``psi`` (rad) by linear interpolation between grid points, rad/s.

        Beyond the grid (ψ < psi[0] or ψ > psi[-1]) there is no value: :class:`ConfigError` naming the
        grid's range (the boundary is not extrapolated; compute a region that covers the states you
        query). :class:`ToolboxError` if an interval used has a failed grid point.
        """
        psi = float(psi)
        lo, hi = float(self.psi[0]), float(self.psi[-1])
        if not (math.isfinite(psi) and lo <= psi <= hi):
            raise ConfigError(f"psi must be within the region's grid [{lo}, {hi}] rad, got {psi!r}")
        i = int(np.searchsorted(self.psi, psi, side="right")) - 1
        i = min(max(i, 0), len(self.psi) - 1)
        j = min(i + 1, len(self.psi) - 1)
        for k in {i, j}:
            if not self.results[k].ok:
                raise ToolboxError(f"the region has no valid value at psi = {self.psi[k]} rad (solve failed)")
        if j == i or self.psi[j] == psi:
            return float(self.psi_dot_max[j if self.psi[j] == psi else i])
        w = (psi - self.psi[i]) / (self.psi[j] - self.psi[i])
        return float((1 - w) * self.psi_dot_max[i] + w * self.psi_dot_max[j])

    def contains(self, psi: float, psi_dot: float) -> bool:
        """True if ``psi_dot`` (rad/s) ≤ ψ̇_max(``psi``): recoverable, as far as the upper boundary goes
        (see the module docstring). Same errors as :meth:`psi_dot_max_at`."""
        return float(psi_dot) <= self.psi_dot_max_at(psi)

    # ---------------------------------------------------------------------------------------------

    def to_dict(self, trajectories: bool = False) -> dict[str, Any]:
        """JSON-ready dict; ``trajectories`` includes each optimum's trajectory (large)."""
        return {
            "format": FORMAT,
            "robot": {"name": self.robot_name, "sha256": self.robot_hash},
            "axis": self.axis,
            "model": self.model,
            "limits": self.limits.to_dict(),
            "base_velocity": self.base_velocity,
            "psi": [float(v) for v in self.psi],
            "psi_dot_max": [float(v) for v in self.psi_dot_max],
            "results": [r.to_dict(trajectory=trajectories) for r in self.results],
        }

    def to_json(self, path: str | Path, trajectories: bool = False) -> None:
        """Write the region to ``path`` (atomic write)."""
        atomic.write_json(path, self.to_dict(trajectories))

    @classmethod
    def from_json(
        cls, path: str | Path, *, robot: Robot | None = None, limits: ViabilityLimits | None = None
    ) -> ViabilityRegion:
        """Read a region written by :meth:`to_json`.

        With ``robot`` and/or ``limits`` given, the file must have been computed for them (robot config
        content hash, limits equal): :class:`ConfigError` naming what differs otherwise (a stale region).
        """
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"{p}: viability region file not found")
        try:
            data = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ConfigError(f"{p}: not a viability region (format must be {FORMAT!r})")
        try:
            region = cls(
                axis=str(data["axis"]),
                model=str(data["model"]),
                limits=ViabilityLimits.from_dict(data["limits"]),
                base_velocity=float(data["base_velocity"]),
                psi=np.asarray(data["psi"], float),
                psi_dot_max=np.asarray(data["psi_dot_max"], float),
                results=[ViabilityResult.from_dict(r) for r in data["results"]],
                robot_hash=str(data["robot"]["sha256"]),
                robot_name=str(data["robot"]["name"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, ConfigError):
                raise ConfigError(f"{p}: {exc}") from None
            raise ConfigError(f"{p}: malformed viability region ({type(exc).__name__}: {exc})") from None
        if robot is not None:
            h = robot_config_hash(robot)
            if h != region.robot_hash:
                raise ConfigError(
                    f"{p}: computed for robot config sha256 {region.robot_hash[:12]}… "
                    f"({region.robot_name!r}), not for the given robot "
                    f"({h[:12]}…, {robot.config.name!r}): recompute the region"
                )
        if limits is not None and limits != region.limits:
            raise ConfigError(
                f"{p}: computed for limits {region.limits.to_dict()}, not {limits.to_dict()}: "
                "recompute the region"
            )
        return region


def parse_grid(text: str) -> np.ndarray:
    """``START:STOP:N`` → N evenly spaced values from START to STOP inclusive (rad); ConfigError otherwise."""
    parts = text.split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ConfigError(f"--psi-grid must be START:STOP:N (e.g. 0:0.2:11), got {text!r}") from None
    if not (
        math.isfinite(start) and math.isfinite(stop) and 0.0 <= start < stop < math.pi / 2 and 2 <= n <= 500
    ):
        raise ConfigError(f"--psi-grid needs 0 <= START < STOP < pi/2 rad and 2 <= N <= 500, got {text!r}")
    return np.linspace(start, stop, n)


def viability_region(
    robot: Robot,
    axis: str,
    limits: ViabilityLimits,
    psi_grid: Sequence[float],
    *,
    base_velocity: float = 0.0,
    model: str = "exact",
    intervals: int = 150,
    progress=None,
) -> ViabilityRegion:
    """ψ̇_max over ``psi_grid`` (rad, strictly increasing, ≥ 0): one solve per grid point, each
    warm-started from its neighbour's optimum; a failed warm-started solve is retried from the
    passive initial guess. ``progress(i, result)`` is called after each point if given."""
    if model not in MODELS:
        raise ConfigError(f"model must be one of {list(MODELS)}, got {model!r}")
    grid = np.asarray(list(psi_grid), float)
    if grid.ndim != 1 or grid.size < 1 or not np.all(np.isfinite(grid)):
        raise ConfigError("psi_grid must be a non-empty sequence of finite tilt angles, rad")
    if grid.size > 1 and not np.all(np.diff(grid) > 0):
        raise ConfigError("psi_grid must be strictly increasing")
    results: list[ViabilityResult] = []
    prev: ViabilityResult | None = None
    for i, psi in enumerate(grid):
        kw = dict(base_velocity=base_velocity, model=model, intervals=intervals)
        res = max_recoverable_rate(robot, axis, limits, float(psi), warm_start=prev, **kw)
        if not res.ok and prev is not None:
            res = max_recoverable_rate(robot, axis, limits, float(psi), **kw)
        results.append(res)
        if res.ok:
            prev = res
        if progress is not None:
            progress(i, res)
    return ViabilityRegion(
        axis=axis,
        model=model,
        limits=limits,
        base_velocity=float(base_velocity),
        psi=grid,
        psi_dot_max=np.array([r.psi_dot_max for r in results]),
        results=results,
        robot_hash=robot_config_hash(robot),
        robot_name=robot.config.name,
    )
