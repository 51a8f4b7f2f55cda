"""The bad-input corpus (issue 13) through the real `wgp` CLI, and the security basics.

Every corpus case runs `wgp ...` in a process of its own and must give exactly one line on stderr naming
the problem, exit code 2, no traceback, no Warp "CUDA driver" text anywhere, nothing on stdout but
blank lines (no progress bar drawn first), and write nothing: the case's folder (inputs, any
pre-existing output) and the shared fixtures keep every file and byte. The cases run
in one module fixture (three at a time); each test checks one case's result. Each case's process is forked
from a forkserver that imported the CLI's modules once (tests/wgp_cli.py: the process sees what a fresh `wgp`
would, Warp not yet started); four cases run again through the console script in a fresh interpreter and must
give the same, and the console script itself runs in
test_a_run_with_worker_processes_prints_no_cuda_driver_warning and in tests/test_readme.py.

The robot model of `wgp label` / `exec-sim` is the installed Panda, not a user setting; the one
command that takes a user's URDF is `wgp robot --urdf`, so the URDF and mesh cases run there.
No run or exec config field holds a quaternion; a non-unit quaternion reaches wgp through a
dataset's poses, so that case is a dataset whose manifest hashes match its altered shards.

Security basics: the source scan fails on any deserialiser that can run code (pickle, allow_pickle,
read_pickle, torch.load without weights_only=True), eval/exec/shell=True/os.system, or a 0.0.0.0
bind; the crafted-pickle cases check that a checkpoint which would run a command is refused unrun.
The meshcat and Ray bindings to 127.0.0.1 are checked by tests/test_viewer.py and tests/test_ray.py.
"""

import json
import os
import pickle
import re
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import warp as wp

from wgp.runs import EXEC_MANIFEST
from wgp.config import load_run_config
from wgp.dataset import MANIFEST_NAME
from wgp.runs import file_sha256
from wgp.pipeline import run_label
from wgp.robot import panda_description_dir
from wgp.train import TrainConfig, train_model

from wgp_cli import ForkedWgp, console_script

REPO = Path(__file__).resolve().parent.parent
NO_CUDA = "cuda" if not wp.is_cuda_available() else "cuda:99"  # a CUDA device this machine does not have
_PANDA_URDF = Path("robots/panda_description/urdf/panda.urdf")
_PANDA_MESHES = Path("robots/panda_description/meshes/collision")


# ---- shared inputs (built once, never written by a case) ------------------------------------------

@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A real tiny label dataset, a main-6d model trained on it and an a1-6d one (another feature variant)."""
    root = tmp_path_factory.mktemp("base")
    run_label(load_run_config(preset="tiny"), root / "data")
    fast = {"max_epochs": 1, "warmup_epochs": 0, "batch_size": 64}
    train_model(root / "data", root / "main", TrainConfig(**fast))
    train_model(root / "data", root / "a1", TrainConfig(variant="a1", **fast))
    return root


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _rehash(data: Path, index: int) -> None:
    """Make the manifest's sha256 of shard `index` match its bytes again (a dataset altered by hand)."""
    manifest = json.loads((data / MANIFEST_NAME).read_text())
    entry = next(s for s in manifest["shards"] if s["index"] == index)
    entry["sha256"] = file_sha256(data / entry["file"])
    (data / MANIFEST_NAME).write_text(json.dumps(manifest))


def corrupt_shard(base, root, rehash=False) -> Path:
    """A copy of the dataset with bytes in the middle of shard 1 overwritten (and, if `rehash`, a manifest that agrees)."""
    data = _copy(base / "data", root / "data")
    shard = data / "shards" / "shard-00001.parquet"
    b = bytearray(shard.read_bytes())
    b[100:400] = b"\xab" * 300
    shard.write_bytes(bytes(b))
    if rehash:
        _rehash(data, 1)
    return data


def hash_mismatch(base, root) -> Path:
    """A copy of the dataset whose manifest lists another sha256 for shard 0."""
    data = _copy(base / "data", root / "data")
    manifest = json.loads((data / MANIFEST_NAME).read_text())
    manifest["shards"][0]["sha256"] = "0" * 64
    (data / MANIFEST_NAME).write_text(json.dumps(manifest))
    return data


