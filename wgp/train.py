"""Training, evaluation and checkpoints of the feasibility model (paper, "Training and evaluation").

Recipe: AdamW (lr 1e-3, weight decay 3e-4), batch 4096 (smaller on a small training split: at least
`min_steps` = 32 steps per epoch), global grad-norm clip 2.0, a 5-epoch linear
warm-up then cosine decay to 0 at `max_epochs` (per epoch), early stopping on the validation loss
(patience 10; the best epoch's weights are kept; `TrainConfig.stop_on` = balanced_accuracy watches the validation
balanced accuracy instead). Loss: the sum of two class-weighted BCE terms
(IK, COL); each class of a head is weighted n_known / (2 n_class) from the training split's label
frequencies, and unknown targets (−1) are masked out of their head's loss and metrics.

Split: route-disjoint by `route_id` (seeded): whole routes go to train / val / test until each
holds its row fraction, so test routes are never seen in training. The split is stored with the run.

Targets: "paper" = (y_ik, y_col), the paper's Labels section; "gt" = (y_ik_gt, y_col_gt), its Ground
Truth section; "exec" = (y_ik_gt, y_col_exec), the Ground Truth with the pick side's collisions, which
the executed simulation also counts (docs/dataset.md). The model code is the same for all three.

A run directory holds ``model.pt`` (the state_dict, loaded with ``weights_only=True``) and
``run.json`` (feature variant, rotation, target set, normalisation constants, the train config, the
split, the dataset's identity, package versions, history and test metrics). While training, ``checkpoint.pt``
holds the state after the last finished epoch (weights, optimiser, schedule, both RNGs, early-stopping
state): the same command resumes from it after a kill, to the same final weights. Same data, config, seed and
torch thread count (`TrainConfig.threads`; the count used is in run.json `resolved`) ⇒ the same weights,
bit for bit, on the CPU; another thread count sums in another order and gives other weights.
"""

import dataclasses
import io
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F

from .fields import integer, number
from .versions import package_versions
from .config import run_config_from_dict
from .dataset import MANIFEST_NAME, POSE_COLUMNS, TARGET_SETS, UNKNOWN, open_dataset
from .errors import ConfigError, DatasetError, WgpError
from .features import Normalization, encode, feature_spec, gripper_about_base
from .grasps import HALF_TURNS, in_half_turned_frame
from .model import TRUNK, FeasibilityMLP
from .runs import MODEL_FORMAT, MODEL_MANIFEST, atomic_file, file_sha256, write_json_atomic, writer_lock
from .scene import build_scene
from .transforms import pose_mul, turned_about_z

__all__ = ["SPLITS", "STOP_ON", "TrainConfig", "CheckpointError", "route_split", "pose_split", "make_split", "split_overlap",
           "lookup_scores", "lookup_baseline", "nearest_ik_coordinates", "nearest_ik_scores", "nearest_ik_lookup",
           "train_model", "load_model", "evaluate", "score", "score_pool", "head_metrics", "PAPER_TABLE2", "ABLATIONS", "ablate"]

HEADS = ("ik", "col")
SPLITS = ("route", "pose")
"""Split kinds: route-disjoint (the paper's) or pose-disjoint (`pose_split`)."""
STOP_ON = ("loss", "balanced_accuracy")
"""Early stopping's validation measures (`TrainConfig.stop_on`)."""
_INPUT_COLUMNS = ("T_W_Oi", "T_Oi_G", "T_W_Of", "meta")
_POSE_I, _POSE_F = POSE_COLUMNS["pick"], POSE_COLUMNS["place"]
_KEY_COLUMNS = (*_POSE_I, *_POSE_F, "grasp_id", "grasp_face")
_RUN_FIELDS = ("feature", "normalization", "train", "dataset")  # run.json objects every reader needs


class CheckpointError(WgpError):
    """A run directory is missing, corrupt, or does not fit the data it is applied to."""


