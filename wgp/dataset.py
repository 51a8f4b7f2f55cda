"""The label dataset: Parquet shards plus `manifest.json`, a documented schema and a loader.

Layout of a dataset directory::

    DIR/manifest.json            run identity, config, packages, the shards written so far
    DIR/shards/shard-00000.parquet
    DIR/shards/shard-00001.parquet ...

`pandas.read_parquet(DIR / "shards")` and `polars.read_parquet(DIR / "shards" / "*.parquet")`
read it directly; `open_dataset(DIR)` checks every shard's sha256 and row count against the
manifest first. Shards and the manifest are written atomically (`wgp.runs.atomic_file`), so a killed run
never leaves a half-written file under its final name, and a full disk leaves the files already there
untouched; `wgp.pipeline` writes the folder and resumes it.

Schema (version `SCHEMA_VERSION`), one row per grasp–place candidate. Poses are
``fixed_size_list<float32, 7>`` ``[x, y, z, qx, qy, qz, qw]`` (m; unit quaternion, Warp order);
polars reads them as ``Array(Float32, 7)``, pandas as object columns of 7-element arrays, and
`LabelDataset.to_numpy` as (n, 7) float32 arrays.

Identity and episodes
    candidate_id int64      row of the run's plan, 0..M-1 (unique; shards hold contiguous ranges)
    pick_id, place_id int32 rows of the pick and place episode sets (`wgp.episodes`)
    grasp_id int32          stable grasp id (`wgp.grasps`)
    pedestal_i, pedestal_f int16        pick / place position (pedestal index)
    support_face_i, support_face_f int8 face resting on the pedestal, 0..5 = +X, -X, +Y, -Y, +Z, -Z
    spin_i, spin_f float32  spin of the resting pose about world +Z (rad)
Poses and grasp
    T_W_Oi, T_Oi_G, T_W_Of  object at pick in W, grasp (TCP) in the object frame, object at place in W
    meta fixed_size_list<float32, 8>    [u_frac, v_frac, onehot(face)] of the grasp
    grasp_face int8         face the grasp is on, 0..5
    closing_width float32   object extent across the jaw (m)
Bins and route (`wgp.pairing`)
    distance float32        d = ‖p_f − p_i‖ between pedestal top centres (m)
    angle float32           θ = geodesic angle between the pick and place orientations (rad)
    dist_bin, ang_bin int8  DistBin(d), AngBin(θ); the edges are in the manifest
    route_id int16          row of the run's route list (position-to-position edge)
Flags (the paper's "Labels" section, raw flags over the place sweep S = P(f)→G(f); True = the event happened)
    ik bool                 some in-limit continuous IK branch solves every sample of S
    pt_collision bool       collision along S on that branch; null where ik is False
    col_collision bool      collision at G(f); null where G(f) has no IK solution (unknown)
Targets (int8, 1 = feasible, 0 = infeasible, UNKNOWN = -1 = undetermined; DESIGN.md "Label polarity")
    y_ik                    = ik                                   (the paper's y_IK := 1{ik = 1})
    y_col                   = 1 − [(ik ∧ pt_collision) ∨ (¬ik ∧ col_collision)], i.e. 1 = collision-free;
                            −1 where ik is False and col_collision is null
    y_ik_gt                 the "Ground Truth Labels" section: IK solutions at all six waypoints
    y_col_gt                the same section: L(i)→L(f)→P(f)→G(f) collision-free on the fixed branch
                            `q_waypoints` (joint-space segments); −1 where that branch is incomplete
    q_waypoints fixed_size_list<fixed_size_list<float32, 7>, 6>
                            the fixed branch: joint positions (rad) at P(i), G(i), L(i), L(f), P(f), G(f);
                            a waypoint is null (NaN in `to_numpy`, (n, 6, 7)) where unsolved
Diagnostics (beyond the paper; null where the labeller does not compute them)
    ik_starts int8          distinct IK branches tried on S (0 = the full-template branch solved it)
    ik_full bool            path-wise IK along the whole template P(i)→G(i)→L(i)→L(f)→P(f)→G(f) on one
                            fixed branch (smallest joint change)
    ik_approach_i, ik_lift_i, ik_transit, ik_descend_f, ik_approach_f bool
                            the same, per template segment (`wgp.template.SEGMENTS`)
    collision_full bool     collision along L(i)→L(f)→P(f)→G(f) on that branch
    fail_segment int8       first failing segment 0..4 along the full template, −1 if none
    fail_reason int8        why: index into `FAIL_REASONS` (0 = none)
    min_clearance float32   smallest signed distance robot/object ↔ environment along L(i)→…→G(f) (m)
    pos_err, rot_err float32            largest IK residuals along the full template (m, rad)
    place_pos_err, place_rot_err float32  the same along the place sweep P(f)→G(f)
    max_joint_jump float32  largest joint change between successive samples (rad)
    cond_max float32        largest Jacobian condition number at the template waypoints
    cond_G_f float32        Jacobian condition number at G(f)

Derived (computed by `to_numpy` from stored columns, not stored)
    y_col_exec int8         y_col_gt, and 0 where the full template's first failure is a robot–environment
                            or self collision on the pick side P(i)→G(i)→L(i): the collisions the executed
                            simulation counts along its whole path (`y_col_gt` starts at L(i))

The labeller (`wgp.labels.label_shard`) returns the flag, target and diagnostic columns
(`LABEL_COLUMNS`); the raw flags and targets are required, the rest optional. Loaders leave out
rows whose targets are unknown when asked: ``to_numpy(..., known_only=("y_col",))`` (the same in
`iter_batches` / `iter_torch_batches`); a training loss masks them.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .errors import DatasetError
from .runs import LABEL_FORMAT, canonical_sha256, file_sha256, read_run_manifest, write_table_atomic
from .template import SWEEPS

__all__ = [
    "SCHEMA_VERSION",
    "SCHEMA",
    "BASE_COLUMNS",
    "LABEL_COLUMNS",
    "POSE_FIELDS",
    "POSE_COLUMNS",
    "REQUIRED_LABEL_COLUMNS",
    "TARGET_COLUMNS",
    "DERIVED_COLUMNS",
    "TARGET_SETS",
    "FAIL_REASONS",
    "y_col_exec",
    "UNKNOWN",
    "MANIFEST_NAME",
    "SHARD_DIR",
    "shard_name",
    "build_table",
    "write_shard",
    "read_manifest",
    "LabelDataset",
    "open_dataset",
]

SCHEMA_VERSION = 2
MANIFEST_NAME = "manifest.json"
SHARD_DIR = "shards"


def _pose():
    return pa.list_(pa.float32(), 7)


_FIELDS = [
    # identity and episodes
    ("candidate_id", pa.int64()),
    ("pick_id", pa.int32()),
    ("place_id", pa.int32()),
    ("grasp_id", pa.int32()),
    ("pedestal_i", pa.int16()),
    ("support_face_i", pa.int8()),
    ("spin_i", pa.float32()),
    ("pedestal_f", pa.int16()),
    ("support_face_f", pa.int8()),
    ("spin_f", pa.float32()),
    # poses and grasp
    ("T_W_Oi", _pose()),
    ("T_Oi_G", _pose()),
    ("T_W_Of", _pose()),
    ("meta", pa.list_(pa.float32(), 8)),
    ("grasp_face", pa.int8()),
    ("closing_width", pa.float32()),
    # bins and route
    ("distance", pa.float32()),
    ("angle", pa.float32()),
    ("dist_bin", pa.int8()),
    ("ang_bin", pa.int8()),
    ("route_id", pa.int16()),
    # flags
    ("ik", pa.bool_()),
    ("pt_collision", pa.bool_()),
    ("col_collision", pa.bool_()),
    # targets
    ("y_ik", pa.int8()),
    ("y_col", pa.int8()),
    ("y_ik_gt", pa.int8()),
    ("y_col_gt", pa.int8()),
    ("q_waypoints", pa.list_(pa.list_(pa.float32(), 7), 6)),
    # diagnostics
    ("ik_starts", pa.int8()),
    ("ik_full", pa.bool_()),
    ("ik_approach_i", pa.bool_()),
    ("ik_lift_i", pa.bool_()),
    ("ik_transit", pa.bool_()),
    ("ik_descend_f", pa.bool_()),
    ("ik_approach_f", pa.bool_()),
    ("collision_full", pa.bool_()),
    ("fail_segment", pa.int8()),
    ("fail_reason", pa.int8()),
    ("min_clearance", pa.float32()),
    ("pos_err", pa.float32()),
    ("rot_err", pa.float32()),
    ("place_pos_err", pa.float32()),
    ("place_rot_err", pa.float32()),
    ("max_joint_jump", pa.float32()),
    ("cond_max", pa.float32()),
    ("cond_G_f", pa.float32()),
]
SCHEMA = pa.schema(_FIELDS, metadata={"wgp.schema_version": str(SCHEMA_VERSION)})
"""The Arrow schema of every shard."""

POSE_FIELDS = ("pedestal", "support_face", "spin")
"""An object pose in episode terms: pedestal index, support face (0..5), spin (rad) about world +Z."""
POSE_COLUMNS = {"pick": tuple(f"{k}_i" for k in POSE_FIELDS), "place": tuple(f"{k}_f" for k in POSE_FIELDS)}
"""The columns of the pick pose ᵂT_Oi and of the place pose ᵂT_Of in `POSE_FIELDS` terms."""
REQUIRED_LABEL_COLUMNS = ("ik", "pt_collision", "col_collision", "y_ik", "y_col")
TARGET_COLUMNS = ("y_ik", "y_col", "y_ik_gt", "y_col_gt", "y_col_exec")
"""The training targets: 1 = feasible, 0 = infeasible, `UNKNOWN` (-1) = undetermined (masked out of losses)."""
UNKNOWN = -1
FAIL_REASONS = ("none", "ik", "jump", "robot_env", "object_env", "self", "robot_object")
"""Values of `fail_reason`: the first failure along the full template."""
_PICK_SEGMENTS = list(range(*SWEEPS["pick"]))  # P(i) -> G(i) -> L(i): approach_i, lift_i
_ROBOT_HITS = [FAIL_REASONS.index("robot_env"), FAIL_REASONS.index("self")]


def y_col_exec(y_col_gt: np.ndarray, fail_segment: np.ndarray, fail_reason: np.ndarray) -> np.ndarray:
    """(n,) int8 `y_col_exec` (module docstring) from the (n,) stored columns it derives from.

    Null inputs (NaN): a null y_col_gt stays UNKNOWN unless the pick side collides; null failure
    diagnostics show no pick-side hit, so y_col_gt is kept.
    """
    pick_hit = np.isin(fail_segment, _PICK_SEGMENTS) & np.isin(fail_reason, _ROBOT_HITS)
    gt = np.where(np.isnan(np.asarray(y_col_gt, np.float32)), UNKNOWN, y_col_gt)
    return np.where(pick_hit, 0, gt).astype(np.int8)


DERIVED_COLUMNS = {"y_col_exec": (("y_col_gt", "fail_segment", "fail_reason"), y_col_exec)}
"""Derived column -> (the stored columns it is computed from, the function of them)."""
TARGET_SETS = {"paper": ("y_ik", "y_col"), "gt": ("y_ik_gt", "y_col_gt"), "exec": ("y_ik_gt", "y_col_exec")}
"""Target set -> (IK target, COL target): the paper's Labels section, its Ground Truth section, and the
Ground Truth with the pick side's collisions (what the executed simulation counts)."""
LABEL_COLUMNS = tuple(name for name, _ in _FIELDS[_FIELDS.index(("ik", pa.bool_())):])
"""Columns the labeller returns (flags, targets, diagnostics)."""
BASE_COLUMNS = tuple(name for name, _ in _FIELDS if name not in LABEL_COLUMNS)
"""Columns the pipeline fills from the episodes and pairs."""


