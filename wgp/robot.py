"""The robot model: a URDF/SRDF with collision meshes, turned into `warp_kernels.KinematicChain`s.

The default is the Franka Panda of the `example-robot-data` package. `load_robot(urdf_path)` takes
another URDF; package:// mesh paths resolve against the folder above the URDF's package.
"""

import hashlib
import inspect
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from importlib import metadata
from pathlib import Path

import numpy as np

from warp_kernels import KinematicChain

from .errors import ModelError
from .transforms import pose_to_matrix, quat_to_matrix

__all__ = ["Joint", "Robot", "ReachBound", "load_robot", "reach_bound", "panda_description_dir", "PANDA_TCP_OFFSET",
           "PANDA_MAX_OPENING"]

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
    """trimesh's matrix of a pose (7,), to place collision mesh parts: its last bit differs from `pose_to_matrix` on
    some of the Panda's origins, and the sphere fit (so the labels) would follow that bit."""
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
                pose = pose_to_matrix(j.origin) @ np.block([[np.eye(3), shift[:, None]], [np.zeros((1, 3)), 1.0]])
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

    @cached_property
    def collision_digest(self) -> str:
        """sha256 of what `collision_meshes` is built from: each link's collision elements, its mesh files' bytes and
        the code that builds them (OSError where that code has no source, a frozen install)."""
        h = hashlib.sha256("".join(inspect.getsource(f) for f in (Robot.collision_meshes.func, _pose_matrix)).encode())
        for link, elems in self._collision_elems.items():
            h.update(link.encode())
            for origin, geom in elems:
                h.update(np.asarray(origin, np.float64).tobytes())
                h.update(ET.tostring(geom))
                if geom.find("mesh") is not None:
                    h.update(self._resolve(geom.find("mesh").get("filename")).read_bytes())
        return h.hexdigest()

    def collision_urdf(self) -> str:
        """The URDF as XML text without its `<visual>` elements, each mesh named by its absolute path: what physics
        needs. (Newton's importer loads every visual mesh even when it hides them: 1.3 s of the Panda's 1.4 s.)"""
        root = ET.parse(self.urdf_path).getroot()
        for link in root.iter("link"):
            for visual in link.findall("visual"):
                link.remove(visual)
        for mesh in root.iter("mesh"):
            mesh.set("filename", str(self._resolve(mesh.get("filename")).resolve()))
        return ET.tostring(root, encoding="unicode")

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


_ON_AXIS = 1e-9  # m: a point this close to a joint axis lies on it (the URDF's offsets are exact to far better)
_NUMERIC_SLACK = 1e-4  # m: float32 FK and residuals in the IK kernels, and float32 target poses, err far less


@dataclass(frozen=True)
class ReachBound:
    """A provable test that a tool-point pose has no IK solution within the joint limits (a certificate).

    For a 7R arm shaped like the Panda (joint 2's origin S on axes 1, 2 and 3; joint 6's origin W, the
    wrist, on axes 5 and 6; the tool rigid on link 7), the distance |W − S| depends on joint 4 alone, so
    it lies in [r_min, r_max] over joint 4's limits. Given the tool pose, W lies on a circle about axis 7
    (joint 7 turns link 6 about it): `wrist_centre`, `wrist_normal` and `wrist_radius`, in the tool-point
    frame. A pose is unreachable when that whole circle lies outside the shell r_min ≤ |W − S| ≤ r_max,
    widened by what an IK success may leave: `pos_tol` + `rot_tol` × (|wrist_centre| + wrist_radius) (the
    tool-point error moves every circle point by at most that), plus a numerical slack.

    A robot of another shape gets the bound that rejects nothing (`ReachBound.trivial()`).

    Attributes:
        shoulder: (3,) S in the base frame, m.
        r_min, r_max: the range of |W − S| over joint 4's limits, m.
        wrist_centre: (3,) centre of W's circle in the tool-point frame, m.
        wrist_normal: (3,) unit normal of that circle (axis 7) in the tool-point frame.
        wrist_radius: radius of that circle, m.
    """

    shoulder: np.ndarray
    r_min: float
    r_max: float
    wrist_centre: np.ndarray
    wrist_normal: np.ndarray
    wrist_radius: float

    @classmethod
    def trivial(cls) -> "ReachBound":
        """The bound that rejects nothing: r_min = 0, r_max = inf."""
        return cls(shoulder=np.zeros(3), r_min=0.0, r_max=math.inf, wrist_centre=np.zeros(3), wrist_normal=np.array([0.0, 0.0, 1.0]),
                   wrist_radius=0.0)

    def unreachable(self, targets, *, pos_tol: float, rot_tol: float) -> np.ndarray:
        """(...) bool: True where no in-limit configuration puts the tool point within `pos_tol` (m) and
        `rot_tol` (rad) of the target poses `targets` (..., 7) [x, y, z, qx, qy, qz, qw] (base frame)."""
        T = np.asarray(targets, np.float64)
        R = quat_to_matrix(T[..., 3:])
        centre = T[..., :3] + R @ self.wrist_centre
        normal = R @ self.wrist_normal
        v = self.shoulder - centre
        h = (v * normal).sum(axis=-1)
        rho = np.linalg.norm(v - h[..., None] * normal, axis=-1)
        near, far = np.hypot(h, rho - self.wrist_radius), np.hypot(h, rho + self.wrist_radius)  # |W − S| on the circle
        slack = pos_tol + rot_tol * (np.linalg.norm(self.wrist_centre) + self.wrist_radius) + _NUMERIC_SLACK
        return (near > self.r_max + slack) | (far < self.r_min - slack)