@dataclass(kw_only=True, frozen=True)
class TrainConfig:
    """Settings of one training run (all in run.json)."""

    variant: str = "main"
    """Feature variant: main, a1 (no corners), a2 (Rel), a3 (no meta), a4 (Gpose Place)."""
    rotation: str = "6d"
    """Rotation encoding: 6d or quat."""
    target: str = "paper"
    """Target set: paper (y_ik, y_col), gt (y_ik_gt, y_col_gt) or exec (y_ik_gt, y_col_exec)."""
    seed: int = 0
    """Seed of the split, the initial weights, dropout and the batch order, in [0, 2**31)."""
    batch_size: int = 4096
    """Rows per step, in [1, 10**6]."""
    lr: float = 1e-3
    """AdamW peak learning rate, in (0, 1]."""
    weight_decay: float = 3e-4
    """AdamW weight decay, in [0, 1]."""
    grad_clip: float = 2.0
    """Global gradient-norm clip, in (0, 100]."""
    warmup_epochs: int = 5
    """Linear warm-up epochs, in [0, 1000]."""
    max_epochs: int = 80
    """Epoch budget (the cosine decay reaches 0 here), in [1, 10000]. 80 (ours: the paper gives none) scores as 200
    do on the paper's targets and keeps main on 10⁶ rows within 15 min up to 10.6 s an epoch (docs/model.md)."""
    patience: int = 10
    """Early stopping: epochs without a better validation measure (`stop_on`), in [1, 1000] (`--patience`)."""
    split: tuple[float, float, float] = (0.8, 0.1, 0.1)
    """Row fractions of the train / val / test routes, each in (0, 1), summing to 1."""
    split_kind: str = "route"
    """route (the paper's: whole routes held out) or pose (whole object poses held out, `pose_split`)."""
    stop_on: str = "loss"
    """What early stopping watches on the validation rows: loss (the training loss; the default) or balanced_accuracy
    (the mean of the two heads' at threshold 0.5; ours). On unseen poses (the pose split) confident mistakes raise the
    loss epochs before the accuracy stops improving (docs/model.md)."""
    base_turn: float = 0.0
    """Augmentation (ours; 0 = off, the paper's recipe), in [0, π] rad: at every step each training row is, with
    probability 1/2, turned about the robot base's z axis (both object poses, by one angle uniform in
    [−base_turn, base_turn]) and its COL target masked. IK feasibility does not change under that turn (joint 1 is
    the axis; `bench/base_turn.py` measures it), collisions do (the pedestal grid stays). It helps on unseen poses
    (the pose split, docs/model.md)."""
    cuboid_symmetry: bool = False
    """Augmentation (ours; off = the paper's recipe): at every step each training row is described in one of the
    cuboid's four object frames (the identity and the half turns about its x, y, z axes, from which it looks the
    same; `wgp.grasps.in_half_turned_frame`), drawn uniformly: ᵂT_Oi S, S⁻¹ ᴼⁱT_G, ᵂT_Of S and the grasp meta of
    that frame. The cuboid and the gripper are where they were, so every target is kept (`bench/base_turn.py`
    measures it). It helps on unseen poses (the pose split) and costs a little on the route split (docs/model.md)."""
    min_steps: int = 32
    """Least optimiser steps per epoch, in [1, 10**6]: on a small training split the batch shrinks to
    ceil(train rows / min_steps), so an epoch budget cannot starve the model (run.json `resolved`)."""
    trunk: tuple[int, ...] = TRUNK
    """Trunk widths, 1 to 8 layers of 1 to 4096 units each. The default is 128–128–64; a wider one (ours, for
    example 256–256–128, docs/model.md) is a named extra, recorded in run.json."""
    threads: int = 0
    """torch CPU threads while training, in [0, 1024]; 0 = torch's default here (the core count). The
    count used is recorded (run.json `resolved`): weights are reproducible at a fixed thread count."""

    def __post_init__(self):
        feature_spec(self.variant, self.rotation)  # validates both
        if self.target not in TARGET_SETS:
            raise ConfigError(f"target must be one of {', '.join(TARGET_SETS)}, got {self.target!r}")
        if feature_spec(self.variant).ik_wrist and self.target != "paper":
            raise ConfigError(f"variant {self.variant} predicts IK from G(f) alone, the paper's y_ik; target {self.target!r} "
                              "includes the pick waypoints: use target paper or another variant")
        if self.split_kind not in SPLITS:
            raise ConfigError(f"split_kind must be one of {', '.join(SPLITS)}, got {self.split_kind!r}")
        if self.stop_on not in STOP_ON:
            raise ConfigError(f"stop_on must be one of {', '.join(STOP_ON)}, got {self.stop_on!r}")
        for name, lo, hi in (("seed", 0, 2**31 - 1), ("batch_size", 1, 10**6), ("warmup_epochs", 0, 1000),
                             ("max_epochs", 1, 10000), ("patience", 1, 1000), ("min_steps", 1, 10**6),
                             ("threads", 0, 1024)):
            object.__setattr__(self, name, integer(name, getattr(self, name), lo, hi))
        if not isinstance(self.cuboid_symmetry, bool):
            raise ConfigError(f"cuboid_symmetry must be True or False, got {self.cuboid_symmetry!r}")
        for name, lo, hi, open_lo in (("lr", 0.0, 1.0, True), ("weight_decay", 0.0, 1.0, False), ("grad_clip", 0.0, 100.0, True),
                                      ("base_turn", 0.0, math.pi, False)):
            object.__setattr__(self, name, number(name, getattr(self, name), lo, hi, open_lo=open_lo))
        split = tuple(number(f"split[{k}]", v, 0.0, 1.0, open_lo=True, open_hi=True) for k, v in enumerate(self.split))
        if len(split) != 3 or abs(sum(split) - 1.0) > 1e-9:
            raise ConfigError(f"split must be three fractions (train, val, test) summing to 1, got {self.split!r}")
        object.__setattr__(self, "split", split)
        trunk = tuple(self.trunk) if isinstance(self.trunk, (tuple, list)) else ()
        if not 1 <= len(trunk) <= 8:
            raise ConfigError(f"trunk must be 1 to 8 layer widths, got {self.trunk!r}")
        object.__setattr__(self, "trunk", tuple(integer(f"trunk[{k}]", w, 1, 4096) for k, w in enumerate(trunk)))


def route_split(route_id: np.ndarray, fractions, seed: int) -> dict[str, np.ndarray]:
    """Route-disjoint {"train", "val", "test"} row indices: routes in a seeded order fill each split's row share."""
    route_id = np.asarray(route_id)
    routes, counts = np.unique(route_id, return_counts=True)
    if len(routes) < 3:
        raise DatasetError(f"a route-disjoint split needs at least 3 routes, the data has {len(routes)}")
    order = np.random.default_rng(seed).permutation(len(routes))
    ends = np.cumsum(counts[order]) / counts.sum()
    bounds = np.cumsum(fractions)[:2]
    part = np.searchsorted(bounds, ends, side="left")  # 0 train, 1 val, 2 test (by cumulative rows)
    part[0], part[-1] = 0, 2  # each split gets at least one route
    if not (part == 1).any():
        part[np.argmax(part == 2)] = 1
    split_of = dict(zip(routes[order].tolist(), part.tolist()))
    parts = np.array([split_of[r] for r in route_id.tolist()]) if len(route_id) else np.zeros(0, int)
    return {name: np.flatnonzero(parts == k) for k, name in enumerate(("train", "val", "test"))}


