"""Exact collision reference for tests and benchmarks: python-fcl on the real Panda link meshes.

Geometry: each link's collision mesh (triangles, as `wgp.robot` loads them) as an FCL BVH posed by
FK; the scene's pedestals and table as FCL boxes; the held cuboid as an FCL box; the ground
z = ground_z as a half-space (exact in numpy: the lowest mesh vertex). The same rules as
`wgp.collision.CollisionChecker`: the base link is not checked against the environment (it is
bolted to the ground); self-collision only on `wgp.collision.self_collision_pairs`; the hand and
fingers may touch the held cuboid. FCL tests the triangles of a mesh: a link collides with a box
when a triangle meets the solid box; two links (or a link and the cuboid) whose surfaces do not
meet still collide when one lies inside the other, which the winding number of one vertex in the
other closed mesh decides.

`FclReference.query(q, T_O_G)` gives, per configuration, whether it collides and its clearance:
the smallest exact distance over all checked pairs (0 where it collides), saturated at `cap`.
"""

import fcl
import numpy as np

from warp_kernels import eval_fk
from wgp.collision import self_collision_pairs
from wgp.transforms import pose_inv, pose_mul, quat_to_matrix

_GRIPPER = ("panda_hand", "panda_leftfinger", "panda_rightfinger")


def _bvh(mesh):
    m = fcl.BVHModel()
    m.beginModel(len(mesh.vertices), len(mesh.faces))
    m.addSubModel(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32))
    m.endModel()
    return m


def _inside(vertices, faces, p) -> bool:
    """Whether point p (3,) is inside the closed triangle mesh: generalized winding number > 1/2 (van Oosterom–Strackee)."""
    a, b, c = (vertices[faces[:, i]] - p for i in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb
    return abs(np.sum(np.arctan2(det, den))) / (2 * np.pi) > 0.5


def _transform(pose):
    return fcl.Transform(quat_to_matrix(pose[3:]), pose[:3])


class FclReference:
    """Exact robot (+ held cuboid) vs scene and self collision, one configuration at a time.

    Args:
        robot: `wgp.robot.Robot`.
        scene: anything with `environment_boxes()`, `ground_z` and `cuboid_size` (a `wgp.scene.Scene`).
        chain: the chain the configurations are for (default `robot.chain()`).
    """

    def __init__(self, robot, scene, chain=None):
        self.robot = robot
        self.chain = robot.chain() if chain is None else chain
        meshes = robot.collision_meshes
        self.links = list(meshes)
        self.index = {n: self.chain.link_index(n) for n in self.links}
        self.bvh = {n: _bvh(m) for n, m in meshes.items()}
        self.vertices = {n: np.asarray(m.vertices, np.float64) for n, m in meshes.items()}
        self.faces = {n: np.asarray(m.faces) for n, m in meshes.items()}
        centre = {n: 0.5 * (v.min(0) + v.max(0)) for n, v in self.vertices.items()}
        self.centre = centre
        self.radius = {n: float(np.linalg.norm(v - centre[n], axis=1).max()) for n, v in self.vertices.items()}
        self.pairs = self_collision_pairs(robot, self.chain, self.links)
        c, h = scene.environment_boxes()
        self.box_center, self.box_half = np.asarray(c, np.float64), np.asarray(h, np.float64)
        self.boxes = [fcl.CollisionObject(fcl.Box(*(2 * hh)), fcl.Transform(cc)) for cc, hh in zip(self.box_center, self.box_half)]
        self.ground_z = float(scene.ground_z)
        self.cuboid_half = 0.5 * np.asarray(scene.cuboid_size, np.float64)
        self.cuboid = fcl.Box(*np.asarray(scene.cuboid_size, np.float64))
        self.tcp = np.array([*robot.tcp_offset, 0, 0, 0, 1.0])

    @staticmethod
    def _pair(a, b, cap):
        """(collides, distance saturated at cap) of two FCL objects."""
        if fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()):
            return True, 0.0
        return False, min(cap, float(fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult())))

    def query(self, q, T_O_G=None, *, cap: float = 0.01):
        """Exact collision of each configuration.

        Args:
            q: (n, dof) joint positions, rad.
            T_O_G: (n, 7) or (7,) grasp (tool pose in the object frame) where the cuboid is held; None: no object.
            cap: m, clearances saturate here (pairs whose bounding spheres are further apart are skipped).

        Returns:
            dict of (n,) arrays: `collides` (bool) and `clearance` (m, 0 where it collides), and per kind
            `env`, `self`, `object` (bool: robot ↔ scene, self, cuboid ↔ robot or scene).
        """
        q = np.asarray(q, np.float64)
        n = len(q)
        body = eval_fk(self.chain, q).numpy().astype(np.float64)
        out = {k: np.zeros(n, bool) for k in ("env", "self", "object")}
        clear = np.full(n, cap)
        tgo = None if T_O_G is None else np.broadcast_to(pose_inv(np.asarray(T_O_G, np.float64).reshape(-1, 7)), (n, 7))
        for b in range(n):
            X = {l: body[b, i] for l, i in self.index.items()}
            obj = {l: fcl.CollisionObject(self.bvh[l], _transform(X[l])) for l in self.links}
            ctr = {l: X[l][:3] + quat_to_matrix(X[l][3:]) @ self.centre[l] for l in self.links}

            def note(kind, hit, d):
                out[kind][b] |= hit
                clear[b] = min(clear[b], d)

            for l in self.links:
                if l == self.robot.root_link:
                    continue
                z = (self.vertices[l] @ quat_to_matrix(X[l][3:]).T)[:, 2].min() + X[l][2] - self.ground_z
                note("env", z < 0, max(z, 0.0))
                gap = np.linalg.norm(np.maximum(np.abs(ctr[l] - self.box_center) - self.box_half, 0), axis=1) - self.radius[l]
                for k in np.flatnonzero(gap < cap):
                    note("env", *self._pair(obj[l], self.boxes[k], cap))
            def world(l):
                return self.vertices[l] @ quat_to_matrix(X[l][3:]).T + X[l][:3]

            for a, c in self.pairs:
                if np.linalg.norm(ctr[a] - ctr[c]) - self.radius[a] - self.radius[c] < cap:
                    hit, d = self._pair(obj[a], obj[c], cap)
                    if not hit and (_inside(world(a), self.faces[a], world(c)[0]) or _inside(world(c), self.faces[c], world(a)[0])):
                        hit, d = True, 0.0
                    note("self", hit, d)
            if tgo is not None:
                T_W_O = pose_mul(pose_mul(X[self.robot.tool_link], self.tcp), tgo[b])
                box = fcl.CollisionObject(self.cuboid, _transform(T_W_O))
                r_o = float(np.linalg.norm(self.cuboid_half))
                for l in self.links:
                    if l not in _GRIPPER and np.linalg.norm(ctr[l] - T_W_O[:3]) - self.radius[l] - r_o < cap:
                        hit, d = self._pair(obj[l], box, cap)
                        if not hit and _inside(world(l), self.faces[l], T_W_O[:3]):  # the cuboid inside the link
                            hit, d = True, 0.0
                        note("object", hit, d)
                gap = np.linalg.norm(np.maximum(np.abs(T_W_O[:3] - self.box_center) - self.box_half, 0), axis=1) - r_o
                for k in np.flatnonzero(gap < cap):
                    note("object", *self._pair(box, self.boxes[k], cap))
                corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * self.cuboid_half
                zo = (corners @ quat_to_matrix(T_W_O[3:]).T)[:, 2].min() + T_W_O[2] - self.ground_z
                note("object", zo < 0, max(zo, 0.0))
        out["collides"] = out["env"] | out["self"] | out["object"]
        out["clearance"] = clear
        return out


