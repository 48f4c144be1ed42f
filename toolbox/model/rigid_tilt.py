"""The tilt of the rigid-body robot (the PyBullet plant's body) about one tilt axis.

The exact two-mass model of :func:`toolbox.model.equations.tilt_dynamics_along_direction` with two
additions, both taken from what the PyBullet plant (:mod:`toolbox.plants.pybullet`) simulates:

* **the bodies' rotational inertia** about their own CoMs. The base (``Tibia`` + wheels) and the upper
  body (every other link) are rigid groups of the link table (``configs/robots/pepper_links.yaml``) in
  the robot's posture; each group's inertia tensor about its CoM is the sum of its links' tensors
  (rotated into the ground frame) plus the parallel-axis terms ``m (|r|² E − r rᵀ)`` of their CoMs
  about the group's CoM, and the model takes its component ``tᵀ I t`` along the tilt axis direction t
  (horizontal, in the ground frame). Both bodies rotate with the base (ω = ψ̇ t; the upper body
  translates relative to the base by the bar offset ``k = c̄ − b̄``, the small rotation of the hips
  that moves it is neglected), so ``t · L̇_i = I_i ψ̈`` (the gyroscopic term ω × Iω has no component
  along t).
* **the pivot at the wheel axle height** r (the wheel radius). The PyBullet wheels are spheres of
  radius r welded to the base (frictionless, with a horizontal traction force at the contact point):
  while the robot tilts about an edge, the two grounded spheres keep their centres at height r, so the
  body rotates about the line through the two wheel centres (the axle line; the plant's truth measures
  ψ and the bar positions about that line too), and every contact force — the normal force through
  the sphere centre, the traction at the ground — acts at the contact points directly below it. Points
  then move by equation (3) about the axle line at ``(p^x, r)``:
  ``x = p^x + (x̄ − p^x) cos ψ + (z̄ − r) sin ψ``, ``z = r + (z̄ − r) cos ψ − (x̄ − p^x) sin ψ``,
  with ``p^x = b̄ + d`` (6) (the wheel centres stay above the contact line of the standing robot).
  The moment balance is taken about the contact line on the ground below the axle (the CoP of the
  contact forces lies on it): equation (1), :func:`~toolbox.model.equations.cop_moment_residual`,
  with ``L̇ = (I_b + I_c) ψ̈ t``. Its component along t is affine in ψ̈ and is solved by CasADi.

As in the two-mass model, the horizontal motion of the base (here: of the axle line, ``b̄``) and the
upper-body offset are the actuated inputs: how the wheels realise it (on PyBullet a velocity loop on the
contact points, which also moves the axle by ``r ψ̇`` while tilting unless told otherwise) is the
actuator's business, not the model's. Wheel spin inertia and rolling resistance are not modelled.

With ``r = 0`` and zero inertias the expressions are those of the two-mass model (checked to
round-off by ``tests/test_rigid_tilt.py``). :func:`rigid_tilt_dynamics_exact` is the general motion
(any bar motion, heading and pushes: the reduced plant's ``model: rigid``),
:func:`rigid_tilt_dynamics_along_direction` its specialisation along the tilt direction without pushes
(the viability problem's). Frames: x along the outward normal n of the tilt axis,
z up, y = t = ẑ × n the axis direction; ψ > 0 is a positive rotation about t ((3) turns +z towards +x).
SI units.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.exceptions import ConfigError
from toolbox.model.equations import (
    TwoMassParameters,
    along_direction_coordinates,
    tilt_dynamics_of_points,
    tilt_rotation,
)
from toolbox.model.kinematics import (
    DEFAULT_LINKS_PATH,
    LinkTable,
    base_geometry,
    forward_kinematics,
    link_coms,
    load_link_table,
)
from toolbox.model.robot import Robot

TWO_MASS_TOLERANCE = 0.02
"""Relative tolerance of the link table's two-mass split against the robot config's (m_b, l, m_c, h)
in :func:`rigid_body_parameters`: a larger difference means the table is not the robot's."""


