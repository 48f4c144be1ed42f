"""Robot quantities derived once from a :class:`~toolbox.model.config.RobotConfig`.

* the two-mass parameters of the reduced models;
* the support polygon (the wheel triangle) as half-planes ``A_i · q ≤ b_i`` in the base frame,
  optionally shrunk by the safety margin;
* the three tilt axes, each with its outward normal (the *tilt direction*: positive ψ tilts the robot
  toward it) and its distance ``d`` to the base CoM projection.

Frames: base frame x forward, y left, origin at the ground projection of the base CoM. Angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolbox.model.config import AXIS_NAMES, RobotConfig
from toolbox.model.equations import TwoMassParameters


@dataclass(frozen=True)
class TiltAxisGeometry:
    """One edge of the support triangle.

    Attributes:
        name: 'front', 'left' or 'right'.
        wheels: the two wheels that stay on the ground when tilting about this edge.
        d: distance from the base CoM projection to the edge, m (from the config, checked to 1 mm).
        normal: outward unit normal of the edge in the base frame (the tilt direction x of (3)–(7)).
        normal_angle: angle of ``normal`` in the base frame, rad (0 for the front axis).
    """

    name: str
    wheels: tuple[str, str]
    d: float
    normal: np.ndarray
    normal_angle: float


@dataclass(frozen=True)
class SupportPolygon:
    """Convex polygon as half-planes ``normals @ q ≤ offsets`` (base frame, m)."""

    normals: np.ndarray  # (n_edges, 2) unit outward normals
    offsets: np.ndarray  # (n_edges,)

    def contains(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """True if the point ``q`` (base frame) is inside, within ``tol`` m."""
        return bool(np.all(self.normals @ np.asarray(q, float) <= self.offsets + tol))

    def shrunk(self, margin: float) -> SupportPolygon:
        """The polygon with every edge moved inward by ``margin`` m."""
        return SupportPolygon(self.normals.copy(), self.offsets - margin)


class Robot:
    """Derived robot model: parameters, support polygon and tilt axes, from a validated config."""

    def __init__(self, config: RobotConfig):
        self.config = config
        self.params = TwoMassParameters(
            m_b=config.base.mass,
            l=config.base.com_height,
            m_c=config.upper_body.mass,
            h=config.upper_body.com_height,
            g=config.gravity,
        )
        pos = {k: np.asarray(v, float) for k, v in config.wheels.positions.items()}
        self.wheel_positions = pos
        axes: dict[str, TiltAxisGeometry] = {}
        normals, offsets = [], []
        for name in AXIS_NAMES:
            ax = config.tilt_axes[name]
            p1, p2 = pos[ax.wheels[0]], pos[ax.wheels[1]]
            t = (p2 - p1) / np.linalg.norm(p2 - p1)
            n = np.array([t[1], -t[0]])
            if n @ p1 < 0:  # outward: away from the base centre (origin)
                n = -n
            axes[name] = TiltAxisGeometry(
                name=name, wheels=tuple(ax.wheels), d=ax.d, normal=n, normal_angle=math.atan2(n[1], n[0])
            )
            normals.append(n)
            offsets.append(float(n @ p1))
        self.tilt_axes = axes
        self.support_polygon = SupportPolygon(np.array(normals), np.array(offsets))
        self.cop_polygon = self.support_polygon.shrunk(config.support_margin)
        self.limits = config.limits

    def axis(self, name: str) -> TiltAxisGeometry:
        """The tilt axis called ``name``; raises ValueError naming the allowed names."""
        if name not in self.tilt_axes:
            raise ValueError(f"axis must be one of {list(AXIS_NAMES)}, got {name!r}")
        return self.tilt_axes[name]

    def reach_along(self, direction: np.ndarray) -> float:
        """Largest |c − b| along a unit ``direction`` of the base frame that stays in the reach box, m.

        The reach of (26) along the tilt direction: distance from the centre of the box
        ``|x| ≤ k_x, |y| ≤ k_y`` to its boundary along ``direction``.
        """
        kx, ky = self.limits.upper_body_reach
        ux, uy = abs(float(direction[0])), abs(float(direction[1]))
        cands = [k / u for k, u in ((kx, ux), (ky, uy)) if u > 1e-12]
        return min(cands)
