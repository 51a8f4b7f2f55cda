"""Dataset schema round trip, pandas / polars / numpy / torch readers, sha256 verification, atomic writes."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from wgp.dataset import (
    BASE_COLUMNS,
    DERIVED_COLUMNS,
    FAIL_REASONS,
    LABEL_COLUMNS,
    MANIFEST_NAME,
    REQUIRED_LABEL_COLUMNS,
    SCHEMA,
    SCHEMA_VERSION,
    SHARD_DIR,
    UNKNOWN,
    build_table,
    open_dataset,
    shard_name,
    write_shard,
    y_col_exec,
)
from wgp.errors import DatasetError
from wgp.runs import file_sha256, write_json_atomic


def _columns(n: int, start: int = 0, *, diagnostics: bool = True) -> dict:
    rng = np.random.default_rng(start)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pose = lambda: np.concatenate([rng.uniform(-1, 1, (n, 3)), q], axis=1)  # noqa: E731
    cols = {}
    for f in SCHEMA:
        if f.name in LABEL_COLUMNS and f.name not in REQUIRED_LABEL_COLUMNS and not diagnostics:
            continue
        t = f.type
        if pa.types.is_fixed_size_list(t) and pa.types.is_fixed_size_list(t.value_type):  # q_waypoints
            cols[f.name] = rng.uniform(-1, 1, (n, t.list_size, t.value_type.list_size)).astype(np.float32)
            cols[f.name][: n // 3, 3:] = np.nan  # unsolved waypoints: null lists
        elif pa.types.is_fixed_size_list(t):
            cols[f.name] = pose() if t.list_size == 7 else rng.uniform(0, 1, (n, t.list_size))
        elif pa.types.is_boolean(t):
            cols[f.name] = rng.random(n) < 0.5
        elif pa.types.is_integer(t):
            cols[f.name] = rng.integers(0, 5, n)
        else:
            cols[f.name] = rng.uniform(0, 1, n)
    cols["candidate_id"] = np.arange(start, start + n)
    ik, pt, col = cols["ik"], cols["pt_collision"], cols["col_collision"]
    cols["y_ik"] = ik.astype(np.int8)
    cols["y_col"] = (~((ik & pt) | (~ik & col))).astype(np.int8)
    return cols


def _dataset(tmp_path, sizes=(30, 20), **kw):
    entries, parts = [], []
    start = 0
    for i, n in enumerate(sizes):
        cols = _columns(n, start, **kw)
        entries.append(write_shard(tmp_path, i, cols))
        parts.append(cols)
        start += n
    write_json_atomic(tmp_path / MANIFEST_NAME, {
        "format": "wgp-label-dataset", "schema_version": SCHEMA_VERSION, "complete": True,
        "shards_total": len(sizes), "shards": entries, "bins": {"distance_edges": [0.1], "angle_edges": [1.0]},
    })
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def test_schema_columns_documented():
    import wgp.dataset as d

    assert set(BASE_COLUMNS) | set(LABEL_COLUMNS) == set(SCHEMA.names)
    for name in SCHEMA.names:
        assert name in d.__doc__, f"column {name} is not documented in wgp.dataset"
    assert SCHEMA.field("T_W_Oi").type == pa.list_(pa.float32(), 7)


def test_round_trip_numpy(tmp_path):
    want = _dataset(tmp_path)
    ds = open_dataset(tmp_path)
    got = ds.to_numpy()
    assert len(ds) == 50 and set(got) == set(SCHEMA.names) | set(DERIVED_COLUMNS)
    for name, value in want.items():
        t = SCHEMA.field(name).type
        if pa.types.is_floating(t) or (pa.types.is_fixed_size_list(t) and pa.types.is_floating(t.value_type)):
            np.testing.assert_allclose(got[name], value, rtol=1e-6, atol=1e-7, err_msg=name)
        else:
            np.testing.assert_array_equal(got[name], value, err_msg=name)
    assert got["T_W_Of"].shape == (50, 7) and got["T_W_Of"].dtype == np.float32
    assert got["meta"].shape == (50, 8)


def test_missing_diagnostics_are_null(tmp_path):
    _dataset(tmp_path, diagnostics=False)
    got = open_dataset(tmp_path).to_numpy(["min_clearance", "ik_full", "y_col"])
    assert np.isnan(got["min_clearance"]).all() and np.isnan(got["ik_full"]).all()
    assert set(np.unique(got["y_col"])) <= {0, 1}


def test_unknown_diagnostics_written_as_nan_are_arrow_nulls(tmp_path):
    """A labeller's NaN (min_clearance with no branch, cond_G_f with no IK at G(f)) is stored as an Arrow null, as
    docs/dataset.md says: null_count counts it, no NaN is stored, polars' drop_nulls removes it, and to_numpy gives NaN."""
    cols = _columns(30)
    cols["min_clearance"][:7] = np.nan
    cols["cond_G_f"][5:9] = np.nan
    write_shard(tmp_path, 0, cols)
    table = pq.read_table(tmp_path / SHARD_DIR / shard_name(0))
    for name, nulls in (("min_clearance", 7), ("cond_G_f", 4), ("pos_err", 0)):
        col = table.column(name)
        assert col.null_count == nulls, name
        assert not np.isnan(col.drop_null().to_numpy()).any(), f"{name} stores NaN"
    pl = pytest.importorskip("polars")
    assert pl.read_parquet(tmp_path / SHARD_DIR / shard_name(0))["min_clearance"].drop_nulls().len() == 23


