"""Score the grasp pool of one pick/place with the feasibility model, print the top 3, and show them in meshcat.

Run it from the repository root::

    python examples/score_and_view.py                                   # label + train a tiny model, serve the view
    python examples/score_and_view.py --html /tmp/view.html             # write one self-contained HTML file instead
    python examples/score_and_view.py --data runs/quick --ckpt runs/main --candidate 17 --html view.html
    python examples/score_and_view.py --test --out /tmp/t               # headless self-check (run by tests/test_examples.py)

Without `--data` it labels a tiny dataset into OUT/data (`wgp.pipeline.run_label`); without `--ckpt` it
trains a tiny model on it into OUT/model (`wgp.train.train_model`, 30 short epochs: enough to rank, not a
good model; `wgp train` trains a real one). Then, in library calls:

1. `present.viewer.load_candidate(data, candidate_id)` — the row's pick pose ᵂT_Oi, place pose ᵂT_Of and
   the face the object stands on at pick (default: the dataset's first candidate).
2. `wgp.grasps.generate_grasps(config.grasps, scene.cuboid_size)` — the whole grasp lattice ᴼT_G.
3. `wgp.train.score_pool(model, info, T_W_Oi, T_W_Of, grasps)` — (G,) scores, the product of the IK and
   collision heads' probabilities, for that one pick/place.
4. `wgp.ranking.surviving_pool(grasps.face, support_face_i)` — the grasps a gripper can reach at pick
   (not the face the object stands on, not ±Z); `wgp.ranking.rank_pool(scores, pool, 3)` — the top 3 of it.
5. `present.server.LocalMeshcat()` + `present.viewer.build_view(vis, data=..., candidate_id=..., ckpt=...)` — the scene, the
   Panda, the object and its green target ghost, every pooled grasp as a gripper marker coloured by score
   (red 0 → green 1), the top 3 drawn larger, framed on the candidate with a legend of the colours and the
   pool's score range; `server.publish(html)` writes it as one HTML file (or serves it without one).
   Without `--html` the viewer is served on 127.0.0.1 until Ctrl-C.

`--test` asserts that the top 3 are in the surviving pool, sorted by score, that the viewer highlighted
the same 3 grasps, and that the HTML file was written.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from wgp import init_warp

init_warp()  # before anything starts Warp: no banner, no kernel-cache lines, no "no CUDA driver" line on a CPU machine
from present.server import LocalMeshcat  # noqa: E402
from present.viewer import build_view, load_candidate  # noqa: E402
from wgp.config import load_run_config  # noqa: E402
from wgp.grasps import generate_grasps  # noqa: E402
from wgp.pipeline import run_label  # noqa: E402
from wgp.ranking import rank_pool, surviving_pool  # noqa: E402
from wgp.scene import FACES, build_scene  # noqa: E402
from wgp.train import TrainConfig, load_model, score_pool, train_model  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TINY_TOML = """\
shard_candidates = 200
[episodes]
pedestals = [9, 11, 16]
spin_count = 1
max_grasps = 8
[pairing]
pairs_per_pick = 3
reuse_cap = 6
"""


def tiny_data(out: Path) -> Path:
    """A tiny label dataset in out/data (resumed if already there)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "tiny.toml").write_text(TINY_TOML)
    run_label(load_run_config(out / "tiny.toml"), out / "data")
    return out / "data"


def tiny_model(data: Path, out: Path) -> Path:
    """A model trained for 30 epochs on `data` in out/model (kept if already there)."""
    run = out / "model"
    if not (run / "model.pt").is_file():
        train_model(data, run, TrainConfig(max_epochs=30, warmup_epochs=2, batch_size=64))
    return run


def rank(data: Path, ckpt: Path, candidate_id: int):
    """(candidate, grasps, scores (G,), pool (G,) bool, top (3,) indices into grasps) for one pick/place."""
    cand = load_candidate(data, candidate_id)
    config = cand.run_config
    grasps = generate_grasps(config.grasps, build_scene(config.scene).cuboid_size)
    model, info = load_model(ckpt)
    scores = score_pool(model, info, cand.T_W_Oi, cand.T_W_Of, grasps)
    pool = surviving_pool(grasps.face, cand.support_face_i)
    top = rank_pool(scores, pool, 3)
    return cand, grasps, scores, pool, top


def _first_candidate(data: Path) -> int:
    from wgp.dataset import open_dataset

    return int(open_dataset(data, verify=False).to_numpy(["candidate_id"])["candidate_id"].min())


def _self_check(grasps, scores, pool, top, summary, html: Path) -> None:
    assert len(top) == 3 and len(set(top.tolist())) == 3, top
    assert pool[top].all(), "a top grasp is outside the surviving pool"
    assert np.all(np.diff(scores[top]) <= 0), f"top 3 not sorted by score: {scores[top]}"
    rest = np.setdiff1d(np.flatnonzero(pool), top)
    assert rest.size == 0 or scores[rest].max() <= scores[top[-1]], "a pooled grasp outscores the third"
    assert np.all((scores >= 0) & (scores <= 1))
    assert summary["colored_by"] == "score" and summary["grasps"] == int(pool.sum())
    assert summary["top"] == [int(grasps.grasp_id[k]) for k in top], (summary["top"], grasps.grasp_id[top])
    assert html.is_file() and html.stat().st_size > 10_000, html
    text = html.read_text(encoding="utf-8")
    assert text.lstrip().startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in text


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="a label dataset (default: label a tiny one into OUT/data)")
    parser.add_argument("--ckpt", type=Path, help="a `wgp train` run (default: train a tiny one into OUT/model)")
    parser.add_argument("--candidate", type=int, help="the candidate_id whose pick/place is scored (default: the first)")
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "example-score", help="folder for the tiny data and model")
    parser.add_argument("--html", type=Path, help="write the view to this HTML file instead of serving it")
    parser.add_argument("--test", action="store_true", help="assert the ranking and the HTML export (default --html OUT/view.html)")
    args = parser.parse_args(argv)
    if args.test and args.html is None:
        args.html = args.out / "view.html"

    data = args.data if args.data is not None else tiny_data(args.out)
    ckpt = args.ckpt if args.ckpt is not None else tiny_model(data, args.out)
    cid = args.candidate if args.candidate is not None else _first_candidate(data)
    cand, grasps, scores, pool, top = rank(data, ckpt, cid)
    print(f"candidate {cid}: standing on its {FACES[cand.support_face_i]} face at pick, {int(pool.sum())} of {len(grasps)} "
          f"grasps survive; top 3 by score:")
    for r, k in enumerate(top, 1):
        print(f"  {r}. grasp {int(grasps.grasp_id[k]):4d}  face {FACES[grasps.face[k]]}  "
              f"u={grasps.u_frac[k]:.2f} v={grasps.v_frac[k]:.2f}  score {scores[k]:.3f}")

    with LocalMeshcat() as server:
        summary = build_view(server.vis, data=data, candidate_id=cid, ckpt=ckpt)
        server.publish(args.html)
    if args.test:
        _self_check(grasps, scores, pool, top, summary, args.html)
        print("test passed")
    return top


if __name__ == "__main__":
    main(sys.argv[1:])
