"""Do a candidate's labels survive a turn of the task about the base axis, another object frame, or another pick pose? (`wgp train --base-turn`, `--cuboid-symmetry`)

    python bench/base_turn.py                   # 6 shards spread over the paper preset, turns up to ±π/4
    python bench/base_turn.py --shards 2 --preset quick --angle 1.0

`TrainConfig.base_turn` (ours) trains on copies of candidates turned about the base's z axis and keeps their IK
targets: joint 1 is that axis, so turning both object poses by one angle only adds the angle to q1, as long as q1
stays inside its limits. The labeller says so or not: the same candidates are labelled by `wgp.labels` as they are,
under a second IK seed stream (`labels.ik_rng_seed` = 1), and turned (each pick and its places by one angle uniform
in [-angle, angle]). A turned candidate has other content keys, so other random IK starts: its labels differ from
the originals by at least the seed stream's share. Per label it prints both disagreements, on rows known in both, and
for the IK labels again next to the base axis (G(f) within `NEAR_AXIS`) and farther.
The collision labels are not expected to survive (the pedestal grid does not turn), which is why the COL targets of
turned rows are masked in training.

Another pick pose: each pick takes the pose of another pick of its shard (its grasp kept), so every place episode
stays. `y_ik` looks at the place approach alone and should survive; `y_col` may move (the place search starts from the
Ground Truth chain's G(f), which the pick moves), and the Ground Truth labels must.

`TrainConfig.cuboid_symmetry` (ours) trains on candidates described in another of the cuboid's four object frames
(`wgp.grasps.in_half_turned_frame`: ᵂT_Oi S, S⁻¹ ᴼⁱT_G, ᵂT_Of S) and keeps every target: the cuboid and the gripper are
where they were. The same candidates are labelled so described too (each pick in a frame drawn uniformly from the
three others), and every label should disagree about as often as under another seed stream.
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402
from ik_errors import NEAR_AXIS  # noqa: E402
from wgp.config import load_run_config  # noqa: E402
from wgp.grasps import in_half_turned_frame  # noqa: E402
from wgp.labels import label_shard, make_label_context  # noqa: E402
from wgp.pipeline import plan_run, shard_inputs  # noqa: E402
from wgp.transforms import pose_mul, turned_about_z  # noqa: E402

LABELS = ("y_ik", "y_ik_gt", "y_col", "y_col_gt")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper", choices=["tiny", "quick", "paper"])
    ap.add_argument("--shards", type=int, default=6, help="shards spread over the plan")
    ap.add_argument("--angle", type=float, default=np.pi / 4, help="largest turn (rad)")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    print(machine_info())
    plan = plan_run(load_run_config(None, preset=args.preset))
    config = plan.config
    rng = np.random.default_rng(0)
    inputs = [shard_inputs(plan, int(i))[:2] for i in np.linspace(0, plan.shard_count - 1, args.shards).round().astype(int)]
    turned = []
    for picks, pairs in inputs:
        angle = rng.uniform(-args.angle, args.angle, len(picks["T_W_Oi"]))
        turned.append(({**picks, "T_W_Oi": turned_about_z(picks["T_W_Oi"], angle)},
                       {**pairs, "T_W_Of": turned_about_z(pairs["T_W_Of"], angle[pairs["pick_row"]])}))
    reframed = []
    for picks, pairs in inputs:
        frame = rng.integers(1, 4, len(picks["T_W_Oi"]))
        S, T_O_G, _ = in_half_turned_frame(frame, picks["T_O_G"], plan.grasps.meta[picks["grasp"]], plan.scene.config.cuboid_size)
        reframed.append(({**picks, "T_W_Oi": pose_mul(picks["T_W_Oi"], S), "T_O_G": T_O_G},
                         {**pairs, "T_W_Of": pose_mul(pairs["T_W_Of"], S[pairs["pick_row"]])}))
    swapped = [({**picks, "T_W_Oi": picks["T_W_Oi"][rng.permutation(len(picks["T_W_Oi"]))]}, pairs) for picks, pairs in inputs]
    out, others = {}, ("seed stream 1", "turned", "other object frame", "another pick pose")
    for name, stream, sets in (("as they are", 0, inputs), ("seed stream 1", 1, inputs), ("turned", 0, turned),
                               ("other object frame", 0, reframed), ("another pick pose", 0, swapped)):
        ctx = make_label_context(plan.scene, template=config.template,
                                 labels=dataclasses.replace(config.labels, ik_rng_seed=stream), device=args.device)
        t0 = time.perf_counter()
        parts = [label_shard(ctx, picks, pairs) for picks, pairs in sets]
        out[name] = {k: np.concatenate([p[k] for p in parts]) for k in LABELS}
        print(f"{name}: {len(out[name]['y_ik']):,} rows labelled in {time.perf_counter() - t0:.0f} s", flush=True)
    base = out["as they are"]
    for k in LABELS:
        line = [f"{k:8s}"]
        for name in others:
            known = (base[k] >= 0) & (out[name][k] >= 0)
            line.append(f"{name}: disagreement {(base[k][known] != out[name][k][known]).mean():.4f} on {known.sum():,} rows")
        print("; ".join(line))
    radius = np.concatenate([np.linalg.norm(pose_mul(pairs["T_W_Of"], picks["T_O_G"][pairs["pick_row"]])[:, :2], axis=1)
                             for picks, pairs in inputs])  # G(f)'s distance from the axis: the turn keeps it
    for k in ("y_ik", "y_ik_gt"):
        line = [f"{k:8s}"]
        for where, ring in ((f"G(f) within {NEAR_AXIS} m of the base axis", radius < NEAR_AXIS), ("farther", radius >= NEAR_AXIS)):
            for name in others:
                known = ring & (base[k] >= 0) & (out[name][k] >= 0)
                line.append(f"{where}, {name}: {(base[k][known] != out[name][k][known]).mean():.4f} on {known.sum():,} rows")
        print("; ".join(line))
    return 0


if __name__ == "__main__":
    sys.exit(main())
