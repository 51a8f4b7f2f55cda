"""Training of the feasibility model (`wgp.train`) on small synthetic datasets whose answers are known."""

import json

import numpy as np
import pytest
import torch

from wgp.config import RunConfig, config_hash, config_to_dict
from wgp.dataset import FAIL_REASONS, MANIFEST_NAME, SCHEMA, SCHEMA_VERSION, UNKNOWN, open_dataset, write_shard
from wgp.runs import file_sha256, write_json_atomic
from wgp.errors import ConfigError, DatasetError
from wgp.train import (
    CheckpointError,
    TrainConfig,
    _class_weights,
    _loss,
    evaluate,
    load_model,
    NEAREST_POSITION_WEIGHT,
    nearest_ik_coordinates,
    lookup_baseline,
    lookup_scores,
    nearest_ik_lookup,
    nearest_ik_scores,
    pose_split,
    route_split,
    split_overlap,
    score,
    score_pool,
    train_model,
)

FAST = dict(max_epochs=40, warmup_epochs=2, batch_size=512, patience=40)


def synthetic_dataset(path, n=6000, *, seed=0, shuffle_labels=False, unknown_col=0.0):
    """A dataset whose targets follow the geometry: y_ik = 1 iff the target x > 0.4 m, y_col = 1 iff the grasp
    is on an even face (meta onehot). The gt targets are the same with the heads swapped. The pick side collides
    (robot-environment on approach_i) where the start y < 0, so y_col_exec = 0 there and y_col_gt elsewhere."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 3, 4))
    q /= np.linalg.norm(q, axis=2, keepdims=True)
    pos = np.stack([rng.uniform([0.0, -0.6, 0.1], [0.8, 0.6, 0.2], (n, 3)), rng.uniform(-0.07, 0.07, (n, 3)),
                    rng.uniform([0.0, -0.6, 0.1], [0.8, 0.6, 0.2], (n, 3))], axis=1)
    poses = np.concatenate([pos, q], axis=2)
    face = rng.integers(0, 4, n)
    meta = np.concatenate([rng.uniform(0, 1, (n, 2)), np.eye(6)[face]], axis=1)
    y_ik = (poses[:, 2, 0] > 0.4).astype(np.int8)
    y_col = (face % 2 == 0).astype(np.int8)
    if shuffle_labels:
        y_ik, y_col = rng.permutation(y_ik), rng.permutation(y_col)
    y_col = np.where(rng.random(n) < unknown_col, UNKNOWN, y_col).astype(np.int8)
    cols = {f.name: None for f in SCHEMA}
    cols.update(
        candidate_id=np.arange(n), pick_id=np.arange(n), place_id=np.arange(n), grasp_id=face, pedestal_i=np.zeros(n),
        support_face_i=np.zeros(n), spin_i=np.zeros(n), pedestal_f=np.zeros(n), support_face_f=np.zeros(n), spin_f=np.zeros(n),
        T_W_Oi=poses[:, 0], T_Oi_G=poses[:, 1], T_W_Of=poses[:, 2], meta=meta, grasp_face=face, closing_width=np.zeros(n),
        distance=np.zeros(n), angle=np.zeros(n), dist_bin=np.zeros(n), ang_bin=np.zeros(n), route_id=rng.integers(0, 40, n),
        ik=y_ik == 1, pt_collision=y_col != 1, col_collision=np.full(n, None, object), y_ik=y_ik, y_col=y_col,
        y_ik_gt=y_col.clip(0), y_col_gt=y_ik,
        fail_segment=np.where(poses[:, 0, 1] < 0, 0, -1), fail_reason=np.where(poses[:, 0, 1] < 0, FAIL_REASONS.index("robot_env"), 0),
    )
    cols = {k: v for k, v in cols.items() if v is not None}
    entry = write_shard(path, 0, cols)
    write_json_atomic(path / MANIFEST_NAME, {
        "format": "wgp-label-dataset", "schema_version": SCHEMA_VERSION,
        "complete": True, "shards_total": 1, "shards": [entry], "config": config_to_dict(RunConfig()),
        "config_hash": config_hash(RunConfig()), "candidates_total": n, "bins": {"distance_edges": [0.1], "angle_edges": [1.0]}})
    return path


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("syn"), unknown_col=0.1)


@pytest.fixture(scope="module")
def run(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    info = train_model(data, out, TrainConfig(**FAST))
    return out, info


def test_learns_a_separable_set_and_chance_on_shuffled_labels(run, data, tmp_path):
    _, info = run
    m = info["test_metrics"]
    assert m["ik"]["accuracy"] > 0.95 and m["col"]["accuracy"] > 0.95, m
    assert m["ik"]["auroc"] > 0.98 and m["col"]["n"] < info["split_rows"]["test"]  # unknown y_col left out
    shuffled = synthetic_dataset(tmp_path / "shuffled", shuffle_labels=True)
    m = train_model(shuffled, tmp_path / "r", TrainConfig(**FAST))["test_metrics"]
    assert m["ik"]["balanced_accuracy"] < 0.6 and m["col"]["balanced_accuracy"] < 0.6, m


def test_same_seed_same_weights_and_reloaded_scores_are_identical(run, data, tmp_path):
    out, info = run
    again = train_model(data, tmp_path / "again", TrainConfig(**FAST))
    a, b = torch.load(out / "model.pt", weights_only=True), torch.load(tmp_path / "again" / "model.pt", weights_only=True)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert again["test_metrics"] == info["test_metrics"]
    model, info2 = load_model(out)
    cols = json.loads((out / "run.json").read_text())
    assert cols["feature"]["variant"] == "main" and cols["target_columns"] == ["y_ik", "y_col"]
    rng = np.random.default_rng(5)
    poses = [np.concatenate([rng.uniform(0, 0.5, (50, 3)), np.tile([0, 0, 0, 1.0], (50, 1))], axis=1) for _ in range(3)]
    meta = np.concatenate([np.full((50, 2), 0.5), np.eye(6)[rng.integers(0, 4, 50)]], axis=1)
    s1 = score(model, info2, *poses, meta)
    s2 = score(*load_model(out), *poses, meta)
    assert np.array_equal(s1[0], s2[0]) and np.array_equal(s1[1], s2[1])
    other = train_model(data, tmp_path / "other", TrainConfig(**FAST, seed=1))
    assert other["split_routes"] != info["split_routes"]


def test_ik_wrist_variant_reads_ik_from_g_f_seen_from_the_base_alone():
    """Variant ik_wrist (ours): its IK logit is the same for any pick pose, meta, and any turn of the place pose and
    G(f) about the base's z axis (joint 1); its COL logit, and main's IK logit, change with the pick pose."""
    from wgp.features import Normalization, encode, feature_spec
    from wgp.model import FeasibilityMLP
    from wgp.transforms import pose_mul

    norm = Normalization(cuboid_size=(0.143, 0.0915, 0.051), workspace=(0.0, 0.8, -0.6, 0.6))
    rng = np.random.default_rng(3)

    def poses(n, lo, hi):
        q = rng.normal(size=(n, 4))
        return np.concatenate([rng.uniform(lo, hi, (n, 3)), q / np.linalg.norm(q, axis=1, keepdims=True)], axis=1)

    T_W_Oi, T_Oi_G, T_W_Of = poses(64, [0.2, -0.5, 0.1], [0.7, 0.5, 0.2]), poses(64, -0.07, 0.07), poses(64, [0.2, -0.5, 0.1], [0.7, 0.5, 0.2])
    meta = np.concatenate([rng.uniform(0, 1, (64, 2)), np.eye(6)[rng.integers(0, 6, 64)]], axis=1)
    turned = pose_mul(np.stack([_z_turn(a) for a in rng.uniform(-np.pi, np.pi, 64)]), T_W_Of)
    other_pick, other_meta = poses(64, [0.2, -0.5, 0.1], [0.7, 0.5, 0.2]), meta[::-1].copy()

    def logits(variant, *candidate):
        spec = feature_spec(variant, "6d")
        torch.manual_seed(0)
        model = FeasibilityMLP(spec.dims).eval()
        blocks = {k: torch.from_numpy(v) for k, v in encode(spec, norm, *candidate).items()}
        with torch.no_grad():
            return model(blocks["pose"], blocks["corners"], blocks["meta"], blocks.get("ik_wrist")).numpy()

    base = logits("ik_wrist", T_W_Oi, T_Oi_G, T_W_Of, meta)
    moved = logits("ik_wrist", other_pick, T_Oi_G, turned, other_meta)
    np.testing.assert_allclose(moved[:, 0], base[:, 0], atol=1e-5)
    assert np.abs(logits("ik_wrist", other_pick, T_Oi_G, T_W_Of, meta)[:, 1] - base[:, 1]).max() > 1e-3
    main = logits("main", T_W_Oi, T_Oi_G, T_W_Of, meta)
    assert np.abs(logits("main", other_pick, T_Oi_G, T_W_Of, meta)[:, 0] - main[:, 0]).max() > 1e-3
    assert np.abs(logits("ik_wrist", T_W_Oi, poses(64, -0.07, 0.07), T_W_Of, meta)[:, 0] - base[:, 0]).max() > 1e-3


def test_the_ik_wrist_variant_is_trained_saved_and_reloaded(data, tmp_path):
    info = train_model(data, tmp_path / "w", TrainConfig(**{**FAST, "max_epochs": 3}, variant="ik_wrist"))
    model, info2 = load_model(tmp_path / "w")
    assert info2["feature"]["variant"] == "ik_wrist" and model.ik_tower is not None and model.heads.out_features == 1
    assert info["test_metrics"]["col"]["accuracy"] > 0.8  # the trunk still learns COL (the grasp face's parity)
    with pytest.raises(ConfigError, match="variant ik_wrist predicts IK from G\\(f\\) alone.*target 'gt'"):
        TrainConfig(variant="ik_wrist", target="gt")
    rng = np.random.default_rng(5)
    poses = [np.concatenate([rng.uniform(0, 0.5, (50, 3)), np.tile([0, 0, 0, 1.0], (50, 1))], axis=1) for _ in range(3)]
    meta = np.concatenate([np.full((50, 2), 0.5), np.eye(6)[rng.integers(0, 4, 50)]], axis=1)
    s1, s2 = score(model, info2, *poses, meta), score(*load_model(tmp_path / "w"), *poses, meta)
    assert np.array_equal(s1[0], s2[0]) and np.array_equal(s1[1], s2[1])


def test_a_named_trunk_is_trained_recorded_and_rebuilt(run, data, tmp_path):
    """`TrainConfig.trunk` sets the trunk's layers; run.json records it and `load_model` rebuilds that trunk (a run
    from before the setting loads with the default one; a run.json naming another trunk is refused)."""
    info = train_model(data, tmp_path / "wide", TrainConfig(**{**FAST, "max_epochs": 8}, trunk=(48, 24)))
    stored = json.loads((tmp_path / "wide" / "run.json").read_text())["train"]["trunk"]
    model, _ = load_model(tmp_path / "wide")
    widths = [m.out_features for m in model.trunk if isinstance(m, torch.nn.Linear)]
    assert stored == [48, 24] and widths == [48, 24] and info["test_metrics"]["ik"]["accuracy"] > 0.8
    out, _ = run
    old = tmp_path / "old"
    old.mkdir()
    (old / "model.pt").write_bytes((out / "model.pt").read_bytes())
    record = json.loads((out / "run.json").read_text())
    del record["train"]["trunk"]
    (old / "run.json").write_text(json.dumps(record))
    assert [m.out_features for m in load_model(old)[0].trunk if isinstance(m, torch.nn.Linear)] == [128, 128, 64]
    record["train"]["trunk"] = [48, 24]
    (old / "run.json").write_text(json.dumps(record))
    with pytest.raises(CheckpointError, match=r"does not match .* trunk \[48, 24\]"):
        load_model(old)
    for bad, message in (((), "trunk must be 1 to 8 layer widths"), ((64, 0), r"trunk\[1\] must be an integer in \[1, 4096\]"),
                         ("64", "trunk must be 1 to 8 layer widths")):
        with pytest.raises(ConfigError, match=message):
            TrainConfig(trunk=bad)


def test_exec_target_learns_the_pick_side_collisions(data, tmp_path):
    info = train_model(data, tmp_path / "exec", TrainConfig(**FAST, target="exec"))
    assert info["target_columns"] == ["y_ik_gt", "y_col_exec"]
    cols = open_dataset(data).to_numpy(["T_W_Oi", "y_col_gt", "y_col_exec"])
    assert (cols["y_col_exec"] != cols["y_col_gt"]).mean() > 0.2, "the synthetic pick-side hits change y_col_gt"
    assert info["test_metrics"]["col"]["accuracy"] > 0.95, info["test_metrics"]  # start y and target x: learnable


def test_route_disjoint_split():
    routes = np.random.default_rng(0).integers(0, 30, 5000)
    split = route_split(routes, (0.8, 0.1, 0.1), seed=3)
    sets = {k: set(routes[v].tolist()) for k, v in split.items()}
    assert not (sets["train"] & sets["test"]) and not (sets["train"] & sets["val"]) and not (sets["val"] & sets["test"])
    assert sorted(np.concatenate(list(split.values()))) == list(range(5000))
    assert 0.7 < len(split["train"]) / 5000 < 0.9 and all(len(v) for v in split.values())
    with pytest.raises(DatasetError, match="at least 3 routes"):
        route_split(np.zeros(10, int), (0.8, 0.1, 0.1), 0)


def test_masked_targets_do_not_reach_the_loss():
    y = torch.tensor([[1, UNKNOWN], [0, 1], [UNKNOWN, 0]], dtype=torch.int8)
    w = _class_weights(y.numpy())
    logits = torch.zeros(3, 2, requires_grad=True)
    loss = _loss(logits, y, w)
    loss.backward()
    assert logits.grad[0, 1] == 0 and logits.grad[2, 0] == 0 and (logits.grad[[0, 1], 0] != 0).all()
    moved = logits.detach().clone()
    moved[0, 1], moved[2, 0] = 50.0, -50.0  # any value at a masked entry
    assert torch.allclose(_loss(moved, y, w), loss)
    # each class of a head weighs n_known / (2 n_class): IK has one 1 and one 0 known -> both 1
    np.testing.assert_allclose(w.numpy(), [[1.0, 1.0], [1.0, 1.0]])


def test_bad_config_and_checkpoints(run, data, tmp_path):
    out, _ = run
    with pytest.raises(ConfigError, match="target must be one of"):
        TrainConfig(target="x")
    with pytest.raises(ConfigError, match="split must be three fractions"):
        TrainConfig(split=(0.5, 0.2, 0.2))
    with pytest.raises(CheckpointError, match="already holds a trained model"):
        train_model(data, out, TrainConfig(**FAST))
    with pytest.raises(CheckpointError, match="not a trained run: run.json is missing"):
        load_model(tmp_path)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "model.pt").write_bytes((out / "model.pt").read_bytes())
    info = json.loads((out / "run.json").read_text())
    info["feature"]["variant"] = "a1"  # the weights are of main: 24 corner inputs more
    (bad / "run.json").write_text(json.dumps(info))
    with pytest.raises(CheckpointError, match="does not match its feature variant a1"):
        load_model(bad)
    info = json.loads((out / "run.json").read_text())
    info["normalization"]["cuboid_size"] = [0.2, 0.1, 0.05]
    (bad / "run.json").write_text(json.dumps(info))
    with pytest.raises(CheckpointError, match="was trained with"):
        evaluate(bad, data)
    assert evaluate(out, data)["ik"]["accuracy"] > 0.95


def test_cli_defaults_build_the_library_defaults():
    """`wgp train` and `wgp ablate` with no options train what `TrainConfig()` names (the CLI writes its defaults
    again so that it need not import torch: this keeps the two copies equal)."""
    import inspect

    from cli import learn

    for command in (learn.train, learn.ablate):
        given = {name: p.default.default for name, p in inspect.signature(command).parameters.items()}
        cfg = learn._config(given.get("variant", learn.Variant.main), given.get("rot", learn.Rot.sixd), given["target"],
                            given["seed"], given["epochs"], given["patience"], given["batch_size"], given["threads"],
                            given["split"], given["stop_on"], given["base_turn"], given["cuboid_symmetry"], given.get("trunk"))
        assert cfg == TrainConfig(), command.__name__


def test_cli_ablate_on_a_quick_preset_dataset_writes_table2(tmp_path):
    """`wgp label --preset quick`, `wgp exec-sim` of 3 candidates, then `wgp ablate` in CI size: six runs and
    Table 2 (md + csv); rerun with `--exec`, it adds the trajectory half without retraining; with other settings, it
    refuses."""
    import csv
    import subprocess
    import sys

    wgp = [sys.executable, "-c", "from cli.main import app; app()"]
    data, out = tmp_path / "quick", tmp_path / "abl"
    subprocess.run([*wgp, "label", "--out", str(data)], check=True, capture_output=True, timeout=600)
    ex = subprocess.run([*wgp, "exec-sim", "--data", str(data), "--n", "3", "--out", str(tmp_path / "exec")],
                        capture_output=True, text=True, timeout=600)
    assert ex.returncode == 0, ex.stderr
    ablate = [*wgp, "ablate", "--data", str(data), "--out", str(out), "--epochs", "8", "--batch-size", "512"]
    r = subprocess.run(ablate, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert all(row["trajectory_ik"] == "" for row in csv.DictReader(open(out / "table2.csv")))
    weights = {p.parent.name: p.read_bytes() for p in out.glob("*/model.pt")}
    r = subprocess.run([*ablate, "--exec", str(tmp_path / "exec")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert {p.parent.name: p.read_bytes() for p in out.glob("*/model.pt")} == weights, "a trained run was retrained"
    other = subprocess.run([*ablate[:-4], "--epochs", "9", "--batch-size", "512"], capture_output=True, text=True, timeout=600)
    assert other.returncode == 2 and "max_epochs differ" in other.stderr and other.stderr.count("\n") == 1, other.stderr
    rows = list(csv.DictReader(open(out / "table2.csv")))
    assert [row["run"] for row in rows] == ["main-6d", "a1-6d", "a2-6d", "a3-6d", "a4-6d", "main-quat"]
    assert [int(row["dims"]) for row in rows] == [59, 35, 50, 51, 59, 53]
    assert all(0.5 < float(row["ik"]) <= 1 for row in rows)
    assert all(0 <= float(row["trajectory_ik"]) <= 1 for row in rows)
    assert all(not (float(row["trajectory_col"]) < 0 or float(row["trajectory_col"]) > 1) for row in rows)  # NaN: none ran
    table = (out / "table2.md").read_text()
    assert "| main-quat | Abs | ✓ | ✓ | Pick | 53 |" in table and "0.982" in table and "0.899" in table  # next to the paper's
    pose = subprocess.run([*wgp, "train", "--data", str(data), "--out", str(tmp_path / "pose"), "--split", "pose", "--epochs",
                           "2", "--batch-size", "512"], capture_output=True, text=True, timeout=600)
    assert pose.returncode == 0, pose.stderr
    info = json.loads((tmp_path / "pose" / "run.json").read_text())  # no test row's pick or place episode seen in training
    assert info["train"]["split_kind"] == "pose" and info["split_routes"] is None
    assert info["test_overlap"] == {"place_episodes_seen": 0.0, "pick_episodes_seen": 0.0}
    bad = subprocess.run([*wgp, "evaluate", "--ckpt", str(out / "main-6d"), "--data", str(tmp_path / "missing")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [f"error: {tmp_path / 'missing'} is not a wgp label dataset: no manifest.json"]


def test_score_pool_ranks_the_grasps_the_labels_favour(run):
    """On the synthetic set COL = 1 on even faces: the top 3 of a pool are even-face grasps, combined by product."""
    from wgp.grasps import generate_grasps
    from wgp.ranking import rank_pool, surviving_pool

    model, info = load_model(run[0])
    grasps = generate_grasps()
    T_W_Oi, T_W_Of = np.array([0.3, 0.0, 0.15, 0, 0, 0, 1.0]), np.array([0.6, 0.2, 0.15, 0, 0, 0, 1.0])  # x > 0.4: IK = 1
    scores = score_pool(model, info, T_W_Oi, T_W_Of, grasps)
    p_ik, p_col = score(model, info, np.tile(T_W_Oi, (len(grasps), 1)), grasps.T_O_G, np.tile(T_W_Of, (len(grasps), 1)), grasps.meta)
    np.testing.assert_allclose(scores, p_ik * p_col, rtol=1e-6)
    top = rank_pool(scores, surviving_pool(grasps.face, 1), k=3)
    assert (grasps.face[top] % 2 == 0).all() and (grasps.face[top] != 1).all()


def test_train_killed_and_rerun_ends_with_the_weights_of_an_uninterrupted_run(tmp_path):
    """`wgp train` killed (SIGKILL) after a few epochs, then the same command again: it resumes from checkpoint.pt
    and ends with the weights and history of a run never interrupted. Other settings are refused."""
    import os
    import signal
    import subprocess
    import sys
    import time

    data = synthetic_dataset(tmp_path / "big", n=40000)
    args = ["--data", str(data), "--epochs", "12", "--batch-size", "256", "--threads", "1"]
    reference = train_model(data, tmp_path / "ref", TrainConfig(max_epochs=12, batch_size=256, threads=1))
    wgp = [sys.executable, "-c", "from cli.main import app; app()", "train"]
    out = tmp_path / "run"
    proc = subprocess.Popen([*wgp, *args, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        ckpt = out / "checkpoint.pt"
        try:
            if ckpt.exists() and len(torch.load(ckpt, weights_only=True)["history"]) >= 3:
                break
        except Exception:  # being replaced right now
            pass
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "model.pt").exists(), "the training ended before it could be interrupted"
    epochs_done = len(torch.load(out / "checkpoint.pt", weights_only=True)["history"])
    assert 3 <= epochs_done < len(reference["history"])
    other = subprocess.run([*wgp, *args[:-4], "--batch-size", "128", "--threads", "1", "--out", str(out)],
                           capture_output=True, text=True, timeout=300)
    assert other.returncode == 2 and "interrupted training with other settings" in other.stderr, other.stderr
    again = subprocess.run([*wgp, *args, "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    a, b = torch.load(tmp_path / "ref" / "model.pt", weights_only=True), torch.load(out / "model.pt", weights_only=True)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert file_sha256(tmp_path / "ref" / "model.pt") == file_sha256(out / "model.pt"), "same weights, other bytes"
    resumed = json.loads((out / "run.json").read_text())
    drop = lambda h: [{k: v for k, v in r.items() if k != "seconds"} for r in h]  # noqa: E731
    assert drop(resumed["history"]) == drop(reference["history"]) and resumed["test_metrics"] == reference["test_metrics"]
    assert not (out / "checkpoint.pt").exists()


def test_weights_repeat_at_each_thread_count_and_the_count_is_recorded(data, tmp_path):
    """Two trainings at 1 thread give the same weights bit for bit, and so do two at 2; run.json records the count
    and the caller's torch thread count is restored."""
    before = torch.get_num_threads()
    cfg = dict(FAST, max_epochs=6)
    for threads in (1, 2):
        runs = [train_model(data, tmp_path / f"t{threads}-{k}", TrainConfig(**cfg, threads=threads)) for k in range(2)]
        a, b = (torch.load(tmp_path / f"t{threads}-{k}" / "model.pt", weights_only=True) for k in range(2))
        assert all(torch.equal(a[k], b[k]) for k in a), threads
        assert [r["resolved"]["threads"] for r in runs] == [threads, threads]
        assert torch.get_num_threads() == before


