"""Batched inverse kinematics of a `KinematicChain`: multi-seed Levenberg-Marquardt and path tracking.

A target is the pose [x, y, z, qx, qy, qz, qw] (world frame, m) of a point `offset` on a link, with
the link's orientation (e.g. the Panda TCP: `panda_hand` plus 0.1034 m along +Z).

Each problem runs damped least squares with adaptive (LM) damping: the step solves the 6x6 system
(J W J^T + lambda I) y = W e, dq = J^T W y by a hand-written Cholesky, joints are clamped into their
limits after every step, a step that does not lower the weighted error is rejected and raises
lambda. Forward kinematics and the Jacobian of the tip are evaluated in registers along the
link's ancestor joints only (fixed joints folded on the host), so an iteration touches no global
memory. A problem stops as soon as it is within tolerance; seeds (given ones first, then the
mid-range configuration, then random or deterministic ones) are tried one after another inside the
kernel and only while the problem is unsolved.

Path tracking solves sample 0 of each waypoint sequence from seeds and warm-starts every next sample
from the previous solution: the minimum-norm damped step keeps the smallest joint change, i.e. one
fixed IK branch. A warm-started sample reuses the previous sample's tool pose, Jacobian and (clamped,
`IKConfig.track_damping`) LM damping: only the target moved. A joint jump above `max_jump` between
successive samples is a failure. Joint limits are a box, which is convex: every sample inside the limits implies the joint-space linear
interpolation between successive samples is inside them too (this is checked, not assumed).

Building blocks (`@wp.func`): `ik_tip_fk`, `ik_tip_fk_jacobian`, `pose_error`, `cholesky6_solve`,
`ik_lm_solve`, `ik_multi_seed_solve`, `ik_conditioning` (joint vectors are `vec_q`, length `IK_MAX_DOF`).
Launchers: `solve_ik`, `solve_ik_path`.
"""

import enum
import math
import weakref
from dataclasses import dataclass

import numpy as np
import warp as wp

from ._launch import MIN_CHUNK_HEAVY, launch_batched
from ._validate import InputError
from .chain import JOINT_FIXED, JOINT_REVOLUTE, KinematicChain
from .fk import _link_arg

__all__ = [
    "IK_MAX_DOF",
    "vec_q",
    "mat_J",
    "IKSettings",
    "IKChainData",
    "IKConfig",
    "IKSeedMode",
    "IKSelect",
    "IKResult",
    "IKPathResult",
    "ik_tip_fk",
    "ik_tip_fk_jacobian",
    "pose_error",
    "cholesky6_solve",
    "ik_lm_solve",
    "ik_multi_seed_solve",
    "ik_conditioning",
    "eval_conditioning",
    "solve_ik",
    "solve_ik_path",
]

wp.set_module_options({"enable_backward": False})

IK_MAX_DOF = 12  # largest chain dof the register kernels hold
vec_q = wp.types.vector(length=IK_MAX_DOF, dtype=wp.float32)
mat_J = wp.types.matrix(shape=(IK_MAX_DOF, 6), dtype=wp.float32)  # row k = Jacobian column of path joint k

_UNIT_TOL = 1e-3  # allowed |‖quat‖ - 1| of a target
_EPS = 1.0e-9


class IKSeedMode(str, enum.Enum):
    """How generated seeds are drawn (after any given seeds, and after the mid-range configuration).

    RANDOM: uniform within the joint limits, a stream keyed by (`rng_seed`, the problem's key, the seed's
        index): reproducible, and independent of the problem's position in the batch.
    DETERMINISTIC: a fixed low-discrepancy (Roberts) sequence within the limits, the same for every problem.
    """

    RANDOM = "random"
    DETERMINISTIC = "deterministic"


class IKSelect(str, enum.Enum):
    """Which converged seed a multi-seed solve keeps (see `IKConfig.select`)."""

    FIRST = "first"
    NEAREST = "nearest"


