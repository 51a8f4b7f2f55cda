"""`wgp exec-sim`: execute a sample of held-out candidates in physics, resumably, in N processes.

1. **Sample** (`plan_exec`, a pure function of the dataset, n, seed, split and supports): the candidates of
   the dataset (only the test routes of a model run where `split_run` is given) whose support face is
   ±X or ±Y at both ends (`supports`; the paper's trials, drawn from this set, leave three grasp faces,
   L372-L380; the training data keeps every support), stratified over the distance × angle bins
   (`sample_order`): each bin's rows in a seeded order, taken round-robin over the bins, so any n covers
   every bin as evenly as the data allows. Shards are consecutive runs of `shard_size` of them.
2. **Execute**: each shard in a worker (`wgp.parallel`): the batched IK gate (`sims.gate`), then per
   candidate the planner and physics (`sims.executor.Executor`). An exception in one candidate is that
   candidate's `physics_error` (its message in `error`); the run goes on.
3. **Resume**: `exec.json` records the identity (dataset, sample, config) and each finished shard with
   the sha256 of its files; a rerun verifies them and runs only what is missing. A different identity is
   an error unless `overwrite`.

Layout of an output directory::

    OUT/exec.json                           identity, config, the shards written so far
    OUT/results/shard-00000.parquet         one row per candidate: `RESULT_COLUMNS`, plus its labels
    OUT/trajectories/shard-00000.parquet    one row per candidate run in physics: candidate_id, rate (Hz),
                                            phase (T,) int8 index into `PHASES`, q, q_target (T, 9) rad / m,
                                            object_pose (T, 7), contacts (T,) int8 bitmask (`sims.world`)
"""

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa

from wgp.fields import integer
from wgp.config import RunConfig, config_hash, run_config_from_dict
from wgp.dataset import MANIFEST_NAME, TARGET_COLUMNS, TARGET_SETS, open_dataset
from wgp.errors import InputError
from wgp.context import SALT_PLAN, make_robot_context, seed_keys
from wgp.scene import SIDE_SUPPORTS, build_scene
from wgp.parallel import check_backend
from wgp.transforms import check_poses

from .executor import EXECUTOR_VERSION, FAILURES, RECORD_TYPES, ExecConfig, Executor
from wgp.runs import EXEC_FORMAT, EXEC_MANIFEST, MODEL_FORMAT, MODEL_MANIFEST, RunDir, file_sha256, read_results, read_run_manifest

__all__ = ["DEFAULT_N", "LABEL_SETS", "RESULT_COLUMNS", "ExecPlan", "plan_exec", "sample_order", "check_supports", "run_exec_sim", "read_exec_results",
           "executed_outcomes", "make_executor", "stratified_order", "label_agreement", "summarize_exec", "plan_seeds", "results_table", "trajectory_table", "trajectory_accuracy"]

LABEL_SETS = {  # name -> (IK label, collision-free label): 1 = feasible
    **TARGET_SETS,  # paper, gt, exec (wgp.dataset)
    "full": ("ik_full", "collision_full"),  # diagnostics: collision_full is 1 = a collision (inverted below)
}
_CANDIDATE_COLUMNS = ("candidate_id", "pick_id", "route_id", "dist_bin", "ang_bin", "support_face_i", "support_face_f",
                      "T_W_Oi", "T_Oi_G", "T_W_Of")
_LABEL_COLUMNS = (*TARGET_COLUMNS, "ik_full", "collision_full")
_KEPT_COLUMNS = ("candidate_id", "pick_id", "route_id", "dist_bin", "ang_bin", "support_face_i", "support_face_f")
RESULT_COLUMNS = (*_KEPT_COLUMNS, *_LABEL_COLUMNS, *RECORD_TYPES)
"""Columns of results/*.parquet."""