def pose_split(keys: dict, fractions, seed: int) -> dict[str, np.ndarray]:
    """Pose-disjoint {"train", "val", "test"} row indices.

    Every distinct object pose (pedestal, support face, spin), at either end of a row, goes to one split in a
    seeded order, the splits' shares of the poses in proportion to the square roots of `fractions`. A row
    belongs to a split when its start and its target pose both do, so no test row's pick or place episode
    occurs in a training row at either end; rows whose two poses fall in different splits are left out (about
    half of them at 0.8 / 0.1 / 0.1). keys: the (n,) `_KEY_COLUMNS` of the rows."""
    ends = [np.stack([np.asarray(keys[c], np.float64) for c in cols], axis=1) for cols in (_POSE_I, _POSE_F)]
    n = len(ends[0])
    poses, inv = np.unique(np.concatenate(ends), axis=0, return_inverse=True)
    if len(poses) < 3:
        raise DatasetError(f"a pose-disjoint split needs at least 3 object poses, the data has {len(poses)}")
    share = np.sqrt(np.asarray(fractions, np.float64))
    bounds = np.cumsum(share / share.sum())[:2] * len(poses)
    part = np.empty(len(poses), np.int64)
    part[np.random.default_rng(seed).permutation(len(poses))] = np.searchsorted(bounds, np.arange(len(poses)) + 0.5)
    start, target = part[inv.reshape(-1)[:n]], part[inv.reshape(-1)[n:]]
    return {name: np.flatnonzero((start == k) & (target == k)) for k, name in enumerate(("train", "val", "test"))}


def make_split(kind: str, routes: np.ndarray, keys: dict, fractions, seed: int) -> dict[str, np.ndarray]:
    """The rows of each split of `kind` (`SPLITS`): `route_split` or `pose_split`."""
    return route_split(routes, fractions, seed) if kind == "route" else pose_split(keys, fractions, seed)


def run_split(info: dict, routes: np.ndarray, keys: dict) -> dict[str, np.ndarray]:
    """The rows of each split of the trained run whose run.json is `info`, on the (n,) `routes` and `keys` of
    its dataset: the routes it stored (route split), or the pose split made again from its seed."""
    train_cfg = info["train"]
    if train_cfg.get("split_kind", "route") == "route":  # runs from before the pose split have no split_kind
        return {k: np.flatnonzero(np.isin(routes, v)) for k, v in info["split_routes"].items()}
    return pose_split(keys, train_cfg["split"], train_cfg["seed"])


def _episode_ids(keys: dict, columns) -> np.ndarray:
    """(n,) int id of each row's combination of `columns` (equal combinations, equal ids)."""
    return np.unique(np.stack([np.asarray(keys[c], np.float64) for c in columns], axis=1), axis=0, return_inverse=True)[1].reshape(-1)


def split_overlap(keys: dict, train: np.ndarray, test: np.ndarray) -> dict:
    """Fractions of the `test` rows whose exact place episode (target pose, grasp) / pick episode (start pose,
    grasp) is also a training row's place / pick episode."""
    out = {}
    for side, cols in (("place", (*_POSE_F, "grasp_id")), ("pick", (*_POSE_I, "grasp_id"))):
        ids = _episode_ids(keys, cols)
        out[f"{side}_episodes_seen"] = float(np.isin(ids[test], ids[train]).mean()) if len(test) else math.nan
    return out


def lookup_scores(keys: dict, y: np.ndarray, train: np.ndarray, test: np.ndarray) -> np.ndarray:
    """(len(test), 2) scores of a lookup table, per head: the positive rate of the training rows of the same exact
    place episode (target pose, grasp), else of the same (target pedestal, support face, grasp face), else of all
    training rows (unknown targets left out). The simplest model of what training saw."""
    levels = [_episode_ids(keys, cols) for cols in ((*_POSE_F, "grasp_id"), ("pedestal_f", "support_face_f", "grasp_face"))]
    prob = np.empty((len(test), len(HEADS)))
    for k in range(len(HEADS)):
        known = train[y[train, k] != UNKNOWN]
        prob[:, k] = float((y[known, k] == 1).mean()) if len(known) else 0.5
        found = np.zeros(len(test), bool)
        for ids in levels:  # finest first
            pos = np.bincount(ids[known], weights=(y[known, k] == 1), minlength=ids.max() + 1)
            cnt = np.bincount(ids[known], minlength=ids.max() + 1)
            t = ids[test]
            hit = ~found & (cnt[t] > 0)
            prob[hit, k] = pos[t[hit]] / cnt[t[hit]]
            found |= hit
    return prob


def lookup_baseline(keys: dict, y: np.ndarray, train: np.ndarray, test: np.ndarray) -> dict:
    """Per head, the `head_metrics` of `lookup_scores` on the `test` rows."""
    prob = lookup_scores(keys, y, train, test)
    return {head: head_metrics(prob[:, k], y[test, k]) for k, head in enumerate(HEADS)}


NEAREST_POSITION_WEIGHT = 10.0
"""In `nearest_ik_coordinates`, what 1 m of distance or height weighs against one rotation-matrix entry (1 cm: 0.1)."""


def nearest_ik_coordinates(inputs: dict, point=None) -> np.ndarray:
    """(n, 8) float32: the gripper's pose at G(f) seen from the base axis (`wgp.features.gripper_about_base`, at the
    wrist centre unless `point`), its distance and height × `NEAREST_POSITION_WEIGHT`. inputs: {"T_W_Of", "T_Oi_G":
    (n, 7)}."""
    coords = gripper_about_base(inputs["T_W_Of"], inputs["T_Oi_G"], point)
    coords[:, :2] *= NEAREST_POSITION_WEIGHT
    return coords.astype(np.float32)


def nearest_ik_scores(gripper: np.ndarray, y: np.ndarray, train: np.ndarray, test: np.ndarray) -> np.ndarray:
    """(len(test),) IK scores of a lookup (ours): the IK target of the training row whose `nearest_ik_coordinates`
    are nearest (0.5 where no training row has one). Joint 1 is the base's z axis, so IK feasibility does
    not depend on the azimuth these coordinates forget; on unseen poses (the pose split) this lookup beats the model
    (docs/model.md). gripper: (n, 8) of all rows; y: (n, 2) targets."""
    from scipy.spatial import cKDTree  # only here: `wgp rank` and the Ranker load this module too

    known = train[y[train, 0] != UNKNOWN]
    if len(known) == 0:
        return np.full(len(test), 0.5)
    nearest = cKDTree(gripper[known]).query(gripper[test], k=1)[1]
    return (y[known[nearest], 0] == 1).astype(np.float64)


