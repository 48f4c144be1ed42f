"""The base command against the wheel loop it drives, on both plants, and the open-loop push yardstick
of ``benchmarks/bench_pybullet_bound.py``.

``command.base_velocity_time_constant`` inverts a first-order velocity loop (``toolbox.control.lag``).
The reduced plant's loop is one: with the command re-anchored on the measured velocity every period,
the plain command realises 1 − e^(−dt/τ) of each period's planned change (closed form) and the
compensated one all of it. PyBullet's wheel loop is a PI on a slew-limited set-point: the same
compensation does not realise the plan there (measured: 0.88 of it per period in steady acceleration
on three wheels, the plain command 0.84), which is why it gains nothing on that plant.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from toolbox.control.lag import lag_command
from toolbox.model.config import load_robot
from toolbox.model.robot import Robot
from toolbox.plants.base import Command
from toolbox.plants.registry import make_plant

ROOT = Path(__file__).resolve().parents[1]
DT, TAU, ACC, PERIODS = 0.02, 0.02, 2.0, 10  # s, s, m/s² (half the 4 m/s² limit), control periods


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot(load_robot(ROOT / "configs/robots/pepper.yaml"))


def realised_fractions(robot: Robot, backend: str, compensate: bool) -> list[float]:
    """Per control period, the realised over the planned change of the base velocity (x, world) when
    each period plans ``ACC·DT`` more than the measured (true) velocity and commands it, plainly or
    through :func:`lag_command` (τ = ``TAU``, the robot's acceleration limit)."""
    amax = float(robot.limits.base_acceleration)
    options = {"estimator": False} if backend == "pybullet" else {}
    plant = make_plant(backend, robot, **options)
    out = []
    try:
        plant.reset()
        for _ in range(PERIODS):
            v0 = float(plant.truth().b[0, 1])
            target = v0 + ACC * DT
            v_cmd = lag_command(v0, target, DT, TAU, amax) if compensate else target
            s = plant.step(Command(base_velocity=np.array([v_cmd, 0.0])), DT, [])
            out.append((float(s.b[0, 1]) - v0) / (ACC * DT))
    finally:
        plant.close()
    return out


def test_reduced_plant_lag_is_what_the_compensation_inverts(robot):
    plain = realised_fractions(robot, "reduced", False)
    comp = realised_fractions(robot, "reduced", True)
    expected = 1.0 - math.exp(-DT / TAU)  # first-order loop, command held over one period
    assert plain == pytest.approx([expected] * PERIODS, abs=2e-3)
    assert comp == pytest.approx([1.0] * PERIODS, abs=2e-3)


def test_pybullet_wheel_loop_is_not_the_first_order_lag(robot):
    pytest.importorskip("pybullet")
    plain = realised_fractions(robot, "pybullet", False)
    comp = realised_fractions(robot, "pybullet", True)
    steady_plain, steady_comp = np.mean(plain[4:]), np.mean(comp[4:])
    # the first-order inversion does not realise the plan on the PI loop (it does on the reduced plant) ...
    assert steady_comp < 0.95
    # ... and realises less than 1.15x what the plain command does (a first-order loop: 1/0.632 = 1.58x)
    assert steady_comp / steady_plain < 1.15
    assert steady_plain > 0.5  # both move the base: the loop is not stalled


def _bound_module():
    path = ROOT / "benchmarks/bench_pybullet_bound.py"
    spec = importlib.util.spec_from_file_location("bench_pybullet_bound", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_open_loop_yardstick_survives_weak_falls_strong_and_later_is_worse(robot):
    pytest.importorskip("pybullet")
    bound = _bound_module()
    ok_weak, psi_weak = bound.trial(robot, "behind", 0.05, 300.0, 0.0, 2.5)
    ok_strong, _ = bound.trial(robot, "behind", 0.05, 700.0, 0.0, 2.5)
    assert ok_weak and not ok_strong
    # the same push, the base reacting 40 ms later: a larger tilt (or a fall)
    ok_late, psi_late = bound.trial(robot, "behind", 0.05, 300.0, 0.04, 2.5)
    assert psi_late > psi_weak or not ok_late
