"""`wgp compare`: rank-then-plan with the model vs the random per-face baseline, on identical trials (Table 1).

1. **Trials** (`plan_compare`): distinct (ᵂT_Oi, ᵂT_Of) pairs drawn as the paper draws them, "from the
   trajectory set" (L372, L378). With `exec_dir`, from the candidates of an executed run (`wgp exec-sim`);
   without, the trials are sampled the executed set's way (`sims.exec_sim.sample_order`): the model run's
   test routes, support faces ±X/±Y at both ends, stratified over the distance × angle bins. Each trial
   records its poses and the candidate it was drawn from (`candidate_id`). The pool of every trial is
   the run's grasp set without the support face at ᵂT_Oi and ±Z, with no filter by ᵂT_Of
   (`wgp.ranking.surviving_pool`, L378). `solvable` (ours, not the paper's) keeps only pairs for which the
   dataset holds a candidate feasible by the labels that track execution (y_ik_gt = 1 and y_col_exec = 1).
2. **Attempts**: the model takes the top `attempts` of the pool by score (`wgp.train.score_pool`; with
   `rank="diverse"`, ours, the best of each surviving face first, `wgp.ranking.rank_pool_diverse`); the
   baseline draws one grasp per surviving face (`wgp.ranking.baseline_per_face`, seeded per trial).
   With `free_spin` N (ours, not the paper's), a third method, ``model_free``, chooses where to place as well as
   how to hold: the top `attempts` (spin, grasp) pairs over N evenly spaced spins of the trial's place pedestal
   and support face, ranked jointly (`wgp.ranker.Ranker.choose`). Its pick poses, pool and budget are the
   trial's; beside it, ``model`` ranks grasps for the trial's fixed (randomly drawn) target and ``baseline``
   takes random grasps there.
   Each method tries its grasps in order until one succeeds in physics: the IK gate, the planner and
   physics (`sims.executor.Executor`) with the same settings. An attempt's outcome depends only on (trial,
   grasp), so a grasp both methods pick is executed once and its outcome shared.
3. **Table 1** (`table1`), two measures side by side, each Succ@K and Fail with its 95 % Wilson interval:
   - ``paper``: the paper's Succ@K, "solved within K planner calls" (L401, L408): an attempt succeeds
     when the IK gate passes and the planner finds a path. Beside it, the planned-path collision rate of
     those successes (a collision when the path was executed) and their median (e_t, e_R).
   - ``executed`` (ours): an attempt succeeds when physics ends with the object within 2 cm / 10° of the
     target, resting, with no unintended contact; beside it the drop and executed-collision rates of the
     planned attempts and the mean (e_t, e_R) of the successes.
   Since a physics success is also a planner success, running each method until its first physics
   success records both measures. Written as table1.md / table1.csv, next to the paper's rows; the
   trials as trials.csv.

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

from wgp.fields import integer
from wgp.config import RunConfig, run_config_from_dict
from wgp.dataset import MANIFEST_NAME, POSE_COLUMNS, TARGET_SETS, open_dataset
from wgp.episodes import seeded_rng, select_grasps
from wgp.errors import InputError
from wgp.grasps import generate_grasps
from wgp.ranker import Ranker
from wgp.ranking import RANKINGS, baseline_per_face, rank_pool, rank_pool_diverse, surviving_pool
from wgp.scene import SIDE_SUPPORTS
from wgp.train import load_model, score_pool

from .exec_sim import check_supports, make_executor, plan_seeds, read_exec_results, results_table, sample_order
from .executor import EXECUTOR_VERSION, ExecConfig, Executor
from wgp.runs import (COMPARE_FORMAT, COMPARE_MANIFEST, EXEC_FORMAT, EXEC_MANIFEST, RunDir, atomic_file, file_sha256,
                      read_results, read_run_manifest)

__all__ = ["MEASURES", "METHODS", "FREE_METHOD", "PAPER_TABLE1", "ComparePlan", "plan_compare", "run_compare", "table1",
           "wilson_interval"]

METHODS = ("baseline", "model")
FREE_METHOD = "model_free"
"""The model choosing the place's spin and the grasp jointly (`free_spin`, ours)."""
MEASURES = ("paper", "executed")
"""Succ@K counted the paper's way (gate and planner success) and ours (executed physics success)."""
PAPER_TABLE1 = {  # % of 100 trials first solved at attempt 1, 2, 3, and failed (the paper's Table 1)
    "baseline": (47, 15, 12, 26),
    "model": (53, 30, 4, 13),
}
_SOLVABLE_COLUMNS = TARGET_SETS["exec"]  # a candidate feasible by these: its pose pair is solvable
_POSE_KEY = (*POSE_COLUMNS["pick"], *POSE_COLUMNS["place"])  # one (ᵂT_Oi, ᵂT_Of)
_TRIAL_COLUMNS = ("candidate_id", "T_W_Oi", "T_W_Of", *_POSE_KEY, "dist_bin", "ang_bin", "route_id")


