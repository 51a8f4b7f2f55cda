"""The executed simulation's IK gate: path-wise IK over the Cartesian segments of the template.

Before any planning, each candidate must have one continuous in-limit IK branch along

* the pick side P(i) → G(i) → L(i), tracked forward from P(i): start 0 is the labeller's own pick
  track (the same kernels, settings and seed stream, keyed by the pick episode's content), and
* the place side L(f) → P(f) → G(f), tracked forward from L(f): start 0 is seeded with the pick
  branch's L(i) (a short transit), keyed by the candidate's content (`wgp.context.content_keys`).

Each side tries up to `labels.ik_starts` starts (each a fresh multi-seed solve at the first sample, the
next `ik_seeds` seeds of the row's stream), spent only on rows still failing.

The transit L(i) → L(f) is not a Cartesian segment here: the planner connects the two branches in
joint space. Batched over candidates; all arrays numpy.
"""

import dataclasses
from dataclasses import dataclass

import numpy as np

from wgp.context import SALT_GATE, SALT_PICK, RobotContext, content_keys, seed_keys, track_ik
from wgp.template import template_path

__all__ = ["GateResult", "ik_gate"]



@dataclass
class GateResult:
    """The gate of n candidates. Joint paths are rad, padded past each row's count by its last sample.

    Attributes:
        pick_ok, place_ok: (n,) the pick / place side has a continuous branch.
        q_pick: (n, S_p, 7) P(i) → G(i) → L(i); `pick_count` (n,) real samples, `pick_segment` (n, S_p).
        q_place: (n, S_f, 7) L(f) → P(f) → G(f); `place_count` (n,) real samples, `place_segment` (n, S_f).
        pick_starts, place_starts: (n,) starts tried on each side.
    """

    pick_ok: np.ndarray
    place_ok: np.ndarray
    q_pick: np.ndarray
    pick_count: np.ndarray
    pick_segment: np.ndarray
    q_place: np.ndarray
    place_count: np.ndarray
    place_segment: np.ndarray
    pick_starts: np.ndarray
    place_starts: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return self.pick_ok & self.place_ok


def _branches(ctx: RobotContext, samples: np.ndarray, seeds, keys: np.ndarray, rows: np.ndarray):
    """Forward-track (n, S, 7) Cartesian samples from up to `labels.ik_starts` starts, only on `rows` still failing.

    Start 0 uses the given `seeds` (n, 1, 7) (None: none) before its generated ones; start k draws the
    generated seeds k * ik_seeds onwards of each row's `keys` stream. Returns ok (n,), q (n, S, 7) float32
    (NaN where unsolved) and starts (n,) tried.
    """
    n = len(samples)
    q = np.full(samples.shape[:2] + (7,), np.nan, np.float32)
    ok = np.zeros(n, bool)
    starts = np.zeros(n, np.int16)
    todo = rows
    for start in range(ctx.labels.ik_starts):
        if todo.size == 0:
            break
        cfg = dataclasses.replace(ctx.ik["fresh"], seed_offset=start * ctx.labels.ik_seeds)
        res = track_ik(ctx, samples[todo], None if start or seeds is None else seeds[todo], cfg, keys[todo])
        starts[todo] += 1
        solved = res["path_success"]
        ok[todo[solved]] = True
        q[todo[solved]] = res["q"][solved]
        todo = todo[~solved]
    return ok, q, starts


def ik_gate(ctx: RobotContext, T_W_Oi, T_O_G, T_W_Of) -> GateResult:
    """The IK gate of n candidates, its seed streams keyed by their content (the same candidate, the same gate).

    Args:
        ctx: the run's robot context (`wgp.context.make_robot_context`), the labeller's template and settings.
        T_W_Oi, T_O_G, T_W_Of: (n, 7) object at pick, grasp in the object frame, object at place.
    """
    T_W_Oi, T_O_G, T_W_Of = (np.asarray(a, np.float64) for a in (T_W_Oi, T_O_G, T_W_Of))
    n = len(T_W_Oi)
    pick = template_path(T_W_Oi, None, T_O_G, ctx.template, "pick")
    place = template_path(None, T_W_Of, T_O_G, ctx.template, "descend")
    pick_ok, q_pick, pick_starts = _branches(ctx, pick.samples, None, seed_keys(content_keys(T_W_Oi, T_O_G), SALT_PICK), np.arange(n))
    q_L_i = q_pick[np.arange(n), pick.counts - 1][:, None, :]
    place_ok, q_place, place_starts = _branches(ctx, place.samples, q_L_i, seed_keys(content_keys(T_W_Oi, T_O_G, T_W_Of), SALT_GATE),
                                                np.flatnonzero(pick_ok))
    return GateResult(pick_ok=pick_ok, place_ok=place_ok, q_pick=q_pick, pick_count=pick.counts,
                      pick_segment=pick.segment, q_place=q_place, place_count=place.counts,
                      place_segment=place.segment, pick_starts=pick_starts, place_starts=place_starts)
