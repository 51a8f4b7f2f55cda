"""Exact narrow phase: is a link's real collision geometry within a clearance of a box, a plane or another link?

Geometry: every link is a union of convex parts, each given by its hull vertices in the link frame
(`LinkHulls`, `HullData`). The other side is an analytic box (a pedestal, the table, the held
cuboid), the ground half-space z <= plane_z, or another link's parts.

Test: a boolean GJK (Gilbert–Johnson–Keerthi) on the support functions of two convex shapes,
`convex_within(vertex, a, b, threshold, tol)`. It walks a simplex of the Minkowski difference
A - B towards the origin and keeps two bounds on the distance d(A, B): the simplex's closest
point |v| above, and the support plane along v below. It answers

- 0 (apart) only when the lower bound is >= `threshold`: d >= threshold;
- 1 (within) when the upper bound is < `threshold + tol` or the origin is inside the simplex
  (penetration), so d < threshold + tol; also when it has not decided after `GJK_MAX_ITER`
  iterations (conservative).

So every pair closer than `threshold` is reported, and a pair is reported falsely only when its
true distance lies in [threshold, threshold + tol) (float32 rounding, ~1e-6 m at 1 m, aside).
The half-space test is exact: the lowest hull vertex.

Building blocks (`@wp.func`): `convex_within` (generic over `HullShape` / `BoxShape`),
`hull_env_within` (a link's parts vs an environment), `hull_box_within` (vs a box in the frame of
the link pose), `hulls_within` (link vs link). Launchers (for tests and tools): `eval_hull_box_within`,
`eval_hulls_within` (`wp.array` or numpy in, an int32 `wp.array` out, no host copy for device inputs).
`link_has_hulls` says whether a link has parts; the callers keep the sphere answer for links without.

Mesh environments (`MeshEnvData`): the link's parts are not tested against a general mesh;
`hull_env_within` answers 1 there, so the conservative sphere broad phase decides.
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from ._validate import InputError, cached_copy, check_array, check_output, check_poses, check_scalar, resolve_device
from .sdf import BoxEnvData, MeshEnvData, box_sdf, env_distance

__all__ = [
    "GJK_MAX_ITER",
    "DEFAULT_NARROW_TOL",
    "HullData",
    "HullShape",
    "BoxShape",
    "LinkHulls",
    "convex_within",
    "link_has_hulls",
    "hull_env_within",
    "hull_box_within",
    "hulls_within",
    "eval_hull_box_within",
    "eval_hulls_within",
]

GJK_MAX_ITER = wp.constant(64)
DEFAULT_NARROW_TOL = 1.0e-4  # m, band above the clearance in which the narrow phase may report a hit
_BIG = 1.0e6
_FLAT = wp.constant(1.0e-5)  # m: a tetrahedron vertex this close to the opposite face's plane counts as flat


@wp.struct
class HullData:
    """Convex parts of each link: hull vertices in the link frame, and a bounding sphere per part."""

    vertex: wp.array[wp.vec3]  # (vertex_count,) m, link frame, grouped by part
    part_start: wp.array[wp.int32]  # (part_count + 1,) vertices of part p: [part_start[p], part_start[p + 1])
    part_center: wp.array[wp.vec3]  # (part_count,) m, bounding-sphere centre, link frame
    part_radius: wp.array[float]  # (part_count,) m
    link_part_start: wp.array[wp.int32]  # (link_count + 1,) parts of link l: [start[l], start[l + 1])


@wp.struct
class HullShape:
    """A convex hull: vertices [start, end) of `HullData.vertex`, posed by `X` in the common frame."""

    start: int
    end: int
    X: wp.transform


@wp.struct
class BoxShape:
    """A box of half extents `half` (m), centred on and aligned with the frame `X` in the common frame."""

    X: wp.transform
    half: wp.vec3


# ---------------------------------------------------------------------------------------------
# support functions and the GJK sub-steps


@wp.func
def _support(vertex: wp.array[wp.vec3], s: HullShape, d: wp.vec3) -> wp.vec3:
    """Hull point furthest along the direction `d` (common frame)."""
    dl = wp.quat_rotate_inv(wp.transform_get_rotation(s.X), d)
    k = s.start
    best = wp.dot(vertex[k], dl)
    for i in range(s.start + 1, s.end):
        h = wp.dot(vertex[i], dl)
        if h > best:
            best = h
            k = i
    return wp.transform_point(s.X, vertex[k])


@wp.func
def _support(vertex: wp.array[wp.vec3], s: BoxShape, d: wp.vec3) -> wp.vec3:
    """Box corner furthest along the direction `d` (common frame)."""
    dl = wp.quat_rotate_inv(wp.transform_get_rotation(s.X), d)
    x = s.half[0]
    y = s.half[1]
    z = s.half[2]
    if dl[0] < 0.0:
        x = -x
    if dl[1] < 0.0:
        y = -y
    if dl[2] < 0.0:
        z = -z
    return wp.transform_point(s.X, wp.vec3(x, y, z))


@wp.func
def _closest_segment(a: wp.vec3, b: wp.vec3):
    """Point of segment ab closest to the origin, and the smallest sub-simplex holding it: (v, s0, s1, n)."""
    ab = b - a
    t = -wp.dot(a, ab)
    if t <= 0.0:
        return a, a, b, 1
    L = wp.dot(ab, ab)
    if t >= L:
        return b, b, a, 1
    return a + ab * (t / L), a, b, 2


@wp.func
def _closest_triangle(a: wp.vec3, b: wp.vec3, c: wp.vec3):
    """Point of triangle abc closest to the origin and its sub-simplex: (v, s0, s1, s2, n) (Voronoi regions)."""
    ab = b - a
    ac = c - a
    d1 = -wp.dot(ab, a)
    d2 = -wp.dot(ac, a)
    if d1 <= 0.0 and d2 <= 0.0:
        return a, a, b, c, 1
    d3 = -wp.dot(ab, b)
    d4 = -wp.dot(ac, b)
    if d3 >= 0.0 and d4 <= d3:
        return b, b, a, c, 1
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return a + ab * (d1 / (d1 - d3)), a, b, c, 2
    d5 = -wp.dot(ab, c)
    d6 = -wp.dot(ac, c)
    if d6 >= 0.0 and d5 <= d6:
        return c, c, a, b, 1
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return a + ac * (d2 / (d2 - d6)), a, c, b, 2
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6))), b, c, a, 2
    den = va + vb + vc
    if den <= 0.0:  # degenerate triangle (coincident points): fall back to the edge ab
        v, s0, s1, n = _closest_segment(a, b)
        return v, s0, s1, c, n
    return a + ab * (vb / den) + ac * (vc / den), a, b, c, 3


@wp.func
def _beyond(a: wp.vec3, b: wp.vec3, c: wp.vec3, d: wp.vec3) -> int:
    """1 if the origin is not on d's side of the plane abc, or d lies within `_FLAT` of that plane.

    A flat tetrahedron gives face normals whose side tests are float noise; its closest point is
    then found over all its faces instead of declaring the origin inside.
    """
    n = wp.cross(b - a, c - a)
    sd = wp.dot(d - a, n)
    if sd * sd <= _FLAT * _FLAT * wp.dot(n, n) or wp.dot(-a, n) * sd <= 0.0:
        return 1
    return 0


@wp.func
def _closest_tetrahedron(a: wp.vec3, b: wp.vec3, c: wp.vec3, d: wp.vec3):
    """Point of tetrahedron abcd closest to the origin and its sub-simplex (v, s0, s1, s2, n); n = 4: origin inside."""
    v = wp.vec3(0.0)
    s0 = a
    s1 = b
    s2 = c
    n = int(4)
    best = float(_BIG)
    if _beyond(a, b, c, d) != 0:
        u, t0, t1, t2, m = _closest_triangle(a, b, c)
        if wp.dot(u, u) < best:
            best = wp.dot(u, u)
            v = u
            s0 = t0
            s1 = t1
            s2 = t2
            n = m
    if _beyond(a, c, d, b) != 0:
        u, t0, t1, t2, m = _closest_triangle(a, c, d)
        if wp.dot(u, u) < best:
            best = wp.dot(u, u)
            v = u
            s0 = t0
            s1 = t1
            s2 = t2
            n = m
    if _beyond(a, d, b, c) != 0:
        u, t0, t1, t2, m = _closest_triangle(a, d, b)
        if wp.dot(u, u) < best:
            best = wp.dot(u, u)
            v = u
            s0 = t0
            s1 = t1
            s2 = t2
            n = m
    if _beyond(b, d, c, a) != 0:
        u, t0, t1, t2, m = _closest_triangle(b, d, c)
        if wp.dot(u, u) < best:
            v = u
            s0 = t0
            s1 = t1
            s2 = t2
            n = m
    return v, s0, s1, s2, n


@wp.func
def convex_within(vertex: wp.array[wp.vec3], a: Any, b: Any, threshold: float, tol: float) -> int:
    """1 if convex shapes `a` and `b` (`HullShape` / `BoxShape`, one common frame) may be closer than `threshold` (m).

    Returns 0 only if their distance is >= threshold; 1 if it is < threshold (always), or in
    [threshold, threshold + tol) (possibly), or if GJK did not decide in `GJK_MAX_ITER` steps.
    `vertex` is `HullData.vertex`.
    """
    v = wp.transform_get_translation(a.X) - wp.transform_get_translation(b.X)
    if wp.dot(v, v) < 1.0e-12:
        v = wp.vec3(1.0, 0.0, 0.0)
    s0 = wp.vec3(0.0)
    s1 = wp.vec3(0.0)
    s2 = wp.vec3(0.0)
    n = int(0)
    hit2 = (threshold + tol) * (threshold + tol)
    for _it in range(GJK_MAX_ITER):
        w = _support(vertex, a, -v) - _support(vertex, b, v)
        if wp.dot(w, v) >= threshold * wp.length(v):  # every point of A - B lies >= threshold beyond the plane
            return 0
        if n == 0:
            v = w
            s0 = w
            n = 1
        elif n == 1:
            v, s0, s1, n = _closest_segment(w, s0)
        elif n == 2:
            v, s0, s1, s2, n = _closest_triangle(w, s0, s1)
        else:
            v, s0, s1, s2, n = _closest_tetrahedron(w, s0, s1, s2)
            if n == 4:
                return 1
        if wp.dot(v, v) < hit2:
            return 1
    return 1


# ---------------------------------------------------------------------------------------------
# link-level tests


@wp.func
def link_has_hulls(hulls: HullData, l: int) -> int:
    """1 if link l has convex parts (else its spheres are its only geometry)."""
    if hulls.link_part_start[l + 1] > hulls.link_part_start[l]:
        return 1
    return 0


@wp.func
def _hull(hulls: HullData, p: int, X: wp.transform) -> HullShape:
    s = HullShape()
    s.start = hulls.part_start[p]
    s.end = hulls.part_start[p + 1]
    s.X = X
    return s


@wp.func
def _box(center: wp.vec3, half: wp.vec3) -> BoxShape:
    s = BoxShape()
    s.X = wp.transform(center, wp.quat_identity())
    s.half = half
    return s


@wp.func
def _lowest_z(hulls: HullData, p: int, X: wp.transform) -> float:
    """Lowest z (m, common frame) of part p's hull posed by X."""
    R = wp.quat_to_matrix(wp.transform_get_rotation(X))
    r2 = wp.vec3(R[2, 0], R[2, 1], R[2, 2])
    z = float(_BIG)
    for i in range(hulls.part_start[p], hulls.part_start[p + 1]):
        z = wp.min(z, wp.dot(r2, hulls.vertex[i]))
    return z + wp.transform_get_translation(X)[2]