@dataclass(frozen=True)
class ComparePlan:
    """The trials of a comparison: the candidate each was drawn from (t,), poses (t, 7), the surviving pool (t, G)
    bool, and each method's grasp rows (t, attempts) into the pool's `T_O_G` (G, 7) / `grasp_id` (G,).
    `place` holds each method's place of each attempt (t, attempts) int: -1 = the trial's T_W_Of, s >= 0 = the
    free-spin target `free_targets` (t, N, 7) [:, s]. `trials` holds the trials' dataset columns
    (`_TRIAL_COLUMNS`), for trials.csv."""

    run_config: RunConfig
    candidate_id: np.ndarray
    T_W_Oi: np.ndarray
    T_W_Of: np.ndarray
    T_O_G: np.ndarray
    grasp_id: np.ndarray
    pool: np.ndarray
    attempts: dict
    place: dict
    free_targets: np.ndarray
    trials: dict
    shard_rows: list
    identity: dict

    def shard(self, i: int) -> dict:
        start = sum(self.shard_rows[:i])
        rows = slice(start, start + self.shard_rows[i])
        return {"trial": np.arange(start, start + self.shard_rows[i]), "candidate_id": self.candidate_id[rows],
                "T_W_Oi": self.T_W_Oi[rows], "T_W_Of": self.T_W_Of[rows], "T_O_G": self.T_O_G, "grasp_id": self.grasp_id,
                "attempts": {m: a[rows] for m, a in self.attempts.items()},
                "place": {m: p[rows] for m, p in self.place.items()}, "free_targets": self.free_targets[rows]}


def _executed_rows(exec_dir, cols: dict, manifest_sha: str, test: np.ndarray) -> tuple[np.ndarray, str]:
    """Dataset rows (k,) of the candidates of the exec-sim run `exec_dir`, and the sha256 of their ids."""
    manifest = read_run_manifest(exec_dir, EXEC_MANIFEST, EXEC_FORMAT)
    if manifest["identity"].get("dataset_manifest_sha256") != manifest_sha:
        raise InputError(f"--exec {exec_dir} executed another dataset ({manifest.get('data')}) than the model was trained on")
    ids = np.sort(read_exec_results(exec_dir)["candidate_id"].astype(np.int64))
    rows = np.minimum(np.searchsorted(cols["candidate_id"], ids), len(cols["candidate_id"]) - 1)
    if not np.array_equal(cols["candidate_id"][rows], ids):
        raise InputError(f"--exec {exec_dir} holds candidates that are not in the model's dataset")
    if not test[rows].all():
        raise InputError(f"--exec {exec_dir} holds candidates of the model's training routes; execute its test routes "
                         "(wgp exec-sim --split MODEL_RUN)")
    return rows, hashlib.sha256(ids.tobytes()).hexdigest()


