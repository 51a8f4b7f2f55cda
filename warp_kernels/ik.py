"""Batched inverse kinematics of a `KinematicChain`: the multi-seed solver and the path tracker.

A target is the pose [x, y, z, qx, qy, qz, qw] (world frame, m) of a tool point: a point `offset` on a
link, with the link's orientation (e.g. the Panda TCP: `panda_hand` plus 0.1034 m along +Z). The
math lives in `ik_math` and the LM optimiser in `ik_lm`; this module holds the kernels and launchers.

Path tracking solves sample 0 of each waypoint sequence from seeds and warm-starts every next sample
from the previous solution: the minimum-norm damped step keeps the smallest joint change, i.e. one
fixed IK branch. A warm-started sample reuses the previous sample's tool pose, Jacobian and (clamped,
`IKConfig.track_damping`) LM damping: only the target moved. A joint jump above `max_jump` between
successive samples is a failure. Joint limits are a box, which is convex: every sample inside the
limits implies the joint-space linear interpolation between successive samples is inside them too
(this is checked, not assumed).

Launchers: `solve_ik`, `solve_ik_path`, `eval_conditioning`. They take `wp.array`s (numpy accepted too)
and an optional caller-owned `out` result, return `wp.array`s on the chain's device and never copy
device inputs to the host, so on CUDA they can be captured in a graph. `.numpy()` on a result gives
a dict of numpy arrays.
"""

from dataclasses import dataclass, fields

import numpy as np
import warp as wp

from ._launch import MIN_CHUNK_HEAVY, launch_batched
from ._validate import InputError, check_array, check_int_array, check_output, check_poses
from .chain import KinematicChain
from .ik_lm import IKConfig, IKSettings, _lm_iterate, _multi_seed, ik_multi_seed_solve
from .ik_math import IKChainData, ik_chain_data, ik_conditioning, mat_J, vec_q

__all__ = ["IKResult", "IKPathResult", "IKConditioning", "solve_ik", "solve_ik_path", "eval_conditioning"]

wp.set_module_options({"enable_backward": False})


@wp.kernel
def solve_ik_kernel(
    ik: IKChainData,
    s: IKSettings,
    given: int,
    conditioning: int,
    targets_in: wp.array[wp.transform],  # (batch,) tool poses
    seeds_in: wp.array3d[float],  # (batch, >= given, dof)
    problem_in: wp.array[wp.int32],  # (batch,) problem keys (of the random seeds)
    # outputs
    q_out: wp.array2d[float],  # (batch, dof)
    success_out: wp.array[wp.bool],  # (batch,)
    pos_err_out: wp.array[float],  # (batch,) m
    rot_err_out: wp.array[float],  # (batch,) rad
    iters_out: wp.array[wp.int32],  # (batch,)
    seeds_out: wp.array[wp.int32],  # (batch,) seeds tried
    cond_out: wp.array[float],  # (batch,) Jacobian condition number (if conditioning)
    manip_out: wp.array[float],  # (batch,) Yoshikawa manipulability (if conditioning)
):
    b = wp.tid()
    X_t = targets_in[b]
    p_t = wp.transform_get_translation(X_t)
    r_t = wp.normalize(wp.transform_get_rotation(X_t))
    q, ok, pe, re, it, tried = ik_multi_seed_solve(ik, s, p_t, r_t, seeds_in, given, b, problem_in[b])
    for j in range(ik.dof):
        q_out[b, j] = q[j]
    success_out[b] = ok
    pos_err_out[b] = pe
    rot_err_out[b] = re
    iters_out[b] = it
    seeds_out[b] = tried
    if conditioning != 0:
        c, m = ik_conditioning(ik, q)
        cond_out[b] = c
        manip_out[b] = m


