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
    python bench/label.py --preset paper --sample 6   # 6 shards in-process, reach certificate on vs off
    python bench/label.py --preset paper --workers 2 --reference runs/paper  # the same labels as an earlier run?
    python bench/label.py --budget runs/paper   # the starts feasible rows needed, and what a smaller budget loses

`--sample N` labels N evenly spread shards of the plan in this one process, each twice, alternating: with the
labeller's reach certificate (`wgp.robot.ReachBound`) and with the bound that rejects nothing (the labeller
before it). It checks that both give the same labels and prints both time splits, measured side by side.
"""

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402
from wgp.config import load_run_config  # noqa: E402
from wgp.labels import label_shard, make_label_context  # noqa: E402
from wgp.pipeline import DEFAULT_LABELLER, plan_run, run_label, shard_inputs  # noqa: E402
from wgp.robot import ReachBound  # noqa: E402


def _values(column) -> np.ndarray:
    """A Parquet column as one flat numpy array, float nulls as NaN (older runs stored NaN, newer ones null)."""
    column = column.combine_chunks()
    while pa.types.is_fixed_size_list(column.type):
        column = column.flatten()
    if pa.types.is_floating(column.type):
        column = column.fill_null(float("nan"))
    return column.to_numpy(zero_copy_only=False)


def same_shards(out: Path, reference: Path) -> str:
    """How many of `out`'s label shards hold the same values, column for column, as those of `reference`, a run
    of the same config."""
    a, b = (json.loads((Path(d) / "manifest.json").read_text()) for d in (out, reference))
    if a["config_hash"] != b["config_hash"]:
        return f"not comparable with {reference}: its config hash differs"
    same, columns = 0, set()
    for x, y in zip(a["shards"], b["shards"], strict=True):
        tx, ty = pq.read_table(Path(out) / x["file"]), pq.read_table(Path(reference) / y["file"])
        differ = [c for c in tx.column_names if c not in ty.column_names
                  or not np.array_equal(_values(tx[c]), _values(ty[c]), equal_nan=pa.types.is_floating(_leaf(tx[c].type)))]
        same += not differ
        columns.update(differ)
    return f"{same} of {len(a['shards'])} shards hold the same values as {reference}" + (f"; differing: {sorted(columns)}" if columns else "")


def _leaf(t):
    while pa.types.is_fixed_size_list(t):
        t = t.value_type
    return t


def start_budget(run: Path, budgets=(1, 2, 4, 8, 12, 16, 20, 24, 28, 32)) -> list[str]:
    """What the place-side start budget (`labels.ik_starts`) buys on a label run: the starts that its feasible rows
    needed (`ik_starts`, 0 = the full-template branch) and, per smaller budget, the rows that would turn
    infeasible, against the label audit's false-negative allowance (0.5 % of the negatives)."""
    shards = json.loads((Path(run) / "manifest.json").read_text())["shards"]
    tables = [pq.read_table(Path(run) / s["file"], columns=["y_ik", "ik_starts"]) for s in shards]
    y = np.concatenate([_values(x["y_ik"]) for x in tables]).astype(bool)
    starts = np.concatenate([_values(x["ik_starts"]) for x in tables]).astype(int)
    need = starts[y]
    lines = [f"{run}: {y.size:,} rows, {y.sum():,} feasible; starts the feasible rows needed: "
             + ", ".join(f"{k}: {c:,}" for k, c in enumerate(np.bincount(need)) if c)]
    for b in budgets:
        lost = int((need > b).sum())
        lines.append(f"budget {b:2d}: {lost:6,} feasible rows lost = {lost / y.size:.4%} of rows, "
                     f"{lost / max(1, (~y).sum()):.3%} of the negatives (audit allowance 0.5 %, less the audit's own)")
    return lines


