"""The reduced-model plant: a fast, deterministic simulation of the two-mass robot of the paper.

Mechanics (written in :mod:`toolbox.model.equations` only, evaluated here through CasADi Functions built once
in the constructor):

* two point masses, the base CoM ``b`` (mass m_b, height l) and the upper-body CoM ``c`` (m_c, h),
  on a rigid base with three wheels (:attr:`Robot.wheel_positions`, base frame rotated by the yaw);
* **three wheels down**: the CoP from equation (1) with the moment of the pushes
  (:func:`~toolbox.model.equations.cop_general_with_push`); when it leaves the (unshrunk) support triangle
  across edge e the base lifts off and pivots about e;
* **two wheels down**: ψ̈ from (1) with the CoP on the axis and the exact rotation (3) of both masses
  and of the push line, vertical motion and pivot acceleration included
  (:func:`~toolbox.model.equations.tilt_dynamics_exact`). The edge is the line through its two wheels
  (:attr:`Robot.support_polygon`, whose distance to the base centre may differ from the config's
  rounded ``d`` by < 1 mm); motion along the axis keeps the bar motion, the tilt is about the axis.
  ``ReducedPlantConfig.model`` adds the rigid body's effects (:mod:`toolbox.model.rigid_tilt`): the
  bodies' rotational inertias, the pivot at the wheel axle line, or both ('rigid'); 'ideal' is the
  paper's two point masses about the ground edge;
* **touchdown**: when ψ comes back to 0 the impact is inelastic (ψ = ψ̇ = 0, three wheels again); the
  tilt rate just before it is recorded (:attr:`ReducedPlant.last_impact_rate`, :attr:`events`);
* **fall**: once ψ reaches :attr:`ReducedPlantConfig.fallen_angle` the robot is lying: the state is
  frozen (rates zero, no NaN) and ``fallen`` stays True.

Actuation (the actuator model of this plant, not mechanics): the wheels impose the base "bar" motion,
a velocity loop ``b̄̈ = clip((v_cmd − ḃ̄)/τ_b, ±a_max)`` per world axis (the set-point clipped to
±v_max per axis); the yaw follows the commanded yaw rate; the joints impose the upper-body offset
``o = c̄ − b̄`` (world), a first-order position loop ``ȯ = (o_ref − o)/τ_c`` toward the integral
``o_ref`` of the commanded upper-body velocity (``o_ref`` optionally clamped to the reach box of the
base frame, i.e. the joint limits). The actuators are ideal force sources: pushes do not move the
base or the upper body, they change the CoP and the tilt. With ``ReducedPlantConfig.upper_body_joints =
'effort_limited'`` the leg joints hold the offset only within their effort limits: beyond them the upper
body yields by δ (two more states, world, added to the offset) as a pendulum about the saturated joint
(:mod:`toolbox.model.joint_yield`, :meth:`ReducedPlant._yielding_mechanics`). With
``ReducedPlantConfig.base_drive = 'wheel_loop'`` the wheels do not impose the base motion: each runs the
PyBullet plant's PI velocity loop capped by its grip μ N_i and its motor, and the base acceleration
solves the whole robot's horizontal momentum under these forces, the pushes and the tilt
(:meth:`ReducedPlant._driven_mechanics`; three more states, the wheels' integrals).

Integration: classical RK4 with a fixed internal step (the push force is sampled at the start, middle
and end of each sub-step); lift-off is checked at the end of each sub-step, touchdown is located
inside the sub-step by cubic Hermite interpolation of ψ, which gives the impact rate to O(dt³).

Frames and units: world frame, z up, SI units (m, s, rad, N); the base frame has x forward, y left.
The reported ``b`` and ``c`` are the "bar" positions (ground motion of the base and the upper body
relative to it), as :mod:`toolbox.control.types` specifies.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

import casadi as ca
import numpy as np
from pydantic import Field, StrictBool, model_validator

from toolbox.exceptions import ConfigError
from toolbox.model.config import AXIS_NAMES
from toolbox.model.equations import (
    cop_general_with_push,
    point_acceleration,
    tilt_body_points,
    tilt_dynamics_exact,
)
from toolbox.model.joint_yield import (
    YIELD_JOINTS,
    JointYieldParameters,
    joint_torque_needed,
    joint_yield_parameters,
)
from toolbox.model.kinematics import base_geometry
from toolbox.model.link_table import DEFAULT_LINKS_PATH, load_link_table
from toolbox.model.rigid_tilt import (
    RigidBodyParameters,
    rigid_body_parameters,
    rigid_tilt_body_points,
    rigid_tilt_dynamics_exact,
)
from toolbox.model.robot import Robot
from toolbox.model.strict import FiniteFloat, StrictOptions
from toolbox.plants.base import Command, PlantState, Push
from toolbox.plants.pybullet.options import PybulletPlantConfig

# Layout of the integrator state x (world frame, SI).
_B, _V, _O, _OREF, _YAW, _PSI, _PSID = slice(0, 2), slice(2, 4), slice(4, 6), slice(6, 8), 8, 9, 10
_NX = 11
# With ``upper_body_joints: effort_limited``: the upper body's yield δ (world, m) and its rate after them.
_DELTA, _DELTAD = slice(11, 13), slice(13, 15)
_NX_YIELD = 15
# Layout of the command part of the parameters: v_cmd (2), yaw rate (1), upper-body velocity (2).
_NCMD = 5
# Layout of the diagnostics vector: b̄̈ (2), c̄̈ (2), ψ̈, CoP (2, world), vertical contact force, and how
# far the CoP is beyond each edge of the support triangle (3, in AXIS_NAMES order, m; > 0 outside).
_DIAG_BDD, _DIAG_CDD, _DIAG_PSIDD, _DIAG_COP, _DIAG_FZ = slice(0, 2), slice(2, 4), 4, slice(5, 7), 7
_DIAG_EXCESS = slice(8, 11)
_NDIAG = 11
# Layout of the sub-step parameters: command, then (F, G) at the start, middle and end, then dt; with
# ``base_drive: wheel_loop`` then the wheels' velocity set-point v_sp (world, 2) at the start, middle
# and end and the wheels' normal forces (3, N, robot wheel order) held over the sub-step.
_NPRM = _NCMD + 18 + 1
_NWHEEL_PRM = 9
# With ``base_drive: wheel_loop`` the diagnostics end with each wheel's normal force (3, N) and traction
# force along its rolling direction (3, N).
_DIAG_WHEEL_N, _DIAG_WHEEL_F = slice(_NDIAG, _NDIAG + 3), slice(_NDIAG + 3, _NDIAG + 6)


_PYBULLET = {
    name: PybulletPlantConfig.model_fields[name].default
    for name in (
        "wheel_velocity_gain",
        "wheel_position_gain",
        "wheel_torque_limit",
        "wheel_velocity_limit",
        "friction",
    )
}
"""The PyBullet plant's wheel parameters: the defaults of ``base_drive: wheel_loop``."""

MAX_SLOPE_ANGLE = math.radians(20.0)
"""The steepest ground plane a plant takes, rad (20°)."""


