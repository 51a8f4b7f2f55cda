"""Collision sweeps of a robot (and the cuboid it holds) against a static environment.

Model: each link is a set of spheres in its frame (`SphereModel`), with one bounding sphere per
link for culling: the broad phase. Optionally each link also has its real geometry as convex
parts (`narrow.LinkHulls`, passed as `hulls`): the narrow phase, which confirms every sphere hit
(see below). The held object is a cuboid (`sdf.ObjectGeometry`) whose pose follows the tool:
T_W_O = T_W_G(q) * T_G_O, with G the tool frame (tool link * tool offset).

Per sample the sweeps compute four signed distances (m; negative = penetration):

1. robot ↔ environment: spheres of the links flagged for the environment (the base link, bolted
   to the ground, is normally not);
2. object ↔ environment: only where the object is held;
3. self: sphere pairs of the listed link pairs (the caller drops SRDF-allowed and adjacent pairs);
4. robot ↔ object: every link but the gripper links (hand and fingers touch it on purpose: they
   straddle it while it rests before the pick, and hold it afterwards).

Object modes per sample: `OBJECT_NONE` (0, no object), `OBJECT_HELD` (1, moves with the tool),
`OBJECT_FIXED` (2, rests at `T_W_O` of its path).

Allowed support contact: `object_tol` (m, per sample, >= 0) is the penetration of the object
into the environment that still passes. Set it to a small value (e.g. 2 mm, the IK position
tolerance) at the samples where the held object rests on its support — the grasp sample of the
pick and the release sample of the place — and 0 everywhere else.

The robot distances (1, 3, 4) are those of the spheres: every sphere lies within the cover's
margin of its link's mesh (25 mm for the Panda), and the spheres cover the mesh's vertices and a
dense sample of its surface, so each reads at least the true distance minus the margin and at
most the true distance (up to the gaps between surface samples: never seen against python-fcl).
d_object_env is the exact separation (`sdf.env_object_distance`).

A sample collides when d_object_env < clearance - object_tol, or when d_env < clearance,
d_self < self_clearance or d_robot_object < clearance (the sphere broad phase) and the narrow
phase confirms it on a link's convex parts (`links_env_hit`, `self_hit`, `robot_object_hit`):
the real geometry is within the clearance, up to `narrow_tol` (`narrow.convex_within`). Links
without convex parts (and every link with `hulls=None`) keep the sphere answer; against a
`MeshEnvironment` the robot ↔ environment sphere answer stands. Distances are saturated at the
environment's `max_cutoff` (0.2 m for the default pedestal grid) and are +inf where a test does
not apply.

Building blocks (`@wp.func`): `link_bound_centers` (world bounding-sphere centres, computed once per
configuration and passed to the others), `links_env_distance`, `self_distance`,
`robot_object_distance` (sphere distances), `links_env_hit`, `self_hit`, `robot_object_hit`
(sphere hits confirmed by the narrow phase), `sample_collision`. Launchers: `sweep_collisions`
(per-sample distances + first hit per path, both reduced on the device: a `SweepResult` of
`wp.array`s), `check_collisions` (one collision kind per configuration, early exit). They take
`wp.array` (or numpy) inputs and optional caller-owned outputs and never copy device arrays to the
host, so they can be captured in a CUDA graph; the values of device inputs are checked only under
`_validate.value_checks()`. The launch kernels are built per chain with its FK unrolled in
(`_kernels`, cached by `_launch.chain_kernels`); the building blocks stay data-driven.

Culling: a link's spheres are visited only when its bounding sphere can beat the current best
(environment and object), a self pair only when the two bounding spheres can, and a sphere of the
first link only when it can beat the best against the second link's bounding sphere.
"""

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import warp as wp

from ._launch import MIN_CHUNK_HEAVY, chain_kernels, launch_batched
from ._validate import (
    UNIT_QUAT_TOL, InputError, cached_copy, check_array, check_int_array, check_output, check_poses, check_scalar, resolve_device,
)
from .chain import KinematicChain
from .functions import chain_functions
from .narrow import DEFAULT_NARROW_TOL, HullData, LinkHulls, hull_box_within, hull_env_within, hulls_within, link_has_hulls
from .sdf import ObjectData, ObjectGeometry, check_env, env_distance, env_object_distance

