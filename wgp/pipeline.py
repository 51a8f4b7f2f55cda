"""The label pipeline behind `wgp label`: plan, shard, label in N processes, resume, summarise.

1. **Plan** (`plan_run`, in the calling process, a pure function of the RunConfig): scene, grasps,
   pick and place episodes, Algorithm 2 pairs, and shard boundaries. Shards are contiguous runs of
   whole picks (a pick and all its pairs, so pick-side work is done once per pick) of about
   `shard_candidates` rows. Nothing here depends on the worker count, so the same config and seed
   give the same shards for any `workers`.
2. **Label**: each shard goes to a worker (a `spawn` process pool of `workers` processes, or the
   calling process when workers = 1; each worker's kernels get cores // workers CPU threads, so
   the processes do not oversubscribe the cores). A worker builds its label context once, then per shard
   calls `label_shard(context, picks, pairs)` and writes the shard atomically (`wgp.dataset`). A worker
   process that dies has its shards rerun on a new one (`wgp.parallel`).
3. **Manifest**: only the calling process writes `manifest.json`, atomically, after finished shards
   (at most once a second, and at the end: `wgp.parallel.map_shards`); a shard counts as done once it
   is in the manifest with its sha256.
4. **Resume**: rerunning into the same directory verifies the manifest's identity (schema version,
   config hash, labeller, device, and the plan's shard sizes) and each listed shard's sha256, then
   labels only the missing shards. A different identity is an error unless `overwrite`, which
   deletes the old dataset files first. A directory with other content is never touched.

The labeller is a module exposing
``make_label_context(scene, *, template, labels, device) -> context`` (the run's Scene,
TemplateConfig and LabelConfig) and ``label_shard(context, picks, pairs) -> dict``;
`DEFAULT_LABELLER` ("wgp.labels") is the real one and `labeller=` names another (tests use a
stand-in). `label_shard` gets:

- ``picks``: the shard's n picks: ``pick_id`` (n,), ``T_W_Oi`` (n, 7), ``T_O_G`` (n, 7),
  ``grasp`` (n,) row of the run's GraspSet, ``grasp_id`` (n,), ``pedestal`` (n,),
  ``support_face`` (n,), ``spin`` (n,) rad;
- ``pairs``: its m candidates: ``candidate_id`` (m,) row of the plan, ``pick_row`` (m,) row of
  ``picks``, ``place_id`` (m,),
  ``T_W_Of`` (m, 7), ``pedestal``, ``support_face``, ``spin``, ``distance`` (m), ``angle``
  (rad), ``dist_bin``, ``ang_bin``, ``route_id`` (each (m,));

and returns the `wgp.dataset.LABEL_COLUMNS` for the m candidates (flags and targets required). A
row's labels must depend only on what that row is (the real labeller keys its random streams by the
candidate's poses, `wgp.context.content_keys`), so shard size, order and run seed change nothing. A labeller may expose ``label_definition(labels) -> dict``
(everything its labels depend on beyond the config: its version, library defaults) and
``LABELLER_VERSION``; both are part of the run's identity.
If the context has a ``timings`` dict (seconds by stage, e.g. "ik", "collision", accumulated over
calls), the pipeline records each shard's increase.
"""

import importlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .versions import package_versions
from .fields import integer
from .config import RunConfig, config_hash, config_to_dict
from .dataset import (
    LABEL_COLUMNS,
    MANIFEST_NAME,
    POSE_FIELDS,
    REQUIRED_LABEL_COLUMNS,
    SCHEMA_VERSION,
    SHARD_DIR,
    TARGET_COLUMNS,
    UNKNOWN,
    open_dataset,
    read_manifest,
    write_shard,
)
from .episodes import EpisodeSet, build_episodes
from .errors import ConfigError, DatasetError
from .grasps import GraspSet, generate_grasps
from .pairing import PairSet, pair_episodes
from .scene import Scene, build_scene
from .runs import LABEL_FORMAT, KINDS, TEMP_GLOB, remove_temp_files, resume_folder, verified_shards, write_json_atomic, writer_lock
from .parallel import check_backend, map_shards

