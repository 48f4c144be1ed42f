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