@dataclass(frozen=True)
class ExecPlan:
    """The sampled candidates of an exec-sim run, in run order.

    Attributes:
        data: the dataset directory.
        run_config: the dataset's RunConfig (scene, template, label settings).
        rows: candidate and label columns (n, ...) of the sample, as numpy.
        shard_rows: candidates per shard.
        identity: what a rerun must match to continue the run.
    """

    data: Path
    run_config: RunConfig
    rows: dict
    shard_rows: list
    identity: dict

    def shard(self, i: int) -> dict:
        start = sum(self.shard_rows[:i])
        return {k: v[start : start + self.shard_rows[i]] for k, v in self.rows.items()}


def stratified_order(bins: np.ndarray, seed: int) -> np.ndarray:
    """(n,) row order: each bin's rows (bins (n,) int) in a seeded order, taken round-robin over the bins."""
    rng = np.random.default_rng([seed, 0x6578])
    rank = np.empty(len(bins), np.int64)
    for b in np.unique(bins):
        rows = np.flatnonzero(bins == b)
        rank[rng.permutation(rows)] = np.arange(rows.size)
    return np.lexsort((bins, rank))


def _test_routes(split_run) -> tuple[np.ndarray, dict]:
    """The test routes of a model run and its dataset identity."""
    info = read_run_manifest(split_run, MODEL_MANIFEST, MODEL_FORMAT, error=InputError, prefix="--split ")
    if not isinstance(info.get("split_routes"), dict) or "test" not in info["split_routes"]:
        raise InputError(f"--split {split_run}/{MODEL_MANIFEST} has no test routes (a pose-split run?); execute with a "
                         "route-split model run")
    return np.asarray(info["split_routes"]["test"]), info["dataset"]


def check_supports(supports) -> tuple[int, ...]:
    """The support faces allowed at both ends of what is executed: distinct faces in 0..5, as a sorted tuple."""
    faces = tuple(sorted({int(f) for f in supports})) if isinstance(supports, (tuple, list)) else ()
    if not faces or any(not 0 <= f <= 5 for f in faces) or len(faces) != len(supports):
        raise InputError(f"supports must be distinct support faces in 0..5 (+X, -X, +Y, -Y, +Z, -Z), got {supports!r}")
    return faces


def sample_order(cols: dict, pool: np.ndarray, seed: int, supports=SIDE_SUPPORTS) -> np.ndarray:
    """Rows of `pool` (k,) whose support faces at pick and place are both in `supports`, in the executed set's
    order: stratified over the distance × angle bins (`stratified_order`) of the dataset columns `cols`."""
    faces = np.array(check_supports(supports))
    pool = pool[np.isin(cols["support_face_i"][pool], faces) & np.isin(cols["support_face_f"][pool], faces)]
    n_ang = int(cols["ang_bin"].max()) + 1 if len(cols["ang_bin"]) else 1
    return pool[stratified_order(cols["dist_bin"][pool].astype(np.int64) * n_ang + cols["ang_bin"][pool], seed)]


DEFAULT_N = 10_000
"""Candidates executed when none are asked for (or every available one, where fewer): the paper's trajectory set."""


