"""A robot from its URDF: the link table and the two-mass robot config (``toolbox robot import``).

The URDF is read with the standard library's XML parser (``xml.etree``): a URDF's kinematics and inertia
are a few elements (``link/inertial``, ``joint`` origin, axis, limit), no mesh is needed for the
two-mass model, and PyBullet's loader would re-express the inertias in its own frames and drop massless
links. The link table keeps the URDF's own frames (the table format of
:mod:`toolbox.model.link_table`); the wheeled base is the chosen ``base`` link and the chosen wheel links
(their parent joints are the wheel joints). The robot config follows from forward kinematics in the
posture (:func:`toolbox.model.kinematics.base_geometry`): the base = the base link and the wheels, the
upper body = every other link, wheel contact points measured from the base CoM's ground projection, and
each support edge's distance d.

Today's configs describe three wheels (the support triangle's edges ``front``, ``left``, ``right``: the
edges whose outward normals point most forward, left and right); more wheels are refused in one line.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from toolbox.exceptions import ConfigError

MASSLESS = 1e-9  # kg: a link lighter than this is a frame (no inertia)


def _floats(text: str | None, n: int, where: str, default: float = 0.0) -> list[float]:
    if text is None:
        return [default] * n
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        raise ConfigError(f"{where}: not {n} numbers: {text!r}") from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{where}: expected {n} finite numbers, got {text!r}")
    return values


def read_urdf(path: str | Path) -> dict[str, Any]:
    """The URDF at ``path`` as link-table data (links with their inertia, joints, massless frames)."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"{p}: cannot read the URDF ({exc})") from None
    if root.tag != "robot":
        raise ConfigError(f"{p}: the root element is <{root.tag}>, expected <robot>")
    links: dict[str, dict[str, Any]] = {}
    massless: set[str] = set()
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            raise ConfigError(f"{p}: a <link> has no name")
        inertial = link.find("inertial")
        mass = (
            0.0
            if inertial is None or inertial.find("mass") is None
            else float(inertial.find("mass").get("value", 0))
        )
        if mass <= MASSLESS:
            massless.add(name)
            continue
        origin = inertial.find("origin")
        ine = inertial.find("inertia")
        where = f"{p}: link {name}"
        if ine is None:
            raise ConfigError(f"{where}: <inertial> has a mass but no <inertia>")
        inertia = {k: float(ine.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        links[name] = {
            "mass": mass,
            "com_xyz": _floats(None if origin is None else origin.get("xyz"), 3, f"{where} inertial xyz"),
            "com_rpy": _floats(None if origin is None else origin.get("rpy"), 3, f"{where} inertial rpy"),
            "inertia": inertia,
        }
    joints = []
    for joint in root.findall("joint"):
        name = joint.get("name")
        jtype = joint.get("type")
        parent, child = joint.find("parent"), joint.find("child")
        if not name or jtype is None or parent is None or child is None:
            raise ConfigError(f"{p}: a <joint> lacks a name, type, parent or child")
        where = f"{p}: joint {name}"
        origin, axis, limit = joint.find("origin"), joint.find("axis"), joint.find("limit")
        entry: dict[str, Any] = {
            "name": name,
            "type": jtype,
            "parent": parent.get("link"),
            "child": child.get("link"),
            "origin_xyz": _floats(None if origin is None else origin.get("xyz"), 3, f"{where} origin xyz"),
            "origin_rpy": _floats(None if origin is None else origin.get("rpy"), 3, f"{where} origin rpy"),
        }
        if jtype != "fixed":
            entry["axis"] = _floats(None if axis is None else axis.get("xyz"), 3, f"{where} axis", 0.0)
            if axis is None:
                entry["axis"] = [1.0, 0.0, 0.0]  # the URDF default
        if limit is not None and jtype in ("revolute", "prismatic", "continuous"):
            entry["limit"] = {k: float(limit.get(k, 0.0)) for k in ("effort", "lower", "upper", "velocity")}
        joints.append(entry)
    return {"links": links, "joints": joints, "massless": sorted(massless), "name": root.get("name", "robot")}


def _wheel_radius(path: Path, link_name: str) -> float | None:
    """The radius of a wheel link's first sphere or cylinder collision (or visual) shape, if any."""
    root = ET.parse(path).getroot()
    for link in root.findall("link"):
        if link.get("name") != link_name:
            continue
        for kind in ("collision", "visual"):
            for element in link.findall(kind):
                geometry = element.find("geometry")
                for shape in ("sphere", "cylinder"):
                    node = None if geometry is None else geometry.find(shape)
                    if node is not None and node.get("radius") is not None:
                        return float(node.get("radius"))
    return None


def import_urdf(
    path: str | Path,
    base: str,
    wheels: list[str],
    posture: dict[str, float] | None = None,
    wheel_radius: float | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(link table data, robot config data) of the URDF at ``path`` with the wheeled base ``base`` and
    the wheel links ``wheels`` in ``posture`` (joint → position; others 0). One-line ConfigError for a
    link that does not exist, a base without mass, collinear wheels, a CoM outside the support polygon."""
    from toolbox.model.kinematics import base_geometry
    from toolbox.model.link_table import parse_link_table

    p = Path(path)
    urdf = read_urdf(p)
    links, joints = urdf["links"], urdf["joints"]
    known = set(links) | set(urdf["massless"])
    if base not in known:
        raise ConfigError(f"--base {base}: no such link in {p} (links: {sorted(known)[:8]}…)")
    if base not in links:
        raise ConfigError(f"--base {base}: the link has no mass in {p}; the base must be a massive link")
    if len(wheels) != 3:
        raise ConfigError(
            f"--wheels: {len(wheels)} wheel links given; the robot configs describe three wheels"
        )
    by_child = {j["child"]: j for j in joints}
    wheel_joints = {}
    for w in wheels:
        if w not in known:
            raise ConfigError(f"--wheels {w}: no such link in {p}")
        if w not in by_child:
            raise ConfigError(f"--wheels {w}: the link has no parent joint (it is the root)")
        if w not in links:
            raise ConfigError(f"--wheels {w}: the wheel link has no mass in {p}")
        wheel_joints[w] = by_child[w]["name"]
    # massless frames: allowed as the root only (the table format: a parent frame that is not a link)
    massless_children = [j["child"] for j in joints if j["child"] in urdf["massless"]]
    kept_joints = [j for j in joints if j["child"] not in urdf["massless"]]
    dropped = [c for c in massless_children if any(j["parent"] == c for j in joints)]
    if dropped:
        raise ConfigError(f"{p}: massless links with children ({', '.join(dropped)}) are not supported")
    radius = wheel_radius if wheel_radius is not None else _wheel_radius(p, wheels[0])
    if radius is None or not (0.0 < radius < 1.0):
        raise ConfigError(
            "--wheel-radius: the wheel links have no sphere or cylinder shape; give it (m, in (0, 1))"
        )
    posture = dict(posture or {})
    movable = {j["name"] for j in kept_joints if j["type"] != "fixed"}
    unknown = sorted(set(posture) - movable)
    if unknown:
        raise ConfigError(f"--posture: unknown or fixed joint(s) {unknown}")
    table_data = {
        "source": f"imported from {p.name} by toolbox robot import",
        "units": "SI (m, kg, kg*m^2, rad); com_* and inertia are in each link's own frame",
        "links": links,
        "joints": kept_joints,
        "mobile_base": {"root": base, "wheel_radius": radius, "wheels": {w: wheel_joints[w] for w in wheels}},
        "postures": {"Import": posture},
    }
    table = parse_link_table(table_data, str(p))
    if not set(table.links) - set(table.base_links()):
        raise ConfigError(f"{p}: every massive link is the base or a wheel: the robot has no upper body")
    geometry = base_geometry(table, "Import")
    robot = _robot_config(urdf["name"], geometry, radius)
    return table_data, robot


def _robot_config(name: str, geometry, radius: float) -> dict[str, Any]:
    """The robot config data (the format of ``configs/robots/pepper.yaml``) from the base geometry."""
    contacts = geometry.wheel_positions_from_base_com()
    names = list(contacts)
    pts = np.array([contacts[w] for w in names])
    u, v = pts[1] - pts[0], pts[2] - pts[0]
    area = 0.5 * abs(u[0] * v[1] - u[1] * v[0])
    if area < 1e-4:
        raise ConfigError(f"--wheels: the wheels {names} are (nearly) collinear: no support polygon")
    edges = {}
    for i in range(3):
        a, b = names[i], names[(i + 1) % 3]
        pa, pb = contacts[a], contacts[b]
        tangent = (pb - pa) / np.linalg.norm(pb - pa)
        normal = np.array([tangent[1], -tangent[0]])
        third = contacts[names[(i + 2) % 3]]
        if normal @ (third - pa) > 0:  # outward: away from the third wheel
            normal = -normal
        d = float(normal @ pa)  # signed distance of the origin (the base CoM) inside the edge
        if d <= 0:
            raise ConfigError(f"the base CoM lies outside the support polygon (beyond the edge {a}-{b})")
        edges[(a, b)] = (normal, d)
    axes = {}
    for label, direction in (
        ("front", np.array([1.0, 0.0])),
        ("left", np.array([0.0, 1.0])),
        ("right", np.array([0.0, -1.0])),
    ):
        edge = max((e for e in edges if e not in axes.values()), key=lambda e: edges[e][0] @ direction)
        axes[label] = edge
    whole = np.asarray(geometry.whole_com, float)[:2] - np.asarray(geometry.base_com, float)[:2]
    for (a, b), (normal, d) in edges.items():
        if normal @ whole >= d:
            raise ConfigError(f"the robot's CoM lies outside the support polygon (beyond the edge {a}-{b})")
    return {
        "name": name,
        "gravity": 9.81,
        "base": {"mass": round(geometry.m_b, 6), "com_height": round(geometry.l, 6)},
        "upper_body": {"mass": round(geometry.m_c, 6), "com_height": round(geometry.h, 6)},
        "wheels": {
            "radius": radius,
            "positions": {w: [round(float(v), 6) for v in contacts[w]] for w in names},
        },
        "support_margin": 0.01,
        "tilt_axes": {k: {"wheels": list(e), "d": round(edges[e][1], 6)} for k, e in axes.items()},
        "limits": {
            "base_velocity": 2.0,
            "base_acceleration": 4.0,
            "base_jerk": None,
            "upper_body_reach": [0.10, 0.06],
        },
    }
