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

from sims.compare import MEASURES, METHODS, plan_compare, table1, wilson_interval
from wgp.runs import EXEC_MANIFEST
from sims.exec_sim import label_agreement, plan_exec, read_exec_results, run_exec_sim, trajectory_accuracy
from sims.executor import PHASES, Executor, exec_config_from_dict
from wgp.config import load_run_config
from wgp.dataset import open_dataset
from wgp.errors import ConfigError, InputError
from wgp.grasps import generate_grasps
from wgp.context import LabelConfig, make_robot_context
from wgp.pipeline import run_label
from wgp.runs import COMPARE_MANIFEST
from wgp.scene import build_scene
from wgp.template import TemplateConfig
from wgp.train import TrainConfig, load_model, score_pool, train_model

REPO = Path(__file__).resolve().parent.parent
# the tiny preset with all six support faces (only the side ones are executed), 8 grasps and K = 6
EXEC_DATA = {"shard_candidates": 200, "episodes": {"pedestals": [11, 16, 17], "support_faces": [0, 1, 2, 3, 4, 5], "max_grasps": 8},
             "pairing": {"pairs_per_pick": 6, "reuse_cap": 12}}
_TIMING = ("planning_time", "physics_time")  # wall-clock columns: the only ones a rerun may change


@pytest.fixture(scope="module")
def scene():
    return build_scene()


@pytest.fixture(scope="module")
def executor(scene, robot):
    ctx = make_robot_context(scene, template=TemplateConfig(), labels=LabelConfig(), robot=robot)
    return Executor(ctx, scene)


def _execute(executor, T_W_Oi, T_O_G, T_W_Of, seed=5):
    gate = executor.gate(T_W_Oi[None], T_O_G[None], T_W_Of[None])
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
    for bad, msg in (({"speed": 1}, "exec config keys must be one of .*, got 'speed'"), ({"sim": {"dtt": 1}}, "sim.dtt"),
                     ({"position_tol": -1}, "exec.position_tol")):
        with pytest.raises(ConfigError, match=msg):
            exec_config_from_dict(bad)


# ---- the CLI on a tiny real dataset ----------------------------------------------------------------

@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("exec")
    run_label(load_run_config(preset="tiny", overrides=EXEC_DATA), root / "data")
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
    assert all(len(v) == 1 for v in by_grasp.values()), {k: v for k, v in by_grasp.items() if len(v) > 1}
    with open(out / "table1.csv") as f:
        table = {(r["method"], r["measure"]): r for r in csv.DictReader(f)}
    assert set(table) == {(m, k) for m in METHODS for k in MEASURES}
    for r in table.values():
        total = sum(float(r[f"succ@{k}"]) for k in (1, 2, 3)) + float(r["fail"])
        assert total == pytest.approx(1.0)
        assert float(r["fail_lo"]) <= float(r["fail"]) <= float(r["fail_hi"])
    for m in METHODS:  # a physics success is a planner success: the paper's measure solves every trial ours does, as early
        assert float(table[m, "paper"]["fail"]) <= float(table[m, "executed"]["fail"])
    assert json.loads((out / COMPARE_MANIFEST).read_text())["complete"]


def test_solvable_trials_have_a_label_feasible_candidate(data, model_run):
    """--solvable draws only pick/place pairs with a dataset candidate feasible by y_ik_gt and y_col_exec, and all of them."""
    cols = open_dataset(data).to_numpy(["T_W_Oi", "T_W_Of", "y_ik_gt", "y_col_exec", "route_id", "support_face_i",
                                        "support_face_f"])
    feasible = (cols["y_ik_gt"] == 1) & (cols["y_col_exec"] == 1)
    eligible = np.isin(cols["route_id"], load_model(model_run)[1]["split_routes"]["test"])
    eligible &= (cols["support_face_i"] < 4) & (cols["support_face_f"] < 4)
    pairs, pair = np.unique(np.concatenate([cols["T_W_Oi"], cols["T_W_Of"]], axis=1)[eligible], axis=0, return_inverse=True)
    n_solvable = int((np.bincount(pair.ravel(), weights=feasible[eligible]) > 0).sum())
    assert 0 < n_solvable < len(pairs), "every eligible pair (or none) is solvable: the test cannot tell"

    def solvable(plan, t):
        same = np.all(cols["T_W_Oi"] == plan.T_W_Oi[t], axis=1) & np.all(cols["T_W_Of"] == plan.T_W_Of[t], axis=1)
        assert same.any(), "a trial's poses are not a pair of the dataset"
        return feasible[same].any()

    only = plan_compare(model_run, n_solvable, solvable=True)
    assert all(solvable(only, t) for t in range(n_solvable))
    every = plan_compare(model_run, len(pairs))
    assert sum(solvable(every, t) for t in range(len(pairs))) == n_solvable
    with pytest.raises(InputError, match="solvable"):
        plan_compare(model_run, n_solvable + 1, solvable=True)
    assert only.identity["solvable"] and not every.identity["solvable"]


