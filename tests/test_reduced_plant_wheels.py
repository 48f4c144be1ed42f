"""The reduced plant's wheels as a velocity loop (``base_drive: wheel_loop``) against closed forms.

Three wheels down, the upper body held (ideal joints, no command): the whole robot (mass M) is moved by
the wheels' forces f_i along their rolling directions r_i (the link table's) and the pushes. Closed forms:

* the loop's response to the slew-limited set-point, against the linear system
  ``M v̇ = K (k_p (v_sp − v) + k_i ∫(v_sp − v))``, ``K = Σ r_i r_iᵀ`` (scipy's ``lsim``, exact for the
  piecewise-linear ramp);
* a push the wheels cannot hold: the two front wheels slipping at μ N_i, N_i from the CoP of the
  accelerating robot (moments about the ground written here), ``a = (F − μ Σ |r_ix| N_i) / M``;
* the same push with the motor saturating first: ``a = (F − Σ |r_ix| τ_max / r) / M``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from toolbox.model.kinematics import DEFAULT_LINKS_PATH, base_geometry, load_link_table
from toolbox.model.robot import Robot
from toolbox.plants import Command, Push, ReducedPlant, ReducedPlantConfig


def _rolling(robot) -> tuple[list[np.ndarray], float]:
    geo = base_geometry(load_link_table(DEFAULT_LINKS_PATH), "StandInit")
    return [np.asarray(geo.rolling_directions[w], float) for w in robot.wheel_positions], geo.wheel_radius


def test_wheel_loop_step_response_is_its_transfer_function(robot_config):
    # a gentle set-point slew (0.5 m/s²: the CoP stays near the centre, every wheel loaded) and the caps far
    data = robot_config.model_dump()
    data["limits"]["base_acceleration"] = 0.5
    robot = Robot(type(robot_config).model_validate(data))
    cfg = ReducedPlantConfig(base_drive="wheel_loop", friction=10.0, wheel_torque_limit=1000.0)
    plant = ReducedPlant(robot, cfg)
    M = robot.params.total_mass
    kp, ki = cfg.wheel_velocity_gain, cfg.wheel_position_gain
    rolls, _ = _rolling(robot)
    K = sum(np.outer(r, r) for r in rolls)
    v_cmd = np.array([0.08, 0.03])  # m/s
    a_max = robot.limits.base_acceleration
    dt, n = 0.01, 100
    plant.reset()
    times, speeds = [0.0], [np.zeros(2)]
    for _ in range(n):
        s = plant.step(Command(base_velocity=v_cmd), dt, [])
        assert s.tilt_axis is None
        times.append(s.t)
        speeds.append(s.b[:, 1].copy())
    t = np.array(times)
    v_sp = np.zeros((len(t), 2))
    for k in range(2):
        v_sp[:, k] = np.sign(v_cmd[k]) * np.minimum(a_max * t, abs(v_cmd[k]))
    # state (v, e = ∫(v_sp − v)): v̇ = K (kp (v_sp − v) + ki e) / M, ė = v_sp − v
    A = np.block([[-kp * K / M, ki * K / M], [-np.eye(2), np.zeros((2, 2))]])
    B = np.vstack([kp * K / M, np.eye(2)])
    C = np.hstack([np.eye(2), np.zeros((2, 2))])
    fine = np.linspace(0.0, t[-1], 100001)  # 10 µs: the ramp's corners within 5 µs of a sample
    u = np.column_stack([np.sign(v_cmd[k]) * np.minimum(a_max * fine, abs(v_cmd[k])) for k in range(2)])
    _, y, _ = signal.lsim((A, B, C, np.zeros((2, 2))), u, fine)
    expected = np.column_stack([np.interp(t, fine, y[:, k]) for k in range(2)])
    assert np.max(np.abs(np.array(speeds) - expected)) < 2e-5 * np.max(np.abs(v_cmd))
    assert np.max(np.abs(np.array(speeds)[-1] - v_cmd)) < 0.02 * np.max(np.abs(v_cmd))  # it gets there


def _front_and_back(robot, rolls):
    """Indices of the two front wheels (rolling along ±x) and of the back one, and the wheels' x."""
    xs = [float(robot.wheel_positions[w][0]) for w in robot.wheel_positions]
    order = np.argsort(xs)
    back, front = order[0], list(order[1:])
    assert abs(rolls[back][0]) < 1e-5  # the back wheel rolls sideways: a forward slide leaves it alone
    return front, back, xs


def _pushed_plant(robot, F: float, height: float, **options) -> tuple[float, ReducedPlant]:
    plant = ReducedPlant(robot, ReducedPlantConfig(base_drive="wheel_loop", **options))
    plant.reset()
    push = Push(force=(F, 0.0, 0.0), height=height, start=0.0, duration=2.0)
    plant.step(Command(), 0.5, [push])
    v0 = plant.truth().b[0, 1]
    s = plant.step(Command(), 0.2, [push])
    assert s.tilt_axis is None and abs(s.b[1, 1]) < 1e-4  # three wheels, straight ahead
    return (s.b[0, 1] - v0) / 0.2, plant