@dataclass(frozen=True)
class RigidBodyParameters:
    """What the rigid-body tilt adds to the two-mass parameters, for one tilt axis.

    Attributes:
        pivot_height: height r of the tilt pivot (the wheel axle line) above the ground, m (0: the
            ground edge, as in the two-mass model).
        inertia_base: rotational inertia of the mobile base about its CoM, about the tilt axis
            direction, kg·m².
        inertia_upper: the same for the upper body, kg·m².
    """

    pivot_height: float
    inertia_base: float
    inertia_upper: float

    def __post_init__(self) -> None:
        for name in ("pivot_height", "inertia_base", "inertia_upper"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0.0):
                raise ConfigError(f"RigidBodyParameters.{name} must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, name, v)

    def to_dict(self) -> dict[str, float]:
        """JSON-ready dict."""
        return {
            "pivot_height": self.pivot_height,
            "inertia_base": self.inertia_base,
            "inertia_upper": self.inertia_upper,
        }


# --------------------------------------------------------------------------------------------------
# Inertias from the link table
# --------------------------------------------------------------------------------------------------


def group_inertia(
    table: LinkTable, frames: Mapping[str, np.ndarray], names: list[str] | tuple[str, ...]
) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), CoM (3,) and inertia tensor about that CoM (3×3, kg·m²) of the rigid group of links
    ``names``, in the frames' reference frame (``frames`` from :func:`forward_kinematics`).

    ``I = Σ_i R_i I_i R_iᵀ + m_i (|r_i|² E − r_i r_iᵀ)``, ``R_i`` the orientation of link i's CoM frame,
    ``r_i`` its CoM relative to the group's CoM (parallel-axis theorem)."""
    coms = link_coms(table, frames)
    masses = np.array([table.links[n].mass for n in names])
    points = np.array([coms[n] for n in names])
    m = float(masses.sum())
    G = masses @ points / m
    I_total = np.zeros((3, 3))
    for name, mi, pi in zip(names, masses, points, strict=True):
        link = table.links[name]
        R = (frames[name] @ link.com_transform())[:3, :3]
        r = pi - G
        I_total += R @ link.inertia.matrix() @ R.T + mi * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return m, G, I_total


def rigid_body_parameters(
    robot: Robot,
    axis: str,
    *,
    table: LinkTable | None = None,
    posture: Mapping[str, float] | str | None = "StandInit",
    pivot_height: float | None = None,
) -> RigidBodyParameters:
    """The rigid-body parameters of ``robot`` about ``axis`` from its link table in ``posture``.

    Args:
        robot: the robot (its tilt axis gives the axis direction; its two-mass parameters are checked
            against the table's split within :data:`TWO_MASS_TOLERANCE`).
        axis: 'front', 'left' or 'right'.
        table: the link table (default: ``configs/robots/pepper_links.yaml``).
        posture: joint positions or a posture name of the table (default StandInit).
        pivot_height: the pivot's height, m; default the table's wheel radius (the axle line of the
            PyBullet plant's sphere wheels, see the module docstring).

    Raises:
        ConfigError: if the table's two-mass split is not the robot's (the table describes another
            robot), or on a bad axis.
    """
    try:
        geom_axis = robot.axis(axis)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    table = load_link_table(DEFAULT_LINKS_PATH) if table is None else table
    geo = base_geometry(table, posture)
    P = robot.params
    for name, ours, theirs in (
        ("base.mass", P.m_b, geo.m_b),
        ("base.com_height", P.l, geo.l),
        ("upper_body.mass", P.m_c, geo.m_c),
        ("upper_body.com_height", P.h, geo.h),
    ):
        if abs(ours - theirs) > TWO_MASS_TOLERANCE * abs(theirs):
            raise ConfigError(
                f"robot {name} = {ours:g} differs from the link table's {theirs:g} by more than "
                f"{TWO_MASS_TOLERANCE:.0%}: the link table is not this robot's (pass RigidBodyParameters)"
            )
    frames = forward_kinematics(table, geo.posture)
    n = np.asarray(geom_axis.normal, float)
    t = np.array([-n[1], n[0], 0.0])  # the axis direction, horizontal, ground (root) frame
    base_names = list(table.base_links())
    upper_names = [k for k in table.links if k not in set(base_names)]
    _, _, I_b = group_inertia(table, frames, base_names)
    _, _, I_c = group_inertia(table, frames, upper_names)
    r = table.mobile_base.wheel_radius if pivot_height is None else float(pivot_height)
    return RigidBodyParameters(
        pivot_height=r, inertia_base=float(t @ I_b @ t), inertia_upper=float(t @ I_c @ t)
    )


# --------------------------------------------------------------------------------------------------
# Dynamics
# --------------------------------------------------------------------------------------------------


def rigid_tilt_rotation(x_bar, z_bar, p_x, pivot_height, psi):
    """Equation (3) about the axle line at ``(p_x, pivot_height)``: position (x, z) of a point of bar
    position ``(x̄, z̄)`` after the rotation ψ (the point's height taken relative to the pivot)."""
    x, z_rel = tilt_rotation(x_bar, z_bar - pivot_height, p_x, psi)
    return x, z_rel + pivot_height


