"""An experiment (issue 20, item 5): which inputs does the Ground Truth COL head lack? Trains main with more inputs
appended to its pose block, in this process only:

    python bench/extra_inputs.py --inputs gripper --data runs/paper4 --out runs/main_gt_gripper --epochs 40
    python bench/extra_inputs.py --inputs branch --data runs/paper4 --out runs/main_gt_branch --epochs 40

- `gripper` (18 more inputs with the 6d rotation, 14 with quat): the gripper's world pose at pick and at place
  (ᵂT_Oi ᴼⁱT_G and ᵂT_Of ᴼⁱT_G: position normalised like the object's, and the rotation encoding), which the three
  pose blocks imply but only through a product of transforms.
- `gripper_cyl` (16 more with 6d, 12 with quat): the same two gripper poses seen from the robot base's z axis at the
  Panda's wrist centre (`wgp.features.gripper_about_base`): its distance from the axis and height (over the
  workspace's scale), and the rotation turned back by its azimuth (ᴿz(−φ) ᵂR_G). Joint 1 is that axis, so these
  inputs do not change when the task turns about it, nor does IK feasibility; a nearest-neighbour lookup on them
  scores the pose split's IK far above the model (`bench/ik_errors.py`).
- `swing` (18 more with 6d): `gripper_cyl`'s, then the wrist centre's azimuth at pick and at place over π, in
  (−1, 1]. Joint 1 follows that azimuth, so the swing L(i) → L(f), where most of the Ground Truth COL errors lie,
  sweeps about the interval between the two (BENCHMARKS: they add nothing over `gripper_cyl`).
- `branch` (28 more inputs): the stored chain's joint configurations at L(i), L(f), P(f), G(f) (`q_waypoints`, each
  joint scaled from its limits to [−1, 1]; 0 where unsolved). Not a model: the labeller computes them, no model is
  given them. It bounds what knowing the branch is worth. Its IK figure means nothing (an unsolved waypoint shows).

The run it writes can be scored only here (its run.json does not know the extra inputs; `extra_inputs.json` in --out
marks it, and an --out that other commands wrote is refused); it is a measurement, not a variant. Compare its test
metrics with `wgp train --target gt --epochs 40` on the same data.
"""

import argparse
import functools
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import wgp.features as features  # noqa: E402
import wgp.train as train  # noqa: E402
from wgp.dataset import TARGET_SETS, open_dataset  # noqa: E402
from wgp.robot import load_robot, reach_bound  # noqa: E402
from wgp.transforms import pose_apply, pose_mul, quat_to_matrix  # noqa: E402

_encode, _dims = features.encode, features.FeatureSpec.dims


def gripper_poses(spec, norm, T_W_Oi, T_Oi_G, T_W_Of) -> np.ndarray:
    """(n, 2 (3 + rot_dim)): the gripper's world pose at pick and at place, encoded like the object poses."""
    grasp = np.asarray(T_Oi_G, np.float64).reshape(-1, 7)
    extra = []
    for T_W_O in (T_W_Oi, T_W_Of):
        T_W_G = pose_mul(np.asarray(T_W_O, np.float64).reshape(-1, 7), grasp)
        extra += [(T_W_G[:, :3] - norm.world_centre) / norm.world_scale,
                  features.rotation_encode(quat_to_matrix(T_W_G[:, 3:]), spec.rotation)]
    return np.concatenate(extra, axis=1)


def gripper_poses_about_base(spec, norm, T_W_Oi, T_Oi_G, T_W_Of) -> np.ndarray:
    """(n, 2 (2 + rot_dim)): the gripper's pose at pick and at place seen from the base's z axis
    at the wrist centre (`wgp.features.gripper_about_base`, distance and height over `norm.world_scale`): unchanged by
    a turn about that axis."""
    grasp = np.asarray(T_Oi_G, np.float64).reshape(-1, 7)
    extra = []
    for T_W_O in (T_W_Oi, T_W_Of):
        view = features.gripper_about_base(np.asarray(T_W_O, np.float64).reshape(-1, 7), grasp)
        R = features.rotation_decode(view[:, 2:], features.Rotation.SIXD)
        extra += [view[:, :2] / norm.world_scale[2], features.rotation_encode(R, spec.rotation)]
    return np.concatenate(extra, axis=1)


@functools.cache
def _wrist_centre() -> np.ndarray:
    """(3,) the Panda's wrist centre in its TCP frame, m (read once: with --base-turn every step encodes)."""
    return reach_bound(load_robot()).wrist_centre


