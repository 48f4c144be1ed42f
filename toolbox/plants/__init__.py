"""Simulation backends (plants) behind one interface, :class:`~toolbox.plants.base.PlantBackend`.

* :class:`~toolbox.plants.reduced.ReducedPlant` (``name = "reduced"``): the two-mass model with the
  exact tilt dynamics, fast and deterministic;
* :class:`~toolbox.plants.pybullet.plant.PybulletPlant` (``name = "pybullet"``, in
  :mod:`toolbox.plants.pybullet`): the rigid-body robot.

:func:`~toolbox.plants.registry.make_plant` makes one by name (:mod:`toolbox.plants.registry`).
"""

from toolbox.plants.base import Command, PlantBackend, PlantState, Push, PushProfile
from toolbox.plants.reduced import ContactEvent, ReducedPlant, ReducedPlantConfig
from toolbox.plants.registry import make_plant, plant_names, register_plant

__all__ = [
    "Command",
    "ContactEvent",
    "PlantBackend",
    "PlantState",
    "Push",
    "PushProfile",
    "ReducedPlant",
    "ReducedPlantConfig",
    "make_plant",
    "plant_names",
    "register_plant",
]
