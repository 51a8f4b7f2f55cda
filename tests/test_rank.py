"""`wgp rank` and `wgp.ranker` on a model whose answers are known: trained on the synthetic dataset of
test_train, where a place is feasible iff its x > 0.4 m and a grasp is collision-free iff its face is even."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from test_train import FAST, synthetic_dataset
from wgp.errors import InputError
from wgp.ranker import Ranker, rank
from wgp.ranking import rank_pool, surviving_pool
from wgp.scene import FACES
from wgp.train import TrainConfig, load_model, score_pool, train_model
from wgp.transforms import pose_mul, quat_from_axis_angle

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    root = tmp_path_factory.mktemp("rank")
    data = synthetic_dataset(root / "data")
    train_model(data, root / "model", TrainConfig(**FAST))
    return root / "model"


@pytest.fixture(scope="module")
def ranker(ckpt):
    return Ranker(ckpt)


def _far_near(ranker):
    """(pedestal with x > 0.5 m, pedestal with x < 0.3 m): a feasible and an infeasible place for the model."""
    x = ranker.scene.pedestal_centers[:, 0]
    return int(np.argmax(x)), int(np.argmin(np.where(x > 0.05, x, np.inf)))


def test_top_k_is_the_known_answer_and_equals_the_per_query_path(ranker, ckpt):
    far, near = _far_near(ranker)
    pick = ranker.pose(near, 0, 0.0)  # rests on +X: the pool is -X, +Y, -Y; only +Y is an even face
    r = ranker.rank(pick, np.stack([ranker.pose(far, 1, math.pi / 2), ranker.pose(near, 2, 0.0)]), k=3)
    assert r.grasp_id.shape == (2, 3) and (r.grasp_face[0] == FACES.index("+Y")).all()
    assert r.score[0].min() > 0.5 > r.score[1].max()  # far place feasible, near one not
    assert np.all(np.diff(r.score, axis=1) <= 0)
    model, info = load_model(ckpt)  # the compare command's path, one query at a time
    for q, place in enumerate(r.T_W_Of[:, 0]):
        pool = surviving_pool(ranker.grasps.face, 0)
        expected = rank_pool(score_pool(model, info, pick, place, ranker.grasps), pool, 3)
        assert np.array_equal(ranker.grasps.grasp_id[expected], r.grasp_id[q])
    again = rank(ckpt, pick, r.T_W_Of[:, 0], k=3)
    assert np.array_equal(again.grasp_id, r.grasp_id) and np.allclose(again.score, r.score)


def test_diverse_takes_each_surviving_face_once_first(ranker):
    far, near = _far_near(ranker)
    r = ranker.rank(ranker.pose(near, 2, 0.0), ranker.pose(far, 0, 0.0), k=4, rank="diverse")  # pool: ±X, -Y
    assert sorted(r.grasp_face[0, :3]) == sorted(FACES.index(f) for f in ("+X", "-X", "-Y"))
    assert r.grasp_face[0, 0] == FACES.index("+X")  # the only even face scores best


def test_choose_places_where_the_model_says_feasible(ranker):
    far, near = _far_near(ranker)
    pick = ranker.pose(near, 1, 0.0)
    targets = np.stack([ranker.pose(near, 0, 0.0), ranker.pose(far, 3, 0.0), ranker.pose(near, 2, 1.0)])
    c = ranker.choose(pick, targets, k=3)
    assert (c.target[0] == 1).all() and (c.pedestal_f[0] == far).all()
    per_target = ranker.rank(pick, targets, k=1)
    assert c.score[0, 0] == pytest.approx(per_target.score.max())
    spins = ranker.spin_targets(ranker.pose(far, 3, 0.3), 8)
    assert spins.shape == (8, 7) and np.allclose(np.degrees(ranker.choose(pick, spins, k=8).spin_f[0]) % 45, 0, atol=1e-6)


def test_spin_and_pedestal_are_recovered_and_the_training_range_is_flagged(ranker):
    far, near = _far_near(ranker)
    r = ranker.rank(ranker.pose(far, 2, math.radians(270)), ranker.pose(near, 3, math.radians(90)), k=1)
    assert r.pedestal_i[0] == far and r.pedestal_f[0, 0] == near and r.warnings == ((),)
    assert math.degrees(r.spin_i[0]) == pytest.approx(270) and math.degrees(r.spin_f[0, 0]) == pytest.approx(90)
    off = ranker.pose(far, 2, math.radians(45))  # the quick preset's grid holds 0, 90, 180, 270 deg
    off[1] += 0.03
    (w,) = ranker.rank(off, ranker.pose(near, 3, 0.0), k=1).warnings
    assert any("spin 45.0 deg" in s for s in w) and any("3.0 cm from the centre" in s for s in w), w


def _tilted(pose, degrees):
    out = pose.copy()
    out[3:] = pose_mul(np.r_[0, 0, 0, quat_from_axis_angle([1.0, 0, 0], math.radians(degrees))], pose)[3:]
    return out


@pytest.mark.parametrize("make, message", [
    (lambda r, p: np.r_[p[:3], p[3:] * 1.1], r"must have unit quaternions \[qx, qy, qz, qw\] \(norm within ±0\.001\), got norm 1\.1"),
    (lambda r, p: np.r_[p[:6], np.nan], r"^T_W_Oi must hold finite poses, got nan at \[6\]$"),
    (lambda r, p: np.r_[2.0, p[1:]], "outside the workspace"),
    (lambda r, p: np.r_[p[:2], p[2] + 0.05, p[3:]], "does not rest on pedestal"),
    (lambda r, p: _tilted(p, 10.0), "does not rest on a face"),
    (lambda r, p: r.pose(3, 4, 0.0), r"rests on \+Z"),
    (lambda r, p: p[:6], "shape"),
])
def test_bad_poses_are_one_line_errors(ranker, make, message):
    good = ranker.pose(3, 0, 0.0)
    with pytest.raises(InputError, match=message) as e:
        ranker.rank(make(ranker, good), good)
    assert "\n" not in str(e.value)
    with pytest.raises(InputError, match="smallest pool"):
        ranker.rank(good, good, k=1000)


def _wgp(*args):
    wgp = Path(sys.executable).with_name("wgp")
    cmd = [str(wgp)] if wgp.is_file() else [sys.executable, "-m", "cli.main"]
    return subprocess.run([*cmd, "rank", *args], cwd=REPO, capture_output=True, text=True, timeout=300)


def test_cli_json_equals_the_api_and_reads_query_files(ranker, ckpt, tmp_path):
    far, near = _far_near(ranker)
    r = _wgp("--ckpt", str(ckpt), "--pick", f"{near}:+X:0", "--place", f"{far}:-X:90", "--place",
             " ".join(map(str, ranker.pose(near, 2, 0.0))), "-k", "3", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    api = ranker.rank(ranker.pose(near, 0, 0.0), np.stack([ranker.pose(far, 1, math.pi / 2), ranker.pose(near, 2, 0.0)]), 3)
    assert [[g["grasp_id"] for g in q["grasps"]] for q in out] == api.grasp_id.tolist()
    assert np.allclose([[g["score"] for g in q["grasps"]] for q in out], api.score, atol=1e-6)
    queries = tmp_path / "q.csv"  # compare's trials.csv layout: poses as 7 space-separated numbers
    queries.write_text("T_W_Oi,T_W_Of\n" + "".join(f"{' '.join(map(str, a))},{' '.join(map(str, b))}\n"
                                                   for a, b in zip(api.T_W_Oi, api.T_W_Of[:, 0])))
    r = _wgp("--ckpt", str(ckpt), "--queries", str(queries), "--json")
    assert r.returncode == 0, r.stderr
    assert [[g["grasp_id"] for g in q["grasps"]] for q in json.loads(r.stdout)] == api.grasp_id.tolist()
    r = _wgp("--ckpt", str(ckpt), "--pick", f"{near}:+X:0", "--place", f"{far}:-X:0", "--free-spin", "4")
    assert r.returncode == 0 and "target" in r.stdout and "ranked in" in r.stdout, r.stderr
