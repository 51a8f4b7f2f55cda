"""Training throughput of the feasibility model and the cost of scoring one grasp pool, on the CPU.

    python bench/train.py                     # 10^6 synthetic rows, 3 epochs
    python bench/train.py --data runs/paper   # a real label dataset instead

- Training: `wgp.train.train_model` (pre-encoded tensors, one gather per batch) against the usual
  reference, the same model and optimiser fed by `torch.utils.data.DataLoader(TensorDataset(...),
  batch_size=4096, shuffle=True)`; samples/s of the training steps and the ratio. Goal ≥ 100,000/s.
- Dropout: training steps of the model with `wgp.model.Dropout` (mask from `torch.rand`) against the same model
  with `torch.nn.Dropout` (mask from `bernoulli_`), alternating, median ms per step and the ratio.
- Scoring: `wgp.train.score` of a 200-grasp pool for one pick/place, encoding included (median of
  repeated calls), against encoding the pool row by row; ms per pool and the ratio. Goal < 1 ms.
"""

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402


def _step(model, opt, pose, corners, meta, target, weights) -> None:
    """One training step as `wgp.train.train_model` takes it: class-weighted loss, backward, clip at 2.0, AdamW."""
    import torch

    from wgp.train import _loss

    loss = _loss(model(pose, corners, meta), target, weights)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 2.0)
    opt.step()


def reference_rate(blocks, y, train_rows, epochs: int, batch: int) -> float:
    """Samples/s of the same model + AdamW + loss fed by a shuffling DataLoader."""
    import torch
    from torch.utils.data import DataLoader, TensorDataset

    from wgp.model import FeasibilityMLP
    from wgp.train import _class_weights

    torch.manual_seed(0)
    dims = {"pose": blocks["pose"].shape[1], "corners": blocks["corners"].shape[1], "meta": blocks["meta"].shape[1]}
    model = FeasibilityMLP(dims)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=3e-4)
    w = _class_weights(y[train_rows])
    rows = torch.from_numpy(train_rows)
    loader = DataLoader(TensorDataset(blocks["pose"][rows], blocks["corners"][rows], blocks["meta"][rows],
                                      torch.from_numpy(y[train_rows])), batch_size=batch, shuffle=True)
    t0 = time.perf_counter()
    for _ in range(epochs):
        for pose, corners, meta, target in loader:
            _step(model, opt, pose, corners, meta, target, w)
    return epochs * len(train_rows) / (time.perf_counter() - t0)


def dropout_step_ms(blocks, y, train_rows, batch: int, rounds: int = 7, steps: int = 30) -> dict:
    """Median ms per training step with `wgp.model.Dropout` ("ours") and with `torch.nn.Dropout` ("torch"), A B A B."""
    import torch

    from wgp.model import Dropout, FeasibilityMLP
    from wgp.train import _class_weights

    dims = {k: blocks[k].shape[1] for k in ("pose", "corners", "meta")}
    w = _class_weights(y[train_rows])
    rows = torch.from_numpy(train_rows)
    y_t = torch.from_numpy(y)
    runs = {}
    for name in ("ours", "torch"):
        torch.manual_seed(0)
        model = FeasibilityMLP(dims)
        if name == "torch":
            model.trunk = torch.nn.Sequential(*(torch.nn.Dropout(m.p) if isinstance(m, Dropout) else m for m in model.trunk))
        runs[name] = (model, torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=3e-4, fused=True), [])
    for r in range(rounds):
        for model, opt, times in runs.values():
            t0 = time.perf_counter()
            for k in range(steps):
                b = rows[((r * steps + k) * batch) % max(len(rows) - batch, 1):][:batch]
                _step(model, opt, blocks["pose"][b], blocks["corners"][b], blocks["meta"][b], y_t[b], w)
            times.append((time.perf_counter() - t0) / steps * 1e3)
    return {name: statistics.median(times) for name, (_, _, times) in runs.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=None, help="a label dataset (default: a synthetic one of --rows rows)")
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--epochs", type=int, default=3)
    args = ap.parse_args()

    import torch

    from wgp.features import feature_spec
    from wgp.grasps import generate_grasps
    from wgp.train import TrainConfig, _load, load_model, route_split, score, train_model

    print(machine_info() + f"; torch threads {torch.get_num_threads()}")
    with tempfile.TemporaryDirectory(prefix="wgp-train-bench-") as tmp:
        data = args.data
        if data is None:
            from test_train import synthetic_dataset

            data = synthetic_dataset(Path(tmp) / "data", n=args.rows)
        cfg = TrainConfig(max_epochs=args.epochs, patience=args.epochs, warmup_epochs=1)
        info = train_model(data, Path(tmp) / "run", cfg)
        ours = info["split_rows"]["train"] * len(info["history"]) / sum(h["seconds"] for h in info["history"])
        blocks, y, routes = _load(data, feature_spec("main", "6d"), "paper")[:3]
        ref = reference_rate(blocks, y, route_split(routes, cfg.split, cfg.seed)["train"], args.epochs, cfg.batch_size)
        print(f"training (main-6d, batch {cfg.batch_size}): {ours:,.0f} samples/s; DataLoader reference {ref:,.0f} samples/s; "
              f"ratio {ours / ref:.2f}x; goal >= 100,000/s: {'met' if ours >= 1e5 else 'not met'} ({ours / 1e5:.2f}x); "
              f"an epoch of 10^6 rows in {1e6 / ours:.1f} s")
        ms = dropout_step_ms(blocks, y, route_split(routes, cfg.split, cfg.seed)["train"], cfg.batch_size)
        print(f"training step (batch {cfg.batch_size}): wgp.model.Dropout {ms['ours']:.2f} ms vs torch.nn.Dropout "
              f"{ms['torch']:.2f} ms; ratio {ms['torch'] / ms['ours']:.2f}x")

        model, meta = load_model(Path(tmp) / "run")
        grasps = generate_grasps()
        pick = np.resize(np.arange(len(grasps)), 200)
        T_W_Oi, T_W_Of = np.tile([0.3, 0.0, 0.15, 0, 0, 0, 1.0], (200, 1)), np.tile([0.6, 0.2, 0.15, 0, 0, 0, 1.0], (200, 1))
        args_pool = (T_W_Oi, grasps.T_O_G[pick], T_W_Of, grasps.meta[pick])

        def batched():
            return score(model, meta, *args_pool)

        def row_by_row():
            from wgp.features import encode
            from wgp.train import _normalization

            spec, norm = feature_spec("main", "6d"), _normalization(meta)
            enc = [encode(spec, norm, *(a[k:k + 1] for a in args_pool)) for k in range(200)]
            cat = {key: torch.from_numpy(np.concatenate([e[key] for e in enc])) for key in enc[0]}
            with torch.no_grad():
                return torch.sigmoid(model(cat["pose"], cat["corners"], cat["meta"]))

        times = {}
        for name, fn in (("batched", batched), ("row_by_row", row_by_row)):
            fn()
            ts = []
            for _ in range(1000 if name == "batched" else 20):
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
            times[name] = statistics.median(ts)
        print(f"scoring a 200-grasp pool (encoding included): {times['batched'] * 1e3:.3f} ms; row-by-row encoding "
              f"{times['row_by_row'] * 1e3:.2f} ms; ratio {times['row_by_row'] / times['batched']:.1f}x; "
              f"goal < 1 ms: {'met' if times['batched'] < 1e-3 else 'not met'}")


if __name__ == "__main__":
    main()
