"""Path-aware IK and collision labels of grasp–place candidates, both of the paper's definitions, plus diagnostics.

For each candidate (ᵂT_Oi, ᴼT_G, ᵂT_Of) on the template P(i)→G(i)→L(i)→L(f)→P(f)→G(f):

The paper's "Labels" section (raw flags, place sweep S = P(f)→G(f) sampled in Cartesian space):
    ik             some in-limit continuous IK branch solves every sample of S (no joint jump above
                   `max_joint_jump`; all samples within the limits, so every joint-space interpolation
                   between successive samples is too). Searched over branches: the full-template branch
                   where it solved S, else S is tracked back from G(f) from `ik_starts` distinct starts
                   (the first: the chain's G(f) solution, else its last solved waypoint), extra starts
                   only for rows still failing; where no start solves G(f), one start at P(f) tracked
                   forward.
    pt_collision   a collision along S on that branch; null where ik = 0 (no branch to check).
    col_collision  a collision at G(f) (on that branch, else on the first IK solution found at G(f));
                   null where G(f) has no IK solution: unknown, not a collision.
    y_ik  = ik
    y_col = not ((ik and pt_collision) or (not ik and col_collision)); -1 where that is unknown.
The paper's "Ground Truth Labels" section (one fixed branch, chained over the six waypoints):
    q_waypoints    the chain: P(i) = the converged solution of `chain_seeds` starts nearest (max-abs joint
                   change) the mid-range configuration, which is tried first; each later waypoint warm-started
                   from the previous solution, falling back to the converged solution of `chain_seeds` starts
                   nearest to it; NaN where unsolved.
    y_ik_gt        IK solutions at all six waypoints (joint-space segments between in-limit solutions
                   are within the (convex, box) limits).
    y_col_gt       1 = the joint-space segments L(i)→L(f)→P(f)→G(f) of the chain, sampled at
                   `gt_joint_step`, are free of robot–self, robot–environment and object–environment
                   collisions; 0 = a collision on the part that exists; -1 = unknown (chain incomplete).
Extended diagnostics (the full template in Cartesian space on one branch, as before):
    ik_full, ik_<segment>, collision_full, fail_segment, fail_reason, min_clearance, pos_err, rot_err,
    max_joint_jump, cond_max, cond_G_f, place_pos_err, place_rot_err, ik_starts: see docs/dataset.md.

Collisions: the sphere cover is the broad phase; every sphere hit is confirmed on the links' convex
collision meshes (exact up to `narrow_tol`, `wgp.collision`).

Allowed contacts: the hand and fingers touch the held cuboid; the resting object is touched only by
the gripper at G(i); the held object may sink `support_tol` into its support at G(i) and all along
the final approach P(f)→G(f), where it slides in at its resting height (on a zero-gap pedestal grid
its bottom face touches the neighbouring pedestal tops) and is released.

Content-keyed: every random IK start is keyed by what the candidate is (`content_keys` of its poses), never
by a row id: the pick side by the pick episode (ᵂT_Oi, ᴼT_G), the place-side search by the place episode
(ᵂT_Of, ᴼT_G), the chain over L(i) → G(f) by the pair. The same candidate gets the same labels in any
dataset, shard or position, under any run seed and any pairing.
Pick-side work (P(i), G(i), L(i)) is done once per pick and reused by all its pairs. The place-side search past
start 0 (the later fresh starts at G(f), the forward start at P(f)) depends on the place episode alone: each worker
runs it once per episode and shares it with every pair that needs it, in any shard (`RobotContext.memo`).

Certified unreachable targets (`wgp.robot.ReachBound`: the wrist cannot get there within the joint limits)
get no IK solve that can only fail and whose result is not stored: no extra starts on a place sweep with such
a sample (its `ik_starts` counts them all, as the search would), no forward start at P(f), no chain waypoint
solve there. The labels are the same as without the certificate, byte for byte.
"""

import dataclasses
import enum
import inspect
import time

import numpy as np

from warp_kernels.ik import IKConfig, eval_conditioning, solve_ik
from warp_kernels.sweep import HIT_OBJECT_ENV, HIT_ROBOT_ENV, HIT_ROBOT_OBJECT, HIT_SELF, OBJECT_FIXED, OBJECT_HELD