def edited_manifest(base, root, edit) -> Path:
    """A copy of the dataset whose manifest `edit(manifest)` changed by hand (the shards untouched)."""
    data = _copy(base / "data", root / "data")
    manifest = json.loads((data / MANIFEST_NAME).read_text())
    edit(manifest)
    (data / MANIFEST_NAME).write_text(json.dumps(manifest))
    return data


def _cut_shards(m):
    m["shards"] = m["shards"][:1]


def _duplicate_shard(m):
    m["shards"] = [m["shards"][0], dict(m["shards"][0])] + m["shards"][2:]


def _outside_path(m):
    m["shards"][0]["file"] = "../data/shards/shard-00000.parquet"


def _edited_scene(m):
    m["config"]["scene"]["pedestal_height"] = 0.5


def _field(name, value):
    def edit(m):
        if value is _DROP:
            m.pop(name) if name in m else m["shards"][0].pop(name)
        elif name in m:
            m[name] = value
        else:
            m["shards"][0][name] = value
    return edit


_DROP = object()


def same_ids_twice(base, root) -> Path:
    """A copy of the dataset whose shard 1 is a renamed copy of shard 0 (manifest hashes and rows updated)."""
    data = _copy(base / "data", root / "data")
    shutil.copy(data / "shards" / "shard-00000.parquet", data / "shards" / "shard-00001.parquet")
    manifest = json.loads((data / MANIFEST_NAME).read_text())
    manifest["shards"][1]["rows"] = manifest["shards"][0]["rows"]
    (data / MANIFEST_NAME).write_text(json.dumps(manifest))
    _rehash(data, 1)
    return data


def nonunit_quat(base, root) -> Path:
    """A copy of the dataset whose T_W_Of quaternions all have norm 2 (manifest hashes updated)."""
    data = _copy(base / "data", root / "data")
    for entry in json.loads((data / MANIFEST_NAME).read_text())["shards"]:
        shard = data / entry["file"]
        table = pq.read_table(shard)
        i = table.schema.get_field_index("T_W_Of")
        poses = np.array(table.column(i).to_pylist())
        poses[:, 3:] *= 2.0
        table = table.set_column(i, table.schema.field(i), pa.array(poses.tolist(), type=table.schema.field(i).type))
        pq.write_table(table, shard, compression="zstd")
        _rehash(data, entry["index"])
    return data


def other_variant(base, root) -> Path:
    """A model run whose run.json says main-6d but whose model.pt is the a1-6d checkpoint."""
    run = _copy(base / "main", root / "mix")
    shutil.copy(base / "a1" / "model.pt", run / "model.pt")
    return run


def run_without(base, root, field) -> Path:
    """A model run whose run.json lacks `field`."""
    run = _copy(base / "main", root / "cut")
    info = json.loads((run / "run.json").read_text())
    info.pop(field)
    (run / "run.json").write_text(json.dumps(info))
    return run


def not_a_checkpoint(base, root) -> Path:
    run = _copy(base / "main", root / "junk")
    (run / "model.pt").write_text("not a checkpoint\n")
    return run


class _Crafted:
    """Unpickling runs `touch root/PWNED`: the file must never appear."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def crafted_pickle(base, root, *, zipped: bool) -> Path:
    """A run whose model.pt runs a command when unpickled: a raw pickle, or inside torch's zip format."""
    import torch

    run = _copy(base / "main", root / "evil")
    if zipped:
        torch.save({"weights": _Crafted(root / "PWNED")}, run / "model.pt")
    else:
        (run / "model.pt").write_bytes(pickle.dumps(_Crafted(root / "PWNED")))
    return run


def other_exec_run(root) -> Path:
    """`root` with root/out holding the manifest of an exec-sim run of other settings; returns `root`."""
    (root / "out").mkdir()
    (root / "out" / EXEC_MANIFEST).write_text(json.dumps({"format": "wgp-exec-sim", "identity": {"n": 99}, "shards": []}))
    return root


def robot_copy(root, edit=None) -> Path:
    """A copy of the Panda description laid out as package:// expects; `edit(dir)` breaks it; returns the URDF."""
    top = root / "robot"
    shutil.copytree(panda_description_dir(), top / "robots" / "panda_description")
    if edit is not None:
        edit(top)
    return top / _PANDA_URDF


