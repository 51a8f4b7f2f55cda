"""Path-aware IK and collision labels of grasp–place candidates (paper, "Labels"), plus diagnostics.

For each candidate (ᵂT_Oi, ᴼT_G, ᵂT_Of) on the template P(i)→G(i)→L(i)→L(f)→P(f)→G(f):

The paper's flags (place sweep S = P(f)→G(f)):
    ik             IK solutions exist at every sample of S on one branch (no joint jump above
                   `max_joint_jump`, every sample within the joint limits, so every joint-space
                   interpolation between successive samples is too). Taken from the full-template
                   branch where that solved S, else solved at G(f) from seeds and tracked back to
                   P(f): a continuous branch exists in one direction iff in the other.
    pt_collision   a collision somewhere along S on that branch.
    col_collision  a collision at G(f); True when G(f) has no IK solution at all.
Targets (DESIGN.md polarity, 1 = feasible):
    y_ik  = ik
    y_col = not ((ik and pt_collision) or (not ik and col_collision))   (1 = collision-free)
Extended diagnostics (beyond the paper, whose failure analysis says the transit has no IK label):
    ik_full, ik_<segment>   path-wise IK over the full template on one fixed branch (pick side solved
                            from seeds at P(i), then warm-started sample to sample), per segment.
    collision_full          a collision along L(i)→L(f)→P(f)→G(f) on that branch (samples before the
                            first IK failure).
    fail_segment, fail_reason   the first failing segment along the full template and why.
    min_clearance           smallest signed distance (m) to the scene along L(i)→L(f)→P(f)→G(f), of
                            the robot and of the held object (except on P(f)→G(f), where it slides
                            onto its support), saturated at `clearance_cutoff`; NaN where the branch
                            never got there. Self and robot ↔ object contacts count as hits only.
    pos_err, rot_err        largest IK residuals along the full template, up to its first failure (m, rad).
    max_joint_jump          largest joint change between successive samples (rad).
    cond_max, cond_G_f      Jacobian condition number: largest at the template waypoints, and at G(f).

Allowed contacts: the hand and fingers touch the held cuboid; the resting object is touched only by
the gripper at G(i); the held object may sink `support_tol` into its support at G(i) and all along
the final approach P(f)→G(f), where it slides in at its resting height (on a zero-gap pedestal grid
its bottom face touches the neighbouring pedestal tops) and is released.

Pick-side work (P(i), G(i), L(i)) is done once per pick and reused by all its pairs.
"""

import math
import time
from dataclasses import dataclass, field

import numpy as np

from warp_kernels.ik import IKConfig, eval_conditioning, solve_ik_path
from warp_kernels.sweep import HIT_OBJECT_ENV, HIT_ROBOT_ENV, HIT_ROBOT_OBJECT, HIT_SELF, OBJECT_FIXED, OBJECT_HELD

from .collision import DEFAULT_MARGIN, DEFAULT_SUPPORT_TOL, CollisionChecker
from ._fields import integer, number
from .errors import ConfigError, InputError
from .robot import Robot, load_robot
from .template import SEGMENTS, TemplateConfig, template_path

__all__ = ["LabelConfig", "LabelContext", "make_label_context", "label_shard", "FAIL_REASONS"]

FAIL_REASONS = ("none", "ik", "jump", "robot_env", "object_env", "self", "robot_object")
"""Values of `fail_reason`: the first failure along the full template."""
_HIT_REASON = {HIT_ROBOT_ENV: 3, HIT_OBJECT_ENV: 4, HIT_SELF: 5, HIT_ROBOT_OBJECT: 6}
_APPROACH_I, _APPROACH_F = 0, 4  # indices into SEGMENTS
_CONTACT_ONLY = 1e-4  # m: self and robot ↔ object distances saturate just above the clearance (hits only)