@dataclass(kw_only=True)
class IKConfig:
    """Options of `solve_ik` and `solve_ik_path`.

    Attributes:
        pos_tol: position tolerance, m; a problem is solved when both tolerances hold.
        rot_tol: orientation tolerance, rad.
        max_iters: LM iterations per seed (and per warm-started path sample).
        seed_count: seeds generated per problem, tried after any given seeds while unsolved; generated
            seed 0 is the mid-range configuration. 0 uses only the given seeds.
        seed_offset: index of the first generated seed, >= 0: a call with `seed_offset = k * seed_count`
            tries the k-th block of distinct starts (0 starts with the mid-range configuration).
        select: `IKSelect` (or its string): FIRST keeps the first seed that converges; NEAREST keeps, when
            given seed 0 does not converge, the converged solution of all seeds nearest (max-abs joint
            change) to given seed 0, the previous configuration of a chain.
        seed_mode: `IKSeedMode` (or its string) for the generated seeds after the first.
        rng_seed: seed of the random seed generator.
        rot_weight: weight of the rotation error against the position error, m/rad.
        damping: initial LM damping lambda, m^2.
        damping_min: smallest lambda, m^2.
        damping_max: lambda above which a seed is abandoned as stalled, m^2.
        damping_up: factor on lambda after a rejected step (> 1).
        damping_down: factor on lambda after an accepted step (in (0, 1)).
        max_jump: largest allowed max-abs joint change between successive path samples, rad or m.
        track_iters: LM iterations per warm-started path sample.
        track_damping: smallest initial LM damping of a warm-started path sample, m^2: a sample starts from
            the damping the previous one ended with, clamped into [track_damping, damping] (only the target
            moved, so the heavy initial damping is not needed again); `track_damping = damping` restarts
            every sample at `damping`.
        active_set: joints that a step drives past a limit stop there and the others re-solve for the
            rest of the error (much better than plain clamping near limits).
        seed_spread: generated seeds (after the first) lie in the central `seed_spread` fraction of each
            joint range, in (0, 1]; seeds far from the limits converge more often.
    """

    pos_tol: float = 1.0e-3
    rot_tol: float = math.radians(1.0)
    max_iters: int = 16
    seed_count: int = 32
    seed_offset: int = 0
    select: "IKSelect | str" = "first"
    seed_mode: IKSeedMode | str = IKSeedMode.RANDOM
    rng_seed: int = 0
    rot_weight: float = 0.2
    damping: float = 0.1
    damping_min: float = 1.0e-7
    damping_max: float = 1.0e3
    damping_up: float = 8.0
    damping_down: float = 0.25
    max_jump: float = 0.5
    track_iters: int = 30
    track_damping: float = 1.0e-3
    active_set: bool = True
    seed_spread: float = 0.8

    def __post_init__(self):
        for name, cls in (("seed_mode", IKSeedMode), ("select", IKSelect)):
            try:
                setattr(self, name, cls(getattr(self, name)))
            except ValueError:
                raise InputError(
                    f"IKConfig.{name} must be one of {', '.join(m.value for m in cls)}, got {getattr(self, name)!r}"
                ) from None
        for name in ("pos_tol", "rot_tol", "rot_weight", "damping", "damping_min", "damping_max", "max_jump", "track_damping"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"IKConfig.{name} must be a finite number > 0, got {v!r}")
        for name, lo in (("max_iters", 1), ("seed_count", 0), ("seed_offset", 0), ("track_iters", 1)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < lo:
                raise InputError(f"IKConfig.{name} must be an integer >= {lo}, got {v!r}")
        if not isinstance(self.rng_seed, (int, np.integer)) or not 0 <= self.rng_seed < 2**31:
            raise InputError(f"IKConfig.rng_seed must be an integer in [0, 2**31), got {self.rng_seed!r}")
        if not self.damping_min <= self.damping <= self.damping_max:
            raise InputError("IKConfig needs damping_min <= damping <= damping_max")
        if not self.damping_min <= self.track_damping <= self.damping:
            raise InputError(f"IKConfig.track_damping must be in [damping_min, damping], got {self.track_damping!r}")
        if not self.damping_up > 1.0:
            raise InputError(f"IKConfig.damping_up must be > 1, got {self.damping_up!r}")
        if not (isinstance(self.seed_spread, (int, float)) and 0.0 < self.seed_spread <= 1.0):
            raise InputError(f"IKConfig.seed_spread must be in (0, 1], got {self.seed_spread!r}")
        if not 0.0 < self.damping_down < 1.0:
            raise InputError(f"IKConfig.damping_down must be in (0, 1), got {self.damping_down!r}")


@wp.struct
class IKChainData:
    """The movable ancestor joints of one tool point, fixed joints folded in (build with `_ik_chain_data`)."""

    joint_X_p: wp.array[wp.transform]  # (count,) joint origin in the previous movable joint's child frame
    joint_axis: wp.array[wp.vec3]  # (count,) unit axis in the joint frame
    joint_type: wp.array[wp.int32]  # (count,) JOINT_REVOLUTE / JOINT_PRISMATIC
    joint_q_index: wp.array[wp.int32]  # (count,) column of q
    q_lower: wp.array[float]  # (dof,) rad or m
    q_upper: wp.array[float]  # (dof,) rad or m
    X_tip: wp.transform  # tool point and link orientation in the last movable joint's child frame
    count: int
    dof: int


@wp.struct
class IKSettings:
    """Scalar options of the LM loop (from `IKConfig`)."""

    pos_tol: float
    rot_tol: float
    rot_weight: float
    damping: float
    damping_min: float
    damping_max: float
    damping_up: float
    damping_down: float
    max_iters: int
    seed_count: int
    seed_offset: int
    select_nearest: int
    seed_mode: int  # 0 random, 1 deterministic
    rng_seed: int
    active_set: int
    seed_spread: float
    track_damping: float


@wp.func
def ik_tip_fk(ik: IKChainData, q: vec_q) -> wp.transform:
    """World pose of the tool point for joint positions `q` (only the tool's ancestor joints are evaluated)."""
    X = wp.transform_identity()
    for k in range(ik.count):
        qv = q[ik.joint_q_index[k]]
        if ik.joint_type[k] == JOINT_REVOLUTE:
            X = X * ik.joint_X_p[k] * wp.transform(wp.vec3(0.0), wp.quat_from_axis_angle(ik.joint_axis[k], qv))
        else:
            X = X * ik.joint_X_p[k] * wp.transform(ik.joint_axis[k] * qv, wp.quat_identity())
    return X * ik.X_tip


@wp.func
def ik_tip_fk_jacobian(ik: IKChainData, q: vec_q):
    """World pose of the tool point and its geometric Jacobian, in registers.

    Returns:
        X: the tool point's world transform.
        J: `mat_J`, row k = column of path joint k, [v; w] in the world frame (rows >= count are zero).
    """
    X = wp.transform_identity()
    J = mat_J()
    for k in range(ik.count):
        qv = q[ik.joint_q_index[k]]
        X = X * ik.joint_X_p[k]
        axis = wp.quat_rotate(wp.transform_get_rotation(X), ik.joint_axis[k])
        if ik.joint_type[k] == JOINT_REVOLUTE:
            o = wp.transform_get_translation(X)
            J[k] = wp.spatial_vector(o[0], o[1], o[2], axis[0], axis[1], axis[2])  # origin, fixed up below
            # X * (0, rotation): the same numbers as the full transform product, without rotating a zero vector
            X = wp.transform(o, wp.transform_get_rotation(X) * wp.quat_from_axis_angle(ik.joint_axis[k], qv))
        else:
            J[k] = wp.spatial_vector(axis[0], axis[1], axis[2], 0.0, 0.0, 0.0)
            X = X * wp.transform(ik.joint_axis[k] * qv, wp.quat_identity())
    X = X * ik.X_tip
    p = wp.transform_get_translation(X)
    for k in range(ik.count):
        if ik.joint_type[k] == JOINT_REVOLUTE:
            w = wp.vec3(J[k, 3], J[k, 4], J[k, 5])
            v = wp.cross(w, p - wp.vec3(J[k, 0], J[k, 1], J[k, 2]))
            J[k] = wp.spatial_vector(v[0], v[1], v[2], w[0], w[1], w[2])
    return X, J


@wp.func
def pose_error(X: wp.transform, p_target: wp.vec3, r_target: wp.quat) -> wp.spatial_vector:
    """Error [p_target - p; rotation vector of r_target * r^-1] (m; rad, world frame) of pose `X`."""
    ep = p_target - wp.transform_get_translation(X)
    dq = r_target * wp.quat_inverse(wp.transform_get_rotation(X))
    if dq[3] < 0.0:
        dq = -dq
    v = wp.vec3(dq[0], dq[1], dq[2])
    s = wp.length(v)
    scale = float(2.0)
    if s > 1.0e-7:
        scale = 2.0 * wp.atan2(s, dq[3]) / s
    er = v * scale
    return wp.spatial_vector(ep[0], ep[1], ep[2], er[0], er[1], er[2])


@wp.func
def cholesky6_solve(A: wp.spatial_matrix, b: wp.spatial_vector) -> wp.spatial_vector:
    """Solve A x = b for a symmetric positive definite 6x6 A by Cholesky (pivots floored at 1e-12)."""
    L = wp.spatial_matrix()
    for j in range(6):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        d = wp.sqrt(wp.max(s, 1.0e-12))
        L[j, j] = d
        for i in range(j + 1, 6):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    y = wp.spatial_vector()
    for i in range(6):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * y[k]
        y[i] = t / L[i, i]
    x = wp.spatial_vector()
    for ii in range(6):
        i = 5 - ii
        t = y[i]
        for k in range(i + 1, 6):
            t -= L[k, i] * x[k]
        x[i] = t / L[i, i]
    return x


@wp.func
def _weighted(e: wp.spatial_vector, w: float) -> wp.spatial_vector:
    return wp.spatial_vector(e[0], e[1], e[2], e[3] * w, e[4] * w, e[5] * w)


@wp.func
def _clamp_q(ik: IKChainData, q: vec_q) -> vec_q:
    out = q
    for j in range(ik.dof):
        out[j] = wp.clamp(q[j], ik.q_lower[j], ik.q_upper[j])
    return out


@wp.func
def _errors(e: wp.spatial_vector):
    return wp.length(wp.vec3(e[0], e[1], e[2])), wp.length(wp.vec3(e[3], e[4], e[5]))


@wp.func
def _weighted_columns(ik: IKChainData, J: mat_J, w: float) -> mat_J:
    """`J` with the rotation part of each column scaled by `w` (the columns of W^1/2 J)."""
    Jw = mat_J()
    for k in range(ik.count):
        Jw[k] = _weighted(J[k], w)
    return Jw


@wp.func
def _lm_iterate(
    ik: IKChainData,
    s: IKSettings,
    p_target: wp.vec3,
    r_target: wp.quat,
    q_start: vec_q,
    X_start: wp.transform,
    J_start: mat_J,
    lam_start: float,
    max_iters: int,
):
    """LM iterations from `q_start` (within the limits), whose tool pose and Jacobian are `X_start`, `J_start`,
    starting at damping `lam_start` (m^2).

    Returns:
        q, X, J: final joint positions (within limits) and their tool pose and Jacobian.
        pos_err: position residual, m.
        rot_err: rotation residual, rad.
        iters: LM iterations spent.
        lam: final damping, m^2.
    """
    q = q_start
    X = X_start
    J = J_start
    Jw = _weighted_columns(ik, J, s.rot_weight)
    e = pose_error(X, p_target, r_target)
    pe, re = _errors(e)
    ew = _weighted(e, s.rot_weight)
    cost = wp.dot(ew, ew)
    lam = lam_start
    it = int(0)
    while it < max_iters and (pe > s.pos_tol or re > s.rot_tol):
        it += 1
        A = wp.spatial_matrix()
        for k in range(ik.count):
            A += wp.outer(Jw[k], Jw[k])
        for d in range(6):
            A[d, d] += lam
        y = cholesky6_solve(A, ew)
        q_new = q
        # joints the step drives past a limit stop at it; the others re-solve for the remaining error
        hit = vec_q()
        any_hit = int(0)
        e_rest = ew
        for k in range(ik.count):
            j = ik.joint_q_index[k]
            qn = q[j] + wp.dot(Jw[k], y)
            if qn < ik.q_lower[j] or qn > ik.q_upper[j]:
                qc = wp.clamp(qn, ik.q_lower[j], ik.q_upper[j])
                q_new[j] = qc
                hit[k] = 1.0
                any_hit = 1
                e_rest = e_rest - Jw[k] * (qc - q[j])
                A -= wp.outer(Jw[k], Jw[k])
        if any_hit != 0 and s.active_set != 0:
            y = cholesky6_solve(A, e_rest)
        for k in range(ik.count):
            if hit[k] == 0.0 or s.active_set == 0:
                j = ik.joint_q_index[k]
                q_new[j] = wp.clamp(q[j] + wp.dot(Jw[k], y), ik.q_lower[j], ik.q_upper[j])
        X2, J2 = ik_tip_fk_jacobian(ik, q_new)
        e2 = pose_error(X2, p_target, r_target)
        ew2 = _weighted(e2, s.rot_weight)
        cost2 = wp.dot(ew2, ew2)
        if cost2 < cost:
            q = q_new
            X = X2
            J = J2
            Jw = _weighted_columns(ik, J, s.rot_weight)
            e = e2
            ew = ew2
            cost = cost2
            pe, re = _errors(e)
            lam = wp.max(lam * s.damping_down, s.damping_min)
        else:
            lam = lam * s.damping_up
            if lam > s.damping_max:
                break
    return q, X, J, pe, re, it, lam


@wp.func
def ik_lm_solve(ik: IKChainData, s: IKSettings, p_target: wp.vec3, r_target: wp.quat, q_init: vec_q, max_iters: int):
    """Levenberg-Marquardt from `q_init` (clamped into the limits) until within tolerance or `max_iters`.

    Returns:
        q: final joint positions (within limits).
        pos_err: position residual, m.
        rot_err: rotation residual, rad.
        iters: LM iterations spent.
    """
    q0 = _clamp_q(ik, q_init)
    X0, J0 = ik_tip_fk_jacobian(ik, q0)
    q, X, J, pe, re, it, lam = _lm_iterate(ik, s, p_target, r_target, q0, X0, J0, s.damping, max_iters)
    return q, pe, re, it


@wp.func
def _generated_seed(ik: IKChainData, s: IKSettings, problem: int, index: int) -> vec_q:
    """Generated seed `index` (0 = mid-range) of the problem keyed `problem`, within the limits."""
    q = vec_q()
    if index == 0:
        for j in range(ik.dof):
            q[j] = 0.5 * (ik.q_lower[j] + ik.q_upper[j])
        return q
    if s.seed_mode == 0:
        state = wp.rand_init(s.rng_seed, problem)  # one stream per problem key, then per seed index
        state = wp.rand_init(wp.randi(state), index)
        for j in range(ik.dof):
            u = 0.5 + s.seed_spread * (wp.randf(state) - 0.5)
            q[j] = ik.q_lower[j] + u * (ik.q_upper[j] - ik.q_lower[j])
    else:
        for j in range(ik.dof):
            # Roberts R_d sequence: golden-ratio-like generalisation, alpha_j = (1/phi_d)^(j+1)
            a = wp.pow(1.0 / 1.0905077326652577, float(j + 1))  # phi_d for d = 12 dimensions
            u = 0.5 + float(index) * a
            u = 0.5 + s.seed_spread * (u - wp.floor(u) - 0.5)
            q[j] = ik.q_lower[j] + u * (ik.q_upper[j] - ik.q_lower[j])
    return q


@wp.func
def _target(targets: wp.array2d[float], b: int):
    p = wp.vec3(targets[b, 0], targets[b, 1], targets[b, 2])
    r = wp.normalize(wp.quat(targets[b, 3], targets[b, 4], targets[b, 5], targets[b, 6]))
    return p, r


@wp.func
def _load_q(ik: IKChainData, src: wp.array3d[float], b: int, i: int) -> vec_q:
    q = vec_q()
    for j in range(ik.dof):
        q[j] = src[b, i, j]
    return q


@wp.func
def _max_abs_change(ik: IKChainData, a: vec_q, b: vec_q) -> float:
    d = float(0.0)
    for j in range(ik.dof):
        d = wp.max(d, wp.abs(a[j] - b[j]))
    return d


@wp.func
def _multi_seed(
    ik: IKChainData,
    s: IKSettings,
    p_target: wp.vec3,
    r_target: wp.quat,
    seeds: wp.array3d[float],  # (batch, >= given, dof); a seed holding NaN is absent
    given: int,
    b: int,
    problem: int,
):
    """`ik_multi_seed_solve`, also returning the tool pose, Jacobian and damping at the returned solution."""
    total = given + s.seed_count
    best_q = _generated_seed(ik, s, problem, 0)  # mid-range, returned unsolved if no seed is tried
    best_X = wp.transform_identity()
    best_J = mat_J()
    best_lam = s.damping
    best_cost = float(1.0e30)
    best_pe = float(1.0e30)
    best_re = float(1.0e30)
    best_change = float(1.0e30)  # NEAREST: max-abs joint change of the kept converged solution from given seed 0
    q_ref = vec_q()
    nearest = s.select_nearest != 0 and given > 0
    if nearest:
        q_ref = _clamp_q(ik, _load_q(ik, seeds, b, 0))
    iters = int(0)
    tried = int(0)
    ok = bool(False)
    for i in range(total):
        q0 = vec_q()
        if i < given:
            q0 = _load_q(ik, seeds, b, i)
            if wp.isnan(q0[0]):
                continue
            q0 = _clamp_q(ik, q0)
        else:
            q0 = _clamp_q(ik, _generated_seed(ik, s, problem, s.seed_offset + i - given))
        X0, J0 = ik_tip_fk_jacobian(ik, q0)
        q, X, J, pe, re, it, lam = _lm_iterate(ik, s, p_target, r_target, q0, X0, J0, s.damping, s.max_iters)
        iters += it
        tried += 1
        converged = pe <= s.pos_tol and re <= s.rot_tol
        cost = pe * pe + s.rot_weight * s.rot_weight * re * re
        keep = False
        if converged:
            if nearest:
                change = _max_abs_change(ik, q, q_ref)
                keep = not ok or change < best_change
                if keep:
                    best_change = change
            else:
                keep = True
        elif not ok:
            keep = cost < best_cost or tried == 1
        if keep:
            best_cost = cost
            best_q = q
            best_X = X
            best_J = J
            best_lam = lam
            best_pe = pe
            best_re = re
        if converged:
            ok = True
            if not nearest or i == 0:  # given seed 0 of a chain converged: it is the nearest solution
                break
    return best_q, best_X, best_J, best_lam, ok, best_pe, best_re, iters, tried


@wp.func
def ik_multi_seed_solve(
    ik: IKChainData,
    s: IKSettings,
    p_target: wp.vec3,
    r_target: wp.quat,
    seeds: wp.array3d[float],  # (batch, >= given, dof)
    given: int,
    b: int,
    problem: int,
):
    """Try the given seeds of row `b` (skipping any that hold NaN), then `s.seed_count` generated ones
    (indices from `s.seed_offset`, streams keyed by `problem`), until one converges (`IKSelect.FIRST`), or
    keep the converged one nearest to given seed 0 (`IKSelect.NEAREST`, when seed 0 itself does not converge).

    Returns the kept converged solution, or the lowest-error one: q, success, pos_err (m), rot_err (rad),
    total iterations, seeds tried.
    """
    q, X, J, lam, ok, pe, re, iters, tried = _multi_seed(ik, s, p_target, r_target, seeds, given, b, problem)
    return q, ok, pe, re, iters, tried


@wp.func
def _jacobi_eigvals6(A: wp.spatial_matrix) -> wp.spatial_vector:
    """Eigenvalues of a symmetric 6x6 matrix by cyclic Jacobi rotations (8 sweeps)."""
    M = A
    for sweep in range(8):
        for p in range(5):
            for r in range(p + 1, 6):
                apr = M[p, r]
                if wp.abs(apr) > 1.0e-30:
                    theta = (M[r, r] - M[p, p]) / (2.0 * apr)
                    t = wp.sign(theta) / (wp.abs(theta) + wp.sqrt(theta * theta + 1.0))
                    c = 1.0 / wp.sqrt(t * t + 1.0)
                    sn = t * c
                    for k in range(6):
                        mkp = M[k, p]
                        mkr = M[k, r]
                        M[k, p] = c * mkp - sn * mkr
                        M[k, r] = sn * mkp + c * mkr
                    for k in range(6):
                        mpk = M[p, k]
                        mrk = M[r, k]
                        M[p, k] = c * mpk - sn * mrk
                        M[r, k] = sn * mpk + c * mrk
    return wp.spatial_vector(M[0, 0], M[1, 1], M[2, 2], M[3, 3], M[4, 4], M[5, 5])


@wp.func
def ik_conditioning(ik: IKChainData, q: vec_q):
    """Condition number sigma_max / sigma_min (inf if singular) and Yoshikawa manipulability sqrt(det(J J^T)).

    Uses the unweighted 6 x dof tool Jacobian (m and rad mixed, as is conventional).
    """
    X, J = ik_tip_fk_jacobian(ik, q)
    A = wp.spatial_matrix()
    for k in range(ik.count):
        A += wp.outer(J[k], J[k])
    ev = _jacobi_eigvals6(A)
    lo = float(1.0e30)
    hi = float(0.0)
    det = float(1.0)
    for i in range(6):
        lo = wp.min(lo, ev[i])
        hi = wp.max(hi, ev[i])
        det *= wp.max(ev[i], 0.0)
    cond = float(wp.inf)
    if lo > 1.0e-12 * wp.max(hi, 1.0e-30):
        cond = wp.sqrt(hi / lo)
    return cond, wp.sqrt(det)


@wp.kernel
def solve_ik_kernel(
    ik: IKChainData,
    s: IKSettings,
    given: int,
    conditioning: int,
    targets_in: wp.array2d[float],  # (batch, 7) [x, y, z, qx, qy, qz, qw]
    seeds_in: wp.array3d[float],  # (batch, >= given, dof)
    problem_in: wp.array[wp.int32],  # (batch,) global problem index (for the random seeds)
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
    p_t, r_t = _target(targets_in, b)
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
    track_iters: int,
    conditioning: int,
    stop_on_failure: int,
    max_jump: float,
    paths_in: wp.array3d[float],  # (batch, samples, 7)
    seeds_in: wp.array3d[float],  # (batch, given, dof) seeds for sample 0
    problem_in: wp.array[wp.int32],  # (batch,)
    # outputs
    q_out: wp.array3d[float],  # (batch, samples, dof)
    success_out: wp.array2d[wp.bool],  # (batch, samples)
    pos_err_out: wp.array2d[float],  # (batch, samples) m
    rot_err_out: wp.array2d[float],  # (batch, samples) rad
    iters_out: wp.array2d[wp.int32],  # (batch, samples)
    jump_out: wp.array2d[float],  # (batch, samples) max-abs joint change from the previous sample (0 at 0)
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
        p_t = wp.vec3(paths_in[b, i, 0], paths_in[b, i, 1], paths_in[b, i, 2])
        r_t = wp.normalize(wp.quat(paths_in[b, i, 3], paths_in[b, i, 4], paths_in[b, i, 5], paths_in[b, i, 6]))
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
            q, X, J, pe, re, it, lam = _lm_iterate(ik, s, p_t, r_t, q_prev, X, J, lam0, track_iters)
            ok = pe <= s.pos_tol and re <= s.rot_tol
            for j in range(ik.dof):
                jump = wp.max(jump, wp.abs(q[j] - q_prev[j]))
        for j in range(ik.dof):
            q_out[b, i, j] = q[j]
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
        if stop_on_failure != 0 and (not ok or jump > max_jump):
            failed = True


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


# ---------------------------------------------------------------------------------------------- host side

_ik_cache: "weakref.WeakKeyDictionary[KinematicChain, dict]" = weakref.WeakKeyDictionary()


def _pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    x, y, z, w = pose[3:] / np.linalg.norm(pose[3:])
    M = np.eye(4)
    M[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    M[:3, 3] = pose[:3]
    return M


def _matrix_to_pose(M: np.ndarray) -> np.ndarray:
    R = M[:3, :3]
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q) / np.linalg.norm(q)
    return np.concatenate([M[:3, 3], q])


def _ik_chain_data(chain: KinematicChain, link, offset) -> IKChainData:
    """The folded ancestor-joint data of `link` + `offset` on the chain's device (cached per chain)."""
    link = _link_arg(chain, link)
    offset = np.asarray(offset, dtype=np.float64).reshape(-1)
    if offset.shape != (3,) or not np.isfinite(offset).all():
        raise InputError(f"offset must be 3 finite numbers (m), got {offset.tolist()}")
    key = (link, *offset.tolist())
    cache = _ik_cache.setdefault(chain, {})
    if key in cache:
        return cache[key]
    if chain.dof > IK_MAX_DOF:
        raise InputError(f"the IK kernels hold at most {IK_MAX_DOF} dof, the chain has {chain.dof}")
    path = []
    i = link
    while i >= 0:
        path.append(i)
        i = int(chain.parent[i])
    path.reverse()
    X_p, axes, types, q_index = [], [], [], []
    pending = np.eye(4)  # fixed transform accumulated since the last movable joint's child frame
    for i in path:
        pending = pending @ _pose_to_matrix(chain.joint_X_p[i].astype(np.float64))
        if chain.joint_type[i] != JOINT_FIXED:
            X_p.append(_matrix_to_pose(pending))
            axes.append(chain.joint_axis[i])
            types.append(int(chain.joint_type[i]))
            q_index.append(int(chain.joint_q_index[i]))
            pending = np.eye(4)
    if not X_p:
        raise InputError(f"link {chain.link_names[link]!r} has no movable joint between it and the root")
    pending = pending @ np.block([[np.eye(3), offset[:, None]], [np.zeros((1, 3)), 1.0]])
    tip = _matrix_to_pose(pending).astype(np.float32)
    dev = chain.device
    data = IKChainData()
    data.joint_X_p = wp.array(np.array(X_p, dtype=np.float32), dtype=wp.transform, device=dev)
    data.joint_axis = wp.array(np.array(axes, dtype=np.float32), dtype=wp.vec3, device=dev)
    data.joint_type = wp.array(np.array(types, dtype=np.int32), dtype=wp.int32, device=dev)
    data.joint_q_index = wp.array(np.array(q_index, dtype=np.int32), dtype=wp.int32, device=dev)
    data.q_lower = chain.data.q_lower
    data.q_upper = chain.data.q_upper
    data.X_tip = wp.transform(wp.vec3(*tip[:3]), wp.quat(*tip[3:]))
    data.count = len(X_p)
    data.dof = chain.dof
    cache[key] = data
    return data


def _settings(config: IKConfig) -> IKSettings:
    s = IKSettings()
    s.pos_tol = config.pos_tol
    s.rot_tol = config.rot_tol
    s.rot_weight = config.rot_weight
    s.damping = config.damping
    s.damping_min = config.damping_min
    s.damping_max = config.damping_max
    s.damping_up = config.damping_up
    s.damping_down = config.damping_down
    s.max_iters = int(config.max_iters)
    s.seed_count = int(config.seed_count)
    s.seed_offset = int(config.seed_offset)
    s.select_nearest = int(config.select is IKSelect.NEAREST)
    s.seed_mode = 0 if config.seed_mode is IKSeedMode.RANDOM else 1
    s.rng_seed = int(config.rng_seed)
    s.active_set = int(config.active_set)
    s.seed_spread = float(config.seed_spread)
    s.track_damping = float(config.track_damping)
    return s


def _check_poses(name: str, value, device, samples: bool) -> wp.array:
    """(batch, 7) or (batch, samples, 7) poses: finite, unit quaternions; returned flat as float32 on device."""
    if isinstance(value, wp.array):
        value = value.numpy()
    arr = np.asarray(value)
    want = "(batch, samples, 7)" if samples else "(batch, 7)"
    if arr.dtype.kind not in "fiu":
        raise InputError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if not samples and arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != (3 if samples else 2) or arr.shape[-1] != 7 or 0 in arr.shape:
        raise InputError(f"{name} must have shape {want} with [x, y, z, qx, qy, qz, qw] rows, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"{name} contains NaN or inf; all values must be finite")
    norms = np.linalg.norm(arr[..., 3:].astype(np.float64), axis=-1)
    bad = np.abs(norms - 1.0) > _UNIT_TOL
    if bad.any():
        idx = tuple(int(v) for v in np.argwhere(bad)[0])
        raise InputError(
            f"{name}{list(idx)} has a quaternion of norm {norms[idx]:.6f}; quaternions [qx, qy, qz, qw] must be unit (±{_UNIT_TOL})"
        )
    return wp.array(np.ascontiguousarray(arr, dtype=np.float32), dtype=wp.float32, device=device)


def _check_seeds(chain: KinematicChain, seeds, batch: int) -> wp.array:
    """Seeds as (batch, given, dof) float32 on the chain's device and `given` (0 if None: a (batch, 1, dof) placeholder).

    A seed whose values are all NaN is absent (rows may have fewer seeds than others); inf is an error.
    """
    if seeds is None:
        return wp.empty((batch, 1, chain.dof), dtype=wp.float32, device=chain.device), 0
    if isinstance(seeds, wp.array):
        seeds = seeds.numpy()
    arr = np.asarray(seeds)
    if arr.dtype.kind not in "fiu":
        raise InputError(f"seeds must hold real numbers, got dtype {arr.dtype}")
    if arr.ndim == 2:
        arr = arr[:, None, :]
    if arr.ndim != 3 or arr.shape[0] != batch or arr.shape[2] != chain.dof:
        raise InputError(f"seeds must have shape ({batch}, seeds, {chain.dof}) or ({batch}, {chain.dof}), got {np.shape(seeds)}")
    nan = np.isnan(arr)
    if np.isinf(arr).any() or (nan.any(axis=2) & ~nan.all(axis=2)).any():
        raise InputError("seeds must be finite, or all NaN for an absent seed")
    return wp.array(np.ascontiguousarray(arr, dtype=np.float32), dtype=wp.float32, device=chain.device), arr.shape[1]


def _check_problem(problem, batch: int, device) -> wp.array:
    """(batch,) int32 problem keys (default 0..batch-1): they key the random seed streams."""
    if problem is None:
        return wp.array(np.arange(batch, dtype=np.int32), dtype=wp.int32, device=device)
    arr = np.asarray(problem)
    if arr.dtype.kind not in "iu" or arr.shape != (batch,):
        raise InputError(f"problem must be ({batch},) integers, got dtype {arr.dtype} and shape {arr.shape}")
    if batch and (arr.min() < 0 or arr.max() >= 2**31):
        raise InputError(f"problem keys must be in [0, 2**31), got values in [{arr.min()}, {arr.max()}]")
    return wp.array(arr.astype(np.int32), dtype=wp.int32, device=device)


def _prepare(chain: KinematicChain, name: str, poses, link, offset, seeds, config, device, problem):
    """The checked inputs shared by `solve_ik` (`name` "targets", (batch, 7)) and `solve_ik_path` ("paths", (batch, samples, 7)).

    Returns:
        config, chain (on `device`), IKChainData, poses and seeds (float32 on the device), given seed count,
        (batch,) int32 problem keys.
    """
    config = IKConfig() if config is None else config
    if not isinstance(config, IKConfig):
        raise InputError(f"config must be an IKConfig, got {type(config).__name__}")
    chain = chain.on(device)
    ik = _ik_chain_data(chain, link, offset)
    poses = _check_poses(name, poses, chain.device, samples=name == "paths")
    batch = poses.shape[0]
    seeds, given = _check_seeds(chain, seeds, batch)
    if given + config.seed_count == 0:
        raise InputError("no seeds: give seeds or set IKConfig.seed_count >= 1")
    return config, chain, ik, poses, seeds, given, _check_problem(problem, batch, chain.device)


@dataclass
class IKResult:
    """Output of `solve_ik` (Warp arrays on the solve's device; `numpy()` gives a dict of numpy arrays).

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

    def numpy(self) -> dict:
        return {k: (None if v is None else v.numpy()) for k, v in self.__dict__.items()}


@dataclass
class IKPathResult:
    """Output of `solve_ik_path`.

    Attributes:
        q: (batch, samples, dof) solution per sample, rad or m.
        success: (batch, samples) bool, sample within tolerance.
        pos_err: (batch, samples) m.
        rot_err: (batch, samples) rad.
        iters: (batch, samples) int32 LM iterations.
        jump: (batch, samples) max-abs joint change from the previous sample (0 at sample 0), rad or m.
        max_jump: (batch,) numpy, largest jump along the path.
        within_limits: (batch,) numpy bool: every sample, hence (box limits are convex) every joint-space
            linear interpolation between successive samples, is within the joint limits.
        path_success: (batch,) numpy bool: all samples succeed, max_jump <= config.max_jump, within_limits.
        cond, manipulability: (batch, samples) or None without `conditioning`.
    """

    q: wp.array
    success: wp.array
    pos_err: wp.array
    rot_err: wp.array
    iters: wp.array
    jump: wp.array
    max_jump: np.ndarray
    within_limits: np.ndarray
    path_success: np.ndarray
    cond: wp.array | None = None
    manipulability: wp.array | None = None

    def numpy(self) -> dict:
        return {k: (v.numpy() if isinstance(v, wp.array) else v) for k, v in self.__dict__.items()}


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
    device=None,
    threads: int | None = None,
) -> IKResult:
    """Batched multi-seed IK for poses of a point on a link.

    Seeds are tried in order (given ones, then `config.seed_count` generated ones: mid-range first),
    each for up to `config.max_iters` LM iterations, and a problem stops at its first converged seed.

    Args:
        chain: the kinematic chain.
        targets: (batch, 7) target poses [x, y, z, qx, qy, qz, qw] in the world frame, m; unit quaternions.
        link: link name or index carrying the point.
        offset: (3,) point in the link frame, m (e.g. the TCP).
        seeds: optional (batch, seeds, dof) or (batch, dof) initial joint positions, clamped into the limits;
            an all-NaN seed is absent.
        config: `IKConfig` (default `IKConfig()`).
        conditioning: also return the Jacobian condition number and manipulability at each solution.
        problem: optional (batch,) int keys in [0, 2**31) of the generated seed streams (default the row
            index); give a stable id (e.g. a candidate id) so that results do not depend on batch order.
        device: Warp device (default: the chain's).
        threads: CPU threads (default: all cores).

    Returns:
        `IKResult`.
    """
    config, chain, ik, targets, seeds, given, problem = _prepare(chain, "targets", targets, link, offset, seeds, config, device, problem)
    batch = targets.shape[0]
    dev = chain.device
    res = IKResult(
        q=wp.empty((batch, chain.dof), dtype=float, device=dev),
        success=wp.empty(batch, dtype=wp.bool, device=dev),
        pos_err=wp.empty(batch, dtype=float, device=dev),
        rot_err=wp.empty(batch, dtype=float, device=dev),
        iters=wp.empty(batch, dtype=wp.int32, device=dev),
        seeds_tried=wp.empty(batch, dtype=wp.int32, device=dev),
        cond=wp.empty(batch, dtype=float, device=dev),
        manipulability=wp.empty(batch, dtype=float, device=dev),
    )
    outs = [res.q, res.success, res.pos_err, res.rot_err, res.iters, res.seeds_tried, res.cond, res.manipulability]
    launch_batched(
        solve_ik_kernel,
        batch,
        params=[ik, _settings(config), given, int(conditioning)],
        batched=[targets, seeds, problem, *outs],
        device=dev,
        threads=threads, min_chunk=MIN_CHUNK_HEAVY)
    if not conditioning:
        res.cond = None
        res.manipulability = None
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
        paths: (batch, samples, 7) waypoint poses [x, y, z, qx, qy, qz, qw], m; already interpolated
            (pad short paths by repeating the final pose).
        link: link name or index carrying the point.
        offset: (3,) point in the link frame, m.
        seeds: optional (batch, seeds, dof) or (batch, dof) seeds for sample 0; an all-NaN seed is absent.
        config: `IKConfig`.
        conditioning: also return the condition number and manipulability per sample.
        stop_on_failure: stop tracking a path at its first failed sample (unsolved or a jump above
            `config.max_jump`); later samples repeat that solution with success False, errors +inf
            and 0 iterations. Much faster when only path success matters.
        problem: optional (batch,) int keys of the generated seed streams (see `solve_ik`).
        device: Warp device (default: the chain's).
        threads: CPU threads (default: all cores).

    Returns:
        `IKPathResult`.
    """
    config, chain, ik, paths, seeds, given, problem = _prepare(chain, "paths", paths, link, offset, seeds, config, device, problem)
    batch, samples = paths.shape[0], paths.shape[1]
    dev = chain.device
    shape = (batch, samples) if conditioning else (batch, 1)
    q = wp.empty((batch, samples, chain.dof), dtype=float, device=dev)
    success = wp.empty((batch, samples), dtype=wp.bool, device=dev)
    pos_err = wp.empty((batch, samples), dtype=float, device=dev)
    rot_err = wp.empty((batch, samples), dtype=float, device=dev)
    iters = wp.empty((batch, samples), dtype=wp.int32, device=dev)
    jump = wp.empty((batch, samples), dtype=float, device=dev)
    cond = wp.empty(shape, dtype=float, device=dev)
    manip = wp.empty(shape, dtype=float, device=dev)
    launch_batched(
        solve_ik_path_kernel, batch,
        params=[ik, _settings(config), given, int(config.track_iters), int(conditioning), int(stop_on_failure), float(config.max_jump)],
        batched=[paths, seeds, problem, q, success, pos_err, rot_err, iters, jump, cond, manip],
        device=dev, threads=threads, min_chunk=MIN_CHUNK_HEAVY)
    q_np = q.numpy()
    lo, hi = chain.q_lower, chain.q_upper
    within = np.all((q_np >= lo) & (q_np <= hi), axis=(1, 2))
    max_jump = jump.numpy().max(axis=1)
    ok = success.numpy().all(axis=1) & (max_jump <= config.max_jump) & within
    return IKPathResult(
        q=q, success=success, pos_err=pos_err, rot_err=rot_err, iters=iters, jump=jump,
        max_jump=max_jump, within_limits=within, path_success=ok,
        cond=cond if conditioning else None, manipulability=manip if conditioning else None,
    )


def eval_conditioning(chain: KinematicChain, q, *, link, offset=(0.0, 0.0, 0.0), device=None, threads: int | None = None):
    """Jacobian condition number and Yoshikawa manipulability of a tool point at joint configurations.

    Args:
        chain: the kinematic chain.
        q: (batch, dof) joint positions, rad or m, finite.
        link: link name or index carrying the point.
        offset: (3,) point in the link frame, m.
        device: Warp device (default: the chain's).
        threads: CPU threads (default: all cores).

    Returns:
        (cond, manipulability): (batch,) numpy float32 each; cond is inf at a singularity.
    """
    chain = chain.on(device)
    ik = _ik_chain_data(chain, link, offset)
    q = chain.check_q("q", q)
    batch = q.shape[0]
    cond = wp.empty(batch, dtype=float, device=chain.device)
    manip = wp.empty(batch, dtype=float, device=chain.device)
    launch_batched(eval_conditioning_kernel, batch, params=[ik], batched=[q, cond, manip], device=chain.device,
                   threads=threads, min_chunk=MIN_CHUNK_HEAVY)
    return cond.numpy(), manip.numpy()
