"""An experiment (issue 20): a trained run's test figures when each test row is scored in the views that keep its
targets, the scores averaged (ours; scoring only, the run's weights):

    python bench/symmetric_scoring.py --ckpt runs/pose4_sym_pi_s0 --data runs/paper4 [--turns 8]

Views of a candidate (ᵂT_Oi, ᴼⁱT_G, ᵂT_Of):
- the cuboid's four object frames (`wgp.grasps.in_half_turned_frame`, what `--cuboid-symmetry` trains on): the
  cuboid and the gripper stay where they are, so every target is kept;
- for IK alone, `--turns` turns of both object poses about the base's z axis by k·2π/turns (`--base-turn`'s turn:
  IK feasibility does not change under it, collisions do).
The IK probability is the mean over frames × turns, the COL probability the mean over the frames. Beside them, the
run's plain figures on the same test rows of its own split, and the ratio of the errors (1 − balanced accuracy).
A measurement: `wgp train`, `wgp evaluate` and `wgp rank` score each candidate once.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402
import wgp.train as train  # noqa: E402
from wgp.features import encode, feature_spec  # noqa: E402
from wgp.grasps import HALF_TURNS, in_half_turned_frame  # noqa: E402
from wgp.transforms import pose_mul, turned_about_z  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="a `wgp train` run")
    ap.add_argument("--data", required=True, help="its dataset")
    ap.add_argument("--turns", type=int, default=8, help="turns about the base axis per frame, for IK (1 = none)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    if args.turns < 1:
        ap.error(f"--turns must be at least 1, got {args.turns}")
    torch.set_num_threads(args.threads)
    print(machine_info())
    model, info = train.load_model(args.ckpt)
    spec = feature_spec(info["feature"]["variant"], info["feature"]["rotation"])
    norm = train._normalization(info)
    _, y, routes, keys, _, _, inputs = train._load(args.data, spec, info["target"], norm)
    test = train.run_split(info, routes, keys)["test"]
    T_W_Oi, T_Oi_G, T_W_Of = (inputs[k][test].astype(np.float64) for k in ("T_W_Oi", "T_Oi_G", "T_W_Of"))
    meta, y, n = inputs["meta"][test], y[test], len(test)

    def probabilities(T_W_Oi, T_Oi_G, T_W_Of, meta) -> np.ndarray:
        blocks = {k: torch.from_numpy(v) for k, v in encode(spec, norm, T_W_Oi, T_Oi_G, T_W_Of, meta).items()}
        return train._predict(model, blocks, np.arange(n))

    plain = probabilities(T_W_Oi, T_Oi_G, T_W_Of, meta)
    ik, col = np.zeros(n), np.zeros(n)
    for frame in range(len(HALF_TURNS)):
        S, grasp, frame_meta = in_half_turned_frame(np.full(n, frame), T_Oi_G, meta, norm.cuboid_size)
        start, target = pose_mul(T_W_Oi, S), pose_mul(T_W_Of, S)
        for k in range(args.turns):
            angle = np.full(n, 2 * np.pi * k / args.turns)
            p = probabilities(turned_about_z(start, angle), grasp, turned_about_z(target, angle), frame_meta)
            ik += p[:, 0] / (len(HALF_TURNS) * args.turns)
            if k == 0:
                col += p[:, 1] / len(HALF_TURNS)
    split = info["train"].get("split_kind", "route")
    print(f"{args.ckpt}: {split} split, {n:,} test rows; views: {len(HALF_TURNS)} object frames × {args.turns} turns (IK), "
          f"{len(HALF_TURNS)} frames (COL)")
    for k, (head, symmetric) in enumerate((("IK", ik), ("COL", col))):
        a = train.head_metrics(plain[:, k], y[:, k])["balanced_accuracy"]
        b = train.head_metrics(symmetric, y[:, k])["balanced_accuracy"]
        print(f"{head}: balanced accuracy {a:.4f} scored once, {b:.4f} averaged over the views; errors, views / once: "
              f"{(1 - b) / (1 - a):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