def _edit_urdf(pattern, repl):
    def edit(top):
        urdf = top / _PANDA_URDF
        text, n = re.subn(pattern, repl, urdf.read_text(), count=1)
        assert n == 1, pattern
        urdf.write_text(text)

    return edit


def _text(root, name, content) -> Path:
    (root / name).write_text(content)
    return root / name


def _bytes(root, name, content: bytes) -> Path:
    (root / name).write_bytes(content)
    return root / name


def _toml(root, content) -> Path:
    return _text(root, "bad.toml", content)


# ---- the corpus: id -> (args(base, root) -> CLI arguments, phrase the one stderr line must contain) ---

def _label(b, r, *extra):
    return ["label", "--out", str(r / "out"), "--preset", "tiny", *extra]


def _label_cfg(content):
    return lambda b, r: ["label", "--out", str(r / "out"), "--config", str(_toml(r, content))]


def _train(data, r, *extra):
    return ["train", "--data", str(data), "--out", str(r / "out"), "--epochs", "1", "--batch-size", "64", *extra]


def _exec(data, r, *extra):
    return ["exec-sim", "--data", str(data), "--n", "1", "--out", str(r / "out"), *extra]


def _exec_cfg(content):
    return lambda b, r: _exec(b / "data", r, "--config", str(_toml(r, content)))


def _view(data, r, *extra):
    return ["view", "--data", str(data), "--candidate", "0", "--html", str(r / "view.html"), *extra]


def _compare(ckpt, r, *extra):
    return ["compare", "--ckpt", str(ckpt), "--trials", "1", "--out", str(r / "out"), *extra]


def _ablate(data, r, *extra):
    return ["ablate", "--data", str(data), "--out", str(r / "out"), "--epochs", "1", "--batch-size", "64", *extra]


def _report(data, r, *extra):
    return ["report", "--data", str(data), "--out", str(r / "out"), *extra]


def _rank(b, *extra):
    return ["rank", "--ckpt", str(b / "main"), *extra]


def _robot(urdf, *extra):
    return ["robot", "--urdf", str(urdf), "--batch", "10", *extra]