def test_pandas_and_polars_read_it(tmp_path):
    pd = pytest.importorskip("pandas")
    pl = pytest.importorskip("polars")
    want = _dataset(tmp_path)
    df = pd.read_parquet(tmp_path / "shards")
    assert len(df) == 50 and list(df.columns) == SCHEMA.names
    np.testing.assert_allclose(np.stack(df.sort_values("candidate_id")["T_W_Oi"].to_numpy()), want["T_W_Oi"], rtol=1e-6, atol=1e-7)
    pf = pl.read_parquet(tmp_path / "shards" / "*.parquet")
    assert pf.height == 50 and pf.schema["T_W_Of"] == pl.Array(pl.Float32, 7)
    np.testing.assert_array_equal(pf.sort("candidate_id")["y_col"].to_numpy(), want["y_col"])


def test_batches_numpy_and_torch(tmp_path):
    want = _dataset(tmp_path)
    ds = open_dataset(tmp_path)
    batches = list(ds.iter_batches(16, columns=["candidate_id", "T_W_Oi", "y_ik"]))
    assert [len(b["y_ik"]) for b in batches] == [16, 16, 16, 2]
    np.testing.assert_array_equal(np.concatenate([b["candidate_id"] for b in batches]), want["candidate_id"])
    shuffled = np.concatenate([b["candidate_id"] for b in ds.iter_batches(16, shuffle=True, seed=1, columns=["candidate_id"])])
    assert sorted(shuffled.tolist()) == want["candidate_id"].tolist() and not np.array_equal(shuffled, want["candidate_id"])
    torch = pytest.importorskip("torch")
    tb = list(ds.iter_torch_batches(20, columns=["T_W_Oi", "y_col"], drop_last=True))
    assert len(tb) == 2 and tb[0]["T_W_Oi"].shape == (20, 7) and tb[0]["T_W_Oi"].dtype == torch.float32


def test_corrupt_or_missing_shard(tmp_path):
    _dataset(tmp_path)
    shard = tmp_path / "shards" / "shard-00000.parquet"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="corrupt"):
        open_dataset(tmp_path)
    shard.unlink()
    with pytest.raises(DatasetError, match="missing"):
        open_dataset(tmp_path)