from .collision import fit_link_spheres
from .context import (
    SALT_CHAIN,
    SALT_PICK,
    SALT_PLACE,
    LabelConfig,
    RobotContext,
    content_keys,
    ik_configs,
    make_robot_context,
    seed_keys,
    track_ik,
)
from .dataset import FAIL_REASONS, UNKNOWN
from .errors import InputError
from .template import SEGMENTS, template_path, template_waypoints

__all__ = ["LABELLER_VERSION", "make_label_context", "label_definition", "label_shard", "pick_side", "pick_feasible"]

LABELLER_VERSION = 4
"""Bumped whenever the label definition changes in a way no config field expresses; part of a run's identity."""
make_label_context = make_robot_context
"""The labeller's per-worker context (the `wgp.pipeline` labeller protocol): `wgp.context.make_robot_context`."""
_HIT_REASON = {hit: FAIL_REASONS.index(name) for hit, name in
               ((HIT_ROBOT_ENV, "robot_env"), (HIT_OBJECT_ENV, "object_env"), (HIT_SELF, "self"), (HIT_ROBOT_OBJECT, "robot_object"))}
_APPROACH_I, _APPROACH_F = 0, 4  # indices into SEGMENTS
_CONTACT_ONLY = 1e-4  # m: self and robot ↔ object distances saturate just above the clearance (hits only)


def label_definition(labels: LabelConfig) -> dict:
    """Everything the labels depend on beyond the config fields (library defaults included), as plain values.

    The pipeline stores it in the run's identity, so a changed default refuses to resume an old run.
    """
    def plain(v):
        return v.value if isinstance(v, enum.Enum) else v

    ik = {k: {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)} for k, v in ik_configs(labels).items()}
    fit = {k: v.default for k, v in inspect.signature(fit_link_spheres).parameters.items() if v.default is not v.empty}
    fit.update(margin=labels.margin, surface_spacing=labels.sphere_spacing)
    return {"labeller_version": LABELLER_VERSION, "ik": ik, "sphere_fit": fit}


def _solve(ctx: RobotContext, targets: np.ndarray, seeds, config: IKConfig, keys) -> dict:
    """Multi-start IK of (batch, 7) tool targets."""
    t0 = time.perf_counter()
    out = solve_ik(ctx.chain, targets, link=ctx.robot.tool_link, offset=ctx.robot.tcp_offset, seeds=seeds,
                   config=config, problem=keys).numpy()
    ctx.timings["ik"] += time.perf_counter() - t0
    return out


def _unreachable(ctx: RobotContext, targets: np.ndarray) -> np.ndarray:
    """(...) bool: tool targets (..., 7) that no IK solve can reach within the labeller's tolerances (`ctx.reach`)."""
    return ctx.reach.unreachable(targets, pos_tol=ctx.labels.ik_pos_tol, rot_tol=ctx.labels.ik_rot_tol)