def plan_compare(ckpt, trials: int, *, seed: int = 0, attempts: int = 3, data=None, exec_dir=None, shard_size: int = 2,
                 rule: str = "product", rank: str = "top", solvable: bool = False, supports=SIDE_SUPPORTS,
                 free_spin: int = 0, config: ExecConfig = ExecConfig(), device: str = "cpu") -> ComparePlan:
    """Sample the trials and each method's attempts (see the module docstring)."""
    trials = integer("trials", trials, 1, 10**6)
    attempts = integer("attempts", attempts, 1, 16)
    free_spin = integer("free_spin", free_spin, 0, 360)
    if rank not in RANKINGS:
        raise InputError(f"rank must be one of {', '.join(RANKINGS)}, got {rank!r}")
    supports = check_supports(supports)
    model, info = load_model(ckpt)
    data = Path(data if data is not None else info["dataset"]["path"])
    ds = open_dataset(data)
    manifest_sha = file_sha256(data / MANIFEST_NAME)
    if manifest_sha != info["dataset"]["manifest_sha256"]:
        raise InputError(f"--ckpt {ckpt} was trained on another dataset ({info['dataset']['path']}), not {data}")
    cols = ds.to_numpy([*_TRIAL_COLUMNS, *_SOLVABLE_COLUMNS])
    if not isinstance(info.get("split_routes"), dict):
        raise InputError(f"--ckpt {ckpt} was trained on a pose split; Table 1 draws its trials from test routes: "
                         "use a route-split model run")
    test = np.isin(cols["route_id"], info["split_routes"]["test"])
    if exec_dir is not None:
        pool, exec_sha = _executed_rows(exec_dir, cols, manifest_sha, test)
    else:
        pool, exec_sha = np.flatnonzero(test), None
    order = sample_order(cols, pool, seed, supports)
    key = np.stack([cols[k].astype(np.float64) for k in _POSE_KEY], axis=1)
    _, pair = np.unique(key, axis=0, return_inverse=True)
    pair = pair.ravel()
    _, first = np.unique(pair[order], return_index=True)
    order = order[np.sort(first)]  # the first candidate of each distinct pose pair, in the sample's order
    if solvable:
        feasible = np.all([cols[c] == 1 for c in _SOLVABLE_COLUMNS], axis=0) & test
        order = order[np.bincount(pair, weights=feasible, minlength=pair.max() + 1)[pair[order]] > 0]
    rows = order[:trials]
    if rows.size < trials:
        where = f"the exec-sim run {exec_dir}" if exec_dir is not None else "the test routes"
        raise InputError(f"--trials {trials} is more than the {rows.size} distinct{' solvable' if solvable else ''} "
                         f"pick/place pairs of {where} with support faces {list(supports)} at both ends")
    run_config = run_config_from_dict(ds.manifest["config"])
    grasps = generate_grasps(run_config.grasps, np.asarray(run_config.scene.cuboid_size))
    grasps = grasps.take(select_grasps(grasps, run_config.episodes))
    T_W_Oi, T_W_Of = cols["T_W_Oi"][rows].astype(np.float64), cols["T_W_Of"][rows].astype(np.float64)
    methods = METHODS + ((FREE_METHOD,) if free_spin else ())
    chosen = {m: np.zeros((trials, attempts), np.int64) for m in methods}
    place = {m: np.full((trials, attempts), -1, np.int64) for m in methods}
    pool = np.stack([surviving_pool(grasps.face, int(cols["support_face_i"][r])) for r in rows])
    free_targets = np.zeros((trials, free_spin, 7))
    if free_spin:
        ranker = Ranker.from_model(model, info, run_config, rule=rule)
        for t in range(trials):
            free_targets[t] = ranker.spin_targets(T_W_Of[t], free_spin)
            best = ranker.choose(T_W_Oi[t], free_targets[t], attempts)
            chosen[FREE_METHOD][t], place[FREE_METHOD][t] = grasps.index_of(best.grasp_id[0]), best.target[0]
    for t in range(trials):
        scores = score_pool(model, info, T_W_Oi[t], T_W_Of[t], grasps, rule=rule)
        chosen["model"][t] = (rank_pool(scores, pool[t], attempts) if rank == "top"
                              else rank_pool_diverse(scores, grasps.face, pool[t], attempts))
        chosen["baseline"][t] = baseline_per_face(grasps.face, pool[t], attempts=attempts,
                                                  rng=seeded_rng(seed, "baseline", str(t)))
    shard_rows = [min(shard_size, trials - s) for s in range(0, trials, shard_size)]
    identity = {
        "format": COMPARE_FORMAT, "executor_version": EXECUTOR_VERSION, "ckpt_sha256": file_sha256(Path(ckpt) / "model.pt"), "dataset_manifest_sha256": manifest_sha,
        "trials": trials, "attempts": attempts, "seed": int(seed), "rule": rule, "rank": rank, "solvable": bool(solvable), "device": device,
        "supports": list(supports), "exec_candidates_sha256": exec_sha,
        "exec_config": json.loads(json.dumps(dataclasses.asdict(config))),
        "chosen_sha256": hashlib.sha256(b"".join(chosen[m].tobytes() for m in methods)
                                        + (place[FREE_METHOD].tobytes() if free_spin else b"")).hexdigest(),
        "shard_rows": shard_rows,
    }
    if free_spin:  # only then: a fixed-target comparison keeps the identity it had before free_spin existed
        identity["free_spin"] = free_spin
    return ComparePlan(run_config=run_config, candidate_id=cols["candidate_id"][rows].astype(np.int64), T_W_Oi=T_W_Oi,
                       T_W_Of=T_W_Of, T_O_G=np.asarray(grasps.T_O_G, np.float64), grasp_id=np.asarray(grasps.grasp_id),
                       pool=pool, attempts=chosen, place=place, free_targets=free_targets,
                       trials={k: cols[k][rows] for k in _TRIAL_COLUMNS},
                       shard_rows=shard_rows, identity=identity)