def plan_exec(data, n: int | None = None, *, seed: int = 0, split_run=None, shard_size: int = 20, supports=SIDE_SUPPORTS,
              config: ExecConfig = ExecConfig(), device: str = "cpu") -> ExecPlan:
    """Sample n candidates of the dataset `data` (see the module docstring); `supports` (faces 0..5) at both ends.
    n None: `DEFAULT_N`, or every available candidate where fewer."""
    if n is not None:
        n = integer("n", n, 1, 10**8)
    shard_size = integer("shard_size", shard_size, 1, 10**6)
    supports = check_supports(supports)
    data = Path(data)
    ds = open_dataset(data)
    cols = ds.to_numpy([*_CANDIDATE_COLUMNS, *_LABEL_COLUMNS])
    manifest_sha = file_sha256(data / MANIFEST_NAME)
    pool = np.arange(len(cols["candidate_id"]))
    split = None
    if split_run is not None:
        routes, run_data = _test_routes(split_run)
        if run_data.get("manifest_sha256") != manifest_sha:
            raise InputError(f"--split {split_run} was trained on another dataset ({run_data.get('path')}), not {data}")
        pool = np.flatnonzero(np.isin(cols["route_id"], routes))
        split = str(Path(split_run).resolve())
    take = sample_order(cols, pool, seed, supports)
    where = f"{data}" + (" (test routes)" if split else "") + f" with support faces {list(supports)} at both ends"
    if take.size == 0:
        raise InputError(f"no candidates are available in {where}")
    n = min(DEFAULT_N, take.size) if n is None else n
    if take.size < n:
        raise InputError(f"--n {n} is more than the {take.size} candidates available in {where}")
    take = take[:n]
    rows = {k: v[take] for k, v in cols.items()}
    for k in ("T_W_Oi", "T_Oi_G", "T_W_Of"):  # a bad pose is an error before anything is drawn or written
        check_poses(f"{data} column {k}", rows[k])
    shard_rows = [min(shard_size, n - s) for s in range(0, n, shard_size)]
    identity = {
        "format": EXEC_FORMAT,
        "executor_version": EXECUTOR_VERSION,
        "dataset_manifest_sha256": manifest_sha,
        "split_run": split,
        "supports": list(supports),
        "seed": int(seed),
        "n": n,
        "device": device,
        "exec_config": json.loads(json.dumps(dataclasses.asdict(config))),
        "sample_sha256": hashlib.sha256(rows["candidate_id"].astype(np.int64).tobytes()).hexdigest(),
        "shard_rows": shard_rows,
    }
    return ExecPlan(data=data, run_config=run_config_from_dict(ds.manifest["config"]), rows=rows, shard_rows=shard_rows,
                    identity=identity)


def make_executor(run_config: RunConfig, config: ExecConfig, device: str) -> Executor:
    """The Executor of a dataset's RunConfig (its scene, template and label settings)."""
    scene = build_scene(run_config.scene)
    ctx = make_robot_context(scene, template=run_config.template, labels=run_config.labels, device=device)
    return Executor(ctx, scene, config, device=device)


def trajectory_table(ids: list, rate: float, trajs: list) -> pa.Table:
    def lists(values, width=None):
        offsets = np.concatenate([[0], np.cumsum([len(v) for v in values])]).astype(np.int32)
        flat = np.concatenate(values) if values else np.zeros((0,) + ((width,) if width else ()))
        inner = pa.array(flat.reshape(-1).astype(np.float32 if width else np.int8))
        if width:
            inner = pa.FixedSizeListArray.from_arrays(inner, width)
        return pa.ListArray.from_arrays(pa.array(offsets), inner)

    return pa.table({
        "candidate_id": pa.array(np.asarray(ids, np.int64)),
        "rate": pa.array(np.full(len(ids), rate, np.float32)),
        "phase": lists([t["phase"] for t in trajs]),
        "q": lists([t["q"] for t in trajs], 9),
        "q_target": lists([t["q_target"] for t in trajs], 9),
        "object_pose": lists([t["object_pose"] for t in trajs], 7),
        "contacts": lists([t["contacts"].astype(np.int8) for t in trajs]),
    })


def plan_seeds(keys: np.ndarray, seed: int) -> np.ndarray:
    """(n,) planner seeds of candidates with stable int keys (n,) in a run with `seed`."""
    return seed_keys(np.asarray(keys, np.int64) + (np.int64(seed) << 32), SALT_PLAN)


def _run_shard(executor: Executor, run: RunDir, index: int, rows: dict, seed: int) -> tuple[dict, dict]:
    """Gate, plan and execute one shard and write its files; returns (manifest entry, timings)."""
    t0 = time.perf_counter()
    ids = rows["candidate_id"].astype(np.int64)
    T = {k: rows[k].astype(np.float64) for k in ("T_W_Oi", "T_Oi_G", "T_W_Of")}
    gate = executor.gate(T["T_W_Oi"], T["T_Oi_G"], T["T_W_Of"])
    timings = {"gate": time.perf_counter() - t0, "planning": 0.0, "physics": 0.0}
    records, traj_ids, trajs = [], [], []
    for k, plan_seed in enumerate(plan_seeds(ids, seed)):
        cand = {"T_W_Oi": T["T_W_Oi"][k], "T_O_G": T["T_Oi_G"][k], "T_W_Of": T["T_W_Of"][k]}
        rec, traj = executor.run(gate, k, cand, int(plan_seed))
        records.append(rec)
        timings["planning"] += rec["planning_time"]
        timings["physics"] += rec["physics_time"]
        if traj is not None:
            traj_ids.append(ids[k])
            trajs.append(traj)
    columns = {k: rows[k] for k in (*_KEPT_COLUMNS, *_LABEL_COLUMNS)}
    entry = run.write_shard(index, results_table(columns, records),
                            {"trajectories": trajectory_table(traj_ids, executor.rate, trajs)})
    timings["shard"] = time.perf_counter() - t0
    return entry, timings