@wp.func
def hull_box_within(hulls: HullData, l: int, X: wp.transform, center: wp.vec3, half: wp.vec3, clearance: float, tol: float) -> int:
    """1 if a convex part of link l, posed by `X` in the box's frame, may be within `clearance` (m) of the
    axis-aligned box (`center`, `half`) (see `convex_within`)."""
    for p in range(hulls.link_part_start[l], hulls.link_part_start[l + 1]):
        reach = hulls.part_radius[p] + clearance + tol
        if box_sdf(center, half, wp.transform_point(X, hulls.part_center[p])) < reach:
            if convex_within(hulls.vertex, _hull(hulls, p, X), _box(center, half), clearance, tol) != 0:
                return 1
    return 0


@wp.func
def hull_env_within(hulls: HullData, env: BoxEnvData, l: int, X_W_l: wp.transform, clearance: float, tol: float) -> int:
    """1 if a convex part of link l at `X_W_l` may be within `clearance` (m) of the box environment.

    Plane: exact (lowest vertex). Boxes: `convex_within` on the boxes (general and grid cells) near
    each part's bounding sphere.
    """
    for p in range(hulls.link_part_start[l], hulls.link_part_start[l + 1]):
        c = wp.transform_point(X_W_l, hulls.part_center[p])
        r = hulls.part_radius[p]
        reach = r + clearance + tol
        if env_distance(env, c, reach) >= reach:
            continue
        if env.has_plane != 0 and c[2] - r - env.plane_z < clearance:
            if _lowest_z(hulls, p, X_W_l) - env.plane_z < clearance:
                return 1
        shape = _hull(hulls, p, X_W_l)
        if c[2] - env.box_top < reach:
            for k in range(env.box_count):
                if box_sdf(env.box_center[k], env.box_half[k], c) < reach:
                    if convex_within(hulls.vertex, shape, _box(env.box_center[k], env.box_half[k]), clearance, tol) != 0:
                        return 1
        o = env.grid_origin
        g = env.grid_cell
        if env.grid_nx > 0 and c[2] - (o[2] + g[2]) < reach:
            half = 0.5 * g
            for i in range(wp.max(int(wp.floor((c[0] - reach - o[0]) / g[0])), 0), wp.min(int(wp.floor((c[0] + reach - o[0]) / g[0])), env.grid_nx - 1) + 1):
                for j in range(wp.max(int(wp.floor((c[1] - reach - o[1]) / g[1])), 0), wp.min(int(wp.floor((c[1] + reach - o[1]) / g[1])), env.grid_ny - 1) + 1):
                    if env.grid_occupied[i, j] != 0:
                        center = o + wp.vec3((float(i) + 0.5) * g[0], (float(j) + 0.5) * g[1], half[2])
                        if box_sdf(center, half, c) < reach:
                            if convex_within(hulls.vertex, shape, _box(center, half), clearance, tol) != 0:
                                return 1
    return 0


