"""`wgp compare`: rank-then-plan with the model vs the random per-face baseline, on identical trials (Table 1).

1. **Trials** (`plan_compare`): distinct (ᵂT_Oi, ᵂT_Of) pairs of the model run's test routes, stratified
   over the distance × angle bins (`sims.exec_sim.stratified_order`). The pool of every trial is the
   run's grasp set, filtered by the initial pose only (`wgp.ranking.surviving_pool`). With `solvable`,
   only pairs for which the dataset holds a candidate feasible by the labels that track execution
   (y_ik_gt = 1 and y_col_exec = 1, whatever the model's target set) are drawn: most pairs of the
   paper preset's test routes have no executable grasp at all, which no ranking can change.
2. **Attempts**: the model takes the top `attempts` of the pool by score (`wgp.train.score_pool`); the
   baseline draws one grasp per surviving face (`wgp.ranking.baseline_per_face`, seeded per trial).
   Each method tries its grasps in order until one succeeds: the IK gate, the planner and physics
   (`sims.execute.Executor`) with the same settings. An attempt's outcome depends only on (trial,
   grasp), so a grasp both methods pick is executed once and its outcome shared.
3. **Table 1** (`table1`): per method, the share of trials first solved at attempt 1, 2, 3 and failed,
   planner calls and planning time to the first success, the executed collision rate of the planned
   attempts, and the mean (e_t, e_R) of the successes. Written as table1.md / table1.csv.

The run directory (`compare.json`, results/ with one row per executed attempt) resumes like exec-sim.
"""

import csv
import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from wgp._fields import integer
from wgp.config import RunConfig, run_config_from_dict
from wgp.dataset import MANIFEST_NAME, TARGET_SETS, atomic_file, file_sha256, open_dataset
from wgp.episodes import seeded_rng, select_grasps
from wgp.errors import InputError
from wgp.grasps import generate_grasps
from wgp.ranking import baseline_per_face, rank_pool, surviving_pool
from wgp.train import load_model, score_pool

from .exec_sim import make_executor, plan_seeds, results_table, stratified_order
from .execute import ExecConfig, Executor
from .runs import RunDir, read_results

__all__ = ["COMPARE_MANIFEST", "METHODS", "PAPER_TABLE1", "ComparePlan", "plan_compare", "run_compare", "table1"]

COMPARE_FORMAT = "wgp-compare"
COMPARE_MANIFEST = "compare.json"
METHODS = ("baseline", "model")
PAPER_TABLE1 = {  # % of 100 trials first solved at attempt 1, 2, 3, and failed (the paper's Table 1)
    "baseline": (47, 15, 12, 26),
    "model": (53, 30, 4, 13),
}
_SOLVABLE_COLUMNS = TARGET_SETS["exec"]  # a candidate feasible by these: its pose pair is solvable
_TRIAL_COLUMNS = ("T_W_Oi", "T_W_Of", "support_face_i", "pedestal_i", "spin_i", "pedestal_f", "support_face_f", "spin_f",
                  "dist_bin", "ang_bin", "route_id")


@dataclass(frozen=True)
class ComparePlan:
    """The trials of a comparison: poses (t, 7), the surviving pool (t, G) bool, and each method's grasp rows
    (t, attempts) into the pool's `T_O_G` (G, 7) / `grasp_id` (G,)."""

    run_config: RunConfig
    T_W_Oi: np.ndarray
    T_W_Of: np.ndarray
    T_O_G: np.ndarray
    grasp_id: np.ndarray
    pool: np.ndarray
    attempts: dict
    shard_rows: list
    identity: dict

    def shard(self, i: int) -> dict:
        start = sum(self.shard_rows[:i])
        rows = slice(start, start + self.shard_rows[i])
        return {"trial": np.arange(start, start + self.shard_rows[i]), "T_W_Oi": self.T_W_Oi[rows],
                "T_W_Of": self.T_W_Of[rows], "T_O_G": self.T_O_G, "grasp_id": self.grasp_id,
                **{m: a[rows] for m, a in self.attempts.items()}}