@dataclass(kw_only=True, frozen=True)
class LabelConfig:
    """Settings of the geometric labels."""

    margin: float = DEFAULT_MARGIN
    """Outward error of the robot's sphere cover (m), in [0, 0.05]: spheres are that much conservative."""
    clearance: float = 0.0
    """Extra distance (m) below which robot/object ↔ environment counts as a collision, in [0, 0.1]."""
    support_tol: float = DEFAULT_SUPPORT_TOL
    """Allowed object ↔ support penetration (m) where the object rests or slides on it, in [0, 0.01]."""
    finger_opening: float = 0.08
    """Finger distance (m) while approaching and carrying, in (0, 0.08]."""
    ik_seeds: int = 16
    """IK seeds per fresh solve (at P(i) and at G(f)), in [1, 1024]. 16 solve 99.9 % of random reachable
    targets (32: 99.99 %) at half the cost on unreachable ones, which try every seed."""
    ik_rng_seed: int = 0
    """Seed of the IK seed generator, in [0, 2**31)."""
    max_joint_jump: float = 0.5
    """Largest joint change between successive samples on one branch (rad), in (0, π]."""
    clearance_cutoff: float = 0.05
    """Distances saturate here (m), in (clearance, 0.2]: `min_clearance` reads at most this; smaller is faster."""

    def __post_init__(self):
        for name, lo, hi, open_lo in (
            ("margin", 0.0, 0.05, False),
            ("clearance", 0.0, 0.1, False),
            ("support_tol", 0.0, 0.01, False),
            ("finger_opening", 0.0, 0.08, True),
            ("clearance_cutoff", 1e-3, 0.2, False),
        ):
            object.__setattr__(self, name, number(f"labels.{name}", getattr(self, name), lo, hi, "m", open_lo=open_lo))
        jump = number("labels.max_joint_jump", self.max_joint_jump, 0.0, math.pi + 1e-12, open_lo=True, text="(0, π] rad")
        object.__setattr__(self, "max_joint_jump", jump)
        for name, lo, hi in (("ik_seeds", 1, 1024), ("ik_rng_seed", 0, 2**31 - 1)):
            object.__setattr__(self, name, integer(f"labels.{name}", getattr(self, name), lo, hi))
        if self.clearance_cutoff <= self.clearance:
            raise ConfigError(f"labels.clearance_cutoff must be > labels.clearance ({self.clearance} m), got {self.clearance_cutoff}")


@dataclass
class LabelContext:
    """What a worker builds once: the robot, its collision model, the template and IK settings.

    `timings` accumulates seconds per stage ("template", "ik", "collision") over `label_shard` calls.
    """

    robot: Robot
    checker: CollisionChecker
    template: TemplateConfig
    labels: LabelConfig
    ik_fresh: IKConfig  # multi-seed solves
    ik_track: IKConfig  # warm-started continuation from a given seed only
    timings: dict = field(default_factory=lambda: {"template": 0.0, "ik": 0.0, "collision": 0.0})

    @property
    def chain(self):
        return self.checker.chain


def make_label_context(scene, *, template: TemplateConfig, labels: LabelConfig, device="cpu", robot: Robot | None = None) -> LabelContext:
    """Build the per-worker label context for `scene` (a `wgp.scene.Scene`) on a Warp device."""
    robot = load_robot() if robot is None else robot
    checker = CollisionChecker(robot, scene, margin=labels.margin, finger_opening=labels.finger_opening,
                               clearance=labels.clearance, device=device)
    common = dict(max_jump=labels.max_joint_jump, rng_seed=labels.ik_rng_seed)
    return LabelContext(
        robot=robot,
        checker=checker,
        template=template,
        labels=labels,
        ik_fresh=IKConfig(seed_count=labels.ik_seeds, **common),
        ik_track=IKConfig(seed_count=0, **common),
    )


def _track(ctx: LabelContext, samples: np.ndarray, seeds, config: IKConfig) -> dict:
    """Path-track IK along (batch, S, 7) samples, stopping each path at its first failure."""
    t0 = time.perf_counter()
    res = solve_ik_path(ctx.chain, samples, link=ctx.robot.tool_link, offset=ctx.robot.tcp_offset, seeds=seeds,
                        config=config, stop_on_failure=True)
    out = res.numpy()
    ctx.timings["ik"] += time.perf_counter() - t0
    out["bad"] = ~out["success"] | (out["jump"] > config.max_jump)
    return out


