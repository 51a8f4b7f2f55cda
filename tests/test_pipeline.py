"""The label pipeline and `wgp label`: determinism across worker counts, resume, bad config, no silent overwrite
(killed workers and runs, changed shards, a full disk: tests/test_faults.py; bad CLI input: tests/test_bad_input.py).

These tests label with a stand-in labeller defined here (this module is importable as
`test_pipeline` in spawned workers and in the CLI subprocess), so they test the pipeline, not the
labels; `test_real_labeller_smoke` runs the real `wgp.labels` once on a tiny run.
"""

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from wgp.config import config_hash, config_to_dict, load_run_config, run_config_from_dict
from wgp.dataset import LABEL_COLUMNS, MANIFEST_NAME, open_dataset
from wgp.episodes import build_episodes
from wgp.errors import ConfigError, DatasetError, InputError
from wgp.grasps import generate_grasps
from wgp.pipeline import plan_run, run_label, shard_inputs
from wgp.scene import build_scene

STUB = "test_pipeline"



# ---- the stand-in labeller ---------------------------------------------------------------------

@dataclass
class StubContext:
    device: str
    timings: dict = field(default_factory=lambda: {"ik": 0.0, "collision": 0.0})


LABELLER_VERSION = 1


def label_definition(labels):
    """Stands for the library defaults a real labeller depends on: WGP_STUB_DEFINITION changes them."""
    return {"default": os.environ.get("WGP_STUB_DEFINITION", "a"), "margin": labels.margin}


def make_label_context(scene, *, template, labels, device="cpu"):
    if device != "cpu":
        raise InputError(f"stub labeller: no device {device!r}")
    return StubContext(device=device)


def label_shard(ctx, picks, pairs):
    """Deterministic fake labels from the candidate geometry; sleeps WGP_STUB_SLEEP s per shard."""
    time.sleep(float(os.environ.get("WGP_STUB_SLEEP", "0")))
    t0 = time.perf_counter()
    r = pairs["pick_row"]
    ik = (pairs["distance"] < 0.45) & (picks["support_face"][r] != 4)
    pt = pairs["ang_bin"] >= 3
    col = pairs["support_face"] % 2 == 1
    ctx.timings["ik"] += time.perf_counter() - t0
    return {
        "ik": ik,
        "pt_collision": pt,
        "col_collision": col,
        "y_ik": ik.astype(np.int8),
        "y_col": (~((ik & pt) | (~ik & col))).astype(np.int8),
        "y_ik_gt": (ik & (pairs["dist_bin"] < 2)).astype(np.int8),
        "y_col_gt": np.where(ik, ~pt, -1).astype(np.int8),
        "min_clearance": pairs["T_W_Of"][:, 2] - 0.1,
        "fail_segment": np.where(ik, -1, 4).astype(np.int8),
    }


# ---- helpers -------------------------------------------------------------------------------------

def _shard_digests(out: Path) -> dict:
    return {s["index"]: (s["rows"], s["sha256"]) for s in json.loads((out / MANIFEST_NAME).read_text())["shards"]}


def _tree(out: Path) -> dict:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


# ---- config ---------------------------------------------------------------------------------------

def test_config_layers_and_hash(tmp_path):
    toml = tmp_path / "run.toml"
    toml.write_text("shard_candidates = 60\n[episodes]\nmax_grasps = 6\nspin_count = 2\n")
    cfg = load_run_config(toml, preset="quick", seed=5, overrides={"episodes": {"spin_count": 1}})
    assert cfg.seed == 5 and cfg.shard_candidates == 60  # the seed argument over the preset's 0, the file over 2000
    assert cfg.episodes.pedestals == (9, 11, 12, 16) and cfg.pairing.pairs_per_pick == 16  # the preset's
    assert cfg.episodes.max_grasps == 6  # from the file, over the preset's 12
    assert cfg.episodes.spin_count == 1  # the overrides over the file's 2
    again = run_config_from_dict(json.loads(json.dumps(config_to_dict(cfg))))
    assert config_hash(again) == config_hash(cfg)
    assert config_hash(load_run_config(toml, seed=6, overrides={"episodes": {"spin_count": 1}})) != config_hash(cfg)
    assert config_hash(load_run_config(preset="tiny")) != config_hash(load_run_config(preset="quick"))