__all__ = [
    "OBJECT_NONE",
    "OBJECT_HELD",
    "OBJECT_FIXED",
    "HIT_NONE",
    "HIT_ROBOT_ENV",
    "HIT_OBJECT_ENV",
    "HIT_SELF",
    "HIT_ROBOT_OBJECT",
    "SphereModelData",
    "SphereModel",
    "SweepResult",
    "link_bound_centers",
    "links_env_distance",
    "self_distance",
    "robot_object_distance",
    "links_env_hit",
    "self_hit",
    "robot_object_hit",
    "sample_collision",
    "sweep_collisions",
    "check_collisions",
]

OBJECT_NONE = wp.constant(0)
OBJECT_HELD = wp.constant(1)
OBJECT_FIXED = wp.constant(2)
HIT_NONE = wp.constant(0)
HIT_ROBOT_ENV = wp.constant(1)
HIT_OBJECT_ENV = wp.constant(2)
HIT_SELF = wp.constant(3)
HIT_ROBOT_OBJECT = wp.constant(4)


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
    body_q: wp.array[wp.transform],  # (link_count,) world link poses
    bound_c: wp.array[wp.vec3],  # (link_count,) world bounding-sphere centres (`link_bound_centers`)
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
        best, hit = _link_spheres_distance(model, env, l, body_q[l], bound_c[l], best, stop_below)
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


@wp.func
def _object_pose(model: SphereModelData, body_q: wp.array[wp.transform], mode: int, T_G_O: wp.transform, T_W_O: wp.transform):
    if mode == OBJECT_HELD:
        return body_q[model.tool_link] * model.X_tool_G * T_G_O
    return T_W_O


@wp.func
def sample_collision(
    model: SphereModelData,
    hulls: HullData,
    env: Any,
    obj: ObjectData,
    body_q: wp.array[wp.transform],  # (link_count,) world link poses (FK)
    bound_c: wp.array[wp.vec3],  # (link_count,) world bounding-sphere centres (`link_bound_centers`)
    mode: int,
    T_G_O: wp.transform,
    T_W_O: wp.transform,
    object_tol: float,
    cutoff: float,
    clearance: float,
    self_clearance: float,
    narrow_tol: float,
) -> int:
    """First collision kind found for one configuration (HIT_*; HIT_NONE = free), with early exit."""
    if links_env_hit(model, hulls, env, body_q, bound_c, clearance, narrow_tol) >= 0:
        return HIT_ROBOT_ENV
    if self_hit(model, hulls, body_q, bound_c, self_clearance, narrow_tol) >= 0:
        return HIT_SELF
    if mode != OBJECT_NONE:
        X_W_O = _object_pose(model, body_q, mode, T_G_O, T_W_O)
        if mode == OBJECT_HELD:
            t = clearance - object_tol
            if env_object_distance(env, obj, X_W_O, wp.min(t, cutoff)) < t:
                return HIT_OBJECT_ENV
        if robot_object_hit(model, hulls, obj, body_q, bound_c, X_W_O, clearance, narrow_tol) >= 0:
            return HIT_ROBOT_OBJECT
    return HIT_NONE


# ---------------------------------------------------------------------------------------------
# kernels


def _kernels(chain: KinematicChain):
    """(check kernel, sweep kernel) with the chain's FK unrolled in (`chain_functions(chain).fk_links`).

    Built once per chain structure (`_launch.chain_kernels`), so device copies share them.
    """
    return chain_kernels("sweep", chain, lambda module: _build_kernels(chain, module))