def _conditioning(ctx: LabelContext, q: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Condition numbers of the tool Jacobian at configurations q (..., dof); NaN where `ok` is False."""
    t0 = time.perf_counter()
    cond, _ = eval_conditioning(ctx.chain, q.reshape(-1, q.shape[-1]), link=ctx.robot.tool_link, offset=ctx.robot.tcp_offset)
    ctx.timings["ik"] += time.perf_counter() - t0
    return np.where(ok, cond.reshape(q.shape[:-1]), np.nan)


def _waypoint_samples(segment: np.ndarray) -> np.ndarray:
    """(batch, K) sample index of each waypoint of a path: each segment's first sample, then the last sample."""
    first = [np.argmax(segment == k, axis=1) for k in np.unique(segment)]
    return np.stack([*first, np.full(len(segment), segment.shape[1] - 1)], axis=1)


def _sweep(ctx: LabelContext, q, segment, T_O_G, object_mode, T_W_O, object_tol, sample_count):
    """Collision sweep of joint paths, checking the first `sample_count` samples of each."""
    t0 = time.perf_counter()
    res = ctx.checker.sweep(q, segment=segment, T_O_G=T_O_G, object_mode=object_mode, T_W_O=T_W_O, object_tol=object_tol,
                            cutoff=ctx.labels.clearance_cutoff, contact_cutoff=ctx.labels.clearance + _CONTACT_ONLY,
                            sample_count=sample_count)
    ctx.timings["collision"] += time.perf_counter() - t0
    return res


def _first_true(mask: np.ndarray) -> np.ndarray:
    """(batch,) index of the first True per row, or the row length where none."""
    return np.where(mask.any(axis=1), np.argmax(mask, axis=1), mask.shape[1])


def _before_first(mask: np.ndarray) -> np.ndarray:
    """(batch, samples) True before the first True of each row of `mask`."""
    return np.arange(mask.shape[1])[None, :] < _first_true(mask)[:, None]


def _nanmax(values: np.ndarray) -> np.ndarray:
    """(batch,) row maximum ignoring NaN and +inf (samples skipped after a failure); NaN if nothing is left."""
    filled = np.where(np.isnan(values) | np.isposinf(values), -np.inf, values).max(axis=1)
    return np.where(np.isneginf(filled), np.nan, filled)


def _check_inputs(picks: dict, pairs: dict):
    for table, cols in ((picks, ("T_W_Oi", "T_O_G")), (pairs, ("pick_row", "T_W_Of"))):
        for c in cols:
            if c not in table:
                raise InputError(f"label_shard needs column {c!r}; got {sorted(table)}")
    rows = np.asarray(pairs["pick_row"])
    n = len(picks["T_W_Oi"])
    if rows.size and (rows.min() < 0 or rows.max() >= n):
        raise InputError(f"pairs.pick_row must index the {n} picks, got values in [{rows.min()}, {rows.max()}]")


def _place_flags(ctx: LabelContext, T_W_Of, T_O_G, coll, ik_c: dict, col_c) -> dict:
    """ik, pt_collision and col_collision of the place sweep P(f) -> G(f), per pair.

    Where the full branch solved its whole L(i) -> ... -> G(f) path, its P(f) -> G(f) samples (the same
    samples as the place sweep's) are a valid branch, reused as they are. The other pairs are solved
    afresh at G(f) from seeds (the first: the full branch's last configuration) and tracked back to
    P(f): a continuous branch exists in one direction iff it exists in the other.
    """
    in_place = coll.segment == _APPROACH_F  # padding repeats G(f) and stays in this segment
    hit_c = col_c.hit_kind != 0
    out = {
        "ik": ik_c["path_success"].copy(),
        "pt_collision": (hit_c & in_place).any(axis=1),
        "col_collision": hit_c[:, -1].copy(),
        "pos_err": _nanmax(np.where(in_place, ik_c["pos_err"], np.nan)),
        "rot_err": _nanmax(np.where(in_place, ik_c["rot_err"], np.nan)),
        "q_G_f": ik_c["q"][:, -1].copy(),
        "ok_G_f": ik_c["success"][:, -1].copy(),
    }
    fresh = np.flatnonzero(~ik_c["path_success"])
    if fresh.size == 0:
        return out
    t0 = time.perf_counter()
    place = template_path(None, T_W_Of[fresh], T_O_G[fresh], ctx.template, "place")
    ctx.timings["template"] += time.perf_counter() - t0
    rev = np.ascontiguousarray(place.samples[:, ::-1])  # sample 0 = G(f); padding (copies of G(f)) now leads
    res = _track(ctx, rev, ik_c["q"][fresh, -1], ctx.ik_fresh)
    sw = _sweep(ctx, res["q"], place.segment[:, ::-1], T_O_G[fresh], OBJECT_HELD, None,
                np.full(rev.shape[:2], ctx.labels.support_tol, np.float32), np.maximum(_first_true(res["bad"]), 1))
    hit = sw.hit_kind != 0
    out["ik"][fresh] = res["path_success"]
    out["pt_collision"][fresh] = (hit & _before_first(res["bad"])).any(axis=1)
    out["col_collision"][fresh] = ~res["success"][:, 0] | hit[:, 0]
    out["pos_err"][fresh] = _nanmax(res["pos_err"])
    out["rot_err"][fresh] = _nanmax(res["rot_err"])
    out["q_G_f"][fresh] = res["q"][:, 0]
    out["ok_G_f"][fresh] = res["success"][:, 0]
    return out


def label_shard(ctx: LabelContext, picks: dict, pairs: dict) -> dict:
    """Labels and diagnostics of the pairs of one shard.

    Args:
        ctx: from `make_label_context`.
        picks: pick episodes: "T_W_Oi" (n, 7) object pose, "T_O_G" (n, 7) grasp in the object frame.
        pairs: "pick_row" (m,) int index into picks, "T_W_Of" (m, 7) target object pose.

    Returns:
        dict of (m,) numpy columns: the flags, targets and diagnostics of the module docstring.
    """
    _check_inputs(picks, pairs)
    tcfg, lcfg = ctx.template, ctx.labels
    r = np.asarray(pairs["pick_row"], dtype=np.int64)
    T_W_Oi, T_O_G = np.asarray(picks["T_W_Oi"]), np.asarray(picks["T_O_G"])
    T_W_Of = np.asarray(pairs["T_W_Of"])
    m = len(r)

    # Pick side, once per pick: P(i) -> G(i) -> L(i), seeded at P(i).
    t0 = time.perf_counter()
    pick = template_path(T_W_Oi, None, T_O_G, tcfg, "pick")
    ctx.timings["template"] += time.perf_counter() - t0
    ik_p = _track(ctx, pick.samples, None, ctx.ik_fresh)
    mode_p = np.where(pick.segment == _APPROACH_I, OBJECT_FIXED, OBJECT_HELD).astype(np.int32)
    tol_p = np.zeros(pick.samples.shape[:2], np.float32)
    tol_p[np.arange(len(tol_p)), np.argmax(mode_p == OBJECT_HELD, axis=1)] = lcfg.support_tol  # G(i): still on its support
    first_bad_p = _first_true(ik_p["bad"])
    col_p = _sweep(ctx, ik_p["q"], pick.segment, T_O_G, mode_p, T_W_Oi, tol_p, np.minimum(pick.counts, first_bad_p))

    # Place side on the same branch: L(i) -> L(f) -> P(f) -> G(f), warm-started from q(L(i)).
    t0 = time.perf_counter()
    coll = template_path(T_W_Oi[r], T_W_Of, T_O_G[r], tcfg, "collision")
    ctx.timings["template"] += time.perf_counter() - t0
    ik_c = _track(ctx, coll.samples, ik_p["q"][r, -1], ctx.ik_track)
    tol_c = np.where(coll.segment == _APPROACH_F, lcfg.support_tol, 0.0).astype(np.float32)
    # only the samples the branch reached: up to its first IK failure
    col_c = _sweep(ctx, ik_c["q"], coll.segment, T_O_G[r], OBJECT_HELD, None, tol_c,
                   np.minimum(coll.counts, _first_true(ik_c["bad"])))

    # The paper's flags and targets, on the place sweep P(f) -> G(f).
    place = _place_flags(ctx, T_W_Of, T_O_G[r], coll, ik_c, col_c)
    ik, pt_collision, col_collision = place["ik"], place["pt_collision"], place["col_collision"]
    y_col = ~((ik & pt_collision) | (~ik & col_collision))

    # Full template on one branch: the pick samples (gathered per pair), then the place-side samples.
    n_pick = pick.samples.shape[1]
    bad = np.concatenate([ik_p["bad"][r], ik_c["bad"]], axis=1)
    unsolved = np.concatenate([~ik_p["success"][r], ~ik_c["success"]], axis=1)
    hit = np.concatenate([col_p.hit_kind[r], col_c.hit_kind], axis=1)
    segment = np.concatenate([pick.segment[r], coll.segment], axis=1)
    S = bad.shape[1]
    before_ik = _before_first(bad)
    first_ik, first_hit = _first_true(bad), _first_true((hit != 0) & before_ik)
    first = np.minimum(first_ik, first_hit)
    failed = first < S
    rows, at = np.arange(m), np.minimum(first, S - 1)
    reason = np.zeros(m, np.int8)
    by_ik = failed & (first_ik <= first_hit)
    reason[by_ik] = np.where(unsolved[rows, at][by_ik], 1, 2)
    by_hit = failed & ~by_ik
    reason[by_hit] = [_HIT_REASON[int(k)] for k in hit[rows, at][by_hit]]
    d_obj = np.where(tol_c > 0, np.inf, col_c.d_object_env)  # not where it slides onto its support on purpose
    d_c = np.minimum(col_c.d_env, d_obj)
    clear_c = np.where(before_ik[:, n_pick:], d_c, np.inf).min(axis=1)

    # Jacobian conditioning at the six waypoints of the full branch, where IK solved them.
    wp_p, wp_c = _waypoint_samples(pick.segment), _waypoint_samples(coll.segment)[:, 1:]  # L(i) starts both
    q_wp = np.concatenate([ik_p["q"][r[:, None], wp_p[r]], ik_c["q"][rows[:, None], wp_c]], axis=1)
    ok_wp = np.concatenate([ik_p["success"][r[:, None], wp_p[r]], ik_c["success"][rows[:, None], wp_c]], axis=1)
    cond_wp = _conditioning(ctx, q_wp, ok_wp)
    cond_G_f = _conditioning(ctx, place["q_G_f"], place["ok_G_f"])

    out = {
        "ik": ik,
        "pt_collision": pt_collision,
        "col_collision": col_collision,
        "y_ik": ik.astype(np.int8),
        "y_col": y_col.astype(np.int8),
        "ik_full": ~bad.any(axis=1),
        "collision_full": ((col_c.hit_kind != 0) & before_ik[:, n_pick:]).any(axis=1),
        "fail_segment": np.where(failed, segment[rows, at], -1).astype(np.int8),
        "fail_reason": reason,
        "min_clearance": np.where(np.isfinite(clear_c), clear_c, np.nan).astype(np.float32),
        "pos_err": _nanmax(np.concatenate([ik_p["pos_err"][r], ik_c["pos_err"]], axis=1)).astype(np.float32),
        "rot_err": _nanmax(np.concatenate([ik_p["rot_err"][r], ik_c["rot_err"]], axis=1)).astype(np.float32),
        "place_pos_err": place["pos_err"].astype(np.float32),
        "place_rot_err": place["rot_err"].astype(np.float32),
        "max_joint_jump": np.maximum(ik_p["max_jump"][r], ik_c["max_jump"]).astype(np.float32),
        "cond_max": _nanmax(cond_wp).astype(np.float32),
        "cond_G_f": cond_G_f.astype(np.float32),
    }
    for k, seg in enumerate(SEGMENTS):
        out[f"ik_{seg.name}"] = ~(bad & (segment == k)).any(axis=1)
    return out