_MALFORMED = "seed = 1\n[episodes\n"
CASES = {
    # run config of `wgp label`
    "label-malformed-toml": (_label_cfg(_MALFORMED), "is not valid TOML"),
    "label-unknown-key": (_label_cfg("[pairing]\nfoo = 1\n"), "[pairing] must hold only the keys "),
    "label-toml-not-utf8": (lambda b, r: ["label", "--out", str(r / "out"), "--config",
                                          str(_bytes(r, "bad.toml", b"seed = 1\n# \xff\xfe\n"))], "not UTF-8 text (byte 11)"),
    "label-step-position-tiny": (_label_cfg("[template]\nstep_position = 1e-300\n"), "step_position must be in [0.001, 0.5] m"),
    "label-too-many-candidates": (_label_cfg("[episodes]\nspin_count = 360\n[pairing]\npairs_per_pick = 10000\n"),
                                  "could plan up to 691,200,000 candidates"),
    "label-too-many-pedestals": (_label_cfg("[scene]\nworkspace_x = [-5.0, 5.0]\nworkspace_y = [-5.0, 5.0]\n"
                                            "pedestal_size = [0.001, 0.001]\n"), "scene must have at most 10,000 pedestal cells"),
    "label-step-angle-tiny": (_label_cfg("[template]\nstep_angle = 1e-6\n"), "step_angle must be in [0.1°, π] rad"),
    "label-unknown-section": (_label_cfg("colour = 3\n"), "the run config must hold only the keys seed, shard_candidates, [scene], "),
    "label-wrong-type": (_label_cfg('[pairing]\npairs_per_pick = "many"\n'), "pairing.pairs_per_pick must be an integer in [1,"),
    "label-negative-size": (_label_cfg("shard_candidates = -5\n"), "shard_candidates must be an integer in [1,"),
    "label-negative-extent": (_label_cfg("[scene]\npedestal_size = [-0.2, 0.2]\n"), "scene.pedestal_size must be 2 numbers in (0,"),
    "label-nan": (_label_cfg("[labels]\nmargin = nan\n"), "labels.margin must be in [0, 0.05] m, got nan"),
    "label-config-missing": (lambda b, r: ["label", "--out", str(r / "out"), "--config", str(r / "none.toml")], "does not exist"),
    "label-config-is-a-folder": (lambda b, r: ["label", "--out", str(r / "out"), "--config", str(r)], "cannot be read"),
    "label-bad-backend": (lambda b, r: _label(b, r, "--backend", "spark"), "backend must be one of local, ray"),
    "label-device-cuda": (lambda b, r: _label(b, r, "--device", NO_CUDA), f"got '{NO_CUDA}' ("),
    "label-workers-0": (lambda b, r: _label(b, r, "--workers", "0"), "'--workers': Input should be greater than or equal to 1"),
    "label-workers-negative": (lambda b, r: _label(b, r, "--workers", "-3"), "'--workers': Input should be greater than or equal to 1"),
    "label-out-is-a-file": (lambda b, r: ["label", "--out", str(_text(r, "out", "mine\n")), "--preset", "tiny"],
                            "exists and is not a directory"),
    "label-out-holds-another-run": (lambda b, r: ["label", "--out", str(_copy(b / "data", r / "out")), "--preset", "tiny", "--seed", "3"], "pass --overwrite to replace it"),
    "label-out-holds-other-files": (lambda b, r: ["label", "--out", str(_text(r, "notes.txt", "mine\n").parent), "--preset", "tiny"], "is not empty and holds no wgp label dataset"),
    # `wgp train`
    "train-corrupt-shard": (lambda b, r: _train(corrupt_shard(b, r), r), "is corrupt: its sha256 does not match the manifest"),
    "train-hash-mismatch": (lambda b, r: _train(hash_mismatch(b, r), r), "is corrupt: its sha256 does not match the manifest"),
    "train-shards-cut": (lambda b, r: _train(edited_manifest(b, r, _cut_shards), r), "complete is True with 1 of"),
    "train-shard-listed-twice": (lambda b, r: _train(edited_manifest(b, r, _duplicate_shard), r), "shard index 0 is listed twice"),
    "train-shard-outside": (lambda b, r: _train(edited_manifest(b, r, _outside_path), r),
                            "shard 0 must be the file shards/shard-00000.parquet of the dataset"),
    "train-config-edited": (lambda b, r: _train(edited_manifest(b, r, _edited_scene), r), "does not match its config_hash"),
    "train-index-not-int": (lambda b, r: _train(edited_manifest(b, r, _field("index", "x")), r), "needs an integer index"),
    "train-rows-missing": (lambda b, r: _train(edited_manifest(b, r, _field("rows", _DROP)), r), "needs an integer index and rows"),
    "train-shards-null": (lambda b, r: _train(edited_manifest(b, r, _field("shards", None)), r), "shards must be a list"),
    "train-no-shards-total": (lambda b, r: _train(edited_manifest(b, r, _field("shards_total", _DROP)), r),
                              "shards_total must be a count"),
    "train-ids-twice": (lambda b, r: _train(same_ids_twice(b, r), r), "holds a candidate_id more than once"),
    "label-resume-shards-cut": (lambda b, r: ["label", "--out", str(edited_manifest(b, r, _cut_shards)), "--preset", "tiny"], "complete is True with 1 of"),
    "train-nonunit-quaternion": (lambda b, r: _train(nonunit_quat(b, r), r), "T_W_Of must have unit quaternions [qx, qy, qz, qw]"),
    "train-not-a-dataset": (lambda b, r: _train(r, r), "is not a wgp label dataset: no manifest.json"),
    "train-out-is-a-file": (lambda b, r: ["train", "--data", str(b / "data"), "--out", str(_text(r, "out", "mine\n"))],
                            "exists and is not a directory"),
    "train-out-holds-a-model": (lambda b, r: ["train", "--data", str(b / "data"), "--out", str(_copy(b / "main", r / "out"))],
                                "already holds a trained model; pass --overwrite"),
    "train-epochs-0": (lambda b, r: _train(b / "data", r, "--epochs", "0"), "'--epochs': Input should be greater than or equal to 1"),
    "train-negative-batch": (lambda b, r: _train(b / "data", r, "--batch-size", "-64"), "'--batch-size': Input should be greater"),
    "train-trunk-not-widths": (lambda b, r: _train(b / "data", r, "--trunk", "256,wide"), "--trunk must be comma-separated layer widths"),
    "train-trunk-zero": (lambda b, r: _train(b / "data", r, "--trunk", "256,0"), r"trunk[1] must be an integer in [1, 4096], got 0"),
    # `wgp exec-sim`
    "exec-malformed-toml": (_exec_cfg(_MALFORMED), "is not valid TOML"),
    "exec-unknown-key": (_exec_cfg("[planner]\nbogus = 1\n"), ", got planner.bogus"),
    "exec-wrong-type": (_exec_cfg('[sim]\ndt = "fast"\n'), "sim.dt must be a number in (0, 0.01] s"),
    "exec-negative": (_exec_cfg("[sim]\ncontrol_substeps = -3\n"), "sim.control_substeps must be an integer in [1,"),
    "exec-nan": (_exec_cfg("[sim]\ndt = nan\n"), "sim.dt must be in (0, 0.01] s, got nan"),
    "exec-corrupt-shard": (lambda b, r: _exec(corrupt_shard(b, r), r), "is corrupt: its sha256 does not match the manifest"),
    "exec-hash-mismatch": (lambda b, r: _exec(hash_mismatch(b, r), r), "is corrupt: its sha256 does not match the manifest"),
    "exec-nonunit-quaternion": (lambda b, r: _exec(nonunit_quat(b, r), r), "column T_W_Of must have unit quaternions [qx, qy, qz, qw]"),
    "exec-not-a-dataset": (lambda b, r: _exec(r, r), "is not a wgp label dataset: no manifest.json"),
    "exec-too-many": (lambda b, r: _exec(b / "data", r)[:4] + ["100000", "--out", str(r / "out")], "--n 100000 is more than the"),
    "exec-device-cuda": (lambda b, r: _exec(b / "data", r, "--device", NO_CUDA), f"got '{NO_CUDA}' ("),
    "exec-workers-0": (lambda b, r: _exec(b / "data", r, "--workers", "0"), "'--workers': Input should be greater than or equal to 1"),
    "exec-out-is-a-file": (lambda b, r: _exec(b / "data", _text(r, "out", "mine\n").parent), "exists and is not a directory"),
    "exec-out-holds-another-run": (lambda b, r: _exec(b / "data", other_exec_run(r)), "pass --overwrite"),
    # `wgp view`
    "view-corrupt-shard": (lambda b, r: _view(corrupt_shard(b, r), r), "is corrupt: its sha256 does not match the manifest"),
    "view-corrupt-shard-rehashed": (lambda b, r: _view(corrupt_shard(b, r, rehash=True), r), "cannot be read"),
    "view-hash-mismatch": (lambda b, r: _view(hash_mismatch(b, r), r), "is corrupt: its sha256 does not match the manifest"),
    "view-nonunit-quaternion": (lambda b, r: _view(nonunit_quat(b, r), r), "must have unit quaternions [qx, qy, qz, qw]"),
    "view-ckpt-other-variant": (lambda b, r: _view(b / "data", r, "--ckpt", str(other_variant(b, r))),
                                "model.pt does not match its feature variant main"),
    "view-ckpt-not-a-checkpoint": (lambda b, r: _view(b / "data", r, "--ckpt", str(not_a_checkpoint(b, r))),
                                   "model.pt is not a wgp checkpoint"),
    "view-ckpt-is-a-file": (lambda b, r: _view(b / "data", r, "--ckpt", str(b / "main" / "model.pt")), "cannot be read"),
    "view-html-is-a-folder": (lambda b, r: ["view", "--data", str(b / "data"), "--candidate", "0", "--html", str(r)],
                              "is a directory"),
    "view-html-not-html": (lambda b, r: ["view", "--data", str(b / "data"), "--candidate", "0", "--html", str(r / "v.txt")],
                           "must end in .html or .htm"),
    "view-screenshot-not-png": (lambda b, r: _view(b / "data", r, "--screenshot", str(r / "v.txt")), "must end in .png"),
    "train-out-empty": (lambda b, r: ["train", "--data", str(b / "data"), "--out", ""], "--out must not be empty"),
    "label-out-empty": (lambda b, r: ["label", "--out=", "--preset", "tiny"], "--out must not be empty"),
    # `wgp evaluate`, `wgp compare`: checkpoints, a crafted pickle among them
    "evaluate-crafted-pickle": (lambda b, r: ["evaluate", "--ckpt", str(crafted_pickle(b, r, zipped=False)), "--data",
                                              str(b / "data")], "model.pt is not a wgp checkpoint"),
    "evaluate-crafted-pickle-zip": (lambda b, r: ["evaluate", "--ckpt", str(crafted_pickle(b, r, zipped=True)), "--data",
                                                  str(b / "data")], "model.pt is not a wgp checkpoint"),
    "evaluate-run-without-feature": (lambda b, r: ["evaluate", "--ckpt", str(run_without(b, r, "feature")), "--data",
                                                   str(b / "data")], "feature missing or malformed"),
    "evaluate-json-is-a-folder": (lambda b, r: ["evaluate", "--ckpt", str(b / "main"), "--data", str(b / "data"), "--json",
                                                str(r)], "--json"),
    "compare-ckpt-other-variant": (lambda b, r: _compare(other_variant(b, r), r), "model.pt does not match its feature variant"),
    "compare-out-is-a-file": (lambda b, r: _compare(b / "main", _text(r, "out", "mine\n").parent), "exists and is not a directory"),
    "compare-free-spin-out-of-range": (lambda b, r: _compare(b / "main", r, "--free-spin", "400"), "--free-spin"),
    # `wgp rank`: poses typed in or read from a file
    "rank-pick-on-top-face": (lambda b, r: _rank(b, "--pick", "3:+Z:0", "--place", "3:+X:0"), "rests on +Z"),
    "rank-pose-unknown-face": (lambda b, r: _rank(b, "--pick", "3:+W:0", "--place", "3:+X:0"), "PEDESTAL:FACE:SPIN_DEG"),
    "rank-pose-six-numbers": (lambda b, r: _rank(b, "--pick", "0.5 0 0.2 0 0 1", "--place", "3:+X:0"), "must be 7 numbers"),
    "rank-nonunit-quaternion": (lambda b, r: _rank(b, "--pick", "0.3 0.1 0.2 0 0 0 2", "--place", "3:+X:0"),
                                "must have unit quaternions [qx, qy, qz, qw] (norm within ±0.001), got norm 2.000000"),
    "rank-nan-pose": (lambda b, r: _rank(b, "--pick", "nan 0.1 0.2 0 0 0 1", "--place", "3:+X:0"), "must hold finite poses, got nan"),
    "rank-outside-workspace": (lambda b, r: _rank(b, "--pick", "3.0 0.1 0.2 0 0 0 1", "--place", "3:+X:0"),
                               "outside the workspace"),
    "rank-pedestal-out-of-range": (lambda b, r: _rank(b, "--pick", "999:+X:0", "--place", "3:+X:0"), "the pedestal must be in"),
    "rank-k-above-the-pool": (lambda b, r: _rank(b, "--pick", "3:+X:0", "--place", "5:+X:0", "-k", "999"), "smallest pool"),
    "rank-no-place": (lambda b, r: _rank(b, "--pick", "3:+X:0"), "give --pick with --place"),
    "rank-queries-missing": (lambda b, r: _rank(b, "--queries", str(r / "none.csv")), "does not exist"),
    "rank-queries-not-json": (lambda b, r: _rank(b, "--queries", str(_text(r, "q.json", "[{"))), "is not valid JSON"),
    "rank-queries-bad-suffix": (lambda b, r: _rank(b, "--queries", str(_text(r, "q.txt", "x"))), "must end in .csv or .json"),
    "rank-queries-short-pose": (lambda b, r: _rank(b, "--queries", str(_text(r, "q.csv", "T_W_Oi,T_W_Of\n0 0 0,1 2 3\n"))),
                                "must be 7 numbers"),
    "rank-ckpt-missing": (lambda b, r: ["rank", "--ckpt", str(r / "none"), "--pick", "3:+X:0", "--place", "3:+X:0"],
                          "is not a trained run"),
    # `wgp ablate`, `wgp report`
    "ablate-out-is-a-file": (lambda b, r: _ablate(b / "data", _text(r, "out", "mine\n").parent), "exists and is not a directory"),
    "report-corrupt-shard": (lambda b, r: _report(corrupt_shard(b, r), r), "is corrupt: its sha256 does not match the manifest"),
    "report-out-is-a-file": (lambda b, r: _report(b / "data", _text(r, "out", "mine\n").parent), "exists and is not a report directory"),
    # the robot model: `wgp robot --urdf`
    "robot-urdf-missing": (lambda b, r: _robot(r / "none.urdf"), "URDF file not found"),
    "robot-urdf-not-xml": (lambda b, r: _robot(robot_copy(r, _edit_urdf(r"</robot>", "</robot><link"))), "is not valid XML"),
    "robot-urdf-joint-without-parent": (lambda b, r: _robot(robot_copy(r, _edit_urdf(r'<parent link="panda_link0" ?/>', ""))),
                                        "joint 'panda_joint1' is malformed"),
    "robot-urdf-non-numeric-limit": (lambda b, r: _robot(robot_copy(r, _edit_urdf(r'lower="[-0-9.]+"', 'lower="abc"'))),
                                     "is malformed (could not convert string to float: 'abc')"),
    "robot-mesh-missing": (lambda b, r: _robot(robot_copy(r, lambda t: (t / _PANDA_MESHES / "link3.stl").unlink())),
                           "link3.stl' not found"),
    "robot-mesh-corrupt": (lambda b, r: _robot(robot_copy(r, lambda t: (t / _PANDA_MESHES / "link3.stl").write_bytes(
        bytes(range(256)) * 2))), "link3.stl holds no valid triangles"),
    "robot-mesh-not-a-mesh": (lambda b, r: _robot(robot_copy(r, lambda t: (t / _PANDA_MESHES / "link3.stl").write_text(
        "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nendloop\nendfacet\nendsolid x\n"))), "link3.stl cannot be read"),
    "robot-device-cuda": (lambda b, r: ["robot", "--device", NO_CUDA], f"got '{NO_CUDA}' ("),
    "robot-device-unknown": (lambda b, r: ["robot", "--device", "tpu"], "device must be one of cpu"),
    "reach-plot-exists": (lambda b, r: (r / "map.png").write_bytes(b"keep") and ["reach", "--plot", str(r / "map.png")],
                          "map.png exists; pass --overwrite to replace it"),
    "reach-span-asymmetric": (lambda b, r: ["reach", "--workspace-y", "-0.2", "0.4"],
                              "the candidate span must have workspace_x[0] = 0 and a symmetric workspace_y"),
    "unknown-command": (lambda b, r: ["bogus"], "No such command 'bogus'"),
}


