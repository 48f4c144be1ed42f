"""Symbolic (CasADi) models of the paper's equations (1)–(7): the only place the physics is written.

Everything else (prediction matrices, MPC QPs, impact estimators, plants) is generated from these
expressions or checked against them. Each function accepts CasADi symbols or numbers and returns
CasADi expressions (``SX``/``MX``/``DM`` follow the inputs).

Notation (SI units):

* ``b``, ``c``: CoMs of the mobile base (mass ``m_b``) and of the upper body (mass ``m_c``), world
  frame, 3-vectors; ``b_dd``, ``c_dd`` their accelerations; ``L_dot`` the total rate of angular
  momentum about the CoMs (``L̇_b + L̇_c``).
* ``p``: the centre of pressure (CoP) on the ground (``p^z = 0``).
* Heights when not tilting: ``l`` (base CoM) and ``h`` (upper-body CoM).
* In the tilt models, positions are along the *tilt direction* x (the outward normal of the tilt
  axis), ``psi ≥ 0`` is the tilt angle about the axis, and ``b_bar``, ``c_bar`` are the positions the
  CoMs would have if the base had not tilted ("bar" positions). The axis lies at ``p^x = b̄^x + d``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca


@dataclass(frozen=True)
class TwoMassParameters:
    """Parameters of the two-mass model of the paper.

    Attributes:
        m_b: mass of the mobile base, kg.
        l: height of the base CoM when not tilting, m.
        m_c: mass of the upper body, kg.
        h: height of the upper-body CoM when not tilting, m.
        g: gravity acceleration, m/s².
    """

    m_b: float
    l: float
    m_c: float
    h: float
    g: float = 9.81

    @property
    def total_mass(self) -> float:
        """m_b + m_c, kg."""
        return self.m_b + self.m_c


# --------------------------------------------------------------------------------------------------
# Equation (1): CoP of the contact forces, general form
# --------------------------------------------------------------------------------------------------


def _cross(a, b):
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def cop_moment_residual(P: TwoMassParameters, p, b, c, b_dd, c_dd, L_dot):
    """Residual of equation (1), a 3-vector that is zero when ``p`` is the CoP.

    ``L̇_b + L̇_c − [(p − b) × m_b (b̈ + g) + (p − c) × m_c (c̈ + g)]``, with ``g = (0, 0, g)``.
    """
    gv = ca.vertcat(0, 0, P.g)
    return L_dot - (_cross(p - b, P.m_b * (b_dd + gv)) + _cross(p - c, P.m_c * (c_dd + gv)))


def cop_general(P: TwoMassParameters, b, c, b_dd, c_dd, L_dot):
    """CoP ``(p^x, p^y)`` on the ground solved from equation (1) (angular momenta, vertical motion).

    The residual of (1) is affine in ``p``; its horizontal moment components (x and y) fix
    ``p^x, p^y`` when ``p^z = 0``. The solution is obtained by CasADi from the residual itself, so
    no second copy of the formula exists.
    """
    px, py = ca.SX.sym("px"), ca.SX.sym("py")
    pv = ca.vertcat(px, py)
    bs, cs = ca.SX.sym("b", 3), ca.SX.sym("c", 3)
    bdd, cdd, ld = ca.SX.sym("bdd", 3), ca.SX.sym("cdd", 3), ca.SX.sym("Ld", 3)
    r = cop_moment_residual(P, ca.vertcat(px, py, 0), bs, cs, bdd, cdd, ld)[:2]
    J = ca.jacobian(r, pv)
    r0 = ca.substitute(r, pv, ca.DM.zeros(2))
    sol = -ca.solve(J, r0)
    f = ca.Function("cop_general", [bs, cs, bdd, cdd, ld], [sol])
    return f(b, c, b_dd, c_dd, L_dot)


# --------------------------------------------------------------------------------------------------
# Equation (2): the linear three-wheel form
# --------------------------------------------------------------------------------------------------


def cop_linear(P: TwoMassParameters, b_xy, c_xy, b_dd_xy, c_dd_xy):
    """Equation (2): horizontal CoP from the horizontal motion of the two CoMs (constant heights,
    no angular momentum). Works per axis or on stacked axes.
    """
    M = P.total_mass
    return (P.m_b * b_xy + P.m_c * c_xy) / M - (P.m_b * P.l * b_dd_xy + P.m_c * P.h * c_dd_xy) / (M * P.g)


# --------------------------------------------------------------------------------------------------
# Equations (3) and (4): rotation about the tilt axis
# --------------------------------------------------------------------------------------------------


def tilt_rotation(x_bar, z_bar, p_x, psi):
    """Equation (3): exact position (x, z) of a point after a rotation ψ about the tilt axis at p_x.

    ``x = p^x + (x̄ − p^x) cos ψ + z̄ sin ψ``, ``z = z̄ cos ψ − (x̄ − p^x) sin ψ``; the paper writes it
    for the base CoM (``z̄ = l``) and says the same holds for the upper body (``z̄ = h``).
    """
    x = p_x + (x_bar - p_x) * ca.cos(psi) + z_bar * ca.sin(psi)
    z = z_bar * ca.cos(psi) - (x_bar - p_x) * ca.sin(psi)
    return x, z


def tilt_rotation_linear(x_bar, z_bar, psi):
    """Equation (4): (3) linearised at ψ = 0, neglecting the height change (x̄ − p^x)ψ against z̄."""
    return x_bar + z_bar * psi, z_bar


# --------------------------------------------------------------------------------------------------
# Equations (5)–(7): the linear tilt relation
# --------------------------------------------------------------------------------------------------


def cop_tilt_linear(P: TwoMassParameters, b_bar, c_bar, b_bar_dd, c_bar_dd, psi, psi_dd):
    """Equation (5): the CoP along the tilt direction, i.e. (2) evaluated on the tilted positions (4).

    Built by composing :func:`cop_linear` with :func:`tilt_rotation_linear` (and the second time
    derivative of (4), ``b̈ = b̄̈ + l ψ̈``), not typed again.
    """
    b_x, _ = tilt_rotation_linear(b_bar, P.l, psi)
    c_x, _ = tilt_rotation_linear(c_bar, P.h, psi)
    b_dd, _ = tilt_rotation_linear(b_bar_dd, P.l, psi_dd)
    c_dd, _ = tilt_rotation_linear(c_bar_dd, P.h, psi_dd)
    return cop_linear(P, b_x, c_x, b_dd, c_dd)


def cop_on_tilt_axis(b_bar, d):
    """Equation (6): when tilting, the CoP lies on the tilt axis, at distance d from the base centre."""
    return b_bar + d


def tilt_relation_residual(P: TwoMassParameters, d, b_bar, c_bar, b_bar_dd, c_bar_dd, psi, psi_dd):
    """Equation (7) written as left side minus right side (zero on the model's trajectories).

    ``(m_b l + m_c h) ψ − (m_b l²/g + m_c h²/g) ψ̈
    − [(m_b + m_c) d − m_c (c̄ − b̄) + m_b (l/g) b̄̈ + m_c (h/g) c̄̈]``.
    """
    m_b, l, m_c, h, g = P.m_b, P.l, P.m_c, P.h, P.g
    lhs = (m_b * l + m_c * h) * psi - (m_b * l**2 / g + m_c * h**2 / g) * psi_dd
    rhs = (m_b + m_c) * d - m_c * (c_bar - b_bar) + m_b * l / g * b_bar_dd + m_c * h / g * c_bar_dd
    return lhs - rhs


@dataclass(frozen=True)
class TiltRelationCoefficients:
    """Coefficients of (7) as ``a ψ − β ψ̈ = κ + k_b b̄ + k_c c̄ + k_bdd b̄̈ + k_cdd c̄̈``.

    Extracted from :func:`tilt_relation_residual` by CasADi differentiation (the relation is affine).
    """

    a: float
    beta: float
    kappa: float
    k_b: float
    k_c: float
    k_bdd: float
    k_cdd: float


def tilt_relation_coefficients(P: TwoMassParameters, d: float) -> TiltRelationCoefficients:
    """Coefficients of the linear tilt relation (7) for the tilt axis at distance ``d``."""
    s = ca.SX.sym("s", 6)
    b_bar, c_bar, b_dd, c_dd, psi, psi_dd = (s[i] for i in range(6))
    r = tilt_relation_residual(P, d, b_bar, c_bar, b_dd, c_dd, psi, psi_dd)
    grad = ca.Function("g", [s], [ca.jacobian(r, s), r])
    J, r0 = grad(ca.DM.zeros(6))
    J = [float(v) for v in ca.DM(J).full().ravel()]
    # residual = a ψ − β ψ̈ − (κ + k_b b̄ + ...)  ⇒ k_* = −∂r/∂*, κ = −r(0)
    return TiltRelationCoefficients(
        a=J[4], beta=-J[5], kappa=-float(r0), k_b=-J[0], k_c=-J[1], k_bdd=-J[2], k_cdd=-J[3]
    )


# --------------------------------------------------------------------------------------------------
# Passive tilting about the axis (for the impact estimators and the plants)
# --------------------------------------------------------------------------------------------------


def passive_tilt_acceleration_paper(psi, l, d, g):
    """Equation (28): tilt acceleration under gravity only, ``−(g/l) cos(ψ + atan(l/d))``."""
    return -(g / l) * ca.cos(psi + ca.atan2(l, d))


# --------------------------------------------------------------------------------------------------
# Exact dynamics for the reduced-model plant: external pushes and the exact tilt about an edge
# --------------------------------------------------------------------------------------------------
#
# World frame, z up. A push acts on the robot's vertical line through the base CoM (the body's
# vertical line, which tilts with the base). That line is r(z̄) = foot + z̄ · direction, affine in the
# height z̄ of the application point, so any set of pushes F_i at heights z̄_i on it has the moment
# Σ (r(z̄_i) − p) × F_i = (foot − p) × ΣF_i + direction × Σ z̄_i F_i about p: the pushes enter only
# through the total force ``force`` (N) and its first height moment ``force_height_moment`` (N·m).

TILT_COORDINATES: tuple[str, ...] = ("b_bar_x", "b_bar_y", "offset_x", "offset_y", "theta", "psi")
"""Generalised coordinates ``q`` of :func:`tilt_body_points`: the base "bar" position (world, m), the
bar offset ``c̄ − b̄`` of the upper body (world, m), the world angle θ of the tilt direction (the
outward normal of the tilt axis, rad) and the tilt angle ψ (rad)."""


def push_moment(p, line_foot, line_direction, force, force_height_moment):
    """Moment about ``p`` (N·m, world) of pushes applied on the body line ``foot + z̄ · direction``.

    ``(foot − p) × F + direction × G`` with ``F = Σ F_i`` (N) and ``G = Σ z̄_i F_i`` (N·m): exact for
    any number of pushes on the line because the application point is affine in the height z̄.
    """
    return _cross(line_foot - p, force) + _cross(line_direction, force_height_moment)


def cop_moment_residual_with_push(
    P: TwoMassParameters, p, b, c, b_dd, c_dd, L_dot, line_foot, line_direction, force, force_height_moment
):
    """Residual of equation (1) with the moment of external pushes (zero when ``p`` is the CoP).

    Newton–Euler about ``p``: the contact forces on the ground have no horizontal moment about their
    CoP, so the horizontal components of ``(1)'s residual − push moment about p`` vanish.
    """
    return cop_moment_residual(P, p, b, c, b_dd, c_dd, L_dot) - push_moment(
        p, line_foot, line_direction, force, force_height_moment
    )


def cop_general_with_push(
    P: TwoMassParameters, b, c, b_dd, c_dd, L_dot, line_foot, line_direction, force, force_height_moment
):
    """CoP ``(p^x, p^y)`` on the ground (world, m) from (1) with pushes, as :func:`cop_general`.

    Solved by CasADi from :func:`cop_moment_residual_with_push` (affine in ``p``; regular while the
    vertical contact force is nonzero).
    """
    px, py = ca.SX.sym("px"), ca.SX.sym("py")
    pv = ca.vertcat(px, py)
    syms = [ca.SX.sym(name, 3) for name in ("b", "c", "bdd", "cdd", "Ld", "foot", "dir", "F", "G")]
    r = cop_moment_residual_with_push(P, ca.vertcat(px, py, 0), *syms)[:2]
    J = ca.jacobian(r, pv)
    r0 = ca.substitute(r, pv, ca.DM.zeros(2))
    f = ca.Function("cop_general_with_push", syms, [-ca.solve(J, r0)])
    return f(b, c, b_dd, c_dd, L_dot, line_foot, line_direction, force, force_height_moment)


def _tilt_world_point(b_bar, theta, d, x_bar_world, z_bar, psi):
    """World position (3-vector) of a body point whose bar position is ``(x_bar_world, z_bar)``.

    The point is expressed in the frame of the tilt axis (x along the outward normal ``n`` at world
    angle θ, y along the axis ``t``), rotated by (3) about the axis at ``p^x = b̄^x + d`` (6), and
    mapped back to the world; the coordinate along the axis is unchanged.
    """
    n = ca.vertcat(ca.cos(theta), ca.sin(theta))
    t = ca.vertcat(-ca.sin(theta), ca.cos(theta))
    x_bar = ca.dot(n, x_bar_world)
    y_bar = ca.dot(t, x_bar_world)
    x, z = tilt_rotation(x_bar, z_bar, ca.dot(n, b_bar) + d, psi)
    xy = x * n + y_bar * t
    return ca.vertcat(xy[0], xy[1], z)


def tilt_body_points(P: TwoMassParameters, d: float, q):
    """Exact positions of the two CoMs and of the push line while tilting about an edge (3).

    Args:
        P: two-mass parameters.
        d: distance from the base CoM projection to the tilt axis, m.
        q: the six coordinates of :data:`TILT_COORDINATES`.

    Returns:
        ``(b, c, line_foot, line_direction)``, world 3-vectors (m; the direction is a unit vector):
        the base CoM (bar height l), the upper-body CoM (bar height h), and the body's vertical line
        through the base CoM as foot (bar height 0) and direction. ψ = 0 gives the bar positions.
    """
    b_bar, offset, theta, psi = q[0:2], q[2:4], q[4], q[5]
    b = _tilt_world_point(b_bar, theta, d, b_bar, P.l, psi)
    c = _tilt_world_point(b_bar, theta, d, b_bar + offset, P.h, psi)
    foot = _tilt_world_point(b_bar, theta, d, b_bar, 0.0, psi)
    direction = _tilt_world_point(b_bar, theta, d, b_bar, 1.0, psi) - foot
    return b, c, foot, direction


def tilt_dynamics_exact(P: TwoMassParameters, d: float, q, q_dot, q_dd_actuated, force, force_height_moment):
    """Tilt acceleration about an edge from (1) with the exact rotation (3) of both point masses.

    The CoP lies on the tilt axis (the pivot line through ``b̄ + d n``, direction ``t``). The base
    bar motion, the upper-body offset and the heading are imposed by the actuators
    (``q_dd_actuated`` = second derivatives of the first five :data:`TILT_COORDINATES`); the
    accelerations of the CoMs, vertical ones included, are the second time derivatives of
    :func:`tilt_body_points` (``J q̈ + ∂(J q̇)/∂q · q̇``, by CasADi). The component of the residual of
    (1) along the axis does not depend on where the CoP is on it and is affine in ψ̈: solving it gives
    ψ̈. The component along the normal then fixes the CoP along the axis. Point masses: L̇ = 0.

    Args:
        P: two-mass parameters.
        d: distance from the base CoM projection to the axis, m.
        q, q_dot: coordinates of :data:`TILT_COORDINATES` and their rates (SI).
        q_dd_actuated: ``(b̄̈x, b̄̈y, öx, öy, θ̈)``, world, m/s² and rad/s².
        force: total push force, world, N; force_height_moment: ``Σ z̄_i F_i``, N·m (see
            :func:`push_moment`).

    Returns:
        ``(psi_dd, cop_xy, normal_force)``: ψ̈ (rad/s²), the CoP on the axis (world x, y, m), and the
        vertical contact force (N; the model is valid while it is positive).
    """
    return tilt_dynamics_of_points(
        P, d, lambda qs: tilt_body_points(P, d, qs), q, q_dot, q_dd_actuated, force, force_height_moment
    )


def point_acceleration(point, qs, qds, qdd):
    """Second time derivative of ``point(qs)`` (an expression of the symbols ``qs``) along a motion of
    rates ``qds`` and accelerations ``qdd``: ``J q̈ + ∂(J q̇)/∂q · q̇`` with J = ∂point/∂q (by CasADi)."""
    J = ca.jacobian(point, qs)
    return ca.mtimes(J, qdd) + ca.mtimes(ca.jacobian(ca.mtimes(J, qds), qs), qds)


def tilt_dynamics_of_points(
    P: TwoMassParameters,
    d: float,
    body_points: Callable,
    q,
    q_dot,
    q_dd_actuated,
    force,
    force_height_moment,
    *,
    angular_momentum_rate: Callable | None = None,
    name: str = "tilt_dynamics_exact",
):
    """The construction of :func:`tilt_dynamics_exact` for any placement of the bodies while tilting.

    ``body_points(q)`` gives ``(b, c, line_foot, line_direction)`` for symbolic coordinates ``q`` (as
    :func:`tilt_body_points`); the CoP lies on the ground line through ``b̄ + d n`` along the axis
    direction t; ``angular_momentum_rate(psi_dd, t)`` gives L̇ of (1) (None: point masses, L̇ = 0). The
    rigid-body model (:mod:`toolbox.model.rigid_tilt`) passes its axle-line points and its inertias.
    Arguments and returns as :func:`tilt_dynamics_exact`; ``name`` names the CasADi Function.
    """
    qs, qds = ca.SX.sym("q", 6), ca.SX.sym("qd", 6)
    qdda, psi_dd, s = ca.SX.sym("qdda", 5), ca.SX.sym("psi_dd"), ca.SX.sym("s")
    F, G = ca.SX.sym("F", 3), ca.SX.sym("G", 3)
    qdd = ca.vertcat(qdda, psi_dd)
    b, c, foot, direction = body_points(qs)

    b_dd, c_dd = point_acceleration(b, qs, qds, qdd), point_acceleration(c, qs, qds, qdd)
    theta = qs[4]
    n3 = ca.vertcat(ca.cos(theta), ca.sin(theta), 0)
    t3 = ca.vertcat(-ca.sin(theta), ca.cos(theta), 0)
    pivot = ca.vertcat(qs[0], qs[1], 0) + d * n3  # on the ground
    p = pivot + s * t3
    L_dot = ca.DM.zeros(3) if angular_momentum_rate is None else angular_momentum_rate(psi_dd, t3)
    r = cop_moment_residual_with_push(P, p, b, c, b_dd, c_dd, L_dot, foot, direction, F, G)
    # independent of s (the moment about a line is the same from any point of it): evaluate at s = 0
    r_axis = ca.substitute(ca.dot(t3, r), s, 0)
    k_axis = ca.jacobian(r_axis, psi_dd)
    psi_dd_sol = -ca.substitute(r_axis, psi_dd, 0) / k_axis
    r_normal = ca.substitute(ca.dot(n3, r), psi_dd, psi_dd_sol)
    s_sol = -ca.substitute(r_normal, s, 0) / ca.jacobian(r_normal, s)
    cop = ca.substitute(p[:2], s, s_sol)
    gv = ca.vertcat(0, 0, P.g)
    contact = P.m_b * (b_dd + gv) + P.m_c * (c_dd + gv) - F
    normal_force = ca.substitute(contact[2], psi_dd, psi_dd_sol)
    f = ca.Function(name, [qs, qds, qdda, F, G], [psi_dd_sol, cop, normal_force])
    return f(q, q_dot, q_dd_actuated, force, force_height_moment)


# --------------------------------------------------------------------------------------------------
# The exact tilt dynamics along the tilt direction only (for the nonlinear tilt MPC)
# --------------------------------------------------------------------------------------------------


def tilt_dynamics_along_direction(
    P: TwoMassParameters, d: float, b_bar, b_bar_dot, b_bar_dd, offset, offset_dot, offset_dd, psi, psi_dot
):
    """ψ̈ of :func:`tilt_dynamics_exact` for a motion along the tilt direction only, without pushes.

    The specialisation the tilt MPC predicts with (its frame: x along the outward normal of the axis,
    θ = 0): the base bar position ``b̄`` and the bar offset ``o = c̄ − b̄`` of the upper body move along x
    only, nothing moves along the axis, the heading is constant (θ̇ = 0, as in the linear tilt MPC) and
    no push acts. Everything else is :func:`tilt_dynamics_exact` unchanged: the exact rotation (3) of
    both point masses about the axis at ``p^x = b̄ + d`` (6), their vertical motion and the pivot
    acceleration, equation (1) with ``L̇ = 0`` about each CoM (the angular momentum about the pivot is
    carried by the motion of the two point masses).

    Args:
        P: two-mass parameters.
        d: distance from the base CoM projection to the axis, m.
        b_bar, b_bar_dot, b_bar_dd: base bar position (m), velocity (m/s), acceleration (m/s²) along x.
        offset, offset_dot, offset_dd: ``c̄ − b̄`` along x and its rates (m, m/s, m/s²).
        psi, psi_dot: tilt angle (rad) and rate (rad/s).

    Returns:
        ``(psi_dd, normal_force)``: ψ̈ (rad/s²) and the vertical contact force (N, valid while > 0).
    """
    q, q_dot, q_dd_actuated = along_direction_coordinates(
        b_bar, b_bar_dot, b_bar_dd, offset, offset_dot, offset_dd, psi, psi_dot
    )
    psi_dd, _, normal_force = tilt_dynamics_exact(
        P, d, q, q_dot, q_dd_actuated, ca.DM.zeros(3), ca.DM.zeros(3)
    )
    return psi_dd, normal_force


def along_direction_coordinates(b_bar, b_bar_dot, b_bar_dd, offset, offset_dot, offset_dd, psi, psi_dot):
    """``(q, q̇, q̈_actuated)`` of :data:`TILT_COORDINATES` for a motion along the tilt direction only
    (frame of the axis, θ = 0, nothing moving along the axis, constant heading)."""
    zero = 0.0 * psi
    q = ca.vertcat(b_bar, zero, offset, zero, zero, psi)
    q_dot = ca.vertcat(b_bar_dot, zero, offset_dot, zero, zero, psi_dot)
    q_dd_actuated = ca.vertcat(b_bar_dd, zero, offset_dd, zero, zero)
    return q, q_dot, q_dd_actuated