def shard_name(index: int) -> str:
    """File name of shard `index` inside `SHARD_DIR`."""
    return f"shard-{index:05d}.parquet"


def _list_shape(type_: pa.DataType) -> tuple[int, ...]:
    """(k,) of a fixed-size list, (k, l) of a fixed-size list of fixed-size lists, () of a scalar type."""
    if not pa.types.is_fixed_size_list(type_):
        return ()
    return (type_.list_size, *_list_shape(type_.value_type))


def _to_arrow(name: str, values, type_: pa.DataType, n: int) -> pa.Array:
    if values is None:
        return pa.nulls(n, type_)
    arr = np.asarray(values)
    shape = _list_shape(type_)
    if shape:
        if arr.shape != (n, *shape):
            raise DatasetError(f"column {name} must have shape {(n, *shape)}, got {arr.shape}")
        if len(shape) == 2:  # inner lists whose values are all NaN are null (e.g. an unsolved waypoint)
            inner_type = type_.value_type
            flat = pa.array(arr.reshape(-1).astype(np.float32), type=inner_type.value_type)
            null = np.isnan(arr.reshape(-1, shape[1])).all(axis=1)
            inner = pa.FixedSizeListArray.from_arrays(flat, shape[1], mask=pa.array(null))
            return pa.FixedSizeListArray.from_arrays(inner, shape[0])
        flat = pa.array(arr.reshape(-1).astype(type_.value_type.to_pandas_dtype()), type=type_.value_type)
        return pa.FixedSizeListArray.from_arrays(flat, shape[0])
    if arr.shape != (n,):
        raise DatasetError(f"column {name} must have shape ({n},), got {arr.shape}")
    if arr.dtype == object:  # None marks a null (an unknown flag)
        return pa.array(arr.tolist(), type=type_)
    if pa.types.is_integer(type_) and arr.dtype.kind in "iub":
        info = np.iinfo(type_.to_pandas_dtype())
        if arr.size and (arr.min() < info.min or arr.max() > info.max):
            raise DatasetError(f"column {name} has values outside {type_}")
    if pa.types.is_floating(type_):  # NaN marks an unknown value: stored as an Arrow null
        return pa.array(arr.astype(type_.to_pandas_dtype()), type=type_, mask=np.isnan(arr.astype(np.float64)))
    return pa.array(arr.astype(type_.to_pandas_dtype()), type=type_)


