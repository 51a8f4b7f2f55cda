"""Where a model's IK errors lie: by the gripper's distance from the base's z axis and its height at G(f), and on the
G(f) poses the reach certificate rules out.

    python bench/ik_errors.py --ckpt runs/table2_pose_turn/main-6d --data runs/paper

The run's own test split (route or pose) is read from its run.json (`wgp.train.run_split`); the IK head is read at
threshold 0.5 against the run's IK target. G(f) = ᵂT_Of ᴼⁱT_G in the robot base frame; `wgp.robot.ReachBound` with
the labeller's tolerances certifies the poses no configuration reaches.

Beside the model, a lookup (ours) that could explain it: each test row takes the IK target of the training row whose
G(f) is nearest once both are seen from the base's z axis at the wrist centre (`wgp.train.nearest_ik_scores`: its
distance, height, and the rotation turned back by its azimuth; 1 cm weighs as 0.1 of a rotation-matrix entry). Joint 1
is that axis, so IK feasibility does not change under the turn this view forgets.

`--pose-shares 0.125,0.25,0.5,1` (pose split) asks whether more training poses would help: the lookup again, its
training rows cut to those whose target pose is among a seeded share of the training target poses, on the test rows
next to the base axis (G(f) within `NEAR_AXIS`) and farther. `--split-seeds 10` asks how much the figure owes to which
poses were drawn for test: the lookup on the pose splits of seeds 0-9, seen at the wrist centre and at the TCP.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402
from wgp.config import run_config_from_dict  # noqa: E402
from wgp.dataset import open_dataset  # noqa: E402
from wgp.features import feature_spec  # noqa: E402
from wgp.robot import load_robot, reach_bound  # noqa: E402
from wgp.train import _POSE_F, _episode_ids, _load, _normalization, _predict, head_metrics, nearest_ik_coordinates, load_model, nearest_ik_scores, pose_split, run_split  # noqa: E402
from wgp.transforms import pose_mul  # noqa: E402

RADII = (0.0, 0.3, 0.5, 0.7, np.inf)  # m, from the base's z axis
HEIGHTS = (-np.inf, 0.15, 0.20, np.inf)  # m
NEAR_AXIS = RADII[1]  # m: where the pose split's IK errors gather


def _balanced(prob: np.ndarray, y: np.ndarray) -> float:
    """Balanced accuracy at 0.5 of (n,) IK scores against (n,) int targets (`wgp.train.head_metrics`)."""
    return head_metrics(prob, y)["balanced_accuracy"]


def _breakdown_line(name: str, mask: np.ndarray, y: np.ndarray, wrong: np.ndarray) -> str:
    """One line on the rows `mask` of the (n,) test rows: their share, positive rate `y`, error rate `wrong`."""
    if not mask.any():
        return f"{name}: no rows"
    return (f"{name}: {mask.sum():,} rows ({mask.mean():.3f}), positives {y[mask].mean():.3f}, error rate "
            f"{wrong[mask].mean():.3f} ({wrong[mask].sum()} errors, {wrong[mask].sum() / max(wrong.sum(), 1):.0%} of them)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="a `wgp train` run")
    ap.add_argument("--data", required=True, help="its label dataset")
    ap.add_argument("--pose-shares", default="", help="comma-separated shares of the training target poses for the lookup")
    ap.add_argument("--split-seeds", type=int, default=0, help="the lookup on the pose splits of this many seeds")
    args = ap.parse_args(argv)
    print(machine_info())
    model, info = load_model(args.ckpt)
    spec = feature_spec(info["feature"]["variant"], info["feature"]["rotation"])
    blocks, y, routes, keys, _, _, inputs = _load(args.data, spec, info["target"], _normalization(info))
    kind = info["train"].get("split_kind", "route")
    split = run_split(info, routes, keys)
    test = split["test"]
    y_ik = y[test, 0] == 1
    p_ik = _predict(model, blocks, test)[:, 0]
    wrong = (p_ik >= 0.5) != y_ik
    print(f"{args.ckpt}: {kind} split, {test.size:,} test rows, IK accuracy {1 - wrong.mean():.4f}, balanced "
          f"{_balanced(p_ik, y[test, 0]):.4f} ({wrong.sum()} errors: {np.sum(wrong & ~y_ik)} false feasible, "
          f"{np.sum(wrong & y_ik)} false infeasible)")
    gripper = nearest_ik_coordinates(inputs)
    lookup = nearest_ik_scores(gripper, y, split["train"], test)
    lookup_wrong = (lookup >= 0.5) != y_ik
    print(f"lookup (ours): the IK target of the training row whose G(f), seen from the base axis at the wrist centre, is nearest: "
          f"accuracy {1 - lookup_wrong.mean():.4f}, balanced {_balanced(lookup, y[test, 0]):.4f}")
    G_f = pose_mul(inputs["T_W_Of"][test].astype(np.float64), inputs["T_Oi_G"][test].astype(np.float64))
    labels = run_config_from_dict(open_dataset(args.data).manifest["config"]).labels
    ruled_out = reach_bound(load_robot()).unreachable(G_f, pos_tol=labels.ik_pos_tol, rot_tol=labels.ik_rot_tol)
    print(_breakdown_line("G(f) ruled out by the reach certificate", ruled_out, y_ik, wrong))
    radius = np.linalg.norm(G_f[:, :2], axis=1)
    for lo, hi in zip(RADII[:-1], RADII[1:]):
        ring = (radius >= lo) & (radius < hi)
        print(_breakdown_line(f"G(f) {lo:.1f}-{hi:.1f} m from the base axis", ring, y_ik, wrong)
              + (f"; the lookup's error rate {lookup_wrong[ring].mean():.3f}" if ring.any() else ""))
    for lo, hi in zip(HEIGHTS[:-1], HEIGHTS[1:]):
        print(_breakdown_line(f"G(f) at height {lo:.2f}-{hi:.2f} m", (G_f[:, 2] >= lo) & (G_f[:, 2] < hi), y_ik, wrong))
    near = radius < NEAR_AXIS
    target_pose = _episode_ids(keys, _POSE_F)
    train_poses = np.unique(target_pose[split["train"]])
    for share in [float(s) for s in args.pose_shares.split(",") if s]:
        kept = np.random.default_rng(0).permutation(train_poses)[:max(1, round(share * len(train_poses)))]
        train = split["train"][np.isin(target_pose[split["train"]], kept)]
        cut = nearest_ik_scores(gripper, y, train, test)
        miss = (cut >= 0.5) != y_ik
        print(f"lookup on {share:.3f} of the training target poses ({len(kept)} poses, {len(train):,} rows): balanced "
              f"{_balanced(cut, y[test, 0]):.4f}; error rate within {NEAR_AXIS} m of the base axis {miss[near].mean():.3f}, "
              f"farther {miss[~near].mean():.3f}")
    for view, point in (("the wrist centre", None), ("the TCP", (0.0, 0.0, 0.0))):
        coords, figures = nearest_ik_coordinates(inputs, point), []
        for seed in range(args.split_seeds):
            part = pose_split(keys, info["train"]["split"], seed)
            figures.append(_balanced(nearest_ik_scores(coords, y, part["train"], part["test"]), y[part["test"], 0]))
        if figures:
            print(f"lookup seen at {view}, pose splits of seeds 0-{args.split_seeds - 1}: balanced median "
                  f"{np.median(figures):.4f}, min {min(figures):.4f}, max {max(figures):.4f} ({' '.join(f'{f:.4f}' for f in figures)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
