"""The robot model: a URDF/SRDF with collision meshes, turned into `warp_kernels.KinematicChain`s.

The default is the Franka Panda of the `example-robot-data` package. `load_robot(urdf_path)` takes
another URDF; package:// mesh paths resolve against the folder above the URDF's package.
"""

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from importlib import metadata
from pathlib import Path

import numpy as np

from warp_kernels import KinematicChain

from .errors import ModelError

__all__ = ["Joint", "Robot", "load_robot", "panda_description_dir", "PANDA_TCP_OFFSET", "PANDA_MAX_OPENING"]

PANDA_TCP_OFFSET = (0.0, 0.0, 0.1034)  # m, TCP in the panda_hand frame (+Z is the approach axis)
PANDA_MAX_OPENING = 0.08  # m, full finger opening (0.04 per finger)
_PANDA_ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
_PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
_JOINT_TYPES = {"fixed": 0, "revolute": 1, "continuous": 1, "prismatic": 2}


def panda_description_dir() -> Path:
    """Folder of `panda_description` inside the installed example-robot-data package."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise ModelError("the example-robot-data package is not installed; `pip install example-robot-data`") from None
    path = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots/panda_description"))
    if not (path / "urdf" / "panda.urdf").is_file():
        raise ModelError(f"example-robot-data has no Panda model at {path}")
    return path


@dataclass(frozen=True)
class Joint:
    """One URDF joint."""

    name: str
    type: str  # fixed / revolute / continuous / prismatic
    parent: str
    child: str
    origin: np.ndarray  # (7,) [x, y, z, qx, qy, qz, qw] in the parent link frame
    axis: np.ndarray  # (3,)
    lower: float  # rad or m
    upper: float  # rad or m
    velocity: float  # rad/s or m/s


def _rpy_to_quat(r: float, p: float, y: float) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) as [qx, qy, qz, qw]."""
    cr, sr, cp, sp, cy, sy = math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2), math.cos(y / 2), math.sin(y / 2)
    return np.array(
        [sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy]
    )


