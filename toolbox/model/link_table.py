"""Pepper's link table (masses, CoMs, inertias, joints) read and validated from YAML, and the rigid
transforms of its joints.

The table (``configs/robots/pepper_links.yaml``, numbers from the public Apache-2.0 URDF) is rooted at
the torso as in the source; :mod:`toolbox.model.kinematics` walks it from any root. URDF conventions:
a joint's transform is ``T(origin_xyz) · R(origin_rpy) · R(axis, q)`` (revolute/continuous; prismatic
translates along the axis), with ``R(rpy) = Rz(yaw) · Ry(pitch) · Rx(roll)``; a link's CoM and inertia
are in the link's own frame. SI units (m, kg, kg·m², rad).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolbox.exceptions import ConfigError

DEFAULT_LINKS_PATH = Path(__file__).resolve().parents[2] / "configs" / "robots" / "pepper_links.yaml"
"""The shipped link table of Pepper (part of the repository, never the reference material)."""

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")

# ------------------------------------------------------------------------------------------------
# Rigid transforms
# ------------------------------------------------------------------------------------------------


def rpy_matrix(rpy: Iterable[float]) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw angles (rad): ``Rz(yaw) · Ry(pitch) · Rx(roll)``."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (rad) of a rotation matrix (inverse of :func:`rpy_matrix`)."""
    R = np.asarray(R, float)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:  # gimbal lock: put everything in the yaw
        return 0.0, pitch, math.atan2(-R[0, 1], R[1, 1])
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def axis_angle_matrix(axis: Iterable[float], angle: float) -> np.ndarray:
    """Rotation of ``angle`` rad about the unit vector ``axis`` (Rodrigues)."""
    u = np.asarray(axis, float)
    u = u / np.linalg.norm(u)
    c, s = math.cos(angle), math.sin(angle)
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def make_transform(xyz: Iterable[float] = (0.0, 0.0, 0.0), R: np.ndarray | None = None) -> np.ndarray:
    """4×4 homogeneous transform from a translation and a rotation matrix (identity by default)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = np.asarray(list(xyz), float)
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4×4 transform."""
    R, p = T[:3, :3], T[:3, 3]
    return make_transform(-R.T @ p, R.T)


# ------------------------------------------------------------------------------------------------
# The link table
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Inertia:
    """Inertia tensor about the link's CoM, in the CoM frame (``com_rpy`` of the link frame), kg·m²."""

    ixx: float
    ixy: float
    ixz: float
    iyy: float
    iyz: float
    izz: float

    def matrix(self) -> np.ndarray:
        """The symmetric 3×3 tensor."""
        return np.array(
            [[self.ixx, self.ixy, self.ixz], [self.ixy, self.iyy, self.iyz], [self.ixz, self.iyz, self.izz]]
        )


@dataclass(frozen=True)
class Link:
    """A rigid body of the table.

    Attributes:
        name: link name.
        mass: kg (> 0).
        com_xyz, com_rpy: pose of the CoM frame in the link frame, m and rad.
        inertia: about the CoM, in the CoM frame.
    """

    name: str
    mass: float
    com_xyz: tuple[float, float, float]
    com_rpy: tuple[float, float, float]
    inertia: Inertia

    def com_transform(self) -> np.ndarray:
        """Pose of the CoM frame in the link frame (4×4)."""
        return make_transform(self.com_xyz, rpy_matrix(self.com_rpy))


@dataclass(frozen=True)
class JointLimit:
    """Joint limits: position (rad or m), effort (N·m or N), velocity (rad/s or m/s)."""

    lower: float
    upper: float
    effort: float
    velocity: float


@dataclass(frozen=True)
class Joint:
    """A joint (or a fixed frame) of the table.

    Attributes:
        name: joint name.
        type: 'revolute', 'continuous', 'prismatic' or 'fixed'.
        parent, child: link names (the child frame is the joint frame).
        origin_xyz, origin_rpy: pose of the joint frame in the parent frame at q = 0, m and rad.
        axis: unit joint axis in the joint frame (None for fixed joints).
        limit: limits (None when the table gives none).
    """

    name: str
    type: str
    parent: str
    child: str
    origin_xyz: tuple[float, float, float]
    origin_rpy: tuple[float, float, float]
    axis: tuple[float, float, float] | None = None
    limit: JointLimit | None = None

    @property
    def movable(self) -> bool:
        return self.type != "fixed"

    def origin_transform(self) -> np.ndarray:
        """Parent → joint frame at q = 0 (4×4)."""
        return make_transform(self.origin_xyz, rpy_matrix(self.origin_rpy))

    def motion_transform(self, q: float) -> np.ndarray:
        """The joint's own motion at position ``q`` (rotation about / translation along the axis)."""
        if self.type == "fixed" or q == 0.0:
            return np.eye(4)
        if self.type == "prismatic":
            return make_transform(q * np.asarray(self.axis, float))
        return make_transform(R=axis_angle_matrix(self.axis, q))

    def transform(self, q: float = 0.0) -> np.ndarray:
        """Parent frame → child frame at position ``q`` (4×4)."""
        return self.origin_transform() @ self.motion_transform(q)


