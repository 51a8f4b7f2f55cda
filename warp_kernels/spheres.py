"""The robot as spheres on its links: `SphereModel` (host side: validation, each link's bounding sphere,
the upload) and its sphere distance and hit tests (`@wp.func`), data-driven, on the world link poses.

Each link is a set of spheres in its frame, with one bounding sphere per link for culling: the broad
phase. A hit test confirms a sphere hit on the link's convex parts where it has them
(`narrow.LinkHulls`): the narrow phase, exact up to its `tol` (`narrow.convex_within`).

The distances are those of the spheres (m; negative = penetration): every sphere lies within the
cover's margin of its link's mesh (25 mm for the Panda), and the spheres cover the mesh's vertices
and a dense sample of its surface, so each reads at least the true distance minus the margin and at
most the true distance (up to the gaps between surface samples: never seen against python-fcl).

Building blocks (`@wp.func`): `link_bound_centers` (world bounding-sphere centres, computed once per
configuration and passed to the tests that take them), `links_env_distance` (the link poses in memory
or in registers: what the sweeps and `ChainFunctions.env_distance` run), `self_distance`,
`robot_object_distance` (sphere distances), `links_env_hit`, `self_hit`, `robot_object_hit` (sphere
hits confirmed by the narrow phase).

Culling: a link's spheres are visited only when its bounding sphere can beat the current best
(environment and object), a self pair only when the two bounding spheres can, and a sphere of the
first link only when it can beat the best against the second link's bounding sphere.
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from ._validate import UNIT_QUAT_TOL, InputError, cached_copy
from .chain import KinematicChain, link_pose
from .narrow import HullData, hull_box_within, hull_env_within, hulls_within, link_has_hulls
from .sdf import ObjectData, env_distance

__all__ = [
    "SphereModelData",
    "SphereModel",
    "link_bound_centers",
    "links_env_distance",
    "self_distance",
    "robot_object_distance",
    "links_env_hit",
    "self_hit",
    "robot_object_hit",
]


@wp.struct
class SphereModelData:
    """Spheres per link, link bounding spheres, link flags and self-collision pairs."""

    sphere_center: wp.array[wp.vec3]  # (sphere_count,) m, in the link frame, sorted by link
    sphere_radius: wp.array[float]  # (sphere_count,) m
    link_sphere_start: wp.array[wp.int32]  # (link_count + 1,) spheres of link l: [start[l], start[l + 1])
    link_bound_center: wp.array[wp.vec3]  # (link_count,) m, bounding sphere of the link's spheres
    link_bound_radius: wp.array[float]  # (link_count,) m, 0 for a link without spheres
    link_env: wp.array[wp.int32]  # (link_count,) 1 = checked against the environment
    link_gripper: wp.array[wp.int32]  # (link_count,) 1 = may touch the held object (hand, fingers)
    pair_link: wp.array[wp.vec2i]  # (pair_count,) self-collision link pairs
    pair_count: int
    link_count: int
    tool_link: int
    X_tool_G: wp.transform  # tool frame G in the tool link frame


# ---------------------------------------------------------------------------------------------
# building blocks


@wp.func
def _link_spheres_distance(
    model: SphereModelData,
    geom: Any,
    l: int,
    X: wp.transform,  # link l's frame in the frame of `geom`
    c: wp.vec3,  # link l's bounding-sphere centre in the frame of `geom`
    best: float,
    stop_below: float,
):
    """Smallest signed distance (m) of link l's spheres, posed by `X`, to `geom` (environment or cuboid), started at `best`.

    Returns (distance, 1 if a sphere came within `best` else 0). Skips the spheres when the link's
    bounding sphere cannot beat `best`; stops as soon as a sphere within is below `stop_below`. A
    saturated query (the sphere is farther than `best`) is no hit, even where (best + r) - r rounds
    below `best` (that rounding may lower the distance by an ulp, as it always has).
    """
    rb = model.link_bound_radius[l]
    if env_distance(geom, c, best + rb) - rb >= best:
        return best, 0
    R = wp.quat_to_matrix(wp.transform_get_rotation(X))
    t = wp.transform_get_translation(X)
    hit = int(0)
    for k in range(model.link_sphere_start[l], model.link_sphere_start[l + 1]):
        r = model.sphere_radius[k]
        reach = best + r
        e = env_distance(geom, R * model.sphere_center[k] + t, reach)
        d = e - r
        if d < best:
            best = d
            if e < reach:  # else saturated: (best + r) - r rounded below best, which is no hit
                hit = 1
                if best < stop_below:
                    return best, hit
    return best, hit


@wp.func
def link_bound_centers(
    model: SphereModelData,
    body_q: wp.array[wp.transform],  # (link_count,) world link poses
    bound_c: wp.array[wp.vec3],  # (link_count,) output: world bounding-sphere centres
):
    """World centre of every link's bounding sphere, once per configuration, for the culling of the tests below."""
    for l in range(model.link_count):
        bound_c[l] = wp.transform_point(body_q[l], model.link_bound_center[l])