class ReducedPlantConfig(StrictOptions):
    """Options of the reduced-model plant (SI units).

    Attributes:
        base_velocity_time_constant: τ_b of the wheels' velocity loop, s, in (0, 1].
        upper_body_time_constant: τ_c of the joints' position loop of the upper-body offset, s, in (0, 1].
        internal_step: fixed RK4 sub-step, s, in (0, min(0.01, τ_min/2)] with τ_min the smaller time
            constant (stability and accuracy of the stiff actuator loops).
        fallen_angle: tilt angle at which the robot is declared fallen (lying), rad, in (0, π/2].
        clamp_upper_body_to_reach: True to clamp the upper-body offset set-point to the reach box
            ``robot.limits.upper_body_reach`` of the base frame (the joint limits).
        clamp_base_velocity: True to clamp the base velocity set-point to ±``robot.limits.base_velocity``
            per world axis (the wheel motors' speed).
        slope_angle: angle α of the ground plane to the horizontal, rad, in [0, MAX_SLOPE_ANGLE]. The
            plant's frame is the slope's (z along its normal): gravity has the normal part g cos α and
            the part g sin α down the slope, applied as a constant force M g sin α at the robot's CoM
            height (the two CoMs lie on the robot's axis at rest; the upper-body offset moves the
            upper body's part by at most the reach, a second-order effect). Not part of the reported
            ``push_force``.
        slope_direction: direction of steepest descent in the slope frame, rad from +x toward +y.
        model: the mechanics of the tilt (two wheels down), from :mod:`toolbox.model.rigid_tilt`:

            * ``'ideal'`` (default): the paper's two point masses tilting about the ground edge
              (:func:`~toolbox.model.equations.tilt_dynamics_exact`), no rotational inertia;
            * ``'inertia'``: plus the bodies' rotational inertias about their CoMs, about each tilt
              axis direction, from the link table in the standing posture
              (:func:`~toolbox.model.rigid_tilt.rigid_body_parameters`; ``L̇ = (I_b + I_c) ψ̈ t``);
            * ``'axle'``: the pivot at the wheel axle line (height r, the wheel radius of the link table)
              instead of the ground edge, no inertia;
            * ``'rigid'``: both, the PyBullet body's tilt
              (:func:`~toolbox.model.rigid_tilt.rigid_tilt_dynamics_exact`).

            With the axle pivot the body rotates about the line through the two grounded wheels'
            centres, at height r above the edge: the reported ψ is that rotation (the base's angle to
            the ground, as the PyBullet plant's truth measures it), the reported bar positions are
            those of the unrotated body (``b̄`` = the axle line's horizontal position minus d n, d the
            edge's distance; ``c̄ = b̄ + offset``), pushes act on the body's line through the base CoM
            at their bar height, rotated with the body about the axle, the CoP lies on the ground
            below the axle line, and touchdown is ψ = 0 (the third spherical wheel's centre back at
            height r, i.e. on the ground). Three wheels down nothing changes (no rotation). The
            inertias need the link table to be the robot's (``ConfigError`` otherwise, e.g. with
            robot overrides of the masses).
        upper_body_joints: how the leg joints hold the upper-body offset (:mod:`toolbox.model.joint_yield`):

            * ``'ideal'`` (default): the offset is imposed whatever the push (today's plant);
            * ``'effort_limited'``: imposed only while the torque each joint of ``yield_joints`` needs
              stays within its effort limit (the link table's, times ``joint_effort_scale``); beyond it
              that joint is free with its torque at the limit and the upper body swings on the base as a
              pendulum about it (a yield δ of the upper body's bar position, forward for the pitch
              joints, sideways for HipRoll), the joint's position loop (time constant
              ``upper_body_time_constant``) bringing δ back to 0 within the limit. Every push then acts on
              the upper body (the PyBullet plant pushes the torso), and the upper body's rotational
              inertia about its CoM (link table) is the pendulum's. Needs the link table to be the
              robot's for the inertia.
        joint_effort_scale: factor on the link table's effort limits with ``'effort_limited'``, in
            (0, 1000] (the PyBullet plant's option of the same name).
        yield_joints: the joints that may yield, among HipPitch, KneePitch (forward) and HipRoll (left);
            along a direction with several, the one of the largest |τ| / τ_max yields.
        base_drive: how the wheels move the base:

            * ``'ideal'`` (default): the base bar motion is imposed, ``b̄̈ = clip((v_cmd − ḃ̄)/τ_b, ±a_max)``
              whatever the push (today's plant);
            * ``'wheel_loop'``: the wheels as the PyBullet plant drives them
              (:mod:`toolbox.plants.pybullet.wheels`): the base is a mass moved by the wheels' ground
              forces, the pushes and the tilt reaction (the whole robot's horizontal momentum
              ``m_b a_b + m_c a_c = Σ f_i r_i + F``, solved with ψ̈ and the joints' yield). Each wheel i
              (rolling direction r_i of the link table, world) runs a PI velocity loop on the rolling
              speed of its contact point (``ḃ̄ − r ψ̇ n`` with the axle pivot), ``f_i = k_p e_i +
              k_i ∫e_i``, ``e_i = r_i · v_sp − speed_i`` (``|r_i · v_sp| ≤ wheel_velocity_limit · r``),
              capped by the grip ``friction · N_i`` (N_i the wheel's normal force from the CoP, held over
              a sub-step as PyBullet holds it over a physics step) and by the motor
              ``wheel_torque_limit / r``, anti-windup by back-calculation; the set-point ``v_sp`` slews
              to ``v_cmd`` at ±a_max per world axis (PyBullet's ``clamp_base_acceleration``). Three more
              states (the wheels' integrals, m). ``base_velocity_time_constant`` is then unused.
        wheel_velocity_gain: k_p, N/(m/s), in (0, 1e6] (default the PyBullet plant's).
        wheel_position_gain: k_i, N/m, in [0, 1e7] (default the PyBullet plant's).
        wheel_torque_limit: wheel motor torque, N·m, in (0, 1000] (default the PyBullet plant's): the force
            at the contact is capped at torque / r (r the link table's wheel radius).
        wheel_velocity_limit: wheel speed, rad/s, in (0, 1000] (default the PyBullet plant's).
        friction: μ of the wheels' grip, |f_i| ≤ μ N_i, in (0, 10] (default the PyBullet plant's).
    """

    base_velocity_time_constant: FiniteFloat = Field(default=0.02, gt=0.0, le=1.0)
    upper_body_time_constant: FiniteFloat = Field(default=0.01, gt=0.0, le=1.0)
    internal_step: FiniteFloat = Field(default=0.001, gt=0.0)
    fallen_angle: FiniteFloat = Field(default=math.pi / 2 - 0.05, gt=0.0, le=math.pi / 2)
    clamp_upper_body_to_reach: StrictBool = True
    clamp_base_velocity: StrictBool = True
    slope_angle: FiniteFloat = Field(default=0.0, ge=0.0, le=MAX_SLOPE_ANGLE)
    slope_direction: FiniteFloat = Field(default=0.0, ge=-2 * math.pi, le=2 * math.pi)
    model: Literal["ideal", "inertia", "axle", "rigid"] = "ideal"
    upper_body_joints: Literal["ideal", "effort_limited"] = "ideal"
    joint_effort_scale: FiniteFloat = Field(default=1.0, gt=0.0, le=1000.0)
    yield_joints: tuple[Literal["HipPitch", "KneePitch", "HipRoll"], ...] = Field(
        default=("HipPitch", "KneePitch", "HipRoll"), min_length=1
    )
    base_drive: Literal["ideal", "wheel_loop"] = "ideal"
    wheel_velocity_gain: FiniteFloat = Field(default=_PYBULLET["wheel_velocity_gain"], gt=0.0, le=1e6)
    wheel_position_gain: FiniteFloat = Field(default=_PYBULLET["wheel_position_gain"], ge=0.0, le=1e7)
    wheel_torque_limit: FiniteFloat = Field(default=_PYBULLET["wheel_torque_limit"], gt=0.0, le=1000.0)
    wheel_velocity_limit: FiniteFloat = Field(default=_PYBULLET["wheel_velocity_limit"], gt=0.0, le=1000.0)
    friction: FiniteFloat = Field(default=_PYBULLET["friction"], gt=0.0, le=10.0)

    @property
    def wheel_loop(self) -> bool:
        """True if the wheels' velocity loop drives the base ('wheel_loop')."""
        return self.base_drive == "wheel_loop"

    @property
    def joints_yield(self) -> bool:
        """True if the leg joints may yield ('effort_limited')."""
        return self.upper_body_joints == "effort_limited"

    @property
    def body_inertia(self) -> bool:
        """True if the bodies' rotational inertias are modelled ('inertia' or 'rigid')."""
        return self.model in ("inertia", "rigid")

    @property
    def axle_pivot(self) -> bool:
        """True if the tilt pivot is the wheel axle line ('axle' or 'rigid')."""
        return self.model in ("axle", "rigid")

    @model_validator(mode="after")
    def _internal_step_resolves_the_loops(self) -> ReducedPlantConfig:
        step_max = min(0.01, 0.5 * min(self.base_velocity_time_constant, self.upper_body_time_constant))
        if len(set(self.yield_joints)) != len(self.yield_joints):
            raise ValueError(
                f"yield_joints must be distinct names among {sorted(YIELD_JOINTS)}, got {self.yield_joints!r}"
            )
        if not self.internal_step <= step_max:
            raise ValueError(
                f"internal_step must be in (0, {step_max:g}] s (at most 0.01 s and half the smaller time "
                f"constant), got {self.internal_step!r}"
            )
        return self


