"""Signed distances to a static environment: analytic boxes + plane, or a `wp.Mesh`.

Two environment kinds share one interface, so every kernel is written once (generic `Any`
argument) and Warp picks the `wp.func` overload by the struct type:

- `BoxEnvData` (built by `BoxEnvironment`): a ground plane (normal +Z), a general list of
  axis-aligned boxes, and a *grid* fast path for a zero-gap grid of equal boxes (the pedestals).
- `MeshEnvData` (built by `MeshEnvironment`): one closed triangle mesh, signed by the winding
  number (`wp.mesh_query_point_sign_winding_number`), so overlapping closed parts (adjacent
  pedestals, the table) are fine.

Semantics of every distance here: `env_distance(env, p, cutoff)` returns
`min(sdf(p), cutoff)`, where `sdf` is the minimum over the primitives of each primitive's exact
signed distance (negative inside), exact for any cutoff. Callers that only need "closer than r?"
pass `cutoff = r` and the query touches only the primitives within r (grid cells within r, none
when p is more than r above the grid top). Each environment has a default saturation
`max_cutoff` (0.2 m) at which the sweeps report distances.

`env_distance` also takes an `ObjectData` (the cuboid, with `p` in its frame), so sphere loops
run against either.

Building blocks (`@wp.func`): `box_sdf`, `obb_box_separation`, `env_distance`,
`env_object_distance`. Launchers: `eval_sdf` (`wp.array` or numpy points in, a `wp.array` out, no host
copy for device inputs). Helpers: `box_mesh`, `check_env`.
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from ._validate import InputError, cached_copy, check_array, check_output, check_scalar, resolve_device

__all__ = [
    "BoxEnvData",
    "MeshEnvData",
    "ObjectData",
    "BoxEnvironment",
    "MeshEnvironment",
    "ObjectGeometry",
    "box_sdf",
    "obb_box_separation",
    "env_distance",
    "env_object_distance",
    "check_env",
    "eval_sdf",
    "box_mesh",
]

_BIG = 1.0e6
_QUERY_PAD = 0.15  # m, mesh queries search this much beyond the saturation distance


@wp.struct
class BoxEnvData:
    """Analytic environment: plane + general axis-aligned boxes + a zero-gap grid of equal boxes."""

    plane_z: float  # m, height of the ground plane (normal +Z); ignored unless has_plane
    has_plane: int
    box_center: wp.array[wp.vec3]  # (box_count,) m, general boxes (not in the grid)
    box_half: wp.array[wp.vec3]  # (box_count,) m, half extents
    box_count: int
    box_top: float  # m, highest top face of the general boxes (skip them for points higher than d above it)
    grid_occupied: wp.array2d[wp.int32]  # (grid_nx, grid_ny) 1 where the cell holds a box
    grid_nx: int
    grid_ny: int
    grid_origin: wp.vec3  # m, min corner of cell (0, 0): (x0, y0, z_bottom)
    grid_cell: wp.vec3  # m, cell size (sx, sy, box height)


@wp.struct
class MeshEnvData:
    """Mesh environment: one closed mesh built with winding-number support."""

    mesh: wp.uint64  # wp.Mesh id
    max_dist: float  # m, query radius = saturation + 0.15 (covers sphere radii up to 0.15 m)


@wp.struct
class ObjectData:
    """A held cuboid: analytic box (box environment) and surface points (mesh environment)."""

    half: wp.vec3  # m, half extents in the object frame
    point: wp.array[wp.vec3]  # (point_count,) m, surface points in the object frame
    point_count: int
    radius: float  # m, bounding-sphere radius = |half|


# ---------------------------------------------------------------------------------------------
# building blocks


@wp.func
def box_sdf(center: wp.vec3, half: wp.vec3, p: wp.vec3) -> float:
    """Exact signed distance (m) from `p` to an axis-aligned box (negative inside)."""
    d = p - center
    q = wp.vec3(wp.abs(d[0]) - half[0], wp.abs(d[1]) - half[1], wp.abs(d[2]) - half[2])
    outside = wp.length(wp.vec3(wp.max(q[0], 0.0), wp.max(q[1], 0.0), wp.max(q[2], 0.0)))
    inside = wp.min(wp.max(q[0], wp.max(q[1], q[2])), 0.0)
    return outside + inside


@wp.func
def _sat_axis(axis: wp.vec3, t: wp.vec3, R: wp.mat33, h_o: wp.vec3, h_b: wp.vec3, best: float) -> float:
    n = wp.length(axis)
    if n < 1.0e-6:
        return best
    a = axis / n
    r_o = h_o[0] * wp.abs(wp.dot(a, wp.vec3(R[0, 0], R[1, 0], R[2, 0])))
    r_o += h_o[1] * wp.abs(wp.dot(a, wp.vec3(R[0, 1], R[1, 1], R[2, 1])))
    r_o += h_o[2] * wp.abs(wp.dot(a, wp.vec3(R[0, 2], R[1, 2], R[2, 2])))
    r_b = h_b[0] * wp.abs(a[0]) + h_b[1] * wp.abs(a[1]) + h_b[2] * wp.abs(a[2])
    return wp.max(best, wp.abs(wp.dot(t, a)) - r_o - r_b)


@wp.func
def obb_box_separation(c_o: wp.vec3, R: wp.mat33, h_o: wp.vec3, c_b: wp.vec3, h_b: wp.vec3) -> float:
    """Signed separation (m) of an oriented box (centre c_o, rotation R, half h_o) and an axis-aligned box.

    The largest gap over the 15 separating axes: > 0 means disjoint and is a lower bound on their
    distance (exact for face contacts); <= 0 means they overlap, and it is minus the penetration
    depth (the smallest translation along those axes that separates them).
    """
    t = c_o - c_b
    best = float(-_BIG)
    for i in range(3):
        e = wp.vec3(0.0)
        e[i] = 1.0
        best = _sat_axis(e, t, R, h_o, h_b, best)
        best = _sat_axis(wp.vec3(R[0, i], R[1, i], R[2, i]), t, R, h_o, h_b, best)
    for i in range(3):
        e = wp.vec3(0.0)
        e[i] = 1.0
        for j in range(3):
            best = _sat_axis(wp.cross(e, wp.vec3(R[0, j], R[1, j], R[2, j])), t, R, h_o, h_b, best)
    return best


@wp.func
def _grid_cell_range(lo: float, hi: float, origin: float, cell: float, n: int) -> wp.vec2i:
    i0 = wp.max(int(wp.floor((lo - origin) / cell)), 0)
    i1 = wp.min(int(wp.floor((hi - origin) / cell)), n - 1)
    return wp.vec2i(i0, i1)


@wp.func
def env_distance(env: BoxEnvData, p: wp.vec3, cutoff: float) -> float:
    """min(signed distance from `p` to the box environment, `cutoff`), m (exact for any cutoff).

    The grid part only visits the cells within `cutoff` of `p` and none when `p` is more than
    `cutoff` above the grid top.
    """
    d = cutoff
    if env.has_plane != 0:
        d = wp.min(d, p[2] - env.plane_z)
    if p[2] - env.box_top < d:
        for k in range(env.box_count):
            d = wp.min(d, box_sdf(env.box_center[k], env.box_half[k], p))
    o = env.grid_origin
    c = env.grid_cell
    if env.grid_nx > 0 and p[2] - (o[2] + c[2]) < d:
        w = wp.max(d, 0.0)
        ix = _grid_cell_range(p[0] - w, p[0] + w, o[0], c[0], env.grid_nx)
        iy = _grid_cell_range(p[1] - w, p[1] + w, o[1], c[1], env.grid_ny)
        half = 0.5 * c
        for i in range(ix[0], ix[1] + 1):
            for j in range(iy[0], iy[1] + 1):
                if env.grid_occupied[i, j] != 0:
                    center = o + wp.vec3((float(i) + 0.5) * c[0], (float(j) + 0.5) * c[1], half[2])
                    d = wp.min(d, box_sdf(center, half, p))
    return d


@wp.func
def env_distance(env: MeshEnvData, p: wp.vec3, cutoff: float) -> float:
    """min(signed distance from `p` to the mesh, `cutoff`), m; sign from the winding number."""
    q = wp.mesh_query_point_sign_winding_number(env.mesh, p, env.max_dist, 2.0, 0.5)
    if not q.result:
        return cutoff
    cp = wp.mesh_eval_position(env.mesh, q.face, q.u, q.v)
    return wp.min(q.sign * wp.length(p - cp), cutoff)


@wp.func
def env_distance(env: ObjectData, p: wp.vec3, cutoff: float) -> float:
    """min(signed distance from `p` to the cuboid, `cutoff`), m, with `p` in the object frame."""
    return wp.min(box_sdf(wp.vec3(0.0), env.half, p), cutoff)


@wp.func
def env_object_distance(env: BoxEnvData, obj: ObjectData, X_W_O: wp.transform, cutoff: float) -> float:
    """min(signed separation of the cuboid at `X_W_O` from the box environment, `cutoff`), m.

    Plane: exact (lowest corner). Boxes: `obb_box_separation` (exact penetration depth, a lower
    bound of the gap when apart).
    """
    c_o = wp.transform_get_translation(X_W_O)
    if env_distance(env, c_o, cutoff + obj.radius) - obj.radius >= cutoff:  # bounding sphere is clear
        return cutoff
    R = wp.quat_to_matrix(wp.transform_get_rotation(X_W_O))
    h = obj.half
    ext = wp.vec3(
        wp.abs(R[0, 0]) * h[0] + wp.abs(R[0, 1]) * h[1] + wp.abs(R[0, 2]) * h[2],
        wp.abs(R[1, 0]) * h[0] + wp.abs(R[1, 1]) * h[1] + wp.abs(R[1, 2]) * h[2],
        wp.abs(R[2, 0]) * h[0] + wp.abs(R[2, 1]) * h[1] + wp.abs(R[2, 2]) * h[2],
    )  # world half extents of the object's AABB
    d = cutoff
    if env.has_plane != 0:
        d = wp.min(d, c_o[2] - ext[2] - env.plane_z)
    if c_o[2] - ext[2] - env.box_top < d:
        for k in range(env.box_count):
            d = wp.min(d, obb_box_separation(c_o, R, h, env.box_center[k], env.box_half[k]))
    o = env.grid_origin
    c = env.grid_cell
    if env.grid_nx > 0 and c_o[2] - ext[2] - (o[2] + c[2]) < d:
        w = wp.max(d, 0.0)
        ix = _grid_cell_range(c_o[0] - ext[0] - w, c_o[0] + ext[0] + w, o[0], c[0], env.grid_nx)
        iy = _grid_cell_range(c_o[1] - ext[1] - w, c_o[1] + ext[1] + w, o[1], c[1], env.grid_ny)
        half = 0.5 * c
        for i in range(ix[0], ix[1] + 1):
            for j in range(iy[0], iy[1] + 1):
                if env.grid_occupied[i, j] != 0:
                    center = o + wp.vec3((float(i) + 0.5) * c[0], (float(j) + 0.5) * c[1], half[2])
                    d = wp.min(d, obb_box_separation(c_o, R, h, center, half))
    return d


@wp.func
def env_object_distance(env: MeshEnvData, obj: ObjectData, X_W_O: wp.transform, cutoff: float) -> float:
    """min(smallest mesh signed distance over the cuboid's surface points at `X_W_O`, `cutoff`), m."""
    d = cutoff
    if env_distance(env, wp.transform_get_translation(X_W_O), cutoff + obj.radius) - obj.radius >= cutoff:
        return cutoff  # bounding sphere is clear
    for k in range(obj.point_count):
        d = wp.min(d, env_distance(env, wp.transform_point(X_W_O, obj.point[k]), cutoff))
    return d


# ---------------------------------------------------------------------------------------------
# host-side environments


def _as_boxes(centers, half_extents) -> tuple[np.ndarray, np.ndarray]:
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3) if np.size(centers) else np.zeros((0, 3))
    h = np.asarray(half_extents, dtype=np.float64).reshape(-1, 3) if np.size(half_extents) else np.zeros((0, 3))
    if c.shape != h.shape:
        raise InputError(f"centers and half_extents must both have shape (B, 3), got {c.shape} and {h.shape}")
    if not (np.isfinite(c).all() and np.isfinite(h).all()):
        raise InputError("centers and half_extents must hold finite values, got NaN or inf")
    if np.any(h <= 0):
        raise InputError(f"half_extents must hold values > 0 (m), got {h[h <= 0][0]:g}")
    return c, h