def test_incomplete_and_foreign(tmp_path):
    _dataset(tmp_path)
    m = json.loads((tmp_path / MANIFEST_NAME).read_text())
    write_json_atomic(tmp_path / MANIFEST_NAME, {**m, "complete": False, "shards": m["shards"][:1]})  # 1 of 2 shards done
    with pytest.raises(DatasetError, match="incomplete"):
        open_dataset(tmp_path)
    assert len(open_dataset(tmp_path, allow_incomplete=True)) == 30
    write_json_atomic(tmp_path / MANIFEST_NAME, {**m, "complete": False})  # every shard listed: it cannot be incomplete
    with pytest.raises(DatasetError, match="complete is False with 2 of 2 shards listed"):
        open_dataset(tmp_path)
    write_json_atomic(tmp_path / MANIFEST_NAME, {**m, "schema_version": 99})
    with pytest.raises(DatasetError, match="schema version"):
        open_dataset(tmp_path)
    with pytest.raises(DatasetError, match="no manifest"):
        open_dataset(tmp_path / "nowhere")


def test_write_checks_columns(tmp_path):
    cols = _columns(5)
    with pytest.raises(DatasetError, match="not in the dataset schema"):
        build_table({**cols, "bogus": np.zeros(5)})
    with pytest.raises(DatasetError, match="missing required"):
        build_table({k: v for k, v in cols.items() if k != "y_col"})
    with pytest.raises(DatasetError, match="shape"):
        build_table({**cols, "T_W_Of": np.zeros((5, 4))})
    with pytest.raises(DatasetError, match="outside"):
        build_table({**cols, "dist_bin": np.full(5, 300)})
    entry = write_shard(tmp_path, 3, cols)
    assert entry["rows"] == 5 and entry["file"] == "shards/shard-00003.parquet"
    assert [p.name for p in (tmp_path / "shards").iterdir()] == ["shard-00003.parquet"]  # no temporary left