@pytest.mark.parametrize(
    "text, field_name",
    [
        ("[episodes]\nspin_count = 0\n", "episodes.spin_count"),
        ("[pairing]\npairs_per_pick = -1\n", "pairing.pairs_per_pick"),
        ("[pairing]\nno_such_key = 1\n", "pairing.no_such_key"),
        ("[nosection]\nx = 1\n", "nosection"),
        ("seed = -3\n", "seed"),
        ("[labels]\nmargin = 1.0\n", "labels.margin"),
        ("[episodes\n", "not valid TOML"),
    ],
)
def test_bad_config_names_the_field(tmp_path, text, field_name):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=field_name.replace(".", r"\.")):
        load_run_config(path)


def test_quick_preset_size():
    plan = plan_run(load_run_config(preset="quick"))
    # 4 pedestals × 4 supports × 3 spins = 48 orientations; of its 12 grasps (3 per face) the 3 on
    # the support face are rejected: 48 × 9 = 432 valid picks, × K = 16 = 6,912 if each reaches K.
    assert int(plan.picks.valid.sum()) == 432
    assert 6_000 <= plan.candidates <= 8_000
    assert set(plan.pairs.dist_bin.tolist()) == {0, 1, 2, 3}
    assert plan.shard_count >= 2


def test_paper_preset_samples_as_the_paper():
    cfg = load_run_config(preset="paper")
    assert cfg.episodes.support_faces == (0, 1, 2, 3, 4, 5)
    assert cfg.episodes.spin_mode.value == "random"
    assert cfg.scene.workspace_x[0] == 0.0  # the base (x = 0) on the top edge
    plan = plan_run(cfg)
    # The reachable span [0, 0.6] × [-0.6, 0.6] m in 0.2 m cells = 3 × 6 = 18, less the 2 cells under the base = 16.
    assert plan.scene.pedestal_count == 16
    assert plan.scene.pedestal_centers[:, 0].min() > 0.0  # no pedestal behind the base
    # 16 pedestals × 5 spins × (4 side supports × 54 grasps off the support face + 2 ±Z supports × 72)
    # = 28,800 valid picks; at K = 32 pairs each, ~0.92e6 candidates.
    assert int(plan.picks.valid.sum()) == 28_800
    assert 900_000 <= plan.candidates <= 1_050_000
    assert plan.config.shard_candidates == 5000


def test_paper_preset_spins_are_seeded():
    def spins(seed):
        cfg = load_run_config(preset="paper", seed=seed)
        scene = build_scene(cfg.scene)
        grasps = generate_grasps(cfg.grasps, scene.cuboid_size)
        return build_episodes(scene, grasps, cfg.episodes, seed=seed, role="pick").orientation_spin

    a, b, c = spins(0), spins(0), spins(1)
    assert a.shape == (30,)  # 6 faces × 5 spins
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.all((a >= 0) & (a < 2 * np.pi))


# ---- plan and shards -----------------------------------------------------------------------------

def test_shards_hold_whole_picks():
    plan = plan_run(load_run_config(preset="tiny"))
    bounds = plan.shard_bounds
    assert bounds[0] == 0 and bounds[-1] == plan.candidates and np.all(np.diff(bounds) > 0)
    cut = bounds[1:-1]
    assert np.all(plan.pairs.pick[cut] != plan.pairs.pick[cut - 1]), "a pick is split across shards"
    seen = []
    for i in range(plan.shard_count):
        picks, pairs, base = shard_inputs(plan, i)
        assert len(np.unique(picks["pick_id"])) == len(picks["pick_id"])
        np.testing.assert_array_equal(picks["pick_id"][pairs["pick_row"]], base["pick_id"])
        np.testing.assert_allclose(picks["T_W_Oi"][pairs["pick_row"]], base["T_W_Oi"])
        seen.append(picks["pick_id"])
    seen = np.concatenate(seen)
    assert len(np.unique(seen)) == len(seen), "a pick appears in two shards"


# ---- run_label ------------------------------------------------------------------------------------

def test_workers_1_and_2_give_identical_shards(tmp_path):
    cfg = load_run_config(preset="tiny")
    s1 = run_label(cfg, tmp_path / "w1", workers=1, labeller=STUB)
    s2 = run_label(cfg, tmp_path / "w2", workers=2, labeller=STUB)
    assert s1.candidates == s2.candidates == plan_run(cfg).candidates
    assert _shard_digests(tmp_path / "w1") == _shard_digests(tmp_path / "w2")
    assert s1.rate_ik == s2.rate_ik and s1.bins == s2.bins
    ds = open_dataset(tmp_path / "w2")
    ids = ds.to_numpy(["candidate_id"])["candidate_id"]
    np.testing.assert_array_equal(ids, np.arange(len(ids)))
    assert set(s1.timings) >= {"plan", "label", "io", "ik", "collision"}