def test_trajectory_accuracy_scores_the_executed_candidates(data, model_run, tmp_path):
    from sims.exec_sim import run_exec_sim

    s = run_exec_sim(data, tmp_path / "ex", n=3, shard_size=3)
    acc = trajectory_accuracy(model_run, tmp_path / "ex")
    assert acc["ik_rows"] == s["candidates"] == 3 and 0 <= acc["ik"] <= 1
    assert acc["col_rows"] == int(sum(read_exec_results(tmp_path / "ex")["plan"]))


def test_no_flat_support_reaches_the_executed_set(data):
    """exec-sim executes only poses resting on ±X / ±Y at both ends; the tiny set also holds ±Z ones."""
    cols = open_dataset(data).to_numpy(["support_face_i", "support_face_f"])
    side = (cols["support_face_i"] < 4) & (cols["support_face_f"] < 4)
    assert (~side).any(), "the tiny set holds no ±Z support: the test cannot tell"
    plan = plan_exec(data, int(side.sum()))
    assert (plan.rows["support_face_i"] < 4).all() and (plan.rows["support_face_f"] < 4).all()
    assert plan.identity["supports"] == [0, 1, 2, 3]
    assert plan_exec(data).identity["n"] == int(side.sum()) < 10_000  # no --n: every available one, up to 10,000
    with pytest.raises(InputError, match="support faces"):
        plan_exec(data, int(side.sum()) + 1)
    every = plan_exec(data, int(side.sum()) + 1, supports=(0, 1, 2, 3, 4, 5))  # the setting is what filters
    assert (every.rows["support_face_i"] >= 4).any() or (every.rows["support_face_f"] >= 4).any()


def test_compare_rank_diverse_puts_the_models_attempts_on_distinct_faces(model_run):
    """`--rank diverse` (ours): the same trials and baseline, the model's attempts one per surviving face."""
    top, diverse = plan_compare(model_run, 2), plan_compare(model_run, 2, rank="diverse")
    assert diverse.identity["rank"] == "diverse" and top.identity["chosen_sha256"] != diverse.identity["chosen_sha256"]
    np.testing.assert_array_equal(top.attempts["baseline"], diverse.attempts["baseline"])
    grasps = generate_grasps(top.run_config.grasps, np.asarray(top.run_config.scene.cuboid_size))
    face = grasps.take(np.isin(grasps.grasp_id, top.grasp_id)).face
    for t in range(2):
        picked = diverse.attempts["model"][t]
        assert len(set(face[picked])) == min(3, len(set(face[diverse.pool[t]])))
        assert picked[0] == top.attempts["model"][t][0]  # the best grasp still goes first
    with pytest.raises(InputError, match="rank must be one of top, diverse"):
        plan_compare(model_run, 2, rank="mmr")


def test_compare_free_spin_chooses_the_place_and_the_grasp_jointly(model_run, tmp_path):
    """`--free-spin 4` (ours): the same trials, baseline and model; model_free's attempts are the best (spin, grasp)
    pairs over 4 spins of the trial's place pedestal and support face, by the model's score of each pair. Then both
    options of ours through the CLI: `--free-spin 4 --rank diverse`."""
    fixed, free = plan_compare(model_run, 1), plan_compare(model_run, 1, free_spin=4)
    assert "free_spin" not in fixed.identity and free.identity["free_spin"] == 4
    for m in METHODS:
        np.testing.assert_array_equal(fixed.attempts[m], free.attempts[m])
        assert (free.place[m] == -1).all()
    model, info = load_model(model_run)
    grasps = generate_grasps(free.run_config.grasps, np.asarray(free.run_config.scene.cuboid_size))
    grasps = grasps.take(np.isin(grasps.grasp_id, free.grasp_id))
    scene = build_scene(free.run_config.scene)
    pedestal, face = int(free.trials["pedestal_f"][0]), int(free.trials["support_face_f"][0])
    targets = scene.object_pose(np.full(4, pedestal), np.full(4, face), np.arange(4) * np.pi / 2)
    np.testing.assert_allclose(free.free_targets[0], targets, atol=1e-12)
    scores = np.stack([score_pool(model, info, free.T_W_Oi[0], t, grasps) for t in targets])  # (4, G), one target at a time
    scores[:, ~free.pool[0]] = -1
    best = np.sort(scores.ravel())[::-1][:3]
    chosen = scores[free.place["model_free"][0], free.attempts["model_free"][0]]
    np.testing.assert_allclose(chosen, best, atol=1e-6)
    out = tmp_path / "free"
    r = _run_cli("compare", "--ckpt", str(model_run), "--trials", "1", "--free-spin", "4", "--rank", "diverse", "--out", str(out))
    assert r.returncode == 0, r.stderr
    rows = pq.read_table(out / "results").to_pydict()
    mine = [i for i, m in enumerate(rows["method"]) if m == "model_free"]
    assert mine and all(0 <= rows["place"][i] < 4 for i in mine)
    assert all(rows["place"][i] == -1 for i, m in enumerate(rows["method"]) if m != "model_free")
    with open(out / "table1.csv") as f:
        assert {(r["method"], r["measure"]) for r in csv.DictReader(f)} >= {("model_free", k) for k in MEASURES}