def swing(spec, norm, T_W_Oi, T_Oi_G, T_W_Of) -> np.ndarray:
    """(n, 2 (2 + rot_dim) + 2): `gripper_poses_about_base`, then the azimuth of the wrist centre at pick and at
    place over π, in (−1, 1]: joint 1 follows it, so the swing L(i) → L(f) sweeps about that interval."""
    grasp = np.asarray(T_Oi_G, np.float64).reshape(-1, 7)
    wrist = _wrist_centre()
    phi = []
    for T_W_O in (T_W_Oi, T_W_Of):
        T_W_G = pose_mul(np.asarray(T_W_O, np.float64).reshape(-1, 7), grasp)
        p = pose_apply(T_W_G, wrist)
        phi.append(np.arctan2(p[:, 1], p[:, 0]) / np.pi)
    return np.concatenate([gripper_poses_about_base(spec, norm, T_W_Oi, T_Oi_G, T_W_Of), np.stack(phi, axis=1)], axis=1)


INPUTS = {"gripper": gripper_poses, "gripper_cyl": gripper_poses_about_base, "swing": swing}  # the pose-derived inputs


def branch_configurations(data) -> np.ndarray:
    """(n, 28): the chain's configurations at L(i), L(f), P(f), G(f), scaled from the joint limits to [−1, 1], 0 where
    unsolved."""
    robot = load_robot()
    q = open_dataset(data).to_numpy(["q_waypoints"])["q_waypoints"][:, 2:]  # (n, 4, 7)
    scaled = 2 * (q - robot.q_lower) / (robot.q_upper - robot.q_lower) - 1
    return np.nan_to_num(scaled, nan=0.0).reshape(len(q), -1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", required=True, choices=[*INPUTS, "branch"])
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--target", default="gt", choices=list(TARGET_SETS))
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--split", default="route", choices=list(train.SPLITS), help="as `wgp train --split`")
    ap.add_argument("--stop-on", default="loss", choices=list(train.STOP_ON), help="as `wgp train --stop-on`")
    ap.add_argument("--base-turn", type=float, default=0.0, help="as `wgp train --base-turn` (gripper inputs only)")
    args = ap.parse_args(argv)
    if args.inputs == "branch" and args.base_turn:
        ap.error("--base-turn turns the poses, not the branch's configurations: use it with --inputs gripper or gripper_cyl")
    out, marker = Path(args.out), Path(args.out) / "extra_inputs.json"
    if out.exists() and any(out.iterdir()) and not marker.exists():
        ap.error(f"{out} holds a run this script did not write; choose a new --out")
    trained_with = json.loads(marker.read_text())["inputs"] if marker.exists() else args.inputs
    if trained_with != args.inputs:
        ap.error(f"{out} was trained with --inputs {trained_with}; choose a new --out")
    branch = branch_configurations(args.data) if args.inputs == "branch" else None
    width = branch.shape[1] if branch is not None else None

    def dims(spec) -> dict:
        d = dict(_dims.fget(spec))
        extra = {"gripper": 2 * (3 + spec.rot_dim), "gripper_cyl": 2 * (2 + spec.rot_dim), "swing": 2 * (2 + spec.rot_dim) + 2}
        d["pose"] += width if width is not None else extra[args.inputs]
        return d

    def encode(spec, norm, T_W_Oi, T_Oi_G, T_W_Of, meta=None) -> dict:
        out = _encode(spec, norm, T_W_Oi, T_Oi_G, T_W_Of, meta)
        if branch is not None:
            if len(out["pose"]) != len(branch):  # train encodes the whole dataset, in its row order, once
                raise RuntimeError("the branch inputs are known for the dataset's rows only")
            extra = branch
        else:
            extra = INPUTS[args.inputs](spec, norm, T_W_Oi, T_Oi_G, T_W_Of)
        out["pose"] = np.concatenate([out["pose"], extra], axis=1).astype(np.float32)
        return out

    out.mkdir(parents=True, exist_ok=True)
    marker.write_text(json.dumps({"inputs": args.inputs}) + "\n")
    features.FeatureSpec.dims, train.encode = property(dims), encode
    try:
        info = train.train_model(args.data, args.out, train.TrainConfig(
            target=args.target, max_epochs=args.epochs, threads=args.threads, split_kind=args.split, stop_on=args.stop_on,
            base_turn=args.base_turn))
    finally:
        features.FeatureSpec.dims, train.encode = _dims, _encode
    for head, m in info["test_metrics"].items():
        print(f"{head}: accuracy {m['accuracy']:.4f}, balanced {m['balanced_accuracy']:.4f}, AUROC {m['auroc']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