def build_table(columns: dict) -> pa.Table:
    """A table in `SCHEMA` from numpy columns; missing optional diagnostics become nulls.

    Raises DatasetError for an unknown or missing required column, or a wrong shape.
    """
    unknown = sorted(set(columns) - set(SCHEMA.names))
    if unknown:
        raise DatasetError(f"columns not in the dataset schema v{SCHEMA_VERSION}: {unknown}")
    required = set(BASE_COLUMNS) | set(REQUIRED_LABEL_COLUMNS)
    missing = sorted(required - set(columns))
    if missing:
        raise DatasetError(f"missing required dataset columns: {missing}")
    n = len(np.asarray(columns["candidate_id"]))
    arrays = [_to_arrow(f.name, columns.get(f.name), f.type, n) for f in SCHEMA]
    return pa.Table.from_arrays(arrays, schema=SCHEMA)


def write_shard(out_dir, index: int, columns: dict) -> dict:
    """Write shard `index` of the dataset at `out_dir` atomically; returns its manifest entry.

    Returns:
        {"index", "file" (relative to out_dir), "rows", "sha256"}.
    """
    table = build_table(columns)
    file = f"{SHARD_DIR}/{shard_name(index)}"
    digest = write_table_atomic(Path(out_dir) / file, table)
    return {"index": int(index), "file": file, "rows": table.num_rows, "sha256": digest}