def rigid_tilt_dynamics_along_direction(
    P: TwoMassParameters,
    d: float,
    R: RigidBodyParameters,
    b_bar,
    b_bar_dot,
    b_bar_dd,
    offset,
    offset_dot,
    offset_dd,
    psi,
    psi_dot,
):
    """ψ̈ of the rigid-body tilt (module docstring) for a motion along the tilt direction, no push:
    :func:`rigid_tilt_dynamics_exact` with θ = 0, nothing moving along the axis.

    Args:
        P: two-mass parameters (masses, CoM heights above the ground when not tilting).
        d: distance from the base CoM projection to the tilt axis, m.
        R: pivot height and the bodies' inertias about the axis direction.
        b_bar, b_bar_dot, b_bar_dd: base bar position (m), velocity (m/s), acceleration (m/s²) along x.
        offset, offset_dot, offset_dd: ``c̄ − b̄`` along x and its rates (m, m/s, m/s²).
        psi, psi_dot: tilt angle (rad) and rate (rad/s).

    Returns:
        ``(psi_dd, normal_force)``: ψ̈ (rad/s²) and the vertical contact force (N, valid while > 0).
    """
    q, q_dot, q_dd_actuated = along_direction_coordinates(
        b_bar, b_bar_dot, b_bar_dd, offset, offset_dot, offset_dd, psi, psi_dot
    )
    psi_dd, _, normal_force = rigid_tilt_dynamics_exact(
        P, d, R, q, q_dot, q_dd_actuated, ca.DM.zeros(3), ca.DM.zeros(3)
    )
    return psi_dd, normal_force


# --------------------------------------------------------------------------------------------------
# The general motion (the reduced plant's): any bar motion, heading, pushes
# --------------------------------------------------------------------------------------------------


def _rigid_world_point(b_bar, theta, d, pivot_height, x_bar_world, z_bar, psi):
    """World position (3-vector) of a body point of bar position ``(x_bar_world, z_bar)`` after the
    tilt ψ about the axle line (height ``pivot_height`` above the edge at ``n · b̄ + d``, world angle θ
    of the outward normal n); the coordinate along the axis is unchanged."""
    n = ca.vertcat(ca.cos(theta), ca.sin(theta))
    t = ca.vertcat(-ca.sin(theta), ca.cos(theta))
    x, z = rigid_tilt_rotation(ca.dot(n, x_bar_world), z_bar, ca.dot(n, b_bar) + d, pivot_height, psi)
    xy = x * n + ca.dot(t, x_bar_world) * t
    return ca.vertcat(xy[0], xy[1], z)


def rigid_tilt_body_points(P: TwoMassParameters, d: float, R: RigidBodyParameters, q):
    """The positions of :func:`~toolbox.model.equations.tilt_body_points` with the pivot at the axle line.

    Args:
        P: two-mass parameters; d: distance from the base CoM projection to the tilt axis, m;
        R: the pivot height (the inertias are not used here);
        q: the six coordinates of :data:`~toolbox.model.equations.TILT_COORDINATES`.

    Returns:
        ``(b, c, line_foot, line_direction)``, world 3-vectors (m): the two CoMs and the body's line
        through the base CoM (bar heights 0 and 1 m apart along it). ψ = 0 gives the bar positions.
    """
    b_bar, offset, theta, psi = q[0:2], q[2:4], q[4], q[5]
    r = R.pivot_height

    def point(x_bar_world, z_bar):
        return _rigid_world_point(b_bar, theta, d, r, x_bar_world, z_bar, psi)

    b, c, foot = point(b_bar, P.l), point(b_bar + offset, P.h), point(b_bar, 0.0)
    return b, c, foot, point(b_bar, 1.0) - foot


def rigid_tilt_dynamics_exact(
    P: TwoMassParameters,
    d: float,
    R: RigidBodyParameters,
    q,
    q_dot,
    q_dd_actuated,
    force,
    force_height_moment,
):
    """:func:`~toolbox.model.equations.tilt_dynamics_exact` for the rigid body (module docstring).

    The same construction with the two additions: the points rotate about the axle line at height
    ``R.pivot_height`` above the edge (:func:`rigid_tilt_body_points`; the push line too), the CoP lies on
    the contact line on the ground below it, and ``L̇ = (I_b + I_c) ψ̈ t`` along the axis direction t.
    The rest of L̇ — the yaw's ``I θ̈`` and the gyroscopic terms of a turning and tilting body,
    products of ψ̇ θ̇ with the off-diagonal inertias — is neglected (θ̈ = 0 in the plant; the standing
    body's off-diagonal inertias are small). ``q_dd_actuated`` = second derivatives of the first five
    coordinates. Zero pivot height and inertias give :func:`tilt_dynamics_exact` exactly.

    Returns:
        ``(psi_dd, cop_xy, normal_force)``: ψ̈ (rad/s²), the CoP on the contact line (world x, y, m)
        and the vertical contact force (N; valid while positive).
    """
    inertia = R.inertia_base + R.inertia_upper
    return tilt_dynamics_of_points(
        P,
        d,
        lambda qs: rigid_tilt_body_points(P, d, R, qs),
        q,
        q_dot,
        q_dd_actuated,
        force,
        force_height_moment,
        angular_momentum_rate=lambda psi_dd, t: inertia * psi_dd * t,
        name="rigid_tilt_dynamics_exact",
    )
