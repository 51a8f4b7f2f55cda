"""Cold and warm start of the README's main job, `wgp label --device cpu --out DIR` (quick preset).

Runs the job as a fresh process, alternating: cold (empty caches, as on a new machine: new folders for Warp's
kernels, `WARP_CACHE_PATH`, and for the robot's fitted link geometry, `WGP_CACHE_DIR`) and warm (the first cold
run's caches), `--pairs` times, each into a new
folder, and prints the wall time of each run (process start, imports and the compiles included), the
medians, the cold/warm ratio and, for the first cold run, the time of each Warp module load (one line
per load, so a module that compiles twice shows twice). Goal (issue 23): cold <= 25 s, warm <= 10 s
on the 2-core CPU machine. The job runs with this checkout's code and Warp's module-load lines on
(`wp.config.log_level = wp.LOG_INFO` after `wgp.init_warp()`), which is all it changes.

    python bench/cold_start.py              # 3 pairs
    python bench/cold_start.py --pairs 5 --json cold_start.json
"""

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402

_CLI = ("import sys, warp as wp, wgp; wgp.init_warp(); wp.config.log_level = wp.LOG_INFO; "
        "from cli.main import app; app(sys.argv[1:], prog_name='wgp')")
_LOAD = re.compile(r"^Module (\S+) (\w+) load on device '[^']+' took ([\d.]+) ms\s+\((\w+)\)", re.M)


def run_job(cache: Path, device: str) -> dict:
    """One `wgp label --device DEVICE --out <new folder>` process with its caches (Warp's kernels, wgp's geometry)
    below `cache`.

    Returns {"wall_s", "loads": [(module, hash, ms, "compiled" | "cached"), ...]}.
    """
    env = dict(os.environ, WARP_CACHE_PATH=str(cache / "warp"), WGP_CACHE_DIR=str(cache / "wgp"), PYTHONPATH=os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    with tempfile.TemporaryDirectory(prefix="wgp-cold-start-") as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", _CLI, "label", "--device", device, "--out", str(Path(tmp) / "data")],
                              cwd=ROOT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"the job failed (exit {proc.returncode}):\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    loads = [(m, h, float(ms), how) for m, h, ms, how in _LOAD.findall(proc.stdout + proc.stderr)]
    return {"wall_s": wall, "loads": loads}


def load_text() -> str:
    return "load average (1, 5, 15 min): " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=3, help="cold/warm pairs, run alternately")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = ap.parse_args(argv)

    print(machine_info())
    print(f"{load_text()} at the start")
    caches = Path(tempfile.mkdtemp(prefix="wgp-kernel-caches-"))
    cold, warm = [], []
    try:
        for k in range(args.pairs):
            cold.append(run_job(caches / f"cold{k}", args.device))
            warm.append(run_job(caches / "cold0", args.device))
            print(f"pair {k + 1}: cold {cold[-1]['wall_s']:.1f} s, warm {warm[-1]['wall_s']:.1f} s")
    finally:
        shutil.rmtree(caches, ignore_errors=True)
    print(f"{load_text()} at the end")
    c = statistics.median(r["wall_s"] for r in cold)
    w = statistics.median(r["wall_s"] for r in warm)
    print(f"cold median {c:.1f} s (goal <= 25 s), warm median {w:.1f} s (goal <= 10 s), cold/warm {c / w:.2f}x")
    print("module loads of the first cold run:")
    for module, digest, ms, how in cold[0]["loads"]:
        print(f"  {module} {digest}: {ms / 1000:.2f} s ({how})")
    compiled = sum(ms for *_, ms, how in cold[0]["loads"] if how == "compiled")
    print(f"  compiles in all: {compiled / 1000:.1f} s of the run's {cold[0]['wall_s']:.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"device": args.device, "cold": cold, "warm": warm}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