@wp.func
def hull_env_within(hulls: HullData, env: MeshEnvData, l: int, X_W_l: wp.transform, clearance: float, tol: float) -> int:
    """Mesh environment: no narrow phase (1), so the caller's conservative sphere answer stands."""
    return 1


@wp.func
def hulls_within(hulls: HullData, la: int, lb: int, X_b_a: wp.transform, clearance: float, tol: float) -> int:
    """1 if a convex part of link la, posed by `X_b_a` in link lb's frame, may be within `clearance` (m) of one of lb's."""
    I = wp.transform_identity()
    for pa in range(hulls.link_part_start[la], hulls.link_part_start[la + 1]):
        ca = wp.transform_point(X_b_a, hulls.part_center[pa])
        ra = hulls.part_radius[pa] + clearance + tol
        for pb in range(hulls.link_part_start[lb], hulls.link_part_start[lb + 1]):
            if wp.length(ca - hulls.part_center[pb]) < ra + hulls.part_radius[pb]:
                if convex_within(hulls.vertex, _hull(hulls, pa, X_b_a), _hull(hulls, pb, I), clearance, tol) != 0:
                    return 1
    return 0


# ---------------------------------------------------------------------------------------------
# host side


@dataclass(frozen=True, eq=False)
class LinkHulls:
    """Convex parts of the links of a chain (hull vertices in the link frame). `data` is the `HullData` struct.

    Build with `LinkHulls.from_parts(link_count, part_link, part_vertices)`; `LinkHulls.empty(link_count)`
    has no parts (every link keeps its sphere answer: the narrow phase is off).
    """

    link_count: int
    part_link: np.ndarray  # (P,) int32, sorted
    part_vertices: tuple  # P arrays (k_p, 3), m, link frame
    device: wp.Device
    data: HullData = field(repr=False)
    _copies: dict = field(default_factory=dict, repr=False)

    @property
    def part_count(self) -> int:
        return len(self.part_link)

    @staticmethod
    def from_parts(link_count: int, part_link, part_vertices, *, device=None) -> "LinkHulls":
        """Args:
        link_count: links of the chain.
        part_link: (P,) link index of each convex part.
        part_vertices: P arrays (k_p >= 1, 3) of points whose convex hull is the part, m, link frame.
        device: Warp device.
        """
        device = resolve_device(device)
        links = np.asarray(part_link, dtype=np.int64).reshape(-1)
        verts = [np.asarray(v, dtype=np.float64).reshape(-1, 3) for v in part_vertices]
        if len(links) != len(verts):
            raise InputError(f"part_link must have one link per part of part_vertices ({len(verts)}), got {len(links)}")
        if len(links) and (links.min() < 0 or links.max() >= link_count):
            raise InputError(f"part_link must hold link indices in [0, {link_count}), got {links[(links < 0) | (links >= link_count)][0]}")
        if any(len(v) == 0 or not np.isfinite(v).all() for v in verts):
            raise InputError("part_vertices must give every part at least one finite vertex (m), got an empty part or a NaN/inf")
        order = np.argsort(links, kind="stable")
        links, verts = links[order], [verts[i] for i in order]
        counts = np.array([len(v) for v in verts], dtype=np.int64)
        centers = np.array([0.5 * (v.min(0) + v.max(0)) for v in verts]).reshape(-1, 3)
        radii = np.array([np.linalg.norm(v - c, axis=1).max() for v, c in zip(verts, centers)]) * (1 + 1e-6) + 1e-7
        data = HullData()
        data.vertex = wp.array((np.vstack(verts) if verts else np.zeros((1, 3))).astype(np.float32), dtype=wp.vec3, device=device)
        data.part_start = wp.array(np.concatenate([[0], np.cumsum(counts)]).astype(np.int32), dtype=wp.int32, device=device)
        data.part_center = wp.array((centers if len(verts) else np.zeros((1, 3))).astype(np.float32), dtype=wp.vec3, device=device)
        data.part_radius = wp.array((radii if len(verts) else np.zeros(1)).astype(np.float32), dtype=float, device=device)
        data.link_part_start = wp.array(np.searchsorted(links, np.arange(link_count + 1)).astype(np.int32), dtype=wp.int32, device=device)
        return LinkHulls(link_count=link_count, part_link=links.astype(np.int32), part_vertices=tuple(verts), device=device, data=data)

    @staticmethod
    def empty(link_count: int, *, device=None) -> "LinkHulls":
        """No convex parts: the sphere broad phase decides alone."""
        return LinkHulls.from_parts(link_count, [], [], device=device)

    def on(self, device) -> "LinkHulls":
        """These hulls on `device`; copies are cached."""
        return cached_copy(self, device, lambda d: LinkHulls.from_parts(self.link_count, self.part_link, self.part_vertices, device=d))