@wp.func
def links_env_distance(
    model: SphereModelData,
    env: Any,
    body_q: Any,  # (link_count,) world link poses: a wp.array[wp.transform] or registers (`chain.link_pose`)
    best: float,
    stop_below: float,
):
    """Smallest signed distance (m) of the environment-flagged spheres, started at `best`, and its link.

    Returns (distance, link), link -1 if nothing came below `best`. Stops as soon as the distance
    is below `stop_below` (pass -inf for exact minima). Links whose bounding sphere cannot beat
    `best` are skipped.
    """
    link = int(-1)
    for l in range(model.link_count):
        if model.link_env[l] == 0:
            continue
        X = link_pose(body_q, l)
        best, hit = _link_spheres_distance(model, env, l, X, wp.transform_point(X, model.link_bound_center[l]), best, stop_below)
        if hit != 0:
            link = l
            if best < stop_below:
                return best, link
    return best, link


@wp.func
def _pair_spheres_distance(
    model: SphereModelData,
    body_q: wp.array[wp.transform],  # (link_count,)
    bound_c: wp.array[wp.vec3],  # (link_count,) world bounding-sphere centres (`link_bound_centers`)
    k: int,
    best: float,
    stop_below: float,
):
    """Smallest sphere–sphere signed distance (m) of self pair k, started at `best`: (distance, 1 if below `best` else 0)."""
    la = model.pair_link[k][0]
    lb = model.pair_link[k][1]
    hit = int(0)
    if wp.length(bound_c[la] - bound_c[lb]) - model.link_bound_radius[la] - model.link_bound_radius[lb] >= best:
        return best, hit
    X_b_a = wp.transform_inverse(body_q[lb]) * body_q[la]
    R = wp.quat_to_matrix(wp.transform_get_rotation(X_b_a))
    t = wp.transform_get_translation(X_b_a)
    cb_b = model.link_bound_center[lb]
    rb_b = model.link_bound_radius[lb]
    for i in range(model.link_sphere_start[la], model.link_sphere_start[la + 1]):
        p = R * model.sphere_center[i] + t
        ri = model.sphere_radius[i]
        if wp.length(p - cb_b) - ri - rb_b >= best:  # sphere i clear of link b's bounding sphere
            continue
        for j in range(model.link_sphere_start[lb], model.link_sphere_start[lb + 1]):
            rij = ri + model.sphere_radius[j]
            reach = best + rij  # centre distance below which the pair beats `best`
            if reach > 0.0:
                e = p - model.sphere_center[j]
                e2 = wp.dot(e, e)
                if e2 < reach * reach:
                    d = wp.sqrt(e2) - rij
                    if d < best:
                        best = d
                        hit = 1
                        if best < stop_below:
                            return best, hit
    return best, hit


