"""Wheels of the PyBullet plant: contacts of the three wheel spheres and their traction loops.

See the module docstring of :mod:`toolbox.plants.pybullet.plant` for the "traction" model.
:class:`WheelTraction` is a part of :class:`~toolbox.plants.pybullet.plant.PybulletPlant` (it reads the
plant's cached pose and velocities, plain floats for speed). World frame, SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(slots=True)
class _Wheel:
    """State of one wheel's traction loop (tuples: plain floats are faster than numpy here)."""

    name: str
    centre: tuple[float, float, float]  # wheel centre in the base inertial frame
    rolling: tuple[float, float, float]  # rolling direction ẑ × axle in the base inertial frame
    integral: float = 0.0  # ∫ (set-point − speed) dt, m
    normal_force: float = 0.0  # N, from the last physics step's contact points
    traction: float = 0.0  # N, along the rolling direction, as applied in the last step
    contact_point: tuple[float, float, float] = (0.0, 0.0, 0.0)  # world (on the ground)
    speed: float = 0.0  # rolling-direction speed of the contact point, m/s
    setpoint: float = 0.0  # m/s



class WheelTraction:
    """Contacts and traction of the wheels of :class:`~toolbox.plants.pybullet.plant.PybulletPlant` (a
    part of that class)."""

    def _wheels_down(self) -> list[str]:
        th = self.config.contact_threshold
        return [w.name for w in self._wheels if w.normal_force > th]

    def _read_contacts(self) -> None:
        """Normal forces of the wheels and of the other parts, from the last step's contact points (one
        ``getContactPoints`` query for the body; a base contact belongs to the wheel whose sphere it
        lies on). Unrolled for the three wheels: this runs at every physics step."""
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = self._R
        px, py, pz = self._pos
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._wheel_centres
        x0, y0, z0 = (
            px + r00 * a0 + r01 * a1 + r02 * a2,
            py + r10 * a0 + r11 * a1 + r12 * a2,
            pz + r20 * a0 + r21 * a1 + r22 * a2,
        )
        x1, y1, z1 = (
            px + r00 * b0 + r01 * b1 + r02 * b2,
            py + r10 * b0 + r11 * b1 + r12 * b2,
            pz + r20 * b0 + r21 * b1 + r22 * b2,
        )
        x2, y2, z2 = (
            px + r00 * c0 + r01 * c1 + r02 * c2,
            py + r10 * c0 + r11 * c1 + r12 * c2,
            pz + r20 * c0 + r21 * c1 + r22 * c2,
        )
        f0 = f1 = f2 = body_force = 0.0
        q0 = q1 = q2 = None
        touching = False
        reach2 = self._reach2  # contacts on a wheel sphere's surface
        for c in self._p.getContactPoints(self._body, self._plane, physicsClientId=self._cid):
            normal = c[9]
            if c[3] == -1:  # the base: a wheel if the contact is on one of the wheel spheres
                ax, ay, az = c[5]
                dx, dy, dz = ax - x0, ay - y0, az - z0
                if dx * dx + dy * dy + dz * dz <= reach2:
                    f0 += normal
                    q0 = c[6]
                    continue
                dx, dy, dz = ax - x1, ay - y1, az - z1
                if dx * dx + dy * dy + dz * dz <= reach2:
                    f1 += normal
                    q1 = c[6]
                    continue
                dx, dy, dz = ax - x2, ay - y2, az - z2
                if dx * dx + dy * dy + dz * dz <= reach2:
                    f2 += normal
                    q2 = c[6]
                    continue
            if normal > 0.0 or c[8] < -1e-3:  # any other part of the robot on the ground
                body_force += normal
                touching = True
        r, th = self._radius, self._th
        w0, w1, w2 = self._wheels
        w0.normal_force, w1.normal_force, w2.normal_force = f0, f1, f2
        w0.contact_point = (x0, y0, z0 - r) if q0 is None else q0
        w1.contact_point = (x1, y1, z1 - r) if q1 is None else q1
        w2.contact_point = (x2, y2, z2 - r) if q2 is None else q2
        self._loaded = (f0 > th) | (f1 > th) << 1 | (f2 > th) << 2  # bit k: wheel k above the threshold
        self._body_force = body_force
        self._touching = touching

    def _measure_wheel_speeds(self) -> None:
        """Each wheel's rolling-direction speed of its contact point and its set-point, for the cached
        state, as the traction loop of :meth:`_substep` measures them (for the sensors at reset)."""
        R, (p0, p1, p2), (lin0, lin1, _), (ang0, ang1, ang2) = self._R, self._pos, self._lin, self._ang
        for w in self._wheels:
            l0, l1, l2 = w.rolling
            rx, ry = R[0] * l0 + R[1] * l1 + R[2] * l2, R[3] * l0 + R[4] * l1 + R[5] * l2
            norm = math.hypot(rx, ry)
            rx, ry = rx / norm, ry / norm
            relx, rely, relz = (c - o for c, o in zip(w.contact_point, (p0, p1, p2), strict=True))
            w.speed = rx * (lin0 + ang1 * relz - ang2 * rely) + ry * (lin1 + ang2 * relx - ang0 * relz)
            sp = rx * self._v_sp[0] + ry * self._v_sp[1]
            w.setpoint = min(max(sp, -self._s_max), self._s_max)

    def _apply_traction(self) -> None:
        """The wheels' traction loops for one physics step (see the module docstring of
        :mod:`toolbox.plants.pybullet.plant`): set-point slew limit, each wheel's PI loop capped by grip
        and motor, and their sum applied to the base as one force and one torque."""
        p, cid, body, dt = self._p, self._cid, self._body, self._dt
        pos, R, lin, ang = self._pos, self._R, self._lin, self._ang
        # set-point slew limit
        v_cmd, v_sp = self._v_cmd, self._v_sp
        if self._slew:
            dv = self._a_max * dt
            ex, ey = v_cmd[0] - v_sp[0], v_cmd[1] - v_sp[1]
            vx_sp = v_sp[0] + (-dv if ex < -dv else (dv if ex > dv else ex))
            vy_sp = v_sp[1] + (-dv if ey < -dv else (dv if ey > dv else ey))
            self._v_sp = (vx_sp, vy_sp)
        else:
            vx_sp, vy_sp = self._v_sp = v_cmd
        r00, r01, r02, r10, r11, r12 = R[:6]
        p0, p1, p2 = pos
        bx, by, bz = self._b_local
        bx, by = p0 + r00 * bx + r01 * by + r02 * bz, p1 + r10 * bx + r11 * by + r12 * bz
        wz = self._yaw_rate_cmd
        cap_motor, s_max = self._cap_motor, self._s_max
        kp, ki, mu, th = self._kp, self._ki, self._mu, self._th
        lin0, lin1 = lin[0], lin[1]
        ang0, ang1, ang2 = ang
        fallen = self._fallen
        apply_force, world_frame = p.applyExternalForce, self._world_frame
        # the wheels' traction forces on the base, summed into one force and one torque about the base's
        # inertial origin (what PyBullet does with a force at a point: F, (point − origin) × F)
        fx = fy = tx = ty = tz = 0.0
        for w in self._wheels:
            l0, l1, l2 = w.rolling
            rx, ry = r00 * l0 + r01 * l1 + r02 * l2, r10 * l0 + r11 * l1 + r12 * l2
            norm = math.hypot(rx, ry)
            rx, ry = rx / norm, ry / norm
            point = w.contact_point
            cx, cy, cz = point
            relx, rely, relz = cx - p0, cy - p1, cz - p2
            # velocity of the base's material point at the contact: v + ω × rel
            speed = rx * (lin0 + ang1 * relz - ang2 * rely) + ry * (lin1 + ang2 * relx - ang0 * relz)
            w.speed = speed
            sp = rx * (vx_sp - wz * (cy - by)) + ry * (vy_sp + wz * (cx - bx))
            sp = w.setpoint = -s_max if sp < -s_max else (s_max if sp > s_max else sp)
            if fallen or w.normal_force <= th:
                w.traction = 0.0
                continue
            err = sp - speed
            w.integral += err * dt
            cap = mu * w.normal_force
            if cap > cap_motor:
                cap = cap_motor
            force = kp * err + ki * w.integral
            if force > cap or force < -cap:
                force = cap if force > 0 else -cap
                if ki > 0.0:  # back-calculation anti-windup
                    w.integral = (force - kp * err) / ki
            w.traction = force
            gx, gy = force * rx, force * ry
            fx, fy = fx + gx, fy + gy
            tx, ty, tz = tx - relz * gy, ty + relz * gx, tz + relx * gy - rely * gx  # rel × (gx, gy, 0)
        if fx != 0.0 or fy != 0.0 or tz != 0.0 or tx != 0.0 or ty != 0.0:
            apply_force(body, -1, (fx, fy, 0.0), pos, world_frame, physicsClientId=cid)
            p.applyExternalTorque(body, -1, (tx, ty, tz), world_frame, physicsClientId=cid)