def _detect_grid(c: np.ndarray, h: np.ndarray, tol: float = 1e-6):
    """Split boxes into a zero-gap grid of equal boxes standing on one z range (the largest such set) and the rest."""
    if len(c) < 2:
        return None, np.arange(len(c))
    keys = np.round(np.hstack([h, c[:, 2:3]]) / tol).astype(np.int64)
    uniq, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    g = int(np.argmax(counts))
    members = np.flatnonzero(inv.reshape(-1) == g)
    if len(members) < 2:
        return None, np.arange(len(c))
    half = h[members[0]]
    cell = 2.0 * half
    ref = c[members[0], :2] - half[:2]
    rel = (c[members, :2] - half[:2] - ref) / cell[:2]
    idx = np.round(rel)
    on_lattice = np.all(np.abs(rel - idx) < 1e-4, axis=1)
    members, idx = members[on_lattice], idx[on_lattice].astype(np.int64)
    if len(members) < 2:
        return None, np.arange(len(c))
    lo = idx.min(axis=0)
    idx -= lo
    n = idx.max(axis=0) + 1
    occ = np.zeros((int(n[0]), int(n[1])), dtype=np.int32)
    occ[idx[:, 0], idx[:, 1]] += 1
    if occ.max() > 1:  # duplicate boxes: keep it general
        return None, np.arange(len(c))
    origin = np.array([ref[0] + lo[0] * cell[0], ref[1] + lo[1] * cell[1], c[members[0], 2] - half[2]])
    rest = np.setdiff1d(np.arange(len(c)), members)
    return (origin, cell, occ), rest