def nearest_ik_lookup(gripper: np.ndarray, y: np.ndarray, train: np.ndarray, test: np.ndarray) -> dict:
    """IK `head_metrics` of `nearest_ik_scores` on the `test` rows."""
    return head_metrics(nearest_ik_scores(gripper, y, train, test), y[test, 0])


def head_metrics(prob: np.ndarray, y: np.ndarray) -> dict:
    """Metrics of one head at threshold 0.5 over the known rows (y in {0, 1}; UNKNOWN left out).

    Returns:
        n, positives, accuracy, balanced_accuracy, auroc (rank-based, ties averaged), precision,
        recall, ece (15 equal-width bins of the predicted probability).
    """
    from scipy.stats import rankdata

    known = (y == 0) | (y == 1)
    p, t = np.asarray(prob, np.float64)[known], y[known].astype(bool)
    n, pos = len(t), int(t.sum())
    pred = p >= 0.5
    tp, tn = int((pred & t).sum()), int((~pred & ~t).sum())
    fp, fn = int((pred & ~t).sum()), int((~pred & t).sum())
    nan = float("nan")
    auroc = nan
    if 0 < pos < n:
        r = rankdata(p)
        auroc = float((r[t].sum() - pos * (pos + 1) / 2) / (pos * (n - pos)))
    bins = np.minimum((p * 15).astype(int), 14)
    ece = float(sum(abs(p[bins == b].mean() - t[bins == b].mean()) * (bins == b).sum() for b in range(15) if (bins == b).any()) / n) if n else nan
    return {
        "n": n, "positives": pos,
        "accuracy": (tp + tn) / n if n else nan,
        "balanced_accuracy": 0.5 * (tp / max(tp + fn, 1) + tn / max(tn + fp, 1)) if n else nan,
        "auroc": auroc,
        "precision": tp / (tp + fp) if tp + fp else nan,
        "recall": tp / (tp + fn) if tp + fn else nan,
        "ece": ece,
    }


def _data_normalization(manifest: dict) -> Normalization:
    return Normalization.from_scene(build_scene(run_config_from_dict(manifest["config"]).scene))


def _dataset_identity(path: Path, manifest: dict) -> dict:
    return {"path": str(path), "config_hash": manifest.get("config_hash"), "candidates": manifest.get("candidates_total"),
            "manifest_sha256": file_sha256(path / MANIFEST_NAME)}


def _load(data, spec, target: str, norm: Normalization | None = None):
    """(blocks as float32 tensors, (n, 2) int8 targets, route ids, {`_KEY_COLUMNS`: (n,)}, normalisation, dataset
    identity, {`_INPUT_COLUMNS`: (n, ...)}: the unencoded inputs) of a dataset."""
    ds = open_dataset(data)
    data_norm = _data_normalization(ds.manifest)
    if norm is not None and norm != data_norm:
        raise CheckpointError(f"the checkpoint was trained with {norm.to_dict()}, the data at {data} has {data_norm.to_dict()}")
    cols = ds.to_numpy([*_INPUT_COLUMNS, "route_id", *_KEY_COLUMNS, *TARGET_SETS[target]])
    if len(cols["route_id"]) == 0:
        raise DatasetError(f"{data} has no rows")
    y = np.stack([cols[c] for c in TARGET_SETS[target]], axis=1)
    if np.isnan(y.astype(np.float32)).any():
        raise DatasetError(f"{data} has no {'/'.join(TARGET_SETS[target])} targets (labeller v1 data?); relabel or use --target paper")
    blocks = encode(spec, data_norm, cols["T_W_Oi"], cols["T_Oi_G"], cols["T_W_Of"], cols["meta"])
    keys = {c: cols[c] for c in _KEY_COLUMNS}
    return ({k: torch.from_numpy(v) for k, v in blocks.items()}, y.astype(np.int8), cols["route_id"], keys, data_norm,
            _dataset_identity(Path(data), ds.manifest), {c: cols[c] for c in _INPUT_COLUMNS})


def _class_weights(y: np.ndarray) -> torch.Tensor:
    """(2 heads, 2 classes) weights n_known / (2 n_class) of the known targets (1 where a class is absent)."""
    w = np.ones((2, 2), np.float32)
    for h in range(2):
        known = y[:, h] >= 0
        for c in (0, 1):
            k = int((y[known, h] == c).sum())
            if k:
                w[h, c] = known.sum() / (2.0 * k)
    return torch.from_numpy(w)