def test_a_small_training_split_still_takes_min_steps_an_epoch(data, tmp_path):
    """4,800-odd training rows at batch 4096 would be 2 steps an epoch: the batch shrinks to keep 32, and 8 epochs
    then learn the synthetic rule that 2 steps an epoch cannot."""
    cfg = dict(FAST, max_epochs=8, warmup_epochs=1, batch_size=4096)
    info = train_model(data, tmp_path / "small", TrainConfig(**cfg))
    n_train = info["split_rows"]["train"]
    assert info["resolved"]["batch_size"] == -(-n_train // 32) and info["resolved"]["steps_per_epoch"] == 32
    starved = train_model(data, tmp_path / "starved", TrainConfig(**cfg, min_steps=1))
    assert starved["resolved"]["steps_per_epoch"] == 2
    assert info["test_metrics"]["col"]["balanced_accuracy"] > 0.95 > starved["test_metrics"]["col"]["balanced_accuracy"]


def _pose_keys(rng, n, poses):
    """Random rows over `poses` (P, 3) (pedestal, face, spin) at both ends, with grasps 0..5 on faces grasp // 2."""
    i, f, g = rng.integers(0, len(poses), n), rng.integers(0, len(poses), n), rng.integers(0, 6, n)
    keys = {c: poses[i, k] for k, c in enumerate(("pedestal_i", "support_face_i", "spin_i"))}
    keys.update({c: poses[f, k] for k, c in enumerate(("pedestal_f", "support_face_f", "spin_f"))})
    keys.update(grasp_id=g, grasp_face=g // 2)
    return keys, i, f


def test_pose_split_holds_out_whole_poses_at_both_ends():
    rng = np.random.default_rng(0)
    poses = np.stack([rng.integers(0, 16, 400), rng.integers(0, 6, 400), rng.uniform(0, 6.28, 400)], axis=1)
    poses = np.unique(poses, axis=0)
    keys, i, f = _pose_keys(rng, 20000, poses)
    split = pose_split(keys, (0.8, 0.1, 0.1), seed=3)
    seen = {name: set(i[rows]) | set(f[rows]) for name, rows in split.items()}
    assert not (seen["test"] & seen["train"]) and not (seen["val"] & seen["train"]) and not (seen["val"] & seen["test"])
    n = {name: len(rows) for name, rows in split.items()}
    kept = sum(n.values())
    assert 0.3 < kept / 20000 < 0.6  # rows whose two poses fall in different splits are left out
    assert abs(n["train"] / kept - 0.8) < 0.06 and abs(n["test"] / kept - 0.1) < 0.04
    again = pose_split(keys, (0.8, 0.1, 0.1), seed=3)
    assert all(np.array_equal(split[k], again[k]) for k in split)
    assert not np.array_equal(pose_split(keys, (0.8, 0.1, 0.1), seed=4)["test"], split["test"])
    overlap = split_overlap(keys, split["train"], split["test"])
    assert overlap == {"place_episodes_seen": 0.0, "pick_episodes_seen": 0.0}
    assert split_overlap(keys, np.arange(20000), split["test"])["place_episodes_seen"] == 1.0


def test_lookup_baseline_reads_the_finest_level_training_saw():
    # place episodes: (pedestal_f, face_f, spin_f, grasp); coarse level (pedestal_f, face_f, grasp face)
    keys = {"pedestal_i": np.zeros(7), "support_face_i": np.zeros(7), "spin_i": np.zeros(7),
            "pedestal_f": np.array([1, 1, 1, 1, 2, 1, 3]), "support_face_f": np.zeros(7),
            "spin_f": np.array([0.5, 0.5, 0.5, 0.7, 0.5, 0.5, 0.5]), "grasp_id": np.array([0, 0, 0, 1, 0, 1, 0]),
            "grasp_face": np.array([0, 0, 0, 0, 0, 0, 0])}
    y = np.array([[1, 1], [1, 0], [0, -1], [0, 0], [1, 1], [0, 1], [1, 0]], np.int8)
    train, test = np.array([0, 1, 2, 3, 4]), np.array([1, 5, 6])
    # test row 1: its exact episode (1, 0, 0.5, 0) holds rows 0-2: IK 2/3, COL 1/2 (row 2's COL unknown)
    # test row 5: episode (1, 0, 0.5, 1) unseen, coarse (1, 0, face 0) holds rows 0-3: IK 2/4, COL 1/3
    # test row 6: pedestal 3 unseen at both levels: overall training rate IK 3/5, COL 2/4
    np.testing.assert_allclose(lookup_scores(keys, y, train, test), [[2 / 3, 1 / 2], [2 / 4, 1 / 3], [3 / 5, 2 / 4]])
    m = lookup_baseline(keys, y, train, test)
    assert m["ik"]["n"] == 3 and m["col"]["n"] == 3


def _z_turn(angle) -> np.ndarray:
    return np.array([0.0, 0.0, 0.0, 0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


def test_about_z_axis_forgets_the_azimuth_and_nothing_else():
    from wgp.transforms import about_z_axis, pose_mul, quat_to_matrix

    # (0, 0.5, 0.2) turned a quarter about z from (0.5, 0, 0.2): both read (0.5, 0.2) and the same rotation
    a = np.array([0.5, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0])
    b = pose_mul(_z_turn(np.pi / 2), a)
    np.testing.assert_allclose(b[:3], [0.0, 0.5, 0.2], atol=1e-12)
    (rh_a, R_a), (rh_b, R_b) = about_z_axis(a), about_z_axis(b)
    np.testing.assert_allclose([rh_a, rh_b], [[0.5, 0.2], [0.5, 0.2]], atol=1e-12)
    np.testing.assert_allclose(R_a, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R_b, np.eye(3), atol=1e-12)
    rng = np.random.default_rng(2)
    q = rng.normal(size=(50, 4))
    poses = np.concatenate([rng.uniform(-0.8, 0.8, (50, 3)), q / np.linalg.norm(q, axis=1, keepdims=True)], axis=1)
    turned = pose_mul(np.stack([_z_turn(t) for t in rng.uniform(-np.pi, np.pi, 50)]), poses)
    for x, y in zip(about_z_axis(poses), about_z_axis(turned)):
        np.testing.assert_allclose(x, y, atol=1e-9)
    tilted = pose_mul(poses, np.array([0.0, 0.0, 0.0, np.sin(0.1), 0.0, 0.0, np.cos(0.1)]))  # a turn about the pose's own x
    assert np.all(np.abs(about_z_axis(tilted)[1] - about_z_axis(poses)[1]).max(axis=(1, 2)) > 0.05)
    on_x = poses.copy()
    on_x[:, 0], on_x[:, 1] = np.hypot(poses[:, 0], poses[:, 1]), 0.0  # azimuth 0: the rotation is read as it is
    np.testing.assert_allclose(about_z_axis(on_x)[1], quat_to_matrix(on_x[:, 3:]), atol=1e-12)
    # seen at a point of the pose's own frame: 0.2 m along its x, which points along world +y at (0.5, 0, 0.2), is
    # (0.5, 0.2, 0.2), at distance √0.29 and azimuth atan(0.4); the rotation turns back by that azimuth, not zero
    along_y = np.array([0.5, 0.0, 0.2, 0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    (rh,), (R,) = about_z_axis(along_y[None], point=(0.2, 0.0, 0.0))
    np.testing.assert_allclose(rh, [np.sqrt(0.29), 0.2], atol=1e-12)
    np.testing.assert_allclose(R, quat_to_matrix(_z_turn(np.pi / 2 - np.arctan(0.4))[3:]), atol=1e-12)


def test_nearest_ik_coordinates_see_the_wrist_centre_of_the_panda():
    """A gripper at (0.5, 0, 0.2) approaching along world +x has its wrist centre 0.2104 m behind it (the hand's
    0.1034 m to the TCP and the flange's 0.107 m, panda.urdf): 0.2896 m from the base axis. Approaching along +y,
    the wrist sits at (0.5, −0.2104), √(0.5² + 0.2104²) out."""
    from wgp.transforms import quat_from_axis_angle

    along_x = np.array([0.5, 0.0, 0.2, *quat_from_axis_angle([0.0, 1.0, 0.0], np.pi / 2)])  # TCP z (approach) → +x
    along_y = np.array([0.5, 0.0, 0.2, *quat_from_axis_angle([1.0, 0.0, 0.0], -np.pi / 2)])  # TCP z → +y
    inputs = {"T_W_Of": np.stack([along_x, along_y]), "T_Oi_G": np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (2, 1))}
    coords = nearest_ik_coordinates(inputs)
    np.testing.assert_allclose(coords[:, :2] / NEAREST_POSITION_WEIGHT, [[0.2896, 0.2], [np.hypot(0.5, 0.2104), 0.2]],
                               atol=1e-6)


def test_nearest_ik_lookup_takes_the_nearest_training_row_seen_from_the_base():
    from wgp.transforms import pose_mul

    far = np.array([0.5, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0])
    spun = pose_mul(pose_mul(_z_turn(np.pi / 2), far), _z_turn(0.3))  # at (0, 0.5, 0.2), spun 0.3 rad more
    # training rows 0-2 (row 2: IK unknown, at test row 3's very pose); test row 3: row 0 turned a quarter about the
    # base, whose world rotation lies nearer row 1's; test row 4: row 1 turned by -2 rad, 1 cm farther out
    T_W_Of = np.stack([far, spun, pose_mul(_z_turn(np.pi / 2), far), pose_mul(_z_turn(np.pi / 2), far),
                       pose_mul(_z_turn(-2.0), spun * [1.02, 1.02, 1, 1, 1, 1, 1])])
    inputs = {"T_W_Of": T_W_Of, "T_Oi_G": np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (5, 1))}
    y = np.array([[1, 1], [0, 1], [-1, 1], [1, 0], [0, 0]], np.int8)
    train, test = np.array([0, 1, 2]), np.array([3, 4])
    gripper = nearest_ik_coordinates(inputs)
    np.testing.assert_allclose(nearest_ik_scores(gripper, y, train, test), [1.0, 0.0])
    m = nearest_ik_lookup(gripper, y, train, test)
    assert m["n"] == 2 and m["accuracy"] == 1.0
    y_flipped = y.copy()
    y_flipped[[0, 1], 0] = 1 - y_flipped[[0, 1], 0]
    np.testing.assert_allclose(nearest_ik_scores(gripper, y_flipped, train, test), [0.0, 1.0])


def test_early_stopping_on_balanced_accuracy_keeps_the_epoch_it_names(tmp_path):
    """stop_on=balanced_accuracy keeps the weights of the epoch with the best validation balanced accuracy (the saved
    model scores it again on the validation rows) and stops `patience` epochs later. On shuffled labels the model
    overfits, so that epoch is not the one of the least validation loss, which the default keeps."""
    data = synthetic_dataset(tmp_path / "shuffled", shuffle_labels=True)
    cfg = dict(FAST, max_epochs=30, patience=6, threads=1)
    infos = {m: train_model(data, tmp_path / m, TrainConfig(**cfg, stop_on=m)) for m in ("loss", "balanced_accuracy")}
    best = {m: info["best_epoch"] for m, info in infos.items()}
    history = infos["balanced_accuracy"]["history"]
    accuracy = [h["val_balanced_accuracy"] for h in history]
    assert best["balanced_accuracy"] == int(np.argmax(accuracy)) + 1 != best["loss"]
    assert best["loss"] == int(np.argmin([h["val_loss"] for h in infos["loss"]["history"]])) + 1
    assert len(history) == min(best["balanced_accuracy"] + cfg["patience"], cfg["max_epochs"])
    again = evaluate(tmp_path / "balanced_accuracy", data, split="val")
    assert np.mean([again[h]["balanced_accuracy"] for h in ("ik", "col")]) == pytest.approx(max(accuracy), abs=1e-12)
    assert json.loads((tmp_path / "balanced_accuracy" / "run.json").read_text())["train"]["stop_on"] == "balanced_accuracy"
    with pytest.raises(ConfigError, match="stop_on must be one of loss, balanced_accuracy"):
        TrainConfig(stop_on="accuracy")


def test_cli_patience_stops_that_many_epochs_after_the_best_and_is_recorded(tmp_path):
    """`wgp train --patience 2` on shuffled labels (the validation loss is least early, then rises): the run stops
    two epochs after its best one, long before the epoch budget, and run.json records the patience."""
    from wgp_cli import console_script

    data = synthetic_dataset(tmp_path / "shuffled", shuffle_labels=True)
    r = console_script(["train", "--data", str(data), "--out", str(tmp_path / "run"), "--epochs", "40", "--patience", "2",
                        "--batch-size", "512", "--threads", "1"])
    assert r.returncode == 0, r.stderr
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["train"]["patience"] == 2
    assert len(info["history"]) == info["best_epoch"] + 2 < 40


def test_base_turn_turns_both_poses_by_one_angle_and_masks_col(tmp_path):
    """`_augmented` with TrainConfig.base_turn: about half the rows come back encoded at poses turned about the
    base's z axis. Checked from the encodings alone: at both ends the radius and height stay, the azimuth moves by the
    same angle (at most base_turn), and the object's rotation turns with it (scipy's rotations, not wgp.transforms);
    the other rows and every IK target are unchanged, the turned rows' COL target is unknown."""
    from scipy.spatial.transform import Rotation

    from wgp.features import Normalization, encode, feature_spec
    from wgp.train import _augmented

    rng = np.random.default_rng(3)
    n = 400
    inputs = {k: np.concatenate([rng.uniform(lo, hi, (n, 3)), Rotation.random(n, random_state=k_ + 1).as_quat()], axis=1)
              for k_, (k, lo, hi) in enumerate((("T_W_Oi", 0.1, 0.6), ("T_Oi_G", -0.05, 0.05), ("T_W_Of", 0.1, 0.6)))}
    inputs["meta"] = np.concatenate([np.full((n, 2), 0.5), np.eye(6)[rng.integers(0, 6, n)]], axis=1)
    spec, norm = feature_spec("main", "6d"), Normalization((0.143, 0.0915, 0.051), (0.0, 0.6, -0.6, 0.6))
    blocks = {k: torch.from_numpy(v) for k, v in encode(spec, norm, *inputs.values()).items()}
    y = torch.from_numpy(rng.integers(0, 2, (n, 2)).astype(np.int8))
    rows = torch.from_numpy(rng.permutation(n)[:300])
    batch, target = _augmented(spec, norm, blocks, inputs, rows, y, TrainConfig(base_turn=0.6), torch.Generator().manual_seed(0))
    turned = (batch["pose"] != blocks["pose"][rows]).any(dim=1).numpy()
    assert 100 < turned.sum() < 200
    assert torch.equal(batch["pose"][~turned], blocks["pose"][rows][~turned])
    assert torch.equal(target[:, 0], y[rows, 0]) and torch.equal(target[~turned, 1], y[rows][~turned, 1])
    assert (target[turned, 1] == UNKNOWN).all()
    scale, centre = norm.world_scale, norm.world_centre
    angles = []
    for off, name in ((9, "T_W_Oi"), (18, "T_W_Of")):
        p = batch["pose"][turned, off:off + 3].double().numpy() * scale + centre
        p0 = inputs[name][rows.numpy()[turned], :3]
        assert np.allclose(np.hypot(p[:, 0], p[:, 1]), np.hypot(p0[:, 0], p0[:, 1]), atol=1e-6)
        assert np.allclose(p[:, 2], p0[:, 2], atol=1e-6)
        angle = np.angle(np.exp(1j * (np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(p0[:, 1], p0[:, 0]))))
        R = Rotation.from_rotvec(np.outer(angle, [0, 0, 1])) * Rotation.from_quat(inputs[name][rows.numpy()[turned], 3:])
        assert np.allclose(batch["pose"][turned, off + 3:off + 9].numpy(), R.as_matrix()[:, :, :2].transpose(0, 2, 1).reshape(-1, 6), atol=1e-6)
        angles.append(angle)
    assert np.allclose(angles[0], angles[1], atol=1e-6) and np.abs(angles[0]).max() <= 0.6 + 1e-6
    assert np.abs(angles[0]).max() > 0.4  # the angles spread over the range


def _grasped_candidates(n: int = 400):
    """(spec, norm, inputs, blocks, y, rows) of n random candidates with grasps of the default lattice, for `_augmented`:
    300 rows of a batch."""
    from scipy.spatial.transform import Rotation

    from wgp.features import Normalization, encode, feature_spec
    from wgp.grasps import generate_grasps

    rng = np.random.default_rng(4)
    g = generate_grasps().take(rng.integers(0, 72, n))
    inputs = {"T_W_Oi": np.concatenate([rng.uniform(0.1, 0.6, (n, 3)), Rotation.random(n, random_state=1).as_quat()], axis=1),
              "T_Oi_G": np.array(g.T_O_G),
              "T_W_Of": np.concatenate([rng.uniform(0.1, 0.6, (n, 3)), Rotation.random(n, random_state=2).as_quat()], axis=1),
              "meta": np.array(g.meta, np.float32)}
    spec, norm = feature_spec("main", "6d"), Normalization((0.143, 0.0915, 0.051), (0.0, 0.6, -0.6, 0.6))
    blocks = {k: torch.from_numpy(v) for k, v in encode(spec, norm, *inputs.values()).items()}
    y = torch.from_numpy(rng.integers(0, 2, (n, 2)).astype(np.int8))
    return spec, norm, inputs, blocks, y, torch.from_numpy(rng.permutation(n)[:300])


def test_cuboid_symmetry_moves_no_cuboid_and_no_gripper_and_keeps_every_target():
    """`_augmented` with TrainConfig.cuboid_symmetry: about three rows in four come back described in another of the
    cuboid's object frames. Checked from the encodings alone (scipy's rotations): each changed row's object rotation
    is the old one times a half turn about one of its axes (all three occur), the gripper's world pose (object pose ∘
    grasp, both decoded) is where it was, the corners are the same eight points, the grasped face (meta) has the same
    world normal; the other rows and every target are unchanged."""
    from scipy.spatial.transform import Rotation

    from wgp.train import _augmented

    spec, norm, inputs, blocks, y, rows = _grasped_candidates()
    size = np.asarray(norm.cuboid_size)
    batch, target = _augmented(spec, norm, blocks, inputs, rows, y, TrainConfig(cuboid_symmetry=True), torch.Generator().manual_seed(0))
    assert torch.equal(target, y[rows])
    changed = (batch["pose"] != blocks["pose"][rows]).any(dim=1).numpy()
    assert 190 < changed.sum() < 260
    for k in batch:
        assert torch.equal(batch[k][~changed], blocks[k][rows][~changed])

    def rotation(six):  # (m, 6) first two columns -> scipy rotation
        c0, c1 = six[:, :3], six[:, 3:]
        return Rotation.from_matrix(np.stack([c0, c1, np.cross(c0, c1)], axis=-1))

    r = rows.numpy()
    pose = batch["pose"].double().numpy()
    t_G, R_G = pose[:, :3] * size, rotation(pose[:, 3:9])
    half_turns = set()
    for off, name in ((9, "T_W_Oi"), (18, "T_W_Of")):
        t_O = pose[:, off:off + 3] * norm.world_scale + norm.world_centre
        R_O, R_O0 = rotation(pose[:, off + 3:off + 9]), Rotation.from_quat(inputs[name][r, 3:])
        turn = (R_O0.inv() * R_O).as_rotvec()
        angle = np.linalg.norm(turn, axis=1)
        assert np.allclose(angle[changed], np.pi, atol=1e-5) and np.allclose(angle[~changed], 0, atol=1e-5)
        axis = np.abs(turn[changed]) / np.pi
        assert np.allclose(axis.max(axis=1), 1, atol=1e-5)  # about one of the object's own axes
        half_turns |= set(axis.argmax(axis=1).tolist())
        G0 = Rotation.from_quat(inputs["T_Oi_G"][r, 3:])
        assert np.allclose(t_O + R_O.apply(t_G), inputs[name][r, :3] + R_O0.apply(inputs["T_Oi_G"][r, :3]), atol=1e-6)
        assert np.allclose((R_O * R_G).as_matrix(), (R_O0 * G0).as_matrix(), atol=1e-5)
    assert half_turns == {0, 1, 2}
    corners, corners0 = (b["corners"].double().numpy().reshape(-1, 8, 3) for b in (batch, {"corners": blocks["corners"][rows]}))
    assert np.allclose(np.linalg.norm(corners[:, :, None] - corners0[:, None], axis=-1).min(axis=2), 0, atol=1e-6)
    normals = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)  # +X -X +Y -Y +Z -Z
    face, face0 = batch["meta"][:, 2:].numpy().argmax(1), inputs["meta"][r, 2:].argmax(1)
    R_f, R_f0 = rotation(pose[:, 21:27]), Rotation.from_quat(inputs["T_W_Of"][r, 3:])
    assert np.allclose(R_f.apply(normals[face]), R_f0.apply(normals[face0]), atol=1e-5)
    assert (face != face0)[changed].mean() > 0.4
    eye = np.eye(3)  # L, S of each face for this cuboid (Algorithm 1: the longer and the shorter in-plane axis)
    L, S = eye[[1, 1, 0, 0, 0, 0]], eye[[2, 2, 2, 2, 1, 1]]

    def contact(R, meta, face):  # the lattice point the meta names, in the world (rotation only)
        c = 0.5 * size * normals[face] + ((meta[:, :1] - 0.5) * (L[face] @ size)[:, None] * L[face]
                                          + (meta[:, 1:2] - 0.5) * (S[face] @ size)[:, None] * S[face])
        return R.apply(c)
    assert np.allclose(contact(R_f, batch["meta"].double().numpy(), face), contact(R_f0, inputs["meta"][r], face0), atol=1e-6)


def test_base_turn_and_cuboid_symmetry_together_turn_the_gripper_and_mask_only_the_turned_rows():
    """`_augmented` with both (the pose-split recipe), from the encodings alone: about 3/4 of the rows change frame
    (the object's rotation turns by a half turn about one of its own axes, after any turn about the base), about
    half turn about the base, and those, and only those, have their COL target masked: the gripper's world pose at
    place (decoded: object pose ∘ grasp) keeps its distance from the base axis and height, and its azimuth moves on
    exactly the masked rows; IK targets are kept."""
    from scipy.spatial.transform import Rotation

    from wgp.train import _augmented

    spec, norm, inputs, blocks, y, rows = _grasped_candidates()
    size = np.asarray(norm.cuboid_size)
    batch, target = _augmented(spec, norm, blocks, inputs, rows, y, TrainConfig(base_turn=3.0, cuboid_symmetry=True),
                               torch.Generator().manual_seed(1))
    r = rows.numpy()
    pose = batch["pose"].double().numpy()
    c0, c1 = pose[:, 21:24], pose[:, 24:27]
    R_f = Rotation.from_matrix(np.stack([c0, c1, np.cross(c0, c1)], axis=-1))
    c0, c1 = pose[:, 3:6], pose[:, 6:9]
    R_G = Rotation.from_matrix(np.stack([c0, c1, np.cross(c0, c1)], axis=-1))
    grip = pose[:, 18:21] * norm.world_scale + norm.world_centre + R_f.apply(pose[:, :3] * size)
    grip0 = inputs["T_W_Of"][r, :3] + Rotation.from_quat(inputs["T_W_Of"][r, 3:]).apply(inputs["T_Oi_G"][r, :3])
    assert np.allclose(np.hypot(grip[:, 0], grip[:, 1]), np.hypot(grip0[:, 0], grip0[:, 1]), atol=1e-6)
    assert np.allclose(grip[:, 2], grip0[:, 2], atol=1e-6)
    moved = np.abs(np.angle(np.exp(1j * (np.arctan2(grip[:, 1], grip[:, 0]) - np.arctan2(grip0[:, 1], grip0[:, 0]))))) > 1e-4
    masked = (target[:, 1] == UNKNOWN).numpy()
    assert np.array_equal(moved, masked) and 100 < masked.sum() < 200
    assert torch.equal(target[:, 0], y[rows, 0]) and torch.equal(target[~masked, 1], y[rows][~masked, 1])
    R_f0 = Rotation.from_quat(inputs["T_W_Of"][r, 3:])
    gripper_turn = (R_f * R_G).inv() * R_f0 * Rotation.from_quat(inputs["T_Oi_G"][r, 3:])
    assert np.allclose(gripper_turn[~masked].magnitude(), 0, atol=1e-5)  # where not turned, the gripper's rotation stays
    frame = (R_f0.inv() * R_f)[~masked].magnitude()  # there the object's rotation changes by its frame alone
    assert np.allclose(np.minimum(frame, np.abs(frame - np.pi)), 0, atol=1e-5) and 0.6 < (frame > 1).mean() < 0.9


@pytest.mark.parametrize("setting,value", [("base_turn", 0.5), ("cuboid_symmetry", True)])
def test_augmented_training_repeats_and_is_recorded(data, tmp_path, setting, value):
    """A training with an augmentation gives the same weights twice, other weights than without it, and run.json
    records it."""
    cfg = dict(FAST, max_epochs=4, threads=1)
    for k in range(2):
        train_model(data, tmp_path / f"aug{k}", TrainConfig(**cfg, **{setting: value}))
    train_model(data, tmp_path / "plain", TrainConfig(**cfg))
    a, b, c = (torch.load(tmp_path / r / "model.pt", weights_only=True) for r in ("aug0", "aug1", "plain"))
    assert all(torch.equal(a[k], b[k]) for k in a) and not all(torch.equal(a[k], c[k]) for k in a)
    assert json.loads((tmp_path / "aug0" / "run.json").read_text())["train"][setting] == value
    with pytest.raises(ConfigError, match=r"base_turn must be in \[0, 3.14159\], got 4.0"):
        TrainConfig(base_turn=4.0)
    with pytest.raises(ConfigError, match="cuboid_symmetry must be True or False, got 'yes'"):
        TrainConfig(cuboid_symmetry="yes")


def test_dropout_keeps_each_unit_with_probability_1_minus_p_and_scales_it():
    """`wgp.model.Dropout` against the definition (what `nn.Dropout` computes): in training each element is zeroed
    with probability p (binomial 5-sigma band) or scaled by 1/(1 - p), the gradient passes through the same mask;
    in eval mode it is the identity."""
    from wgp.model import Dropout

    torch.manual_seed(0)
    x = torch.rand(2000, 64) + 0.5
    x.requires_grad_(True)
    drop = Dropout(0.1)
    out = drop(x)
    kept = out != 0
    n = x.numel()
    assert abs(int((~kept).sum()) - 0.1 * n) < 5 * (n * 0.1 * 0.9) ** 0.5
    assert torch.allclose(out[kept], x[kept] / 0.9)
    out.sum().backward()
    assert torch.allclose(x.grad, kept.float() / 0.9)
    assert not torch.equal(drop(x), drop(x))  # a new mask each call
    drop.eval()
    assert torch.equal(drop(x), x)