def test_wheels_slip_at_mu_n_under_a_push(robot):
    mu, F, height = 0.1, 60.0, 0.2
    accel, plant = _pushed_plant(robot, F, height, friction=mu, wheel_torque_limit=1000.0)
    P = robot.params
    M, g = P.total_mass, P.g
    rolls, _ = _rolling(robot)
    front, back, xs = _front_and_back(robot, rolls)
    x_f, x_b = xs[front[0]], xs[back]
    assert abs(xs[front[1]] - x_f) < 1e-9
    rx = abs(rolls[front[0]][0])
    # CoP (x, from the base CoM): x_cop M g = F height − a (m_b l + m_c h);
    # the front wheels' load M g (x_cop − x_b) / (x_f − x_b)
    S = P.m_b * P.l + P.m_c * P.h
    k = mu * rx / (x_f - x_b)
    a = (F * (1 - k * height) + k * x_b * M * g) / (M - k * S)
    n_front = (F * height - a * S) / (x_f - x_b) - x_b * M * g / (x_f - x_b)
    assert accel == pytest.approx(a, rel=1e-6)
    assert a == pytest.approx((F - mu * rx * n_front) / M, rel=1e-12)
    assert sum(plant._diag[11 + i] for i in front) == pytest.approx(n_front, rel=1e-6)
    assert 0.0 < a < F / M  # it slides, held back by the grip


def test_wheels_saturate_at_the_motor_torque_under_a_push(robot):
    F, height, torque = 60.0, 0.2, 0.5
    accel, _ = _pushed_plant(robot, F, height, wheel_torque_limit=torque)
    rolls, radius = _rolling(robot)
    front, _, _ = _front_and_back(robot, rolls)
    cap = torque / radius
    a = (F - sum(abs(rolls[i][0]) for i in front) * cap) / robot.params.total_mass
    assert accel == pytest.approx(a, rel=1e-6)


def test_a_push_the_wheels_hold_moves_the_base_back_to_its_place(robot):
    plant = ReducedPlant(robot, ReducedPlantConfig(base_drive="wheel_loop"))
    plant.reset()
    push = Push(force=(40.0, 0.0, 0.0), height=0.2, start=0.0, duration=0.3)
    s = plant.step(Command(), 0.3, [push])
    assert s.b[0, 0] > 1e-3  # the loop yields: the base moved with the push
    s = plant.step(Command(), 3.0, [])
    assert abs(s.b[0, 0]) < 1e-3 and abs(s.b[0, 1]) < 1e-3  # the wheels' integral brings it back


def test_bad_wheel_options_are_one_line_errors():
    for field, value in (("friction", 0.0), ("wheel_torque_limit", -1.0), ("base_drive", "tank")):
        with pytest.raises(ValueError, match=field):
            ReducedPlantConfig(**{field: value})


def test_tilting_base_obeys_newton_with_the_wheel_forces(robot):
    """Tilting about the front edge under a push from behind (ideal model, ground-edge pivot): the
    CoMs' world accelerations (equation (3) written here, central differences of the plant's trajectory)
    satisfy ``m_b ẍ_b + m_c ẍ_c = Σ f_i r_ix + F``, f_i the wheels' reported forces."""
    P = robot.params
    F, z = 150.0, 0.9
    plant = ReducedPlant(robot, ReducedPlantConfig(base_drive="wheel_loop"))
    pushes = [Push(force=(F, 0.0, 0.0), height=z, start=0.0, duration=5.0)]
    plant.reset()
    plant.step(Command(), 0.08, pushes)
    h = 0.001
    states, forces = [plant.truth()], [plant._diag[14:17].copy()]
    for _ in range(2):
        states.append(plant.step(Command(), h, pushes))
        forces.append(plant._diag[14:17].copy())
    assert all(s.tilt_axis == "front" for s in states) and states[1].psi > 0.01
    d = robot.axis("front").d
    assert robot.axis("front").normal == pytest.approx((1.0, 0.0))

    def world_x(s, x_bar: float, z_bar: float) -> float:
        px = s.b[0, 0] + d
        return px + (x_bar - px) * math.cos(s.psi) + z_bar * math.sin(s.psi)

    xb = [world_x(s, s.b[0, 0], P.l) for s in states]
    xc = [world_x(s, s.c[0, 0], P.h) for s in states]
    acc = [(x[0] - 2 * x[1] + x[2]) / h**2 for x in (xb, xc)]
    rolls, _ = _rolling(robot)
    traction = sum(f * r[0] for f, r in zip(forces[1], rolls, strict=True))
    assert abs(traction) > 10.0  # the wheels hold the base back
    assert P.m_b * acc[0] + P.m_c * acc[1] == pytest.approx(traction + F, rel=2e-3, abs=0.2)
