"""Audit of a sample of labels against independent references.

    python bench/label_audit.py                      # 2,000 rows of the paper preset
    python bench/label_audit.py --rows 500 --preset quick

Rows: whole picks from shards spread over the plan (seeded), labelled by `wgp.labels` exactly as
`wgp label` does (a row's labels do not depend on its company).

- **IK** (`y_ik`, the place sweep P(f)→G(f)): every negative gets a 64-start multi-branch search
  (single random starts from another seed stream, each tracked along the sweep, half from P(f),
  half back from G(f)); a branch it finds is re-checked with pytorch-kinematics FK (≤ 1 mm, ≤ 1°
  at every sample, joint jumps ≤ `max_joint_jump`, within the limits) and counts as a false
  negative. Every positive must be confirmed the same way, those it misses by 8x more starts (else:
  an unconfirmed positive).
- **Collision** (`y_col_gt` on the stored branch `q_waypoints`): the joint-space path
  L(i)→L(f)→P(f)→G(f) is re-sampled from the stored waypoints and every sample is checked with the
  exact mesh reference (python-fcl on the URDF collision meshes, `tests/fcl_reference.py`), the
  cuboid held; on P(f)→G(f) the cuboid is shrunk by `support_tol` (the allowed support contact).
  The labeller's sphere cover is conservative, so samples it clears with its broad phase alone
  are clear for the meshes too and skip the slow reference.

Prints false-negative / false-positive rates per label.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402


def sample_rows(plan, rows: int, seed: int):
    """(picks, pairs) of whole picks from shards spread over the plan, about `rows` candidates."""
    from wgp.pipeline import shard_inputs

    rng = np.random.default_rng(seed)
    picks_all, pairs_all, got = [], [], 0
    for s in rng.permutation(plan.shard_count):
        picks, pairs, _ = shard_inputs(plan, int(s))
        keep_picks = rng.permutation(len(picks["pick_id"]))[: max(1, len(picks["pick_id"]) // 8)]
        keep = np.isin(pairs["pick_row"], keep_picks)
        remap = -np.ones(len(picks["pick_id"]), np.int64)
        remap[keep_picks] = np.arange(len(keep_picks)) + sum(len(p["pick_id"]) for p in picks_all)
        picks_all.append({k: v[keep_picks] for k, v in picks.items()})
        pairs_all.append({**{k: v[keep] for k, v in pairs.items()}, "pick_row": remap[pairs["pick_row"][keep]]})
        got += int(keep.sum())
        if got >= rows:
            break
    cat = lambda parts: {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}  # noqa: E731
    return cat(picks_all), cat(pairs_all)


def branch_search(ctx, samples, starts: int, rng_seed: int):
    """(n,) bool: some single-start branch of the (n, S, 7) sweeps passes, checked by pytorch-kinematics FK."""
    import pytorch_kinematics as pk
    import torch

    from warp_kernels import IKConfig, solve_ik_path

    lc = ctx.labels
    pk_chain = pk.build_serial_chain_from_urdf(ctx.robot.urdf_path.read_bytes(), ctx.robot.tool_link).to(dtype=torch.float64)
    found = np.zeros(len(samples), bool)
    for k in range(starts):
        back = k % 2 == 1
        todo = np.flatnonzero(~found)
        if todo.size == 0:
            break
        path = np.ascontiguousarray(samples[todo, ::-1] if back else samples[todo])
        cfg = IKConfig(seed_count=1, seed_offset=1 + k // 2, rng_seed=rng_seed, pos_tol=lc.ik_pos_tol, rot_tol=lc.ik_rot_tol,
                       max_iters=lc.ik_max_iters, track_iters=lc.ik_track_iters, max_jump=lc.max_joint_jump)
        res = solve_ik_path(ctx.chain, path, link=ctx.robot.tool_link, offset=ctx.robot.tcp_offset, config=cfg,
                            stop_on_failure=True, problem=todo)
        ok = np.flatnonzero(res.path_success.numpy())
        if ok.size:
            q = res.q.numpy()[ok].astype(np.float64)
            M = pk_chain.forward_kinematics(torch.tensor(q.reshape(-1, q.shape[-1]))).get_matrix().numpy()
            p = M[:, :3, 3] + M[:, :3, :3] @ np.array(ctx.robot.tcp_offset)
            target = path[ok].reshape(-1, 7)
            x, y, z, w = (target[:, 3:] / np.linalg.norm(target[:, 3:], axis=1, keepdims=True)).T
            R = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                          np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                          np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)
            pe = np.linalg.norm(p - target[:, :3], axis=1).reshape(len(ok), -1)
            re = np.arccos(np.clip((np.einsum("nij,nij->n", M[:, :3, :3], R) - 1) / 2, -1, 1)).reshape(len(ok), -1)
            jump = np.abs(np.diff(q, axis=1)).max(axis=(1, 2))
            inside = np.all((q >= ctx.chain.q_lower - 1e-6) & (q <= ctx.chain.q_upper + 1e-6), axis=(1, 2))
            good = ((pe <= lc.ik_pos_tol + 2e-5).all(1) & (re <= lc.ik_rot_tol + 2e-5).all(1)
                    & (jump <= lc.max_joint_jump) & inside)
            found[todo[ok[good]]] = True
    return found


def collision_audit(ctx, scene, q_wp, T_O_G, y_col_gt):
    """(reference collides, rows checked) for the stored branches: exact meshes along the re-sampled path."""
    from fcl_reference import FclReference

    from wgp.labels import _joint_segments

    lc = ctx.labels
    rows = np.flatnonzero(y_col_gt >= 0)
    q, row, seg = _joint_segments(q_wp[rows, 2:], lc.gt_joint_step)
    # broad phase (spheres, conservative): only the samples it flags need the exact reference
    from wgp.collision import CollisionChecker

    broad = CollisionChecker(ctx.robot, scene, margin=lc.margin, finger_opening=lc.finger_opening, clearance=lc.clearance,
                             narrow_phase=False, device=ctx.chain.device)
    near = broad.check(q, T_O_G=T_O_G[rows][row], object_tol=np.where(seg == 2, lc.support_tol, 0.0))
    ref_full = FclReference(ctx.robot, scene, ctx.chain)
    ref_tol = FclReference(ctx.robot, _Shrunk(scene, lc.support_tol), ctx.chain)
    hit = np.zeros(len(rows), bool)
    for k in np.flatnonzero(near):
        ref = ref_tol if seg[k] == 2 else ref_full
        if not hit[row[k]]:
            hit[row[k]] = bool(ref.query(q[k][None], T_O_G[rows][row[k]])["collides"][0])
    return rows, hit, int(near.sum()), len(q)


class _Shrunk:
    """The scene with the cuboid shrunk by `tol` on every face (allowed support penetration `tol`)."""

    def __init__(self, scene, tol):
        self._scene, self.cuboid_size = scene, np.asarray(scene.cuboid_size) - 2 * tol

    def __getattr__(self, name):
        return getattr(self._scene, name)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--rows", type=int, default=2000)
    ap.add_argument("--starts", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import warp as wp

    wp.config.quiet = True
    from wgp.config import load_run_config
    from wgp.labels import make_label_context, label_shard
    from wgp.pipeline import plan_run
    from wgp.template import template_path

    print(machine_info())
    cfg = load_run_config(preset=args.preset)
    plan = plan_run(cfg)
    picks, pairs = sample_rows(plan, args.rows, args.seed)
    ctx = make_label_context(plan.scene, template=cfg.template, labels=cfg.labels)
    t0 = time.perf_counter()
    out = label_shard(ctx, picks, pairs)
    m = len(pairs["pick_row"])
    print(f"labelled {m} rows of the {args.preset} preset ({len(picks['pick_id'])} picks) in {time.perf_counter() - t0:.1f} s")

    T_O_G = picks["T_O_G"][pairs["pick_row"]]
    place = template_path(None, pairs["T_W_Of"], T_O_G, cfg.template, "place")
    t0 = time.perf_counter()
    found = branch_search(ctx, place.samples, args.starts, rng_seed=4242)
    neg, pos = out["y_ik"] == 0, out["y_ik"] == 1
    doubt = np.flatnonzero(~found & pos)  # positives the search did not confirm: a deeper search
    if doubt.size:
        found[doubt] = branch_search(ctx, place.samples[doubt], 8 * args.starts, rng_seed=4343)
    fn, unconfirmed = int((found & neg).sum()), int((~found & pos).sum())
    print(f"y_ik: {int(neg.sum())} negatives, {fn} with a branch by the {args.starts}-start search "
          f"(false negatives {fn / max(neg.sum(), 1):.2%} of negatives); {int(pos.sum())} positives, "
          f"{unconfirmed} not confirmed by it or by {8 * args.starts} more starts (false positives at most "
          f"{unconfirmed / max(pos.sum(), 1):.2%}) "
          f"[{time.perf_counter() - t0:.0f} s]")
    print(f"y_col unknown (no IK at G(f)): {int((out['y_col'] == -1).sum())} rows; y_col_gt unknown: "
          f"{int((out['y_col_gt'] == -1).sum())} rows")

    t0 = time.perf_counter()
    rows, ref_hit, near, total = collision_audit(ctx, plan.scene, out["q_waypoints"], T_O_G, out["y_col_gt"])
    ours = out["y_col_gt"][rows] == 0
    missed, false = int((ref_hit & ~ours).sum()), int((~ref_hit & ours).sum())
    print(f"y_col_gt on the stored branch vs exact meshes (python-fcl), {len(rows)} rows, {total} samples "
          f"({near} flagged by the spheres and checked exactly): agreement {np.mean(ref_hit == ours):.2%}, "
          f"missed collisions {missed}, false collisions {false} ({false / max((~ref_hit).sum(), 1):.2%} of "
          f"collision-free rows) [{time.perf_counter() - t0:.0f} s]")


if __name__ == "__main__":
    main()
