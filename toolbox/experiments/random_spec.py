"""The ``random`` section of a campaign: seeded random runs, validated, and how their values are drawn.

::

    campaign:
      random:
        runs: 1000                   # random_0000 … random_0999
        seed: 7
        sample:                      # dotted path of the scenario → distribution
          pushes.0.height: {uniform: [0.4, 1.1]}                      # m
          pushes.0.duration: {choice: [0.05, 0.2, 0.5]}               # s
          pushes.0.force: {polar: {magnitude: {uniform: [50, 300]}, angle_deg: {uniform: [0, 360]}}}
          initial.base_velocity.0: {normal: {mean: 0.25, std: 0.1, low: 0.0, high: 0.5}}  # truncated

Distributions: ``uniform: [low, high]``; ``normal: {mean, std, low, high}`` (truncated to [low, high],
by the inverse CDF, so it never loops); ``integer: [low, high]`` (both ends included); ``choice: [v, …]``
(any values, lists included, equally likely); ``polar: {magnitude: D, angle_deg: D, z: 0}`` (a vector
``[m cos θ, m sin θ, z]``: a push force by magnitude and direction in the world frame, θ from +x toward +y;
``z: null`` gives the planar ``[m cos θ, m sin θ]``, e.g. an initial base velocity); ``vector: [D, …]``
(a list of independent scalar draws, e.g. a wheel position ``[x, y]``).

**Reproducibility.** Run ``i``'s value at path ``p`` is drawn from its own generator seeded by
``(seed, i, crc32(p))`` (NumPy's ``SeedSequence``): it depends only on the seed, the run's index and the
path, so adding runs or sampled paths leaves the values already drawn unchanged, and any run can be
replayed alone (``toolbox run FILE --only random_0042``). Its own module so that
:mod:`toolbox.experiments.campaign_spec` can include it without importing the machinery that runs.
"""

from __future__ import annotations

import math
import zlib
from typing import Any

import numpy as np
from pydantic import Field, ValidationError, model_validator

from toolbox.model.strict import Strict as _Strict

MAX_RANDOM_RUNS = 100_000


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class Uniform(_Strict):
    """``{uniform: [low, high]}``: uniform on [low, high]."""

    uniform: tuple[float, float]

    @model_validator(mode="after")
    def _ordered(self) -> Uniform:
        lo, hi = self.uniform
        if not _finite(lo, hi) or lo > hi:
            raise ValueError(f"uniform: [low, high] must be finite with low ≤ high, got {list(self.uniform)}")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        lo, hi = self.uniform
        return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


class NormalParameters(_Strict):
    """Mean and standard deviation of a normal law truncated to [low, high]."""

    mean: float
    std: float = Field(gt=0.0)
    low: float = -math.inf
    high: float = math.inf

    @model_validator(mode="after")
    def _sane(self) -> NormalParameters:
        if not _finite(self.mean, self.std):
            raise ValueError("normal: mean and std must be finite")
        if not self.low < self.high:
            raise ValueError(f"normal: low = {self.low} must be < high = {self.high}")
        return self


class Normal(_Strict):
    """``{normal: {mean, std, low, high}}``: a normal law truncated to [low, high] (inverse CDF)."""

    normal: NormalParameters

    @model_validator(mode="after")
    def _mass(self) -> Normal:
        from scipy.stats import norm

        n = self.normal
        a, b = norm.cdf((n.low - n.mean) / n.std), norm.cdf((n.high - n.mean) / n.std)
        if b - a < 1e-12:
            raise ValueError(
                f"normal: [low, high] = [{n.low}, {n.high}] holds no probability of N({n.mean}, {n.std}²)"
            )
        return self

    def draw(self, rng: np.random.Generator) -> float:
        from scipy.stats import norm

        n = self.normal
        a, b = norm.cdf((n.low - n.mean) / n.std), norm.cdf((n.high - n.mean) / n.std)
        value = n.mean + n.std * float(norm.ppf(a + (b - a) * rng.uniform()))
        return float(min(max(value, n.low), n.high))


class Integer(_Strict):
    """``{integer: [low, high]}``: an integer in [low, high], both included, equally likely."""

    integer: tuple[int, int]

    @model_validator(mode="after")
    def _ordered(self) -> Integer:
        if self.integer[0] > self.integer[1]:
            raise ValueError(f"integer: [low, high] must have low ≤ high, got {list(self.integer)}")
        return self

    def draw(self, rng: np.random.Generator) -> int:
        return int(rng.integers(self.integer[0], self.integer[1], endpoint=True))


class Choice(_Strict):
    """``{choice: [v, …]}``: one of the values (any YAML values), equally likely."""

    choice: list[Any] = Field(min_length=1)

    def draw(self, rng: np.random.Generator) -> Any:
        return self.choice[int(rng.integers(len(self.choice)))]