def _run_trials(executor: Executor, run: RunDir, index: int, shard: dict, seed: int) -> tuple[dict, dict]:
    """Both methods' attempts of one shard of trials; writes one results row per (method, attempt) executed."""
    t0 = time.perf_counter()
    G = len(shard["T_O_G"])
    cand = {}  # (trial, grasp row, place) -> row of the shard's gate batch
    for j, t in enumerate(shard["trial"]):
        for m, grasps in shard["attempts"].items():
            for g, p in zip(grasps[j], shard["place"][m][j]):
                cand.setdefault((int(t), int(g), int(p)), len(cand))
    triples = np.array(list(cand), np.int64).reshape(-1, 3)
    local = triples[:, 0] - shard["trial"][0]
    free = triples[:, 2] >= 0
    # a stable id per (trial, grasp), and per (trial, grasp, free-spin target) above bit 48
    keys = triples[:, 0] * G + triples[:, 1] + np.where(free, (triples[:, 2] + 1) << 48, 0)
    T_W_Oi, T_O_G, T_W_Of = shard["T_W_Oi"][local], shard["T_O_G"][triples[:, 1]], shard["T_W_Of"][local].copy()
    T_W_Of[free] = shard["free_targets"][local[free], triples[free, 2]]
    gate = executor.gate(T_W_Oi, T_O_G, T_W_Of)
    seeds = plan_seeds(keys, seed)
    done: dict[int, dict] = {}
    meta = {"trial": [], "candidate_id": [], "method": [], "attempt": [], "grasp_id": [], "place": []}
    records = []
    for j, t in enumerate(shard["trial"]):
        for m, grasps in shard["attempts"].items():
            for a, (g, p) in enumerate(zip(grasps[j], shard["place"][m][j])):
                k = cand[(int(t), int(g), int(p))]
                if k not in done:
                    done[k] = executor.run(gate, k, {"T_W_Oi": T_W_Oi[k], "T_O_G": T_O_G[k], "T_W_Of": T_W_Of[k]}, int(seeds[k]))[0]
                for name, v in (("trial", int(t)), ("candidate_id", int(shard["candidate_id"][j])), ("method", m),
                                ("attempt", a + 1), ("grasp_id", int(shard["grasp_id"][g])), ("place", int(p))):
                    meta[name].append(v)
                records.append(done[k])
                if done[k]["success"]:
                    break
    entry = run.write_shard(index, results_table(meta, records))
    entry["rows"] = len(shard["trial"])  # trials, the unit of the shard plan
    return entry, {"trials": time.perf_counter() - t0}


