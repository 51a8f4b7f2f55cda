"""The collision model of the Panda, the scene and the held cuboid, on `warp_kernels` sweeps.

Robot: each link's collision mesh is split into its convex parts, and each part is covered by
spheres whose centres lie inside it: a sphere centred at a point c with inscribed radius r(c)
(distance from c to the part's surface) gets radius r(c) + `margin`, and a greedy set cover picks
spheres until every mesh vertex, a dense surface sample (`surface_spacing`) and an interior
lattice are covered. Every sphere lies within `margin` of the mesh (the max outward error is at
most `margin`, 25 mm by default: 80 spheres), and every mesh vertex is inside some sphere of its link.
The spheres are the broad phase. The narrow phase confirms each sphere hit on the convex parts
themselves (`robot_hulls`: hull vertices in the link frame, `warp_kernels.narrow`): exact against
the boxes, the ground, the cuboid and the other links, up to `narrow_tol` (0.1 mm by default: a
hit may be reported where the meshes are up to that much clear, never missed). The reported robot
distances stay the spheres' lower bounds.

Environment: the scene's pedestals and table as analytic boxes (the pedestal grid gets the O(1)
fast path) plus the ground plane z = `ground_z`; the same geometry as one `wp.Mesh` for the
mesh-SDF path (there robot ↔ environment keeps the conservative sphere answer). The base link
(bolted to the ground) is not checked against the environment.

Allowed contacts: the hand and fingers touch the cuboid on purpose (ignored, whether it rests or is held);
self-collision is checked on the link pairs that the SRDF does not disable and that are not
adjacent in the chain; the held object may sink `support_tol` into the environment at the first
and the last held sample of a path (the pick grasp and the place release, where it rests on its
support): see `support_contact_tol`.
"""

import hashlib
import inspect
import json
import os
from dataclasses import dataclass
from functools import cache, lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np

from warp_kernels import (
    DEFAULT_NARROW_TOL,
    OBJECT_FIXED,
    OBJECT_HELD,
    OBJECT_NONE,
    BoxEnvironment,
    LinkHulls,
    MeshEnvironment,
    ObjectGeometry,
    SphereModel,
    SweepResult,
    check_collisions,
    sweep_collisions,
)

from .errors import ConfigError, InputError, WgpError
from .runs import atomic_file
from .transforms import check_poses, pose_inv

__all__ = [
    "DEFAULT_MARGIN",
    "DEFAULT_SUPPORT_TOL",
    "DEFAULT_SURFACE_SPACING",
    "DEFAULT_NARROW_TOL",
    "LinkSpheres",
    "fit_link_spheres",
    "robot_spheres",
    "robot_hulls",
    "geometry_cache_dir",
    "self_collision_pairs",
    "scene_environment",
    "support_contact_tol",
    "CollisionChecker",
    "OBJECT_NONE",
    "OBJECT_HELD",
    "OBJECT_FIXED",
]

DEFAULT_MARGIN = 0.025  # m, max outward error of the sphere cover (80 spheres on the Panda)
DEFAULT_SURFACE_SPACING = 0.006  # m, surface points every sphere cover must contain
DEFAULT_SUPPORT_TOL = 0.002  # m, allowed object ↔ support penetration at pick and release (IK tolerance is 1 mm)
_GRIPPER_LINKS = ("panda_hand", "panda_leftfinger", "panda_rightfinger")


@dataclass(frozen=True)
class LinkSpheres:
    """Spheres of one link, in the link frame (m)."""

    centers: np.ndarray  # (k, 3)
    radii: np.ndarray  # (k,)


def _convex_parts(mesh):
    parts = mesh.split(only_watertight=False) if len(mesh.faces) else []
    return [p.convex_hull for p in parts] or [mesh.convex_hull]