__all__ = ["DEFAULT_LABELLER", "RunPlan", "LabelSummary", "plan_run", "shard_inputs", "run_label", "summarize"]

DEFAULT_LABELLER = "wgp.labels"
"""Module that provides make_label_context / label_shard for real runs."""

Progress = Callable[[int, int], None]
"""progress(candidates_done, candidates_total); first called with the count already on disk."""


@dataclass(frozen=True, eq=False)
class RunPlan:
    """Everything a run labels, before any labelling.

    Attributes:
        config: the run config.
        scene, grasps: built from it.
        picks, places: the pick and place episode sets.
        pairs: the Algorithm 2 pairs (candidate i = row i).
        shard_bounds: (S + 1,) int64 candidate offsets; shard s is rows [bounds[s], bounds[s+1]).
    """

    config: RunConfig
    scene: Scene
    grasps: GraspSet
    picks: EpisodeSet
    places: EpisodeSet
    pairs: PairSet
    shard_bounds: np.ndarray

    @property
    def candidates(self) -> int:
        return len(self.pairs)

    @property
    def shard_count(self) -> int:
        return len(self.shard_bounds) - 1

    @property
    def shard_rows(self) -> list[int]:
        return np.diff(self.shard_bounds).tolist()


def _shard_bounds(pick: np.ndarray, target: int) -> np.ndarray:
    """Offsets cutting the pick-grouped pair list into runs of whole picks of about `target` rows."""
    M = len(pick)
    starts = np.flatnonzero(np.r_[True, pick[1:] != pick[:-1]]) if M else np.zeros(0, dtype=np.int64)
    bounds = [0]
    while bounds[-1] < M:
        k = np.searchsorted(starts, bounds[-1] + target)
        bounds.append(int(starts[k]) if k < len(starts) else M)
    return np.array(bounds, dtype=np.int64)


def plan_run(config: RunConfig) -> RunPlan:
    """Scene, grasps, episodes, pairs and shard boundaries of `config` (deterministic)."""
    scene = build_scene(config.scene)
    grasps = generate_grasps(config.grasps, scene.cuboid_size)
    if len(grasps) == 0:
        raise ConfigError("the grasp config leaves no grasp that fits the gripper; widen grasps.v_fracs or max_opening")
    _check_size(config, scene, len(grasps))
    picks = build_episodes(scene, grasps, config.episodes, seed=config.seed, role="pick")
    places = build_episodes(scene, grasps, config.episodes, seed=config.seed, role="place")
    pairs = pair_episodes(picks, places, scene.pedestal_centers, config.pairing, seed=config.seed)
    if len(pairs) == 0:
        raise ConfigError("the config gives no candidate pairs (check episodes.pedestals, pairing routes and distances)")
    bounds = _shard_bounds(pairs.pick, config.shard_candidates)
    return RunPlan(config=config, scene=scene, grasps=grasps, picks=picks, places=places, pairs=pairs, shard_bounds=bounds)


MAX_CANDIDATES = 10**8
"""Most candidates a run may plan (about 100 x the paper preset)."""
_BYTES_PER_CANDIDATE = 113  # the paper preset's shards: 104 MB for 921,600 candidates


def _check_size(config: RunConfig, scene: Scene, grasps: int) -> None:
    """ConfigError before any episode is built where an upper bound on the candidates (pedestals x support faces
    x spins x grasps x pairs_per_pick) is above MAX_CANDIDATES."""
    e = config.episodes
    pedestals = len(e.pedestals) or scene.pedestal_count
    per_pick = config.pairing.pairs_per_pick
    bound = pedestals * len(e.support_faces) * e.spin_count * (min(e.max_grasps, grasps) or grasps) * per_pick
    if bound > MAX_CANDIDATES:
        raise ConfigError(f"the config could plan up to {bound:,} candidates ({pedestals} pedestals x {len(e.support_faces)} "
                          f"support faces x {e.spin_count} spins x {min(e.max_grasps, grasps) or grasps} grasps x "
                          f"{per_pick} pairs per pick, about {bound * _BYTES_PER_CANDIDATE / 1e9:,.0f} GB of shards); at most {MAX_CANDIDATES:,} "
                          "are allowed")