@wp.func
def self_distance(
    model: SphereModelData,
    body_q: wp.array[wp.transform],  # (link_count,)
    bound_c: wp.array[wp.vec3],  # (link_count,) world bounding-sphere centres (`link_bound_centers`)
    best: float,
    stop_below: float,
):
    """Smallest sphere–sphere signed distance (m) over the self-collision pairs, started at `best`.

    Returns (distance, pair index), -1 if nothing came below `best`.
    """
    pair = int(-1)
    for k in range(model.pair_count):
        best, hit = _pair_spheres_distance(model, body_q, bound_c, k, best, stop_below)
        if hit != 0:
            pair = k
            if best < stop_below:
                return best, pair
    return best, pair


@wp.func
def robot_object_distance(
    model: SphereModelData,
    obj: ObjectData,
    body_q: wp.array[wp.transform],  # (link_count,)
    bound_c: wp.array[wp.vec3],  # (link_count,) world bounding-sphere centres (`link_bound_centers`)
    X_W_O: wp.transform,
    best: float,
    stop_below: float,
):
    """Smallest signed distance (m) of robot spheres to the cuboid at `X_W_O`, started at `best`, and its link.

    The gripper links are skipped: they touch the object on purpose, straddling it while it rests
    (the approach) and holding it afterwards.
    """
    link = int(-1)
    X_O_W = wp.transform_inverse(X_W_O)
    c_o = wp.transform_get_translation(X_W_O)
    for l in range(model.link_count):
        rb = model.link_bound_radius[l]
        if rb <= 0.0 or model.link_gripper[l] != 0:
            continue
        cb = bound_c[l]
        if wp.length(cb - c_o) - rb - obj.radius >= best:  # bounding spheres apart
            continue
        X = X_O_W * body_q[l]
        best, hit = _link_spheres_distance(model, obj, l, X, wp.transform_point(X, model.link_bound_center[l]), best, stop_below)
        if hit != 0:
            link = l
            if best < stop_below:
                return best, link
    return best, link


@wp.func
def links_env_hit(
    model: SphereModelData,
    hulls: HullData,
    env: Any,
    body_q: wp.array[wp.transform],  # (link_count,) world link poses
    bound_c: wp.array[wp.vec3],  # (link_count,) world bounding-sphere centres (`link_bound_centers`)
    clearance: float,
    tol: float,
) -> int:
    """First environment-flagged link within `clearance` (m) of the environment, -1 if none.

    Broad phase: the link's spheres; narrow phase: its convex parts (`narrow.hull_env_within`, band
    `tol`), where it has them (else the sphere hit stands).
    """
    for l in range(model.link_count):
        if model.link_env[l] == 0:
            continue
        d, hit = _link_spheres_distance(model, env, l, body_q[l], bound_c[l], clearance, clearance)
        if hit != 0:
            if link_has_hulls(hulls, l) == 0 or hull_env_within(hulls, env, l, body_q[l], clearance, tol) != 0:
                return l
    return -1


@wp.func
def self_hit(
    model: SphereModelData,
    hulls: HullData,
    body_q: wp.array[wp.transform],  # (link_count,)
    bound_c: wp.array[wp.vec3],  # (link_count,) world bounding-sphere centres (`link_bound_centers`)
    clearance: float,
    tol: float,
) -> int:
    """First self pair whose links are within `clearance` (m), -1 if none: spheres, then the convex parts (`narrow.hulls_within`)."""
    for k in range(model.pair_count):
        d, hit = _pair_spheres_distance(model, body_q, bound_c, k, clearance, clearance)
        if hit != 0:
            la = model.pair_link[k][0]
            lb = model.pair_link[k][1]
            if link_has_hulls(hulls, la) == 0 or link_has_hulls(hulls, lb) == 0:
                return k
            if hulls_within(hulls, la, lb, wp.transform_inverse(body_q[lb]) * body_q[la], clearance, tol) != 0:
                return k
    return -1