class PolarParameters(_Strict):
    """A planar vector by magnitude and direction (degrees, from +x toward +y), and its z component;
    ``magnitude`` and ``angle_deg`` are distributions (uniform, normal, integer or choice)."""

    magnitude: dict[str, Any]
    angle_deg: dict[str, Any]
    z: float | None = 0.0  # None: a planar 2-vector [m cos θ, m sin θ] (e.g. a base velocity)

    @model_validator(mode="after")
    def _laws(self) -> PolarParameters:
        for name in ("magnitude", "angle_deg"):
            parse_distribution(getattr(self, name), f"polar.{name}", scalar=True)
        if self.z is not None and not math.isfinite(self.z):
            raise ValueError("polar.z must be finite")
        return self


class Polar(_Strict):
    """``{polar: {magnitude: D, angle_deg: D, z: 0}}``: ``[m cos θ, m sin θ, z]``."""

    polar: PolarParameters

    def draw(self, rng: np.random.Generator) -> list[float]:
        p = self.polar
        m = float(parse_distribution(p.magnitude, "magnitude", scalar=True).draw(rng))
        theta = math.radians(float(parse_distribution(p.angle_deg, "angle_deg", scalar=True).draw(rng)))
        planar = [m * math.cos(theta), m * math.sin(theta)]
        return planar if p.z is None else [*planar, float(p.z)]


class Vector(_Strict):
    """``{vector: [D, D, …]}``: a list of independent scalar draws (e.g. a wheel position ``[x, y]``)."""

    vector: list[dict[str, Any]] = Field(min_length=1)

    @model_validator(mode="after")
    def _laws(self) -> Vector:
        for i, law in enumerate(self.vector):
            parse_distribution(law, f"vector.{i}", scalar=True)
        return self

    def draw(self, rng: np.random.Generator) -> list[Any]:
        return [parse_distribution(law, "vector", scalar=True).draw(rng) for law in self.vector]


DISTRIBUTIONS: dict[str, type[_Strict]] = {
    "uniform": Uniform,
    "normal": Normal,
    "integer": Integer,
    "choice": Choice,
    "polar": Polar,
    "vector": Vector,
}
"""The distributions by the key that names them."""


def parse_distribution(data: Any, where: str, scalar: bool = False):
    """``data`` (``{name: parameters}``) as its distribution; ValueError naming ``where`` if wrong."""
    allowed = [k for k in DISTRIBUTIONS if not (scalar and k in ("polar", "vector"))]
    if not isinstance(data, dict) or len(data) != 1 or next(iter(data)) not in allowed:
        raise ValueError(f"{where}: must be one of {{{', '.join(k + ': …' for k in allowed)}}}, got {data!r}")
    name = next(iter(data))
    try:
        return DISTRIBUTIONS[name].model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        loc = ".".join(str(x) for x in first["loc"])
        msg = first["msg"].removeprefix("Value error, ")
        raise ValueError(f"{where}: {loc + ': ' if loc else ''}{msg}") from None


class RandomSpec(_Strict):
    """``campaign.random``: ``runs`` seeded random runs, each drawing every ``sample`` path."""

    runs: int = Field(ge=1, le=MAX_RANDOM_RUNS, description="Number of random runs.")
    seed: int = Field(ge=0, le=2**63 - 1, description="Seed of every draw (with the run index and path).")
    sample: dict[str, dict[str, Any]] = Field(
        min_length=1, description="Dotted scenario path → distribution ({uniform: [lo, hi]}, …)."
    )

    paired_nominal: bool = Field(
        default=False,
        description="Each random run twice, with the same draws: '<run>__mismatch' as drawn and "
        "'<run>__nominal' without the scenario's plant section nor the sampled plant.* paths (the plant "
        "is the controller's model), so that the report compares the same pushes with and without mismatch.",
    )

    @model_validator(mode="after")
    def _laws(self) -> RandomSpec:
        for path, data in self.sample.items():
            parse_distribution(data, f"sample.{path}")
        return self

    def laws(self) -> dict[str, Any]:
        """The sampled paths' distributions (validated objects with a ``draw(rng)``)."""
        return {path: parse_distribution(data, f"sample.{path}") for path, data in self.sample.items()}


def draw_run(spec: RandomSpec, index: int) -> dict[str, Any]:
    """The values of random run ``index``: ``{path: value}`` (see the module docstring)."""
    values: dict[str, Any] = {}
    for path, law in spec.laws().items():
        rng = np.random.default_rng([spec.seed, index, zlib.crc32(path.encode())])
        values[path] = law.draw(rng)
    return values


def run_name(spec: RandomSpec, index: int) -> str:
    """``random_0042``: zero-padded to the width of the largest index (at least 4 digits)."""
    return f"random_{index:0{max(4, len(str(spec.runs - 1)))}d}"