def test_progress_and_rerun_skips_finished(tmp_path):
    cfg = load_run_config(preset="tiny")
    calls = []
    s = run_label(cfg, tmp_path / "o", labeller=STUB, progress=lambda d, t: calls.append((d, t)))
    assert calls[0] == (0, s.candidates) and calls[-1] == (s.candidates, s.candidates)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    entries = json.loads((tmp_path / "o" / MANIFEST_NAME).read_text())["shards"]
    assert all(e["label_seconds"] >= 0 for e in entries), "each shard records its labelling time"
    before = _tree(tmp_path / "o")
    calls.clear()
    again = run_label(cfg, tmp_path / "o", labeller=STUB, progress=lambda d, t: calls.append((d, t)))
    assert again.shards_skipped == again.shards and calls == [(s.candidates, s.candidates)]
    assert _tree(tmp_path / "o") == before


def test_different_run_is_refused_unless_overwrite(tmp_path):
    out = tmp_path / "o"
    run_label(load_run_config(preset="tiny"), out, labeller=STUB)
    before = _tree(out)
    other = load_run_config(preset="tiny", seed=1)
    with pytest.raises(DatasetError, match="different run.*--overwrite"):
        run_label(other, out, labeller=STUB)
    assert _tree(out) == before
    s = run_label(other, out, labeller=STUB, overwrite=True)
    assert json.loads((out / MANIFEST_NAME).read_text())["seed"] == 1
    assert s.shards_skipped == 0 and len(open_dataset(out)) == s.candidates


def test_changed_label_definition_is_refused_on_resume(tmp_path, monkeypatch):
    """A library default the labels depend on changes (same config, same hash): resuming is refused."""
    out = tmp_path / "o"
    run_label(load_run_config(preset="tiny"), out, labeller=STUB)
    before = _tree(out)
    monkeypatch.setenv("WGP_STUB_DEFINITION", "b")
    with pytest.raises(DatasetError, match=r"label_definition differ.*--overwrite"):
        run_label(load_run_config(preset="tiny"), out, labeller=STUB)
    assert _tree(out) == before
    assert json.loads((out / MANIFEST_NAME).read_text())["label_definition"] == {"default": "a", "margin": 0.025}