@wp.func
def robot_object_hit(
    model: SphereModelData,
    hulls: HullData,
    obj: ObjectData,
    body_q: wp.array[wp.transform],  # (link_count,)
    bound_c: wp.array[wp.vec3],  # (link_count,) world bounding-sphere centres (`link_bound_centers`)
    X_W_O: wp.transform,
    clearance: float,
    tol: float,
) -> int:
    """First non-gripper link within `clearance` (m) of the cuboid at `X_W_O`, -1 if none: spheres, then the convex parts."""
    X_O_W = wp.transform_inverse(X_W_O)
    c_o = wp.transform_get_translation(X_W_O)
    for l in range(model.link_count):
        rb = model.link_bound_radius[l]
        if rb <= 0.0 or model.link_gripper[l] != 0:
            continue
        if wp.length(bound_c[l] - c_o) - rb - obj.radius >= clearance:
            continue
        X = X_O_W * body_q[l]
        d, hit = _link_spheres_distance(model, obj, l, X, wp.transform_point(X, model.link_bound_center[l]), clearance, clearance)
        if hit != 0:
            if link_has_hulls(hulls, l) == 0 or hull_box_within(hulls, l, X, wp.vec3(0.0), obj.half, clearance, tol) != 0:
                return l
    return -1


# ---------------------------------------------------------------------------------------------
# host side