@wp.kernel
def solve_ik_path_kernel(
    ik: IKChainData,
    s: IKSettings,
    given: int,
    conditioning: int,
    stop_on_failure: int,
    paths_in: wp.array2d[wp.transform],  # (batch, samples) tool poses
    seeds_in: wp.array3d[float],  # (batch, >= given, dof) seeds for sample 0
    problem_in: wp.array[wp.int32],  # (batch,)
    # outputs
    q_out: wp.array3d[float],  # (batch, samples, dof)
    success_out: wp.array2d[wp.bool],  # (batch, samples)
    pos_err_out: wp.array2d[float],  # (batch, samples) m
    rot_err_out: wp.array2d[float],  # (batch, samples) rad
    iters_out: wp.array2d[wp.int32],  # (batch, samples)
    jump_out: wp.array2d[float],  # (batch, samples) max-abs joint change from the previous sample (0 at 0)
    max_jump_out: wp.array[float],  # (batch,) largest jump
    within_out: wp.array[wp.bool],  # (batch,) every sample within the joint limits
    path_ok_out: wp.array[wp.bool],  # (batch,) every sample solved, max jump <= s.max_jump, within limits
    cond_out: wp.array2d[float],  # (batch, samples) (if conditioning)
    manip_out: wp.array2d[float],  # (batch, samples) (if conditioning)
):
    b = wp.tid()
    samples = paths_in.shape[1]
    q_prev = vec_q()
    X = wp.transform_identity()  # tool pose, Jacobian and damping at q_prev
    J = mat_J()
    lam = s.damping
    failed = bool(False)
    all_ok = bool(True)
    within = bool(True)
    max_jump = float(0.0)
    for i in range(samples):
        if failed:  # stop_on_failure: the rest of the path keeps the last solution, unsolved
            for j in range(ik.dof):
                q_out[b, i, j] = q_prev[j]
            success_out[b, i] = False
            pos_err_out[b, i] = wp.inf
            rot_err_out[b, i] = wp.inf
            iters_out[b, i] = 0
            jump_out[b, i] = 0.0
            if conditioning != 0:
                cond_out[b, i] = wp.inf
                manip_out[b, i] = 0.0
            continue
        X_t = paths_in[b, i]
        p_t = wp.transform_get_translation(X_t)
        r_t = wp.normalize(wp.transform_get_rotation(X_t))
        q = vec_q()
        ok = bool(False)
        pe = float(0.0)
        re = float(0.0)
        it = int(0)
        jump = float(0.0)
        if i == 0:
            q, X, J, lam, ok, pe, re, it, tried = _multi_seed(ik, s, p_t, r_t, seeds_in, given, b, problem_in[b])
        else:
            # warm start: q_prev's pose and Jacobian are known (only the target moved)
            lam0 = wp.clamp(lam, s.track_damping, s.damping)
            q, X, J, pe, re, it, lam = _lm_iterate(ik, s, p_t, r_t, q_prev, X, J, lam0, s.track_iters)
            ok = pe <= s.pos_tol and re <= s.rot_tol
            for j in range(ik.dof):
                jump = wp.max(jump, wp.abs(q[j] - q_prev[j]))
        for j in range(ik.dof):
            q_out[b, i, j] = q[j]
            within = within and q[j] >= ik.q_lower[j] and q[j] <= ik.q_upper[j]
        success_out[b, i] = ok
        pos_err_out[b, i] = pe
        rot_err_out[b, i] = re
        iters_out[b, i] = it
        jump_out[b, i] = jump
        if conditioning != 0:
            c, m = ik_conditioning(ik, q)
            cond_out[b, i] = c
            manip_out[b, i] = m
        q_prev = q
        all_ok = all_ok and ok
        max_jump = wp.max(max_jump, jump)
        if stop_on_failure != 0 and (not ok or jump > s.max_jump):
            failed = True
    max_jump_out[b] = max_jump
    within_out[b] = within
    path_ok_out[b] = all_ok and max_jump <= s.max_jump and within


@wp.kernel
def eval_conditioning_kernel(
    ik: IKChainData,
    q_in: wp.array2d[float],  # (batch, dof)
    # outputs
    cond_out: wp.array[float],  # (batch,)
    manip_out: wp.array[float],  # (batch,)
):
    b = wp.tid()
    q = vec_q()
    for j in range(ik.dof):
        q[j] = q_in[b, j]
    c, m = ik_conditioning(ik, q)
    cond_out[b] = c
    manip_out[b] = m


@wp.kernel
def _row_keys_kernel(keys_out: wp.array[wp.int32]):
    b = wp.tid()
    keys_out[b] = b


# ---------------------------------------------------------------------------------------------- results


class _Result:
    """`numpy()` and the checked outputs of the result dataclasses below."""

    def numpy(self) -> dict:
        """Every field as a numpy array (None stays None): a host copy, and a sync on CUDA."""
        return {f.name: (None if getattr(self, f.name) is None else getattr(self, f.name).numpy()) for f in fields(self)}

    @classmethod
    def _outputs(cls, out, specs: dict, device):
        """A result of the caller's arrays in `out` (each checked) or new ones; `specs`: field -> (shape, dtype), others None."""
        if out is not None and not isinstance(out, cls):
            raise InputError(f"out must be an {cls.__name__} or None, got {type(out).__name__}")
        return cls(**{name: check_output(None if out is None else getattr(out, name), f"out.{name}", shape, dtype, device)
                      for name, (shape, dtype) in specs.items()})