def test_foreign_directory_is_never_touched(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    for overwrite in (False, True):
        with pytest.raises(DatasetError, match="not empty"):
            run_label(load_run_config(preset="tiny"), out, labeller=STUB, overwrite=overwrite)
    assert _tree(out) == {"notes.txt": b"mine"}


def test_failure_before_the_first_shard_leaves_nothing(tmp_path):
    with pytest.raises(InputError, match="no device"):
        run_label(load_run_config(preset="tiny"), tmp_path / "o", labeller=STUB, device="cuda:9")
    assert not (tmp_path / "o").exists()
    with pytest.raises(ConfigError, match="workers"):
        run_label(load_run_config(preset="tiny"), tmp_path / "o", labeller=STUB, workers=0)
    assert not (tmp_path / "o").exists()


REAL = {"episodes": {"spin_count": 2, "max_grasps": 12}}  # over the tiny preset: 864 candidates


def _rows(path) -> dict:
    """The dataset's columns in candidate order (NaN-safe comparison of float columns via bytes)."""
    table = open_dataset(path).read()
    return {name: table.column(name).to_pylist() for name in table.column_names}


def test_real_labeller_smoke(tmp_path):
    """One small run through the real wgp.labels (Warp kernels on the CPU): it fills every schema column."""
    cfg = load_run_config(preset="tiny", overrides={"shard_candidates": 1000, "episodes": {"max_grasps": 2}})
    s = run_label(cfg, tmp_path / "o")
    ds = open_dataset(tmp_path / "o")
    cols = ds.to_numpy(["y_ik", "y_col", "ik", "pt_collision", "col_collision"])
    assert len(cols["y_ik"]) == s.candidates > 0
    np.testing.assert_array_equal(cols["y_ik"] == 1, cols["ik"])
    assert pq.read_schema(ds.shard_paths[0]).metadata[b"wgp.schema_version"] == b"2"
    table = ds.read()
    # unknown where there is no branch or no IK at G(f): null on some rows, never on all of them
    nullable = {"pt_collision", "col_collision", "q_waypoints", "min_clearance", "cond_max", "cond_G_f"}
    empty = [c for c in LABEL_COLUMNS if table.column(c).null_count == len(table)
             or c not in nullable and table.column(c).null_count]
    assert not empty, f"the real labeller does not return {empty}"
    for c in ("min_clearance", "cond_max", "cond_G_f"):  # unknown is an Arrow null, never a stored NaN
        assert not np.isnan(table.column(c).drop_null().to_numpy()).any(), c
    manifest = json.loads((tmp_path / "o" / MANIFEST_NAME).read_text())
    assert manifest["labeller_version"] >= 2 and manifest["label_definition"]["ik"]["fresh"]["pos_tol"] == 1e-3


def test_real_labeller_rows_do_not_depend_on_shard_size_or_workers(tmp_path):
    """The real labeller: shard_candidates 500 vs 2000 and --workers 1 vs 2 give identical rows."""
    small, big = (load_run_config(preset="tiny", overrides={**REAL, "shard_candidates": n}) for n in (500, 2000))
    a = run_label(small, tmp_path / "a", workers=1)
    b = run_label(big, tmp_path / "b", workers=2)
    assert a.shards > 1 and b.shards == 1 and a.candidates == b.candidates >= 600
    ra, rb = _rows(tmp_path / "a"), _rows(tmp_path / "b")
    for name in ra:
        assert ra[name] == rb[name] or np.array_equal(np.array(ra[name], dtype=float), np.array(rb[name], dtype=float),
                                                     equal_nan=True), name
    assert 0 < np.mean(ra["y_ik"]) < 1


def test_real_labeller_labels_depend_only_on_the_candidate(tmp_path):
    """Two runs of the real labeller under seeds 0 and 7 pair other places with the same picks; every candidate
    both hold (same ᵂT_Oi, ᴼT_G, ᵂT_Of) gets the same label columns, although its candidate_id differs."""
    overrides = {"shard_candidates": 1000, "episodes": {"spin_count": 2}}
    tables = {seed: open_dataset(run_label(load_run_config(preset="tiny", seed=seed, overrides=overrides),
                                           tmp_path / f"s{seed}").path).read()
              for seed in (0, 7)}

    def by_candidate(table):
        key = np.concatenate([np.asarray(table.column(c).to_pylist(), np.float64) for c in ("T_W_Oi", "T_Oi_G", "T_W_Of")],
                             axis=1)
        return {k.tobytes(): i for i, k in enumerate(key)}

    a, b = by_candidate(tables[0]), by_candidate(tables[7])
    shared = sorted(a.keys() & b.keys())
    assert 50 <= len(shared) < len(a)  # the seed changes the pairing, and many candidates recur
    ia, ib = [a[k] for k in shared], [b[k] for k in shared]
    ids_a = np.asarray(tables[0].column("candidate_id").to_pylist())[ia]
    ids_b = np.asarray(tables[7].column("candidate_id").to_pylist())[ib]
    assert (ids_a != ids_b).any()
    for name in LABEL_COLUMNS:
        va, vb = tables[0].column(name).take(ia).to_pylist(), tables[7].column(name).take(ib).to_pylist()
        assert va == vb or np.array_equal(np.array(va, dtype=float), np.array(vb, dtype=float), equal_nan=True), name
    assert 0 < np.mean(tables[0].column("y_col").to_pylist()) < 1


def test_a_cold_kernel_cache_is_announced(tmp_path):
    """`wgp.kernel_cache_is_cold` (behind `wgp label`'s first-run line) is True for an empty Warp cache and False once
    it holds the sweep kernels (a stand-in entry here: compiling them would take a minute)."""
    import os
    import subprocess
    import sys

    def cold() -> bool:
        env = {**os.environ, "WARP_CACHE_PATH": str(tmp_path)}
        r = subprocess.run([sys.executable, "-c", "import wgp; print(wgp.kernel_cache_is_cold())"], env=env,
                           capture_output=True, text=True, check=True)
        return r.stdout.strip().splitlines()[-1] == "True"

    assert cold()
    version_dirs = [p for p in tmp_path.iterdir() if p.is_dir()]  # Warp keeps one folder per Warp version
    (version_dirs[0] if version_dirs else tmp_path).joinpath("wp_warp_kernels.sweep_0123abcd").mkdir()
    assert not cold()
