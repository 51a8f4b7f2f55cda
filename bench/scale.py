"""Scale-out figures of `wgp label`: the local process pool vs Ray on this machine, and a projection to N machines.

1. Label throughput of the same plan (`--shard-candidates` per shard) with `--backend local` and
   `--backend ray` at `--workers` workers: the median of `--repeats` runs each into fresh directories,
   after one untimed warm-up run (the kernel cache); the Ray cluster is started once, before its timed
   runs, as a running cluster would be. Two figures per backend: the labelling stage (worker start-up
   included) and the steady state (first to last finished shard: scheduling, transfers and manifest
   updates included). Ray's overhead = local / Ray - 1; goal <= 10 % at 2 workers.
2. The driver's own cost per shard, measured on the same plan: scheduling (the shard's inputs, pickled
   as they are sent), a Ray round trip of those inputs, and the resume check of one shard (its sha256;
   once per shard on a resume, not on every run); and the manifest update (an atomic rewrite listing
   every shard of a run of `--project-candidates`: it grows with the run), which `map_shards` does at
   most once per `CHECKPOINT_SECONDS`, so it takes a share of the driver's time, not a cost per shard.
3. The projection: N machines like this one each label at the steady Ray throughput of 1, while the one
   driver handles at most (1 - the manifest's share) / (its cost per shard) shards per second; the run goes at the smaller of the
   two, and the table shows where the driver becomes the bottleneck.

    python bench/scale.py                         # quick preset in 500-candidate shards, 2 workers
    python bench/scale.py --config my.toml --shard-candidates 100 --repeats 1 --machines 1 2 4
"""

import argparse
import dataclasses
import json
import pickle
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info, median_time  # noqa: E402
from wgp.config import load_run_config  # noqa: E402
from wgp.dataset import MANIFEST_NAME, write_json_atomic  # noqa: E402
from wgp.runs import file_sha256
from wgp.pipeline import plan_run, run_label, shard_inputs  # noqa: E402
from wgp.parallel import CHECKPOINT_SECONDS, ray_session  # noqa: E402


def label_throughput(config, out: Path, *, backend: str, workers: int, repeats: int) -> dict:
    """Median label throughput over `repeats` fresh runs into `out` (the last one stays).

    candidates_per_s: the labelling stage (worker start-up included); steady_per_s: from the first finished
    shard to the last (scheduling, transfers and manifest updates included, start-up not); startup_s: until
    the first shard is recorded.
    """
    runs = []
    for _ in range(repeats):
        shutil.rmtree(out, ignore_errors=True)
        marks = []
        s = run_label(config, out, workers=workers, backend=backend,
                      progress=lambda done, total: marks.append((time.perf_counter(), done)))
        (t0, _), (t1, n1), (t2, n2) = marks[0], marks[1], marks[-1]
        runs.append({"candidates_per_s": s.candidates_per_s, "steady_per_s": (n2 - n1) / (t2 - t1) if t2 > t1 else float("nan"),
                     "startup_s": t1 - t0})
    result = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    per_shard = (s.timings["label"] + s.timings["io"]) / s.shards  # one worker's time per shard (s), the last run
    return {"backend": backend, **result, "worker_s_per_shard": per_shard, "runs": runs}


def _echo(args):
    return len(args)


def driver_costs(plan, data: Path, *, ray, shards_total: int, repeats: int) -> dict:
    """The driver's seconds per shard: scheduling, manifest update (at `shards_total` entries), Ray round trip, resume check."""
    manifest = json.loads((data / MANIFEST_NAME).read_text())
    entries = manifest["shards"]
    big = {**manifest, "shards": [{**entries[i % len(entries)], "index": i} for i in range(shards_total)]}
    i = plan.shard_count // 2
    args = shard_inputs(plan, i)
    echo = ray.remote(num_cpus=0)(_echo)
    ray.get(echo.remote(args))  # the function's first export
    with tempfile.TemporaryDirectory(prefix="wgp-scale-") as tmp:
        costs = {
            "schedule_s": median_time(lambda: pickle.dumps(shard_inputs(plan, i)), repeats=repeats),
            "manifest_s": median_time(lambda: write_json_atomic(Path(tmp) / MANIFEST_NAME, big), repeats=repeats),
            "ray_round_trip_s": median_time(lambda: ray.get(echo.remote(args)), repeats=repeats),
            "resume_check_s": median_time(lambda: file_sha256(data / entries[0]["file"]), repeats=repeats),
        }
    costs["per_shard_s"] = costs["schedule_s"] + costs["ray_round_trip_s"]
    # map_shards saves the manifest at most once per CHECKPOINT_SECONDS: that share of the driver's time is
    # gone whatever the shard rate (capped: a write longer than the interval leaves half the time to the shards)
    costs["manifest_share"] = min(0.5, costs["manifest_s"] / CHECKPOINT_SECONDS)
    costs["args_bytes"] = len(pickle.dumps(args))
    return costs