def test_write_is_atomic_on_failure(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    write_shard(tmp_path, 0, _columns(5))
    before = (tmp_path / "shards" / "shard-00000.parquet").read_bytes()

    def boom(table, where, **kw):
        open(where, "wb").write(b"half")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", boom)
    with pytest.raises(DatasetError, match=r"cannot write .*shard-00000\.parquet: disk full; free disk space"):
        write_shard(tmp_path, 0, _columns(5, 9))
    assert (tmp_path / "shards" / "shard-00000.parquet").read_bytes() == before
    assert [p.name for p in (tmp_path / "shards").iterdir()] == ["shard-00000.parquet"]


def test_unknown_flags_are_null_and_unknown_targets_can_be_left_out(tmp_path):
    """A null col_collision (no IK at G(f)) reads back as null / NaN; known_only drops y_col = -1 rows."""
    cols = _columns(12)
    col = np.array([None if k % 4 == 0 else bool(k % 3) for k in range(12)], dtype=object)
    cols["col_collision"] = col
    cols["ik"] = np.zeros(12, bool)
    cols["pt_collision"] = np.full(12, None, dtype=object)
    cols["y_ik"] = np.zeros(12, np.int8)
    cols["y_col"] = np.array([UNKNOWN if c is None else int(not c) for c in col], np.int8)
    write_shard(tmp_path, 0, cols)
    write_json_atomic(tmp_path / MANIFEST_NAME, {
        "format": "wgp-label-dataset", "schema_version": SCHEMA_VERSION, "complete": True, "shards_total": 1,
        "shards": [{"index": 0, "file": "shards/shard-00000.parquet", "rows": 12,
                    "sha256": file_sha256(tmp_path / "shards" / "shard-00000.parquet")}],
        "bins": {"distance_edges": [0.1], "angle_edges": [1.0]}})
    ds = open_dataset(tmp_path)
    assert ds.read(["col_collision"]).column(0).to_pylist() == col.tolist()
    got = ds.to_numpy(["candidate_id", "col_collision", "y_col"])
    np.testing.assert_array_equal(np.isnan(got["col_collision"]), [c is None for c in col])
    known = ds.to_numpy(["candidate_id", "y_col"], known_only=("y_col",))
    np.testing.assert_array_equal(known["candidate_id"], [k for k in range(12) if k % 4])
    assert set(known) == {"candidate_id", "y_col"} and (known["y_col"] != UNKNOWN).all()
    batches = list(ds.iter_batches(4, columns=["y_col"], known_only=("y_col",)))
    assert sum(len(b["y_col"]) for b in batches) == 9
    q = ds.to_numpy(["q_waypoints"])["q_waypoints"]
    assert q.shape == (12, 6, 7)
    np.testing.assert_array_equal(np.isnan(q), np.isnan(cols["q_waypoints"]))
    with pytest.raises(DatasetError, match="known_only takes target columns"):
        ds.to_numpy(known_only=("ik",))


def test_y_col_exec_is_derived_from_the_pick_side_failure(tmp_path):
    """Hand-made rows: only a robot-environment or self collision on approach_i / lift_i turns y_col_gt into 0."""
    # (fail_segment, fail_reason, y_col_gt) -> y_col_exec; segments: 0 approach_i, 1 lift_i, 2 transit, 4 approach_f
    cases = [
        ((0, "robot_env", 1), 0), ((1, "self", 1), 0), ((0, "robot_env", UNKNOWN), 0),  # pick-side robot hits
        ((0, "object_env", 1), 1), ((1, "robot_object", 1), 1), ((0, "ik", 1), 1),  # not what execution counts
        ((2, "robot_env", 0), 0), ((4, "self", 1), 1), ((-1, "none", 1), 1), ((-1, "none", UNKNOWN), UNKNOWN),
    ]
    cols = _columns(len(cases))
    cols["fail_segment"] = np.array([c[0][0] for c in cases], np.int8)
    cols["fail_reason"] = np.array([FAIL_REASONS.index(c[0][1]) for c in cases], np.int8)
    cols["y_col_gt"] = np.array([c[0][2] for c in cases], np.int8)
    write_shard(tmp_path, 0, cols)
    write_json_atomic(tmp_path / MANIFEST_NAME, {
        "format": "wgp-label-dataset", "schema_version": SCHEMA_VERSION, "complete": True, "shards_total": 1,
        "shards": [{"index": 0, "file": "shards/shard-00000.parquet", "rows": len(cases),
                    "sha256": file_sha256(tmp_path / "shards" / "shard-00000.parquet")}],
        "bins": {"distance_edges": [0.1], "angle_edges": [1.0]}})
    ds = open_dataset(tmp_path)
    want = [c[1] for c in cases]
    got = ds.to_numpy(["candidate_id", "y_col_exec"])
    assert list(got) == ["candidate_id", "y_col_exec"] and got["y_col_exec"].dtype == np.int8
    assert got["y_col_exec"].tolist() == want
    assert ds.to_numpy()["y_col_exec"].tolist() == want  # every column, the derived one included
    known = ds.to_numpy(["candidate_id"], known_only=("y_col_exec",))
    assert known["candidate_id"].tolist() == [k for k, w in enumerate(want) if w != UNKNOWN]
    assert "y_col_exec" not in ds.read().column_names  # derived, not stored
    with pytest.raises(DatasetError, match="derived: read them with to_numpy"):
        ds.read(["y_col_exec"])


def test_y_col_exec_of_null_inputs():
    """A null y_col_gt stays unknown unless the pick side collides; null diagnostics keep y_col_gt."""
    nan = np.nan
    y_col_gt = np.array([nan, nan, 1, 0], np.float32)
    fail_segment = np.array([-1, 0, nan, nan], np.float32)
    fail_reason = np.array([0, FAIL_REASONS.index("robot_env"), nan, nan], np.float32)
    assert y_col_exec(y_col_gt, fail_segment, fail_reason).tolist() == [UNKNOWN, 0, 1, 0]
