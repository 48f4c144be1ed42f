"""The true state of the PyBullet plant: bar positions, tilt axis and angle, contact events, fall.

:class:`PlantTruth` is a part of :class:`~toolbox.plants.pybullet.plant.PybulletPlant`: it samples the
bar positions (the CoMs rotated back by the base tilt about the pivot edge) at the physics steps the
finite differences need and turns them into a :class:`~toolbox.control.types.PlantState`. World frame,
SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolbox.control.types import PlantState
from toolbox.model.config import AXIS_NAMES
from toolbox.plants.reduced import ContactEvent


@dataclass
class _Sample:
    t: float
    b: tuple[float, float]  # bar position of the base CoM
    c: tuple[float, float]  # bar position of the upper-body CoM
    omega: tuple[float, float, float]  # base angular velocity, world
    yaw: float



class PlantTruth:
    """The true state and the contact events of :class:`~toolbox.plants.pybullet.plant.PybulletPlant`
    (a part of that class)."""

    def truth(self) -> PlantState:
        """The true state at the current time (a fresh object).

        Computed once per state (cached until the next physics step or sample), copied per call."""
        state = self._truth_cache
        if state is None:
            state = self._truth_cache = self._compute_truth()
        return PlantState(
            t=state.t,
            b=state.b.copy(),
            c=state.c.copy(),
            yaw=state.yaw,
            yaw_rate=state.yaw_rate,
            tilt_axis=state.tilt_axis,
            psi=state.psi,
            psi_dot=state.psi_dot,
            psi_ddot=state.psi_ddot,
            wheels_in_contact=state.wheels_in_contact,
            cop=state.cop.copy(),
            push_force=state.push_force.copy(),
            fallen=state.fallen,
        )

    def _compute_truth(self) -> PlantState:
        s = self._samples
        last = s[-1]
        dt = self._dt
        # velocity pairs: consecutive samples one physics step apart
        pairs = [(s[i], s[i + 1]) for i in range(len(s) - 1) if abs(s[i + 1].t - s[i].t - dt) < 1e-9]
        abx = aby = acx = acy = 0.0
        omega_dot = (0.0, 0.0, 0.0)
        if pairs and pairs[-1][1] is last:
            a, b_ = pairs[-1]
            vbx, vby = (b_.b[0] - a.b[0]) / dt, (b_.b[1] - a.b[1]) / dt
            vcx, vcy = (b_.c[0] - a.c[0]) / dt, (b_.c[1] - a.c[1]) / dt
            yaw_rate = (b_.yaw - a.yaw) / dt
            older = [pr for pr in pairs[:-1] if pr[1].t < last.t - 0.5 * dt]
            if older:  # the pair closest to one window back
                target = last.t - self._window * dt
                a0, b0 = min(older, key=lambda pr: abs(pr[1].t - target))
                span = last.t - b0.t
                abx = (vbx - (b0.b[0] - a0.b[0]) / dt) / span
                aby = (vby - (b0.b[1] - a0.b[1]) / dt) / span
                acx = (vcx - (b0.c[0] - a0.c[0]) / dt) / span
                acy = (vcy - (b0.c[1] - a0.c[1]) / dt) / span
                omega_dot = tuple((x - x0) / span for x, x0 in zip(last.omega, b0.omega, strict=True))
        else:  # just reset: the initial velocity
            (vbx, vby) = (vcx, vcy) = self._reset_velocity.tolist()
            yaw_rate = 0.0
        down = self._wheels_down()
        axis, psi, psi_dot, psi_ddot = None, 0.0, 0.0, 0.0
        if len(down) < 3 or self._fallen:
            axes = self._base_axes()  # the base frame's axes in the world
            up = tuple(ax[2] for ax in axes)  # world up in the base frame
            w0, w1, w2 = last.omega
            omega_base = tuple(ax[0] * w0 + ax[1] * w1 + ax[2] * w2 for ax in axes)
            tol = self.config.tilt_angle_tolerance
            axis, psi = self._selector.select(up, omega_base, tol)
            if psi <= tol:  # just lifting off: the edge still on the ground, else the fastest-tilting one
                axis, psi = self._edge_of(down) or axis, 0.0
                if axis is not None:
                    psi = max(0.0, self._selector.angle_about(axis, up))
            if axis is not None:
                nx, ny = self._selector.normals[axis]  # the edge direction u = ẑ × n = (−n_y, n_x, 0)
                d0, d1, d2 = omega_dot
                (x0, x1, x2), (y0, y1, y2) = axes[0], axes[1]
                psi_dot = -ny * omega_base[0] + nx * omega_base[1]
                psi_ddot = -ny * (x0 * d0 + x1 * d1 + x2 * d2) + nx * (y0 * d0 + y1 * d1 + y2 * d2)
        total = cx = cy = 0.0
        for w in self._wheels:
            if w.name in down:
                f = w.normal_force
                total += f
                cx += f * w.contact_point[0]
                cy += f * w.contact_point[1]
        cop = (cx / total, cy / total) if down and total > 0.0 else last.b
        return PlantState(
            t=self._t,
            b=np.array([[last.b[0], vbx, abx], [last.b[1], vby, aby]]),
            c=np.array([[last.c[0], vcx, acx], [last.c[1], vcy, acy]]),
            yaw=last.yaw,
            yaw_rate=float(yaw_rate),
            tilt_axis=axis,
            psi=float(psi),
            psi_dot=float(psi_dot),
            psi_ddot=float(psi_ddot),
            wheels_in_contact=tuple(down),
            cop=np.array(cop, dtype=float),
            push_force=np.array(self._push_now, dtype=float),
            fallen=self._fallen,
        )

    def _edge_of(self, down: list[str]) -> str | None:
        if len(down) != 2:
            return None
        for name in AXIS_NAMES:
            if set(self.robot.axis(name).wheels) == set(down):
                return name
        return None

    def _tilt_rate_world(self, axis: str, omega) -> float:
        """ψ̇ about ``axis`` from the world angular velocity ``omega`` and the cached base pose."""
        u = self._world_dir(self._axis_dirs[axis])
        return omega[0] * u[0] + omega[1] * u[1] + omega[2] * u[2]

    def _world_dir(self, local) -> tuple[float, float, float]:
        R, (x, y, z) = self._R, local
        return (
            R[0] * x + R[1] * y + R[2] * z,
            R[3] * x + R[4] * y + R[5] * z,
            R[6] * x + R[7] * y + R[8] * z,
        )

    def _after_substep(self, omega) -> None:
        """Contact events and the fall check, after a physics step (``omega``: the base angular velocity
        before it, world, rad/s: a touchdown records the tilt rate just before the impact)."""
        down = self._wheels_down()
        prev = self._contact_set
        if len(prev) == 3 and len(down) == 2:
            axis = self._edge_of(down)
            if axis is not None:
                self.events.append(ContactEvent(t=self._t, kind="liftoff", axis=axis, psi_dot=0.0))
        elif len(prev) == 2 and len(down) == 3:
            axis = self._edge_of(prev)
            if axis is not None:
                rate = min(self._tilt_rate_world(axis, omega), 0.0)
                self.last_impact_rate = rate
                self.events.append(ContactEvent(t=self._t, kind="touchdown", axis=axis, psi_dot=rate))
        self._contact_set = down
        self._contact_mask = self._loaded
        if not self._fallen:
            cos_tilt = self._world_dir(self._base_z)[2]
            if self._touching or cos_tilt < self._cos_fallen:
                self._fallen = True
                # lying on the ground: the base (and its wheels) get the ground friction of the body
                self._p.changeDynamics(
                    self._body, -1, lateralFriction=self.config.friction, physicsClientId=self._cid
                )
                axis = self._edge_of(prev) or self._leaning_edge()
                self.events.append(
                    ContactEvent(
                        t=self._t, kind="fall", axis=axis, psi_dot=self._tilt_rate_world(axis, self._ang)
                    )
                )

    def _base_axes(self) -> tuple[tuple[float, float, float], ...]:
        """The base (``Tibia``) frame's x, y, z axes in the world, from the cached pose."""
        return tuple(self._world_dir(a) for a in self._base_axes_local)

    def _leaning_edge_index(self, up_x: float, up_y: float) -> int:
        """Index (in AXIS_NAMES) of the edge the base leans over most: the largest tilt angle, i.e. the
        largest −n · up_xy with ``up`` the world up in the base frame."""
        best, best_value = 0, -math.inf
        for k, (nx, ny) in enumerate(self._edge_normals_t):
            value = -(nx * up_x + ny * up_y)
            if value > best_value:
                best, best_value = k, value
        return best

    def _leaning_edge(self) -> str:
        x, y, z = self._base_axes()
        return AXIS_NAMES[self._leaning_edge_index(x[2], y[2])]

    def _add_sample(self) -> None:
        self._samples.append(self._sample())
        self._truth_cache = None

    def _sample(self) -> _Sample:
        """Bar positions of the two CoMs, base angular velocity and heading at the current time.

        The swing rotation S takes the vertical to the base z axis (axis k = ẑ × z_b, angle θ); the
        CoMs are rotated by S⁻¹ about the line through the centres of the two wheels of the edge the
        base leans over (the pivot of sphere wheels), and the heading is that of S⁻¹ · x_b.
        """
        R, (p0, p1, p2) = self._R, self._pos
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
        x, y, z = self._b_local
        bx, by, bz = (
            p0 + r00 * x + r01 * y + r02 * z,
            p1 + r10 * x + r11 * y + r12 * z,
            p2 + r20 * x + r21 * y + r22 * z,
        )
        states = self._p.getLinkStates(self._body, self._upper_indices, physicsClientId=self._cid)
        cx = cy = cz = 0.0
        for m, st in zip(self._upper_masses, states, strict=True):
            q = st[0]
            cx, cy, cz = cx + m * q[0], cy + m * q[1], cz + m * q[2]
        inv_m = 1.0 / self._upper_mass
        cx, cy, cz = cx * inv_m, cy * inv_m, cz * inv_m
        xb, yb, zb = self._base_axes()
        kx, ky = -zb[1], zb[0]  # ẑ × z_b
        sin_t = math.hypot(kx, ky)
        hx, hy = xb[0], xb[1]  # heading axis (the base x axis) before un-rotating
        if sin_t > 1e-12:
            kx, ky = kx / sin_t, ky / sin_t
            cos_t = zb[2]
            w1, w2 = self._edge_wheels[self._leaning_edge_index(xb[2], yb[2])]
            (ax, ay, az), (ex, ey, ez) = self._wheel_centres[w1], self._wheel_centres[w2]
            x, y, z = 0.5 * (ax + ex), 0.5 * (ay + ey), 0.5 * (az + ez)  # the pivot: the centres' middle
            px, py, pz = (
                p0 + r00 * x + r01 * y + r02 * z,
                p1 + r10 * x + r11 * y + r12 * z,
                p2 + r20 * x + r21 * y + r22 * z,
            )
            # Rodrigues by −θ about (kx, ky, 0): v cosθ − (k × v) sinθ + k (k·v)(1 − cosθ), (x, y) only
            vc = 1.0 - cos_t
            out = []
            for vx, vy, vz in ((bx - px, by - py, bz - pz), (cx - px, cy - py, cz - pz), xb):
                kv = (kx * vx + ky * vy) * vc
                out.append((vx * cos_t - ky * vz * sin_t + kx * kv, vy * cos_t + kx * vz * sin_t + ky * kv))
            (rbx, rby), (rcx, rcy), (hx, hy) = out
            b_bar, c_bar = (px + rbx, py + rby), (px + rcx, py + rcy)
        else:
            b_bar, c_bar = (bx, by), (cx, cy)
        yaw = math.atan2(hy, hx)
        if self._samples:
            prev = self._samples[-1].yaw
            yaw = prev + (yaw - prev + math.pi) % (2 * math.pi) - math.pi
        return _Sample(t=self._t, b=b_bar, c=c_bar, omega=self._ang, yaw=yaw)