def _tree(path: Path) -> dict:
    """relative path -> file bytes (None for a folder) of everything under `path`."""
    return {str(p.relative_to(path)): None if p.is_dir() else p.read_bytes() for p in sorted(path.rglob("*"))}


@pytest.fixture(scope="module")
def cli(tmp_path_factory):
    """`cli(args)` runs `wgp ARGS` in a process forked from a forkserver with the commands' modules imported."""
    return ForkedWgp(tmp_path_factory.mktemp("cli-logs"))


@pytest.fixture(scope="module")
def results(base, cli, tmp_path_factory):
    """(case id -> (completed process, tree of its folder before, after); tree of `base` before, after; case id -> folder)."""
    base_before = _tree(base)
    roots = {name: tmp_path_factory.mktemp(name) for name in CASES}

    def run(name):
        args = CASES[name][0](base, roots[name])
        before = _tree(roots[name])
        return name, (cli(args), before, _tree(roots[name]))

    with ThreadPoolExecutor(max_workers=3) as pool:
        out = dict(pool.map(run, CASES))
    return out, base_before, _tree(base), roots


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_one_line_exit_2_and_writes_nothing(name, results):
    by_case, _, _, _ = results
    r, before, after = by_case[name]
    phrase = CASES[name][1]
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: ") and phrase in lines[0], r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    assert "Warp CUDA" not in r.stdout + r.stderr and "CUDA driver" not in r.stdout + r.stderr.replace(lines[0], ""), r.stderr
    assert r.stdout == "" and r.stderr.startswith("error: "), f"drawn before the error: {r.stdout!r} {r.stderr[:40]!r}"
    assert after == before, f"files changed: {sorted(set(after) ^ set(before)) or 'contents'}"
    assert not any(k.endswith("PWNED") for k in after), "a crafted pickle ran"