def near_contact_configs(robot, scene, n: int, *, seed: int = 0, height: float = 0.06, tilt: float = 0.8, chain=None):
    """Arm configurations with the TCP 0–`height` m above a pedestal top, from `warp_kernels.solve_ik`.

    Targets: a random pedestal, a point uniform over its top, z = top + U(0, height); the tool
    approach axis within `tilt` rad of straight down, random spin. Unsolved targets are dropped.

    Returns:
        (m <= n, dof) float64 joint positions, rad.
    """
    from scipy.spatial.transform import Rotation

    from warp_kernels import solve_ik

    chain = robot.chain() if chain is None else chain
    rng = np.random.default_rng(seed)
    k = rng.integers(0, len(scene.pedestal_centers), n)
    half = np.asarray(scene.pedestal_half_extents).reshape(-1, 3)[0]
    p = np.asarray(scene.pedestal_centers)[k] + np.column_stack([rng.uniform(-1, 1, (n, 2)) * half[:2], rng.uniform(0, height, n)])
    axis = rng.normal(size=(n, 3)) * [1, 1, 0]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    R = (Rotation.from_rotvec(axis * rng.uniform(0, tilt, (n, 1))) * Rotation.from_euler("x", np.pi)
         * Rotation.from_euler("z", rng.uniform(-np.pi, np.pi, (n, 1))))
    res = solve_ik(chain, np.hstack([p, R.as_quat()]), link=robot.tool_link, offset=robot.tcp_offset).numpy()
    return res["q"][res["success"]].astype(np.float64)