def read_manifest(path) -> dict:
    """The manifest of the dataset directory `path`, checked (`_check_manifest`); DatasetError if missing or unreadable."""
    manifest = read_run_manifest(path, MANIFEST_NAME, LABEL_FORMAT)
    _check_manifest(Path(path) / MANIFEST_NAME, manifest)
    return manifest


def _check_manifest(file: Path, m: dict) -> None:
    """DatasetError (one line) unless the manifest is consistent: field types, each shard once at its own path inside
    the dataset, as many shards as `shards_total` when complete, and the stored config matching its hash."""
    def bad(what):
        return DatasetError(f"{file} is not a valid manifest: {what}")

    total, shards = m.get("shards_total"), m.get("shards")
    if type(total) is not int or total < 0:
        raise bad(f"shards_total must be a count, got {total!r}")
    if not isinstance(shards, list):
        raise bad(f"shards must be a list, got {type(shards).__name__}")
    seen = set()
    for e in shards:
        if not (isinstance(e, dict) and type(e.get("index")) is int and type(e.get("rows")) is int and e["rows"] >= 0
                and isinstance(e.get("sha256"), str) and isinstance(e.get("file"), str)):
            raise bad(f"a shard entry needs an integer index and rows, a file and a sha256, got {e!r}")
        if not 0 <= e["index"] < total or e["index"] in seen:
            raise bad(f"shard index {e['index']} is {'listed twice' if e['index'] in seen else f'outside [0, {total})'}")
        if e["file"] != f"{SHARD_DIR}/{shard_name(e['index'])}":
            raise bad(f"shard {e['index']} must be the file {SHARD_DIR}/{shard_name(e['index'])} of the dataset, got {e['file']!r}")
        seen.add(e["index"])
    if m.get("complete") is not (len(shards) == total):
        raise bad(f"complete is {m.get('complete')!r} with {len(shards)} of {total} shards listed")
    if "config" in m and canonical_sha256(m["config"]) != m.get("config_hash"):
        raise bad("the stored config does not match its config_hash (edited?)")


