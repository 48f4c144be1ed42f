"""Pepper's link table (masses, CoMs, inertias, joints) and its forward kinematics, rooted anywhere.

The table (``configs/robots/pepper_links.yaml``, read by :mod:`toolbox.model.link_table`) is rooted at
the torso as in the source. The wheeled base is the link ``Tibia``: :func:`forward_kinematics` walks the
tree from any root, traversing a joint backwards (child → parent) with the inverse of its transform, so
that the frames of all links are expressed in the frame of the chosen root.

:func:`base_geometry` derives from it, in a posture (default: StandInit), what the reduced models use:

* the **two-mass split** of the paper: m_b = ``Tibia`` + three wheels with l the height of their CoM
  above the ground, m_c = every other link with h the height of their CoM;
* the **wheel contact points** (wheel centre minus the wheel radius along the vertical) and the
  **distance d** of each edge of the wheel triangle from the ground projection of the base CoM;
* the whole-body CoM.

Frames and units: SI (m, kg, kg·m², rad). URDF conventions: a joint's transform is
``T(origin_xyz) · R(origin_rpy) · R(axis, q)`` (revolute/continuous; prismatic translates along the
axis), with ``R(rpy) = Rz(yaw) · Ry(pitch) · Rx(roll)``; a link's CoM and inertia are in the link's own
frame. The **ground frame** of :class:`BaseGeometry` is the root (``Tibia``) frame translated down to
the ground (z = 0 where the lowest wheel touches), x forward, y left, z up. The ``Tibia`` frame is
horizontal when the three wheels stand on flat ground (its wheel centres are at the same height).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from toolbox.model.link_table import (  # noqa: F401  (the table's names, re-exported)
    DEFAULT_LINKS_PATH,
    JOINT_TYPES,
    Inertia,
    Joint,
    JointLimit,
    Link,
    LinkTable,
    MobileBase,
    axis_angle_matrix,
    invert_transform,
    load_link_table,
    make_transform,
    matrix_rpy,
    parse_link_table,
    rpy_matrix,
)

# ------------------------------------------------------------------------------------------------
# Forward kinematics from any root
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TreeEdge:
    """One step of the walk from the root: reach ``link`` from ``via`` through ``joint``.

    ``inverted`` is True when the joint is traversed child → parent (``link`` is the joint's parent in
    the table): then T_link = T_via · (joint transform)⁻¹.
    """

    link: str
    via: str
    joint: Joint
    inverted: bool


def tree_walk(table: LinkTable, root: str | None = None) -> list[TreeEdge]:
    """Breadth-first walk of the table's tree from ``root`` (default: the mobile base), over links and
    massless frames; the root itself is not listed."""
    root = table.mobile_base.root if root is None else root
    if root not in table.links and root not in table.frames:
        raise ValueError(f"root must be a link of the table, got {root!r}")
    adjacency: dict[str, list[tuple[Joint, bool]]] = {}
    for j in table.joints.values():
        adjacency.setdefault(j.parent, []).append((j, False))
        adjacency.setdefault(j.child, []).append((j, True))
    edges: list[TreeEdge] = []
    seen, queue = {root}, [root]
    while queue:
        node = queue.pop(0)
        for j, inverted in adjacency.get(node, []):
            other = j.parent if inverted else j.child
            if other in seen:
                continue
            seen.add(other)
            edges.append(TreeEdge(link=other, via=node, joint=j, inverted=inverted))
            queue.append(other)
    return edges


def forward_kinematics(
    table: LinkTable,
    posture: Mapping[str, float] | str | None = "StandInit",
    root: str | None = None,
    root_pose: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Pose (4×4) of every link frame (and massless frame) in the frame of ``root``.

    Args:
        table: the link table.
        posture: joint positions by name (unlisted joints at 0), a posture name, or None (all zeros).
        root: the link whose frame is the reference (default: the mobile base ``Tibia``).
        root_pose: optional pose of the root frame in the world (4×4); the result is then in the world.
    """
    q = _posture_values(table, posture)
    root = table.mobile_base.root if root is None else root
    frames = {root: np.eye(4) if root_pose is None else np.asarray(root_pose, float)}
    for e in tree_walk(table, root):
        T = e.joint.transform(q.get(e.joint.name, 0.0))
        frames[e.link] = frames[e.via] @ (invert_transform(T) if e.inverted else T)
    return frames