def results_table(columns: dict, records: list[dict]) -> pa.Table:
    """The result rows: the given numpy columns (n,), then the n outcome records' `RECORD_FIELDS` (typed, so shards concatenate)."""
    return pa.table({**{k: pa.array(np.asarray(v)) for k, v in columns.items()},
                     **{k: pa.array([r[k] for r in records], type=t) for k, t in RECORD_TYPES.items()}})


def run_exec_sim(data, out, *, n: int | None = None, workers: int = 1, seed: int = 0, split_run=None, shard_size: int = 20,
                 supports=SIDE_SUPPORTS, config: ExecConfig = ExecConfig(), device: str = "cpu", overwrite: bool = False,
                 progress: Callable | None = None, backend: str = "local", address: str = "auto") -> dict:
    """Execute n sampled candidates of the dataset `data` into `out` (see the module docstring); returns the summary.

    Args:
        progress: called as progress(candidates_done, candidates_total, successes).
        backend: "local" (a process pool on this machine) or "ray" (`workers` Ray actors; the ray extra).
        address: the Ray cluster for backend "ray": "auto" joins a running one or starts a local one.
    """
    t_start = time.perf_counter()
    workers = integer("workers", workers, 1, 256)
    check_backend(backend)
    plan = plan_exec(data, n, seed=seed, split_run=split_run, shard_size=shard_size, supports=supports, config=config,
                     device=device)
    run = RunDir(out, EXEC_MANIFEST, EXEC_FORMAT, plan.identity,
                 {"data": str(plan.data.resolve()), "dataset_config_hash": config_hash(plan.run_config)})
    r = run.run(lambda i: (run, i, plan.shard(i), seed), setup=make_executor, setup_args=(plan.run_config, config, device),
                task=_run_shard, workers=workers, overwrite=overwrite, progress=progress, what="exec-sim",
                backend=backend, address=address)
    summary = summarize_exec(out)
    summary.update(seconds=time.perf_counter() - t_start, executed_now=r["ran"], timings=r["timings"], workers=workers,
                   candidates_per_min=60.0 * r["ran"] / r["wall"] if r["ran"] else 0.0)
    return summary


def read_exec_results(out) -> dict[str, np.ndarray]:
    """All result rows of the exec-sim run at `out` (`RESULT_COLUMNS`), its files checked."""
    return read_results(out, EXEC_MANIFEST, EXEC_FORMAT)