@dataclass(frozen=True)
class MobileBase:
    """The wheeled base.

    Attributes:
        root: the base link (``Tibia``): root of the simulated tree.
        wheel_radius: m (axle height above the ground).
        wheel_joints: toolbox wheel name (``front_left``, ...) → the wheel's joint in the table.
        imu_frame: name of the ``imu_frames`` entry of the base accelerometer (None if not given).
    """

    root: str
    wheel_radius: float
    wheel_joints: dict[str, str]
    imu_frame: str | None = None


@dataclass(frozen=True)
class LinkTable:
    """The whole table: links, joints, sensor frames, the mobile base and named postures.

    Attributes:
        links: by name (massive links only; massless frames such as the source's ``base_link`` are in
            ``frames``).
        joints: by name, in file order.
        frames: names of massless frames that are joints' parents but not links (the source's root).
        sensor_frames: the ``imu_frames`` entries (fixed joints to sensor frames), by name.
        mobile_base: the wheeled base.
        postures: posture name → {joint name: position}.
        source: the table's source/licence line.
        path: file it was read from (None if built from a dict).
    """

    links: dict[str, Link]
    joints: dict[str, Joint]
    frames: tuple[str, ...]
    sensor_frames: dict[str, Joint]
    mobile_base: MobileBase
    postures: dict[str, dict[str, float]]
    source: str = ""
    path: Path | None = None
    _parent_joint: dict[str, Joint] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._parent_joint.update({j.child: j for j in self.joints.values()})

    @property
    def total_mass(self) -> float:
        return sum(link.mass for link in self.links.values())

    def parent_joint(self, link: str) -> Joint | None:
        """The joint whose child is ``link`` (None for the table's root)."""
        return self._parent_joint.get(link)

    def wheel_links(self) -> dict[str, str]:
        """Toolbox wheel name → wheel link name."""
        return {w: self.joints[j].child for w, j in self.mobile_base.wheel_joints.items()}

    def base_links(self) -> tuple[str, ...]:
        """The links of the mobile base of the two-mass split: the root and the wheels."""
        return (self.mobile_base.root, *self.wheel_links().values())

    def posture(self, name: str = "StandInit") -> dict[str, float]:
        """Joint positions of a named posture (a copy); raises ConfigError naming the known ones."""
        if name not in self.postures:
            raise ConfigError(f"unknown posture '{name}' (known: {sorted(self.postures)})")
        return dict(self.postures[name])

    def movable_joints(self) -> tuple[str, ...]:
        return tuple(name for name, j in self.joints.items() if j.movable)


# ------------------------------------------------------------------------------------------------
# Loading
# ------------------------------------------------------------------------------------------------


