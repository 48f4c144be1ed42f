"""Model-predictive tilt recovery toolbox for an omnidirectional wheeled humanoid."""

__version__ = "0.1.0"