def _loss(logits: torch.Tensor, y: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Sum over heads of the class-weighted BCE averaged over each head's known rows (y = UNKNOWN = -1 masked out)."""
    known = y >= 0
    target = y.clamp(min=0).to(logits.dtype)
    w = torch.where(y == 1, weights[:, 1], weights[:, 0]) * known
    bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    return ((bce * w).sum(dim=0) / known.sum(dim=0).clamp(min=1)).sum()


def _forward(model, blocks: dict, rows) -> torch.Tensor:
    """(len(rows), 2) logits of the model on those rows of the blocks."""
    return model(blocks["pose"][rows], *(blocks[k][rows] if k in blocks else None for k in ("corners", "meta", "ik_wrist")))


def _augmented(spec, norm: Normalization, blocks: dict, inputs: dict, rows: torch.Tensor, y: torch.Tensor,
               config: "TrainConfig", gen: torch.Generator) -> tuple[dict, torch.Tensor]:
    """(blocks, (len(rows), 2) targets) of the training batch `rows`, augmented (ours; blocks, inputs, y: of all rows,
    `_load`):

    - `TrainConfig.base_turn`: about half its rows turned about the base's z axis, ᵂT_Oi and ᵂT_Of of a row by one
      angle uniform in [−base_turn, base_turn] rad, their COL targets UNKNOWN;
    - `TrainConfig.cuboid_symmetry`: each row described in one of the cuboid's four object frames, drawn uniformly
      (`wgp.grasps.in_half_turned_frame`), its targets kept.

    The changed rows are encoded again by `encode`."""
    n, picked = len(rows), rows.numpy()
    T_W_Oi, T_Oi_G, T_W_Of = (inputs[k][picked].astype(np.float64) for k in ("T_W_Oi", "T_Oi_G", "T_W_Of"))
    meta = inputs["meta"][picked]
    target = y[rows].clone()
    changed = np.zeros(n, dtype=bool)
    if config.base_turn:
        turn = torch.rand(n, generator=gen) < 0.5
        angle = ((2 * torch.rand(n, generator=gen, dtype=torch.float64) - 1) * config.base_turn)[turn].numpy()
        turn = turn.numpy()
        T_W_Oi[turn], T_W_Of[turn] = turned_about_z(T_W_Oi[turn], angle), turned_about_z(T_W_Of[turn], angle)
        target[turn, 1] = UNKNOWN
        changed |= turn
    if config.cuboid_symmetry:
        frame = torch.randint(0, len(HALF_TURNS), (n,), generator=gen).numpy()
        S, T_Oi_G, meta = in_half_turned_frame(frame, T_Oi_G, meta, norm.cuboid_size)
        T_W_Oi, T_W_Of = pose_mul(T_W_Oi, S), pose_mul(T_W_Of, S)
        changed |= frame > 0
    batch = {k: v[rows] for k, v in blocks.items()}
    encoded = encode(spec, norm, T_W_Oi[changed], T_Oi_G[changed], T_W_Of[changed], meta[changed])
    for k, v in encoded.items():
        batch[k][torch.from_numpy(changed)] = torch.from_numpy(v)
    return batch, target


def _predict(model, blocks: dict, rows: np.ndarray, batch: int = 65536) -> np.ndarray:
    """(len(rows), 2) probabilities of the two heads (the model in eval mode)."""
    out = []
    with torch.inference_mode():
        for a in range(0, len(rows), batch):
            out.append(torch.sigmoid(_forward(model, blocks, torch.from_numpy(rows[a:a + batch]))).numpy())
    return np.concatenate(out) if out else np.zeros((0, 2), np.float32)


def _loss_of_probabilities(p: np.ndarray, y: np.ndarray, weights) -> float:
    """The training loss of (n, 2) head probabilities `p` (from `_predict`) against targets `y`."""
    p = torch.from_numpy(p).clamp(1e-7, 1 - 1e-7)
    return float(_loss(torch.logit(p), torch.from_numpy(y), weights))


Progress = Callable[[dict], None]
"""progress(epoch record): epoch, epochs, lr, seconds (of the training steps), train_loss, val_loss,
val_accuracy_ik, val_accuracy_col, val_balanced_accuracy (the mean of the two heads')."""


def _stop_measure(record: dict, stop_on: str) -> float:
    """The value early stopping minimises for an epoch record: the validation loss, or minus the balanced accuracy."""
    return record["val_loss"] if stop_on == "loss" else -record["val_balanced_accuracy"]


def train_model(data, out, config: TrainConfig = TrainConfig(), *, progress: Progress | None = None, overwrite: bool = False) -> dict:
    """Train on the dataset at `data` and write the run to `out` (see the module docstring); returns run.json's content.

    torch runs on `config.threads` threads meanwhile (the caller's count is restored after)."""
    out = Path(out)
    existing = next(p for p in (out, *out.parents) if p.exists())  # out, or the folder it would be made in
    if not existing.is_dir():
        raise CheckpointError(f"--out {existing} exists and is not a directory")
    threads = config.threads or torch.get_num_threads()
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with writer_lock(out):
            if (out / "model.pt").exists() and not overwrite:
                raise CheckpointError(f"{out} already holds a trained model; pass --overwrite to replace it or choose another --out")
            if overwrite:
                (out / CHECKPOINT).unlink(missing_ok=True)
            return _train(data, out, config, threads, progress)
    finally:
        torch.set_num_threads(before)


def _train_record(config: TrainConfig) -> dict:
    """run.json's "train": the config as JSON values."""
    return {**dataclasses.asdict(config), "split": list(config.split), "trunk": list(config.trunk)}


def _train(data, out: Path, config: TrainConfig, threads: int, progress) -> dict:
    spec = feature_spec(config.variant, config.rotation)
    blocks, y, routes, keys, norm, identity, inputs = _load(data, spec, config.target)
    gripper = nearest_ik_coordinates(inputs)
    augment = config.base_turn or config.cuboid_symmetry
    inputs = inputs if augment else None  # only the augmentations re-encode them
    split = make_split(config.split_kind, routes, keys, config.split, config.seed)
    for name, rows in split.items():
        if rows.size == 0:
            raise DatasetError(f"the {name} split of {data} is empty")
    torch.manual_seed(config.seed)
    model = FeasibilityMLP(spec.dims, hidden=config.trunk)
    # fused: one update kernel over all parameters per step (on the CPU since torch 2.4), 8 % faster training
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay, fused=True)
    decay = max(config.max_epochs - config.warmup_epochs, 1)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda e: (e + 1) / (config.warmup_epochs + 1) if e < config.warmup_epochs
                                              else 0.5 * (1 + math.cos(math.pi * (e - config.warmup_epochs) / decay)))
    weights = _class_weights(y[split["train"]])
    y_t = torch.from_numpy(y)
    gen = torch.Generator().manual_seed(config.seed)
    train_rows = torch.from_numpy(split["train"])
    batch_size = min(config.batch_size, math.ceil(len(train_rows) / config.min_steps))
    best, best_state, since, history = math.inf, None, 0, []
    resume = {"train": _train_record(config), "dataset_manifest_sha256": identity["manifest_sha256"], "threads": threads}
    state = _read_checkpoint(out, resume)
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        gen.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])  # dropout's
        best, best_state, since, history = state["best"], state["best_state"], state["since"], state["history"]
    for epoch in range(len(history), config.max_epochs):
        if since >= config.patience:
            break
        t0 = time.perf_counter()
        model.train()
        order = train_rows[torch.randperm(len(train_rows), generator=gen)]
        total, seen = 0.0, 0
        for a in range(0, len(order), batch_size):
            rows = order[a:a + batch_size]
            if augment:
                batch, target = _augmented(spec, norm, blocks, inputs, rows, y_t, config, gen)
            else:
                batch, target = {k: v[rows] for k, v in blocks.items()}, y_t[rows]
            loss = _loss(_forward(model, batch, slice(None)), target, weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            opt.step()
            total += float(loss.detach()) * len(rows)
            seen += len(rows)
        lr = opt.param_groups[0]["lr"]
        sched.step()
        seconds = time.perf_counter() - t0
        model.eval()
        p_val = _predict(model, blocks, split["val"])
        val = [head_metrics(p_val[:, k], y[split["val"], k]) for k in range(len(HEADS))]
        record = {"epoch": epoch + 1, "epochs": config.max_epochs, "lr": lr, "seconds": seconds, "train_loss": total / seen,
                  "val_loss": _loss_of_probabilities(p_val, y[split["val"]], weights),
                  **{f"val_accuracy_{h}": m["accuracy"] for h, m in zip(HEADS, val)},
                  "val_balanced_accuracy": float(np.mean([m["balanced_accuracy"] for m in val]))}
        history.append(record)
        if progress:
            progress(record)
        measure = _stop_measure(record, config.stop_on)
        if measure < best:
            best, since = measure, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            since += 1
        _write_checkpoint(out, {**resume, "model": model.state_dict(), "optimizer": opt.state_dict(),
                                "scheduler": sched.state_dict(), "generator": gen.get_state(), "torch_rng": torch.get_rng_state(),
                                "best": best, "best_state": best_state, "since": since, "history": history})
    model.load_state_dict(best_state)
    model.eval()
    p_test = _predict(model, blocks, split["test"])
    info = {
        "format": MODEL_FORMAT,
        "feature": spec.to_dict(),
        "normalization": norm.to_dict(),
        "target": config.target,
        "target_columns": list(TARGET_SETS[config.target]),
        "train": _train_record(config),
        "resolved": {"threads": threads, "batch_size": batch_size, "steps_per_epoch": math.ceil(len(train_rows) / batch_size)},
        "dataset": identity,
        "split_routes": {k: sorted(np.unique(routes[v]).tolist()) for k, v in split.items()} if config.split_kind == "route" else None,
        "split_rows": {k: int(len(v)) for k, v in split.items()},
        "packages": package_versions("torch", "numpy"),
        "best_epoch": int(np.argmin([_stop_measure(h, config.stop_on) for h in history]) + 1),
        "history": history,
        "test_metrics": {h: head_metrics(p_test[:, k], y[split["test"], k]) for k, h in enumerate(HEADS)},
        "test_overlap": split_overlap(keys, split["train"], split["test"]),
        "test_lookup": lookup_baseline(keys, y, split["train"], split["test"]),
        "test_nearest_ik": nearest_ik_lookup(gripper, y, split["train"], split["test"]),
    }
    _save(model.state_dict(), out / "model.pt")
    write_json_atomic(out / MODEL_MANIFEST, info)
    (out / CHECKPOINT).unlink(missing_ok=True)
    return info


CHECKPOINT = "checkpoint.pt"
"""The state after the last finished epoch of an unfinished training (removed when model.pt is written)."""


def _save(obj, path: Path) -> None:
    """`torch.save(obj)` to `path` atomically, in bytes that depend on `obj` only: torch names the zip's folder after
    the file it writes (here a temporary one, with the pid in its name), so it writes to memory first."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    with atomic_file(path) as tmp:
        tmp.write_bytes(buffer.getvalue())


def _write_checkpoint(out: Path, state: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    _save(state, out / CHECKPOINT)


def _read_checkpoint(out: Path, resume: dict) -> dict | None:
    """The checkpoint of an interrupted training in `out` with the same settings `resume`; None where there is none,
    CheckpointError where it was made with other settings or cannot be read."""
    path = out / CHECKPOINT
    if not path.exists():
        return None
    try:
        state = torch.load(path, weights_only=True)
    except Exception as e:  # a torn or foreign file: torch raises several types
        raise CheckpointError(f"{path} cannot be read ({str(e).splitlines()[0][:80]}); pass --overwrite to start again") from None
    differ = [k for k in resume if state.get(k) != resume[k]]
    if differ:
        raise CheckpointError(f"{path} is an interrupted training with other settings ({', '.join(differ)} differ); pass "
                              "--overwrite to start again or choose another --out")
    return state


def load_model(run) -> tuple[FeasibilityMLP, dict]:
    """The trained model (eval mode) and run.json of the run directory `run`."""
    import json
    import pickle
    import warnings

    run = Path(run)
    try:
        info = json.loads((run / MODEL_MANIFEST).read_text())
        with warnings.catch_warnings():  # torch warns about a raw pickle's protocol before refusing it
            warnings.simplefilter("ignore")
            state = torch.load(run / "model.pt", weights_only=True)
    except FileNotFoundError as e:
        raise CheckpointError(f"{run} is not a trained run: {Path(e.filename).name} is missing") from None
    except pickle.UnpicklingError:  # not a torch file, or one holding more than tensors (a crafted pickle)
        raise CheckpointError(f"{run}/model.pt is not a wgp checkpoint (a state_dict of tensors): "
                              f"torch.load(weights_only=True) refuses it") from None
    except (OSError, ValueError, RuntimeError) as e:
        raise CheckpointError(f"{run} cannot be read: {str(e).splitlines()[0]}") from None
    if not isinstance(info, dict) or info.get("format") != MODEL_FORMAT:
        raise CheckpointError(f"{run}/run.json is not a wgp model run")
    missing = [k for k in _RUN_FIELDS if not isinstance(info.get(k), dict)]
    if missing or not all(isinstance(info["feature"].get(k), str) for k in ("variant", "rotation")):
        raise CheckpointError(f"{run}/run.json is not a complete wgp model run: {', '.join(missing) or 'feature'} "
                              f"missing or malformed (it needs {', '.join(_RUN_FIELDS)})")
    spec = feature_spec(info["feature"]["variant"], info["feature"]["rotation"])
    trunk = info["train"].setdefault("trunk", list(TRUNK))  # runs from before these settings have the defaults
    info["train"].setdefault("stop_on", "loss")
    info["train"].setdefault("base_turn", 0.0)
    info["train"].setdefault("cuboid_symmetry", False)
    try:
        model = FeasibilityMLP(spec.dims, hidden=TrainConfig(trunk=trunk).trunk)
        model.load_state_dict(state)
    except (RuntimeError, TypeError, ConfigError):
        raise CheckpointError(f"{run}/model.pt does not match its feature variant {spec.variant} ({spec.dim} inputs) "
                              f"and trunk {trunk}") from None
    model.eval()
    return model, info


def _normalization(info: dict) -> Normalization:
    n = info["normalization"]
    return Normalization(tuple(n["cuboid_size"]), tuple(n["workspace"]))


def evaluate(run, data, *, split: str = "test") -> dict:
    """Metrics per head ("ik", "col") of the run `run` on the dataset `data`: its `split` ("test", "val",
    "train": the run's stored routes, or the pose split made again from its seed), or "all" rows; the data's
    scene must match the run's normalisation. Also "split_kind"; and, on a split, "overlap"
    (`split_overlap` with the training rows), "lookup" (`lookup_baseline`'s metrics on the same rows) and
    "nearest_ik" (`nearest_ik_lookup`'s)."""
    model, info = load_model(run)
    spec = feature_spec(info["feature"]["variant"], info["feature"]["rotation"])
    blocks, y, routes, keys, _, _, inputs = _load(data, spec, info["target"], _normalization(info))
    kind = info["train"].get("split_kind", "route")
    if split == "all":
        rows, parts = np.arange(len(y)), None
    elif split in ("train", "val", "test"):
        parts = run_split(info, routes, keys)
        rows = parts[split]
    else:
        raise CheckpointError(f"split must be one of all, train, val, test, got {split!r}")
    if rows.size == 0:
        raise DatasetError(f"the {split} split of {data} is empty")
    p = _predict(model, blocks, rows)
    out = {h: head_metrics(p[:, k], y[rows, k]) for k, h in enumerate(HEADS)}
    out["split_kind"] = kind
    if parts is not None:
        out["overlap"] = split_overlap(keys, parts["train"], rows)
        out["lookup"] = lookup_baseline(keys, y, parts["train"], rows)
        out["nearest_ik"] = nearest_ik_lookup(nearest_ik_coordinates(inputs), y, parts["train"], rows)
    return out


def score_pool(model: FeasibilityMLP, info: dict, T_W_Oi, T_W_Of, grasps, *, rule: str = "product") -> np.ndarray:
    """(G,) feasibility scores of every grasp of a pool for one pick/place: the two heads combined by `rule`
    (`wgp.ranking.combine_scores`; the product of the probabilities by default).

    Args:
        T_W_Oi, T_W_Of: (7,) object poses at pick and place.
        grasps: a `wgp.grasps.GraspSet` (its T_O_G and meta).
    """
    from .ranking import combine_scores

    G = len(grasps)
    p_ik, p_col = score(model, info, np.broadcast_to(T_W_Oi, (G, 7)), grasps.T_O_G, np.broadcast_to(T_W_Of, (G, 7)), grasps.meta)
    return combine_scores(p_ik, p_col, rule=rule)


def score(model: FeasibilityMLP, info: dict, T_W_Oi, T_Oi_G, T_W_Of, meta) -> tuple[np.ndarray, np.ndarray]:
    """(p_ik, p_col), each (n,), of candidates (n, 7) poses and (n, 8) meta, for a `load_model` result."""
    spec = feature_spec(info["feature"]["variant"], info["feature"]["rotation"])
    blocks = {k: torch.from_numpy(v) for k, v in encode(spec, _normalization(info), T_W_Oi, T_Oi_G, T_W_Of, meta).items()}
    p = _predict(model, blocks, np.arange(len(blocks["pose"])))
    return p[:, 0], p[:, 1]



PAPER_TABLE2 = {  # the paper's Table 2 (quat encodings): label-set and trajectory-set accuracy (IK, COL)
    "main": {"label": (0.982, 0.968), "trajectory": (0.899, 0.928)},
    "a1": {"label": (0.980, 0.967), "trajectory": (0.898, 0.929)},
    "a2": {"label": (0.983, 0.967), "trajectory": (0.899, 0.929)},
    "a3": {"label": (0.983, 0.969), "trajectory": (0.899, 0.930)},
    "a4": {"label": (0.982, 0.968), "trajectory": (0.804, 0.838)},
}
ABLATIONS = (("main", "6d"), ("a1", "6d"), ("a2", "6d"), ("a3", "6d"), ("a4", "6d"), ("main", "quat"))
"""The runs of `ablate`: the five Table 2 variants with 6D rotations, and the main one with quaternions."""


def ablate(data, out, config: TrainConfig = TrainConfig(), *, progress=None, overwrite: bool = False,
           trajectory=None) -> list[dict]:
    """Train every `ABLATIONS` run on the same split and seed into out/<variant>-<rotation>, then write
    Table 2 (out/table2.md, out/table2.csv). `progress(run_name, epoch record)`. Returns the table rows.

    A run already trained in `out` on the same dataset with the same config is kept, not retrained: a rerun
    resumes an interrupted ablation, and a rerun with `trajectory` adds the trajectory-set columns. A run
    trained otherwise is an error unless `overwrite`.

    The trajectory-set columns come from `trajectory(run_dir) -> {"ik", "col"}` (the executed simulation's
    `sims.exec_sim.trajectory_accuracy` on an exec-sim run); they are left empty where it is None."""
    out = Path(out)
    with writer_lock(out):
        rows, lookup = _ablate(data, out, config, progress, overwrite, trajectory)
        _write_table(out, rows, config, lookup)
    return rows


def _ablate(data, out: Path, config: TrainConfig, progress, overwrite: bool, trajectory) -> list[dict]:
    rows = []
    for variant, rotation in ABLATIONS:
        name = f"{variant}-{rotation}"
        cfg = dataclasses.replace(config, variant=variant, rotation=rotation)
        info = None if overwrite else _trained(out / name, data, cfg)
        if info is None:
            info = train_model(data, out / name, cfg, overwrite=overwrite,
                               progress=None if progress is None else (lambda r, name=name: progress(name, r)))
        spec = feature_spec(variant, rotation)
        m = info["test_metrics"]
        rows.append({"run": name, "variant": variant, "rotation": rotation, "frames": spec.frames, "meta": spec.meta,
                     "corners": spec.corners, "gpose": spec.gpose, "dims": spec.dim, "ik": m["ik"]["accuracy"],
                     "col": m["col"]["accuracy"], "ik_auroc": m["ik"]["auroc"], "col_auroc": m["col"]["auroc"],
                     "paper_ik": PAPER_TABLE2[variant]["label"][0], "paper_col": PAPER_TABLE2[variant]["label"][1],
                     "trajectory_ik": None, "trajectory_col": None,
                     "paper_trajectory_ik": PAPER_TABLE2[variant]["trajectory"][0],
                     "paper_trajectory_col": PAPER_TABLE2[variant]["trajectory"][1], "epochs": len(info["history"])})
        if trajectory is not None:
            acc = trajectory(out / name)
            rows[-1].update(trajectory_ik=acc["ik"], trajectory_col=acc["col"])
    return rows, {**info["test_lookup"], "nearest_ik": info.get("test_nearest_ik")}  # the same split for every run


def _trained(run: Path, data, config: TrainConfig) -> dict | None:
    """run.json of the model in `run` if it was trained on `data` with `config`; None where `run` holds no model;
    CheckpointError where it holds one trained otherwise."""
    if not (run / "model.pt").exists():
        return None
    _, info = load_model(run)
    same_data = info["dataset"].get("manifest_sha256") == file_sha256(Path(data) / MANIFEST_NAME)
    stored, wanted = info["train"], _train_record(config)
    differ = [k for k in wanted if stored.get(k) != wanted[k]] + ([] if same_data else ["dataset"])
    if differ:
        raise CheckpointError(f"{run} holds a model trained with other settings ({', '.join(differ)} differ); pass "
                              "--overwrite to retrain it or choose another --out")
    return info


def _augmentations(config: TrainConfig) -> list[str]:
    """The training augmentations of `config`, in words (Table 2's caption)."""
    return ([f"rows turned about the base by up to ±{config.base_turn:g} rad"] if config.base_turn else []) + \
        (["rows described in the cuboid's four object frames"] if config.cuboid_symmetry else [])


def _write_table(out: Path, rows: list[dict], config: TrainConfig, lookup: dict) -> None:
    import csv

    def mark(v):
        return "✓" if v else "×"

    def acc(v):
        return "–" if v is None else f"{v:.3f}"

    target = config.target
    lines = [f"Label-set accuracy on the {config.split_kind}-disjoint test split (targets: {target}, "
             f"{' / '.join(TARGET_SETS[target])}; early stopping on the validation {config.stop_on.replace('_', ' ')}"
             f"{''.join(f'; {a}, ours' for a in _augmentations(config))}); paper: its Table 2 (quat encodings, route-disjoint). Lookup: the training "
             "rows' positive rate of the same place episode (`wgp.train.lookup_baseline`), the simplest model of what "
             f"training saw: IK {lookup['ik']['accuracy']:.3f}, COL {lookup['col']['accuracy']:.3f} (balanced "
             f"{lookup['ik']['balanced_accuracy']:.3f}, {lookup['col']['balanced_accuracy']:.3f})."
             + ("" if lookup.get("nearest_ik") is None else
                f" The IK target of the training row whose G(f), seen from the base axis at the wrist centre, is nearest (`wgp.train."
                f"nearest_ik_lookup`, ours): IK {lookup['nearest_ik']['accuracy']:.3f} (balanced "
                f"{lookup['nearest_ik']['balanced_accuracy']:.3f}).")
             + " Trajectory set: accuracy "
             "on executed candidates (`wgp ablate --exec`; IK = gate and planner success, COL = no executed collision), "
             "– where not run.", "",
             "| run | Frms | Meta | Crn | Gpose | dims | IK | COL | paper IK | paper COL | IK AUROC | COL AUROC "
             "| traj IK | traj COL | paper traj IK | paper traj COL |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['run']} | {r['frames'].title()} | {mark(r['meta'])} | {mark(r['corners'])} | {r['gpose'].title()} | "
                     f"{r['dims']} | {r['ik']:.3f} | {r['col']:.3f} | {r['paper_ik']:.3f} | {r['paper_col']:.3f} | "
                     f"{r['ik_auroc']:.3f} | {r['col_auroc']:.3f} | {acc(r['trajectory_ik'])} | {acc(r['trajectory_col'])} | "
                     f"{r['paper_trajectory_ik']:.3f} | {r['paper_trajectory_col']:.3f} |")
    with atomic_file(out / "table2.md") as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    with atomic_file(out / "table2.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