@dataclass(frozen=True, eq=False)
class SphereModel:
    """A robot as spheres on the links of a `KinematicChain`, with flags and self-collision pairs.

    Build with `SphereModel.from_arrays(...)`; `data` is the `SphereModelData` struct and `chain`
    the chain on the same device.
    """

    chain: KinematicChain
    sphere_link: np.ndarray  # (S,) int32, sorted
    sphere_center: np.ndarray  # (S, 3) m, link frame
    sphere_radius: np.ndarray  # (S,) m
    self_pairs: np.ndarray  # (P, 2) int32 link pairs
    link_env: np.ndarray  # (L,) int32
    link_gripper: np.ndarray  # (L,) int32
    tool_link: int
    tool_offset: np.ndarray  # (7,) G in the tool link frame
    data: SphereModelData = field(repr=False)
    _copies: dict = field(default_factory=dict, repr=False)

    @property
    def sphere_count(self) -> int:
        return len(self.sphere_radius)

    @property
    def device(self) -> wp.Device:
        return self.chain.device

    @staticmethod
    def from_arrays(
        chain: KinematicChain,
        *,
        sphere_link,
        sphere_center,
        sphere_radius,
        self_pairs=(),
        env_links=None,
        gripper_links=(),
        tool_link=None,
        tool_offset=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        device=None,
    ) -> "SphereModel":
        """Validate and upload a sphere model.

        Args:
            chain: the kinematic chain the spheres ride on.
            sphere_link: (S,) link index (or name) of each sphere.
            sphere_center: (S, 3) sphere centres in their link frame, m.
            sphere_radius: (S,) radii, m (> 0).
            self_pairs: (P, 2) link pairs (indices or names) checked for self-collision.
            env_links: links checked against the environment; default every link with spheres.
            gripper_links: links allowed to touch the held object (hand, fingers).
            tool_link: link carrying the tool frame G; default the last link.
            tool_offset: (3,) or (7,) pose of G in the tool link frame, m.
            device: Warp device (default: the chain's).
        """
        chain = chain.on(device)
        L = chain.link_count

        def idx(v):
            return chain.link_index(v) if isinstance(v, str) else int(v)

        links = np.array([idx(v) for v in np.asarray(sphere_link, dtype=object).reshape(-1)], dtype=np.int32)
        centers = np.asarray(sphere_center, dtype=np.float64).reshape(-1, 3)
        radii = np.asarray(sphere_radius, dtype=np.float64).reshape(-1)
        if not (len(links) == len(centers) == len(radii)) or len(links) == 0:
            raise InputError("sphere_link, sphere_center and sphere_radius must describe the same S >= 1 spheres, "
                             f"got {len(links)}, {len(centers)} and {len(radii)}")
        if np.any(links < 0) or np.any(links >= L):
            raise InputError(f"sphere_link must hold link indices in [0, {L}), got {links[(links < 0) | (links >= L)][0]}")
        if not (np.isfinite(centers).all() and np.isfinite(radii).all()) or np.any(radii <= 0):
            raise InputError("sphere_center and sphere_radius must be finite with radii > 0 (m), got a NaN, inf or radius <= 0")
        order = np.argsort(links, kind="stable")
        links, centers, radii = links[order], centers[order], radii[order]
        start = np.searchsorted(links, np.arange(L + 1)).astype(np.int32)
        bc = np.zeros((L, 3))
        br = np.zeros(L)
        for l in range(L):
            c, r = centers[start[l] : start[l + 1]], radii[start[l] : start[l + 1]]
            if len(c):
                lo, hi = (c - r[:, None]).min(0), (c + r[:, None]).max(0)
                bc[l] = 0.5 * (lo + hi)
                br[l] = float(np.max(np.linalg.norm(c - bc[l], axis=1) + r)) * (1 + 1e-6) + 1e-7
        pairs = [(idx(a), idx(b)) for a, b in (self_pairs if len(self_pairs) else [])]
        pairs = np.array(pairs, dtype=np.int32).reshape(-1, 2)
        if len(pairs) and (pairs.min() < 0 or pairs.max() >= L or np.any(pairs[:, 0] == pairs[:, 1])):
            raise InputError(f"self_pairs must be pairs of distinct link indices in [0, {L}), got {pairs.tolist()}")
        has = br > 0
        env = has.copy() if env_links is None else np.isin(np.arange(L), [idx(v) for v in env_links]) & has
        grip = np.isin(np.arange(L), [idx(v) for v in gripper_links])
        tool = L - 1 if tool_link is None else idx(tool_link)
        if not 0 <= tool < L:
            raise InputError(f"tool_link must be a link of the chain (index in [0, {L}) or name), got {tool_link!r}")
        off = np.asarray(tool_offset, dtype=np.float64).reshape(-1)
        if off.shape == (3,):
            off = np.concatenate([off, [0, 0, 0, 1.0]])
        if off.shape != (7,) or not np.isfinite(off).all() or abs(np.linalg.norm(off[3:]) - 1) > UNIT_QUAT_TOL:
            raise InputError(f"tool_offset must be (3,) m or a finite (7,) pose [x, y, z, qx, qy, qz, qw] with a unit quaternion "
                             f"(norm within ±{UNIT_QUAT_TOL:g}), got {np.asarray(tool_offset).tolist()}")
        dev = chain.device
        data = SphereModelData()
        data.sphere_center = wp.array(centers.astype(np.float32), dtype=wp.vec3, device=dev)
        data.sphere_radius = wp.array(radii.astype(np.float32), dtype=float, device=dev)
        data.link_sphere_start = wp.array(start, dtype=wp.int32, device=dev)
        data.link_bound_center = wp.array(bc.astype(np.float32), dtype=wp.vec3, device=dev)
        data.link_bound_radius = wp.array(br.astype(np.float32), dtype=float, device=dev)
        data.link_env = wp.array(env.astype(np.int32), dtype=wp.int32, device=dev)
        data.link_gripper = wp.array(grip.astype(np.int32), dtype=wp.int32, device=dev)
        data.pair_link = wp.array(pairs if len(pairs) else np.zeros((1, 2), np.int32), dtype=wp.vec2i, device=dev)
        data.pair_count = len(pairs)
        data.link_count = L
        data.tool_link = tool
        data.X_tool_G = wp.transform(wp.vec3(*off[:3]), wp.quat(*off[3:]))
        return SphereModel(
            chain=chain, sphere_link=links, sphere_center=centers, sphere_radius=radii, self_pairs=pairs,
            link_env=env.astype(np.int32), link_gripper=grip.astype(np.int32), tool_link=tool, tool_offset=off, data=data,
        )

    def on(self, device) -> "SphereModel":
        """This model on `device`; copies are cached."""
        return cached_copy(self, device, lambda d: SphereModel.from_arrays(
            self.chain.on(d), sphere_link=self.sphere_link, sphere_center=self.sphere_center,
            sphere_radius=self.sphere_radius, self_pairs=self.self_pairs, env_links=np.flatnonzero(self.link_env),
            gripper_links=np.flatnonzero(self.link_gripper), tool_link=self.tool_link, tool_offset=self.tool_offset,
        ))
