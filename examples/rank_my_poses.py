"""Rank the grasps for a pick and a place you type in, choose the best spin of the place, and execute the top one.

Run it from the repository root::

    python examples/rank_my_poses.py                                        # tiny model; serve the playback
    python examples/rank_my_poses.py --ckpt runs/main --pick 15:+X:140 --place 3:-Y:120 --html /tmp/rank.html
    python examples/rank_my_poses.py --test --out /tmp/t                    # headless self-check (tests/test_examples.py)

A pose is "PEDESTAL:FACE:SPIN_DEG" (the object resting on that face of that pedestal, spun about world +Z)
or seven numbers "x y z qx qy qz qw". Without `--ckpt` a tiny dataset is labelled and a tiny model trained
into OUT (as in score_and_view.py: enough to rank, not a good model). In library calls:

1. `wgp.ranker.Ranker(ckpt)` — the model, its dataset's grasp set and scene; `parse_pose(text, ranker)`.
2. `ranker.rank(T_W_Oi, T_W_Of, k=3, rank="diverse")` — a `Ranking`: the best grasp of each surviving face
   first, with both heads' probabilities and notes where a pose lies outside the training data.
   (`wgp rank --ckpt RUN --pick ... --place ...` prints the same; `--json` for scripts.)
3. `ranker.choose(T_W_Oi, ranker.spin_targets(T_W_Of, 8), k=3)` — where to place as well as how to hold:
   (spin, grasp) pairs ranked jointly over 8 spins of the place's pedestal and support face.
4. `sims.executor.Executor(...).gate(...)` and `.run(...)` — the top (spin, grasp) executed in physics, as in
   execute_one.py, then played back in meshcat.

`--test` asserts that the ranked grasps lie in the surviving pool, best first, that the chosen pair scores
at least as well as the fixed place's best grasp, that the executed candidate is that pair, and that the
HTML file was written.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from wgp import init_warp

init_warp()  # before anything starts Warp: no banner, no kernel-cache lines, no "no CUDA driver" line on a CPU machine
from execute_one import draw  # noqa: E402
from score_and_view import tiny_data, tiny_model  # noqa: E402
from sims.executor import Executor  # noqa: E402
from present.server import LocalMeshcat  # noqa: E402
from wgp.context import LabelConfig, make_robot_context  # noqa: E402
from wgp.ranker import Ranker, parse_pose  # noqa: E402
from wgp.ranking import surviving_pool  # noqa: E402
from wgp.robot import load_robot  # noqa: E402
from wgp.scene import FACES  # noqa: E402
from wgp.template import TemplateConfig  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SEED = 5  # the planner's seed


def _print(title: str, ranking) -> None:
    print(title)
    for q in ranking.records():
        for w in q["warnings"]:
            print(f"  outside the training data: {w}")
        for g in q["grasps"]:
            print(f"  {g['rank']}. grasp {g['grasp_id']:4d} face {g['face']}  place {g['pedestal_f']}:{g['support_face_f']}:"
                  f"{g['spin_f_deg']:.0f}  p_ik {g['p_ik']:.3f}  p_col {g['p_col']:.3f}  score {g['score']:.3f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", type=Path, help="a `wgp train` run (default: train a tiny one into OUT/model)")
    parser.add_argument("--pick", default="16:-X:0", help="pick pose: PEDESTAL:FACE:SPIN_DEG or 'x y z qx qy qz qw'")
    parser.add_argument("--place", default="11:-X:0", help="place pose, same forms")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "example-rank", help="folder for the tiny data and model")
    parser.add_argument("--html", type=Path, help="write the playback to this HTML file instead of serving it")
    parser.add_argument("--test", action="store_true", help="assert the ranking and the HTML export (default --html OUT/rank.html)")
    args = parser.parse_args(argv)
    if args.test and args.html is None:
        args.html = args.out / "rank.html"

    ckpt = args.ckpt if args.ckpt is not None else tiny_model(tiny_data(args.out), args.out)
    ranker = Ranker(ckpt)
    T_W_Oi, T_W_Of = parse_pose(args.pick, ranker), parse_pose(args.place, ranker)
    pool = surviving_pool(ranker.grasps.face, int(ranker.resting("pick", T_W_Oi)[1][0]))
    k = min(3, int(pool.sum()))
    fixed = ranker.rank(T_W_Oi, T_W_Of, k, rank="diverse")
    _print(f"{int(pool.sum())} of {len(ranker.grasps)} grasps survive at pick; the best of each face first:", fixed)
    targets = ranker.spin_targets(T_W_Of, 8)
    chosen = ranker.choose(T_W_Oi, targets, k)
    _print("with the place's spin free (8 spins), the best (spin, grasp) pairs:", chosen)

    scene, robot = ranker.scene, load_robot()
    executor = Executor(make_robot_context(scene, template=TemplateConfig(), labels=LabelConfig(), robot=robot), scene)
    candidate = {"T_W_Oi": T_W_Oi, "T_O_G": chosen.T_O_G[0, 0], "T_W_Of": chosen.T_W_Of[0, 0]}
    gate = executor.gate(*(candidate[key][None] for key in ("T_W_Oi", "T_O_G", "T_W_Of")))
    record, traj = executor.run(gate, 0, candidate, SEED)
    print(f"executed grasp {chosen.grasp_id[0, 0]} ({FACES[chosen.grasp_face[0, 0]]}): gate {record['gate']}, plan "
          f"{record['plan']}, outcome {'success' if record['success'] else record['failure']}")
    if traj is not None:
        with LocalMeshcat() as server:
            draw(server.vis, scene, robot, candidate, traj, executor.rate)
            server.publish(args.html, hint="press play under Animations; Ctrl-C to stop")
    if args.test:
        ids = list(ranker.grasps.grasp_id)
        assert all(pool[ids.index(g)] for g in fixed.grasp_id[0]), "a ranked grasp is outside the surviving pool"
        assert np.all(np.diff(chosen.score[0]) <= 0), chosen.score
        if any(np.allclose(t, T_W_Of) for t in targets):  # the fixed place is one of the free spins
            assert chosen.score[0, 0] >= fixed.score[0].max() - 1e-6, "the free spin scored below the fixed place"
        assert np.allclose(candidate["T_O_G"], ranker.grasps.T_O_G[ids.index(chosen.grasp_id[0, 0])])
        assert traj is None or (args.html.is_file() and "MeshCat.Viewer" in args.html.read_text(encoding="utf-8"))
        print("test passed")
    return record


if __name__ == "__main__":
    main(sys.argv[1:])