@dataclass
class IKResult(_Result):
    """Output of `solve_ik`: `wp.array`s on the chain's device.

    Attributes:
        q: (batch, dof) solution, within the joint limits (the lowest-error attempt if unsolved), rad or m.
        success: (batch,) bool, within pos_tol and rot_tol.
        pos_err: (batch,) position residual, m.
        rot_err: (batch,) rotation residual, rad.
        iters: (batch,) int32 LM iterations used over all seeds.
        seeds_tried: (batch,) int32 seeds tried.
        cond: (batch,) Jacobian condition number at q, or None without `conditioning`.
        manipulability: (batch,) sqrt(det(J J^T)) at q, or None without `conditioning`.
    """

    q: wp.array
    success: wp.array
    pos_err: wp.array
    rot_err: wp.array
    iters: wp.array
    seeds_tried: wp.array
    cond: wp.array | None = None
    manipulability: wp.array | None = None


@dataclass
class IKPathResult(_Result):
    """Output of `solve_ik_path`: `wp.array`s on the chain's device.

    Attributes:
        q: (batch, samples, dof) solution per sample, rad or m.
        success: (batch, samples) bool, sample within tolerance.
        pos_err: (batch, samples) m.
        rot_err: (batch, samples) rad.
        iters: (batch, samples) int32 LM iterations.
        jump: (batch, samples) max-abs joint change from the previous sample (0 at sample 0), rad or m.
        max_jump: (batch,) largest jump along the path, rad or m.
        within_limits: (batch,) bool: every sample, hence (box limits are convex) every joint-space
            linear interpolation between successive samples, is within the joint limits.
        path_success: (batch,) bool: all samples succeed, max_jump <= config.max_jump, within_limits.
        cond, manipulability: (batch, samples), or None without `conditioning`.
    """

    q: wp.array
    success: wp.array
    pos_err: wp.array
    rot_err: wp.array
    iters: wp.array
    jump: wp.array
    max_jump: wp.array
    within_limits: wp.array
    path_success: wp.array
    cond: wp.array | None = None
    manipulability: wp.array | None = None


@dataclass
class IKConditioning(_Result):
    """Output of `eval_conditioning`: (batch,) float32 `wp.array`s on the chain's device.

    Attributes:
        cond: Jacobian condition number, inf at a singularity.
        manipulability: Yoshikawa manipulability sqrt(det(J J^T)).
    """

    cond: wp.array
    manipulability: wp.array


# ---------------------------------------------------------------------------------------------- host side


_DEFAULT_CONFIG = IKConfig()


def _kernel_settings(config: IKConfig) -> IKSettings:
    """`config.settings()`, built once per config (it is frozen) and kept private to the launchers."""
    if "_settings" not in config.__dict__:
        object.__setattr__(config, "_settings", config.settings())
    return config.__dict__["_settings"]


def _check_seeds(seeds, batch: int, dof: int, device) -> tuple[wp.array, int]:
    """Seeds as a (batch, given, dof) float32 `wp.array` on `device` and `given` (None: a (batch, 1, dof) placeholder, 0).

    A seed whose values are all NaN is absent (rows may have fewer seeds than others); inf is an error
    (checked for host inputs; a device array's values are the caller's responsibility).
    """
    if seeds is None:
        return wp.empty((batch, 1, dof), dtype=wp.float32, device=device), 0
    if isinstance(seeds, wp.array):
        if seeds.ndim == 2:
            seeds = check_array("seeds", seeds, (batch, dof), device, finite=False)
            seeds = (seeds if seeds.is_contiguous else wp.clone(seeds)).reshape((batch, 1, dof))
        seeds = check_array("seeds", seeds, (batch, "seeds", dof), device, finite=False)
        return seeds, seeds.shape[1]
    arr = np.asarray(seeds)
    if arr.ndim == 2:
        arr = arr[:, None, :]
    if arr.ndim != 3 or arr.shape[0] != batch or arr.shape[2] != dof:
        raise InputError(f"seeds must have shape ({batch}, seeds, {dof}) or ({batch}, {dof}), got {np.shape(seeds)}")
    if arr.dtype.kind in "fiu":
        nan = np.isnan(arr)
        if np.isinf(arr).any() or (nan.any(axis=2) & ~nan.all(axis=2)).any():
            raise InputError("seeds must be finite, or all NaN for an absent seed, got an inf or a partly NaN seed")
    seeds = check_array("seeds", arr, (batch, "seeds", dof), device, finite=False)
    return seeds, seeds.shape[1]