def plan_compare(ckpt, trials: int, *, seed: int = 0, attempts: int = 3, data=None, shard_size: int = 2,
                 rule: str = "product", solvable: bool = False, config: ExecConfig = ExecConfig(),
                 device: str = "cpu") -> ComparePlan:
    """Sample the trials and both methods' attempts (see the module docstring)."""
    trials = integer("trials", trials, 1, 10**6)
    attempts = integer("attempts", attempts, 1, 16)
    model, info = load_model(ckpt)
    data = Path(data if data is not None else info["dataset"]["path"])
    ds = open_dataset(data)
    manifest_sha = file_sha256(data / MANIFEST_NAME)
    if manifest_sha != info["dataset"]["manifest_sha256"]:
        raise InputError(f"--ckpt {ckpt} was trained on another dataset ({info['dataset']['path']}), not {data}")
    cols = ds.to_numpy([*_TRIAL_COLUMNS, *_SOLVABLE_COLUMNS])
    test = np.flatnonzero(np.isin(cols["route_id"], info["split_routes"]["test"]))
    key = np.stack([cols[k][test].astype(np.float64) for k in _TRIAL_COLUMNS[2:8]], axis=1)
    _, first, pair = np.unique(key, axis=0, return_index=True, return_inverse=True)  # one row per (pick pose, place pose)
    keep = np.ones(len(first), bool)
    if solvable:
        feasible = np.all([cols[c][test] == 1 for c in _SOLVABLE_COLUMNS], axis=0)
        keep = np.bincount(pair.ravel(), weights=feasible, minlength=len(first)) > 0
    rows = test[np.sort(first[keep])]
    n_ang = int(cols["ang_bin"].max()) + 1
    rows = rows[stratified_order(cols["dist_bin"][rows].astype(np.int64) * n_ang + cols["ang_bin"][rows], seed)][:trials]
    if rows.size < trials:
        raise InputError(f"--trials {trials} is more than the {rows.size} distinct{' solvable' if solvable else ''} "
                         "pick/place pairs of the test routes")
    run_config = run_config_from_dict(ds.manifest["config"])
    grasps = generate_grasps(run_config.grasps, np.asarray(run_config.scene.cuboid_size))
    grasps = grasps.take(select_grasps(grasps, run_config.episodes))
    T_W_Oi, T_W_Of = cols["T_W_Oi"][rows].astype(np.float64), cols["T_W_Of"][rows].astype(np.float64)
    chosen = {m: np.zeros((trials, attempts), np.int64) for m in METHODS}
    pool = np.stack([surviving_pool(grasps.face, int(cols["support_face_i"][r])) for r in rows])
    for t in range(trials):
        chosen["model"][t] = rank_pool(score_pool(model, info, T_W_Oi[t], T_W_Of[t], grasps, rule=rule), pool[t], attempts)
        chosen["baseline"][t] = baseline_per_face(grasps.face, pool[t], attempts=attempts,
                                                  rng=seeded_rng(seed, "baseline", str(t)))
    shard_rows = [min(shard_size, trials - s) for s in range(0, trials, shard_size)]
    identity = {
        "format": COMPARE_FORMAT, "ckpt_sha256": file_sha256(Path(ckpt) / "model.pt"), "dataset_manifest_sha256": manifest_sha,
        "trials": trials, "attempts": attempts, "seed": int(seed), "rule": rule, "solvable": bool(solvable), "device": device,
        "exec_config": json.loads(json.dumps(dataclasses.asdict(config))),
        "chosen_sha256": hashlib.sha256(b"".join(chosen[m].tobytes() for m in METHODS)).hexdigest(),
        "shard_rows": shard_rows,
    }
    return ComparePlan(run_config=run_config, T_W_Oi=T_W_Oi, T_W_Of=T_W_Of, T_O_G=np.asarray(grasps.T_O_G, np.float64),
                       grasp_id=np.asarray(grasps.grasp_id), pool=pool, attempts=chosen, shard_rows=shard_rows, identity=identity)


def _run_trials(executor: Executor, run: RunDir, index: int, shard: dict, seed: int) -> tuple[dict, dict]:
    """Both methods' attempts of one shard of trials; writes one results row per (method, attempt) executed."""
    t0 = time.perf_counter()
    G = len(shard["T_O_G"])
    cand = {}  # (trial, grasp row) -> row of the shard's gate batch
    for j, t in enumerate(shard["trial"]):
        for m in METHODS:
            for g in shard[m][j]:
                cand.setdefault((int(t), int(g)), len(cand))
    pairs = np.array(list(cand), np.int64).reshape(-1, 2)
    local = pairs[:, 0] - shard["trial"][0]
    keys = pairs[:, 0] * G + pairs[:, 1]  # a stable id per (trial, grasp)
    T_W_Oi, T_O_G, T_W_Of = shard["T_W_Oi"][local], shard["T_O_G"][pairs[:, 1]], shard["T_W_Of"][local]
    gate = executor.gate(keys, keys, T_W_Oi, T_O_G, T_W_Of)
    seeds = plan_seeds(keys, seed)
    done: dict[int, dict] = {}
    meta = {"trial": [], "method": [], "attempt": [], "grasp_id": []}
    records = []
    for j, t in enumerate(shard["trial"]):
        for m in METHODS:
            for a, g in enumerate(shard[m][j]):
                k = cand[(int(t), int(g))]
                if k not in done:
                    done[k] = executor.run(gate, k, {"T_W_Oi": T_W_Oi[k], "T_O_G": T_O_G[k], "T_W_Of": T_W_Of[k]}, int(seeds[k]))[0]
                for name, v in (("trial", int(t)), ("method", m), ("attempt", a + 1), ("grasp_id", int(shard["grasp_id"][g]))):
                    meta[name].append(v)
                records.append(done[k])
                if done[k]["success"]:
                    break
    entry = run.write_shard(index, results_table(meta, records))
    entry["rows"] = len(shard["trial"])  # trials, the unit of the shard plan
    return entry, {"trials": time.perf_counter() - t0}