_PAIR_COLUMNS = ("distance", "angle", "dist_bin", "ang_bin", "route_id")  # PairSet fields copied per candidate


def _pose_columns(episodes: EpisodeSet, rows: np.ndarray, suffix: str = "") -> dict:
    """The `POSE_FIELDS` of `episodes` at `rows`, each name followed by `suffix`."""
    return {f"{k}{suffix}": getattr(episodes, k)[rows] for k in POSE_FIELDS}


def shard_inputs(plan: RunPlan, index: int) -> tuple[dict, dict, dict]:
    """(picks, pairs, base columns) of shard `index`: the labeller inputs and the non-label dataset columns."""
    lo, hi = int(plan.shard_bounds[index]), int(plan.shard_bounds[index + 1])
    P, E, G = plan.pairs, plan.picks, plan.grasps
    pick_id, place_id = P.pick[lo:hi], P.place[lo:hi]
    first = np.r_[True, pick_id[1:] != pick_id[:-1]]  # pairs are grouped by pick
    shard_picks, pick_row = pick_id[first], np.cumsum(first) - 1
    g = E.grasp[shard_picks]
    picks = {
        "pick_id": shard_picks,
        "T_W_Oi": E.T_W_O[shard_picks],
        "T_O_G": G.T_O_G[g],
        "grasp": g.astype(np.int64),
        "grasp_id": E.grasp_id[shard_picks],
        **_pose_columns(E, shard_picks),
    }
    pairs = {
        "candidate_id": np.arange(lo, hi, dtype=np.int64),
        "pick_row": pick_row.astype(np.int64),
        "place_id": place_id,
        "T_W_Of": plan.places.T_W_O[place_id],
        **_pose_columns(plan.places, place_id),
        **{k: getattr(P, k)[lo:hi] for k in _PAIR_COLUMNS},
    }
    gp = g[pick_row]
    base = {
        "candidate_id": np.arange(lo, hi, dtype=np.int64),
        "pick_id": pick_id,
        "place_id": place_id,
        "grasp_id": E.grasp_id[pick_id],
        **_pose_columns(E, pick_id, "_i"),
        **{f"{k}_f": pairs[k] for k in POSE_FIELDS},
        "T_W_Oi": E.T_W_O[pick_id],
        "T_Oi_G": G.T_O_G[gp],
        "T_W_Of": pairs["T_W_Of"],
        "meta": G.meta[gp],
        "grasp_face": G.face[gp],
        "closing_width": G.closing_width[gp],
        **{k: pairs[k] for k in _PAIR_COLUMNS},
    }
    return picks, pairs, base


def _load_labeller(name: str):
    """The labeller module `name` (make_label_context, label_shard): the one place labels are plugged in."""
    try:
        module = importlib.import_module(name)
    except ImportError as e:
        raise ConfigError(f"labeller module {name!r} cannot be imported: {e}") from None
    for attr in ("make_label_context", "label_shard"):
        if not callable(getattr(module, attr, None)):
            raise ConfigError(f"labeller module {name!r} has no {attr}()")
    return module


