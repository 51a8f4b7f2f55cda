"""The Levenberg-Marquardt optimiser of the IK kernels, its options (`IKConfig`) and their kernel struct (`IKSettings`).

Each problem runs damped least squares with adaptive (LM) damping: the step solves the 6x6 system
(J W J^T + lambda I) y = W e, dq = J^T W y by `cholesky6_solve`, joints are clamped into their
limits after every step, a step that does not lower the weighted error is rejected and raises
lambda. A problem stops as soon as it is within tolerance; seeds (given ones first, then the
mid-range configuration, then random or deterministic ones) are tried one after another and only
while the problem is unsolved.

Building blocks (`@wp.func`): `ik_lm_solve` (one start), `ik_multi_seed_solve` (seeds in turn). Pass
them `ik_chain_data(...)` and `IKConfig(...).settings()`.
"""

import dataclasses
import enum
import math

import numpy as np
import warp as wp

from ._validate import InputError, check_scalar
from .ik_math import IKChainData, cholesky6_solve, ik_tip_fk_jacobian, mat_J, pose_error, vec_q

__all__ = [
    "IK_SEED_RANDOM",
    "IK_SEED_DETERMINISTIC",
    "IK_SELECT_FIRST",
    "IK_SELECT_NEAREST",
    "IKSeedMode",
    "IKSelect",
    "IKConfig",
    "IKSettings",
    "ik_lm_solve",
    "ik_multi_seed_solve",
]

wp.set_module_options({"enable_backward": False})

IK_SEED_RANDOM = wp.constant(0)  # IKSettings.seed_mode of IKSeedMode.RANDOM
IK_SEED_DETERMINISTIC = wp.constant(1)  # IKSettings.seed_mode of IKSeedMode.DETERMINISTIC
IK_SELECT_FIRST = wp.constant(0)  # IKSettings.select of IKSelect.FIRST
IK_SELECT_NEAREST = wp.constant(1)  # IKSettings.select of IKSelect.NEAREST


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


_MODE_CODES = {
    IKSeedMode.RANDOM: IK_SEED_RANDOM,
    IKSeedMode.DETERMINISTIC: IK_SEED_DETERMINISTIC,
    IKSelect.FIRST: IK_SELECT_FIRST,
    IKSelect.NEAREST: IK_SELECT_NEAREST,
}


@wp.struct
class IKSettings:
    """The options of the LM kernels: the fields of `IKConfig`, same names (build with `IKConfig.settings()`)."""

    pos_tol: float  # m
    rot_tol: float  # rad
    max_iters: int
    seed_count: int
    seed_offset: int
    select: int  # IK_SELECT_FIRST / IK_SELECT_NEAREST
    seed_mode: int  # IK_SEED_RANDOM / IK_SEED_DETERMINISTIC
    rng_seed: int
    rot_weight: float  # m/rad
    damping: float  # m^2
    damping_min: float  # m^2
    damping_max: float  # m^2
    damping_up: float
    damping_down: float
    max_jump: float  # rad or m
    track_iters: int
    track_damping: float  # m^2
    active_set: wp.bool
    seed_spread: float


@dataclasses.dataclass(frozen=True, kw_only=True)
class IKConfig:
    """Options of `solve_ik` and `solve_ik_path`, validated on construction (frozen: change with `dataclasses.replace`).

    Attributes:
        pos_tol: position tolerance, m; a problem is solved when both tolerances hold.
        rot_tol: orientation tolerance, rad.
        max_iters: LM iterations per seed.
        seed_count: seeds generated per problem, tried after any given seeds while unsolved; generated
            seed 0 is the mid-range configuration. 0 uses only the given seeds.
        seed_offset: index of the first generated seed, >= 0: a call with `seed_offset = k * seed_count`
            tries the k-th block of distinct starts (0 starts with the mid-range configuration).
        select: `IKSelect` (or its string): FIRST keeps the first seed that converges; NEAREST keeps, when
            given seed 0 does not converge, the converged solution of all seeds nearest (max-abs joint
            change) to given seed 0, the previous configuration of a chain.
        seed_mode: `IKSeedMode` (or its string) for the generated seeds after the first.
        rng_seed: seed of the random seed generator, in [0, 2**31).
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
    select: IKSelect | str = IKSelect.FIRST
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
        def fix(name, value):
            object.__setattr__(self, name, value)

        for name, cls in (("seed_mode", IKSeedMode), ("select", IKSelect)):
            try:
                fix(name, cls(getattr(self, name)))
            except ValueError:
                allowed = ", ".join(m.value for m in cls)
                raise InputError(f"IKConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}") from None
        units = {"pos_tol": "m", "rot_tol": "rad", "rot_weight": "m/rad", "max_jump": "rad or m"}
        for name in ("pos_tol", "rot_tol", "rot_weight", "damping", "damping_min", "damping_max", "max_jump", "track_damping"):
            fix(name, check_scalar(f"IKConfig.{name}", getattr(self, name), lo=0.0, lo_open=True, unit=units.get(name, "m^2")))
        fix("damping_up", check_scalar("IKConfig.damping_up", self.damping_up, lo=1.0, lo_open=True))
        fix("damping_down", check_scalar("IKConfig.damping_down", self.damping_down, lo=0.0, hi=1.0, lo_open=True))
        fix("seed_spread", check_scalar("IKConfig.seed_spread", self.seed_spread, lo=0.0, hi=1.0, lo_open=True))
        if self.damping_down == 1.0:
            raise InputError("IKConfig.damping_down must be a number in (0, 1), got 1.0")
        for name, lo, hi in (("max_iters", 1, None), ("seed_count", 0, None), ("seed_offset", 0, None),
                             ("track_iters", 1, None), ("rng_seed", 0, 2**31 - 1)):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < lo or (hi is not None and v > hi):
                allowed = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"
                raise InputError(f"IKConfig.{name} must be {allowed}, got {v!r}")
            fix(name, int(v))
        if not isinstance(self.active_set, (bool, np.bool_)):
            raise InputError(f"IKConfig.active_set must be True or False, got {self.active_set!r}")
        fix("active_set", bool(self.active_set))
        if not self.damping_min <= self.damping <= self.damping_max:
            raise InputError(f"IKConfig.damping must be in [damping_min, damping_max] = [{self.damping_min!r}, {self.damping_max!r}], "
                             f"got {self.damping!r}")
        if not self.damping_min <= self.track_damping <= self.damping:
            raise InputError(f"IKConfig.track_damping must be in [damping_min, damping] = [{self.damping_min!r}, {self.damping!r}], "
                             f"got {self.track_damping!r}")

    def settings(self) -> IKSettings:
        """The `IKSettings` kernel struct of these options (the one place the struct is filled)."""
        s = IKSettings()
        for name in IKSettings.vars:
            value = getattr(self, name)
            setattr(s, name, _MODE_CODES[value] if isinstance(value, enum.Enum) else value)
        return s


# ----------------------------------------------------------------------------------------------- kernels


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
        if any_hit != 0 and s.active_set:
            y = cholesky6_solve(A, e_rest)
        for k in range(ik.count):
            if hit[k] == 0.0 or not s.active_set:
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

    Args:
        p_target: (3,) target position of the tool point, m, world frame.
        r_target: unit target orientation.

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
    if s.seed_mode == IK_SEED_RANDOM:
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
    nearest = s.select == IK_SELECT_NEAREST and given > 0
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
