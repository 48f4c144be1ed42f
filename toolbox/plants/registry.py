"""The simulation backends by name: ``name → factory(robot, **options) → PlantBackend``.

A scenario's ``backend`` (and ``--backend`` of the CLI) is looked up here. The built-in backends are
``reduced`` (:class:`~toolbox.plants.reduced.ReducedPlant`) and ``pybullet``
(:class:`~toolbox.plants.pybullet.plant.PybulletPlant`, imported only when asked for: PyBullet is an
optional dependency). :func:`register_plant` adds one (e.g. a plant of another simulator); a plant is
released by its ``close()``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from toolbox.exceptions import ToolboxError
from toolbox.model.robot import Robot
from toolbox.plants.base import PlantBackend

PlantFactory = Callable[..., PlantBackend]
"""``factory(robot, **options)``: a plant for ``robot``; bad options raise ToolboxError in one line."""


def _reduced(robot: Robot, **options: Any) -> PlantBackend:
    """:class:`~toolbox.plants.reduced.ReducedPlant`; ``options`` are its arguments (``config``)."""
    from toolbox.plants.reduced import ReducedPlant

    unknown = sorted(set(options) - {"config"})
    if unknown:
        raise ToolboxError(f"unknown reduced plant option(s) {unknown}: expected 'config'")
    return ReducedPlant(robot, **options)


def _pybullet(robot: Robot, **options: Any) -> PlantBackend:
    """:class:`~toolbox.plants.pybullet.plant.PybulletPlant`.

    The controller sees the state estimated from the robot's sensors by default
    (:class:`~toolbox.estimation.estimator.PepperStateEstimator`: IMU with noise → Madgwick tilt, wheel
    odometry, direct kinematics; the truth is still logged beside it). Options:

    * ``estimator``: True (default) for that estimator with its default options, a
      :class:`~toolbox.estimation.estimator.PepperEstimatorConfig` or a mapping of its fields
      (``imu_noise`` may be a mapping of :class:`~toolbox.estimation.imu.ImuNoise` fields) for other
      options, False or None for the truth (no estimator), or any object with the plant's
      ``StateEstimator`` interface;
    * ``config``: a :class:`~toolbox.plants.pybullet.options.PybulletPlantConfig`;
    * any field of ``PybulletPlantConfig`` (e.g. ``gui=True``), applied on top of ``config``.
    """
    try:
        from toolbox.plants.pybullet.plant import PybulletPlant, PybulletPlantConfig
    except ImportError as exc:
        raise ToolboxError(f"backend 'pybullet' is not available: {exc}") from None
    from toolbox.estimation.estimator import ImuNoise, PepperEstimatorConfig, PepperStateEstimator

    options = dict(options)
    estimator = options.pop("estimator", True)
    config = options.pop("config", None)
    if config is not None and not isinstance(config, PybulletPlantConfig):
        raise ToolboxError(f"plant option 'config' must be a PybulletPlantConfig, got {config!r}")
    unknown = sorted(set(options) - set(PybulletPlantConfig.model_fields))
    if unknown:
        raise ToolboxError(
            f"unknown pybullet plant option(s) {unknown}: expected 'estimator', 'config' or fields of "
            "PybulletPlantConfig"
        )
    config = (config or PybulletPlantConfig()).replaced(**options)
    if estimator is True:
        estimator = PepperStateEstimator(robot)
    elif estimator is False or estimator is None:
        estimator = None
    elif isinstance(estimator, PepperEstimatorConfig):
        estimator = PepperStateEstimator(robot, estimator)
    elif isinstance(estimator, dict):
        fields = dict(estimator)
        names = {f.name for f in dataclasses.fields(PepperEstimatorConfig)}
        if set(fields) - names:
            raise ToolboxError(
                f"unknown estimator option(s) {sorted(set(fields) - names)}: expected fields of "
                "PepperEstimatorConfig"
            )
        if isinstance(fields.get("imu_noise"), dict):
            try:
                fields["imu_noise"] = ImuNoise(**fields["imu_noise"])
            except TypeError as exc:  # an unknown field
                raise ToolboxError(f"estimator option 'imu_noise': {exc}") from None
        estimator = PepperStateEstimator(robot, PepperEstimatorConfig(**fields))
    elif not callable(getattr(estimator, "update", None)):
        raise ToolboxError(
            "plant option 'estimator' must be True, False, a PepperEstimatorConfig, a mapping of its "
            f"fields or an estimator with an update() method, got {estimator!r}"
        )
    return PybulletPlant(robot, config, estimator=estimator)


_FACTORIES: dict[str, PlantFactory] = {"reduced": _reduced, "pybullet": _pybullet}


def plant_names() -> tuple[str, ...]:
    """The registered backend names, in registration order."""
    return tuple(_FACTORIES)


def register_plant(name: str, factory: PlantFactory) -> None:
    """Register ``factory`` under ``name`` (a new name: replacing a backend is refused)."""
    if not name or not name.isidentifier():
        raise ToolboxError(f"plant name must be an identifier, got {name!r}")
    if name in _FACTORIES:
        raise ToolboxError(f"plant {name!r} is already registered")
    _FACTORIES[name] = factory


def make_plant(name: str, robot: Robot, **options: Any) -> PlantBackend:
    """The simulation backend ``name`` for ``robot`` (see the factories for their ``options``)."""
    factory = _FACTORIES.get(name)
    if factory is None:
        raise ToolboxError(f"backend must be one of {list(_FACTORIES)}, got {name!r}")
    return factory(robot, **options)