def _check_labels(labels: dict, m: int) -> dict:
    unknown = sorted(set(labels) - set(LABEL_COLUMNS))
    missing = sorted(set(REQUIRED_LABEL_COLUMNS) - set(labels))
    if unknown or missing:
        raise DatasetError(f"the labeller's columns do not fit the dataset schema: unknown {unknown}, missing {missing}")
    ik = np.asarray(labels["ik"], dtype=bool)
    pt, col = (np.asarray(labels[k], dtype=object) for k in ("pt_collision", "col_collision"))  # None = unknown
    y_col = np.where(ik, pt != True, np.where(col == None, UNKNOWN, col != True)).astype(np.int8)  # noqa: E711, E712
    if len(ik) != m or not (np.array_equal(np.asarray(labels["y_ik"]) == 1, ik) and np.array_equal(np.asarray(labels["y_col"]), y_col)):
        raise DatasetError("the labeller's y_ik / y_col do not follow the flags (y_ik = ik, y_col = collision-free, -1 = unknown)")
    return labels


def _make_context(labeller, config: RunConfig, device: str):
    return labeller.make_label_context(build_scene(config.scene), template=config.template, labels=config.labels, device=device)


def _label_and_write(labeller, context, out_dir: Path, index: int, picks: dict, pairs: dict, base: dict):
    """Label one shard and write it; returns (manifest entry, timings)."""
    before = dict(getattr(context, "timings", {}))
    t0 = time.perf_counter()
    labels = dict(labeller.label_shard(context, picks, pairs))
    timings = {k: float(v) - before.get(k, 0.0) for k, v in getattr(context, "timings", {}).items()}
    timings["label"] = time.perf_counter() - t0
    labels = _check_labels(labels, len(base["candidate_id"]))
    t1 = time.perf_counter()
    entry = write_shard(out_dir, index, {**base, **labels})
    timings["io"] = time.perf_counter() - t1
    return entry, timings


def _setup(config: RunConfig, device: str, labeller_name: str):
    labeller = _load_labeller(labeller_name)
    return labeller, _make_context(labeller, config, device)


def _shard_task(state, out_dir: Path, index: int, picks: dict, pairs: dict, base: dict):
    return _label_and_write(*state, out_dir, index, picks, pairs, base)


def _identity(plan: RunPlan, labeller: str, module, device: str) -> dict:
    """Manifest fields that must match for a rerun to continue a run."""
    definition = getattr(module, "label_definition", None)
    return {
        "schema_version": SCHEMA_VERSION,
        "config_hash": config_hash(plan.config),
        "labeller": labeller,
        "labeller_version": getattr(module, "LABELLER_VERSION", None),
        "label_definition": None if definition is None else _plain_json(definition(plan.config.labels)),
        "device": device,
        "candidates_total": plan.candidates,
        "shards_total": plan.shard_count,
        "shard_rows": plan.shard_rows,
    }


def _plain_json(value):
    """`value` as it reads back from the manifest's JSON (tuples -> lists), so identities compare equal."""
    return json.loads(json.dumps(value))


def _remove_dataset_files(out: Path) -> None:
    (out / MANIFEST_NAME).unlink(missing_ok=True)
    shards = out / SHARD_DIR
    if shards.is_dir():
        for f in list(shards.glob("shard-*.parquet")) + list(shards.glob(TEMP_GLOB)):
            f.unlink()
        if not any(shards.iterdir()):
            shards.rmdir()


def _prepare_output(out: Path, identity: dict, overwrite: bool) -> tuple[dict[int, dict], bool]:
    """Create or check the output directory; returns the verified finished shards {index: entry} and whether the
    stored manifest says the dataset is complete."""
    manifest = resume_folder(out, MANIFEST_NAME, KINDS[LABEL_FORMAT], read=read_manifest, overwrite=overwrite,
                             differ=lambda m: [k for k, v in identity.items() if m.get(k) != v],
                             remove=lambda: _remove_dataset_files(out), shard_folders=(SHARD_DIR,))
    if manifest is None:
        return {}, False
    return verified_shards(out, manifest.get("shards", []), identity["shard_rows"]), manifest.get("complete") is True