def _build_kernels(chain: KinematicChain, module: str):
    fk_links = chain_functions(chain).fk_links

    @wp.kernel(module=module)
    def check_kernel(
        model: SphereModelData,
        hulls: HullData,
        env: Any,
        obj: ObjectData,
        cutoff: float,
        clearance: float,
        self_clearance: float,
        narrow_tol: float,
        q_in: wp.array2d[float],  # (n, dof)
        object_mode_in: wp.array[wp.int32],  # (n,)
        T_G_O_in: wp.array[wp.transform],  # (n,)
        T_W_O_in: wp.array[wp.transform],  # (n,)
        object_tol_in: wp.array[float],  # (n,) m
        # outputs
        body_q_out: wp.array2d[wp.transform],  # (n, link_count) scratch
        bound_c_out: wp.array2d[wp.vec3],  # (n, link_count) scratch
        hit_out: wp.array[wp.int32],  # (n,) HIT_* kind, 0 = free
    ):
        b = wp.tid()
        body_q = body_q_out[b]
        fk_links(q_in[b], body_q)
        bound_c = bound_c_out[b]
        link_bound_centers(model, body_q, bound_c)
        hit_out[b] = sample_collision(
            model, hulls, env, obj, body_q, bound_c, object_mode_in[b], T_G_O_in[b], T_W_O_in[b], object_tol_in[b],
            cutoff, clearance, self_clearance, narrow_tol,
        )

    @wp.kernel(module=module)
    def sweep_kernel(
        model: SphereModelData,
        hulls: HullData,
        env: Any,
        obj: ObjectData,
        cutoff: float,
        contact_cutoff: float,
        clearance: float,
        self_clearance: float,
        narrow_tol: float,
        q_in: wp.array3d[float],  # (batch, samples, dof)
        object_mode_in: wp.array2d[wp.int32],  # (batch, samples)
        T_G_O_in: wp.array[wp.transform],  # (batch,)
        T_W_O_in: wp.array[wp.transform],  # (batch,)
        object_tol_in: wp.array2d[float],  # (batch, samples) m
        sample_count_in: wp.array[wp.int32],  # (batch,) samples checked per path; later ones are skipped
        # outputs
        body_q_out: wp.array3d[wp.transform],  # (batch, samples, link_count) link poses
        bound_c_out: wp.array3d[wp.vec3],  # (batch, samples, link_count) scratch
        d_env_out: wp.array2d[float],  # (batch, samples) m
        d_object_env_out: wp.array2d[float],  # (batch, samples) m
        d_self_out: wp.array2d[float],  # (batch, samples) m
        d_robot_object_out: wp.array2d[float],  # (batch, samples) m
        hit_kind_out: wp.array2d[wp.int32],  # (batch, samples) HIT_*
        hit_link_out: wp.array2d[wp.int32],  # (batch, samples) robot link of the hit, -1 for the object
        hit_other_out: wp.array2d[wp.int32],  # (batch, samples) other link of a self hit, else -1
    ):
        b, s = wp.tid()
        if s >= sample_count_in[b]:
            d_env_out[b, s] = wp.inf
            d_object_env_out[b, s] = wp.inf
            d_robot_object_out[b, s] = wp.inf
            d_self_out[b, s] = wp.inf
            hit_kind_out[b, s] = HIT_NONE
            hit_link_out[b, s] = -1
            hit_other_out[b, s] = -1
            return
        body_q = body_q_out[b, s]
        fk_links(q_in[b, s], body_q)
        bound_c = bound_c_out[b, s]
        link_bound_centers(model, body_q, bound_c)
        mode = object_mode_in[b, s]
        stop = float(-wp.inf)
        kind = int(HIT_NONE)
        link = int(-1)
        other = int(-1)
        d_env, _env_link = links_env_distance(model, env, body_q, bound_c, cutoff, stop)
        d_env_out[b, s] = d_env
        if d_env < clearance:
            link = links_env_hit(model, hulls, env, body_q, bound_c, clearance, narrow_tol)
            if link >= 0:
                kind = HIT_ROBOT_ENV
        d_obj = float(wp.inf)
        d_ro = float(wp.inf)
        if mode != OBJECT_NONE:
            X_W_O = _object_pose(model, body_q, mode, T_G_O_in[b], T_W_O_in[b])
            if mode == OBJECT_HELD:
                d_obj = env_object_distance(env, obj, X_W_O, cutoff)
                if kind == HIT_NONE and d_obj < clearance - object_tol_in[b, s]:
                    kind = HIT_OBJECT_ENV
            d_ro, _ro_link = robot_object_distance(model, obj, body_q, bound_c, X_W_O, contact_cutoff, stop)
            if kind == HIT_NONE and d_ro < clearance:
                link = robot_object_hit(model, hulls, obj, body_q, bound_c, X_W_O, clearance, narrow_tol)
                if link >= 0:
                    kind = HIT_ROBOT_OBJECT
        d_self, pair = self_distance(model, body_q, bound_c, contact_cutoff, stop)
        if kind == HIT_NONE and d_self < self_clearance:
            pair = self_hit(model, hulls, body_q, bound_c, self_clearance, narrow_tol)
            if pair >= 0:
                kind = HIT_SELF
                link = model.pair_link[pair][0]
                other = model.pair_link[pair][1]
        d_object_env_out[b, s] = d_obj
        d_robot_object_out[b, s] = d_ro
        d_self_out[b, s] = d_self
        hit_kind_out[b, s] = kind
        hit_link_out[b, s] = link
        hit_other_out[b, s] = other

    return check_kernel, sweep_kernel