def _origin(elem) -> np.ndarray:
    o = elem.find("origin") if elem is not None else None
    xyz = [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
    rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
    return np.concatenate([xyz, _rpy_to_quat(*rpy)])


def _pose_matrix(pose: np.ndarray) -> np.ndarray:
    import trimesh

    x, y, z, w = pose[3:]
    M = trimesh.transformations.quaternion_matrix([w, x, y, z])
    M[:3, 3] = pose[:3]
    return M


@dataclass(frozen=True, eq=False)
class Robot:
    """A parsed robot: joints, limits, tool frame, collision geometry and allowed self-collision pairs.

    `arm_joints` are the chain's degrees of freedom; `finger_joints` are frozen at a chosen opening
    when a chain is built (`chain(finger_opening=...)`).
    """

    name: str
    urdf_path: Path
    srdf_path: Path | None
    root_link: str
    joints: tuple[Joint, ...]  # topological order from the root
    arm_joints: tuple[str, ...]
    tool_link: str
    tcp_offset: tuple[float, float, float]  # m, in the tool link frame
    finger_joints: tuple[str, ...]
    max_opening: float  # m, sum of the finger joint travels
    allowed_collisions: frozenset  # frozenset of frozenset({link_a, link_b}) from the SRDF
    _collision_elems: dict = field(repr=False)  # link name -> list of (origin (7,), geometry element)

    @property
    def link_names(self) -> tuple[str, ...]:
        return (self.root_link, *(j.child for j in self.joints))

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise ModelError(f"unknown joint {name!r}; the robot has: {', '.join(j.name for j in self.joints)}")

    @property
    def q_lower(self) -> np.ndarray:
        """(dof,) lower limits of the arm joints, rad."""
        return np.array([self.joint(n).lower for n in self.arm_joints])

    @property
    def q_upper(self) -> np.ndarray:
        """(dof,) upper limits of the arm joints, rad."""
        return np.array([self.joint(n).upper for n in self.arm_joints])

    @property
    def velocity_limit(self) -> np.ndarray:
        """(dof,) velocity limits of the arm joints, rad/s."""
        return np.array([self.joint(n).velocity for n in self.arm_joints])

    def check_link(self, name: str) -> str:
        if name not in self.link_names:
            raise ModelError(f"unknown link {name!r}; the robot has: {', '.join(self.link_names)}")
        return name

    def chain(self, *, finger_opening: float | None = None, device=None) -> KinematicChain:
        """The kinematic chain of all links, with the arm joints as dof and the fingers frozen.

        Args:
            finger_opening: distance between the fingers, m, in [0, max_opening]; default fully open.
            device: Warp device.
        """
        opening = self.max_opening if finger_opening is None else float(finger_opening)
        if not 0.0 <= opening <= self.max_opening + 1e-9:
            raise ModelError(f"finger_opening must be in [0, {self.max_opening}] m, got {opening}")
        index = {self.root_link: 0}
        parent, jtype, axis, origin = [-1], [0], [np.zeros(3)], [np.array([0, 0, 0, 0, 0, 0, 1.0])]
        q_index = [-1]
        per_finger = opening / max(len(self.finger_joints), 1)
        for j in self.joints:
            index[j.child] = len(parent)
            parent.append(index[j.parent])
            axis.append(j.axis)
            if j.name in self.arm_joints:
                jtype.append(_JOINT_TYPES[j.type])
                q_index.append(self.arm_joints.index(j.name))
                origin.append(j.origin)
            elif j.type != "fixed":  # frozen: fold the joint motion into the origin
                shift = j.axis * per_finger if j.type == "prismatic" else np.zeros(3)
                pose = _pose_matrix(j.origin) @ np.block([[np.eye(3), shift[:, None]], [np.zeros((1, 3)), 1.0]])
                jtype.append(0)
                q_index.append(-1)
                origin.append(np.concatenate([pose[:3, 3], j.origin[3:]]))
            else:
                jtype.append(0)
                q_index.append(-1)
                origin.append(j.origin)
        return KinematicChain.from_arrays(
            parent=parent,
            joint_type=jtype,
            joint_axis=np.array(axis),
            joint_X_p=np.array(origin),
            joint_q_index=q_index,
            q_lower=self.q_lower,
            q_upper=self.q_upper,
            link_names=self.link_names,
            joint_names=self.arm_joints,
            device=device,
        )

    @cached_property
    def collision_meshes(self) -> dict:
        """Link name -> `trimesh.Trimesh` of its collision geometry in the link frame (links without one are absent)."""
        import trimesh

        meshes = {}
        for link, elems in self._collision_elems.items():
            parts = []
            for origin, geom in elems:
                mesh_el, box_el = geom.find("mesh"), geom.find("box")
                if mesh_el is not None:
                    path = self._resolve(mesh_el.get("filename"))
                    try:
                        part = trimesh.load(path, force="mesh")
                    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds of error for a corrupt file
                        raise ModelError(f"collision mesh {path} cannot be read: {e}") from None
                    if part.is_empty or not np.isfinite(part.vertices).all():
                        raise ModelError(f"collision mesh {path} holds no valid triangles (empty or non-finite vertices)")
                    scale = mesh_el.get("scale")
                    if scale:
                        part.apply_scale([float(s) for s in scale.split()])
                elif box_el is not None:
                    part = trimesh.creation.box(extents=[float(s) for s in box_el.get("size").split()])
                elif geom.find("sphere") is not None:
                    part = trimesh.creation.icosphere(radius=float(geom.find("sphere").get("radius")))
                elif geom.find("cylinder") is not None:
                    c = geom.find("cylinder")
                    part = trimesh.creation.cylinder(radius=float(c.get("radius")), height=float(c.get("length")))
                else:
                    continue
                part.apply_transform(_pose_matrix(origin))
                parts.append(part)
            if parts:
                meshes[link] = trimesh.util.concatenate(parts)
        return meshes

    def _resolve(self, filename: str) -> Path:
        if filename.startswith("package://"):  # package://<pkg>/<rest>: <rest> below some folder above the URDF
            rest = filename[len("package://") :].split("/", 1)[-1]
            found = [d / rest for d in self.urdf_path.resolve().parents if (d / rest).is_file()]
            path = found[0] if found else self.urdf_path.parent / rest
        elif filename.startswith("file://"):
            path = Path(filename[len("file://") :])
        else:
            path = self.urdf_path.parent / filename
        if not path.is_file():
            raise ModelError(f"collision mesh {filename!r} not found (looked at {path})")
        return path


def load_robot(
    urdf_path: str | Path | None = None,
    *,
    srdf_path: str | Path | None = None,
    arm_joints: tuple[str, ...] | None = None,
    tool_link: str = "panda_hand",
    tcp_offset=PANDA_TCP_OFFSET,
    finger_joints: tuple[str, ...] | None = None,
) -> Robot:
    """Parse a URDF (default: the example-robot-data Panda) and its SRDF.

    Args:
        urdf_path: URDF file; default the Panda's `urdf/panda.urdf`.
        srdf_path: SRDF file with `disable_collisions` pairs; default `../srdf/<name>.srdf` if it exists.
        arm_joints: the chain's degrees of freedom; default the Panda's 7 arm joints, or every
            non-fixed, non-mimic joint of another URDF.
        tool_link: link carrying the TCP.
        tcp_offset: (3,) TCP in the tool link frame, m.
        finger_joints: prismatic finger joints; default the Panda's, or none for another URDF.
    """
    panda = urdf_path is None
    urdf_path = Path(urdf_path) if urdf_path is not None else panda_description_dir() / "urdf" / "panda.urdf"
    if not urdf_path.is_file():
        raise ModelError(f"URDF file not found: {urdf_path}")
    try:
        root = ET.parse(urdf_path).getroot()
    except ET.ParseError as e:
        raise ModelError(f"URDF {urdf_path} is not valid XML: {e}") from None
    link_elems = {l.get("name"): l for l in root.findall("link")}
    joints_by_child, mimic = {}, set()
    for j in root.findall("joint"):
        jt = j.get("type")
        if jt not in _JOINT_TYPES:
            raise ModelError(f"joint {j.get('name')!r} has unsupported type {jt!r}; allowed: {', '.join(_JOINT_TYPES)}")
        lim = j.find("limit")
        big = math.pi if jt == "continuous" else 0.0
        try:
            joint = Joint(
                name=j.get("name"),
                type=jt,
                parent=j.find("parent").get("link"),
                child=j.find("child").get("link"),
                origin=_origin(j),
                axis=np.array([float(v) for v in (j.find("axis").get("xyz") if j.find("axis") is not None else "1 0 0").split()]),
                lower=float(lim.get("lower", -big)) if lim is not None else -big,
                upper=float(lim.get("upper", big)) if lim is not None else big,
                velocity=float(lim.get("velocity", "inf")) if lim is not None else math.inf,
            )
        except (AttributeError, ValueError) as e:  # no <parent>/<child> element, or a value that is not a number
            raise ModelError(f"URDF {urdf_path}: joint {j.get('name')!r} is malformed ({e}); it needs <parent link>, "
                             f"<child link> and numeric origin, axis and limit values") from None
        joints_by_child[joint.child] = joint
        if j.find("mimic") is not None:
            mimic.add(joint.name)
    roots = [name for name in link_elems if name not in joints_by_child]
    if len(roots) != 1:
        raise ModelError(f"URDF {urdf_path} must have exactly one root link, found {roots}")
    children = {}
    for j in joints_by_child.values():
        children.setdefault(j.parent, []).append(j)
    ordered, stack = [], [roots[0]]
    while stack:  # depth-first, children in file order
        for j in reversed(children.get(stack.pop(), [])):
            ordered.append(j)
            stack.append(j.child)

    if arm_joints is None:
        arm_joints = _PANDA_ARM_JOINTS if panda else tuple(j.name for j in ordered if j.type != "fixed" and j.name not in mimic and j.type != "prismatic")
    if finger_joints is None:
        finger_joints = _PANDA_FINGERS if panda else ()
    names = {j.name for j in ordered}
    for n in (*arm_joints, *finger_joints):
        if n not in names:
            raise ModelError(f"unknown joint {n!r} in {urdf_path.name}; joints: {', '.join(sorted(names))}")
    if tool_link not in link_elems:
        raise ModelError(f"unknown tool link {tool_link!r} in {urdf_path.name}; links: {', '.join(link_elems)}")
    by_name = {j.name: j for j in ordered}
    max_opening = sum(by_name[n].upper - by_name[n].lower for n in finger_joints)

    if srdf_path is None:
        guess = urdf_path.parent.parent / "srdf" / f"{root.get('name')}.srdf"
        srdf_path = guess if guess.is_file() else None
    allowed = frozenset()
    if srdf_path is not None:
        srdf_path = Path(srdf_path)
        if not srdf_path.is_file():
            raise ModelError(f"SRDF file not found: {srdf_path}")
        srdf = ET.parse(srdf_path).getroot()
        allowed = frozenset(frozenset((d.get("link1"), d.get("link2"))) for d in srdf.findall("disable_collisions"))

    collisions = {
        name: [(_origin(c), c.find("geometry")) for c in el.findall("collision") if c.find("geometry") is not None]
        for name, el in link_elems.items()
    }
    return Robot(
        name=root.get("name", urdf_path.stem),
        urdf_path=urdf_path,
        srdf_path=srdf_path,
        root_link=roots[0],
        joints=tuple(ordered),
        arm_joints=tuple(arm_joints),
        tool_link=tool_link,
        tcp_offset=tuple(float(v) for v in tcp_offset),
        finger_joints=tuple(finger_joints),
        max_opening=float(max_opening),
        allowed_collisions=allowed,
        _collision_elems={k: v for k, v in collisions.items() if v},
    )


def describe_robot(robot: Robot, *, device="cpu", batch: int = 16384, repeats: int = 5) -> dict:
    """A summary of `robot` for printing: joints and limits, tool, fingers, and a median FK throughput.

    The first FK launch (which compiles the kernel) is not timed.
    """
    import time

    import warp as wp

    from warp_kernels import cpu_thread_count, eval_fk

    chain = robot.chain(device=device)
    rng = np.random.default_rng(0)
    q = wp.array(rng.uniform(chain.q_lower, chain.q_upper, (batch, chain.dof)).astype(np.float32), device=chain.device)
    body_q = eval_fk(chain, q)
    wp.synchronize_device(chain.device)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        eval_fk(chain, q, body_q=body_q)
        wp.synchronize_device(chain.device)
        times.append(time.perf_counter() - t0)
    rows = []
    for j in robot.joints:
        lim = (f"{j.lower:+.4f}", f"{j.upper:+.4f}", f"{j.velocity:.3f}") if j.type != "fixed" else ("", "", "")
        rows.append((j.name, j.type, f"{j.parent} → {j.child}", *lim))
    return {
        "name": robot.name,
        "dof": chain.dof,
        "tool_link": robot.tool_link,
        "tcp_offset": robot.tcp_offset,
        "joints": rows,
        "finger_joints": robot.finger_joints,
        "max_opening": robot.max_opening,
        "allowed_pairs": len(robot.allowed_collisions),
        "mesh_links": len(robot.collision_meshes),
        "device": str(chain.device),
        "threads": cpu_thread_count() if chain.device.is_cpu else 1,
        "fk_per_s": batch / float(np.median(times)),
    }
