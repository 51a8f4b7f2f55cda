"""Label a small dataset with the real labeller and inspect its statistics with pandas.

Run it from the repository root::

    python examples/label_and_inspect.py                        # labels into runs/example-label
    python examples/label_and_inspect.py --out /tmp/lab         # somewhere else
    python examples/label_and_inspect.py --test --out /tmp/t    # headless self-check (run by tests/test_examples.py)

What it does, in library calls:

1. `wgp.config.load_run_config(preset="tiny", overrides={"episodes": {"max_grasps": 8}})` — the `tiny` preset
   (three pedestals, one spin, six grasps per pick, four place poses per pick: 216 candidates), with eight
   grasps per pick instead of six. Any field of `wgp.config.RunConfig` can be overridden this way, or by a
   TOML file in the same layout (`load_run_config(path)`, `wgp label --config run.toml`).
2. `wgp.pipeline.run_label(config, out)` — builds the scene, the grasp lattice, the pick and place
   episodes and their pairs, labels every candidate with path-wise IK and collision sweeps, and writes
   `out/shards/shard-*.parquet` plus `out/manifest.json`. Rerunning resumes (finished shards are kept);
   a different config needs `overwrite=True`. It returns a `LabelSummary` (rates overall and per bin).
3. `pd.read_parquet(out / "shards")` — one row per candidate (columns in docs/dataset.md). Targets are
   1 = feasible, 0 = infeasible, -1 = unknown (no IK at G(f): nothing to check), so a positive rate is
   taken over the known rows only. The example prints the positive rate of each target per
   (dist_bin, ang_bin) bin, and the share of unknown collision labels.

`--test` asserts that the row count equals the manifest's, that every rate is in [0, 1], and that the
pandas rates agree with the library's own `LabelSummary`.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from wgp import init_warp

init_warp()  # before anything starts Warp: no banner, no kernel-cache lines, no "no CUDA driver" line on a CPU machine
from wgp.config import load_run_config  # noqa: E402
from wgp.pipeline import run_label  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TARGETS = ("y_ik", "y_col", "y_ik_gt", "y_col_gt")


def label(out: Path):
    """Label the small run into `out` (resuming if it is already there); returns run_label's LabelSummary."""
    config = load_run_config(preset="tiny", overrides={"episodes": {"max_grasps": 8}})  # the preset, then these
    return run_label(config, out, device="cpu")


def _positive_rate(y: pd.Series) -> float:
    """Fraction of 1 among the known (0 / 1) labels; NaN if none is known."""
    known = y[y >= 0]
    return float((known == 1).mean()) if len(known) else float("nan")


def inspect(out: Path) -> tuple[pd.DataFrame, pd.DataFrame, float]:
    """(the rows, positive rate of each target per (dist_bin, ang_bin) with the row count, unknown share of y_col)."""
    df = pd.read_parquet(out / "shards")
    per_bin = df.groupby(["dist_bin", "ang_bin"])[list(TARGETS)].agg(_positive_rate)
    per_bin.insert(0, "count", df.groupby(["dist_bin", "ang_bin"]).size())
    unknown = float((df["y_col"] == -1).mean())
    return df, per_bin, unknown


def _self_check(out: Path, summary, df: pd.DataFrame, per_bin: pd.DataFrame, unknown: float) -> None:
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"], "the run did not finish"
    assert len(df) == manifest["candidates_total"] == sum(s["rows"] for s in manifest["shards"]) == summary.candidates, \
        (len(df), manifest["candidates_total"], summary.candidates)
    assert df["candidate_id"].is_unique
    rates = per_bin[list(TARGETS)].to_numpy(np.float64)
    finite = rates[np.isfinite(rates)]
    assert finite.size and np.all((finite >= 0) & (finite <= 1)), per_bin
    assert per_bin["count"].sum() == len(df)
    assert 0.0 <= unknown <= 1.0 and np.isclose(unknown, summary.unknown_col)
    for b in summary.bins:  # pandas agrees with the library's own summary
        row = per_bin.loc[(b["dist_bin"], b["ang_bin"])]
        assert row["count"] == b["count"]
        for t in TARGETS:
            assert np.isclose(row[t], b[f"rate_{t[2:]}"], equal_nan=True), (t, row[t], b)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "example-label", help="dataset folder")
    parser.add_argument("--test", action="store_true", help="assert the dataset's counts and rates")
    args = parser.parse_args(argv)

    summary = label(args.out)
    df, per_bin, unknown = inspect(args.out)
    pd.set_option("display.width", 120)
    print(f"{len(df)} candidates in {summary.shards} shards at {args.out}")
    print(f"bin edges: distance {summary.distance_edges} m, angle {np.round(summary.angle_edges, 3).tolist()} rad")
    print("positive rate per (dist_bin, ang_bin), over the known rows of each target:")
    print(per_bin.round(3).to_string())
    print(f"unknown y_col (no IK at G(f)): {unknown:.1%}")
    if args.test:
        _self_check(args.out, summary, df, per_bin, unknown)
        print("test passed")
    return df, per_bin


if __name__ == "__main__":
    main(sys.argv[1:])
