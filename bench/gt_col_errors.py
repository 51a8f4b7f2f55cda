"""Where a Ground Truth model's COL errors lie: the segment of the chain's joint path that collides first.

    python bench/gt_col_errors.py --ckpt runs/main_gt4 --data runs/paper4 [--rows 20000]

On a seeded sample of the run's test rows with a known `y_col_gt`, the stored branch `q_waypoints` is re-swept one
segment at a time (L(i)→L(f), L(f)→P(f), P(f)→G(f); the labeller's joint step, sweep and support tolerance), and the
model's COL head (threshold 0.5) is read against the first segment that collides. The re-swept label must agree with
the stored one on ≥ 99 % of the rows (it is the same sweep, split into segments), else the script stops. Last, the
accuracy on the rows whose whole template is IK-feasible in Cartesian space (`ik_full`: the labeller's one branch
tracks every 1 cm / 5° sample of P(i) → … → G(f), the paper's "straight-line Cartesian interpolation") and on the
rest, whose waypoints L(i) … G(f) the chain solves (as every known y_col_gt needs) but whose straight-line path the
labeller's branch does not track.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402
from wgp.config import run_config_from_dict  # noqa: E402
from wgp.dataset import open_dataset  # noqa: E402
from wgp.features import feature_spec  # noqa: E402
from wgp.labels import _joint_segments, _path_hits, make_label_context  # noqa: E402
from wgp.pipeline import plan_run  # noqa: E402
from wgp.train import _load, _normalization, _predict, load_model, run_split  # noqa: E402

SEGMENTS = ("L(i)->L(f)", "L(f)->P(f)", "P(f)->G(f)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="a `wgp train --target gt` run")
    ap.add_argument("--data", required=True, help="its label dataset")
    ap.add_argument("--rows", type=int, default=20000, help="test rows sampled")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(machine_info())
    model, info = load_model(args.ckpt)
    if info["target"] != "gt":
        ap.error(f"--ckpt must be a `wgp train --target gt` run, got target {info['target']!r}")
    spec = feature_spec(info["feature"]["variant"], info["feature"]["rotation"])
    blocks, y, routes, keys = _load(args.data, spec, "gt", _normalization(info))[:4]
    test = run_split(info, routes, keys)["test"]
    known = test[y[test, 1] >= 0]
    rows = np.sort(np.random.default_rng(args.seed).choice(known, min(args.rows, known.size), replace=False))
    free = y[rows, 1] == 1
    pred = _predict(model, blocks, rows)[:, 1] >= 0.5

    ds = open_dataset(args.data)
    cols = ds.to_numpy(["q_waypoints", "T_Oi_G", "ik_full"])
    config = run_config_from_dict(ds.manifest["config"])
    ctx = make_label_context(plan_run(config).scene, template=config.template, labels=config.labels)
    q, row, seg = _joint_segments(cols["q_waypoints"][rows, 2:], config.labels.gt_joint_step)  # L(i) .. G(f)
    hits = np.zeros((rows.size, len(SEGMENTS)), bool)
    for k in range(len(SEGMENTS)):
        m = seg == k
        tol = np.full(m.sum(), config.labels.support_tol if k == 2 else 0.0, np.float32)  # P(f) -> G(f) slides onto its support
        hits[:, k] = _path_hits(ctx, q[m], row[m], cols["T_Oi_G"][rows], tol)
    agree = np.mean(~hits.any(axis=1) == free)
    if agree < 0.99:
        sys.exit(f"the re-swept label agrees with the stored y_col_gt on only {agree:.4f} of the rows")
    first = np.where(hits.any(axis=1), np.argmax(hits, axis=1), -1)
    errors = int(np.sum(pred != free))
    print(f"{rows.size:,} test rows with a known y_col_gt: accuracy {np.mean(pred == free):.4f}, {errors} errors; "
          f"re-swept label agreement {agree:.4f}")
    for k, name in enumerate(SEGMENTS):
        r = first == k
        print(f"first collision on {name}: {r.mean():.3f} of the rows; predicted free on {np.mean(pred[r]):.3f} of them "
              f"({np.sum(pred[r])} rows, {np.sum(pred[r]) / max(errors, 1):.0%} of the errors)")
    r = first == -1
    print(f"collision-free: {r.mean():.3f} of the rows; predicted colliding on {np.mean(~pred[r]):.3f} of them "
          f"({np.sum(~pred[r])} rows, {np.sum(~pred[r]) / max(errors, 1):.0%} of the errors)")
    cartesian = cols["ik_full"][rows] == 1  # a missing flag counts as not tracked
    for name, r in (("whole template IK-feasible in Cartesian space", cartesian), ("the rest", ~cartesian)):
        print(f"{name}: {r.mean():.3f} of the rows (collision-free {free[r].mean():.3f}); accuracy {np.mean(pred[r] == free[r]):.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