# ---------------------------------------------------------------------------------------------
# launchers


@wp.kernel
def eval_hull_box_kernel(
    hulls: HullData,
    link: int,
    clearance: float,
    tol: float,
    X_in: wp.array[wp.transform],  # (n,) link pose in the box frame
    center_in: wp.array[wp.vec3],  # (n,) m
    half_in: wp.array[wp.vec3],  # (n,) m
    # outputs
    hit_out: wp.array[wp.int32],  # (n,)
):
    i = wp.tid()
    hit_out[i] = hull_box_within(hulls, link, X_in[i], center_in[i], half_in[i], clearance, tol)


@wp.kernel
def eval_hulls_kernel(
    hulls: HullData,
    link_a: int,
    link_b: int,
    clearance: float,
    tol: float,
    X_b_a_in: wp.array[wp.transform],  # (n,) link a's pose in link b's frame
    # outputs
    hit_out: wp.array[wp.int32],  # (n,)
):
    i = wp.tid()
    hit_out[i] = hulls_within(hulls, link_a, link_b, X_b_a_in[i], clearance, tol)


def _link_arg(hulls: LinkHulls, name: str, link) -> int:
    if not isinstance(link, (int, np.integer)) or not 0 <= int(link) < hulls.link_count:
        raise InputError(f"{name} must be a link index in [0, {hulls.link_count}), got {link!r}")
    return int(link)


