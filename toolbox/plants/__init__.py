"""Simulation backends (plants) behind one interface, :class:`~toolbox.plants.base.PlantBackend`.

* :class:`~toolbox.plants.reduced.ReducedPlant` (``name = "reduced"``): the two-mass model with the
  exact tilt dynamics, fast and deterministic.
"""

from toolbox.plants.base import Command, PlantBackend, PlantState, Push, PushProfile
from toolbox.plants.reduced import ContactEvent, ReducedPlant, ReducedPlantConfig

__all__ = [
    "Command",
    "ContactEvent",
    "PlantBackend",
    "PlantState",
    "Push",
    "PushProfile",
    "ReducedPlant",
    "ReducedPlantConfig",
]