@dataclass(frozen=True, eq=False)
class BoxEnvironment:
    """Ground plane + axis-aligned boxes, with the grid fast path found automatically.

    Build with `BoxEnvironment.from_boxes(...)`. `data` is the `BoxEnvData` struct to pass to
    kernels. `grid_box_count` boxes were recognised as a zero-gap grid of equal boxes (exact
    same distances, O(1) cells per query); the others are checked one by one.
    """

    centers: np.ndarray  # (B, 3) m
    half_extents: np.ndarray  # (B, 3) m
    plane_z: float | None  # m, ground plane height (normal +Z), None for no plane
    grid_box_count: int
    max_cutoff: float  # m, saturation of reported distances
    device: wp.Device
    data: BoxEnvData = field(repr=False)
    _copies: dict = field(default_factory=dict, repr=False)

    @staticmethod
    def from_boxes(
        centers, half_extents, *, plane_z: float | None = 0.0, use_grid: bool = True, max_cutoff: float = 0.2, device=None
    ) -> "BoxEnvironment":
        """Args:
        centers: (B, 3) box centres, m.
        half_extents: (B, 3) box half extents (> 0), m.
        plane_z: ground plane height, m (normal +Z, solid below); None for no plane.
        use_grid: look for a zero-gap grid of equal boxes and use the O(1) cell lookup for it.
        max_cutoff: distances reported by the sweeps saturate here, m (> 0).
        device: Warp device.
        """
        device = resolve_device(device)
        c, h = _as_boxes(centers, half_extents)
        plane_z = None if plane_z is None else check_scalar("plane_z", plane_z, unit="m")
        grid, rest = _detect_grid(c, h) if use_grid else (None, np.arange(len(c)))
        data = BoxEnvData()
        data.plane_z = float(plane_z) if plane_z is not None else 0.0
        data.has_plane = int(plane_z is not None)
        data.box_center = wp.array(c[rest].astype(np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)
        data.box_half = wp.array(h[rest].astype(np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)
        data.box_count = len(rest)
        data.box_top = float((c[rest, 2] + h[rest, 2]).max()) if len(rest) else -_BIG
        if grid is None:
            data.grid_occupied = wp.zeros((1, 1), dtype=wp.int32, device=device)
            data.grid_nx, data.grid_ny = 0, 0
            data.grid_origin, data.grid_cell = wp.vec3(0.0), wp.vec3(1.0)
            grid_count = 0
        else:
            origin, cell, occ = grid
            data.grid_occupied = wp.array(occ, dtype=wp.int32, device=device)
            data.grid_nx, data.grid_ny = occ.shape
            data.grid_origin, data.grid_cell = wp.vec3(*origin.astype(np.float32)), wp.vec3(*cell.astype(np.float32))
            grid_count = int(occ.sum())
        max_cutoff = check_scalar("max_cutoff", max_cutoff, lo=0.0, lo_open=True, unit="m")
        return BoxEnvironment(
            centers=c, half_extents=h, plane_z=plane_z, grid_box_count=grid_count, max_cutoff=float(max_cutoff),
            device=device, data=data,
        )

    def on(self, device) -> "BoxEnvironment":
        """This environment on `device`; copies are cached."""
        return cached_copy(self, device, lambda d: BoxEnvironment.from_boxes(
            self.centers, self.half_extents, plane_z=self.plane_z, use_grid=self.grid_box_count > 0, max_cutoff=self.max_cutoff, device=d
        ))


def box_mesh(centers, half_extents) -> tuple[np.ndarray, np.ndarray]:
    """Triangle meshes of axis-aligned boxes, concatenated: vertices (8B, 3) m and faces (12B, 3), outward (CCW) winding."""
    c, h = _as_boxes(centers, half_extents)
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    # vertex index = 4*(x>0) + 2*(y>0) + (z>0); two CCW triangles per face seen from outside
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tri = np.array([[a, b, cc] for a, b, cc, d in quads] + [[a, cc, d] for a, b, cc, d in quads], dtype=np.int32)
    verts = (c[:, None, :] + signs[None] * h[:, None, :]).reshape(-1, 3)
    faces = (tri[None] + 8 * np.arange(len(c), dtype=np.int32)[:, None, None]).reshape(-1, 3)
    return verts, faces


@dataclass(frozen=True, eq=False)
class MeshEnvironment:
    """A closed triangle mesh environment (`wp.Mesh` with winding numbers). `data` is the `MeshEnvData` struct.

    `max_dist` (m) is the saturation of reported distances; queries search 0.15 m beyond it. A
    point deeper inside the solid than that reads as outside: keep boxes thinner than 2 × (max_dist + 0.15).
    """

    vertices: np.ndarray  # (V, 3) m
    faces: np.ndarray  # (F, 3) int32
    max_dist: float  # m
    device: wp.Device
    mesh: wp.Mesh = field(repr=False)
    data: MeshEnvData = field(repr=False)
    _copies: dict = field(default_factory=dict, repr=False)

    @staticmethod
    def from_mesh(vertices, faces, *, max_dist: float = 0.2, device=None) -> "MeshEnvironment":
        """Args:
        vertices: (V, 3) m. faces: (F, 3) vertex indices, outward winding; closed parts may overlap.
        max_dist: query radius, m (> 0).
        device: Warp device.
        """
        device = resolve_device(device)
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or not np.isfinite(v).all():
            raise InputError(f"vertices must be a finite (V >= 3, 3) array (m), got shape {v.shape}" + ("" if np.isfinite(v).all() else " with NaN or inf"))
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or f.dtype.kind not in "iu" or f.min() < 0 or f.max() >= len(v):
            raise InputError(f"faces must be a (F >= 1, 3) integer array of vertex indices in [0, {len(v)}), "
                             f"got shape {f.shape}, dtype {f.dtype}" + (f", values in [{f.min()}, {f.max()}]" if f.size and f.dtype.kind in "iu" else ""))
        max_dist = check_scalar("max_dist", max_dist, lo=0.0, lo_open=True, unit="m")
        mesh = wp.Mesh(
            points=wp.array(v.astype(np.float32), dtype=wp.vec3, device=device),
            indices=wp.array(f.astype(np.int32).reshape(-1), dtype=wp.int32, device=device),
            support_winding_number=True,
        )
        data = MeshEnvData()
        data.mesh = mesh.id
        data.max_dist = float(max_dist) + _QUERY_PAD
        return MeshEnvironment(vertices=v, faces=f.astype(np.int32), max_dist=float(max_dist), device=device, mesh=mesh, data=data)

    @staticmethod
    def from_boxes(
        centers, half_extents, *, plane_z: float | None = 0.0, plane_half_size: float = 2.0, plane_depth: float = 0.1,
        max_dist: float = 0.2, device=None,
    ) -> "MeshEnvironment":
        """The same geometry as `BoxEnvironment.from_boxes` as one mesh; the plane becomes a slab.

        Args:
            centers, half_extents: (B, 3) boxes, m.
            plane_z: ground height, m, or None; meshed as a slab |x|, |y| <= plane_half_size,
                `plane_depth` thick (the plane and the slab agree within that footprint).
            max_dist: query radius, m.
            device: Warp device.
        """
        c, h = _as_boxes(centers, half_extents)
        if plane_z is not None:
            c = np.vstack([c, [0.0, 0.0, plane_z - 0.5 * plane_depth]])
            h = np.vstack([h, [plane_half_size, plane_half_size, 0.5 * plane_depth]])
        if len(c) == 0:
            raise InputError("centers or plane_z must give a mesh environment at least one box or a plane, got no boxes and plane_z None")
        v, f = box_mesh(c, h)
        return MeshEnvironment.from_mesh(v, f, max_dist=max_dist, device=device)

    @property
    def max_cutoff(self) -> float:
        return float(self.max_dist)

    def on(self, device) -> "MeshEnvironment":
        """This environment on `device`; copies are cached."""
        return cached_copy(self, device, lambda d: MeshEnvironment.from_mesh(self.vertices, self.faces, max_dist=self.max_dist, device=d))


@dataclass(frozen=True, eq=False)
class ObjectGeometry:
    """A cuboid for the sweeps: `data` is the `ObjectData` struct (box + surface point lattice)."""

    size: np.ndarray  # (3,) m, edge lengths
    points: np.ndarray  # (N, 3) m, surface points in the object frame (corners included)
    device: wp.Device
    data: ObjectData = field(repr=False)
    _copies: dict = field(default_factory=dict, repr=False)

    @staticmethod
    def cuboid(size, *, point_spacing: float = 0.01, device=None) -> "ObjectGeometry":
        """A cuboid centred on its frame.

        Args:
            size: (3,) edge lengths, m (> 0).
            point_spacing: largest spacing of the surface point lattice used against a mesh
                environment, m; an environment edge can hide up to about half of it.
            device: Warp device.
        """
        device = resolve_device(device)
        s = np.asarray(size, dtype=np.float64).reshape(-1)
        if s.shape != (3,) or not np.isfinite(s).all() or np.any(s <= 0):
            raise InputError(f"size must be 3 finite edge lengths > 0 (m), got {np.asarray(size).tolist()}")
        point_spacing = check_scalar("point_spacing", point_spacing, lo=0.0, lo_open=True, unit="m")
        axes = [np.linspace(-0.5 * v, 0.5 * v, max(2, int(np.ceil(v / point_spacing)) + 1)) for v in s]
        pts = []
        for k in range(3):
            a, b = [axes[i] for i in range(3) if i != k]
            A, B = np.meshgrid(a, b, indexing="ij")
            for sign in (-1.0, 1.0):
                P = np.zeros((A.size, 3))
                P[:, k] = sign * 0.5 * s[k]
                P[:, [i for i in range(3) if i != k]] = np.stack([A.ravel(), B.ravel()], 1)
                pts.append(P)
        pts = np.unique(np.round(np.vstack(pts), 9), axis=0)
        return ObjectGeometry._build(s, pts, device)

    @staticmethod
    def _build(size, pts, device) -> "ObjectGeometry":
        data = ObjectData()
        data.half = wp.vec3(*(0.5 * size).astype(np.float32))
        data.point = wp.array(pts.astype(np.float32), dtype=wp.vec3, device=device)
        data.point_count = len(pts)
        data.radius = float(np.linalg.norm(0.5 * size))
        return ObjectGeometry(size=size, points=pts, device=device, data=data)

    def on(self, device) -> "ObjectGeometry":
        """This cuboid on `device`; copies are cached."""
        return cached_copy(self, device, lambda d: ObjectGeometry._build(self.size, self.points, d))


# ---------------------------------------------------------------------------------------------
# launchers


@wp.kernel
def eval_sdf_kernel(
    env: Any,
    cutoff: float,
    p_in: wp.array[wp.vec3],  # (n,) m
    # outputs
    d_out: wp.array[float],  # (n,) m
):
    i = wp.tid()
    d_out[i] = env_distance(env, p_in[i], cutoff)


def check_env(env, device) -> "BoxEnvironment | MeshEnvironment":
    """`env` on `device` (a cached copy), or an `InputError` if it is not an environment."""
    if not isinstance(env, (BoxEnvironment, MeshEnvironment)):
        raise InputError(f"env must be a BoxEnvironment or MeshEnvironment, got {type(env).__name__}")
    return env.on(device)


def eval_sdf(env: "BoxEnvironment | MeshEnvironment", points, *, cutoff: float | None = None, device=None,
             d: wp.array | None = None) -> wp.array:
    """Signed distances (m) from points to an environment, saturated at `cutoff`.

    Args:
        env: a `BoxEnvironment` or `MeshEnvironment`.
        points: (n,) `wp.vec3` array, or (n, 3) / (3,) world points, m, finite.
        cutoff: saturation distance, m, > 0; default `env.max_cutoff` (for a mesh, at most max_dist + 0.15).
        device: Warp device (default: the environment's).
        d: optional (n,) float32 output array to fill.

    Returns:
        `d`: (n,) float32 `wp.array` on the device, min(signed distance, cutoff), negative inside.
    """
    env = check_env(env, device)
    if not isinstance(points, wp.array) and np.ndim(points) == 1:
        points = np.asarray(points)[None]
    p = check_array("points", points, (None,), env.device, dtype=wp.vec3)
    cut = env.max_cutoff if cutoff is None else check_scalar("cutoff", cutoff, lo=0.0, lo_open=True, unit="m")
    d = check_output(d, "d", p.shape, wp.float32, env.device)
    wp.launch(eval_sdf_kernel, dim=p.shape[0], inputs=[env.data, cut, p], outputs=[d], device=env.device)
    return d