def run_compare(ckpt, out, *, trials: int = 100, workers: int = 1, seed: int = 0, attempts: int = 3, data=None,
                rule: str = "product", solvable: bool = False, config: ExecConfig = ExecConfig(), device: str = "cpu",
                overwrite: bool = False, progress: Callable | None = None) -> list[dict]:
    """Run the comparison into `out` and write table1.md / table1.csv; returns the Table 1 rows.

    Args:
        progress: called as progress(trials_done, trials_total, successful attempts so far).
    """
    workers = integer("workers", workers, 1, 256)
    plan = plan_compare(ckpt, trials, seed=seed, attempts=attempts, data=data, rule=rule, solvable=solvable, config=config,
                        device=device)
    run = RunDir(out, COMPARE_MANIFEST, COMPARE_FORMAT, plan.identity, {"ckpt": str(Path(ckpt).resolve())})
    run.run(lambda i: (run, i, plan.shard(i), seed), setup=make_executor, setup_args=(plan.run_config, config, device),
            task=_run_trials, workers=workers, overwrite=overwrite, progress=progress, what="compare")
    rows = table1(read_results(out, COMPARE_MANIFEST, COMPARE_FORMAT), trials=trials, attempts=attempts)
    _write_table1(Path(out), rows, attempts)
    return rows


def table1(res: dict, *, trials: int, attempts: int) -> list[dict]:
    """The Table 1 rows (one per method) of a comparison's results (one row per executed attempt)."""
    rows = []
    for m in METHODS:
        mine = res["method"] == m
        first = {}  # trial -> attempt of its first success
        calls, seconds = np.zeros(trials), np.zeros(trials)
        for t, a, ok, c, s, g in zip(res["trial"][mine], res["attempt"][mine], res["success"][mine],
                                     res["planner_calls"][mine], res["planning_time"][mine], res["gate"][mine]):
            if t in first:
                continue
            calls[t] += c
            seconds[t] += s
            if ok:
                first[int(t)] = int(a)
        at = np.array([first.get(t, 0) for t in range(trials)])
        planned = mine & res["plan"].astype(bool)
        ok = mine & res["success"].astype(bool)
        solved = at > 0
        rows.append({
            "method": m,
            **{f"succ@{k}": float(np.mean(at == k)) for k in range(1, attempts + 1)},
            "fail": float(np.mean(~solved)),
            "calls_to_first_success": float(calls[solved].mean()) if solved.any() else math.nan,
            "planning_s_to_first_success": float(seconds[solved].mean()) if solved.any() else math.nan,
            "planned_collision_rate": float(np.mean(res["failure"][planned] == "collision")) if planned.any() else math.nan,
            "e_t_mean": float(res["e_t"][ok].mean()) if ok.any() else math.nan,
            "e_R_mean_deg": float(np.degrees(res["e_R"][ok].mean())) if ok.any() else math.nan,
            "attempts_executed": int(mine.sum()),
            **({f"paper_succ@{k}": PAPER_TABLE1[m][k - 1] / 100 for k in range(1, 4)} | {"paper_fail": PAPER_TABLE1[m][3] / 100}
               if attempts == 3 else {}),
        })
    return rows


def _write_table1(out: Path, rows: list[dict], attempts: int) -> None:
    keys = list(rows[0])
    with atomic_file(out / "table1.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    head = [f"Succ@{k}" for k in range(1, attempts + 1)] + ["Fail", "calls to 1st success", "planning s to 1st success",
                                                            "planned-path collision rate", "e_t (mm)", "e_R (°)"]
    lines = [f"| method | {' | '.join(head)} |", "|---" * (len(head) + 1) + "|"]
    for r in rows:
        vals = [f"{100 * r[f'succ@{k}']:.0f} %" for k in range(1, attempts + 1)] + [f"{100 * r['fail']:.0f} %",
                f"{r['calls_to_first_success']:.2f}", f"{r['planning_s_to_first_success']:.2f}",
                f"{100 * r['planned_collision_rate']:.1f} %", f"{1000 * r['e_t_mean']:.1f}", f"{r['e_R_mean_deg']:.2f}"]
        lines.append(f"| {r['method']} | {' | '.join(vals)} |")
        if attempts == 3:
            p = PAPER_TABLE1[r["method"]]
            lines.append(f"| {r['method']} (paper) | {p[0]} % | {p[1]} % | {p[2]} % | {p[3]} % | | | | | |")
    with atomic_file(out / "table1.md") as tmp:
        tmp.write_text("Table 1 analogue: share of trials first solved at attempt k (same pool, gate, planner and "
                       "budget).\n\n" + "\n".join(lines) + "\n")