def _posture_values(table: LinkTable, posture: Mapping[str, float] | str | None) -> dict[str, float]:
    if posture is None:
        return {}
    if isinstance(posture, str):
        return table.posture(posture)
    unknown = [name for name in posture if name not in table.joints]
    if unknown:
        raise ValueError(f"posture names unknown joints {unknown}")
    return {k: float(v) for k, v in posture.items()}


def link_coms(table: LinkTable, frames: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """CoM position (3,) of every link, in the frame the ``frames`` are expressed in."""
    return {
        name: (frames[name] @ np.append(np.asarray(link.com_xyz, float), 1.0))[:3]
        for name, link in table.links.items()
    }


def mass_center(
    table: LinkTable, coms: Mapping[str, np.ndarray], names: Iterable[str]
) -> tuple[float, np.ndarray]:
    """Total mass (kg) and CoM (3,) of the links ``names`` given their CoM positions ``coms``."""
    names = list(names)
    masses = np.array([table.links[n].mass for n in names])
    points = np.array([coms[n] for n in names])
    total = float(masses.sum())
    return total, masses @ points / total


def point_in_frame(frames: Mapping[str, np.ndarray], link: str, point: Iterable[float]) -> np.ndarray:
    """A point given in ``link``'s frame, expressed in the frames' reference frame."""
    return (frames[link] @ np.append(np.asarray(list(point), float), 1.0))[:3]


# ------------------------------------------------------------------------------------------------
# Derived base geometry (the reduced models' parameters)
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BaseGeometry:
    """What the reduced models take from the link table, in one posture, in the **ground frame** (the
    ``Tibia`` frame translated down to the ground: z = 0 at the wheel contacts, x forward, y left).

    Attributes:
        posture: the joint positions used.
        m_b, l: mass of the mobile base (root + three wheels), kg, and height of its CoM, m.
        m_c, h: mass of every other link, kg, and height of their CoM, m.
        total_mass: m_b + m_c, kg.
        base_com, upper_com, whole_com: CoMs (3,), ground frame, m.
        ground_height: height of the root (``Tibia``) frame above the ground, m.
        wheel_centres, wheel_contacts: by toolbox wheel name, (3,) ground frame, m.
        wheel_headings: yaw of each wheel's axle frame in the root frame, rad.
        wheel_axles, rolling_directions: unit horizontal vectors (2,) in the base frame: the axle
            direction, and the rolling direction ẑ × axle (perpendicular to the axle; the direction
            along which the wheel drives the ground, see :func:`rolling_direction`).
        wheel_radius: m.
    """

    posture: dict[str, float]
    m_b: float
    l: float
    m_c: float
    h: float
    total_mass: float
    base_com: np.ndarray
    upper_com: np.ndarray
    whole_com: np.ndarray
    ground_height: float
    wheel_centres: dict[str, np.ndarray]
    wheel_contacts: dict[str, np.ndarray]
    wheel_headings: dict[str, float]
    wheel_axles: dict[str, np.ndarray]
    rolling_directions: dict[str, np.ndarray]
    wheel_radius: float

    def wheel_positions_from_base_com(self) -> dict[str, np.ndarray]:
        """Wheel contact points (x, y) relative to the ground projection of the base CoM, m (the base
        frame of :class:`~toolbox.model.config.RobotConfig`)."""
        return {w: p[:2] - self.base_com[:2] for w, p in self.wheel_contacts.items()}

    def edge_distance(self, wheel_a: str, wheel_b: str, origin: np.ndarray | None = None) -> float:
        """Distance (m) from ``origin`` (x, y in the ground frame; default: the base CoM projection) to
        the line through the contact points of two wheels."""
        o = self.base_com[:2] if origin is None else np.asarray(origin, float)
        pa, pb = self.wheel_contacts[wheel_a][:2], self.wheel_contacts[wheel_b][:2]
        t = (pb - pa) / np.linalg.norm(pb - pa)
        rel = o - pa
        return float(abs(rel[0] * t[1] - rel[1] * t[0]))

    def static_wheel_loads(self, gravity: float = 9.81) -> dict[str, float]:
        """Normal force of each wheel (N) standing still on flat ground (statics of three points)."""
        names = list(self.wheel_contacts)
        A = np.array(
            [
                [1.0] * 3,
                [self.wheel_contacts[w][0] for w in names],
                [self.wheel_contacts[w][1] for w in names],
            ]
        )
        weight = self.total_mass * gravity
        rhs = weight * np.array([1.0, self.whole_com[0], self.whole_com[1]])
        return dict(zip(names, np.linalg.solve(A, rhs).tolist(), strict=True))


def rolling_direction(axle: np.ndarray) -> np.ndarray:
    """Rolling direction (2,) of a wheel with horizontal unit ``axle`` (2,): ``ẑ × axle`` = (−a_y, a_x)."""
    return np.array([-float(axle[1]), float(axle[0])])


def base_geometry(table: LinkTable, posture: Mapping[str, float] | str | None = "StandInit") -> BaseGeometry:
    """Two-mass split, wheel contacts and CoMs in a posture (see :class:`BaseGeometry`).

    The ground is where the wheels touch: the lowest wheel contact point (wheel centre minus the wheel
    radius along the root frame's z, vertical when standing).
    """
    q = _posture_values(table, posture)
    frames = forward_kinematics(table, q)
    coms = link_coms(table, frames)
    mb = table.mobile_base
    wheel_links = table.wheel_links()
    centres = {w: frames[link][:3, 3].copy() for w, link in wheel_links.items()}
    ground_z = min(c[2] for c in centres.values()) - mb.wheel_radius
    shift = np.array([0.0, 0.0, -ground_z])
    base_names = table.base_links()
    upper_names = [n for n in table.links if n not in base_names]
    m_b, b = mass_center(table, coms, base_names)
    m_c, c = mass_center(table, coms, upper_names)
    total, g = mass_center(table, coms, table.links)
    headings, axles, rolls = {}, {}, {}
    for w, link in wheel_links.items():
        joint = table.joints[mb.wheel_joints[w]]
        a = frames[link][:3, :3] @ np.asarray(joint.axis, float)
        a2 = a[:2] / np.linalg.norm(a[:2])
        headings[w] = float(joint.origin_rpy[2])
        axles[w] = a2
        rolls[w] = rolling_direction(a2)
    return BaseGeometry(
        posture=q,
        m_b=m_b,
        l=float(b[2] - ground_z),
        m_c=m_c,
        h=float(c[2] - ground_z),
        total_mass=total,
        base_com=b + shift,
        upper_com=c + shift,
        whole_com=g + shift,
        ground_height=float(-ground_z),
        wheel_centres={w: p + shift for w, p in centres.items()},
        wheel_contacts={w: p + shift - np.array([0.0, 0.0, mb.wheel_radius]) for w, p in centres.items()},
        wheel_headings=headings,
        wheel_axles=axles,
        rolling_directions=rolls,
        wheel_radius=mb.wheel_radius,
    )


# ------------------------------------------------------------------------------------------------
# Fast CoM of a group of links as a function of a few joints (the rest frozen in a posture)
# ------------------------------------------------------------------------------------------------


class LumpedChain:
    """CoM of a set of links as a function of a few joints, the others frozen in a posture.

    The tree (rooted at ``root``) is cut at the free joints into rigid groups; each group's mass and
    CoM are lumped once, in the frame of the group's root link. Evaluating the CoM then costs one
    transform per free joint: fast enough for an inverse-kinematics iteration in a control loop.

    Args:
        table: the link table.
        free_joints: names of the joints left free (evaluated by :meth:`com`).
        links: the links whose CoM is wanted.
        posture: positions of the frozen joints (name, mapping or None).
        root: reference frame (default: the mobile base).
    """

    def __init__(
        self,
        table: LinkTable,
        free_joints: Iterable[str],
        links: Iterable[str],
        posture: Mapping[str, float] | str | None = "StandInit",
        root: str | None = None,
    ):
        self.free_joints = tuple(free_joints)
        for name in self.free_joints:
            if name not in table.joints or not table.joints[name].movable:
                raise ValueError(f"free joint {name!r} is not a movable joint of the table")
        wanted = list(dict.fromkeys(links))  # deterministic order: sums must not depend on the hash seed
        q = _posture_values(table, posture)
        walk = tree_walk(table, root)
        root = table.mobile_base.root if root is None else root
        # group of each link: the latest free joint on its path from the root
        group_of: dict[str, int] = {root: -1}
        # for each free joint: (parent group, transform from the parent group's frame to the joint's
        # parent side, joint, inverted)
        self._steps: list[tuple[int, np.ndarray, Joint, bool]] = []
        self._value_index: list[int] = []  # position of each step's joint in ``free_joints``
        local: dict[str, np.ndarray] = {root: np.eye(4)}  # link frame in its group's frame
        for e in walk:
            if e.joint.name in self.free_joints:
                self._steps.append((group_of[e.via], local[e.via], e.joint, e.inverted))
                self._value_index.append(self.free_joints.index(e.joint.name))
                group_of[e.link] = len(self._steps) - 1
                local[e.link] = np.eye(4)
            else:
                T = e.joint.transform(q.get(e.joint.name, 0.0))
                group_of[e.link] = group_of[e.via]
                local[e.link] = local[e.via] @ (invert_transform(T) if e.inverted else T)
        if len(self._steps) != len(self.free_joints):
            raise ValueError("every free joint must be reachable from the root")
        n = len(self._steps)
        self._mass = np.zeros(n + 1)
        self._moment = np.zeros((n + 1, 3))  # Σ m·com in the group frame (index -1 → root group)
        for name in wanted:
            link = table.links[name]
            com = (local[name] @ np.append(np.asarray(link.com_xyz, float), 1.0))[:3]
            g = group_of[name]
            self._mass[g] += link.mass
            self._moment[g] += link.mass * com
        self.mass = float(self._mass.sum())
        if self.mass <= 0.0:
            raise ValueError("links must contain at least one link with mass")

    def com(self, values: Iterable[float]) -> np.ndarray:
        """CoM (3,) of the links in the root frame for the free joints at ``values`` (their order)."""
        values = list(values)
        if len(values) != len(self.free_joints):
            raise ValueError(f"expected {len(self.free_joints)} joint values, got {len(values)}")
        group_frames: list[np.ndarray] = []
        total = self._moment[-1].copy()
        for (parent, offset, joint, inverted), k in zip(self._steps, self._value_index, strict=True):
            qv = values[k]
            base = np.eye(4) if parent == -1 else group_frames[parent]
            T = joint.transform(qv)
            F = base @ offset @ (invert_transform(T) if inverted else T)
            group_frames.append(F)
        for g, F in enumerate(group_frames):
            total += F[:3, :3] @ self._moment[g] + self._mass[g] * F[:3, 3]
        return total / self.mass

    def jacobian(self, values: Iterable[float], step: float = 1e-6) -> np.ndarray:
        """∂com/∂q (3, n_free) by central differences."""
        values = np.asarray(list(values), float)
        J = np.zeros((3, len(values)))
        for k in range(len(values)):
            dq = np.zeros(len(values))
            dq[k] = step
            J[:, k] = (self.com(values + dq) - self.com(values - dq)) / (2 * step)
        return J


def scaled_bodies(
    table: LinkTable,
    posture: Mapping[str, float] | str | None,
    *,
    base_mass_scale: float = 1.0,
    base_com_shift: float = 0.0,
    upper_body_mass_scale: float = 1.0,
    upper_body_com_shift: float = 0.0,
) -> LinkTable:
    """A copy of ``table`` whose two bodies of the two-mass split (:func:`base_geometry`) are heavier or
    lighter and higher or lower: every link of a body has its mass and inertia multiplied by the body's
    scale and its CoM moved by the body's shift (m) along the vertical of the posture (the root
    frame's z), so that the body's mass is scaled and its CoM height shifted exactly, its horizontal
    position and the kinematics (joints, frames) unchanged. The identity (scales 1, shifts 0) returns
    ``table`` itself."""
    import dataclasses

    if (base_mass_scale, base_com_shift, upper_body_mass_scale, upper_body_com_shift) == (1.0, 0.0, 1.0, 0.0):
        return table
    frames = forward_kinematics(table, _posture_values(table, posture))
    base = set(table.base_links())
    links = {}
    for name, link in table.links.items():
        scale, shift = (
            (base_mass_scale, base_com_shift)
            if name in base
            else (upper_body_mass_scale, upper_body_com_shift)
        )
        up_in_link = frames[name][:3, :3].T @ np.array([0.0, 0.0, shift])
        inertia = dataclasses.replace(
            link.inertia,
            **{f.name: getattr(link.inertia, f.name) * scale for f in dataclasses.fields(link.inertia)},
        )
        links[name] = dataclasses.replace(
            link,
            mass=link.mass * scale,
            com_xyz=tuple(float(v) for v in np.asarray(link.com_xyz, float) + up_in_link),
            inertia=inertia,
        )
    return dataclasses.replace(table, links=links, _parent_joint={})


def moved_wheels(
    table: LinkTable,
    posture: Mapping[str, float] | str | None,
    positions: Mapping[str, Iterable[float]],
) -> LinkTable:
    """A copy of ``table`` whose wheels touch the ground at ``positions``: toolbox wheel name → contact
    point (x, y), m, relative to the ground projection of the base CoM, in the base frame (the
    convention of :attr:`~toolbox.model.config.RobotConfig.wheels`), as :func:`base_geometry` then
    finds them in ``posture``.

    Each wheel's joint origin is moved horizontally (in the root frame of the posture, so that the
    wheel stays at its height and keeps its heading); its link moves with it, mass, inertia and shape
    included. The base CoM (root + wheels) moves with the wheels' masses, so the moves solve
    ``Δ_i − (Σ_j m_j Δ_j) / m_b = e_i`` (``e_i`` the wanted change of wheel *i* relative to the CoM):
    ``Σ_j m_j Δ_j = Σ_j m_j e_j / (1 − Σ_j m_j / m_b)``. Raises ValueError if the names are not the
    table's wheels or a position is not two finite numbers."""
    import dataclasses

    wheels = table.wheel_links()
    if set(positions) != set(wheels):
        raise ValueError(f"wheel positions must name the wheels {sorted(wheels)}, got {sorted(positions)}")
    target = {w: np.asarray(list(v), dtype=float) for w, v in positions.items()}
    for w, v in target.items():
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"wheel position {w!r} must be two finite numbers (x, y) in m, got {v.tolist()}")
    geometry = base_geometry(table, posture)
    now = geometry.wheel_positions_from_base_com()
    error = {w: target[w] - now[w] for w in wheels}
    masses = {w: table.links[link].mass for w, link in wheels.items()}
    moment = sum(masses[w] * error[w] for w in wheels) / (1.0 - sum(masses.values()) / geometry.m_b)
    frames = forward_kinematics(table, _posture_values(table, posture))
    joints = dict(table.joints)
    for w in wheels:
        delta = error[w] + moment / geometry.m_b
        joint = table.joints[table.mobile_base.wheel_joints[w]]
        in_parent = frames[joint.parent][:3, :3].T @ np.array([delta[0], delta[1], 0.0])
        xyz = tuple(float(v) for v in np.asarray(joint.origin_xyz, float) + in_parent)
        joints[joint.name] = dataclasses.replace(joint, origin_xyz=xyz)
    return dataclasses.replace(table, joints=joints, _parent_joint={})