def _conditioning(ctx: RobotContext, q: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Condition numbers of the tool Jacobian at configurations q (..., dof); NaN where `ok` is False."""
    t0 = time.perf_counter()
    q = np.where(ok[..., None], q, 0.0)
    cond = eval_conditioning(ctx.chain, q.reshape(-1, q.shape[-1]), link=ctx.robot.tool_link, offset=ctx.robot.tcp_offset).cond.numpy()
    ctx.timings["ik"] += time.perf_counter() - t0
    return np.where(ok, cond.reshape(q.shape[:-1]), np.nan)


def _waypoint_samples(segment: np.ndarray) -> np.ndarray:
    """(batch, K) sample index of each waypoint of a path: each segment's first sample, then the last sample."""
    first = [np.argmax(segment == k, axis=1) for k in np.unique(segment)]
    return np.stack([*first, np.full(len(segment), segment.shape[1] - 1)], axis=1)


def _sweep(ctx: RobotContext, q, segment, T_O_G, object_mode, T_W_O, object_tol, sample_count):
    """Collision sweep of joint paths, checking the first `sample_count` samples of each."""
    t0 = time.perf_counter()
    res = ctx.checker.sweep(q, segment=segment, T_O_G=T_O_G, object_mode=object_mode, T_W_O=T_W_O, object_tol=object_tol,
                            cutoff=ctx.labels.clearance_cutoff, contact_cutoff=ctx.labels.clearance + _CONTACT_ONLY,
                            sample_count=sample_count)
    ctx.timings["collision"] += time.perf_counter() - t0
    return res


def _path_hits(ctx: RobotContext, q: np.ndarray, row: np.ndarray, T_O_G: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """(batch,) True where a held-object path collides: its samples are the (N, dof) `q` with `row[k]` < batch.

    Args:
        q: (N, dof) joint positions of every sample to check, rad.
        row: (N,) path of each sample.
        T_O_G: (batch, 7) grasp of each path.
        tol: (N,) allowed object ↔ support penetration of each sample, m.

    One early-exit check per sample (`CollisionChecker.check`): only whether, not where or how far.
    """
    t0 = time.perf_counter()
    hit = np.zeros(len(T_O_G), bool)
    if len(q):
        h = ctx.checker.check(q, T_O_G=T_O_G[row], object_tol=tol)
        hit = np.bincount(row, weights=h, minlength=len(T_O_G)) > 0
    ctx.timings["collision"] += time.perf_counter() - t0
    return hit


def _masked_hits(ctx: RobotContext, q: np.ndarray, real: np.ndarray, T_O_G: np.ndarray, tol: float) -> np.ndarray:
    """`_path_hits` of padded paths (batch, S, dof) at their `real` (batch, S) samples, with one `tol` (m)."""
    rows, cols = np.nonzero(real)
    return _path_hits(ctx, q[rows, cols], rows, T_O_G, np.full(rows.size, tol, np.float32))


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
    for table, cols in ((picks, ("pick_id", "T_W_Oi", "T_O_G")), (pairs, ("candidate_id", "pick_row", "T_W_Of"))):
        for c in cols:
            if c not in table:
                raise InputError(f"label_shard needs column {c!r}; got {sorted(table)}")
    rows = np.asarray(pairs["pick_row"])
    n = len(picks["T_W_Oi"])
    if rows.size and (rows.min() < 0 or rows.max() >= n):
        raise InputError(f"pairs.pick_row must index the {n} picks, got values in [{rows.min()}, {rows.max()}]")


def _chain(ctx: RobotContext, targets: np.ndarray, q_prev: np.ndarray, keys: np.ndarray, salt: int) -> tuple:
    """Chain IK through waypoints (batch, K, 7) from q_prev (batch, dof), NaN where a row has no start.

    Each waypoint is warm-started from the previous solution (q_prev for the first); where that does not converge,
    the converged solution of `chain_seeds` starts nearest to the previous one is kept. A row stops at its first unsolved
    waypoint, or before a certified unreachable one (not solved: it would fail). Returns q (batch, K, dof)
    (NaN where unsolved) and ok (batch, K).
    """
    b, K = targets.shape[:2]
    q = np.full((b, K, q_prev.shape[1]), np.nan, np.float32)
    ok = np.zeros((b, K), bool)
    unreachable = _unreachable(ctx, targets)  # (b, K)
    for k in range(K):
        rows = np.flatnonzero(~np.isnan(q_prev[:, 0]) & ~unreachable[:, k])
        if rows.size == 0:
            break
        res = _solve(ctx, targets[rows, k], q_prev[rows], ctx.ik["chain"], seed_keys(keys[rows], salt + k))
        ok[rows, k] = res["success"]
        q[rows[res["success"]], k] = res["q"][res["success"]]
        q_prev = q[:, k]
    return q, ok


def _joint_segments(q_wp: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint-space linear interpolation through waypoints (batch, K, dof), NaN where unsolved.

    Each segment gets ceil(max-abs joint change / step) samples (>= 1), then each path its last
    waypoint; a path ends at the last waypoint of its leading run of solved ones. Returns the samples
    flat: q (N, dof) float32, row (N,) path and segment (N,) index 0..K-2 of each (a path's last
    waypoint belongs to its last segment).
    """
    b, K, dof = q_wp.shape
    solved = np.cumprod(~np.isnan(q_wp[..., 0]), axis=1).astype(bool)  # leading solved run
    reached = solved.sum(axis=1)  # waypoints on the path
    d = np.abs(np.diff(np.nan_to_num(q_wp), axis=1)).max(axis=2)  # (b, K-1)
    n = np.where(solved[:, 1:], np.maximum(np.ceil(d / step), 1), 0).astype(np.int64).reshape(-1)
    seg_row, seg_k = np.divmod(np.arange(b * (K - 1)), K - 1)
    row, k = np.repeat(seg_row, n), np.repeat(seg_k, n)
    first = np.cumsum(n) - n
    t = ((np.arange(row.size) - np.repeat(first, n)) / np.repeat(np.maximum(n, 1), n))[:, None]
    q = q_wp[row, k] + t * (q_wp[row, k + 1] - q_wp[row, k])
    end = np.flatnonzero(reached > 0)
    q = np.concatenate([q, q_wp[end, reached[end] - 1]])
    return (q.astype(np.float32), np.concatenate([row, end]),
            np.concatenate([k, np.maximum(reached[end] - 2, 0)]))


def _take_branches(ctx: RobotContext, out: dict, rows: np.ndarray, res: dict, at_G: int, real: np.ndarray, T_O_G) -> np.ndarray:
    """Record the place-sweep branches that `res` (tracked paths of `rows`) solved; returns that (len(rows),) mask.

    Sets ik, the G(f) configuration (path sample `at_G`), the residuals and pt_collision (at the `real`
    (len(rows), S) samples) of the solved rows.
    """
    solved = res["path_success"]
    done = rows[solved]
    out["ik"][done] = True
    out["q_G_f"][done] = res["q"][solved, at_G]
    out["pos_err"][done] = _nanmax(res["pos_err"][solved])
    out["rot_err"][done] = _nanmax(res["rot_err"][solved])
    if done.size:
        out["pt_collision"][done] = _masked_hits(ctx, res["q"][solved], real[solved], T_O_G[done], ctx.labels.support_tol)
    return solved


def _place_flags(ctx: RobotContext, keys, T_W_Of, T_O_G, coll, ik_c: dict, col_c, q_wp) -> dict:
    """The raw flags of the place sweep S = P(f) -> G(f), per pair (see the module docstring).

    `keys` (m,) are the place episodes' content keys. Start 0 at G(f) is the pair's own (seeded by its chain);
    the later starts and the forward start at P(f) depend on the place episode alone, so each is searched once
    per episode per worker (`ctx.memo`) and shared by every pair that needs it.
    """
    lcfg = ctx.labels
    in_place = coll.segment == _APPROACH_F  # padding repeats G(f) and stays in this segment
    hit_c = col_c.hit_kind != 0
    m = len(keys)
    reused = ik_c["path_success"].copy()  # the full branch solved all of L(i) -> ... -> G(f), S included
    last = coll.counts - 1
    out = {
        "ik": reused.copy(),
        "pt_collision": np.where(reused, (hit_c & in_place).any(axis=1), False),
        "col_collision": np.where(reused, hit_c[np.arange(m), last], False),
        "col_known": reused.copy(),
        "pos_err": np.where(reused, _nanmax(np.where(in_place, ik_c["pos_err"], np.nan)), np.nan),
        "rot_err": np.where(reused, _nanmax(np.where(in_place, ik_c["rot_err"], np.nan)), np.nan),
        "q_G_f": ik_c["q"][np.arange(m), last].copy(),
        "starts": np.zeros(m, np.int8),
    }
    todo = np.flatnonzero(~reused)
    if todo.size == 0:
        return out
    t0 = time.perf_counter()
    place = template_path(None, T_W_Of[todo], T_O_G[todo], ctx.template, "place")
    ctx.timings["template"] += time.perf_counter() - t0
    rev = np.ascontiguousarray(place.samples[:, ::-1])  # sample 0 = G(f); padding (copies of G(f)) now leads
    hopeless = _unreachable(ctx, place.samples).any(axis=1)  # a sample of S is certified unreachable: every start fails
    # start 0: the chain's G(f) solution, else its last solved waypoint (NaN = absent), before the fresh seeds
    last = np.maximum((~np.isnan(q_wp[:, :, 0])).sum(axis=1) - 1, 0)
    seeds = q_wp[np.arange(len(q_wp)), last][todo][:, None, :]
    res = track_ik(ctx, rev, seeds, ctx.ik["fresh"], seed_keys(keys[todo], SALT_PLACE))
    out["q_G_f"][todo] = res["q"][:, 0]  # G(f) itself: the first IK solution found there (col_collision where no branch solves S)
    out["col_known"][todo] = res["success"][:, 0]
    out["pos_err"][todo] = _nanmax(res["pos_err"])
    out["rot_err"][todo] = _nanmax(res["rot_err"])
    out["starts"][todo] = 1
    solved = _take_branches(ctx, out, todo, res, 0, _real_reversed(rev, place.counts), T_O_G)
    # unsolved rows whose G(f) is reachable try the later starts, unless hopeless: they count every start, tracking none
    search = ~solved & out["col_known"][todo]
    out["starts"][todo[search & hopeless]] = lcfg.ik_starts
    at = np.flatnonzero(search & ~hopeless)  # positions in todo
    if at.size:
        found = ctx.memo("place_starts").lookup(
            keys[todo[at]], lambda u: _later_starts(ctx, keys[todo[at[u]]], rev[at[u]], place.counts[at[u]], T_O_G[todo[at[u]]]))
        _merge(out, todo[at], found)
        out["starts"][todo[at]] = found["starts"]
    # Rows whose G(f) no start solved: one forward start at P(f), tracked to G(f) (near the edge of reach a
    # fresh solve at G(f) can miss a solution that continuation from P(f) finds); hopeless rows count it only.
    lost = ~out["col_known"][todo]
    out["starts"][todo[lost]] += 1
    at = np.flatnonzero(lost & ~hopeless)
    if at.size:
        found = ctx.memo("place_forward").lookup(
            keys[todo[at]], lambda u: _forward_start(ctx, keys[todo[at[u]]], place.samples[at[u]], place.counts[at[u]], T_O_G[todo[at[u]]]))
        _merge(out, todo[at], found)
        out["col_known"][todo[at][found["ik"]]] = True
    at_G = np.flatnonzero(~reused & out["col_known"])  # G(f) from a fresh search: check it
    if at_G.size:
        out["col_collision"][at_G] = _path_hits(ctx, out["q_G_f"][at_G], np.arange(at_G.size), T_O_G[at_G],
                                                np.full(at_G.size, lcfg.support_tol, np.float32))
    return out


def _real_reversed(rev: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(n, S) mask of the real samples of reversed paths (n, S, 7), whose padding leads."""
    return np.arange(rev.shape[1])[None, :] >= rev.shape[1] - counts[:, None]


def _branch_record(n: int) -> dict:
    """An empty place-sweep record of n episodes, no branch found yet: `_take_branches`' columns."""
    return {"ik": np.zeros(n, bool), "q_G_f": np.full((n, 7), np.nan, np.float32), "pos_err": np.full(n, np.nan),
            "rot_err": np.full(n, np.nan), "pt_collision": np.zeros(n, bool)}


def _merge(out: dict, rows: np.ndarray, found: dict) -> None:
    """Copy the branches in `found` (per-row `_branch_record`s of `rows`) into `out`, where they exist."""
    take = found["ik"]
    for c in _branch_record(0):
        out[c][rows[take]] = found[c][take]


def _later_starts(ctx: RobotContext, keys, rev, counts, T_O_G) -> dict:
    """Starts 1 .. ik_starts - 1 of n place episodes: S (reversed samples `rev` (n, S, 7), `counts` (n,) real)
    tracked back from fresh seeds at G(f), each start tried only while the episode still has no branch. Returns
    `_branch_record`'s columns and "starts" (n,) tried (start 0 included; ik_starts where none solved S)."""
    lcfg = ctx.labels
    n = len(keys)
    rec = {**_branch_record(n), "starts": np.full(n, lcfg.ik_starts, np.int8)}
    todo = np.arange(n)
    for start in range(1, lcfg.ik_starts):
        cfg = dataclasses.replace(ctx.ik["fresh"], seed_offset=start * lcfg.ik_seeds)
        res = track_ik(ctx, rev[todo], None, cfg, seed_keys(keys[todo], SALT_PLACE))
        solved = _take_branches(ctx, rec, todo, res, 0, _real_reversed(rev[todo], counts[todo]), T_O_G)
        rec["starts"][todo[solved]] = start + 1
        todo = todo[~solved]
        if todo.size == 0:
            break
    return rec


def _forward_start(ctx: RobotContext, keys, samples, counts, T_O_G) -> dict:
    """The forward start of n place episodes: a fresh solve at P(f), tracked along S (`samples` (n, S, 7), `counts`
    (n,) real) to G(f). Returns `_branch_record`'s columns (q_G_f = the track's last sample: the padding repeats G(f))."""
    rec = _branch_record(len(keys))
    res = track_ik(ctx, samples, None, ctx.ik["fresh"], seed_keys(keys, SALT_PLACE + 1))
    real = np.arange(samples.shape[1])[None, :] < counts[:, None]
    _take_branches(ctx, rec, np.arange(len(keys)), res, -1, real, T_O_G)
    return rec


def pick_side(ctx: RobotContext, T_W_Oi: np.ndarray, T_O_G: np.ndarray) -> tuple:
    """The pick template P(i) -> G(i) -> L(i) of n picks: its path, IK track and collision sweep.

    Args:
        T_W_Oi: (n, 7) object poses; T_O_G (n, 7) grasps. The IK starts are keyed by them (`content_keys`).

    Returns:
        (path, ik, sweep): the template `Path`, `track_ik`'s dict (seeded at P(i)) and the sweep of the samples
        the track reached (the resting object is touched only by the gripper; at G(i) it may sink `support_tol`).
    """
    t0 = time.perf_counter()
    pick = template_path(T_W_Oi, None, T_O_G, ctx.template, "pick")
    ctx.timings["template"] += time.perf_counter() - t0
    ik_p = track_ik(ctx, pick.samples, None, ctx.ik["fresh"], seed_keys(content_keys(T_W_Oi, T_O_G), SALT_PICK))
    mode_p = np.where(pick.segment == _APPROACH_I, OBJECT_FIXED, OBJECT_HELD).astype(np.int32)
    tol_p = np.zeros(pick.samples.shape[:2], np.float32)
    tol_p[np.arange(len(tol_p)), np.argmax(mode_p == OBJECT_HELD, axis=1)] = ctx.labels.support_tol  # G(i): on its support
    col_p = _sweep(ctx, ik_p["q"], pick.segment, T_O_G, mode_p, T_W_Oi, tol_p, np.minimum(pick.counts, _first_true(ik_p["bad"])))
    return pick, ik_p, col_p


def pick_feasible(ctx: RobotContext, T_W_Oi: np.ndarray, T_O_G: np.ndarray) -> np.ndarray:
    """(n,) bool: the pick template P(i) -> G(i) -> L(i) of poses T_W_Oi (n, 7) and grasps T_O_G (n, 7) has an
    in-limit IK branch free of collisions (`pick_side`)."""
    _, ik_p, col_p = pick_side(ctx, np.asarray(T_W_Oi, np.float64), np.asarray(T_O_G, np.float64))
    return ~ik_p["bad"].any(axis=1) & ~(col_p.hit_kind != 0).any(axis=1)


def label_shard(ctx: RobotContext, picks: dict, pairs: dict) -> dict:
    """Labels and diagnostics of the pairs of one shard.

    Args:
        ctx: from `make_label_context`.
        picks: pick episodes: "pick_id" (n,) stable id, "T_W_Oi" (n, 7) object pose, "T_O_G" (n, 7) grasp
            in the object frame.
        pairs: "candidate_id" (m,) stable id, "pick_row" (m,) int index into picks, "T_W_Of" (m, 7) target
            object pose.

    Returns:
        dict of (m,) numpy columns (`q_waypoints` (m, 6, 7)): the flags, targets and diagnostics of the
        module docstring; None marks a column's null rows through a NaN / the `*_known` rule of docs/dataset.md.
    """
    _check_inputs(picks, pairs)
    tcfg, lcfg = ctx.template, ctx.labels
    r = np.asarray(pairs["pick_row"], dtype=np.int64)
    T_W_Oi, T_O_G = np.asarray(picks["T_W_Oi"], np.float64), np.asarray(picks["T_O_G"], np.float64)
    T_W_Of = np.asarray(pairs["T_W_Of"], np.float64)
    m = len(r)
    key_pick, key_place = content_keys(T_W_Oi, T_O_G), content_keys(T_W_Of, T_O_G[r])
    key_pair = content_keys(T_W_Oi[r], T_O_G[r], T_W_Of)

    # Pick side, once per pick: P(i) -> G(i) -> L(i), seeded at P(i).
    pick, ik_p, col_p = pick_side(ctx, T_W_Oi, T_O_G)
    t0 = time.perf_counter()
    W_pick = template_waypoints(T_W_Oi, None, T_O_G, tcfg, "pick")  # P(i), G(i), L(i)
    W_place = template_waypoints(T_W_Oi[r], T_W_Of, T_O_G[r], tcfg, "collision")[:, 1:]  # L(f), P(f), G(f)
    ctx.timings["template"] += time.perf_counter() - t0

    # The ground-truth chain from the mid-range configuration: P(i) (the converged solution nearest it), G(i), L(i)
    # per pick, then L(f), P(f), G(f) per pair.
    q_mid = np.tile(0.5 * (ctx.robot.q_lower + ctx.robot.q_upper), (len(T_W_Oi), 1)).astype(np.float32)
    q_pick, _ = _chain(ctx, W_pick, q_mid, key_pick, SALT_CHAIN)
    q_place, _ = _chain(ctx, W_place, q_pick[r, -1], key_pair, SALT_CHAIN + 3)
    q_wp = np.concatenate([q_pick[r], q_place], axis=1)  # (m, 6, 7)
    ok_wp = ~np.isnan(q_wp[..., 0])
    q_gt, row_gt, seg_gt = _joint_segments(q_wp[:, 2:], lcfg.gt_joint_step)  # L(i) -> L(f) -> P(f) -> G(f)
    tol_gt = np.where(seg_gt == 2, lcfg.support_tol, 0.0).astype(np.float32)  # P(f) -> G(f): slides onto its support
    hit_gt = _path_hits(ctx, q_gt, row_gt, T_O_G[r], tol_gt)
    y_ik_gt = ok_wp.all(axis=1)
    y_col_gt = np.where(hit_gt, 0, np.where(ok_wp[:, 2:].all(axis=1), 1, UNKNOWN))

    # The full template in Cartesian space on one branch: L(i) -> L(f) -> P(f) -> G(f), warm-started from
    # the pick track's L(i) where it got there.
    t0 = time.perf_counter()
    coll = template_path(T_W_Oi[r], T_W_Of, T_O_G[r], tcfg, "collision")
    ctx.timings["template"] += time.perf_counter() - t0
    ik_c = track_ik(ctx, coll.samples, ik_p["q"][r, -1], ctx.ik["track"])
    tol_c = np.where(coll.segment == _APPROACH_F, lcfg.support_tol, 0.0).astype(np.float32)
    # only the samples the branch reached: up to its first IK failure
    col_c = _sweep(ctx, ik_c["q"], coll.segment, T_O_G[r], OBJECT_HELD, None, tol_c,
                   np.minimum(coll.counts, _first_true(ik_c["bad"])))
    ik_c["path_success"] &= ik_p["path_success"][r]  # the branch is one branch from P(i) only if the pick side held

    # The paper's raw flags and targets, on the place sweep P(f) -> G(f).
    place = _place_flags(ctx, key_place, T_W_Of, T_O_G[r], coll, ik_c, col_c, q_wp)
    ik, pt_collision, col_collision, col_known = place["ik"], place["pt_collision"], place["col_collision"], place["col_known"]
    y_col = np.where(ik, ~pt_collision, np.where(col_known, ~col_collision, False)).astype(np.int8)
    y_col[~ik & ~col_known] = UNKNOWN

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
    q_wpc = np.concatenate([ik_p["q"][r[:, None], wp_p[r]], ik_c["q"][rows[:, None], wp_c]], axis=1)
    ok_wpc = np.concatenate([ik_p["success"][r[:, None], wp_p[r]], ik_c["success"][rows[:, None], wp_c]], axis=1)
    cond_wp = _conditioning(ctx, q_wpc, ok_wpc)
    cond_G_f = _conditioning(ctx, place["q_G_f"], ik | col_known)

    out = {
        "ik": ik,
        "pt_collision": np.where(ik, pt_collision, None),
        "col_collision": np.where(col_known, col_collision, None),
        "y_ik": ik.astype(np.int8),
        "y_col": y_col,
        "y_ik_gt": y_ik_gt.astype(np.int8),
        "y_col_gt": y_col_gt.astype(np.int8),
        "q_waypoints": q_wp,
        "ik_starts": place["starts"],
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