@wp.kernel
def first_hit_kernel(
    hit_kind_in: wp.array2d[wp.int32],  # (batch, samples)
    hit_link_in: wp.array2d[wp.int32],  # (batch, samples)
    segment_in: wp.array2d[wp.int32],  # (batch, samples)
    # outputs
    first_sample_out: wp.array[wp.int32],  # (batch,) first colliding sample, -1 if free
    first_segment_out: wp.array[wp.int32],  # (batch,) its segment, -1 if free
    first_link_out: wp.array[wp.int32],  # (batch,) its link, -1 if free
    first_kind_out: wp.array[wp.int32],  # (batch,) its HIT_* kind, HIT_NONE if free
):
    b = wp.tid()
    for s in range(hit_kind_in.shape[1]):
        k = hit_kind_in[b, s]
        if k != HIT_NONE:
            first_sample_out[b] = s
            first_segment_out[b] = segment_in[b, s]
            first_link_out[b] = hit_link_in[b, s]
            first_kind_out[b] = k
            return
    first_sample_out[b] = -1
    first_segment_out[b] = -1
    first_link_out[b] = -1
    first_kind_out[b] = HIT_NONE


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
            raise InputError(f"sphere_link {links.shape}, sphere_center {centers.shape}, sphere_radius {radii.shape} disagree; "
                             "expected the same S >= 1 spheres")
        if np.any(links < 0) or np.any(links >= L):
            raise InputError(f"sphere_link has a value outside [0, {L}); expected link indices")
        if not (np.isfinite(centers).all() and np.isfinite(radii).all()) or np.any(radii <= 0):
            raise InputError("sphere_center or sphere_radius has a non-finite or non-positive value; expected finite centres and radii > 0 (m)")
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
            raise InputError(f"self_pairs has an invalid pair; expected pairs of distinct link indices in [0, {L})")
        has = br > 0
        env = has.copy() if env_links is None else np.isin(np.arange(L), [idx(v) for v in env_links]) & has
        grip = np.isin(np.arange(L), [idx(v) for v in gripper_links])
        tool = L - 1 if tool_link is None else idx(tool_link)
        if not 0 <= tool < L:
            raise InputError(f"tool_link is {tool_link!r}; expected a link of the chain (index in [0, {L}) or name)")
        off = np.asarray(tool_offset, dtype=np.float64).reshape(-1)
        if off.shape == (3,):
            off = np.concatenate([off, [0, 0, 0, 1.0]])
        if off.shape != (7,) or not np.isfinite(off).all() or abs(np.linalg.norm(off[3:]) - 1) > UNIT_QUAT_TOL:
            raise InputError(f"tool_offset is {np.asarray(tool_offset).tolist()}; expected (3,) m or a finite (7,) pose "
                             f"[x, y, z, qx, qy, qz, qw] with a unit quaternion (±{UNIT_QUAT_TOL})")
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


@dataclass(frozen=True)
class SweepResult:
    """Per-sample distances (m, +inf where a test does not apply, saturated at the cutoff) and per-path first hits.

    `sweep_collisions` returns the fields as `wp.array`s on the model's device; `.numpy()` returns a
    `SweepResult` of numpy arrays. The robot distances are the spheres': <= the true mesh distance,
    >= it minus the sphere margin. `hit_kind` is the narrow phase's answer (exact up to `narrow_tol`)
    where hulls were given.
    """

    d_env: wp.array  # (batch, samples) float32 robot ↔ environment, spheres (lower bound)
    d_object_env: wp.array  # (batch, samples) float32 held object ↔ environment, exact separation
    d_self: wp.array  # (batch, samples) float32 self, over the checked pairs, spheres (lower bound)
    d_robot_object: wp.array  # (batch, samples) float32 robot ↔ object, spheres (lower bound)
    hit_kind: wp.array  # (batch, samples) int32 HIT_* (0 = free), the first kind found in the order env, object–env, robot–object, self
    hit_link: wp.array  # (batch, samples) int32 robot link of the hit, -1 if none / the object
    hit_other: wp.array  # (batch, samples) int32 second link of a self hit, else -1
    first_sample: wp.array  # (batch,) int32 first colliding sample, -1 if the path is free
    first_segment: wp.array  # (batch,) int32 its segment id, -1 if free
    first_link: wp.array  # (batch,) int32 its link, -1 if free or the object hit the environment
    first_kind: wp.array  # (batch,) int32 its HIT_* kind, 0 if free

    def numpy(self) -> "SweepResult":
        """The same result with numpy arrays (a host copy: a sync on CUDA)."""
        return SweepResult(**{f.name: getattr(self, f.name).numpy() for f in fields(self)})


