"""Benchmark of the whole label pipeline: episodes → pairing → labels → Parquet, candidates/s.

Runs `wgp.pipeline.run_label` into a fresh temporary directory once per worker count and prints
candidates/s end to end (wall time of the whole call, planning and process start included) and of
the labelling stage alone, plus the time split by stage: plan (episodes + pairing + shards),
template, ik, collision (summed over the worker processes, from the labeller's context timings)
and io (Parquet writes + sha256). Goal (issue 5): ≥ 3,000 candidates/s, i.e. 10^6 in ≤ 6 minutes
on the 2-core CPU machine, with full-template diagnostics on.

    python bench/label.py                       # quick preset, 1 and 2 workers
    python bench/label.py --preset paper        # ~10^6 candidates
    python bench/label.py --config my.toml --workers 2 --device cuda:0
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402
from wgp.config import load_run_config  # noqa: E402
from wgp.pipeline import DEFAULT_LABELLER, plan_run, run_label  # noqa: E402


def bench(config, *, workers: int, device: str, labeller: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="wgp-bench-") as tmp:
        t0 = time.perf_counter()
        s = run_label(config, Path(tmp) / "out", device=device, workers=workers, labeller=labeller)
        wall = time.perf_counter() - t0
    return {
        "workers": workers,
        "candidates": s.candidates,
        "shards": s.shards,
        "wall_s": wall,
        "end_to_end_per_s": s.candidates / wall,
        "label_stage_per_s": s.candidates_per_s,
        "timings_s": s.timings,
        "rate_ik": s.rate_ik,
        "rate_col": s.rate_col,
        "rate_ik_gt": s.rate_ik_gt,
        "rate_col_gt": s.rate_col_gt,
        "rate_col_exec": s.rate_col_exec,
        "unknown_col": s.unknown_col,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick", choices=["quick", "paper"])
    ap.add_argument("--config", default=None, help="TOML overrides of the preset")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--labeller", default=DEFAULT_LABELLER, help="labeller module (default: the real wgp.labels)")
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = ap.parse_args(argv)

    config = load_run_config(args.config, preset=args.preset, seed=args.seed)
    print(machine_info())
    t0 = time.perf_counter()
    plan = plan_run(config)
    print(f"plan: {plan.candidates:,} candidates, {plan.picks.valid.sum():,} valid picks, {plan.shard_count} shards "
          f"({time.perf_counter() - t0:.2f} s for episodes + pairing)")
    results = []
    for w in args.workers:
        r = bench(config, workers=w, device=args.device, labeller=args.labeller)
        results.append(r)
        split = ", ".join(f"{k} {v:.2f}" for k, v in sorted(r["timings_s"].items()))
        print(f"workers {w}: {r['candidates']:,} candidates in {r['wall_s']:.1f} s = {r['end_to_end_per_s']:,.0f}/s end to end, "
              f"{r['label_stage_per_s']:,.0f}/s labelling; time (s, summed over workers): {split}; "
              f"y_ik {r['rate_ik']:.3f}, y_col {r['rate_col']:.3f} (unknown {r['unknown_col']:.3f}), "
              f"y_ik_gt {r['rate_ik_gt']:.3f}, y_col_gt {r['rate_col_gt']:.3f}, y_col_exec {r['rate_col_exec']:.3f}")
    goal = 3000.0  # candidates/s: 10^6 in <= 6 minutes
    base = results[0]["end_to_end_per_s"]
    for r in results:
        print(f"workers {r['workers']}: {r['end_to_end_per_s'] / goal:.2f}x the 3,000/s goal; "
              f"{r['end_to_end_per_s'] / base:.2f}x workers {results[0]['workers']}; "
              f"10^6 candidates would take {1e6 / r['end_to_end_per_s'] / 60:.1f} min")
    if args.json:
        Path(args.json).write_text(json.dumps({"preset": args.preset, "device": args.device, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