def test_shared_inputs_are_untouched(results):
    _, base_before, base_after, _ = results
    assert base_after == base_before


# ---- security basics ------------------------------------------------------------------------------

_UNSAFE = {
    r"\bpickle\.loads?\(": "pickle.load",
    r"\b(cloudpickle|dill|joblib|shelve|marshal)\.loads?\(": "another unpickler",
    r"allow_pickle\s*=\s*True": "np.load(allow_pickle=True)",
    r"\bread_pickle\(": "pd.read_pickle",
    r"\byaml\.(unsafe_)?load\(": "yaml.load",
    r"(?<![\w.])(eval|exec)\(": "eval / exec",
    r"shell\s*=\s*True": "subprocess(shell=True)",
    r"\bos\.system\(": "os.system",
    r"0\.0\.0\.0": "a server bound to every interface",
}


def _unsafe(text: str) -> list[str]:
    """What `text` (Python source) does unsafely: each `_UNSAFE` match, and each torch.load call without weights_only=True."""
    found = [what for pattern, what in _UNSAFE.items() for _ in re.finditer(pattern, text)]
    for call in re.finditer(r"torch\.load\(", text):
        depth = 0
        for end in range(call.end() - 1, len(text)):  # to the call's closing parenthesis
            depth += {"(": 1, ")": -1}.get(text[end], 0)
            if depth == 0:
                break
        if not re.search(r"weights_only\s*=\s*True", text[call.start():end]):
            found.append("torch.load without weights_only=True")
    return found


