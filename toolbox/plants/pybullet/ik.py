"""Upper-body inverse kinematics of the PyBullet plant: the hips that put the upper-body CoM at an offset.

:class:`ChainOffset` is the horizontal CoM of the IK's :class:`~toolbox.model.kinematics.LumpedChain` as
an exact trigonometric polynomial of its joints; :class:`UpperBodyIk` (a part of
:class:`~toolbox.plants.pybullet.plant.PybulletPlant`) sets it up, solves the damped least squares and
sends the joint targets. Units: m, rad, base frame.
"""

from __future__ import annotations

import math

import numpy as np

from toolbox.model.kinematics import LumpedChain, forward_kinematics, link_coms, mass_center


def _trig_basis(q) -> list[float]:
    """⊗_k (1, cos q_k, sin q_k): the products of one of 1, cos, sin of every joint (3ⁿ terms, the first
    joint's factor varying slowest)."""
    phi = [1.0]
    for v in q:
        c, s = math.cos(v), math.sin(v)
        phi = [f * g for f in phi for g in (1.0, c, s)]
    return phi



def _trig_basis_derivative(q, k: int) -> list[float]:
    """∂/∂q_k of :func:`_trig_basis`."""
    phi = [1.0]
    for j, v in enumerate(q):
        c, s = math.cos(v), math.sin(v)
        factors = (0.0, -s, c) if j == k else (1.0, c, s)
        phi = [f * g for f in phi for g in factors]
    return phi



class ChainOffset:
    """The horizontal CoM of a :class:`~toolbox.model.kinematics.LumpedChain` as an exact trigonometric
    polynomial of its joints, for the IK and the direct kinematics at the control rate.

    Every lumped group's frame is a product of constant transforms and of one rotation ``R(a, ±q_k)``
    per revolute joint on its path, each linear in (1, cos q_k, sin q_k) (Rodrigues), so the CoM is
    ``Cᵀ φ(q)`` with φ = :func:`_trig_basis`. ``C`` is interpolated from the chain's own
    :meth:`~toolbox.model.kinematics.LumpedChain.com` at the 3ⁿ grid angles {0, 2π/3, 4π/3}ⁿ (an invertible
    system) and checked at random postures; the kinematics stay those of the chain (none are written
    here). If the check fails (e.g. a prismatic joint), ``exact`` is False and the chain is evaluated.

    Cost for the two default IK joints: ~1 µs per CoM, ~5 µs with the Jacobian (the chain: ~150 µs per CoM,
    ~600 µs per central-difference Jacobian).
    """

    def __init__(self, chain: LumpedChain, origin_xy: np.ndarray, tolerance: float = 1e-10):
        self.chain = chain
        self.origin = (float(origin_xy[0]), float(origin_xy[1]))
        n = len(chain.free_joints)
        grid = np.array(np.meshgrid(*[[0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0]] * n, indexing="ij"))
        grid = grid.reshape(n, -1).T
        basis = np.array([_trig_basis(q) for q in grid])
        values = np.array([chain.com(q)[:2] for q in grid])
        coefficients = np.linalg.solve(basis, values)  # (3ⁿ, 2)
        self._cx = coefficients[:, 0].tolist()
        self._cy = coefficients[:, 1].tolist()
        self._cx[0] -= self.origin[0]
        self._cy[0] -= self.origin[1]
        rng = np.random.default_rng(0)
        checks = rng.uniform(-math.pi, math.pi, size=(8, n))
        self.exact = all(
            max(abs(a - b) for a, b in zip(self._fit(q), chain.com(q)[:2] - origin_xy, strict=True))
            < tolerance
            for q in checks
        )

    def _fit(self, q) -> tuple[float, float]:
        phi = _trig_basis(q)
        return (
            sum(c * f for c, f in zip(self._cx, phi, strict=True)),
            sum(c * f for c, f in zip(self._cy, phi, strict=True)),
        )

    def offset(self, q) -> tuple[float, float]:
        """(x, y) of the CoM minus ``origin_xy`` in the chain's root frame, m."""
        if self.exact:
            if len(q) != 2:
                return self._fit(q)
            c1, s1, c2, s2 = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
            x, y = self._cx, self._cy
            return (
                x[0]
                + x[1] * c2
                + x[2] * s2
                + c1 * (x[3] + x[4] * c2 + x[5] * s2)
                + s1 * (x[6] + x[7] * c2 + x[8] * s2),
                y[0]
                + y[1] * c2
                + y[2] * s2
                + c1 * (y[3] + y[4] * c2 + y[5] * s2)
                + s1 * (y[6] + y[7] * c2 + y[8] * s2),
            )
        com = self.chain.com(q)
        return float(com[0]) - self.origin[0], float(com[1]) - self.origin[1]

    def jacobian(self, q) -> list[tuple[float, float]]:
        """∂(x, y)/∂q_k for each joint k (columns of the 2 × n Jacobian), m/rad."""
        return self.offset_and_jacobian(q)[1]

    def offset_and_jacobian(self, q) -> tuple[tuple[float, float], list[tuple[float, float]]]:
        """:meth:`offset` and :meth:`jacobian` at once (one evaluation of the trigonometric terms)."""
        if not self.exact:
            J = self.chain.jacobian(q)
            return self.offset(q), [(float(J[0, k]), float(J[1, k])) for k in range(J.shape[1])]
        n = len(q)
        if n == 2:  # the default IK joints: φ = (1, c₁, s₁) ⊗ (1, c₂, s₂), explicitly
            c1, s1, c2, s2 = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
            out = []
            for k in (self._cx, self._cy):
                a0, a1, a2 = (k[i] + k[i + 1] * c2 + k[i + 2] * s2 for i in (0, 3, 6))
                b0, b1, b2 = (k[i + 2] * c2 - k[i + 1] * s2 for i in (0, 3, 6))
                out.append((a0 + c1 * a1 + s1 * a2, c1 * a2 - s1 * a1, b0 + c1 * b1 + s1 * b2))
            (x, x1, x2), (y, y1, y2) = out
            return (x, y), [(x1, y1), (x2, y2)]
        trig = [(math.cos(v), math.sin(v)) for v in q]
        # φ and its n partial derivatives, built factor by factor (kron of (1, c, s) or (0, −s, c))
        bases = [[1.0] for _ in range(n + 1)]
        for j, (c, s) in enumerate(trig):
            value, slope = (1.0, c, s), (0.0, -s, c)
            for k in range(n + 1):
                factors = slope if k == j + 1 else value
                bases[k] = [f * g for f in bases[k] for g in factors]
        cx, cy = self._cx, self._cy
        sums = [
            (sum(a * f for a, f in zip(cx, b, strict=True)), sum(a * f for a, f in zip(cy, b, strict=True)))
            for b in bases
        ]
        return sums[0], sums[1:]