def test_compare_draws_its_trials_from_an_executed_run(data, model_run, tmp_path):
    ex = tmp_path / "ex"
    run_exec_sim(data, ex, n=6, split_run=model_run, shard_size=6)
    executed = read_exec_results(ex)
    out = tmp_path / "cmp"
    r = _run_cli("compare", "--ckpt", str(model_run), "--exec", str(ex), "--trials", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "paper's Succ@K" in r.stdout and "executed physics success" in r.stdout
    with open(out / "trials.csv") as f:
        trials = list(csv.DictReader(f))
    assert len(trials) == 2
    cols = open_dataset(data).to_numpy(["candidate_id", "T_W_Oi", "T_W_Of", "support_face_i", "support_face_f"])
    for t in trials:  # each trial names a candidate of the executed run, and its poses are that candidate's
        cid = int(t["candidate_id"])
        assert cid in set(executed["candidate_id"].tolist())
        row = int(np.flatnonzero(cols["candidate_id"] == cid)[0])
        np.testing.assert_allclose([float(v) for v in t["T_W_Oi"].split()], cols["T_W_Oi"][row], atol=1e-6)
        np.testing.assert_allclose([float(v) for v in t["T_W_Of"].split()], cols["T_W_Of"][row], atol=1e-6)
        assert int(t["support_face_i"]) < 4 and int(t["support_face_f"]) < 4
    rows = pq.read_table(out / "results").to_pydict()
    assert {int(c) for c in rows["candidate_id"]} <= {int(t["candidate_id"]) for t in trials}
    assert json.loads((out / COMPARE_MANIFEST).read_text())["identity"]["exec_candidates_sha256"]


def test_table1_counts_succ_at_k_the_papers_way_and_ours():
    """Hand-made attempts. Trial 0: attempt 1 plans but collides, attempt 2 succeeds in physics -> the paper's
    Succ@1, our Succ@2. Trial 1: attempt 1 fails the gate, 2 plans and drops, 3 plans and succeeds -> paper @2,
    ours @3. Trial 2: three planner timeouts -> failed both ways."""
    att = [(0, 1, True, True, False, "collision"), (0, 2, True, True, True, "none"),
           (1, 1, False, False, False, "ik_gate"), (1, 2, True, True, False, "drop"), (1, 3, True, True, True, "none"),
           *((2, a, True, False, False, "plan_timeout") for a in (1, 2, 3))]
    n = len(att)
    res = {"method": np.array(["model"] * n, object), "trial": np.array([a[0] for a in att]),
           "attempt": np.array([a[1] for a in att]), "gate": np.array([a[2] for a in att]),
           "plan": np.array([a[3] for a in att]), "success": np.array([a[4] for a in att]),
           "failure": np.array([a[5] for a in att], object), "planner_calls": np.array([0 if not a[2] else 1 for a in att]),
           "planning_time": np.full(n, 0.5), "e_t": np.array([0.3, 0.004, np.nan, 0.2, 0.006, *[np.nan] * 3]),
           "e_R": np.array([1.0, 0.01, np.nan, 0.5, 0.03, *[np.nan] * 3])}
    res = {k: np.concatenate([v, v]) if k != "method" else np.array(["model"] * n + ["baseline"] * n, object)
           for k, v in res.items()}
    rows = {(r["method"], r["measure"]): r for r in table1(res, trials=3, attempts=3)}
    paper, ours = rows["model", "paper"], rows["model", "executed"]
    assert [paper[f"succ@{k}"] for k in (1, 2, 3)] + [paper["fail"]] == pytest.approx([1 / 3, 1 / 3, 0, 1 / 3])
    assert [ours[f"succ@{k}"] for k in (1, 2, 3)] + [ours["fail"]] == pytest.approx([0, 1 / 3, 1 / 3, 1 / 3])
    # the paper's successes are trial 0 attempt 1 (collided) and trial 1 attempt 2 (dropped)
    assert paper["planned_collision_rate"] == pytest.approx(0.5) and paper["drop_rate"] == pytest.approx(0.5)
    assert paper["e_t"] == pytest.approx(0.25)  # the median of 0.3 and 0.2
    assert ours["e_t"] == pytest.approx(0.005)  # the mean of the two physics successes
    assert ours["planned_collision_rate"] == pytest.approx(1 / 4)  # of the 4 planned attempts
    assert paper["calls_to_first_success"] == pytest.approx(1.0)  # trial 0: 1 call; trial 1: 0 + 1
    assert ours["calls_to_first_success"] == pytest.approx(2.0)  # trial 0: 1 + 1; trial 1: 0 + 1 + 1
    assert paper["fail_lo"] == pytest.approx(wilson_interval(1, 3)[0])


def test_wilson_interval_matches_published_values():
    """Newcombe (1998), Stat. Med. 17:857, Table I: 81/263 -> 0.2553-0.3662; 0/10 -> 0-0.2775; 10/10 -> 0.7225-1."""
    assert wilson_interval(81, 263) == pytest.approx((0.2553, 0.3662), abs=1e-4)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