def executed_outcomes(res: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ik_ok, col_free, col_known), each (n,) bool, of result rows: the executed truth of the two heads.

    IK = the gate and the planner succeeded; COL = no executed collision, known only where physics ran.
    """
    ik_ok = res["gate"].astype(bool) & res["plan"].astype(bool)
    col_known = ik_ok & (res["failure"] != "physics_error")
    return ik_ok, res["failure"] != "collision", col_known


def label_agreement(res: dict) -> list[dict]:
    """How well each stored label set predicts the executed outcomes: one row per label set.

    Columns: IK accuracy (label vs gate and planner success), COL accuracy (label vs no executed collision,
    where physics ran), success accuracy (both labels feasible vs an executed success), and the rows each used.
    Unknown labels (-1) are left out, and so are label sets a run's results do not hold (runs before y_col_exec).
    """
    ik_ok, col_free, col_known = executed_outcomes(res)
    success = res["success"].astype(bool)
    rows = []
    for name, (ik_name, col_name) in LABEL_SETS.items():
        if col_name not in res:
            continue
        ik = res[ik_name].astype(np.float64)
        col = res[col_name].astype(np.float64)
        if name == "full":
            col = np.where(np.isnan(col), np.nan, 1.0 - col)
        ik_known = ik >= 0
        col_ok = (col >= 0) & col_known
        both = ik_known & (col >= 0)
        pred = (ik == 1) & (col == 1)
        rows.append({
            "label_set": name, "ik_label": ik_name, "col_label": col_name,
            "ik_accuracy": float(np.mean((ik[ik_known] == 1) == ik_ok[ik_known])) if ik_known.any() else math.nan,
            "col_accuracy": float(np.mean((col[col_ok] == 1) == col_free[col_ok])) if col_ok.any() else math.nan,
            "success_accuracy": float(np.mean(pred[both] == success[both])) if both.any() else math.nan,
            "ik_rows": int(ik_known.sum()), "col_rows": int(col_ok.sum()), "success_rows": int(both.sum()),
        })
    return rows


def summarize_exec(out) -> dict:
    """Counts and rates of the exec-sim run at `out`: success, failures by reason, planner and physics figures."""
    res = read_exec_results(out)
    n = len(res["candidate_id"])
    success = res["success"].astype(bool)
    ok = success & np.isfinite(res["e_t"])
    return {
        "candidates": n,
        "success_rate": float(success.mean()),
        "failures": {f: int((res["failure"] == f).sum()) for f in FAILURES if f != "none"},
        "gate_rate": float(res["gate"].mean()),
        "plan_rate": float(res["plan"][res["gate"]].mean()) if res["gate"].any() else math.nan,
        "planner_calls": int(res["planner_calls"].sum()),
        "planning_time_mean": float(res["planning_time"][res["gate"]].mean()) if res["gate"].any() else math.nan,
        "physics_time_mean": float(res["physics_time"][res["plan"]].mean()) if res["plan"].any() else math.nan,
        "e_t_mean": float(res["e_t"][ok].mean()) if ok.any() else math.nan,
        "e_R_mean": float(res["e_R"][ok].mean()) if ok.any() else math.nan,
        "agreement": label_agreement(res),
    }


def trajectory_accuracy(ckpt, exec_dir) -> dict:
    """Table 2's trajectory-set accuracy of a model run on an exec-sim run: {"ik", "col", "ik_rows", "col_rows"}.

    IK is right where p_ik ≥ 0.5 matches the gate-and-planner success; COL where p_col ≥ 0.5 matches "no
    executed collision", on the candidates that ran in physics (`executed_outcomes`).
    """
    from wgp.train import load_model, score

    res = read_exec_results(exec_dir)
    manifest = read_run_manifest(exec_dir, EXEC_MANIFEST, EXEC_FORMAT)
    model, info = load_model(ckpt)
    data = Path(manifest["data"])
    if info["dataset"]["manifest_sha256"] != manifest["identity"]["dataset_manifest_sha256"]:
        raise InputError(f"--ckpt {ckpt} was trained on another dataset than the exec-sim run {exec_dir} ({data})")
    cols = open_dataset(data).to_numpy(["candidate_id", "T_W_Oi", "T_Oi_G", "T_W_Of", "meta"])
    rows = np.minimum(np.searchsorted(cols["candidate_id"], res["candidate_id"]), len(cols["candidate_id"]) - 1)
    if not np.array_equal(cols["candidate_id"][rows], res["candidate_id"]):
        raise InputError(f"the exec-sim run {exec_dir} holds candidates that are not in its dataset {data}")
    p_ik, p_col = score(model, info, *(cols[k][rows] for k in ("T_W_Oi", "T_Oi_G", "T_W_Of", "meta")))
    ik_ok, col_free, col_known = executed_outcomes(res)
    return {"ik": float(np.mean((p_ik >= 0.5) == ik_ok)), "col": float(np.mean(((p_col >= 0.5) == col_free)[col_known]))
            if col_known.any() else math.nan, "ik_rows": int(len(ik_ok)), "col_rows": int(col_known.sum())}
