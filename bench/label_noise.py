"""How much of each label is the IK seed stream's choice of branch, not the candidate (issue 20, item 5).

    python bench/label_noise.py                  # 12 shards spread over the paper preset, seed streams 0, 1, 2
    python bench/label_noise.py --shards 4 --preset quick

The same candidates are labelled by `wgp.labels` three times, with `labels.ik_rng_seed` = 0, 1 and 2: the
random IK starts change, the candidates do not. A label that differs between the streams depends on which
branch the starts found (at P(i) or along the chain), which nothing in the model's inputs says. Per
label it prints:

- the disagreement between each two streams, on rows known under all three;
- the rows whose three labels are not unanimous;
- an error floor: the mean over rows of min(q, 1 - q), q the row's share of positive labels over the three
  streams. No predictor of one stream's label from the candidate does better on average. With three
  streams this under-counts rows whose q is near 0 or 1, so it is a lower bound.

It also prints, per waypoint of the ground-truth chain, how often the two streams' solutions differ by
more than 0.05 rad, and the y_col_gt disagreement on rows whose P(i) solution moved vs did not.
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402
from wgp.config import load_run_config  # noqa: E402
from wgp.dataset import y_col_exec  # noqa: E402
from wgp.labels import label_shard, make_label_context  # noqa: E402
from wgp.pipeline import plan_run, shard_inputs  # noqa: E402

LABELS = ("y_ik", "y_col", "y_ik_gt", "y_col_gt", "y_col_exec")
WAYPOINTS = ("P(i)", "G(i)", "L(i)", "L(f)", "P(f)", "G(f)")
MOVED = 0.05  # rad: another IK solution, not the same one to solver precision


def label_streams(plan, shards: int, streams, device: str) -> dict:
    """{stream: {column: (n, ...) array}} for `shards` evenly spread shards of `plan`, one context per stream."""
    config = plan.config
    inputs = [shard_inputs(plan, int(i))[:2] for i in np.linspace(0, plan.shard_count - 1, shards).round().astype(int)]
    out = {}
    for s in streams:
        ctx = make_label_context(plan.scene, template=config.template, labels=dataclasses.replace(config.labels, ik_rng_seed=s),
                                 device=device)
        t0 = time.perf_counter()
        parts = [label_shard(ctx, picks, pairs) for picks, pairs in inputs]
        cols = {k: np.concatenate([p[k] for p in parts]) for k in ("y_ik", "y_col", "y_ik_gt", "y_col_gt", "fail_segment",
                                                                     "fail_reason", "q_waypoints")}
        cols["y_col_exec"] = y_col_exec(cols["y_col_gt"], cols["fail_segment"], cols["fail_reason"])
        out[s] = cols
        print(f"stream {s}: {len(cols['y_ik']):,} rows labelled in {time.perf_counter() - t0:.0f} s", flush=True)
    return out


def report(out: dict) -> list[str]:
    """The lines described in the module docstring."""
    streams = sorted(out)
    lines = []
    for k in LABELS:
        Y = np.stack([out[s][k] for s in streams]).astype(np.int64)
        known = (Y >= 0).all(axis=0)
        y = Y[:, known]
        pairs = [(y[a] != y[b]).mean() for a in range(len(streams)) for b in range(a + 1, len(streams))]
        q = y.mean(axis=0)
        floor = np.minimum(q, 1 - q).mean()
        lines.append(f"{k:10s} known under every stream {known.sum():,}: disagreement {np.mean(pairs):.4f} "
                     f"(pairs {', '.join(f'{p:.4f}' for p in pairs)}), not unanimous {((q > 0) & (q < 1)).mean():.4f}, "
                     f"error floor >= {floor:.4f} (accuracy <= {1 - floor:.4f})")
    a, b = out[streams[0]]["q_waypoints"], out[streams[1]]["q_waypoints"]
    for w, name in enumerate(WAYPOINTS):
        both = ~np.isnan(a[:, w, 0]) & ~np.isnan(b[:, w, 0])
        moved = np.abs(a[both, w] - b[both, w]).max(axis=1) > MOVED
        lines.append(f"{name}: solved under both streams {both.mean():.3f}; another solution (> {MOVED} rad) {moved.mean():.4f}")
    Y = np.stack([out[s]["y_col_gt"] for s in streams[:2]])
    known = (Y >= 0).all(axis=0)
    moved = np.abs(a[:, 0] - b[:, 0]).max(axis=1) > MOVED  # NaN (unsolved) compares False: not moved
    for name, m in (("the same P(i) solution", known & ~moved), ("another P(i) solution", known & moved)):
        lines.append(f"y_col_gt, {name}: {m.sum():,} rows, disagreement {(Y[0, m] != Y[1, m]).mean():.4f}")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper", choices=["tiny", "quick", "paper"])
    ap.add_argument("--shards", type=int, default=12, help="shards spread over the plan")
    ap.add_argument("--streams", type=int, nargs="+", default=[0, 1, 2], help="ik_rng_seed values, at least two")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    if len(set(args.streams)) < 2:
        ap.error(f"--streams must name at least two different seeds, got {args.streams}")
    print(machine_info())
    plan = plan_run(load_run_config(None, preset=args.preset))
    print("\n".join(report(label_streams(plan, args.shards, sorted(set(args.streams)), args.device))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