def _write_manifest(out: Path, plan: RunPlan, identity: dict, done: dict[int, dict], *, preset: str | None) -> None:
    manifest = {
        "format": LABEL_FORMAT,
        **identity,
        "seed": plan.config.seed,
        "preset": preset,
        "config": config_to_dict(plan.config),
        "packages": package_versions("numpy", "pyarrow", "warp-lang"),
        "bins": {"distance_edges": list(plan.config.pairing.distance_edges), "angle_edges": list(plan.config.pairing.angle_edges)},
        "routes": [[int(a), int(b)] for a, b in zip(plan.pairs.routes.src, plan.pairs.routes.dst)],
        "complete": len(done) == plan.shard_count,
        "shards": [done[i] for i in sorted(done)],
    }
    write_json_atomic(out / MANIFEST_NAME, manifest)


@dataclass(frozen=True)
class LabelSummary:
    """What a finished run produced.

    Attributes:
        path: the dataset directory.
        candidates: rows in the dataset.
        shards, shards_skipped: shards in total, and already on disk before this run.
        seconds: wall time of this call; candidates_per_s: candidates labelled by it per second.
        rate_ik, rate_col, rate_ik_gt, rate_col_gt, rate_col_exec: fraction of 1 of each target
            (`wgp.dataset.TARGET_COLUMNS`) over its known rows (NaN where the labeller does not give it).
        unknown_col: fraction of rows whose y_col is unknown (-1).
        bins: one dict per non-empty (dist_bin, ang_bin): count and the five rates.
        distance_edges, angle_edges: the bin thresholds (m, rad).
        timings: seconds by stage summed over the shards labelled by this call (plan, label, io,
            and the labeller's own stages such as ik / collision).
    """

    path: Path
    candidates: int
    shards: int
    shards_skipped: int
    seconds: float
    candidates_per_s: float
    rate_ik: float
    rate_col: float
    rate_ik_gt: float
    rate_col_gt: float
    rate_col_exec: float
    unknown_col: float
    bins: list
    distance_edges: tuple
    angle_edges: tuple
    timings: dict = field(default_factory=dict)


def _rate(y: np.ndarray) -> float:
    """Fraction of 1 among the known (0/1) entries of a target; NaN where none is known or the column is absent."""
    known = (y == 0) | (y == 1)
    return float(y[known].mean()) if known.any() else float("nan")


def summarize(path, **run_info) -> LabelSummary:
    """Positive rates per target (over its known rows) overall and per (distance, angle) bin of the dataset at `path`."""
    ds = open_dataset(path)  # every shard checked against its sha256
    cols = ds.to_numpy([*TARGET_COLUMNS, "dist_bin", "ang_bin"])
    n = len(cols["y_ik"])
    bins = []
    if n:
        keys = np.stack([cols["dist_bin"], cols["ang_bin"]], axis=1).astype(np.int64)
        uniq, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        inv = inv.reshape(-1)
        order = np.argsort(inv, kind="stable")
        groups = np.split(order, np.cumsum(counts)[:-1])
        for k, (d, a) in enumerate(uniq):
            bins.append({"dist_bin": int(d), "ang_bin": int(a), "count": int(counts[k]),
                         **{f"rate_{t[2:]}": _rate(cols[t][groups[k]]) for t in TARGET_COLUMNS}})
    edges = ds.manifest["bins"]
    return LabelSummary(
        path=Path(path),
        candidates=n,
        shards=int(ds.manifest["shards_total"]),
        **{f"rate_{t[2:]}": _rate(cols[t]) for t in TARGET_COLUMNS},
        unknown_col=float((cols["y_col"] == UNKNOWN).mean()) if n else 0.0,
        bins=bins,
        distance_edges=tuple(edges["distance_edges"]),
        angle_edges=tuple(edges["angle_edges"]),
        **{"shards_skipped": 0, "seconds": 0.0, "candidates_per_s": 0.0, **run_info},
    )