_SWEEP_FLOATS = ("d_env", "d_object_env", "d_self", "d_robot_object")  # the float32 fields of `SweepResult`
_OBJECT_MODES = {OBJECT_NONE: "none", OBJECT_HELD: "held", OBJECT_FIXED: "fixed"}
_DEFAULTS: dict = {}  # (what, device alias, ...) -> the stand-in hulls / object of a launch without them


def _sweep_outputs(out, batch: int, samples: int, device) -> SweepResult:
    """The caller's `out` after checking each array, or new arrays (written in full by the kernels)."""
    if out is not None and not isinstance(out, SweepResult):
        raise InputError(f"out is a {type(out).__name__}; expected a SweepResult of wp.arrays")
    arrays = {}
    for f in fields(SweepResult):
        shape = (batch,) if f.name.startswith("first_") else (batch, samples)
        dtype = wp.float32 if f.name in _SWEEP_FLOATS else wp.int32
        arrays[f.name] = check_output(None if out is None else getattr(out, f.name), f"out.{f.name}", shape, dtype, device)
    return SweepResult(**arrays) if out is None else out


def _hulls(hulls, model) -> HullData:
    """The narrow-phase data for a launch: `hulls` on the model's device, or no parts (spheres only) for None."""
    L, device = model.chain.link_count, model.device
    if hulls is None:
        key = ("hulls", device.alias, L)
        if key not in _DEFAULTS:
            _DEFAULTS[key] = LinkHulls.empty(L, device=device)
        return _DEFAULTS[key].data
    if not isinstance(hulls, LinkHulls) or hulls.link_count != L:
        got = f"LinkHulls of {hulls.link_count} links" if isinstance(hulls, LinkHulls) else f"a {type(hulls).__name__}"
        raise InputError(f"hulls is {got}; expected LinkHulls for the chain's {L} links or None")
    return hulls.on(device).data


def _object_inputs(obj, object_mode, T_G_O, T_W_O, object_tol, shape: tuple, device):
    """(object data, mode, T_G_O, T_W_O, object_tol) of a launch over `shape` = (n,) or (batch, samples), checked.

    Omitted inputs are filled on the device (no object, identity poses, no tolerance): no upload,
    so a launch with device inputs can be captured in a CUDA graph.
    """
    if obj is None:
        key = ("object", device.alias)
        if key not in _DEFAULTS:
            _DEFAULTS[key] = ObjectGeometry.cuboid((1e-3, 1e-3, 1e-3), point_spacing=1.0, device=device)
        obj = _DEFAULTS[key]
    if not isinstance(obj, ObjectGeometry):
        raise InputError(f"object is a {type(obj).__name__}; expected an ObjectGeometry or None")
    n = shape[0]
    identity = wp.transform_identity()
    mode = wp.zeros(shape, dtype=wp.int32, device=device) if object_mode is None else check_int_array(
        "object_mode", object_mode, shape, device, allowed=_OBJECT_MODES)
    tgo = wp.full(n, identity, dtype=wp.transform, device=device) if T_G_O is None else check_poses("T_G_O", T_G_O, n, device)
    two = wp.full(n, identity, dtype=wp.transform, device=device) if T_W_O is None else check_poses("T_W_O", T_W_O, n, device)
    tol = wp.zeros(shape, dtype=float, device=device) if object_tol is None else check_array(
        "object_tol", object_tol, shape, device, broadcast=True, lo=0.0)
    return obj.on(device).data, mode, tgo, two, tol


