"""The executed simulation end to end: hand-made candidates with known outcomes, then `wgp exec-sim` and
`wgp compare` through the real CLI on a tiny real dataset (kill and resume, a missing sim extra, Table 1;
bad input: tests/test_bad_input.py)."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from sims.compare import COMPARE_MANIFEST, METHODS, plan_compare
from sims.exec_sim import EXEC_MANIFEST, label_agreement, read_exec_results, trajectory_accuracy
from sims.execute import PHASES, Executor, exec_config_from_dict
from wgp.config import load_run_config
from wgp.dataset import open_dataset
from wgp.errors import ConfigError
from wgp.grasps import generate_grasps
from wgp.labels import LabelConfig, make_label_context
from wgp.pipeline import run_label
from wgp.scene import build_scene
from wgp.template import TemplateConfig
from wgp.train import TrainConfig, load_model, score_pool, train_model

REPO = Path(__file__).resolve().parent.parent
TINY_TOML = """
shard_candidates = 200
[episodes]
pedestals = [11, 16, 17]
spin_count = 1
max_grasps = 8
[pairing]
pairs_per_pick = 3
reuse_cap = 6
"""
_TIMING = ("planning_time", "physics_time")  # wall-clock columns: the only ones a rerun may change


@pytest.fixture(scope="module")
def scene():
    return build_scene()


@pytest.fixture(scope="module")
def executor(scene, robot):
    ctx = make_label_context(scene, template=TemplateConfig(), labels=LabelConfig(), robot=robot)
    return Executor(ctx, scene)


def _execute(executor, T_W_Oi, T_O_G, T_W_Of, seed=5):
    gate = executor.gate(np.array([1]), np.array([7]), T_W_Oi[None], T_O_G[None], T_W_Of[None])
    return executor.run(gate, 0, {"T_W_Oi": T_W_Oi, "T_O_G": T_O_G, "T_W_Of": T_W_Of}, seed)


def _grasp(face, width=None):
    g = generate_grasps()
    ok = (g.face == face) & (g.u_frac == 0.5) & (g.v_frac == 0.5) & (g.roll == 0.0)
    if width is not None:
        ok &= np.isclose(g.closing_width, width)
    return g.T_O_G[np.flatnonzero(ok)[0]]


# ---- hand-made candidates ---------------------------------------------------------------------------

def test_centred_top_grasp_places_the_object_at_its_target(executor, scene):
    """The cuboid stands on its -X face; a centred grasp of its top (+X) face carries it 0.28 m to another
    pedestal with the same orientation: it must arrive within the success tolerance, held by friction only."""
    T_i, T_f = scene.object_pose(16, 1, 0.3), scene.object_pose(11, 1, 0.3)
    rec, traj = _execute(executor, T_i, _grasp(0), T_f)
    assert rec["gate"] and rec["plan"] and rec["planner_calls"] >= 1, rec
    assert rec["failure"] == "none" and rec["success"], rec
    assert rec["e_t"] < 0.02 and rec["e_R"] < np.radians(10), rec
    final = traj["object_pose"][-1]
    assert np.linalg.norm(final[:3] - T_f[:3]) == pytest.approx(rec["e_t"], abs=1e-6)
    transit = traj["phase"] == PHASES.index("transit")
    assert transit.any() and traj["object_pose"][transit, 2].min() > T_i[2] + 0.1, "the object was not carried"
    assert set(np.unique(traj["phase"])) == set(range(len(PHASES)))
    assert len(traj["q"]) == len(traj["phase"]) == len(traj["object_pose"]) and executor.rate >= 30


def test_unreachable_target_is_rejected_by_the_gate_without_planning(executor, scene):
    T_f = scene.object_pose(11, 1, 0.3).copy()
    T_f[:3] = (1.6, 0.0, 0.3)  # twice the Panda's reach from its base
    rec, traj = _execute(executor, scene.object_pose(16, 1, 0.3), _grasp(0), T_f)
    assert rec["failure"] == "ik_gate" and not rec["gate"] and not rec["plan"]
    assert rec["planner_calls"] == 0 and rec["plan_states"] == 0 and traj is None


def test_finger_below_the_pedestal_tops_is_an_executed_collision(executor, scene):
    """The cuboid lies flat (0.051 m tall); a grasp of its +Y face closing vertically puts the lower finger
    below the zero-gap pedestal tops: the finger touches the neighbouring pedestal from P(i) on."""
    rec, traj = _execute(executor, scene.object_pose(16, 5, 0.3), _grasp(2, width=0.051), scene.object_pose(11, 5, 0.3))
    assert rec["gate"] and rec["plan"], rec
    assert rec["contact_robot_env"] and rec["failure"] == "collision" and not rec["success"], rec
    assert traj["contacts"][PHASES.index("approach_i") == traj["phase"]].any()


def test_exec_config_from_toml_layout():
    cfg = exec_config_from_dict({"cartesian_speed": 0.2, "sim": {"dt": 0.0005}, "planner": {"timeout": 1.0}})
    assert cfg.cartesian_speed == 0.2 and cfg.sim.dt == 0.0005 and cfg.planner.timeout == 1.0
    for bad, msg in (({"speed": 1}, "unknown key 'speed'"), ({"sim": {"dtt": 1}}, "sim.dtt"),
                     ({"position_tol": -1}, "exec.position_tol")):
        with pytest.raises(ConfigError, match=msg):
            exec_config_from_dict(bad)


# ---- the CLI on a tiny real dataset ----------------------------------------------------------------

@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("exec")
    (root / "tiny.toml").write_text(TINY_TOML)
    run_label(load_run_config(root / "tiny.toml"), root / "data")
    return root / "data"


@pytest.fixture(scope="module")
def model_run(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("model")
    train_model(data, out, TrainConfig(max_epochs=3, warmup_epochs=1, batch_size=256))
    return out


def _cli(*args) -> subprocess.Popen:
    wgp = Path(sys.executable).with_name("wgp")
    cmd = [str(wgp)] if wgp.is_file() else [sys.executable, "-m", "cli.main"]
    return subprocess.Popen([*cmd, *args], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _run_cli(*args, timeout=600) -> subprocess.CompletedProcess:
    p = _cli(*args)
    out, err = p.communicate(timeout=timeout)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def _rows(out: Path) -> dict:
    res = read_exec_results(out)
    return {k: v for k, v in res.items() if k not in _TIMING}


def _same(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in a:
        x, y = a[k], b[k]
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), k


def test_exec_sim_kill_and_resume_equals_an_uninterrupted_run(data, tmp_path):
    args = ("exec-sim", "--data", str(data), "--n", "4", "--shard-size", "1")
    full = tmp_path / "full"
    r = _run_cli(*args, "--out", str(full), "--workers", "2")
    assert r.returncode == 0, r.stderr
    assert "successful candidates" in r.stdout and "agreement" in r.stdout

    killed = tmp_path / "killed"
    p = _cli(*args, "--out", str(killed))
    try:
        deadline = time.time() + 300
        while time.time() < deadline:
            try:
                if len(json.loads((killed / EXEC_MANIFEST).read_text())["shards"]) >= 1:
                    break
            except (OSError, ValueError, KeyError):
                pass
            time.sleep(0.05)
        else:
            pytest.fail("no shard finished in time")
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
    assert not json.loads((killed / EXEC_MANIFEST).read_text())["complete"]
    r = _run_cli(*args, "--out", str(killed))
    assert r.returncode == 0, r.stderr
    a, b = _rows(killed), _rows(full)
    _same(a, b)  # nothing lost or duplicated, same outcome whatever the worker count
    traj_sha = [{e["index"]: e["extra"] for e in json.loads((o / EXEC_MANIFEST).read_text())["shards"]} for o in (killed, full)]
    assert traj_sha[0] == traj_sha[1], "a trajectory shard differs from the uninterrupted run's (results hold wall times)"
    assert len(np.unique(a["candidate_id"])) == len(a["candidate_id"]) == 4
    traj = pq.read_table(killed / "trajectories").to_pydict()
    ran = a["candidate_id"][a["plan"]]
    assert sorted(traj["candidate_id"]) == sorted(ran.tolist()) and all(r >= 30 for r in traj["rate"])

    # a shard whose bytes changed after writing is detected and executed again
    shard = sorted((killed / "results").glob("shard-*.parquet"))[0]
    shard.write_bytes(shard.read_bytes()[:-9] + b"corrupted")
    r = _run_cli(*args, "--out", str(killed))
    assert r.returncode == 0, r.stderr
    _same(_rows(killed), b)

    # the agreement table compares each label set with the outcomes it predicts
    agree = {row["label_set"]: row for row in label_agreement(read_exec_results(killed))}
    assert set(agree) == {"paper", "gt", "exec", "full"} and all(0 <= agree[s]["ik_accuracy"] <= 1 for s in agree)


def test_a_missing_sim_extra_is_one_line_and_exit_2(data, tmp_path):
    code = ("import sys; sys.modules['newton'] = None; from cli.main import app; "
            f"sys.argv = ['wgp', 'exec-sim', '--data', {str(data)!r}, '--n', '1', '--out', {str(tmp_path / 'out')!r}]; app()")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == ['error: this command needs the simulation extra (newton is not installed): '
                                             'pip install -e ".[sim]"']
    assert not (tmp_path / "out").exists() and r.stdout == ""


def test_compare_runs_both_methods_on_identical_trials(data, model_run, tmp_path):
    out = tmp_path / "cmp"
    r = _run_cli("compare", "--ckpt", str(model_run), "--trials", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "Table 1" in r.stdout and (out / "table1.md").is_file() and (out / "table1.csv").is_file()
    plan = plan_compare(model_run, 2)
    model, info = load_model(model_run)
    grasps = generate_grasps(plan.run_config.grasps, np.asarray(plan.run_config.scene.cuboid_size))
    grasps = grasps.take(np.isin(grasps.grasp_id, plan.grasp_id))
    rows = pq.read_table(out / "results").to_pydict()
    for t in range(2):
        pool = plan.pool[t]
        assert not pool[grasps.face >= 4].any(), "a ±Z grasp survived the pool filter"
        model_pick, base_pick = plan.attempts["model"][t], plan.attempts["baseline"][t]
        assert pool[model_pick].all() and pool[base_pick].all()
        scores = score_pool(model, info, plan.T_W_Oi[t], plan.T_W_Of[t], grasps)
        rest = np.setdiff1d(np.flatnonzero(pool), model_pick)
        assert scores[rest].max() <= scores[model_pick].min(), "the model did not take its top 3"
        assert len(set(grasps.face[base_pick])) == min(3, len(set(grasps.face[pool]))), "not one grasp per face"
        for m in METHODS:
            mine = [i for i in range(len(rows["trial"])) if rows["trial"][i] == t and rows["method"][i] == m]
            att = [rows["attempt"][i] for i in mine]
            assert att == list(range(1, len(att) + 1)) and 1 <= len(att) <= 3
            assert all(not rows["success"][i] for i in mine[:-1]), "an attempt after a success was run"
    by_grasp = {}
    for i in range(len(rows["trial"])):  # one (trial, grasp) has one outcome, whichever method chose it
        key = (rows["trial"][i], rows["grasp_id"][i])
        by_grasp.setdefault(key, set()).add((rows["failure"][i], rows["e_t"][i]))
    assert all(len(v) == 1 for v in by_grasp.values())
    with open(out / "table1.csv") as f:
        table = {r["method"]: r for r in csv.DictReader(f)}
    for m in METHODS:
        total = sum(float(table[m][f"succ@{k}"]) for k in (1, 2, 3)) + float(table[m]["fail"])
        assert total == pytest.approx(1.0)
    assert json.loads((out / COMPARE_MANIFEST).read_text())["complete"]


def test_solvable_trials_have_a_label_feasible_candidate(data, model_run):
    """--solvable draws only pick/place pairs with a dataset candidate feasible by y_ik_gt and y_col_exec."""
    cols = open_dataset(data).to_numpy(["T_W_Oi", "T_W_Of", "y_ik_gt", "y_col_exec"])
    feasible = (cols["y_ik_gt"] == 1) & (cols["y_col_exec"] == 1)

    def solvable(plan, t):
        same = np.all(cols["T_W_Oi"] == plan.T_W_Oi[t], axis=1) & np.all(cols["T_W_Of"] == plan.T_W_Of[t], axis=1)
        assert same.any(), "a trial's poses are not a pair of the dataset"
        return feasible[same].any()

    every, only = plan_compare(model_run, 5), plan_compare(model_run, 5, solvable=True)
    assert all(solvable(only, t) for t in range(5))
    assert not all(solvable(every, t) for t in range(5)), "the tiny set's first pairs are all solvable: the test cannot tell"
    assert only.identity["solvable"] and not every.identity["solvable"]


def test_trajectory_accuracy_scores_the_executed_candidates(data, model_run, tmp_path):
    from sims.exec_sim import run_exec_sim

    s = run_exec_sim(data, tmp_path / "ex", n=3, shard_size=3)
    acc = trajectory_accuracy(model_run, tmp_path / "ex")
    assert acc["ik_rows"] == s["candidates"] == 3 and 0 <= acc["ik"] <= 1
    assert acc["col_rows"] == int(sum(read_exec_results(tmp_path / "ex")["plan"]))