def projection(machine_rate: float, rows_per_shard: float, driver_s: float, manifest_share: float, machines: list[int]) -> list[dict]:
    """Candidates/s of N machines at `machine_rate` each, capped by one driver at `driver_s` per shard in the
    time the manifest checkpoints (`manifest_share` of it) leave."""
    cap = rows_per_shard * (1.0 - manifest_share) / driver_s
    return [{"machines": n, "workers_rate": n * machine_rate, "driver_cap": cap, "candidates_per_s": min(n * machine_rate, cap),
             "driver_busy": min(1.0, n * machine_rate / cap), "bottleneck": "driver" if n * machine_rate > cap else "workers"}
            for n in machines]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick", choices=["quick", "paper"])
    ap.add_argument("--config", default=None, help="TOML overrides of the preset")
    ap.add_argument("--shard-candidates", type=int, default=500, help="shard size (more shards: a steadier steady state)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per backend (median)")
    ap.add_argument("--machines", type=int, nargs="+", default=[1, 2, 4, 8, 16, 64, 256, 1024])
    ap.add_argument("--project-candidates", type=float, default=1e7, help="run size of the manifest-update cost")
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = ap.parse_args(argv)

    config = dataclasses.replace(load_run_config(args.config, preset=args.preset), shard_candidates=args.shard_candidates)
    plan = plan_run(config)
    rows_per_shard = plan.candidates / plan.shard_count
    shards_total = max(1, round(args.project_candidates / rows_per_shard))
    print(machine_info())
    print(f"plan: {plan.candidates:,} candidates in {plan.shard_count} shards ({rows_per_shard:.0f} per shard); "
          f"{args.workers} workers; median of {args.repeats} runs per backend")
    with tempfile.TemporaryDirectory(prefix="wgp-scale-") as tmp:
        tmp = Path(tmp)
        label_throughput(config, tmp / "local", backend="local", workers=args.workers, repeats=1)  # warm-up: kernel cache
        local = label_throughput(config, tmp / "local", backend="local", workers=args.workers, repeats=args.repeats)
        with ray_session("auto", args.workers) as ray:  # after the local runs: an idle cluster still takes some CPU
            remote = label_throughput(config, tmp / "ray", backend="ray", workers=args.workers, repeats=args.repeats)
            driver = driver_costs(plan, tmp / "local", ray=ray, shards_total=shards_total, repeats=max(5, args.repeats))
    overhead = {k: local[k] / remote[k] - 1.0 for k in ("candidates_per_s", "steady_per_s")}
    for r in (local, remote):
        print(f"{r['backend']:>5}: {r['candidates_per_s']:,.0f} candidates/s labelling stage, {r['steady_per_s']:,.0f}/s steady "
              f"(first to last shard), {r['startup_s']:.2f} s to the first shard; "
              f"{1e3 * r['worker_s_per_shard']:.1f} ms of worker time per shard")
    for k, what in (("steady_per_s", "steady state"), ("candidates_per_s", "labelling stage, start-up included")):
        print(f"Ray overhead at {args.workers} workers, {what}: {100 * overhead[k]:+.1f} % "
              f"(goal <= 10 %: {'met' if overhead[k] <= 0.10 else 'not met'})")
    print(f"driver per shard: scheduling {1e3 * driver['schedule_s']:.2f} ms ({driver['args_bytes'] / 1e3:.0f} kB of inputs), "
          f"manifest update {1e3 * driver['manifest_s']:.2f} ms (listing {shards_total:,} shards: the end of a "
          f"{args.project_candidates:.0e}-candidate run; the mean over the run is about half) at most every "
          f"{CHECKPOINT_SECONDS:g} s ({100 * driver['manifest_share']:.0f} % of the driver's time), Ray round trip "
          f"{1e3 * driver['ray_round_trip_s']:.2f} ms; per shard {1e3 * driver['per_shard_s']:.2f} ms; "
          f"resume check {1e3 * driver['resume_check_s']:.2f} ms per shard")
    rows = projection(remote["steady_per_s"], rows_per_shard, driver["per_shard_s"], driver["manifest_share"], args.machines)
    print(f"projection: N machines like this one at {remote['steady_per_s']:,.0f} candidates/s each (Ray, steady), one driver "
          f"at {1e3 * driver['per_shard_s']:.2f} ms per {rows_per_shard:.0f}-candidate shard in "
          f"{100 * (1 - driver['manifest_share']):.0f} % of its time:")
    print(f"{'machines':>8} {'workers':>8} {'candidates/s':>13} {'driver busy':>12} {'10^7 in':>9}  bottleneck")
    for r in rows:
        print(f"{r['machines']:>8} {r['machines'] * args.workers:>8} {r['candidates_per_s']:>13,.0f} "
              f"{100 * r['driver_busy']:>11.0f}% {1e7 / r['candidates_per_s'] / 60:>7.1f} m  {r['bottleneck']}")
    first = next((r["machines"] for r in rows if r["bottleneck"] == "driver"), None)
    knee = rows[0]["driver_cap"] / remote["steady_per_s"]
    print(f"the driver saturates at about {knee:,.1f} machines ({rows[0]['driver_cap']:,.0f} candidates/s)"
          + (f"; first listed N past it: {first}" if first else "") + "; larger shards move it out proportionally")
    if args.json:
        Path(args.json).write_text(json.dumps({"preset": args.preset, "workers": args.workers, "local": local, "ray": remote,
                                               "ray_overhead": overhead, "driver": driver, "projection": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