def _check_problem(problem, batch: int, device) -> wp.array:
    """(batch,) int32 problem keys in [0, 2**31) (None: the row index, filled by a kernel)."""
    if problem is None:
        keys = wp.empty(batch, dtype=wp.int32, device=device)
        wp.launch(_row_keys_kernel, dim=batch, outputs=[keys], device=device)
        return keys
    if not isinstance(problem, wp.array):
        arr = np.asarray(problem)
        if arr.dtype.kind in "iu" and arr.size and (arr.min() < 0 or arr.max() >= 2**31):
            raise InputError(f"problem must hold keys in [0, 2**31), got values in [{arr.min()}, {arr.max()}]")
    return check_int_array("problem", problem, (batch,), device, broadcast=False)


def _prepare(chain: KinematicChain, name: str, poses, link, offset, seeds, config, device, problem):
    """The checked inputs shared by `solve_ik` (`name` "targets", (batch,) poses) and `solve_ik_path` ("paths", (batch, samples)).

    Returns:
        config, chain (on `device`), IKChainData, poses (`wp.transform`), seeds (float32), given seed count,
        (batch,) int32 problem keys; all on the chain's device.
    """
    config = _DEFAULT_CONFIG if config is None else config
    if not isinstance(config, IKConfig):
        raise InputError(f"config must be an IKConfig or None, got {type(config).__name__}")
    chain = chain.on(device)
    ik = ik_chain_data(chain, link, offset)
    poses = check_poses(name, poses, (None, "samples") if name == "paths" else None, chain.device)
    batch = poses.shape[0]
    seeds, given = _check_seeds(seeds, batch, chain.dof, chain.device)
    if given + config.seed_count == 0:
        raise InputError("config.seed_count must be >= 1 when no seeds are given, got 0")
    return config, chain, ik, poses, seeds, given, _check_problem(problem, batch, chain.device)


def solve_ik(
    chain: KinematicChain,
    targets,
    *,
    link,
    offset=(0.0, 0.0, 0.0),
    seeds=None,
    config: IKConfig | None = None,
    conditioning: bool = False,
    problem=None,
    out: IKResult | None = None,
    device=None,
    threads: int | None = None,
) -> IKResult:
    """Batched multi-seed IK for poses of a point on a link.

    Seeds are tried in order (given ones, then `config.seed_count` generated ones: mid-range first),
    each for up to `config.max_iters` LM iterations, and a problem stops at its first converged seed.

    Args:
        chain: the kinematic chain.
        targets: (batch,) `wp.transform` array, or host (batch, 7) / (7,) target poses [x, y, z, qx, qy, qz, qw]
            in the world frame, m; unit quaternions.
        link: link name or index carrying the point.
        offset: (3,) point in the link frame, m (e.g. the TCP).
        seeds: optional (batch, seeds, dof) or (batch, dof) initial joint positions (float32 `wp.array` or
            host), clamped into the limits; an all-NaN seed is absent.
        config: `IKConfig` (default `IKConfig()`).
        conditioning: also return the Jacobian condition number and manipulability at each solution.
        problem: optional (batch,) int keys in [0, 2**31) of the generated seed streams (default the row
            index); give a stable id (e.g. a candidate id) so that results do not depend on batch order.
        out: optional `IKResult` of caller-owned arrays to fill (shapes and dtypes as returned; cond and
            manipulability only with `conditioning`, None fields are allocated).
        device: Warp device (default: the chain's).
        threads: CPU threads (default: all cores).

    Returns:
        `IKResult` (its arrays are `out`'s where given).
    """
    config, chain, ik, targets, seeds, given, problem = _prepare(chain, "targets", targets, link, offset, seeds, config, device, problem)
    batch, dof, dev = targets.shape[0], chain.dof, chain.device
    specs = {"q": ((batch, dof), wp.float32), "success": ((batch,), wp.bool), "pos_err": ((batch,), wp.float32),
             "rot_err": ((batch,), wp.float32), "iters": ((batch,), wp.int32), "seeds_tried": ((batch,), wp.int32)}
    if conditioning:
        specs.update(cond=((batch,), wp.float32), manipulability=((batch,), wp.float32))
    res = IKResult._outputs(out, specs, dev)
    unused = None if conditioning else wp.empty(batch, dtype=wp.float32, device=dev)
    outs = [res.q, res.success, res.pos_err, res.rot_err, res.iters, res.seeds_tried, *((res.cond, res.manipulability) if conditioning else (unused, unused))]
    launch_batched(solve_ik_kernel, batch, params=[ik, _kernel_settings(config), given, int(conditioning)],
                   batched=[targets, seeds, problem, *outs], device=dev, threads=threads, min_chunk=MIN_CHUNK_HEAVY)
    return res


