"""Collision sweeps of a robot (and the cuboid it holds) against a static environment: the sample test
and its launch kernels and launchers.

The robot is a `SphereModel` (spheres.py: the broad phase), optionally with its links' convex parts
(`narrow.LinkHulls`, passed as `hulls`: the narrow phase, which confirms every sphere hit). The held
object is a cuboid (`sdf.ObjectGeometry`) whose pose follows the tool: T_W_O = T_W_G(q) * T_G_O,
with G the tool frame (tool link * tool offset).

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

The robot distances (1, 3, 4) are those of the spheres (a lower bound within the sphere margin: see
spheres.py); d_object_env is the exact separation (`sdf.env_object_distance`).

A sample collides when d_object_env < clearance - object_tol, or when d_env < clearance,
d_self < self_clearance or d_robot_object < clearance (the sphere broad phase) and the narrow
phase confirms it on a link's convex parts (`links_env_hit`, `self_hit`, `robot_object_hit`):
the real geometry is within the clearance, up to `narrow_tol` (`narrow.convex_within`). Links
without convex parts (and every link with `hulls=None`) keep the sphere answer; against a
`MeshEnvironment` the robot ↔ environment sphere answer stands. Distances are saturated at the
environment's `max_cutoff` (0.2 m for the default pedestal grid) and are +inf where a test does
not apply.

Building block (`@wp.func`): `sample_collision`. Launchers: `sweep_collisions` (per-sample distances
+ first hit per path, both reduced on the device: a `SweepResult` of `wp.array`s), `check_collisions`
(one collision kind per configuration, early exit). They take `wp.array` (or numpy) inputs and
optional caller-owned outputs and never copy device arrays to the host, so they can be captured in a
CUDA graph; the values of device inputs are checked only under `_validate.value_checks()`. The
launch kernels are built per chain with its FK unrolled in (`chain_functions(chain).fk_links`;
`_kernels`, cached by `_launch.chain_kernels`), one module per environment type; the sphere tests
(spheres.py) stay data-driven. No sweep kernel has a backward pass.
"""

from dataclasses import dataclass, fields
from typing import Any

import warp as wp

from ._launch import MIN_CHUNK_HEAVY, chain_kernels, launch_batched
from ._validate import InputError, check_array, check_int_array, check_output, check_poses, check_scalar, resolve_device
from .chain import KinematicChain
from .functions import chain_functions
from .narrow import DEFAULT_NARROW_TOL, HullData, LinkHulls
from .sdf import BoxEnvData, BoxEnvironment, MeshEnvData, MeshEnvironment, ObjectData, ObjectGeometry, check_env, env_object_distance
from .spheres import (
    SphereModel, SphereModelData, link_bound_centers, links_env_distance, links_env_hit, robot_object_distance, robot_object_hit,
    self_distance, self_hit,
)

__all__ = [
    "OBJECT_NONE",
    "OBJECT_HELD",
    "OBJECT_FIXED",
    "HIT_NONE",
    "HIT_ROBOT_ENV",
    "HIT_OBJECT_ENV",
    "HIT_SELF",
    "HIT_ROBOT_OBJECT",
    "SweepResult",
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

wp.set_module_options({"enable_backward": False})


# ---------------------------------------------------------------------------------------------
# building blocks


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


def _kernels(chain: KinematicChain, env):
    """(check kernel, sweep kernel) with the chain's FK unrolled in (`chain_functions(chain).fk_links`), for `env`'s type.

    Built once per chain structure and environment type (`_launch.chain_kernels`), so device copies share
    them. Both kernels live in one module, typed for the environment and defined before its first launch,
    so it compiles once: a generic kernel's new overload (or a kernel added later) would change the module
    and compile all of it again. Two modules of one kernel each took ~2x as long to compile.
    """
    env_data = _ENV_DATA[type(env)]
    return chain_kernels("sweep", chain, lambda module: _build_kernels(chain, env_data, module), env_data.key)


def _build_kernels(chain: KinematicChain, env_data, module: str):
    fk_links = chain_functions(chain).fk_links

    @wp.kernel(module=module, enable_backward=False)
    def check_kernel(
        model: SphereModelData,
        hulls: HullData,
        env: env_data,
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

    @wp.kernel(module=module, enable_backward=False)
    def sweep_kernel(
        model: SphereModelData,
        hulls: HullData,
        env: env_data,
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
        d_env, _env_link = links_env_distance(model, env, body_q, cutoff, stop)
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


_ENV_DATA = {BoxEnvironment: BoxEnvData, MeshEnvironment: MeshEnvData}  # environment -> the struct its kernels take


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
        raise InputError(f"out must be a SweepResult of wp.arrays or None, got {type(out).__name__}")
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
        got = f"LinkHulls of {hulls.link_count} links" if isinstance(hulls, LinkHulls) else f"{type(hulls).__name__}"
        raise InputError(f"hulls must be LinkHulls for the chain's {L} links or None, got {got}")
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
        raise InputError(f"object must be an ObjectGeometry or None, got {type(obj).__name__}")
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
        _kernels(chain, env)[0],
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
        _kernels(chain, env)[1],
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