class _Reader:
    """Typed access to the YAML with one-line errors naming the file and the field path."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, message: str) -> ConfigError:
        return ConfigError(f"{self.source}: field '{where}': {message}")

    def mapping(self, value: Any, where: str) -> dict:
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a mapping, got {type(value).__name__}")
        return value

    def keys(self, value: dict, where: str, required: Iterable[str], optional: Iterable[str] = ()) -> None:
        required, optional = tuple(required), tuple(optional)
        for key in required:
            if key not in value:
                raise self.fail(f"{where}.{key}" if where else key, "missing")
        for key in value:
            if key not in required and key not in optional:
                raise self.fail(f"{where}.{key}" if where else str(key), "unknown key")

    def number(self, value: Any, where: str, *, lo: float | None = None, lo_open: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise self.fail(where, f"must be a finite number, got {value!r}")
        v = float(value)
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise self.fail(where, f"must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
        return v

    def vector3(self, value: Any, where: str) -> tuple[float, float, float]:
        if not isinstance(value, list | tuple) or len(value) != 3:
            raise self.fail(where, f"must be a list of 3 finite numbers, got {value!r}")
        x, y, z = (self.number(v, where) for v in value)
        return (x, y, z)

    def name(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(where, f"must be a non-empty string, got {value!r}")
        return value


def _parse_link(r: _Reader, name: str, data: Any) -> Link:
    where = f"links.{name}"
    data = r.mapping(data, where)
    r.keys(data, where, ("mass", "com_xyz", "inertia"), ("com_rpy",))
    inertia = r.mapping(data["inertia"], f"{where}.inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    r.keys(inertia, f"{where}.inertia", keys)
    values = {k: r.number(inertia[k], f"{where}.inertia.{k}") for k in keys}
    I = Inertia(**values)
    eig = np.linalg.eigvalsh(I.matrix())
    if eig[0] <= 0.0 or eig[0] + eig[1] < eig[2] * (1 - 1e-6):
        raise r.fail(f"{where}.inertia", f"is not a physical inertia tensor (principal moments {eig})")
    return Link(
        name=name,
        mass=r.number(data["mass"], f"{where}.mass", lo=0.0, lo_open=True),
        com_xyz=r.vector3(data["com_xyz"], f"{where}.com_xyz"),
        com_rpy=r.vector3(data.get("com_rpy", [0.0, 0.0, 0.0]), f"{where}.com_rpy"),
        inertia=I,
    )


def _parse_joint(r: _Reader, where: str, data: Any) -> Joint:
    data = r.mapping(data, where)
    r.keys(data, where, ("name", "type", "parent", "child"), ("origin_xyz", "origin_rpy", "axis", "limit"))
    name = r.name(data["name"], f"{where}.name")
    where = f"{where} ({name})"
    jtype = data["type"]
    if jtype not in JOINT_TYPES:
        raise r.fail(f"{where}.type", f"must be one of {list(JOINT_TYPES)}, got {jtype!r}")
    axis = None
    if jtype != "fixed":
        if "axis" not in data:
            raise r.fail(f"{where}.axis", f"missing (required for a {jtype} joint)")
        a = np.asarray(r.vector3(data["axis"], f"{where}.axis"))
        norm = float(np.linalg.norm(a))
        if norm < 1e-9:
            raise r.fail(f"{where}.axis", "must be a non-zero vector")
        axis = tuple(float(v) for v in a / norm)
    limit = None
    if "limit" in data:
        lim = r.mapping(data["limit"], f"{where}.limit")
        r.keys(lim, f"{where}.limit", (), ("lower", "upper", "effort", "velocity"))
        lower = r.number(lim.get("lower", 0.0), f"{where}.limit.lower")
        upper = r.number(lim.get("upper", 0.0), f"{where}.limit.upper")
        if jtype in ("revolute", "prismatic") and lower > upper:
            raise r.fail(f"{where}.limit", f"lower = {lower} must be <= upper = {upper}")
        limit = JointLimit(
            lower=lower,
            upper=upper,
            effort=r.number(lim.get("effort", 0.0), f"{where}.limit.effort", lo=0.0),
            velocity=r.number(lim.get("velocity", 0.0), f"{where}.limit.velocity", lo=0.0),
        )
    elif jtype in ("revolute", "prismatic"):
        raise r.fail(f"{where}.limit", f"missing (required for a {jtype} joint)")
    return Joint(
        name=name,
        type=jtype,
        parent=r.name(data["parent"], f"{where}.parent"),
        child=r.name(data["child"], f"{where}.child"),
        origin_xyz=r.vector3(data.get("origin_xyz", [0.0, 0.0, 0.0]), f"{where}.origin_xyz"),
        origin_rpy=r.vector3(data.get("origin_rpy", [0.0, 0.0, 0.0]), f"{where}.origin_rpy"),
        axis=axis,
        limit=limit,
    )


def parse_link_table(data: Any, source: str = "link table", path: Path | None = None) -> LinkTable:
    """Validate a link table given as a dict (the YAML document); raises ConfigError (one line)."""
    r = _Reader(source)
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: top level must be a mapping of keys to values")
    r.keys(data, "", ("links", "joints", "mobile_base"), ("source", "units", "imu_frames", "postures"))
    links_data = r.mapping(data["links"], "links")
    if not links_data:
        raise r.fail("links", "must name at least one link")
    links = {str(name): _parse_link(r, str(name), value) for name, value in links_data.items()}

    if not isinstance(data["joints"], list):
        raise r.fail("joints", "must be a list of joints")
    joints: dict[str, Joint] = {}
    for k, item in enumerate(data["joints"]):
        j = _parse_joint(r, f"joints[{k}]", item)
        if j.name in joints:
            raise r.fail(f"joints[{k}].name", f"duplicate joint name '{j.name}'")
        joints[j.name] = j

    # the tree: every link is the child of at most one joint, one root, everything connected
    children: dict[str, str] = {}
    for j in joints.values():
        where = f"joints ({j.name})"
        if j.child not in links:
            raise r.fail(f"{where}.child", f"unknown link '{j.child}'")
        if j.child in children:
            raise r.fail(
                f"{where}.child", f"link '{j.child}' is already the child of joint '{children[j.child]}'"
            )
        children[j.child] = j.name
    frames = sorted({j.parent for j in joints.values() if j.parent not in links})
    for f in frames:
        if f in children:  # pragma: no cover - a non-link child is rejected above
            raise r.fail("joints", f"frame '{f}' is not a link")
    roots = [name for name in links if name not in children] + [f for f in frames]
    roots = [name for name in roots if name not in children]
    if len(roots) != 1:
        raise r.fail("joints", f"must form one tree with a single root, got roots {roots}")
    # connectivity / cycles: walk up from every link to the root
    parent_of = {j.child: j.parent for j in joints.values()}
    for name in links:
        seen, node = set(), name
        while node in parent_of:
            if node in seen:
                raise r.fail("joints", f"cycle through link '{node}'")
            seen.add(node)
            node = parent_of[node]
        if node != roots[0]:  # pragma: no cover - implied by the single root
            raise r.fail("joints", f"link '{name}' is not connected to the root '{roots[0]}'")

    sensor_frames: dict[str, Joint] = {}
    imu = data.get("imu_frames", [])
    if not isinstance(imu, list):
        raise r.fail("imu_frames", "must be a list of fixed frames")
    for k, item in enumerate(imu):
        j = _parse_joint(r, f"imu_frames[{k}]", item)
        if j.type != "fixed":
            raise r.fail(f"imu_frames[{k}].type", f"must be 'fixed', got {j.type!r}")
        if j.parent not in links:
            raise r.fail(f"imu_frames[{k}].parent", f"unknown link '{j.parent}'")
        sensor_frames[j.name] = j

    mb = r.mapping(data["mobile_base"], "mobile_base")
    r.keys(mb, "mobile_base", ("root", "wheel_radius", "wheels"), ("imu_frame",))
    root = r.name(mb["root"], "mobile_base.root")
    if root not in links:
        raise r.fail("mobile_base.root", f"unknown link '{root}'")
    radius = r.number(mb["wheel_radius"], "mobile_base.wheel_radius", lo=0.0, lo_open=True)
    wheels = r.mapping(mb["wheels"], "mobile_base.wheels")
    if len(wheels) != 3:
        raise r.fail("mobile_base.wheels", f"must name exactly 3 wheels, got {len(wheels)}")
    wheel_joints: dict[str, str] = {}
    for w, jname in wheels.items():
        jname = r.name(jname, f"mobile_base.wheels.{w}")
        if jname not in joints:
            raise r.fail(f"mobile_base.wheels.{w}", f"unknown joint '{jname}'")
        if joints[jname].parent != root:
            raise r.fail(f"mobile_base.wheels.{w}", f"joint '{jname}' must be attached to '{root}'")
        if joints[jname].type not in ("continuous", "revolute"):
            raise r.fail(f"mobile_base.wheels.{w}", f"joint '{jname}' must rotate, got {joints[jname].type}")
        wheel_joints[str(w)] = jname
    imu_frame = mb.get("imu_frame")
    if imu_frame is not None:
        imu_frame = r.name(imu_frame, "mobile_base.imu_frame")
        if imu_frame not in sensor_frames:
            raise r.fail(
                "mobile_base.imu_frame", f"unknown imu frame '{imu_frame}' (known: {list(sensor_frames)})"
            )

    postures: dict[str, dict[str, float]] = {}
    for pname, posture in r.mapping(data.get("postures", {}), "postures").items():
        where = f"postures.{pname}"
        posture = r.mapping(posture, where)
        values: dict[str, float] = {}
        for jname, q in posture.items():
            if jname not in joints or not joints[jname].movable:
                raise r.fail(f"{where}.{jname}", "is not a movable joint of the table")
            v = r.number(q, f"{where}.{jname}")
            lim = joints[jname].limit
            if joints[jname].type == "revolute" and lim is not None and not lim.lower <= v <= lim.upper:
                raise r.fail(
                    f"{where}.{jname}", f"= {v} is outside the joint limits [{lim.lower}, {lim.upper}]"
                )
            values[str(jname)] = v
        postures[str(pname)] = values

    return LinkTable(
        links=links,
        joints=joints,
        frames=tuple(frames),
        sensor_frames=sensor_frames,
        mobile_base=MobileBase(
            root=root, wheel_radius=radius, wheel_joints=wheel_joints, imu_frame=imu_frame
        ),
        postures=postures,
        source=str(data.get("source", "")),
        path=path,
    )


def load_link_table(path: str | Path = DEFAULT_LINKS_PATH) -> LinkTable:
    """Load and validate a link table YAML (default: the shipped ``configs/robots/pepper_links.yaml``)."""
    from toolbox.model.config import read_yaml

    p = Path(path)
    return parse_link_table(read_yaml(p, "link table"), str(p), p)