def test_source_has_no_unsafe_load_or_exec():
    """No deserialiser that runs code, no eval/exec/shell, no 0.0.0.0 bind; every torch.load passes weights_only=True."""
    paths = [p for top in ("wgp", "sims", "cli", "warp_kernels", "bench", "examples") for p in sorted((REPO / top).rglob("*.py"))]
    assert len(paths) > 50
    assert [f"{p.relative_to(REPO)}: {what}" for p in paths for what in _unsafe(p.read_text())] == []


def test_the_scan_finds_what_it_looks_for():
    """The scan flags each unsafe call it names (so an empty result above means something), and nothing safe."""
    unsafe = ["pickle.load(f)", "np.load(p, allow_pickle=True)", "pd.read_pickle(p)", "eval(s)", "os.system(c)",
              "subprocess.run(c, shell=True)", 'host="0.0.0.0"', "yaml.load(s)", "torch.load(p, map_location='cpu')",
              "torch.load(p, weights_only=False)", "torch.load(open(p), map_location=f(x))  # weights_only=True"]
    for text in unsafe:
        assert len(_unsafe(text)) == 1, text
    safe = ["model.eval()", "run_exec(x)", "pickle.dumps(x)", "torch.load(p, weights_only=True)",
            "torch.load(\n    f(p),\n    map_location='cpu',\n    weights_only=True,\n)"]
    for text in safe:
        assert _unsafe(text) == [], text


@pytest.mark.parametrize("name", ["label-malformed-toml", "label-device-cuda", "train-corrupt-shard", "unknown-command"])
def test_the_console_script_gives_what_the_forked_case_gave(name, base, results, tmp_path):
    """The corpus harness against the real thing: the same case through `wgp` in a fresh interpreter."""
    by_case, _, _, roots = results
    r = console_script(CASES[name][0](base, tmp_path))
    seen = lambda p, root: (p.returncode, p.stdout, p.stderr.replace(str(root), "ROOT"))  # noqa: E731
    assert seen(r, tmp_path) == seen(by_case[name][0], roots[name])


def test_a_run_with_worker_processes_prints_no_cuda_driver_warning(base, tmp_path):
    """Warp's native no-driver line is kept from the CLI process and from each label worker process."""
    r = console_script(["label", "--out", str(tmp_path / "out"), "--preset", "tiny", "--workers", "2"])
    assert r.returncode == 0, r.stderr
    assert r.stderr == "" and "CUDA" not in r.stdout, r.stderr