def fit_link_spheres(
    mesh, *, margin: float = DEFAULT_MARGIN, surface_spacing: float = DEFAULT_SURFACE_SPACING, candidate_spacing: float = 0.01, seed: int = 0
) -> LinkSpheres:
    """Cover a link mesh with spheres that stay within `margin` of it.

    Args:
        mesh: `trimesh.Trimesh` in the link frame (each connected part is covered as its convex hull).
        margin: max outward error, m (> 0).
        surface_spacing: spacing of the surface points that must be covered, m.
        candidate_spacing: spacing of the interior lattice of candidate centres, m (refined for thin parts).
        seed: seed of the surface sampling.

    Returns:
        `LinkSpheres`; each radius = inscribed radius at its centre + margin.
    """
    import trimesh

    if not margin > 0:
        raise ConfigError(f"margin must be > 0 (m), got {margin}")
    rng = np.random.default_rng(seed)
    centers, radii = [], []
    for hull in _convex_parts(mesh):
        normals = hull.face_normals
        offsets = np.einsum("ij,ij->i", normals, hull.triangles[:, 0])

        def depth(p):  # > 0 inside: distance to the surface of the convex hull
            return -np.max(p @ normals.T - offsets, axis=1)

        lo, hi = hull.bounds
        step = min(candidate_spacing, float(np.min(hi - lo)) / 6.0)
        axes = [np.arange(lo[i] + 0.5 * step, hi[i], step) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        r_in = depth(grid)
        cand, r_in = grid[r_in > 1e-4], r_in[r_in > 1e-4]
        count = max(200, int(hull.area / surface_spacing**2))
        surf, _ = trimesh.sample.sample_surface(hull, count, seed=int(rng.integers(1 << 31)))
        vol_step = max(2 * step, 0.01)
        vaxes = [np.arange(lo[i] + 0.5 * vol_step, hi[i], vol_step) for i in range(3)]
        vol = np.stack(np.meshgrid(*vaxes, indexing="ij"), -1).reshape(-1, 3)
        vol = vol[depth(vol) > 0]
        targets = np.vstack([hull.vertices, surf, vol])
        R = r_in + margin
        cover = np.empty((len(cand), len(targets)), bool)
        t2 = (targets**2).sum(1)
        for a in range(0, len(cand), 1024):
            c = cand[a : a + 1024]
            d2 = (c**2).sum(1)[:, None] - 2.0 * c @ targets.T + t2[None, :]
            cover[a : a + 1024] = d2 <= (R[a : a + 1024, None] ** 2) * (1 - 1e-6)
        uncovered = np.ones(len(targets), bool)
        while uncovered.any():
            gain = cover[:, uncovered].sum(1)
            k = int(np.argmax(gain + 1e-3 * R))  # ties: the bigger sphere
            if gain[k] == 0:
                raise ConfigError(f"candidate_spacing must put a candidate sphere in reach of every target point (lower it), got {candidate_spacing}")
            centers.append(cand[k])
            radii.append(R[k])
            uncovered &= ~cover[k]
    return LinkSpheres(np.array(centers), np.array(radii))


def geometry_cache_dir() -> Path | None:
    """Folder of the cached link geometry: `$WGP_CACHE_DIR`, else `$XDG_CACHE_HOME/wgp`, else `~/.cache/wgp`; None
    where there is no home folder to put it in (then nothing is cached)."""
    if os.environ.get("WGP_CACHE_DIR"):
        return Path(os.environ["WGP_CACHE_DIR"]).expanduser()
    try:
        return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser() / "wgp"
    except RuntimeError:  # no HOME and no passwd entry
        return None


@cache
def _fit_source() -> str:
    """The code that fits the meshes (a changed line is another key; the code that builds the meshes is in
    `Robot.collision_digest`), read once a process."""
    return inspect.getsource(fit_link_spheres) + inspect.getsource(_convex_parts)


def _cached_per_link(kind: str, robot, params: dict, compute, width: int) -> list[tuple[str, np.ndarray]]:
    """The (link, rows (n, width)) list `compute()` returns for `robot` and `params`, read from the geometry cache
    (`geometry_cache_dir`) where it holds them.

    The key hashes the robot's collision meshes (`Robot.collision_digest`), `params`, the fit's code and the
    versions of the libraries it uses. A file that cannot be read, or does not hold such a list, is computed
    again; a folder that cannot be written is skipped. The cache saves time (loading the meshes and fitting them:
    about 2.8 s a process), never a result. One folder serves one machine: the fit's float arithmetic may round
    otherwise on another CPU.
    """
    path = None
    try:
        versions = {name: metadata.version(name) for name in ("numpy", "scipy", "trimesh")}
        blob = json.dumps([kind, robot.collision_digest, params, _fit_source(), versions], sort_keys=True)
        folder = geometry_cache_dir()
        if folder is not None:
            path = folder / f"{kind}-{hashlib.sha256(blob.encode()).hexdigest()[:32]}.npz"
    except (OSError, TypeError, ImportError):  # no source or metadata to hash (a frozen install): no cache
        pass
    if path is not None:
        try:
            with np.load(path, allow_pickle=False) as f:
                links, counts, rows = f["links"], f["counts"], f["rows"]
            if not (links.ndim == counts.ndim == 1 and len(links) == len(counts) and counts.dtype.kind == "i"
                    and (counts >= 0).all() and rows.shape == (counts.sum(), width) and np.isfinite(rows).all()):
                raise ValueError(f"{path} does not hold per-link rows of width {width}")
            ends = np.cumsum(counts)
            return [(str(link), rows[e - n : e]) for link, n, e in zip(links, counts, ends)]
        except Exception:  # noqa: BLE001 - whatever is wrong with a cache file, it is fitted again
            pass
    found = compute()
    if path is not None:
        arrays = {"links": np.array([link for link, _ in found], dtype=str), "counts": np.array([len(r) for _, r in found], np.int64),
                  "rows": np.concatenate([r for _, r in found]) if found else np.zeros((0, width))}
        try:
            with atomic_file(path) as tmp, open(tmp, "wb") as f:  # a file object: np.savez would append .npz to a name
                np.savez(f, **arrays)
        except WgpError:  # the folder cannot be written: no cache
            pass
    return found


@lru_cache(maxsize=8)
def _robot_spheres_cached(robot, margin, surface_spacing):
    def fit():  # each sphere a row [x, y, z, radius]
        rows = []
        for link, mesh in robot.collision_meshes.items():
            s = fit_link_spheres(mesh, margin=margin, surface_spacing=surface_spacing)
            rows.append((link, np.column_stack([s.centers, s.radii])))
        return rows

    rows = _cached_per_link("spheres", robot, {"margin": margin, "surface_spacing": surface_spacing}, fit, 4)
    return {link: LinkSpheres(r[:, :3], r[:, 3]) for link, r in rows}


def robot_spheres(robot, *, margin: float = DEFAULT_MARGIN, surface_spacing: float = DEFAULT_SURFACE_SPACING) -> dict:
    """Link name -> `LinkSpheres` covering its collision mesh (cached per robot, margin and spacing, on disk too:
    `geometry_cache_dir`)."""
    return _robot_spheres_cached(robot, float(margin), float(surface_spacing))


@lru_cache(maxsize=8)
def _convex_part_vertices(robot) -> list[tuple[str, np.ndarray]]:
    """(link, hull vertices (k, 3)) of every convex part of the robot's collision meshes, m, link frame."""
    def parts():
        return [(link, np.asarray(h.vertices)) for link, m in robot.collision_meshes.items() for h in _convex_parts(m)]

    return _cached_per_link("hulls", robot, {}, parts, 3)


def robot_hulls(robot, chain) -> LinkHulls:
    """The convex parts of every link's collision mesh (hull vertices, link frame) on `chain`'s links and device
    (cached on disk: `geometry_cache_dir`).

    Each connected part is taken as its convex hull: the real geometry for the Panda (its parts are
    convex), a conservative one for a concave part.
    """
    parts = _convex_part_vertices(robot)
    return LinkHulls.from_parts(chain.link_count, [chain.link_index(link) for link, _ in parts], [v for _, v in parts],
                                device=chain.device)


def self_collision_pairs(robot, chain, links) -> list[tuple[str, str]]:
    """Link pairs (among `links`, the links with geometry) that the SRDF allows to collide and that are not adjacent.

    Adjacent = parent and child once links without geometry (panda_link8) are skipped.
    """
    links = set(links)
    names = chain.link_names

    def geometric_parent(i):
        p = int(chain.parent[i])
        while p >= 0 and names[p] not in links:
            p = int(chain.parent[p])
        return p

    adjacent = {frozenset((names[i], names[geometric_parent(i)])) for i in range(len(names)) if names[i] in links and geometric_parent(i) >= 0}
    ordered = [n for n in names if n in links]
    return [
        (a, b)
        for i, a in enumerate(ordered)
        for b in ordered[i + 1 :]
        if frozenset((a, b)) not in robot.allowed_collisions and frozenset((a, b)) not in adjacent
    ]


def scene_environment(scene, *, mesh: bool = False, device=None):
    """The scene's pedestals + table (boxes) and ground plane as a `BoxEnvironment`, or as a `MeshEnvironment`.

    `scene` is a `wgp.scene.Scene` or anything with `environment_boxes()` (or `pedestal_box_centers`
    and `pedestal_half_extents`) and `ground_z`.
    """
    if hasattr(scene, "environment_boxes"):
        c, h = scene.environment_boxes()
    else:
        c, h = np.asarray(scene.pedestal_box_centers), np.asarray(scene.pedestal_half_extents)
    plane_z = float(getattr(scene, "ground_z", 0.0))
    if mesh:
        return MeshEnvironment.from_boxes(c, h, plane_z=plane_z, device=device)
    return BoxEnvironment.from_boxes(c, h, plane_z=plane_z, device=device)


def support_contact_tol(object_mode, *, tol: float = DEFAULT_SUPPORT_TOL) -> np.ndarray:
    """Per-sample allowed object ↔ environment penetration: `tol` at the first and last held sample of each path, else 0.

    Args:
        object_mode: (batch, samples) int OBJECT_* per sample.
        tol: m, >= 0.

    Returns:
        (batch, samples) float32, m.
    """
    mode = np.asarray(object_mode)
    if mode.ndim != 2:
        raise InputError(f"object_mode must have shape (batch, samples), got {mode.shape}")
    if not tol >= 0:
        raise InputError(f"tol must be >= 0 (m), got {tol}")
    held = mode == OBJECT_HELD
    out = np.zeros(mode.shape, np.float32)
    rows = np.flatnonzero(held.any(1))
    first = np.argmax(held[rows], axis=1)
    last = mode.shape[1] - 1 - np.argmax(held[rows, ::-1], axis=1)
    out[rows, first] = tol
    out[rows, last] = tol
    return out


class CollisionChecker:
    """Robot + held cuboid vs the scene, on the primitive or the mesh-SDF environment.

    The robot's spheres are the broad phase; with `narrow_phase` every sphere hit is confirmed on the
    links' convex parts (exact against the primitive environment, the cuboid and the other links, up
    to `narrow_tol`; see `warp_kernels.narrow`). Against the mesh-SDF environment the robot ↔
    environment sphere hits stand (conservative).

    Args:
        robot: `wgp.robot.Robot`.
        scene: `wgp.scene.Scene` (or duck-typed, see `scene_environment`).
        margin: sphere-cover outward error, m.
        finger_opening: finger distance, m (default fully open).
        clearance: robot/object ↔ environment distance that still counts as a collision, m.
        narrow_phase: confirm sphere hits on the real convex geometry (False: spheres only).
        narrow_tol: m, >= 0: the narrow phase may report a hit where the true distance is below
            clearance + narrow_tol (it reports every one below clearance). Changes labels.
        surface_spacing: m, spacing of the surface points the sphere cover must contain (`fit_link_spheres`).
        device: Warp device.
    """

    def __init__(self, robot, scene, *, margin: float = DEFAULT_MARGIN, finger_opening: float | None = None,
                 clearance: float = 0.0, narrow_phase: bool = True, narrow_tol: float = DEFAULT_NARROW_TOL,
                 surface_spacing: float = DEFAULT_SURFACE_SPACING, device=None):
        if not (np.isfinite(narrow_tol) and narrow_tol >= 0):
            raise ConfigError(f"narrow_tol must be >= 0 (m), got {narrow_tol}")
        self.robot = robot
        self.margin = float(margin)
        self.clearance = float(clearance)
        self.narrow_tol = float(narrow_tol)
        chain = robot.chain(finger_opening=finger_opening, device=device)
        self.hulls = robot_hulls(robot, chain) if narrow_phase else None
        spheres = robot_spheres(robot, margin=margin, surface_spacing=surface_spacing)
        links, centers, radii = [], [], []
        for name, s in spheres.items():
            links += [chain.link_index(name)] * len(s.radii)
            centers.append(s.centers)
            radii.append(s.radii)
        self.self_pairs = self_collision_pairs(robot, chain, spheres.keys())
        self.model = SphereModel.from_arrays(
            chain,
            sphere_link=links,
            sphere_center=np.vstack(centers),
            sphere_radius=np.concatenate(radii),
            self_pairs=self.self_pairs,
            env_links=[n for n in spheres if n != robot.root_link],
            gripper_links=[n for n in _GRIPPER_LINKS if n in spheres],
            tool_link=robot.tool_link,
            tool_offset=robot.tcp_offset,
        )
        self.scene = scene
        self.env = scene_environment(scene, device=chain.device)
        self._mesh_env = None
        self.object = ObjectGeometry.cuboid(np.asarray(scene.cuboid_size), device=chain.device)

    @property
    def chain(self):
        return self.model.chain

    @property
    def sphere_count(self) -> int:
        return self.model.sphere_count

    @property
    def mesh_env(self) -> MeshEnvironment:
        """The scene as one `wp.Mesh` (built on first use)."""
        if self._mesh_env is None:
            self._mesh_env = scene_environment(self.scene, mesh=True, device=self.chain.device)
        return self._mesh_env

    def _env(self, use_mesh):
        return self.mesh_env if use_mesh else self.env

    @staticmethod
    def _T_G_O(T_O_G):
        if T_O_G is None:
            return None
        return pose_inv(check_poses("T_O_G", T_O_G))

    def check(self, q, *, T_O_G=None, held=None, object_tol=0.0, extra_clearance: float = 0.0, use_mesh: bool = False,
              threads=None) -> np.ndarray:
        """True where configuration q collides (robot vs scene, self, and the held object if any).

        Args:
            q: (n, 7) joint positions, rad.
            T_O_G: (n, 7) or (7,) grasp = tool pose in the object frame; the object is held where given.
            held: (n,) bool, which rows hold the object (default: all rows when T_O_G is given).
            object_tol: (n,) or scalar allowed object ↔ environment penetration, m.
            extra_clearance: m, >= 0: also a collision where the robot or held object comes this close to the
                scene, another link or the held object (a planner's safety margin between checked states).
            use_mesh: use the mesh-SDF environment.
        """
        n = np.shape(q)[0] if not hasattr(q, "shape") else q.shape[0]
        mode = OBJECT_NONE if T_O_G is None else (OBJECT_HELD if held is None else np.where(np.asarray(held), OBJECT_HELD, OBJECT_NONE))
        hit = check_collisions(
            self.model, self._env(use_mesh), q, object=self.object, object_mode=np.broadcast_to(np.int32(mode), (n,)),
            T_G_O=self._T_G_O(T_O_G), object_tol=object_tol, clearance=self.clearance + extra_clearance,
            self_clearance=extra_clearance, hulls=self.hulls, narrow_tol=self.narrow_tol, threads=threads,
        )
        return hit.numpy() != 0

    def sweep(self, q, *, segment=None, T_O_G=None, object_mode=None, T_W_O=None, object_tol=None,
              cutoff: float | None = None, contact_cutoff: float | None = None, sample_count=None,
              use_mesh: bool = False, threads=None) -> SweepResult:
        """Per-sample distances and first hits along joint paths (see `warp_kernels.sweep_collisions`), as numpy arrays.

        Args:
            q: (batch, samples, 7) joint paths, rad.
            segment: (batch, samples) segment id per sample.
            T_O_G: (batch, 7) or (7,) grasp in the object frame (held samples).
            object_mode: (batch, samples) OBJECT_NONE / OBJECT_HELD / OBJECT_FIXED; default held
                everywhere when T_O_G is given, else none.
            T_W_O: (batch, 7) resting object pose (fixed samples).
            object_tol: (batch, samples) allowed object ↔ environment penetration, m; default
                `support_contact_tol(object_mode)`.
            cutoff: distance saturation, m (default the environment's); smaller is faster.
            contact_cutoff: saturation of the self and robot ↔ object distances, m (default `cutoff`).
            sample_count: (batch,) samples checked per path; later ones are skipped.
        """
        shape = np.shape(q)[:2]
        if object_mode is None:
            object_mode = np.full(shape, OBJECT_HELD if T_O_G is not None else OBJECT_NONE, np.int32)
        object_mode = np.broadcast_to(np.asarray(object_mode), shape)
        if object_tol is None:
            object_tol = support_contact_tol(object_mode)
        return sweep_collisions(
            self.model, self._env(use_mesh), q, segment=segment, object=self.object, object_mode=object_mode,
            T_G_O=self._T_G_O(T_O_G), T_W_O=T_W_O, object_tol=object_tol, clearance=self.clearance, hulls=self.hulls,
            narrow_tol=self.narrow_tol, cutoff=cutoff,
            contact_cutoff=contact_cutoff, sample_count=sample_count, threads=threads,
        ).numpy()

    def is_valid(self, q) -> bool:
        """One configuration (7,) is collision-free (robot only): a state validity checker for planners."""
        return not bool(self.check(np.asarray(q, dtype=np.float64).reshape(1, -1))[0])