def _hulls_on(hulls, device) -> LinkHulls:
    if not isinstance(hulls, LinkHulls):
        raise InputError(f"hulls must be a LinkHulls, got {type(hulls).__name__}")
    return hulls.on(device)


def _bands(clearance, tol) -> tuple[float, float]:
    return check_scalar("clearance", clearance, lo=0.0, unit="m"), check_scalar("tol", tol, lo=0.0, unit="m")


def eval_hull_box_within(hulls: LinkHulls, link: int, X, center, half, *, clearance: float = 0.0,
                         tol: float = DEFAULT_NARROW_TOL, device=None, hit: wp.array | None = None) -> wp.array:
    """Whether link `link`'s convex parts, posed by X, may be within `clearance` of axis-aligned boxes (`hull_box_within`).

    Args:
        hulls: the links' convex parts.
        link: link index.
        X: (n,) `wp.transform`s, or (n, 7) / (7,) link poses in the common (box) frame.
        center, half: (n,) `wp.vec3`s, or (n, 3) / (3,) box centres and half extents, m.
        clearance, tol: m, >= 0 (see `convex_within`).
        device: Warp device (default: the hulls').
        hit: optional (n,) int32 output array to fill.

    Returns:
        `hit`: (n,) int32 `wp.array`, 1 = within, 0 = apart.
    """
    hulls = _hulls_on(hulls, device)
    link = _link_arg(hulls, "link", link)
    Xa = check_poses("X", X, None, hulls.device)
    n = Xa.shape[0]
    c = check_array("center", center, (n,), hulls.device, dtype=wp.vec3, broadcast=True)
    h = check_array("half", half, (n,), hulls.device, dtype=wp.vec3, broadcast=True, lo=0.0)
    clearance, tol = _bands(clearance, tol)
    hit = check_output(hit, "hit", (n,), wp.int32, hulls.device)
    wp.launch(eval_hull_box_kernel, dim=n, inputs=[hulls.data, link, clearance, tol, Xa, c, h], outputs=[hit], device=hulls.device)
    return hit


