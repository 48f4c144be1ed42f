"""The ``plant`` section of a scenario: the simulated robot may differ from the controller's model.

::

    plant:
      robot_overrides:               # deep-merged into the robot config for the plant only
        upper_body: {mass: 24.0}     #   (the controller keeps the model of the robot config)
      control_delay: 1               # control periods (≥ 0) between the controller's command and the plant
      observation_dropout: 0.05      # probability per period that the controller gets the previous
      seed: 0                        #   observation again (a sensor dropout), seeded
      slope: {angle_deg: 5, direction_deg: 90}   # ground plane descending toward +y (both backends)
      reduced:                       # options of the reduced plant (ReducedPlantConfig fields)
        base_velocity_time_constant: 0.03
      pybullet:                      # options of the PyBullet plant (PybulletPlantConfig fields) and
        friction: 0.5                #   of its state estimator (PepperEstimatorConfig fields)
        estimator: {imu_noise: {gyro_bias: [0.01, 0, 0]}}   # false: the controller sees the true state

Each backend takes its own options; the section is validated whole at load (one line naming the field),
whichever backend runs. ``robot_overrides`` change the reduced plant's two-mass model; on the PyBullet
plant, whose bodies come from the URDF's link table, the masses and CoM heights of the two bodies may be
overridden (every link of a body scaled and lifted, :func:`toolbox.model.kinematics.scaled_bodies`), and
the wheel positions (the wheel joints moved, :func:`toolbox.model.kinematics.moved_wheels`);
other overrides are refused there (:meth:`PlantSpec.check_pybullet_overrides`). Its own module so that
:mod:`toolbox.experiments.scenario` validates it without importing a simulator.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from pydantic import Field, model_validator

from toolbox.exceptions import ConfigError, ToolboxError
from toolbox.model.strict import Strict as _Strict

MAX_CONTROL_DELAY = 50


class SlopeSpec(_Strict):
    """A ground plane tilted by ``angle_deg`` (degrees, ≤ 20), descending toward ``direction_deg``
    (degrees in the world frame, from +x toward +y): a tilted plane on PyBullet, gravity rotated into
    the slope frame on the reduced plant."""

    angle_deg: float = Field(ge=0.0, le=20.0)
    direction_deg: float = Field(default=0.0, ge=-360.0, le=360.0)


class PlantSpec(_Strict):
    """``plant``: how the simulated robot differs from the controller's model (see the module docstring)."""

    robot_overrides: dict[str, Any] = Field(
        default_factory=dict, description="Deep-merged into the robot config for the plant only."
    )
    control_delay: int = Field(
        default=0,
        ge=0,
        le=MAX_CONTROL_DELAY,
        description="Control periods between a command and the plant receiving it (≥ 0); before the "
        "first command arrives the plant holds the initial base velocity.",
    )
    observation_dropout: float = Field(
        default=0.0,
        ge=0.0,
        lt=1.0,
        description="Probability per control period that the controller's observation is lost and it "
        "gets the previous one again (a sensor dropout), in [0, 1).",
    )
    seed: int = Field(default=0, ge=0, le=2**63 - 1, description="Seed of the dropouts.")
    slope: SlopeSpec | None = Field(default=None, description="Ground slope (both backends); null: flat.")
    reduced: dict[str, Any] = Field(default_factory=dict, description="ReducedPlantConfig fields.")
    pybullet: dict[str, Any] = Field(
        default_factory=dict,
        description="PybulletPlantConfig fields; 'estimator': PepperEstimatorConfig fields, or false for the "
        "controller to observe the true state (no IMU, no odometry).",
    )

    @model_validator(mode="after")
    def _options_valid(self) -> PlantSpec:
        for backend in ("reduced", "pybullet"):
            try:
                self._backend_options(backend)
            except (ConfigError, ToolboxError, TypeError) as exc:
                raise ValueError(f"{backend}: {exc}") from None
        return self

    def _backend_options(self, backend: str) -> dict[str, Any]:
        if backend == "reduced":
            from toolbox.plants.reduced import ReducedPlantConfig

            fields = {**self.reduced, **self._slope_fields(self.reduced)}
            return {"config": ReducedPlantConfig(**fields)} if fields else {}
        if backend == "pybullet":
            from toolbox.estimation.estimator import ImuNoise, PepperEstimatorConfig
            from toolbox.plants.pybullet.options import PybulletPlantConfig

            fields = dict(self.pybullet)
            estimator = fields.pop("estimator", None)
            fields.update(self._slope_fields(fields))
            out: dict[str, Any] = {"config": PybulletPlantConfig(**fields)} if fields else {}
            if estimator is False:  # the controller observes the plant's true state
                out["estimator"] = False
            elif estimator is not None and estimator is not True:  # true: the default estimator
                if not isinstance(estimator, dict):
                    raise ConfigError(
                        f"estimator must map PepperEstimatorConfig fields or be false (the true state), "
                        f"got {estimator!r}"
                    )
                names = {f.name for f in dataclasses.fields(PepperEstimatorConfig)}
                unknown = sorted(set(estimator) - names)
                if unknown:
                    raise ConfigError(f"estimator: unknown field(s) {unknown}; expected {sorted(names)}")
                est = dict(estimator)
                if isinstance(est.get("imu_noise"), dict):
                    est["imu_noise"] = ImuNoise(**est["imu_noise"])
                out["estimator"] = PepperEstimatorConfig(**est)
            return out
        return {}

    def _slope_fields(self, given: dict[str, Any]) -> dict[str, float]:
        """The plant config fields of ``slope`` (radians); an error if the backend's own options set them."""
        if self.slope is None:
            return {}
        both = sorted({"slope_angle", "slope_direction"} & set(given))
        if both:
            raise ConfigError(f"{both[0]}: give the slope once, as plant.slope (degrees)")
        return {
            "slope_angle": math.radians(self.slope.angle_deg),
            "slope_direction": math.radians(self.slope.direction_deg),
        }

    def options(self, backend: str) -> dict[str, Any]:
        """The plant factory's options for ``backend`` (:func:`toolbox.plants.registry.make_plant`).

        Raises ConfigError if ``robot_overrides`` ask of the PyBullet plant what it cannot take
        (:meth:`check_pybullet_overrides`)."""
        if backend == "pybullet":
            self.check_pybullet_overrides()
        return self._backend_options(backend)

    def check_pybullet_overrides(self) -> None:
        """ConfigError if ``robot_overrides`` change what the PyBullet plant cannot: it scales and lifts
        its two bodies (masses and CoM heights, :func:`toolbox.model.kinematics.scaled_bodies`) and
        moves its wheels (``wheels.positions``, :func:`toolbox.model.kinematics.moved_wheels`; the
        edges follow from them), the rest of its geometry is the URDF's."""
        allowed = {
            "base": {"mass", "com_height"},
            "upper_body": {"mass", "com_height"},
            "wheels": {"positions"},
        }
        for key, value in self.robot_overrides.items():
            fields = set(value) if isinstance(value, dict) else {None}
            if key not in allowed or not fields <= allowed[key]:
                raise ConfigError(
                    f"plant.robot_overrides.{key}: the pybullet backend takes overrides of base and "
                    "upper_body mass and com_height and of wheels.positions only (the rest is the "
                    "URDF's); use the reduced one"
                )