def bench(config, *, workers: int, device: str, labeller: str, reference: Path | None = None) -> dict:
    with tempfile.TemporaryDirectory(prefix="wgp-bench-") as tmp:
        t0 = time.perf_counter()
        s = run_label(config, Path(tmp) / "out", device=device, workers=workers, labeller=labeller)
        wall = time.perf_counter() - t0
        same = same_shards(Path(tmp) / "out", reference) if reference else None
    return {
        "same_as_reference": same,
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


def bench_certificate(plan, *, shards: int, device: str) -> dict:
    """Label `shards` evenly spread shards of `plan` in-process with and without the reach certificate.

    Returns {variant: {"candidates", "label_s" (wall, s), "timings_s" (the context's split, s)}}; raises
    AssertionError where the two variants' labels differ.
    """
    config = plan.config
    ctx = make_label_context(plan.scene, template=config.template, labels=config.labels, device=device)
    variants = {"certificate": ctx, "no certificate": dataclasses.replace(ctx, reach=ReachBound.trivial(), timings=dict.fromkeys(ctx.timings, 0.0))}
    picks, pairs, _ = shard_inputs(plan, 0)
    first = pairs["pick_row"] == 0
    label_shard(ctx, {k: v[:1] for k, v in picks.items()}, {k: v[first] for k, v in pairs.items()})  # load the kernels
    for c in variants.values():
        c.timings.update(dict.fromkeys(c.timings, 0.0))
    out = {name: {"candidates": 0, "label_s": 0.0} for name in variants}
    for index in np.linspace(0, len(plan.shard_bounds) - 2, shards).round().astype(int):
        picks, pairs, _ = shard_inputs(plan, int(index))
        labels = {}
        for name, c in variants.items():
            t0 = time.perf_counter()
            labels[name] = label_shard(c, picks, pairs)
            out[name]["label_s"] += time.perf_counter() - t0
            out[name]["candidates"] += len(pairs["candidate_id"])
        for k, v in labels["certificate"].items():
            np.testing.assert_array_equal(v, labels["no certificate"][k], err_msg=f"shard {index}: {k}")
    for name, c in variants.items():
        out[name]["timings_s"] = dict(c.timings)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick", choices=["quick", "paper"])
    ap.add_argument("--config", default=None, help="TOML overrides of the preset")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--labeller", default=DEFAULT_LABELLER, help="labeller module (default: the real wgp.labels)")
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    ap.add_argument("--reference", type=Path, default=None, help="a label run of the same config: check every shard holds the same values")
    ap.add_argument("--sample", type=int, default=0, help="label this many shards in-process, reach certificate on and off")
    ap.add_argument("--budget", type=Path, default=None, help="a label run: print what each place-side start budget would lose, then exit")
    args = ap.parse_args(argv)
    if args.budget:
        print("\n".join(start_budget(args.budget)))
        return 0

    config = load_run_config(args.config, preset=args.preset, seed=args.seed)
    print(machine_info())
    t0 = time.perf_counter()
    plan = plan_run(config)
    print(f"plan: {plan.candidates:,} candidates, {plan.picks.valid.sum():,} valid picks, {plan.shard_count} shards "
          f"({time.perf_counter() - t0:.2f} s for episodes + pairing)")
    if args.sample:
        res = bench_certificate(plan, shards=args.sample, device=args.device)
        for name, r in res.items():
            split = ", ".join(f"{k} {v:.2f}" for k, v in sorted(r["timings_s"].items()))
            print(f"{name}: {r['candidates']:,} candidates ({args.sample} shards, 1 process) labelled in {r['label_s']:.1f} s = "
                  f"{r['candidates'] / r['label_s']:,.0f}/s; time (s): {split}")
        print("labels identical with and without the certificate")
        if args.json:
            Path(args.json).write_text(json.dumps({"preset": args.preset, "device": args.device, "sample": res}, indent=1))
        return 0
    results = []
    for w in args.workers:
        r = bench(config, workers=w, device=args.device, labeller=args.labeller, reference=args.reference)
        results.append(r)
        split = ", ".join(f"{k} {v:.2f}" for k, v in sorted(r["timings_s"].items()))
        print(f"workers {w}: {r['candidates']:,} candidates in {r['wall_s']:.1f} s = {r['end_to_end_per_s']:,.0f}/s end to end, "
              f"{r['label_stage_per_s']:,.0f}/s labelling; time (s, summed over workers): {split}; "
              f"y_ik {r['rate_ik']:.3f}, y_col {r['rate_col']:.3f} (unknown {r['unknown_col']:.3f}), "
              f"y_ik_gt {r['rate_ik_gt']:.3f}, y_col_gt {r['rate_col_gt']:.3f}, y_col_exec {r['rate_col_exec']:.3f}")
        if r["same_as_reference"]:
            print(f"workers {w}: {r['same_as_reference']}")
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
