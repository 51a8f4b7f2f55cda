"""Latency and throughput of `wgp rank` (`wgp.ranker.Ranker`) on the CPU.

    python bench/rank.py --ckpt runs/main      # a trained run (its dataset's manifest must be where run.json says)
    python bench/rank.py                       # a model trained here on a small synthetic dataset

- One query (one pick, one place, every grasp of the pool scored, top 3): `Ranker.rank`, checkpoint loaded,
  against the reference, the per-query path of `wgp compare` (`wgp.train.score_pool` + `wgp.ranking.rank_pool`);
  median ms and the ratio. Goal ≤ 5 ms.
- Batched: Q queries in one `Ranker.rank` call against the reference called once per query; queries/s and
  the ratio. Goal ≥ 20,000 queries/s on 2 cores.
- Cold start: `wgp rank --json` as a new process (interpreter, imports, checkpoint, one query), median s.
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402


def _synthetic_ckpt(root: Path) -> Path:
    from test_train import FAST, synthetic_dataset
    from wgp.train import TrainConfig, train_model

    data = synthetic_dataset(root / "data")
    train_model(data, root / "model", TrainConfig(**FAST))
    return root / "model"


def _paired(a, b, *, repeats: int, warmup: int = 2) -> tuple[float, float]:
    """Median wall times (s) of `a()` and `b()`, timed alternately (A B A B) so load changes hit both alike."""
    for _ in range(warmup):
        a(), b()
    ta, tb = [], []
    for _ in range(repeats):
        for f, out in ((a, ta), (b, tb)):
            t0 = time.perf_counter()
            f()
            out.append(time.perf_counter() - t0)
    return statistics.median(ta), statistics.median(tb)


def _queries(ranker, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(n, 7) pick and place poses on random pedestals, side supports and spins."""
    rng = np.random.default_rng(seed)
    P = ranker.scene.pedestal_count

    def draw():
        return np.stack([ranker.pose(p, f, s) for p, f, s in zip(rng.integers(0, P, n), rng.integers(0, 4, n),
                                                                   rng.uniform(0, 2 * np.pi, n))])

    return draw(), draw()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", type=Path, help="a `wgp train` run (default: train a small synthetic one)")
    parser.add_argument("--batch", type=int, default=4096, help="queries in the batched call")
    args = parser.parse_args(argv)

    from wgp.ranker import Ranker
    from wgp.ranking import rank_pool, surviving_pool
    from wgp.train import score_pool

    with tempfile.TemporaryDirectory() as tmp:
        ckpt = args.ckpt if args.ckpt is not None else _synthetic_ckpt(Path(tmp))
        t0 = time.perf_counter()
        ranker = Ranker(ckpt)
        load = time.perf_counter() - t0
        Oi, Of = _queries(ranker, args.batch)
        G = len(ranker.grasps)

        def reference(q: int) -> np.ndarray:
            face = ranker.resting("T_W_Oi", Oi[q])[1][0]
            scores = score_pool(ranker.model, ranker.info, Oi[q], Of[q], ranker.grasps)
            return rank_pool(scores, surviving_pool(ranker.grasps.face, int(face)), 3)

        ours_1, ref_1 = _paired(lambda: ranker.rank(Oi[0], Of[0], 3), lambda: reference(0), repeats=51)
        assert np.array_equal(ranker.grasps.grasp_id[reference(0)], ranker.rank(Oi[0], Of[0], 3).grasp_id[0])
        sub = min(args.batch, 256)
        ours_b, ref_sub = _paired(lambda: ranker.rank(Oi, Of, 3), lambda: [reference(q) for q in range(sub)], repeats=3)
        ref_b = ref_sub * args.batch / sub

        wgp = Path(sys.executable).with_name("wgp")
        cmd = [str(wgp)] if wgp.is_file() else [sys.executable, "-m", "cli.main"]
        cold = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run([*cmd, "rank", "--ckpt", str(ckpt), "--pick", " ".join(map(str, Oi[0])), "--place",
                            " ".join(map(str, Of[0])), "--json"], cwd=REPO, check=True, capture_output=True)
            cold.append(time.perf_counter() - t0)

    import torch

    print(machine_info())
    print(f"model {ckpt if args.ckpt is not None else 'synthetic'}, pool of {G} grasps, torch threads {torch.get_num_threads()}")
    print(f"one query: Ranker.rank {ours_1 * 1e3:.2f} ms vs score_pool + rank_pool {ref_1 * 1e3:.2f} ms: "
          f"ratio {ref_1 / ours_1:.2f}x (goal <= 5 ms)")
    print(f"batched {args.batch:,} queries: {args.batch / ours_b:,.0f} queries/s vs {args.batch / ref_b:,.0f} queries/s "
          f"one by one: ratio {ref_b / ours_b:.1f}x (goal >= 20,000 queries/s)")
    print(f"cold start: `wgp rank --json` {statistics.median(cold):.2f} s median of 3 (process, imports, checkpoint, "
          f"one query); Ranker load in process {load:.2f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
