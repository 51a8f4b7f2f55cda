"""An experiment (issue 20): can a network learn the pose split's IK target from G(f) alone, seen from the base axis?

    python bench/ik_from_wrist.py --data runs/paper4 [--view wrist|tcp] [--epochs 30]

The inputs are the 8 numbers of `wgp.features.gripper_about_base` (G(f) seen from the base's z axis at the Panda's
wrist centre, or at the TCP with `--view tcp`), standardised on the training rows; nothing else of the candidate.
The network is a plain MLP (8-256-256-256-1, ReLU) trained on `y_ik` alone with AdamW (lr 1e-3, weight decay 3e-4),
a cosine schedule over `--epochs`, batches of 4,096 and the class-weighted BCE of `wgp train`; the epoch of the best
validation balanced accuracy is kept. The split is `wgp train --split pose`'s (`wgp.train.pose_split`, `--seed`).
Beside it, on the same split, the nearest-row lookup in the same coordinates (`wgp.train.nearest_ik_scores`) and the
error ratio. A measurement, not a variant: `wgp train` does not build this network.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402
from wgp.dataset import open_dataset  # noqa: E402
from wgp.train import _KEY_COLUMNS, TrainConfig, head_metrics, nearest_ik_coordinates, nearest_ik_scores, pose_split  # noqa: E402


def _balanced(predicted: np.ndarray, y: np.ndarray) -> float:
    """Balanced accuracy of (n,) bool predictions against (n,) bool targets (`wgp.train.head_metrics`)."""
    return head_metrics(predicted.astype(np.float64), y.astype(np.int8))["balanced_accuracy"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a `wgp label` dataset")
    ap.add_argument("--view", default="wrist", choices=["wrist", "tcp"], help="where G(f) is seen from the base axis")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0, help="of the pose split and the network")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    print(machine_info())
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    cols = open_dataset(args.data).to_numpy(["T_Oi_G", "T_W_Of", *_KEY_COLUMNS, "y_ik"])
    split = pose_split({c: cols[c] for c in _KEY_COLUMNS}, TrainConfig().split, args.seed)
    y = cols["y_ik"] == 1  # y_ik is never unknown
    coords = nearest_ik_coordinates(cols, None if args.view == "wrist" else (0.0, 0.0, 0.0))
    train = split["train"]
    X = torch.from_numpy((coords - coords[train].mean(0)) / coords[train].std(0))
    Y = torch.from_numpy(y.astype(np.float32))
    width = 256
    net = torch.nn.Sequential(torch.nn.Linear(8, width), torch.nn.ReLU(), torch.nn.Linear(width, width), torch.nn.ReLU(),
                              torch.nn.Linear(width, width), torch.nn.ReLU(), torch.nn.Linear(width, 1))
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=3e-4)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, args.epochs)
    positive = y[train].mean()
    class_weight = torch.tensor([0.5 / (1 - positive), 0.5 / positive], dtype=torch.float32)

    def predicted(rows: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return (net(X[torch.from_numpy(rows)]).squeeze(1) >= 0).numpy()

    best = (-1.0, None, -1)
    t0 = time.perf_counter()
    for epoch in range(args.epochs):
        for batch in torch.from_numpy(train)[torch.randperm(len(train))].split(4096):
            logit, target = net(X[batch]).squeeze(1), Y[batch]
            loss = (torch.nn.functional.binary_cross_entropy_with_logits(logit, target, reduction="none")
                    * class_weight[target.long()]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        schedule.step()
        val = _balanced(predicted(split["val"]), y[split["val"]])
        if val > best[0]:
            best = (val, predicted(split["test"]), epoch)
    test = split["test"]
    net_wrong = best[1] != y[test]
    lookup = nearest_ik_scores(coords, y[:, None].astype(np.int8), train, test) >= 0.5
    print(f"pose split (seed {args.seed}), {len(test):,} test rows; G(f) seen at the {args.view}; {args.epochs} epochs "
          f"in {time.perf_counter() - t0:.0f} s")
    print(f"MLP on G(f) alone: best validation epoch {best[2]}, test IK accuracy {1 - net_wrong.mean():.4f}, balanced "
          f"{_balanced(best[1], y[test]):.4f}")
    print(f"nearest-row lookup, same coordinates: accuracy {(lookup == y[test]).mean():.4f}, balanced "
          f"{_balanced(lookup, y[test]):.4f}")
    print(f"errors, MLP / lookup: {net_wrong.mean() / max((lookup != y[test]).mean(), 1e-12):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