def run_compare(ckpt, out, *, trials: int = 100, workers: int = 1, seed: int = 0, attempts: int = 3, data=None,
                exec_dir=None, rule: str = "product", rank: str = "top", solvable: bool = False, supports=SIDE_SUPPORTS,
                free_spin: int = 0, config: ExecConfig = ExecConfig(), device: str = "cpu", overwrite: bool = False,
                progress: Callable | None = None) -> list[dict]:
    """Run the comparison into `out` and write table1.md / table1.csv / trials.csv; returns the Table 1 rows.

    Args:
        exec_dir: an exec-sim run to draw the trials from (None: sample them the executed set's way).
        free_spin: with N > 0, also the `FREE_METHOD` choosing among N spins of each trial's place (ours).
        progress: called as progress(trials_done, trials_total, successful attempts so far).
    """
    workers = integer("workers", workers, 1, 256)
    plan = plan_compare(ckpt, trials, seed=seed, attempts=attempts, data=data, exec_dir=exec_dir, rule=rule, rank=rank,
                        solvable=solvable, supports=supports, free_spin=free_spin, config=config, device=device)
    info = {"ckpt": str(Path(ckpt).resolve()), "exec": None if exec_dir is None else str(Path(exec_dir).resolve())}
    run = RunDir(out, COMPARE_MANIFEST, COMPARE_FORMAT, plan.identity, info)
    run.run(lambda i: (run, i, plan.shard(i), seed), setup=make_executor, setup_args=(plan.run_config, config, device),
            task=_run_trials, workers=workers, overwrite=overwrite, progress=progress, what="compare")
    rows = table1(read_results(out, COMPARE_MANIFEST, COMPARE_FORMAT), trials=trials, attempts=attempts)
    _write_table1(Path(out), rows, attempts)
    _write_trials(Path(out), plan.trials)
    return rows


