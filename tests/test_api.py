"""The public API: what ``import toolbox`` exposes (``toolbox.__all__``), imported on first use."""

from __future__ import annotations

import importlib
import subprocess
import sys

import numpy as np
import pytest

import toolbox


def test_every_public_name_is_the_object_of_its_stage_module():
    assert len(set(toolbox.__all__)) == len(toolbox.__all__)
    for name in toolbox.__all__:
        if name == "__version__":
            continue
        module = importlib.import_module(toolbox._EXPORTS[name])
        assert getattr(toolbox, name) is getattr(module, name), name
    assert "load_scenario" in dir(toolbox)
    with pytest.raises(AttributeError, match="no attribute 'frobnicate'"):
        toolbox.frobnicate  # noqa: B018


def test_import_toolbox_is_light():
    heavy = "('casadi', 'pydantic', 'numpy')"
    code = f"import sys, toolbox; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_an_mpc_built_through_the_api_solves_like_the_stage_module(robot_config, controller):
    from toolbox.mpc.solve_mpc import build_mpc

    robot = toolbox.Robot(robot_config)
    state = toolbox.MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)), psi=[0.05, 0.5, 0.0])
    plan = toolbox.build_mpc(robot, controller, "tilt", "front").solve(state)
    direct = build_mpc(robot, controller, "tilt", "front", "clarabel").solve(state)  # a second solver
    assert plan.status == "optimal" and plan.fallback == "none"
    np.testing.assert_allclose(plan.decision, direct.decision, atol=1e-6)
