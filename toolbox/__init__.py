"""Model-predictive tilt recovery toolbox for an omnidirectional wheeled humanoid.

The public API for scripts and notebooks is what :data:`__all__` lists; each name is imported from
its stage package on first use (``import toolbox`` itself imports nothing heavy)::

    import numpy as np
    import toolbox

    scenario = toolbox.load_scenario("scenarios/medium_push.yaml")
    result = toolbox.run_scenario(scenario, backend="reduced")      # a RunResult
    result.summary["recovered"], result.log["psi"].max()            # a dict, and arrays per control step

    robot = toolbox.Robot(toolbox.load_robot("configs/robots/pepper.yaml"))
    ctrl = toolbox.load_controller("configs/controllers/paper.yaml")
    mpc = toolbox.build_mpc(robot, ctrl, "tilt", "front")
    plan = mpc.solve(toolbox.MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)), psi=[0.05, 0.5, 0.0]))

See the README (section "Python API") for the output of this example.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS: dict[str, str] = {
    # errors
    "ToolboxError": "toolbox.exceptions",
    "ConfigError": "toolbox.exceptions",
    # configs and the robot model
    "load_robot": "toolbox.model.config",
    "load_controller": "toolbox.model.config",
    "RobotConfig": "toolbox.model.config",
    "ControllerConfig": "toolbox.model.config",
    "Robot": "toolbox.model.robot",
    # one MPC, one state
    "build_mpc": "toolbox.mpc.solve_mpc",
    "MpcState": "toolbox.mpc.state",
    "References": "toolbox.mpc.state",
    "Plan": "toolbox.mpc.plan",
    # the controller and what it exchanges with a plant
    "Controller": "toolbox.control.controller",
    "build_mpcs": "toolbox.control.controller",
    "Command": "toolbox.control.types",
    "PlantState": "toolbox.control.types",
    # plants
    "Push": "toolbox.plants.base",
    "make_plant": "toolbox.plants.registry",
    "register_plant": "toolbox.plants.registry",
    "plant_names": "toolbox.plants.registry",
    # scenarios and campaigns
    "Scenario": "toolbox.experiments.scenario",
    "load_scenario": "toolbox.experiments.scenario",
    "RunResult": "toolbox.experiments.runner",
    "run_scenario": "toolbox.experiments.runner",
    "write_results": "toolbox.experiments.runner",
    "run_campaign": "toolbox.experiments.campaign",
    # C export
    "export_controller": "toolbox.export.codegen",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    """Import the public name ``name`` from its module on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'toolbox' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