_ChainOffset = ChainOffset


class UpperBodyIk:
    """The upper-body IK of :class:`~toolbox.plants.pybullet.plant.PybulletPlant` (a part of that class:
    it uses the plant's link table, posture, config and motors)."""

    def _setup_ik(self) -> None:
        table, cfg = self.table, self.config
        upper = [n for n in table.links if n not in table.base_links()]
        self._ik_names = list(cfg.ik_joints)
        held = {k: v for k, v in self.posture.items() if k not in self._ik_names}
        self._ik_chain = LumpedChain(table, self._ik_names, upper, held)
        self._ik_lower = np.array([table.joints[j].limit.lower for j in self._ik_names])
        self._ik_upper = np.array([table.joints[j].limit.upper for j in self._ik_names])
        frames = forward_kinematics(table, self.posture)
        _, b = mass_center(table, link_coms(table, frames), table.base_links())
        self._ik_b = b[:2]
        self._ik_offset = ChainOffset(self._ik_chain, self._ik_b)
        self._ik_lower_t = tuple(float(v) for v in self._ik_lower)
        self._ik_upper_t = tuple(float(v) for v in self._ik_upper)

    def upper_body_offset(self, q: np.ndarray) -> np.ndarray:
        """c̄ − b̄ in the base frame (x, y), m, for the IK joints at ``q`` (others in the posture): the
        direct kinematics of the upper body (the IK's chain), also for an estimator's encoders."""
        return np.array(self._ik_offset.offset(q))

    def solve_ik(
        self, offset_base: np.ndarray, q0: np.ndarray | None = None, iterations: int = 8
    ) -> np.ndarray:
        """IK joint positions (in ``config.ik_joints`` order) placing the upper-body CoM at
        ``offset_base`` (x, y, base frame, m) from the base CoM: damped least squares from ``q0``,
        clamped to the joint limits."""
        q = [float(v) for v in (self._q_ik if q0 is None else q0)]
        lam2 = self.config.ik_damping**2
        tx, ty = float(offset_base[0]), float(offset_base[1])
        chain, lower, upper = self._ik_offset, self._ik_lower_t, self._ik_upper_t
        for _ in range(iterations):
            (ox, oy), cols = chain.offset_and_jacobian(q)
            ex, ey = tx - ox, ty - oy
            if max(abs(ex), abs(ey)) < 1e-7:
                break
            # dq = Jᵀ (J Jᵀ + λ² I)⁻¹ e, J the 2 × n Jacobian of the offset (columns ``cols``)
            a11 = sum(jx * jx for jx, _ in cols) + lam2
            a12 = sum(jx * jy for jx, jy in cols)
            a22 = sum(jy * jy for _, jy in cols) + lam2
            det = a11 * a22 - a12 * a12
            zx, zy = (a22 * ex - a12 * ey) / det, (a11 * ey - a12 * ex) / det
            q = [
                min(max(v + jx * zx + jy * zy, lo), hi)
                for v, (jx, jy), lo, hi in zip(q, cols, lower, upper, strict=True)
            ]
        return np.array(q)

    def _apply_ik_targets(self, targets: list[float], velocities: list[float]) -> None:
        """Send the IK joints' motors their targets (the other motors keep their last command; the
        caller keeps ``_motor_target`` and ``_motor_velocity`` up to date)."""
        idx, force, gain, vgain = self._ik_motor
        self._p.setJointMotorControlArray(
            self._body,
            idx,
            self._p.POSITION_CONTROL,
            targetPositions=targets,
            targetVelocities=velocities,
            forces=force,
            positionGains=gain,
            velocityGains=vgain,
            physicsClientId=self._cid,
        )