def solve_ik_path(
    chain: KinematicChain,
    paths,
    *,
    link,
    offset=(0.0, 0.0, 0.0),
    seeds=None,
    config: IKConfig | None = None,
    conditioning: bool = False,
    stop_on_failure: bool = False,
    problem=None,
    out: IKPathResult | None = None,
    device=None,
    threads: int | None = None,
) -> IKPathResult:
    """Track batches of waypoint sequences on one IK branch.

    Sample 0 is solved like `solve_ik` (given seeds, e.g. the previous segment's solution, then
    generated ones); every next sample is warm-started from the previous solution for up to
    `config.track_iters` iterations, which keeps the smallest joint change (no reseeding, so no
    branch switch). A path succeeds when every sample converges, no successive joint jump exceeds
    `config.max_jump` and every sample is within the limits.

    Args:
        chain: the kinematic chain.
        paths: (batch, samples) `wp.transform` array, or host (batch, samples, 7) waypoint poses
            [x, y, z, qx, qy, qz, qw], m; already interpolated (pad short paths by repeating the final pose).
        link: link name or index carrying the point.
        offset: (3,) point in the link frame, m.
        seeds: optional (batch, seeds, dof) or (batch, dof) seeds for sample 0; an all-NaN seed is absent.
        config: `IKConfig`.
        conditioning: also return the condition number and manipulability per sample.
        stop_on_failure: stop tracking a path at its first failed sample (unsolved or a jump above
            `config.max_jump`); later samples repeat that solution with success False, errors +inf
            and 0 iterations. Much faster when only path success matters.
        problem: optional (batch,) int keys of the generated seed streams (see `solve_ik`).
        out: optional `IKPathResult` of caller-owned arrays to fill (see `solve_ik`).
        device: Warp device (default: the chain's).
        threads: CPU threads (default: all cores).

    Returns:
        `IKPathResult` (its arrays are `out`'s where given).
    """
    config, chain, ik, paths, seeds, given, problem = _prepare(chain, "paths", paths, link, offset, seeds, config, device, problem)
    (batch, samples), dof, dev = paths.shape, chain.dof, chain.device
    per_sample = {"success": wp.bool, "pos_err": wp.float32, "rot_err": wp.float32, "iters": wp.int32, "jump": wp.float32}
    specs = {"q": ((batch, samples, dof), wp.float32), **{k: ((batch, samples), t) for k, t in per_sample.items()},
             "max_jump": ((batch,), wp.float32), "within_limits": ((batch,), wp.bool), "path_success": ((batch,), wp.bool)}
    if conditioning:
        specs.update(cond=((batch, samples), wp.float32), manipulability=((batch, samples), wp.float32))
    res = IKPathResult._outputs(out, specs, dev)
    unused = None if conditioning else wp.empty((batch, 1), dtype=wp.float32, device=dev)
    outs = [res.q, res.success, res.pos_err, res.rot_err, res.iters, res.jump, res.max_jump, res.within_limits,
            res.path_success, *((res.cond, res.manipulability) if conditioning else (unused, unused))]
    launch_batched(solve_ik_path_kernel, batch, params=[ik, _kernel_settings(config), given, int(conditioning), int(stop_on_failure)],
                   batched=[paths, seeds, problem, *outs], device=dev, threads=threads, min_chunk=MIN_CHUNK_HEAVY)
    return res


def eval_conditioning(chain: KinematicChain, q, *, link, offset=(0.0, 0.0, 0.0), out: IKConditioning | None = None,
                      device=None, threads: int | None = None) -> IKConditioning:
    """Jacobian condition number and Yoshikawa manipulability of a tool point at joint configurations.

    Args:
        chain: the kinematic chain.
        q: (batch, dof) joint positions, rad or m, finite (`wp.array2d[float]` or host).
        link: link name or index carrying the point.
        offset: (3,) point in the link frame, m.
        out: optional `IKConditioning` of caller-owned (batch,) float32 arrays to fill.
        device: Warp device (default: the chain's).
        threads: CPU threads (default: all cores).

    Returns:
        `IKConditioning` (its arrays are `out`'s where given).
    """
    chain = chain.on(device)
    ik = ik_chain_data(chain, link, offset)
    q = chain.check_q("q", q)
    batch = q.shape[0]
    res = IKConditioning._outputs(out, {"cond": ((batch,), wp.float32), "manipulability": ((batch,), wp.float32)}, chain.device)
    launch_batched(eval_conditioning_kernel, batch, params=[ik], batched=[q, res.cond, res.manipulability], device=chain.device,
                   threads=threads, min_chunk=MIN_CHUNK_HEAVY)
    return res