def _column_numpy(col: pa.ChunkedArray) -> np.ndarray:
    """A column as numpy: fixed-size lists -> (n, k) (lists of lists -> (n, k, l)); nulls -> NaN (the column becomes float32)."""
    arr = col.combine_chunks()
    t = arr.type
    if len(_list_shape(t)) == 2:
        k, l = _list_shape(t)
        inner = pa.chunked_array([arr.flatten()]) if arr.null_count == 0 else None
        if inner is None:
            out = np.full((len(arr), k, l), np.nan, np.float32)
            ok = np.asarray(arr.is_valid())
            if ok.any():
                out[ok] = _column_numpy(pa.chunked_array([arr.filter(pa.array(ok))]))
            return out
        return _column_numpy(inner).reshape(len(arr), k, l)
    if pa.types.is_fixed_size_list(t):
        k = t.list_size
        if arr.null_count:
            out = np.full((len(arr), k), np.nan, dtype=np.float32)
            ok = np.asarray(arr.is_valid())
            if ok.any():
                out[ok] = _column_numpy(pa.chunked_array([arr.filter(pa.array(ok))]))
            return out
        values = arr.values.to_numpy(zero_copy_only=False)[arr.offset * k : (arr.offset + len(arr)) * k]
        return values.reshape(len(arr), k)
    if arr.null_count:
        return np.asarray(arr.cast(pa.float32()).fill_null(np.nan).to_numpy(zero_copy_only=False))
    return arr.to_numpy(zero_copy_only=False)


@dataclass(frozen=True, eq=False)
class LabelDataset:
    """A verified label dataset on disk (see `open_dataset`).

    Attributes:
        path: the dataset directory.
        manifest: the parsed manifest.json.
        shard_paths: the shard files in index order.
    """

    path: Path
    manifest: dict
    shard_paths: tuple[Path, ...]

    def __len__(self) -> int:
        return sum(int(s["rows"]) for s in self.manifest["shards"])

    def read(self, columns=None) -> pa.Table:
        """All rows (in candidate order) as one Arrow table, optionally only `columns` (stored ones)."""
        unknown = [] if columns is None else [c for c in columns if c not in SCHEMA.names]
        if unknown:
            derived = f"; {', '.join(DERIVED_COLUMNS)} are derived: read them with to_numpy" if set(unknown) & set(DERIVED_COLUMNS) else ""
            raise DatasetError(f"columns {unknown} are not stored in the dataset{derived}")
        if not self.shard_paths:
            return SCHEMA.empty_table() if columns is None else SCHEMA.empty_table().select(list(columns))
        try:
            return pa.concat_tables([pq.read_table(p, columns=columns, schema=SCHEMA) for p in self.shard_paths])
        except (OSError, pa.ArrowException) as e:  # corrupt inside, although its sha256 matches the manifest
            raise DatasetError(f"a shard of {self.path} cannot be read: {e}") from None

    def to_pandas(self, columns=None):
        """All rows as a pandas DataFrame (pose columns hold 7-element arrays)."""
        return self.read(columns).to_pandas()

    def to_numpy(self, columns=None, *, known_only=()) -> dict[str, np.ndarray]:
        """All rows as {column: array}; fixed-size lists are (n, k) arrays, null diagnostics NaN.

        `known_only`: target columns (e.g. ``("y_col",)``) whose `UNKNOWN` (-1) rows are left out.
        """
        known_only = tuple(known_only)
        bad = sorted(set(known_only) - set(TARGET_COLUMNS))
        if bad:
            raise DatasetError(f"known_only takes target columns {TARGET_COLUMNS}, got {bad}")
        names = None if columns is None else list(dict.fromkeys([*columns, *known_only]))
        derived = list(DERIVED_COLUMNS) if names is None else [n for n in names if n in DERIVED_COLUMNS]
        stored = None if names is None else [n for n in names if n not in DERIVED_COLUMNS]
        sources = [c for n in derived for c in DERIVED_COLUMNS[n][0]]
        table = self.read(None if stored is None else list(dict.fromkeys([*stored, *sources])))
        data = {name: _column_numpy(table.column(name)) for name in table.column_names}
        for name in derived:
            inputs, fn = DERIVED_COLUMNS[name]
            data[name] = fn(*(data[c] for c in inputs))
        if stored is not None:
            data = {k: data[k] for k in names}  # the requested columns only, in order
        if known_only:
            keep = np.all([data[k] != UNKNOWN for k in known_only], axis=0)
            data = {k: v[keep] for k, v in data.items() if columns is None or k in columns}
        return data

    def iter_batches(self, batch_size: int, *, columns=None, shuffle: bool = False, seed: int = 0,
                     drop_last: bool = False, known_only=()) -> Iterator[dict[str, np.ndarray]]:
        """Yield {column: array} batches of `batch_size` rows, in candidate order or a seeded shuffle
        (`known_only` as in `to_numpy`)."""
        if batch_size < 1:
            raise DatasetError(f"batch_size must be >= 1, got {batch_size}")
        data = self.to_numpy(columns, known_only=known_only)
        n = len(next(iter(data.values()))) if data else 0
        idx = np.random.default_rng(seed).permutation(n) if shuffle else np.arange(n)
        stop = n - n % batch_size if drop_last else n
        for start in range(0, stop, batch_size):
            rows = idx[start : start + batch_size]
            yield {k: v[rows] for k, v in data.items()}

    def iter_torch_batches(self, batch_size: int, *, columns=None, shuffle: bool = False, seed: int = 0,
                           drop_last: bool = False, known_only=(), device="cpu"):
        """Like `iter_batches`, as torch tensors on `device` (torch is imported here only)."""
        import torch

        for batch in self.iter_batches(batch_size, columns=columns, shuffle=shuffle, seed=seed, drop_last=drop_last,
                                       known_only=known_only):
            yield {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in batch.items()}