def _label_shards(plan: RunPlan, module, out: Path, identity: dict, done: dict, *, device: str, workers: int,
                  progress: Progress | None, timings: dict, preset: str | None, backend: str = "local",
                  address: str = "auto") -> int:
    """Label the shards not in `done` (updating it and the manifest as each finishes); returns rows labelled."""
    rows, total = plan.shard_rows, plan.candidates
    n_done = sum(rows[i] for i in done)
    if progress:
        progress(n_done, total)
    todo = [i for i in range(plan.shard_count) if i not in done]
    labelled = 0

    def finish(entry, shard_timings):
        nonlocal n_done, labelled
        done[entry["index"]] = {**entry, "label_seconds": round(shard_timings["label"], 3)}  # the shard's labelling time
        n_done += entry["rows"]
        labelled += entry["rows"]
        for k, v in shard_timings.items():
            timings[k] = timings.get(k, 0.0) + v
        if progress:
            progress(n_done, total)

    t0 = time.perf_counter()
    map_shards(todo, lambda i: (out, i, *shard_inputs(plan, i)), setup=_setup,
               setup_args=(plan.config, device, identity["labeller"]), task=_shard_task, workers=workers,
               on_result=lambda result: finish(*result), save=lambda: _write_manifest(out, plan, identity, done, preset=preset),
               what="label", backend=backend, address=address)
    remove_temp_files(out / SHARD_DIR)  # left by a worker killed mid-write (its shard was rerun)
    timings["label_wall"] = time.perf_counter() - t0
    return labelled


def run_label(
    config: RunConfig,
    out_dir,
    *,
    device: str = "cpu",
    workers: int = 1,
    overwrite: bool = False,
    progress: Progress | None = None,
    labeller: str = DEFAULT_LABELLER,
    preset: str | None = None,
    backend: str = "local",
    address: str = "auto",
) -> LabelSummary:
    """Label every candidate of `config` into the dataset directory `out_dir` (see the module docstring).

    Args:
        config: the run config.
        out_dir: dataset directory; created if missing, resumed if it holds the same run.
        device: Warp device of the labeller ("cpu", "cuda:0").
        workers: processes, in [1, 256]; 1 labels in the calling process.
        overwrite: replace a dataset of a different run in `out_dir`.
        progress: called as progress(candidates_done, candidates_total).
        labeller: module with make_label_context / label_shard.
        preset: the preset name, recorded in the manifest.
        backend: "local" (a process pool on this machine) or "ray" (`workers` Ray actors; the ray extra).
        address: the Ray cluster for backend "ray": "auto" joins a running one or starts a local one.
    """
    t_start = time.perf_counter()
    workers = integer("workers", workers, 1, 256)
    check_backend(backend)
    module = _load_labeller(labeller)
    plan = plan_run(config)
    t_plan = time.perf_counter() - t_start
    out = Path(out_dir)
    identity = _identity(plan, labeller, module, device)
    with writer_lock(out) as created:
        done, complete = _prepare_output(out, identity, overwrite)
        skipped = len(done)
        timings: dict[str, float] = {"plan": t_plan}
        try:
            if complete and len(done) == plan.shard_count:
                labelled = 0  # a complete dataset: nothing is written (it may sit on a read-only mount)
                if progress:
                    progress(plan.candidates, plan.candidates)
            else:
                _write_manifest(out, plan, identity, done, preset=preset)
                labelled = _label_shards(plan, module, out, identity, done, device=device, workers=workers,
                                         progress=progress, timings=timings, preset=preset, backend=backend,
                                         address=address)
        except BaseException:
            if created and not done:  # failed before any shard (e.g. a bad device): leave nothing behind
                _remove_dataset_files(out)
            raise
        seconds = time.perf_counter() - t_start
        rate = labelled / timings["label_wall"] if labelled else 0.0
        return summarize(out, shards_skipped=skipped, seconds=seconds, candidates_per_s=rate, timings=timings)
