"""An experiment (issue 20, item 5): does the Ground Truth COL head lack inputs? Trains main with 18 more inputs, the
gripper's world pose at pick and at place (ᵂT_Oi ᴼⁱT_G and ᵂT_Of ᴼⁱT_G: position normalised like the object's, and
the rotation encoding), which the three pose blocks imply but only through a product of transforms.

    python bench/gripper_pose_inputs.py --data runs/paper --out runs/main_gt_gripper --epochs 40

The extra inputs are patched into `wgp.features.encode` in this process only, so the run it writes can be scored
only here; it is a measurement, not a variant. Compare its test metrics with `wgp train --target gt --epochs 40`.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import wgp.features as features  # noqa: E402
import wgp.train as train  # noqa: E402
from wgp.transforms import pose_mul, quat_to_matrix  # noqa: E402

_encode, _dims = features.encode, features.FeatureSpec.dims


def _with_gripper_dims(spec) -> dict:
    dims = dict(_dims.fget(spec))
    dims["pose"] += 2 * (3 + spec.rot_dim)
    return dims


def _with_gripper_poses(spec, norm, T_W_Oi, T_Oi_G, T_W_Of, meta=None) -> dict:
    """`wgp.features.encode`, the pose block followed by the gripper's world pose at pick and at place."""
    out = _encode(spec, norm, T_W_Oi, T_Oi_G, T_W_Of, meta)
    grasp = np.asarray(T_Oi_G, np.float64).reshape(-1, 7)
    extra = []
    for T_W_O in (T_W_Oi, T_W_Of):
        T_W_G = pose_mul(np.asarray(T_W_O, np.float64).reshape(-1, 7), grasp)
        extra += [(T_W_G[:, :3] - norm.world_centre) / norm.world_scale,
                  features.rotation_encode(quat_to_matrix(T_W_G[:, 3:]), spec.rotation)]
    out["pose"] = np.concatenate([out["pose"], *extra], axis=1).astype(np.float32)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--target", default="gt", choices=["paper", "gt", "exec"])
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    features.FeatureSpec.dims = property(_with_gripper_dims)
    train.encode = _with_gripper_poses
    info = train.train_model(args.data, args.out, train.TrainConfig(target=args.target, max_epochs=args.epochs, threads=args.threads))
    for head, m in info["test_metrics"].items():
        print(f"{head}: accuracy {m['accuracy']:.4f}, balanced {m['balanced_accuracy']:.4f}, AUROC {m['auroc']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