def _cos_range(lo: float, hi: float) -> tuple[float, float]:
    """(min, max) of cos over the interval [lo, hi] (rad)."""
    def holds(c):  # some c + 2πk in [lo, hi]
        return math.ceil((lo - c) / (2 * math.pi)) <= math.floor((hi - c) / (2 * math.pi))

    ends = (math.cos(lo), math.cos(hi))
    return (-1.0 if holds(math.pi) else min(ends)), (1.0 if holds(0.0) else max(ends))


def reach_bound(robot: Robot) -> ReachBound:
    """The `ReachBound` of `robot`, derived from its URDF joint origins, axes and joint 4's limits."""
    none = ReachBound.trivial()
    arm = [robot.joint(n) for n in robot.arm_joints]
    if len(arm) != 7 or any(j.type not in ("revolute", "continuous") for j in arm) or any(
            b.parent != a.child for a, b in zip(arm, arm[1:])):
        return none
    by_child = {j.child: j for j in robot.joints}
    F = np.eye(4)  # link 7 -> tool point
    F[:3, 3] = robot.tcp_offset
    link = robot.tool_link
    while link != arm[6].child:
        j = by_child.get(link)
        if j is None or j.type != "fixed":
            return none
        F = pose_to_matrix(j.origin) @ F
        link = j.parent
    t = [j.origin[:3] for j in arm]  # joint k's origin in link k-1's frame
    Rx = [quat_to_matrix(j.origin[3:]) for j in arm]  # joint k's frame in link k-1's frame
    a = [j.axis / np.linalg.norm(j.axis) for j in arm]  # in joint k's frame

    def on_axis(p, k):  # the point p of link k's frame lies on axis k (so it is fixed in link k-1 too)
        return np.linalg.norm(np.cross(p, a[k])) <= _ON_AXIS

    S3 = -Rx[2].T @ t[2]  # S (link 2's origin) in link 3's frame
    if not (on_axis(t[1], 0) and on_axis(S3, 2) and on_axis(t[5], 4)):
        return none
    shoulder = t[0] + Rx[0] @ t[1]
    W4 = t[4] + Rx[4] @ t[5]  # W in link 4's frame
    d = Rx[3].T @ (S3 - t[3])  # S in joint 4's frame, about whose axis W4 turns
    hw, hd = W4 @ a[3], d @ a[3]
    wp, dp = W4 - hw * a[3], d - hd * a[3]
    rw, rd = float(np.linalg.norm(wp)), float(np.linalg.norm(dp))
    base = (hw - hd) ** 2 + rw**2 + rd**2  # |W − S|² = base − 2 rw rd cos(q4 + θ)
    if rw * rd < 1e-12:
        cmin = cmax = 0.0
    else:
        e1 = dp / rd
        theta = math.atan2(wp @ np.cross(a[3], e1), wp @ e1)
        cmin, cmax = _cos_range(arm[3].lower + theta, arm[3].upper + theta)
    u = -Rx[6].T @ t[6]  # W in link 7's frame at q7 = 0; q7 turns it about a[6]
    Finv = np.linalg.inv(F)
    return ReachBound(
        shoulder=shoulder,
        r_min=math.sqrt(max(base - 2 * rw * rd * cmax, 0.0)),
        r_max=math.sqrt(base - 2 * rw * rd * cmin),
        wrist_centre=Finv[:3, :3] @ (a[6] * (u @ a[6])) + Finv[:3, 3],
        wrist_normal=Finv[:3, :3] @ a[6],
        wrist_radius=float(np.linalg.norm(u - a[6] * (u @ a[6]))),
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