def wilson_interval(k, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval (lo, hi) of a proportion of k successes in n trials (95 % by default)."""
    if n <= 0:
        return math.nan, math.nan
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _first_success(res: dict, mine: np.ndarray, solved: np.ndarray, trials: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per trial: the attempt of its first success by `solved` (n,) bool (0 = none), the planner calls and planning s
    spent up to it, and the result row of that success (-1 = none)."""
    at, row = np.zeros(trials, np.int64), np.full(trials, -1)
    calls, seconds = np.zeros(trials), np.zeros(trials)
    for i in np.flatnonzero(mine):
        t = int(res["trial"][i])
        if at[t]:
            continue
        calls[t] += res["planner_calls"][i]
        seconds[t] += res["planning_time"][i]
        if solved[i]:
            at[t], row[t] = int(res["attempt"][i]), i
    return at, calls, seconds, row


def table1(res: dict, *, trials: int, attempts: int) -> list[dict]:
    """The Table 1 rows, one per (method, measure), of a comparison's results (one row per executed attempt).

    Each row: succ@k and fail with their 95 % Wilson bounds (`_lo`, `_hi`), planner calls and planning s to the
    first success, the planned-path collision rate and drop rate, (e_t, e_R) of the successes (the paper's
    measure: median over its successes; ours: mean), attempts executed, and the paper's figures (3 attempts).
    """
    gate_plan = res["gate"].astype(bool) & res["plan"].astype(bool)
    physics = res["success"].astype(bool)
    rows = []
    for m in (m for m in (*METHODS, FREE_METHOD) if np.any(res["method"] == m)):
        mine = res["method"] == m
        planned = mine & gate_plan
        for measure, solved in (("paper", gate_plan), ("executed", physics)):
            at, calls, seconds, row = _first_success(res, mine, solved, trials)
            ok = at > 0
            wins = row[ok]  # result rows of the successes
            if measure == "paper":
                judged, average = wins, np.median
            else:
                judged, average = np.flatnonzero(planned), np.mean
            e = np.isfinite(res["e_t"][wins])
            r = {"method": m, "measure": measure, "trials": trials}
            for name, hit in [*((f"succ@{k}", at == k) for k in range(1, attempts + 1)), ("fail", ~ok)]:
                lo, hi = wilson_interval(int(hit.sum()), trials)
                r |= {name: float(hit.mean()), f"{name}_lo": lo, f"{name}_hi": hi}
            r |= {
                "calls_to_first_success": float(calls[ok].mean()) if ok.any() else math.nan,
                "planning_s_to_first_success": float(seconds[ok].mean()) if ok.any() else math.nan,
                "planned_collision_rate": float(np.mean(res["failure"][judged] == "collision")) if judged.size else math.nan,
                "drop_rate": float(np.mean(res["failure"][judged] == "drop")) if judged.size else math.nan,
                "e_t": float(average(res["e_t"][wins][e])) if e.any() else math.nan,
                "e_R_deg": float(np.degrees(average(res["e_R"][wins][e]))) if e.any() else math.nan,
                "attempts_executed": int(mine.sum()),
            }
            if attempts == 3 and m in PAPER_TABLE1:
                r |= {f"paper_succ@{k}": PAPER_TABLE1[m][k - 1] / 100 for k in range(1, 4)} | {"paper_fail": PAPER_TABLE1[m][3] / 100}
            rows.append(r)
    return rows


def _write_trials(out: Path, trials: dict) -> None:
    """trials.csv: one row per trial, its poses and the candidate it was drawn from."""
    with atomic_file(out / "trials.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["trial", *trials])
        for t in range(len(trials["candidate_id"])):
            w.writerow([t, *(" ".join(f"{x:.9g}" for x in v[t]) if np.ndim(v[t]) else v[t].item() for v in trials.values())])


_MEASURE_TEXT = {
    "paper": "the paper's Succ@K (L401, L408): an attempt succeeds when the IK gate passes and the planner finds a path; "
             "collision / drop: of those successes, when the path was executed; e_t, e_R: their median",
    "executed": "ours, executed physics success: the object within 2 cm / 10° of the target, resting, no unintended "
                "contact; collision / drop: of the planned attempts; e_t, e_R: mean over the successes",
}


def _write_table1(out: Path, rows: list[dict], attempts: int) -> None:
    keys = list(rows[0])
    with atomic_file(out / "table1.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    head = [f"Succ@{k}" for k in range(1, attempts + 1)] + ["Fail", "calls to 1st success", "planning s to 1st success",
                                                            "collision", "drop", "e_t (mm)", "e_R (°)"]
    n = rows[0]["trials"]
    text = [f"Table 1 analogue, {n} trials: share of trials first solved at attempt k (same pool, gate, planner and budget), "
            "with 95 % Wilson intervals.\n"]
    for measure in MEASURES:
        lines = [f"**{measure}**: {_MEASURE_TEXT[measure]}.\n", f"| method | {' | '.join(head)} |", "|---" * (len(head) + 1) + "|"]
        for r in (r for r in rows if r["measure"] == measure):
            pct = lambda k: f"{100 * r[k]:.0f} % ({100 * r[k + '_lo']:.0f}–{100 * r[k + '_hi']:.0f})"  # noqa: E731
            vals = [pct(f"succ@{k}") for k in range(1, attempts + 1)] + [pct("fail"),
                    f"{r['calls_to_first_success']:.2f}", f"{r['planning_s_to_first_success']:.2f}",
                    f"{100 * r['planned_collision_rate']:.1f} %", f"{100 * r['drop_rate']:.1f} %", f"{1000 * r['e_t']:.1f}",
                    f"{r['e_R_deg']:.2f}"]
            lines.append(f"| {r['method']} | {' | '.join(vals)} |")
        if attempts == 3:
            for m in METHODS:
                p = PAPER_TABLE1[m]
                lines.append(f"| {m} (paper) | {p[0]} % | {p[1]} % | {p[2]} % | {p[3]} % | | | | | | |")
        text.append("\n".join(lines) + "\n")
    with atomic_file(out / "table1.md") as tmp:
        tmp.write_text("\n".join(text))