@dataclass(frozen=True)
class ContactEvent:
    """A change of contact recorded by the plant.

    Attributes:
        t: time of the event, s (touchdown: interpolated inside the sub-step).
        kind: 'liftoff' (three wheels → two), 'touchdown' (two → three) or 'fall'.
        axis: the tilt axis concerned.
        psi_dot: tilt rate at the event, rad/s (touchdown: just before the impact, ≤ 0).
    """

    t: float
    kind: Literal["liftoff", "touchdown", "fall"]
    axis: str
    psi_dot: float


@dataclass
class _Pushes:
    """Total force (N) and first height moment Σ z_i F_i (N·m) of the active pushes at one time."""

    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    height_moment: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @staticmethod
    def at(pushes: list[Push], t: float) -> _Pushes:
        total = _Pushes()
        for push in pushes:
            f = push.force_at(t)
            total.force += f
            total.height_moment += push.height * f
        return total


class _InPlaceFunction:
    """A CasADi Function of column-vector inputs evaluated in place on preallocated numpy arrays.

    Uses CasADi's zero-copy buffers (``Function.buffer``, CasADi ≥ 3.6) when available: about 1 µs of
    overhead per call instead of ~50 µs for the numpy → DM conversions of a plain call.
    """

    def __init__(self, function: ca.Function):
        self.function = function
        self.inputs = [np.zeros(function.size1_in(i)) for i in range(function.n_in())]
        self.output = np.zeros(function.size1_out(0))
        try:
            buffer, trigger = function.buffer()
        except AttributeError:  # older CasADi: plain call
            self._buffer, self._trigger = None, self._plain_call
        else:
            for i, array in enumerate(self.inputs):
                buffer.set_arg(i, memoryview(array))
            buffer.set_res(0, memoryview(self.output))
            self._buffer, self._trigger = buffer, trigger  # the buffer must stay alive

    def _plain_call(self) -> None:
        self.output[:] = self.function(*self.inputs).full().ravel()

    def __call__(self, *args: np.ndarray) -> np.ndarray:
        """Copy ``args`` into the input arrays, evaluate, return the output array (overwritten next call)."""
        for array, value in zip(self.inputs, args, strict=True):
            array[:] = value
        self._trigger()
        return self.output


def _hermite_crossing(psi0: float, rate0: float, psi1: float, rate1: float, dt: float) -> tuple[float, float]:
    """First zero of the cubic Hermite interpolant of ψ on a sub-step and the rate there.

    Returns ``(fraction of the sub-step in [0, 1], ψ̇ at the crossing, rad/s)``; assumes ψ0 ≥ 0 > ψ1.
    """
    if psi0 <= 0.0:
        return 0.0, min(rate0, 0.0)

    def value(s: float) -> float:
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        return h00 * psi0 + h10 * dt * rate0 + h01 * psi1 + h11 * dt * rate1

    lo, hi = 0.0, 1.0
    # the interpolant may dip below zero before s = 1: find the first sign change on a grid, then bisect
    for k in range(1, 9):
        if value(k / 8) < 0.0:
            lo, hi = (k - 1) / 8, k / 8
            break
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if value(mid) > 0.0 else (lo, mid)
    s = 0.5 * (lo + hi)
    d00, d10 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1
    d01, d11 = -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    rate = (d00 * psi0 + d01 * psi1) / dt + d10 * rate0 + d11 * rate1
    return s, min(rate, 0.0)


_FUNCTIONS: dict[tuple[str, str], tuple[dict, dict]] = {}
"""The plant's CasADi Functions by (robot config, plant options) content, so that the many runs of a
campaign in one process build them once (~0.5 s each); at most ``_FUNCTIONS_KEPT`` kept."""
_FUNCTIONS_KEPT = 8


