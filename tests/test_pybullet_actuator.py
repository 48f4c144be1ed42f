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


# --- command.upper_body_source ---------------------------------------------------------------------

# The state the landing MPC started from 80 ms into a 280 N, 0.05 s side push on PyBullet (true state,
# paper.yaml): the push had bent the hips, the upper body was 0.3 m/s faster than the base sideways.
PUSHED_B = np.array([[0.004, 0.133, -0.487], [0.006, 0.18, -0.552]])
PUSHED_C = np.array([[-0.002, 0.176, -0.335], [0.015, 0.477, -0.911]])
PUSHED_PSI, PUSHED_YAW = [0.025, 0.674, -3.483], 0.0135


def test_landing_qp_is_infeasible_from_the_pushed_upper_body_and_feasible_from_the_commanded_one(
    robot, controller
):
    from toolbox.mpc.solve_mpc import build_mpc
    from toolbox.mpc.state import MpcState

    mpc = build_mpc(robot, controller, "landing", "left")
    measured = mpc.solve(MpcState(b=PUSHED_B, c=PUSHED_C, psi=PUSHED_PSI, yaw=PUSHED_YAW))
    # the upper body at the offset it was commanded to (here: where it stood before the push)
    commanded_c = PUSHED_B.copy()
    commanded_c[:, 0] += [-0.010, 0.0]
    mpc.reset()
    reference = mpc.solve(MpcState(b=PUSHED_B, c=commanded_c, psi=PUSHED_PSI, yaw=PUSHED_YAW))
    # c - b moves apart at 0.3 m/s along the edge, where the landing keeps the accelerations at zero: the
    # reach box cannot hold over the horizon, whatever the jerks
    assert measured.fallback != "none" and measured.violation > 0.05
    assert reference.fallback == "none" and reference.violation < 1e-6


def test_mpc_state_takes_the_reference_offset_with_upper_body_source_reference(robot, controller):
    from toolbox.control.controller import Controller
    from toolbox.plants.base import PlantState

    cfg = controller.model_copy(
        update={"command": controller.command.model_copy(update={"upper_body_source": "reference"})}
    )
    ctl = Controller(robot, cfg, mpcs={})
    ctl._b.x = np.array([[0.5, 0.2, 1.0], [0.1, -0.3, 0.5]])
    ctl._c.x = np.array([[0.45, 0.25, 0.0], [0.12, -0.2, 0.0]])
    measured = PlantState(0.0, PUSHED_B, PUSHED_C, 0.0, 0.0, None, 0.0, 0.0, 0.0)
    s = ctl._mpc_state(measured)
    np.testing.assert_allclose(s.b[:, :2], PUSHED_B[:, :2])  # the base stays measured
    np.testing.assert_allclose(s.c[:, :2], PUSHED_B[:, :2] + (ctl._c.x - ctl._b.x)[:, :2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(s.c[:, 2], ctl._c.x[:, 2])  # accelerations: the reference's, as before
    plain = Controller(robot, controller, mpcs={})
    plain._b.x, plain._c.x = ctl._b.x.copy(), ctl._c.x.copy()
    np.testing.assert_allclose(plain._mpc_state(measured).c[:, :2], PUSHED_C[:, :2])  # default: measured


@pytest.mark.slow
def test_side_push_on_pybullet_recovered_with_the_commanded_upper_body_only(robot):
    """300 N for 0.05 s from the side at 0.9 m: paper.yaml falls or does not recover on PyBullet,
    recovery_pybullet.yaml recovers, touching down within ψ̇_lim + 0.05 (about 1 min on a loaded machine)."""
    pytest.importorskip("pybullet")
    from toolbox.experiments.runner import run_scenario
    from toolbox.experiments.scenario import mpcs_for, parse_scenario

    def run(controller: str) -> dict:
        data = {
            "name": "side_300",
            "robot": str(ROOT / "configs/robots/pepper.yaml"),
            "controller": str(ROOT / "configs/controllers" / controller),
            "duration": 4.0,
            "pushes": [{"force": [0.0, 300.0, 0.0], "height": 0.9, "start": 0.2, "duration": 0.05}],
        }
        sc = parse_scenario(data, ROOT / "scenarios")
        return run_scenario(sc, backend="pybullet", mpcs=mpcs_for(sc)).summary

    paper, improved = run("paper.yaml"), run("recovery_pybullet.yaml")
    assert not paper["recovered"]
    assert improved["recovered"] and abs(improved["psi_dot_impact"]) <= 0.8 + 0.05