def _clearances(clearance, self_clearance) -> tuple[float, float]:
    return check_scalar("clearance", clearance, unit="m"), check_scalar("self_clearance", self_clearance, unit="m")


def check_collisions(
    model: SphereModel,
    env,
    q,
    *,
    object: ObjectGeometry | None = None,
    object_mode=None,
    T_G_O=None,
    T_W_O=None,
    object_tol=None,
    clearance: float = 0.0,
    self_clearance: float = 0.0,
    hulls: LinkHulls | None = None,
    narrow_tol: float = DEFAULT_NARROW_TOL,
    device=None,
    threads: int | None = None,
    hit: wp.array | None = None,
    body_q: wp.array | None = None,
) -> wp.array:
    """Collision kind of each configuration, stopping at the first collision found (fast boolean check).

    Array inputs are numpy or `wp.array`s (moved to the device if elsewhere); with device inputs the
    launch does no host copy or sync.

    Args:
        model: the robot sphere model.
        env: `BoxEnvironment` or `MeshEnvironment`.
        q: (n, dof) joint positions, rad, finite (`wp.array2d[float]` or numpy).
        object: the cuboid (`ObjectGeometry`); needed where object_mode != 0.
        object_mode: (n,) int32 or scalar OBJECT_NONE / OBJECT_HELD / OBJECT_FIXED; default none.
        T_G_O: (n,) `wp.transform`s, or (n, 7) / (7,) object poses in the tool frame (held mode); default identity.
        T_W_O: the same for the object pose in the world (fixed mode).
        object_tol: (n,) or scalar allowed object ↔ environment penetration, m, >= 0; default 0.
        clearance: distance below which robot/object ↔ environment counts as a collision, m.
        self_clearance: the same for self-collision, m.
        hulls: the links' convex parts (`LinkHulls`) for the exact narrow phase; None: spheres only.
        narrow_tol: m, >= 0, band above a clearance in which the narrow phase may report a hit.
        device: Warp device (default: the model's).
        threads: CPU threads (default: all cores).
        hit: optional (n,) int32 output array to fill.
        body_q: optional (n, link_count) `wp.transform` scratch array to reuse (the link poses).

    Returns:
        `hit`: (n,) int32 `wp.array`, 0 free, else the HIT_* kind of the first collision found
        (checked in the order robot–env, self, object–env, robot–object).
    """
    device = resolve_device(device) if device is not None else model.device
    model = model.on(device)
    env = check_env(env, device)
    chain = model.chain
    qa = chain.check_q("q", q)
    n = qa.shape[0]
    obj, mode, tgo, two, tol = _object_inputs(object, object_mode, T_G_O, T_W_O, object_tol, (n,), device)
    clearance, self_clearance = _clearances(clearance, self_clearance)
    narrow_tol = check_scalar("narrow_tol", narrow_tol, lo=0.0, unit="m")
    hit = check_output(hit, "hit", (n,), wp.int32, device)
    body_q = check_output(body_q, "body_q", (n, chain.link_count), wp.transform, device)
    bound_c = wp.empty((n, chain.link_count), dtype=wp.vec3, device=device)
    launch_batched(
        _kernels(chain)[0],
        n,
        params=[model.data, _hulls(hulls, model), env.data, obj, env.max_cutoff, clearance, self_clearance, narrow_tol],
        batched=[qa, mode, tgo, two, tol, body_q, bound_c, hit],
        device=device,
        threads=threads, min_chunk=MIN_CHUNK_HEAVY)
    return hit