def eval_hulls_within(hulls: LinkHulls, link_a: int, link_b: int, X_b_a, *, clearance: float = 0.0,
                      tol: float = DEFAULT_NARROW_TOL, device=None, hit: wp.array | None = None) -> wp.array:
    """Whether link a's parts, posed by `X_b_a` in link b's frame, may be within `clearance` of link b's (`hulls_within`).

    Args:
        hulls: the links' convex parts.
        link_a, link_b: link indices.
        X_b_a: (n,) `wp.transform`s, or (n, 7) / (7,) poses of link a in link b's frame.
        clearance, tol: m, >= 0 (see `convex_within`).
        device: Warp device (default: the hulls').
        hit: optional (n,) int32 output array to fill.

    Returns:
        `hit`: (n,) int32 `wp.array`, 1 = within, 0 = apart.
    """
    hulls = _hulls_on(hulls, device)
    link_a, link_b = _link_arg(hulls, "link_a", link_a), _link_arg(hulls, "link_b", link_b)
    Xa = check_poses("X_b_a", X_b_a, None, hulls.device)
    clearance, tol = _bands(clearance, tol)
    hit = check_output(hit, "hit", Xa.shape, wp.int32, hulls.device)
    wp.launch(eval_hulls_kernel, dim=Xa.shape[0], inputs=[hulls.data, link_a, link_b, clearance, tol, Xa], outputs=[hit],
              device=hulls.device)
    return hit