class ReducedPlant:
    """Reduced-model simulation backend (see the module docstring for the model).

    Args:
        robot: the robot (two-mass parameters, wheels, tilt axes, limits).
        config: plant options; defaults to ``ReducedPlantConfig()``.

    Attributes:
        name: 'reduced'.
        last_impact_rate: tilt rate just before the last touchdown, rad/s (≤ 0), None before any.
        events: every lift-off, touchdown and fall since the last reset, in time order.
        contact_normal_force: vertical contact force at the current time, N (the model assumes > 0).
    """

    name = "reduced"

    def __init__(self, robot: Robot, config: ReducedPlantConfig | None = None):
        self.robot = robot
        self.config = config if config is not None else ReducedPlantConfig()
        alpha, beta = self.config.slope_angle, self.config.slope_direction
        g = robot.params.g
        self._params = dataclasses.replace(robot.params, g=g * math.cos(alpha))  # the normal part
        P = robot.params
        z_com = (P.m_b * P.l + P.m_c * P.h) / P.total_mass
        downhill = np.array([math.cos(beta), math.sin(beta), 0.0])
        self._slope_force = P.total_mass * g * math.sin(alpha) * downhill  # N, slope frame
        self._slope_height_moment = z_com * self._slope_force
        nx = _NX_YIELD if self.config.joints_yield else _NX
        self._nx = nx + (3 if self.config.wheel_loop else 0)
        self._iw = slice(nx, nx + 3)  # the wheels' integrals with 'wheel_loop'
        self._nprm = _NPRM + (_NWHEEL_PRM if self.config.wheel_loop else 0)
        self._ndiag = _NDIAG + (6 if self.config.wheel_loop else 0)
        if self.config.wheel_loop:
            self._wheel_names = list(robot.wheel_positions)
            self._rolling, self._wheel_radius = self._wheel_geometry()
        key = (robot.config.model_dump_json(), self.config.model_dump_json())
        if key not in _FUNCTIONS:  # pure Functions of the robot and the options: built once a process
            if len(_FUNCTIONS) >= _FUNCTIONS_KEPT:
                _FUNCTIONS.pop(next(iter(_FUNCTIONS)))
            _FUNCTIONS[key] = self._build_functions()
        steps, diags = _FUNCTIONS[key]
        self._steppers = {mode: _InPlaceFunction(f) for mode, f in steps.items()}
        self._diagnosers = {mode: _InPlaceFunction(f) for mode, f in diags.items()}
        self.last_impact_rate: float | None = None
        self.events: list[ContactEvent] = []
        self.contact_normal_force = 0.0
        self.reset()

    def rigid_body_parameters(self, axis: str) -> RigidBodyParameters:
        """The pivot height (m) and the bodies' inertias (kg·m²) the plant's tilt about ``axis`` uses:
        zero for the effects :attr:`ReducedPlantConfig.model` leaves out.

        Raises:
            ConfigError: if an inertia or the axle is modelled and the link table is not the robot's.
        """
        cfg = self.config
        if cfg.model == "ideal":
            return RigidBodyParameters(0.0, 0.0, 0.0)
        full = rigid_body_parameters(self.robot, axis)
        return RigidBodyParameters(
            pivot_height=full.pivot_height if cfg.axle_pivot else 0.0,
            inertia_base=full.inertia_base if cfg.body_inertia else 0.0,
            inertia_upper=full.inertia_upper if cfg.body_inertia else 0.0,
        )

    def _tilt_dynamics(self, axis: str, d_edge: float, q, q_dot, q_dd, F, G):
        """``(ψ̈, CoP, vertical contact force)`` tilting about ``axis`` (edge at ``d_edge`` m): the
        two-mass :func:`tilt_dynamics_exact` for model 'ideal', else :func:`rigid_tilt_dynamics_exact`
        with :meth:`rigid_body_parameters`."""
        if self.config.model == "ideal":
            return tilt_dynamics_exact(self._params, d_edge, q, q_dot, q_dd, F, G)
        rigid = self.rigid_body_parameters(axis)
        return rigid_tilt_dynamics_exact(self._params, d_edge, rigid, q, q_dot, q_dd, F, G)

    def _tilt_body_points(self, axis: str, d_edge: float, qs):
        """``(b, c, line foot, line direction)`` of the tilting body about ``axis`` for the coordinates
        ``qs``: :func:`tilt_body_points` for model 'ideal', else :func:`rigid_tilt_body_points`."""
        if self.config.model == "ideal":
            return tilt_body_points(self._params, d_edge, qs)
        return rigid_tilt_body_points(self._params, d_edge, self.rigid_body_parameters(axis), qs)

    # ------------------------------------------------------------------------------------------
    # CasADi functions (built once)
    # ------------------------------------------------------------------------------------------

    def _build_functions(self) -> tuple[dict[str | None, ca.Function], dict[str | None, ca.Function]]:
        """One RK4 sub-step Function and one diagnostics Function per contact mode.

        Modes: None (three wheels) and each tilt axis. ``step(x, prm) -> [x_next; diag(x_next)]`` with
        ``prm = [command (5); F0, G0, F_mid, G_mid, F1, G1 (3 each); dt]`` (the diagnostics at the end
        use F1, G1); ``diag(x, [command (5); F; G]) -> diag`` (see the ``_DIAG_*`` layout).
        """
        P = self._params  # the robot's, with gravity's normal part on a slope
        cfg = self.config
        limits = self.robot.limits
        tau_b, tau_c = cfg.base_velocity_time_constant, cfg.upper_body_time_constant
        a_max, v_max = limits.base_acceleration, limits.base_velocity
        reach_x, reach_y = limits.upper_body_reach
        poly = self.robot.support_polygon

        x = ca.SX.sym("x", self._nx)
        cmd = ca.SX.sym("cmd", _NCMD)
        F, G = ca.SX.sym("F", 3), ca.SX.sym("G", 3)
        W = ca.SX.sym("W", 5 if cfg.wheel_loop else 0)  # v_sp (2), the wheels' normal forces (3)

        v_cmd, yaw_rate, ub_vel = cmd[0:2], cmd[2], cmd[3:5]
        if cfg.clamp_base_velocity:
            v_cmd = ca.fmin(ca.fmax(v_cmd, -v_max), v_max)

        # actuator model: wheels' velocity loop (base) and joints' position loop (upper-body offset)
        b_bar, v, offset, offset_ref = x[_B], x[_V], x[_O], x[_OREF]
        yaw, psi, psi_dot = x[_YAW], x[_PSI], x[_PSID]
        cy, sy = ca.cos(yaw), ca.sin(yaw)
        b_dd = ca.fmin(ca.fmax((v_cmd - v) / tau_b, -a_max), a_max)
        if cfg.clamp_upper_body_to_reach:
            # at a joint limit the set-point stops moving outward (base frame components)
            ref_fwd, ref_left = (
                cy * offset_ref[0] + sy * offset_ref[1],
                -sy * offset_ref[0] + cy * offset_ref[1],
            )
            u_fwd, u_left = cy * ub_vel[0] + sy * ub_vel[1], -sy * ub_vel[0] + cy * ub_vel[1]

            def stop_at_limit(ref: ca.SX, rate: ca.SX, reach: float) -> ca.SX:
                blocked = ca.logic_or(
                    ca.logic_and(ref >= reach, rate > 0), ca.logic_and(ref <= -reach, rate < 0)
                )
                return ca.if_else(blocked, 0, rate)

            u_fwd, u_left = stop_at_limit(ref_fwd, u_fwd, reach_x), stop_at_limit(ref_left, u_left, reach_y)
            ub_vel = ca.vertcat(cy * u_fwd - sy * u_left, sy * u_fwd + cy * u_left)
        offset_dot = (offset_ref - offset) / tau_c
        offset_dd = (ub_vel - offset_dot) / tau_c
        c_dd = b_dd + offset_dd

        step_functions: dict[str | None, ca.Function] = {}
        diag_functions: dict[str | None, ca.Function] = {}
        b_dd_loop = b_dd
        for axis in (None, *AXIS_NAMES):
            b_dd = b_dd_loop
            if cfg.wheel_loop:  # the wheels' loop forces; b̄̈ is solved with ψ̈ from the momentum
                wheel_force, wheel_f, wheel_speed_err = self._wheel_forces(axis, x, W)
            if cfg.joints_yield:  # the joints may yield: the upper body's yield δ is solved with ψ̈
                psi_dd, cop, normal_force, yield_dd, b_dd = self._yielding_mechanics(
                    axis,
                    x,
                    None if cfg.wheel_loop else b_dd,
                    offset_dd,
                    yaw_rate,
                    F,
                    G,
                    wheel_force if cfg.wheel_loop else None,
                )
                c_dd = b_dd + offset_dd + yield_dd
            elif cfg.wheel_loop:
                b_dd, psi_dd, cop, normal_force = self._driven_mechanics(
                    axis, x, offset_dd, yaw_rate, F, G, wheel_force
                )
                c_dd = b_dd + offset_dd
            elif axis is None:  # three wheels: constant heights, CoP anywhere on the ground
                cop = cop_general_with_push(
                    P,
                    ca.vertcat(b_bar, P.l),
                    ca.vertcat(b_bar + offset, P.h),
                    ca.vertcat(b_dd, 0),
                    ca.vertcat(c_dd, 0),
                    ca.DM.zeros(3),
                    ca.vertcat(b_bar, 0),
                    ca.DM([0, 0, 1]),
                    F,
                    G,
                )
                psi_dd = ca.SX(0)
                normal_force = P.total_mass * P.g - F[2]
            else:  # two wheels: exact tilt about the edge
                geom = self.robot.axis(axis)
                q = ca.vertcat(b_bar, offset, yaw + geom.normal_angle, psi)
                q_dot = ca.vertcat(v, offset_dot, yaw_rate, psi_dot)
                q_dd = ca.vertcat(b_dd, offset_dd, 0)
                # the pivot is the true edge of the wheel triangle (the polygon offset), not the config's
                # rounded d: lift-off and pivot then use the same geometry
                d_edge = float(poly.offsets[AXIS_NAMES.index(axis)])
                psi_dd, cop, normal_force = self._tilt_dynamics(axis, d_edge, q, q_dot, q_dd, F, G)
            rel = cop - b_bar
            cop_base = ca.vertcat(cy * rel[0] + sy * rel[1], -sy * rel[0] + cy * rel[1])
            excess = ca.mtimes(ca.DM(poly.normals), cop_base) - ca.DM(poly.offsets)
            x_dot = ca.vertcat(v, b_dd, offset_dot, ub_vel, yaw_rate, psi_dot, psi_dd)
            if cfg.joints_yield:
                x_dot = ca.vertcat(x_dot, x[_DELTAD], yield_dd)
            diag = ca.vertcat(b_dd, c_dd, psi_dd, cop, normal_force, excess)
            if cfg.wheel_loop:
                # a wheel off the ground (tilting) keeps its integral (PyBullet freezes it)
                lifted = set() if axis is None else set(self._wheel_names) - set(self.robot.axis(axis).wheels)
                integral_dot = ca.vertcat(
                    *(0 if w in lifted else wheel_speed_err[i] for i, w in enumerate(self._wheel_names))
                )
                x_dot = ca.vertcat(x_dot, integral_dot)
                diag = ca.vertcat(diag, self._wheel_normal_forces(axis, cop_base, normal_force), wheel_f)
            rhs = ca.Function(f"rhs_{axis}", [x, cmd, F, G, W], [x_dot, diag])

            nprm = self._nprm
            xs, prm = ca.SX.sym("xs", self._nx), ca.SX.sym("prm", nprm)
            c_s = prm[0:_NCMD]
            F0, G0, Fm, Gm, F1, G1 = (prm[_NCMD + 3 * k : _NCMD + 3 * k + 3] for k in range(6))
            dt = prm[_NPRM - 1]
            if cfg.wheel_loop:
                n_w = prm[_NPRM + 6 : _NPRM + 9]
                W0, Wm, W1 = (ca.vertcat(prm[_NPRM + 2 * k : _NPRM + 2 * k + 2], n_w) for k in range(3))
            else:
                W0 = Wm = W1 = ca.SX(0, 1)
            k1 = rhs(xs, c_s, F0, G0, W0)[0]
            k2 = rhs(xs + 0.5 * dt * k1, c_s, Fm, Gm, Wm)[0]
            k3 = rhs(xs + 0.5 * dt * k2, c_s, Fm, Gm, Wm)[0]
            k4 = rhs(xs + dt * k3, c_s, F1, G1, W1)[0]
            x_next = xs + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            if cfg.wheel_loop:
                x_next = self._wheel_anti_windup(axis, x_next, W1)
            if cfg.clamp_upper_body_to_reach:
                # joint limits: the offset set-point stays in the reach box of the base frame
                cn, sn = ca.cos(x_next[_YAW]), ca.sin(x_next[_YAW])
                ref = x_next[_OREF]
                fwd = ca.fmin(ca.fmax(cn * ref[0] + sn * ref[1], -reach_x), reach_x)
                left = ca.fmin(ca.fmax(-sn * ref[0] + cn * ref[1], -reach_y), reach_y)
                x_next = ca.vertcat(x_next[0:6], cn * fwd - sn * left, sn * fwd + cn * left, x_next[8:])
            diag_next = rhs(x_next, c_s, F1, G1, W1)[1]
            step_out = _cse(ca.vertcat(x_next, diag_next))
            step_functions[axis] = ca.Function(f"step_{axis}", [xs, prm], [step_out])
            pd = ca.SX.sym("pd", _NCMD + 6 + W.numel())
            diag_out = _cse(
                rhs(xs, pd[0:_NCMD], pd[_NCMD : _NCMD + 3], pd[_NCMD + 3 : _NCMD + 6], pd[_NCMD + 6 :])[1]
            )
            diag_functions[axis] = ca.Function(f"diag_{axis}", [xs, pd], [diag_out])
        return step_functions, diag_functions

    # ------------------------------------------------------------------------------------------
    # The wheels' velocity loop ('base_drive: wheel_loop')
    # ------------------------------------------------------------------------------------------

    def _wheel_geometry(self) -> tuple[dict[str, np.ndarray], float]:
        """Each wheel's rolling direction (base frame, unit, 2) and the wheel radius (m), from the link
        table as the PyBullet plant takes them.

        Raises:
            ConfigError: if the robot's wheels are not the link table's.
        """
        geo = base_geometry(load_link_table(DEFAULT_LINKS_PATH), "StandInit")
        if set(geo.rolling_directions) != set(self._wheel_names):
            raise ConfigError(
                f"base_drive: wheel_loop needs the link table's wheels {sorted(geo.rolling_directions)}, "
                f"the robot has {sorted(self._wheel_names)}"
            )
        rolling = {w: np.asarray(geo.rolling_directions[w], float) for w in self._wheel_names}
        return rolling, float(geo.wheel_radius)

    def _wheel_forces(self, axis: str | None, x: ca.SX, W: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """The wheels' ground force on the base (world, 2, N), each wheel's force along its rolling
        direction (3, N) and each wheel's speed error e_i (3, m/s), for the state x and
        ``W = [v_sp (2); N_i (3)]``.

        The speed of wheel i is that of its contact point along r_i: ``ḃ̄`` three wheels down; tilting
        with the axle pivot the body turns about the axle line at height r, so the contact point below
        it moves by ``−r ψ̇ n`` (n the edge's outward normal); about the ground edge it does not move.
        The yaw rate's part cancels in e_i (the plant's yaw rate is the commanded one).
        """
        cfg = self.config
        v, yaw, psi_dot = x[_V], x[_YAW], x[_PSID]
        v_sp, n_wheel = W[0:2], W[2:5]
        cy, sy = ca.cos(yaw), ca.sin(yaw)
        speed_point = v
        if axis is not None and cfg.axle_pivot:
            theta = yaw + self.robot.axis(axis).normal_angle
            speed_point = v - self._wheel_radius * psi_dot * ca.vertcat(ca.cos(theta), ca.sin(theta))
        s_max = cfg.wheel_velocity_limit * self._wheel_radius
        cap_motor = cfg.wheel_torque_limit / self._wheel_radius
        kp, ki = cfg.wheel_velocity_gain, cfg.wheel_position_gain
        total, forces, errors = ca.SX.zeros(2), [], []
        for i, name in enumerate(self._wheel_names):
            rb = self._rolling[name]
            r = ca.vertcat(cy * rb[0] - sy * rb[1], sy * rb[0] + cy * rb[1])
            setpoint = ca.fmin(ca.fmax(ca.dot(r, v_sp), -s_max), s_max)
            err = setpoint - ca.dot(r, speed_point)
            cap = ca.fmin(cfg.friction * ca.fmax(n_wheel[i], 0), cap_motor)
            f = ca.fmin(ca.fmax(kp * err + ki * x[self._iw][i], -cap), cap)
            total = total + f * r
            forces.append(f)
            errors.append(err)
        return total, ca.vertcat(*forces), ca.vertcat(*errors)

    def _wheel_anti_windup(self, axis: str | None, x_next: ca.SX, W: ca.SX) -> ca.SX:
        """Back-calculation anti-windup after a sub-step (the PyBullet plant's): a saturated wheel's
        integral is set so that its unsaturated force equals the cap, ``I = (±cap − k_p e)/k_i``."""
        cfg = self.config
        ki = cfg.wheel_position_gain
        if ki == 0.0:
            return x_next
        _, _, errors = self._wheel_forces(axis, x_next, W)
        cap_motor = cfg.wheel_torque_limit / self._wheel_radius
        kp = cfg.wheel_velocity_gain
        integrals = []
        for i in range(3):
            cap = ca.fmin(cfg.friction * ca.fmax(W[2 + i], 0), cap_motor)
            lo, hi = (-cap - kp * errors[i]) / ki, (cap - kp * errors[i]) / ki
            integrals.append(ca.fmin(ca.fmax(x_next[self._iw][i], lo), hi))
        # a wheel off the ground keeps its integral (no force, cap 0 would reset it)
        lifted = set() if axis is None else set(self._wheel_names) - set(self.robot.axis(axis).wheels)
        integrals = [
            x_next[self._iw][i] if w in lifted else integrals[i] for i, w in enumerate(self._wheel_names)
        ]
        return ca.vertcat(x_next[: self._iw.start], *integrals, x_next[self._iw.stop :])

    def _wheel_normal_forces(self, axis: str | None, cop_base: ca.SX, normal_force: ca.SX) -> ca.SX:
        """Each wheel's normal force (3, N, robot wheel order): the vertical contact force shared by the
        CoP's barycentric coordinates in the support triangle (three wheels) or along the edge's two
        wheels (tilting; the lifted wheel 0), each clipped to [0, 1]."""
        pos = [self.robot.wheel_positions[w] for w in self._wheel_names]
        if axis is None:
            (x1, y1), (x2, y2), (x3, y3) = pos
            det = (y2 - y3) * (x1 - x3) + (x3 - x2) * (y1 - y3)
            l1 = ((y2 - y3) * (cop_base[0] - x3) + (x3 - x2) * (cop_base[1] - y3)) / det
            l2 = ((y3 - y1) * (cop_base[0] - x3) + (x1 - x3) * (cop_base[1] - y3)) / det
            weights = [l1, l2, 1 - l1 - l2]
        else:
            w1, w2 = self.robot.axis(axis).wheels
            p1, p2 = self.robot.wheel_positions[w1], self.robot.wheel_positions[w2]
            seg = p2 - p1
            lam = ca.dot(cop_base - ca.DM(p1), ca.DM(seg)) / float(seg @ seg)
            share = {w1: 1 - lam, w2: lam}
            weights = [share.get(w, ca.SX(0)) for w in self._wheel_names]
        return ca.vertcat(*(ca.fmin(ca.fmax(wt, 0), 1) * normal_force for wt in weights))

    def _body_accelerations(
        self, axis: str, x: ca.SX, off: ca.SX, off_dot: ca.SX, yaw_rate: ca.SX, q_dd: ca.SX, psi_dd: ca.SX
    ) -> tuple[ca.SX, ca.SX]:
        """The world accelerations (3 each) of the base CoM and the upper-body CoM tilting about
        ``axis`` (the rotation (3), about the axle line with the axle pivot), for the offset ``off``,
        its rate and the accelerations ``q_dd`` (b̄̈, ö, θ̈) and ψ̈."""
        geom = self.robot.axis(axis)
        d_edge = float(self.robot.support_polygon.offsets[AXIS_NAMES.index(axis)])
        qs, qds, qdds = ca.SX.sym("q", 6), ca.SX.sym("qd", 6), ca.SX.sym("qdd", 6)
        b_s, c_s, _, _ = self._tilt_body_points(axis, d_edge, qs)
        acc = ca.Function(
            "body_accelerations",
            [qs, qds, qdds],
            [point_acceleration(b_s, qs, qds, qdds), point_acceleration(c_s, qs, qds, qdds)],
        )
        q = ca.vertcat(x[_B], off, x[_YAW] + geom.normal_angle, x[_PSI])
        return acc(q, ca.vertcat(x[_V], off_dot, yaw_rate, x[_PSID]), ca.vertcat(q_dd, psi_dd))

    def _driven_mechanics(
        self,
        axis: str | None,
        x: ca.SX,
        offset_dd: ca.SX,
        yaw_rate: ca.SX,
        F: ca.SX,
        G: ca.SX,
        wheel_force: ca.SX,
    ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """b̄̈ (world, 2), ψ̈, CoP and vertical contact force of one contact mode with the base moved by
        the wheels' force (joints holding the offset): the horizontal momentum
        ``m_b a_b + m_c a_c = f_wheels + F`` with the mode's mechanics, affine in b̄̈ (solved exactly)."""
        P, cfg = self._params, self.config
        b_bar, offset, offset_ref = x[_B], x[_O], x[_OREF]
        offset_dot = (offset_ref - offset) / cfg.upper_body_time_constant
        if axis is None:
            b_dd = (wheel_force + F[0:2] - P.m_c * offset_dd) / P.total_mass
            cop = cop_general_with_push(
                P,
                ca.vertcat(b_bar, P.l),
                ca.vertcat(b_bar + offset, P.h),
                ca.vertcat(b_dd, 0),
                ca.vertcat(b_dd + offset_dd, 0),
                ca.DM.zeros(3),
                ca.vertcat(b_bar, 0),
                ca.DM([0, 0, 1]),
                F,
                G,
            )
            return b_dd, ca.SX(0), cop, P.total_mass * P.g - F[2]
        geom = self.robot.axis(axis)
        d_edge = float(self.robot.support_polygon.offsets[AXIS_NAMES.index(axis)])
        w = ca.SX.sym("b_dd", 2)
        q = ca.vertcat(b_bar, offset, x[_YAW] + geom.normal_angle, x[_PSI])
        q_dot = ca.vertcat(x[_V], offset_dot, yaw_rate, x[_PSID])
        q_dd = ca.vertcat(w, offset_dd, 0)
        psi_dd, cop, normal_force = self._tilt_dynamics(axis, d_edge, q, q_dot, q_dd, F, G)
        a_b, a_c = self._body_accelerations(axis, x, offset, offset_dot, yaw_rate, q_dd, psi_dd)
        rows = P.m_b * a_b[0:2] + P.m_c * a_c[0:2] - wheel_force - F[0:2]
        b_dd = _solve_affine_2(rows, w)
        return b_dd, *(ca.substitute(e, w, b_dd) for e in (psi_dd, cop, normal_force))

    def joint_yield_parameters(self) -> JointYieldParameters:
        """The yielding joints (heights, effort limits) and the upper body's inertias the plant uses with
        ``upper_body_joints: effort_limited`` (:func:`~toolbox.model.joint_yield.joint_yield_parameters`).

        Raises:
            ConfigError: if the link table is not the robot's (its two-mass split differs, e.g. with robot
                overrides of the masses: the table's joint heights and inertia would not be this robot's).
        """
        rigid_body_parameters(self.robot, AXIS_NAMES[0])  # checks the table's two-mass split against ours
        return joint_yield_parameters(self.config.yield_joints, effort_scale=self.config.joint_effort_scale)

    def _yielding_mechanics(
        self,
        axis: str | None,
        x: ca.SX,
        b_dd: ca.SX | None,
        offset_dd: ca.SX,
        yaw_rate: ca.SX,
        F: ca.SX,
        G: ca.SX,
        wheel_force: ca.SX | None = None,
    ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
        """ψ̈, CoP, normal force, the yield acceleration δ̈ (world, 2) and b̄̈ (world, 2) of one contact
        mode with the joints' effort limits (:mod:`toolbox.model.joint_yield`).

        ``b_dd`` is the imposed base acceleration, or None with ``wheel_force`` (``base_drive:
        wheel_loop``): b̄̈ then solves the horizontal momentum ``m_b a_b + m_c a_c = f_wheels + F`` with
        δ̈ (affine in both once each direction's joint holds or yields; that choice is made with the
        base acceleration of the rigid robot on flat ground, ``(f_wheels + F − m_c (ö + δ̈_loop)) / M``).

        The mechanics (the mode's CoP and ψ̈ with the actual offset ``o + δ`` and its acceleration
        ``ö + δ̈``) is affine in δ̈. The joints' loop asks ``δ̈_loop = (−δ/τ_c − δ̇)/τ_c``; the torque each
        joint needs for it decides, per direction (forward, left), whether the joint of the largest
        |τ|/τ_max holds (δ̈ = δ̈_loop along it) or yields (its torque = ± τ_max); the two rows are
        solved for δ̈ (Cramer's rule on the 2×2 system).
        """
        P, cfg = self._params, self.config
        Y = self.joint_yield_parameters()
        tau_c = cfg.upper_body_time_constant
        b_bar, v, offset, offset_ref = x[_B], x[_V], x[_O], x[_OREF]
        yaw, psi, psi_dot = x[_YAW], x[_PSI], x[_PSID]
        delta, delta_dot = x[_DELTA], x[_DELTAD]
        offset_dot = (offset_ref - offset) / tau_c
        cy, sy = ca.cos(yaw), ca.sin(yaw)
        directions = {"forward": ca.vertcat(cy, sy), "left": ca.vertcat(-sy, cy)}
        # the pushes alone (the slope's part of gravity is in F, G at the whole CoM height)
        push_f, push_g = F - ca.DM(self._slope_force), G - ca.DM(self._slope_height_moment)
        upper_force = ca.DM(self._slope_force * P.m_c / P.total_mass)
        off, off_dot = offset + delta, offset_dot + delta_dot
        if axis is None:
            normal3 = tangent3 = None
        else:
            geom = self.robot.axis(axis)
            theta = yaw + geom.normal_angle
            d_edge = float(self.robot.support_polygon.offsets[AXIS_NAMES.index(axis)])
            normal3 = ca.vertcat(ca.cos(theta), ca.sin(theta), 0)
            tangent3 = ca.vertcat(-ca.sin(theta), ca.cos(theta), 0)
            qs, qds, qdds = ca.SX.sym("q", 6), ca.SX.sym("qd", 6), ca.SX.sym("qdd", 6)
            _, c_s, foot_s, dir_s = self._tilt_body_points(axis, d_edge, qs)
            kinematics = ca.Function(
                "upper_body_kinematics",
                [qs, qds, qdds],
                [c_s, point_acceleration(c_s, qs, qds, qdds), foot_s, dir_s],
            )
            q = ca.vertcat(b_bar, off, theta, psi)
            q_dot = ca.vertcat(v, off_dot, yaw_rate, psi_dot)

        def tilted(k: ca.SX) -> ca.SX:
            """A base-frame horizontal vector k after the tilt (the rotation (3) about the axis)."""
            if axis is None:
                return k
            kn = ca.dot(k, normal3)
            return ca.dot(k, tangent3) * tangent3 + kn * (
                ca.cos(psi) * normal3 - ca.sin(psi) * ca.DM([0, 0, 1])
            )

        def mechanics(u: ca.SX, levers: dict[str, ca.SX], bdd: ca.SX):
            """(ψ̈, CoP, normal force, {joint: torque needed}, horizontal momentum rate (world, 2, N)) for
            the yield acceleration u (world, 2), the pendulum lever L (m) of the yield along each
            direction and the base acceleration ``bdd`` (world, 2)."""
            off_dd = offset_dd + u
            axes = {a: tilted(ca.vertcat(-e[1], e[0], 0)) for a, e in directions.items()}  # ẑ × a
            phi_dd = {a: ca.dot(u, e) / levers[a] for a, e in directions.items()}
            l_dot = sum((Y.inertia(a) * phi_dd[a] * axes[a] for a in directions), ca.DM.zeros(3))
            momentum = None
            if axis is None:
                foot, line = ca.vertcat(b_bar, 0), ca.DM([0, 0, 1])
                c, c_acc = ca.vertcat(b_bar + off, P.h), ca.vertcat(bdd + off_dd, 0)
                cop = cop_general_with_push(
                    P, ca.vertcat(b_bar, P.l), c, ca.vertcat(bdd, 0), c_acc, l_dot, foot, line, F, G
                )
                psi_dd, normal_force = ca.SX(0), P.total_mass * P.g - F[2]
                momentum = P.m_b * bdd + P.m_c * c_acc[0:2]
            else:
                q_dd = ca.vertcat(bdd, off_dd, 0)
                line = kinematics(q, q_dot, ca.DM.zeros(6))[3]
                # the yield's L̇ as the equivalent couple of pushes on the body line: ∂ × ΔG = −L̇
                g_total = G - ca.cross(l_dot, line)
                psi_dd, cop, normal_force = self._tilt_dynamics(axis, d_edge, q, q_dot, q_dd, F, g_total)
                c, c_acc, foot, line = kinematics(q, q_dot, ca.vertcat(q_dd, psi_dd))
                if wheel_force is not None:
                    a_b = self._body_accelerations(axis, x, off, off_dot, yaw_rate, q_dd, psi_dd)[0]
                    momentum = P.m_b * a_b[0:2] + P.m_c * c_acc[0:2]
            torques = {}
            for joint in Y.joints:
                k = axes[joint.direction]
                alpha = phi_dd[joint.direction] + (0 if axis is None else psi_dd * ca.dot(tangent3, k))
                torques[joint.name] = joint_torque_needed(
                    P.m_c,
                    P.g,
                    foot + joint.pivot_height * line,
                    k,
                    joint.pivot_height,
                    c,
                    c_acc,
                    line,
                    push_f,
                    push_g,
                    upper_force,
                    alpha,
                    Y.inertia(joint.direction),
                )
            return psi_dd, cop, normal_force, torques, momentum

        u_loop = (-delta / tau_c - delta_dot) / tau_c
        if wheel_force is None:
            b_select = b_dd
        else:  # the base acceleration that chooses the joints' branch; the solve's b̄̈ is a symbol
            b_select = (wheel_force + F[0:2] - P.m_c * (offset_dd + u_loop)) / P.total_mass
            b_dd = ca.SX.sym("b_dd", 2)
        by_direction = {a: [j for j in Y.joints if j.direction == a] for a in directions}
        primary = {a: (P.h - js[0].pivot_height if js else 1.0) for a, js in by_direction.items()}
        torques_loop = mechanics(u_loop, primary, b_select)[3]
        yielding, limit, choice, levers = {}, {}, {}, {}
        for a, js in by_direction.items():
            if not js:
                yielding[a], levers[a] = ca.SX(0), ca.SX(primary[a])
                continue
            ratio, torque, effort, lever, index = None, None, None, None, None
            for i, j in enumerate(js):
                r_j = ca.fabs(torques_loop[j.name]) / j.effort
                if ratio is None:
                    ratio, torque, effort, lever, index = (
                        r_j,
                        torques_loop[j.name],
                        j.effort,
                        P.h - j.pivot_height,
                        0,
                    )
                else:
                    better = r_j > ratio
                    ratio = ca.if_else(better, r_j, ratio)
                    torque = ca.if_else(better, torques_loop[j.name], torque)
                    effort = ca.if_else(better, j.effort, effort)
                    lever = ca.if_else(better, P.h - j.pivot_height, lever)
                    index = ca.if_else(better, i, index)
            yielding[a] = ratio > 1.0
            limit[a] = ca.sign(torque) * effort
            choice[a], levers[a] = index, lever
        u = ca.SX.sym("u", 2)
        torques_u = mechanics(u, levers, b_dd)[3]
        rows = []
        for a, e in directions.items():
            hold = ca.dot(u - u_loop, e)
            js = by_direction[a]
            if not js:
                rows.append(hold)
                continue
            torque = torques_u[js[0].name]
            for i, j in enumerate(js[1:], start=1):
                torque = ca.if_else(choice[a] == i, torques_u[j.name], torque)
            rows.append(ca.if_else(yielding[a], torque - limit[a], hold))
        rows = ca.vertcat(*rows)
        A = ca.jacobian(rows, u)
        r0 = -ca.substitute(rows, u, ca.DM.zeros(2))
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        u_sol = ca.vertcat(r0[0] * A[1, 1] - A[0, 1] * r0[1], A[0, 0] * r0[1] - A[1, 0] * r0[0]) / det
        psi_dd, cop, normal_force, _, momentum = mechanics(u_sol, levers, b_dd)
        if wheel_force is None:
            return psi_dd, cop, normal_force, u_sol, b_dd
        w = b_dd
        b_dd = _solve_affine_2(momentum - wheel_force - F[0:2], w)
        psi_dd, cop, normal_force, u_sol = (
            ca.substitute(e, w, b_dd) for e in (psi_dd, cop, normal_force, u_sol)
        )
        return psi_dd, cop, normal_force, u_sol, b_dd

    # ------------------------------------------------------------------------------------------
    # PlantBackend interface
    # ------------------------------------------------------------------------------------------

    def reset(
        self,
        base_velocity: np.ndarray | None = None,
        yaw: float = 0.0,
        *,
        tilt_axis: str | None = None,
        psi: float = 0.0,
        psi_dot: float = 0.0,
    ) -> PlantState:
        """Start at t = 0 with the base CoM over the origin and the upper body above it.

        Args:
            base_velocity: initial (vx, vy) of the base and of the upper body, world frame, m/s; the
                velocity set-point is held at it until the first :meth:`step`.
            yaw: initial heading of the base, rad.
            tilt_axis: None to start on three wheels (lifting off at once if the CoP is outside), or
                an axis name to start tilted about it.
            psi, psi_dot: initial tilt angle (rad, in [0, fallen_angle)) and rate (rad/s) about
                ``tilt_axis``; must be zero when ``tilt_axis`` is None.
        """
        v0 = np.zeros(2) if base_velocity is None else np.asarray(base_velocity, dtype=float).reshape(-1)
        if v0.shape != (2,) or not np.all(np.isfinite(v0)):
            raise ValueError(f"base_velocity must be 2 finite numbers (vx, vy) in m/s, got {base_velocity!r}")
        for label, value in (("yaw", yaw), ("psi", psi), ("psi_dot", psi_dot)):
            if not math.isfinite(float(value)):
                raise ValueError(f"{label} must be a finite number, got {value!r}")
        if tilt_axis is None:
            if psi != 0.0 or psi_dot != 0.0:
                raise ValueError("psi and psi_dot must be 0 when tilt_axis is None (three wheels down)")
        else:
            self.robot.axis(tilt_axis)  # raises ValueError naming the allowed names
            if not 0.0 <= psi < self.config.fallen_angle:
                raise ValueError(
                    f"psi must be in [0, fallen_angle = {self.config.fallen_angle:g}) rad, got {psi!r}"
                )
        self._x = np.zeros(self._nx)
        self._x[_V] = v0
        self._x[_YAW] = float(yaw)
        self._x[_PSI] = float(psi)
        self._x[_PSID] = float(psi_dot)
        self._t = 0.0
        self._axis: str | None = tilt_axis
        self._fallen = False
        self._cmd = _command_vector(Command(base_velocity=v0.copy()))
        self._v_sp = v0.copy()  # the wheels' slew-limited velocity set-point ('wheel_loop'), world, m/s
        self._push_now = _Pushes()
        self._diag = np.zeros(self._ndiag)
        self.last_impact_rate = None
        self.events = []
        self._refresh_diagnostics()
        if self.config.wheel_loop:  # the wheels' normal forces of the first diagnostics were zero
            self._refresh_diagnostics()
        return self.truth()

    def step(self, command: Command, duration: float, pushes: list[Push]) -> PlantState:
        """Apply ``command`` for ``duration`` s with ``pushes``; return the true state at the end.

        The interval is cut into RK4 sub-steps of ``internal_step`` (a shorter last one when
        ``duration`` is not a multiple of it); contact changes are handled between sub-steps.
        """
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ValueError(f"duration must be a finite number >= 0 s, got {duration!r}")
        cmd = _command_vector(command)
        if not np.all(np.isfinite(cmd)):
            raise ValueError(f"command must be finite, got {command!r}")
        self._cmd = cmd
        t_end = self._t + duration
        self._push_now = _Pushes.at(pushes, self._t)
        self._refresh_diagnostics()  # the new command changes the accelerations, hence the CoP

        dt_nominal = self.config.internal_step
        n_full = int(math.floor(duration / dt_nominal + 1e-9))
        rest = duration - n_full * dt_nominal
        n_steps = n_full + (1 if rest > 1e-12 else 0)
        prm = np.empty(self._nprm)
        prm[0:_NCMD] = cmd
        wheel_loop = self.config.wheel_loop
        if wheel_loop:
            v_target = cmd[0:2]
            if self.config.clamp_base_velocity:
                v_max = self.robot.limits.base_velocity
                v_target = np.clip(v_target, -v_max, v_max)
            a_max = self.robot.limits.base_acceleration
        for k in range(n_steps):
            last = k == n_steps - 1
            dt = rest if (last and n_steps > n_full) else dt_nominal
            t0 = self._t
            t1 = t_end if last else t0 + dt
            p0 = self._push_now
            p_mid = _Pushes.at(pushes, t0 + 0.5 * dt) if pushes else p0
            p1 = _Pushes.at(pushes, t1) if pushes else p0
            if self._fallen:
                self._t, self._push_now = t1, p1
                continue
            sf, sg = self._slope_force, self._slope_height_moment  # zero on flat ground
            prm[5:8], prm[8:11] = p0.force + sf, p0.height_moment + sg
            prm[11:14], prm[14:17] = p_mid.force + sf, p_mid.height_moment + sg
            prm[17:20], prm[20:23] = p1.force + sf, p1.height_moment + sg
            prm[23] = dt
            if wheel_loop:  # the set-point slews at ±a_max per world axis: exact at the three RK4 stages
                v0 = self._v_sp
                for j, tau in enumerate((0.0, 0.5 * dt, dt)):
                    prm[_NPRM + 2 * j : _NPRM + 2 * j + 2] = v0 + np.clip(
                        v_target - v0, -a_max * tau, a_max * tau
                    )
                prm[_NPRM + 6 : _NPRM + 9] = self._diag[_DIAG_WHEEL_N]
                self._v_sp = prm[_NPRM + 4 : _NPRM + 6].copy()
            psi_prev, psi_dot_prev = float(self._x[_PSI]), float(self._x[_PSID])
            out = self._steppers[self._axis](self._x, prm)
            self._x[:] = out[: self._nx]
            self._diag[:] = out[self._nx :]
            self._t, self._push_now = t1, p1
            self._after_substep(psi_prev, psi_dot_prev, dt)
        return self.truth()

    def observe(self) -> PlantState:
        """Perfect sensing: a copy of the true state."""
        return self.truth()

    def close(self) -> None:
        """Nothing to release (pure Python and CasADi): the plant stays usable."""

    def truth(self) -> PlantState:
        """The true state at the current time (a fresh object: changing it does not affect the plant)."""
        x, diag = self._x, self._diag
        offset_dot = (
            np.zeros(2) if self._fallen else (x[_OREF] - x[_O]) / self.config.upper_body_time_constant
        )
        b = np.array([[x[0], x[2], diag[0]], [x[1], x[3], diag[1]]])
        c = np.array(
            [
                [x[0] + x[4], x[2] + offset_dot[0], diag[2]],
                [x[1] + x[5], x[3] + offset_dot[1], diag[3]],
            ]
        )
        if self.config.joints_yield:  # the upper body's yield beyond the commanded offset
            c[:, 0] += x[_DELTA]
            c[:, 1] += x[_DELTAD]
        if self._axis is None:
            wheels = tuple(self.robot.wheel_positions)
            psi = (0.0, 0.0, 0.0)
        else:
            wheels = tuple(self.robot.axis(self._axis).wheels)
            psi = (float(x[_PSI]), float(x[_PSID]), float(diag[_DIAG_PSIDD]))
        return PlantState(
            t=self._t,
            b=b,
            c=c,
            yaw=float(x[_YAW]),
            yaw_rate=0.0 if self._fallen else float(self._cmd[2]),
            tilt_axis=self._axis,
            psi=psi[0],
            psi_dot=psi[1],
            psi_ddot=psi[2],
            wheels_in_contact=wheels,
            cop=np.array(diag[_DIAG_COP], dtype=float),
            push_force=self._push_now.force.copy(),
            fallen=self._fallen,
        )

    # ------------------------------------------------------------------------------------------
    # Contact logic
    # ------------------------------------------------------------------------------------------

    def _refresh_diagnostics(self) -> None:
        """Recompute the diagnostics at the current state, command and pushes; on three wheels, lift
        off if the CoP is outside the support triangle."""
        if self._fallen:
            return
        parts = [
            self._cmd,
            self._push_now.force + self._slope_force,
            self._push_now.height_moment + self._slope_height_moment,
        ]
        if self.config.wheel_loop:  # the normal forces of the previous diagnostics
            parts += [self._v_sp, self._diag[_DIAG_WHEEL_N]]
        pd = np.concatenate(parts)
        self._diag[:] = self._diagnosers[self._axis](self._x, pd)
        self.contact_normal_force = float(self._diag[_DIAG_FZ])
        if self._axis is None:
            self._check_liftoff()

    def _check_liftoff(self) -> None:
        """Three wheels: if the CoP is beyond an edge of the (unshrunk) support triangle, start tilting
        about the edge it is farthest beyond, with ψ = ψ̇ = 0."""
        excess = self._diag[_DIAG_EXCESS]
        k = int(np.argmax(excess))
        if excess[k] <= 0.0:
            return
        axis = AXIS_NAMES[k]  # Robot builds the polygon's edges in AXIS_NAMES order
        self._axis = axis
        self._x[_PSI] = 0.0
        self._x[_PSID] = 0.0
        self.events.append(ContactEvent(t=self._t, kind="liftoff", axis=axis, psi_dot=0.0))
        self._refresh_diagnostics()

    def _after_substep(self, psi_prev: float, psi_dot_prev: float, dt: float) -> None:
        """Lift-off, touchdown and fall checks at the end of a sub-step."""
        self.contact_normal_force = float(self._diag[_DIAG_FZ])
        if self._axis is None:
            if max(self._diag[_DIAG_EXCESS]) > 0.0:
                self._check_liftoff()
            return
        psi, psi_dot = float(self._x[_PSI]), float(self._x[_PSID])
        if psi < 0.0:  # touchdown inside the sub-step: inelastic impact
            fraction, rate = _hermite_crossing(psi_prev, psi_dot_prev, psi, psi_dot, dt)
            self.last_impact_rate = rate
            self.events.append(
                ContactEvent(
                    t=self._t - (1.0 - fraction) * dt, kind="touchdown", axis=self._axis, psi_dot=rate
                )
            )
            self._x[_PSI] = 0.0
            self._x[_PSID] = 0.0
            self._axis = None
            self._refresh_diagnostics()
        elif psi >= self.config.fallen_angle:  # lying on the ground: freeze
            self._fallen = True
            self.events.append(ContactEvent(t=self._t, kind="fall", axis=self._axis, psi_dot=psi_dot))
            cop = self._diag[_DIAG_COP].copy()
            self._x[_V] = 0.0
            self._x[_OREF] = self._x[_O]
            self._x[_PSID] = 0.0
            if self.config.joints_yield:
                self._x[_DELTAD] = 0.0
            self._v_sp = np.zeros(2)
            self._diag[:] = 0.0
            self._diag[_DIAG_COP] = cop
            self.contact_normal_force = 0.0


def _command_vector(command: Command) -> np.ndarray:
    """``[v_cmd (2), yaw rate, upper-body velocity (2)]`` of a :class:`Command` (SI, world frame)."""
    return np.concatenate(
        [
            np.asarray(command.base_velocity, dtype=float).reshape(2),
            [float(command.yaw_rate)],
            np.asarray(command.upper_body_velocity, dtype=float).reshape(2),
        ]
    )


def _solve_affine_2(rows: ca.SX, u: ca.SX) -> ca.SX:
    """The root of two expressions affine in the two symbols ``u`` (Cramer's rule, symbolic)."""
    A = ca.jacobian(rows, u)
    r0 = -ca.substitute(rows, u, ca.DM.zeros(2))
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return ca.vertcat(r0[0] * A[1, 1] - A[0, 1] * r0[1], A[0, 0] * r0[1] - A[1, 0] * r0[0]) / det


def _cse(expr: ca.SX) -> ca.SX:
    """Common-subexpression elimination (CasADi ≥ 3.6), or the expression unchanged."""
    return ca.cse(expr) if hasattr(ca, "cse") else expr