def open_dataset(path, *, verify: bool = True, allow_incomplete: bool = False) -> LabelDataset:
    """Open the dataset at `path`, checking each shard's sha256 and row count against the manifest.

    Raises DatasetError if the manifest is missing, the schema version differs, a shard is missing
    or corrupt, or the run is incomplete (unless `allow_incomplete`).
    """
    path = Path(path)
    manifest = read_manifest(path)
    if manifest.get("schema_version") != SCHEMA_VERSION:
        raise DatasetError(f"{path} has schema version {manifest.get('schema_version')}; this wgp reads version {SCHEMA_VERSION}")
    if not manifest.get("complete") and not allow_incomplete:
        raise DatasetError(f"{path} is an incomplete run ({len(manifest['shards'])} of {manifest['shards_total']} shards); "
                           f"rerun the same `wgp label` command to finish it")
    shards = sorted(manifest["shards"], key=lambda s: s["index"])
    paths = []
    for entry in shards:
        file = path / entry["file"]
        if not file.is_file():
            raise DatasetError(f"shard {file} listed in the manifest is missing")
        if verify:
            if file_sha256(file) != entry["sha256"]:
                raise DatasetError(f"shard {file} is corrupt: its sha256 does not match the manifest")
            try:
                rows = pq.ParquetFile(file).metadata.num_rows
            except (OSError, pa.ArrowException) as e:
                raise DatasetError(f"shard {file} cannot be read: {e}") from None
            if rows != entry["rows"]:
                raise DatasetError(f"shard {file} has {rows} rows, the manifest says {entry['rows']}")
        paths.append(file)
    if verify and paths:
        ids = []
        for f in paths:
            try:
                ids.append(pq.read_table(f, columns=["candidate_id"]).column(0).to_numpy())
            except (OSError, pa.ArrowException) as e:
                raise DatasetError(f"shard {f} cannot be read: {e}") from None
        ids = np.concatenate(ids)
        if len(np.unique(ids)) != len(ids):
            raise DatasetError(f"{path} holds a candidate_id more than once; its shards are not one run's")
    return LabelDataset(path=path, manifest=manifest, shard_paths=tuple(paths))