def sweep_collisions(
    model: SphereModel,
    env,
    q,
    *,
    segment=None,
    object: ObjectGeometry | None = None,
    object_mode=None,
    T_G_O=None,
    T_W_O=None,
    object_tol=None,
    clearance: float = 0.0,
    self_clearance: float = 0.0,
    hulls: LinkHulls | None = None,
    narrow_tol: float = DEFAULT_NARROW_TOL,
    cutoff: float | None = None,
    contact_cutoff: float | None = None,
    sample_count=None,
    device=None,
    threads: int | None = None,
    out: SweepResult | None = None,
) -> SweepResult:
    """Per-sample collision distances along a batch of joint paths, and the first hit of each path.

    Array inputs are numpy or `wp.array`s (moved to the device if elsewhere); with device inputs the
    launches do no host copy or sync.

    Args:
        model: the robot sphere model.
        env: `BoxEnvironment` or `MeshEnvironment`.
        q: (batch, samples, dof) joint paths, rad, finite (`wp.array3d[float]` or numpy).
        segment: (batch, samples) int32 segment id of each sample (reported for the first hit); default 0.
        object: the cuboid (`ObjectGeometry`); needed where object_mode != 0.
        object_mode: (batch, samples), (batch, 1) or scalar OBJECT_NONE / OBJECT_HELD / OBJECT_FIXED; default none.
        T_G_O: (batch,) `wp.transform`s, or (batch, 7) / (7,) object poses in the tool frame (held samples), m;
            default identity.
        T_W_O: the same for the resting object pose in the world (fixed samples).
        object_tol: (batch, samples) or broadcastable, allowed object ↔ environment penetration, m, >= 0
            (small at the pick-grasp and place-release samples where the object rests on its support); default 0.
        clearance, self_clearance: collision thresholds, m.
        hulls: the links' convex parts (`LinkHulls`) for the exact narrow phase; None: spheres only.
        narrow_tol: m, >= 0, band above a clearance in which the narrow phase may report a hit.
        cutoff: distances saturate here, m, in (max(clearance, self_clearance), env.max_cutoff];
            default env.max_cutoff. A small cutoff culls more and runs faster.
        contact_cutoff: the same for the self and robot ↔ object distances, m, in
            (max(clearance, self_clearance), cutoff]; default `cutoff`. Just above the clearances,
            those two tests only find hits (their distances then read `contact_cutoff` when free),
            which is much cheaper.
        sample_count: (batch,) int32 samples to check per path (e.g. up to its first IK failure);
            later samples are skipped (distances +inf, no hit). Default: all.
        device: Warp device (default: the model's).
        threads: CPU threads (default: all cores).
        out: optional `SweepResult` of output arrays to fill (e.g. a previous call's).

    Returns:
        `out`: a `SweepResult` of `wp.array`s on the device (`.numpy()` for numpy).
    """
    device = resolve_device(device) if device is not None else model.device
    model = model.on(device)
    env = check_env(env, device)
    chain = model.chain
    qa = check_array("q", q, ("batch", "samples", chain.dof), device)
    B, S = qa.shape[:2]
    seg = wp.zeros((B, S), dtype=wp.int32, device=device) if segment is None else check_int_array("segment", segment, (B, S), device)
    obj, mode, tgo, two, tol = _object_inputs(object, object_mode, T_G_O, T_W_O, object_tol, (B, S), device)
    clearance, self_clearance = _clearances(clearance, self_clearance)
    lo = max(clearance, self_clearance)
    cutoff = env.max_cutoff if cutoff is None else check_scalar("cutoff", cutoff, lo=lo, hi=env.max_cutoff, lo_open=True, unit="m")
    contact_cutoff = cutoff if contact_cutoff is None else check_scalar(
        "contact_cutoff", contact_cutoff, lo=lo, hi=cutoff, lo_open=True, unit="m")
    narrow_tol = check_scalar("narrow_tol", narrow_tol, lo=0.0, unit="m")
    count = wp.full(B, S, dtype=wp.int32, device=device) if sample_count is None else check_int_array(
        "sample_count", sample_count, (B,), device)
    out = _sweep_outputs(out, B, S, device)
    body_q = wp.empty((B, S, chain.link_count), dtype=wp.transform, device=device)
    bound_c = wp.empty((B, S, chain.link_count), dtype=wp.vec3, device=device)
    launch_batched(
        _kernels(chain)[1],
        B,
        params=[model.data, _hulls(hulls, model), env.data, obj, cutoff, contact_cutoff, clearance, self_clearance, narrow_tol],
        batched=[qa, mode, tgo, two, tol, count, body_q, bound_c, out.d_env, out.d_object_env, out.d_self, out.d_robot_object,
                 out.hit_kind, out.hit_link, out.hit_other],
        extra_dim=(S,),
        device=device,
        threads=threads, min_chunk=MIN_CHUNK_HEAVY)
    wp.launch(first_hit_kernel, dim=B, inputs=[out.hit_kind, out.hit_link, seg],
              outputs=[out.first_sample, out.first_segment, out.first_link, out.first_kind], device=device)
    return out
