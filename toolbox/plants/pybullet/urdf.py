"""A URDF of Pepper built from the link table, re-rooted at the mobile base, with primitive shapes.

The table (:mod:`toolbox.model.kinematics`) is rooted at the torso as in the source URDF. A wheeled
simulation needs the mobile base (``Tibia``) as the floating base, so the chain ``Tibia → Pelvis → Hip
→ torso`` is inverted. Re-rooting a URDF joint ``J`` (parent ``L``, child ``V``, origin ``O``, axis
``a``), with ``V`` already placed: the original relation ``T_V = T_L · O · M(a, q)`` gives
``T_L = T_V · M(−a, q) · O⁻¹``. A URDF joint rotates at its child's frame, so the new joint has origin
``Δ_V`` (the original ``V`` frame in the new ``V`` frame), axis ``−a`` and the same position ``q`` and
limits; the new ``L`` frame sits at the joint, and the original ``L`` frame is ``L_new · Δ_L`` with
``Δ_L = O⁻¹``. Joints traversed forward keep their axis, with origin ``Δ_V · O`` and ``Δ_L = I``.
Every link's inertial origin and shapes, given in its original frame, are moved by ``Δ_L``. Joint
positions are therefore the table's (and the real robot's) joint positions.

Shapes: no meshes exist, so each link gets boxes, cylinders or spheres sized from the link geometry
(:data:`LINK_SHAPES`, in the original link frames); the three wheels are spheres of the wheel radius.
Links lighter than ``min_link_mass`` whose whole subtree is lighter too (the hands' 2 mg finger
phalanges and grippers) and massless frames (the source's ``base_link``) are left out: their total mass
(60 mg) is listed in :attr:`UrdfModel.dropped_links`.

Frames and units: SI; URDF conventions (see :mod:`toolbox.model.kinematics`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from toolbox.model.kinematics import (
    LinkTable,
    TreeEdge,
    invert_transform,
    make_transform,
    matrix_rpy,
    rpy_matrix,
    tree_walk,
)

WheelJointType = Literal["fixed", "continuous"]


@dataclass(frozen=True)
class Shape:
    """A primitive shape in a link's original frame.

    Attributes:
        kind: 'box' (``size`` = x, y, z lengths), 'cylinder' (``size`` = radius, length, along its z)
            or 'sphere' (``size`` = (radius,)).
        size: dimensions, m.
        xyz, rpy: pose of the shape in the link frame, m and rad.
    """

    kind: Literal["box", "cylinder", "sphere"]
    size: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


_ALONG_X = (0.0, math.pi / 2, 0.0)  # a cylinder's z axis turned onto the link's x axis


def _arm(side: float) -> dict[str, list[Shape]]:
    """Shapes of one arm (``side`` = +1 left, −1 right), link names without their prefix."""
    return {
        "Shoulder": [Shape("sphere", (0.045,), (0.0, -0.01 * side, 0.0))],
        "Bicep": [Shape("cylinder", (0.04, 0.16), (0.09, 0.01 * side, 0.0), _ALONG_X)],
        "Elbow": [Shape("sphere", (0.035,), (-0.015, 0.0, 0.0))],
        "ForeArm": [Shape("cylinder", (0.032, 0.14), (0.07, 0.0, 0.0), _ALONG_X)],
        "wrist": [Shape("box", (0.09, 0.05, 0.035), (0.05, 0.0, 0.0))],
    }


def _link_shapes() -> dict[str, list[Shape]]:
    shapes: dict[str, list[Shape]] = {
        # torso: from the hip roll joint (z = −0.139) to the neck (z = 0.17), shoulders at y = ±0.15
        "torso": [Shape("box", (0.17, 0.24, 0.30), (-0.02, 0.0, 0.01))],
        "Neck": [Shape("cylinder", (0.03, 0.05), (0.0, 0.0, -0.02))],
        "Head": [Shape("sphere", (0.105,), (0.0, 0.0, 0.11))],
        "Hip": [Shape("cylinder", (0.065, 0.08), (0.0, 0.0, -0.04))],
        # thigh from the hip pitch joint down to the knee (z = −0.268)
        "Pelvis": [Shape("cylinder", (0.065, 0.268), (0.0, 0.0, -0.134))],
        # shin from the knee down, then the base skirt around the wheels (bottom at the axle height,
        # 0.07 m above the ground: the base touches the ground at ~0.55-0.6 rad of tilt)
        "Tibia": [
            Shape("cylinder", (0.075, 0.17), (0.0, 0.0, -0.085)),
            Shape("cylinder", (0.215, 0.09), (-0.02, 0.0, -0.215)),
        ],
    }
    for prefix, side in (("L", 1.0), ("R", -1.0)):
        for name, s in _arm(side).items():
            shapes[
                (prefix.lower() if name == "wrist" else prefix) + ("_" if name == "wrist" else "") + name
            ] = s
    return shapes


LINK_SHAPES: dict[str, list[Shape]] = _link_shapes()
"""Collision and visual primitives of each link of Pepper, in the link's original frame (plausible
sizes: the torso box spans the hip roll joint to the neck and the shoulders, the legs are cylinders
between the joints, the base skirt encloses the wheels; links not listed get a sphere at their CoM
sized from their inertia)."""

_COLORS = {"wheel": "0.15 0.15 0.15 1", "base": "0.8 0.8 0.85 1", "body": "0.95 0.95 0.95 1"}


@dataclass(frozen=True)
class UrdfModel:
    """A generated URDF and what a simulator needs to know about it.

    Attributes:
        xml: the URDF document.
        root: the root link (the floating base).
        links: names of the links in the URDF (document order, root first).
        joints: names of the joints in the URDF.
        frame_offsets: table link name → Δ_L (4×4): the table's (original) link frame expressed in the
            URDF frame of the link it belongs to (``body_of``). A point ``x`` of the original frame is at
            ``Δ_L · x`` there.
        body_of: table link name → the URDF link holding it (itself unless merged).
        dropped_links: links of the table left out (too light, or massless frames) → their mass, kg.
        wheel_links: toolbox wheel name → wheel link name.
    """

    xml: str
    root: str
    links: tuple[str, ...]
    joints: tuple[str, ...]
    frame_offsets: dict[str, np.ndarray]
    dropped_links: dict[str, float]
    wheel_links: dict[str, str]
    body_of: dict[str, str]

    def write(self, path: str | Path) -> Path:
        """Write the URDF to ``path``; returns the path."""
        p = Path(path)
        p.write_text(self.xml)
        return p


def _fmt(values) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


def _origin(parent: ET.Element, T: np.ndarray) -> None:
    ET.SubElement(parent, "origin", xyz=_fmt(T[:3, 3]), rpy=_fmt(matrix_rpy(T[:3, :3])))


def _geometry(parent: ET.Element, shape: Shape) -> None:
    geom = ET.SubElement(parent, "geometry")
    if shape.kind == "box":
        ET.SubElement(geom, "box", size=_fmt(shape.size))
    elif shape.kind == "cylinder":
        ET.SubElement(geom, "cylinder", radius=f"{shape.size[0]:.17g}", length=f"{shape.size[1]:.17g}")
    else:
        ET.SubElement(geom, "sphere", radius=f"{shape.size[0]:.17g}")


def _default_shape(table: LinkTable, name: str) -> Shape:
    link = table.links[name]
    moments = np.linalg.eigvalsh(link.inertia.matrix())
    radius = math.sqrt(2.5 * float(np.mean(moments)) / link.mass)  # solid sphere of the same inertia
    return Shape("sphere", (min(max(radius, 0.01), 0.1),), link.com_xyz)


def build_urdf(
    table: LinkTable,
    root: str | None = None,
    *,
    wheel_joint_type: WheelJointType = "continuous",
    min_link_mass: float = 1e-3,
    name: str = "pepper",
    shapes: dict[str, list[Shape]] | None = None,
    frozen_joints: Mapping[str, float] | None = None,
    merge_fixed: bool = False,
) -> UrdfModel:
    """Write the URDF of the link table rooted at ``root`` (default: the mobile base ``Tibia``).

    Args:
        table: the link table.
        root: the root link of the URDF (the floating base in a simulator).
        wheel_joint_type: 'continuous' (as in the table) or 'fixed' (wheels welded to the base, for a
            simulation that drives the base with forces at the contacts).
        min_link_mass: links lighter than this (kg) whose whole subtree is lighter too are left out.
        name: the robot name of the URDF.
        shapes: primitives by link name (default :data:`LINK_SHAPES`); wheels are always spheres of the
            wheel radius.
        frozen_joints: joints written as 'fixed' at the given position (rad or m), e.g. the arms held in
            a posture.
        merge_fixed: True to lump every link behind a fixed joint (frozen joints, fixed wheels) into
            its parent: one URDF link with the composite mass, CoM and inertia (parallel axis theorem)
            and all the shapes. (PyBullet's own ``URDF_MERGE_FIXED_LINKS`` gets the composite CoM wrong
            for re-rooted chains, 13 cm off for the base: do not use it.)
    """
    if wheel_joint_type not in ("fixed", "continuous"):
        raise ValueError(f"wheel_joint_type must be 'fixed' or 'continuous', got {wheel_joint_type!r}")
    root = table.mobile_base.root if root is None else root
    if root not in table.links:
        raise ValueError(f"root must be a link of the table, got {root!r}")
    shapes = LINK_SHAPES if shapes is None else shapes
    walk = tree_walk(table, root)
    wheel_links = table.wheel_links()
    wheel_joint_names = set(table.mobile_base.wheel_joints.values())
    frozen = dict(frozen_joints or {})
    for jname in frozen:
        if jname not in table.joints or not table.joints[jname].movable:
            raise ValueError(f"frozen joint {jname!r} is not a movable joint of the table")

    # subtree masses in the re-rooted tree, to drop light leaves
    children: dict[str, list[str]] = {}
    for e in walk:
        children.setdefault(e.via, []).append(e.link)

    def subtree_mass(link: str) -> float:
        own = table.links[link].mass if link in table.links else 0.0
        return own + sum(subtree_mass(c) for c in children.get(link, []))

    dropped: dict[str, float] = {}
    kept_edges: list[TreeEdge] = []
    for e in walk:
        if e.via in dropped:
            dropped[e.link] = table.links[e.link].mass if e.link in table.links else 0.0
            continue
        if e.link not in table.links or subtree_mass(e.link) < min_link_mass:
            if e.link not in table.links and children.get(e.link):
                raise ValueError(f"massless frame {e.link!r} is not a leaf when rooted at {root!r}")
            dropped[e.link] = table.links[e.link].mass if e.link in table.links else 0.0
            continue
        kept_edges.append(e)

    # the URDF joints of the kept edges: origin (parent's URDF frame → child's at q = 0), axis, type
    offsets: dict[str, np.ndarray] = {root: np.eye(4)}
    specs: list[tuple[TreeEdge, np.ndarray, np.ndarray, str]] = []
    for e in kept_edges:
        j = e.joint
        axis = np.asarray(j.axis or (1.0, 0.0, 0.0))
        motion = j.motion_transform(frozen[j.name]) if j.name in frozen else np.eye(4)
        if e.inverted:  # T_L = T_V · M(q)⁻¹ · O⁻¹: the joint sits at the V frame, axis reversed
            origin, axis = offsets[e.via] @ invert_transform(motion), -axis
            offsets[e.link] = invert_transform(j.origin_transform())
        else:  # T_L = T_V · O · M(q)
            origin = offsets[e.via] @ j.origin_transform() @ motion
            offsets[e.link] = np.eye(4)
        jtype = j.type
        if j.name in wheel_joint_names:
            jtype = wheel_joint_type
        if j.name in frozen:
            jtype = "fixed"
        specs.append((e, origin, axis, jtype))

    # bodies: with merge_fixed, links behind fixed joints join their parent's body
    body_of: dict[str, str] = {root: root}
    in_body: dict[str, np.ndarray] = {root: np.eye(4)}  # URDF frame of a link in its body's frame
    joint_specs: list[tuple[TreeEdge, str, np.ndarray, np.ndarray, str]] = []
    for e, origin, axis, jtype in specs:
        if merge_fixed and jtype == "fixed":
            body_of[e.link] = body_of[e.via]
            in_body[e.link] = in_body[e.via] @ origin
        else:
            body_of[e.link] = e.link
            in_body[e.link] = np.eye(4)
            joint_specs.append((e, body_of[e.via], in_body[e.via] @ origin, axis, jtype))

    robot = ET.Element("robot", name=name)
    for material, rgba in _COLORS.items():
        ET.SubElement(robot, "material", name=material).append(ET.Element("color", rgba=rgba))
    bodies = [root] + [e.link for e, *_ in joint_specs]
    members = {b: [n for n in body_of if body_of[n] == b] for b in bodies}
    for bname in bodies:
        el = ET.SubElement(robot, "link", name=bname)
        inertial = ET.SubElement(el, "inertial")
        group = members[bname]
        if len(group) == 1:  # one link: its own inertial, exactly as in the table
            link = table.links[bname]
            _origin(inertial, offsets[bname] @ link.com_transform())
            mass, inertia = link.mass, link.inertia.matrix()
        else:  # lumped: composite CoM, inertia about it in the body's axes (parallel axis theorem)
            mass, com, inertia = _lump(table, {n: in_body[n] @ offsets[n] for n in group})
            _origin(inertial, make_transform(com))
        ET.SubElement(inertial, "mass", value=f"{mass:.17g}")
        ET.SubElement(
            inertial,
            "inertia",
            **{
                key: f"{inertia[r, c]:.17g}"
                for key, (r, c) in zip(("ixx", "ixy", "ixz", "iyy", "iyz", "izz"), _UPPER, strict=True)
            },
        )
        for lname in group:
            if lname in wheel_links.values():
                link_shapes, material = [Shape("sphere", (table.mobile_base.wheel_radius,))], "wheel"
            else:
                link_shapes = shapes.get(lname) or [_default_shape(table, lname)]
                material = "base" if lname == root else "body"
            D = in_body[lname] @ offsets[lname]
            for shape in link_shapes:
                T = D @ make_transform(shape.xyz, rpy_matrix(shape.rpy))
                for tag in ("visual", "collision"):
                    sub = ET.SubElement(el, tag)
                    _origin(sub, T)
                    _geometry(sub, shape)
                    if tag == "visual":
                        ET.SubElement(sub, "material", name=material)
    for e, parent, origin, axis, jtype in joint_specs:
        j = e.joint
        joint = ET.SubElement(robot, "joint", name=j.name, type=jtype)
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=e.link)
        _origin(joint, origin)
        if jtype != "fixed":
            ET.SubElement(joint, "axis", xyz=_fmt(axis))
            lim = j.limit
            attrs = {
                "effort": f"{lim.effort:.17g}" if lim else "0",
                "velocity": f"{lim.velocity:.17g}" if lim else "0",
            }
            if jtype in ("revolute", "prismatic") and lim is not None:
                attrs.update(lower=f"{lim.lower:.17g}", upper=f"{lim.upper:.17g}")
            ET.SubElement(joint, "limit", **attrs)
    ET.indent(robot)
    comment = (
        f"Generated by toolbox.plants.pybullet.urdf from {table.path or 'a link table'}; numbers from: "
        f"{table.source.strip()} Re-rooted at {root}; primitive shapes."
    ).replace("--", "-")
    xml = f'<?xml version="1.0"?>\n<!-- {comment} -->\n' + ET.tostring(robot, encoding="unicode") + "\n"
    return UrdfModel(
        xml=xml,
        root=root,
        links=tuple(bodies),
        joints=tuple(e.joint.name for e, *_ in joint_specs),
        frame_offsets={n: in_body[n] @ offsets[n] for n in body_of},
        dropped_links=dropped,
        wheel_links=dict(wheel_links),
        body_of=dict(body_of),
    )


_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _lump(table: LinkTable, frames: Mapping[str, np.ndarray]) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, CoM (3,) and inertia about the CoM (3×3) of links whose frames are ``frames`` (in a common
    frame), in that frame's axes."""
    mass = sum(table.links[n].mass for n in frames)
    poses = {n: frames[n] @ table.links[n].com_transform() for n in frames}
    com = sum(table.links[n].mass * poses[n][:3, 3] for n in frames) / mass
    inertia = np.zeros((3, 3))
    for n, T in poses.items():
        link = table.links[n]
        R, d = T[:3, :3], T[:3, 3] - com
        inertia += R @ link.inertia.matrix() @ R.T + link.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return float(mass), com, inertia
