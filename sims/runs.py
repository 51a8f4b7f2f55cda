"""Resumable run directories of the executed simulation (`wgp exec-sim`, `wgp compare`).

A run directory holds a JSON manifest (`exec.json` / `compare.json`) with the run's identity and the
shards written so far, `results/shard-NNNNN.parquet` (one row per executed candidate or attempt) and
optionally more per-shard folders (`trajectories/`). Every file is written atomically
(`wgp.dataset.write_table_atomic`) and listed with its sha256 once its shard is complete; a rerun with
the same identity verifies them and runs only the missing shards (`wgp.shards`).
"""

import json
import shutil
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from wgp.versions import package_versions
from wgp.dataset import remove_temp_files, write_json_atomic, write_table_atomic
from wgp.errors import DatasetError, InputError
from wgp.runlock import writer_lock
from wgp.shards import check_backend, map_shards, verified_shards

__all__ = ["EXEC_FORMAT", "EXEC_MANIFEST", "RunDir", "read_run_manifest", "read_results"]

EXEC_FORMAT, EXEC_MANIFEST = "wgp-exec-sim", "exec.json"
"""The format and manifest name of a `wgp exec-sim` run (here, so the viewer can read one without OMPL)."""
_FOLDERS = ("results", "trajectories")


class RunDir:
    """A run directory `out` with manifest `manifest_name`, for a run of `identity` (JSON-able, incl. "shard_rows")."""

    def __init__(self, out, manifest_name: str, fmt: str, identity: dict, info: dict):
        self.out, self.manifest_name, self.format = Path(out), manifest_name, fmt
        self.identity, self.info = identity, info
        self.done: dict[int, dict] = {}

    def _remove(self) -> None:
        (self.out / self.manifest_name).unlink(missing_ok=True)
        for sub in _FOLDERS:
            shutil.rmtree(self.out / sub, ignore_errors=True)

    def prepare(self, overwrite: bool) -> None:
        """Create or check the directory and load its verified finished shards."""
        out = self.out
        if out.exists() and not out.is_dir():
            raise InputError(f"--out {out} exists and is not a directory")
        if out.exists() and any(out.iterdir()):
            try:
                manifest = json.loads((out / self.manifest_name).read_text())
            except (OSError, ValueError):
                raise DatasetError(f"--out {out} is not empty and holds no readable {self.manifest_name}; "
                                   f"choose a new or empty directory") from None
            if overwrite:
                self._remove()
            else:
                diff = [k for k, v in self.identity.items() if manifest.get("identity", {}).get(k) != v]
                if manifest.get("format") != self.format or diff:
                    raise DatasetError(f"--out {out} holds a run with other settings ({', '.join(diff) or 'format'} differ); "
                                       f"pass --overwrite to replace it or choose another directory")
                self._remove_temp_files()
                self.done = verified_shards(out, manifest.get("shards", []), self.identity["shard_rows"])
        self.write_manifest()

    def _remove_temp_files(self) -> None:
        for sub in _FOLDERS:
            remove_temp_files(self.out / sub)

    def write_manifest(self) -> None:
        write_json_atomic(self.out / self.manifest_name, {
            "format": self.format, "identity": self.identity, **self.info,
            "packages": package_versions("numpy", "warp-lang", "newton", "mujoco", "ompl"),
            "complete": len(self.done) == len(self.identity["shard_rows"]),
            "shards": [self.done[i] for i in sorted(self.done)],
        })

    def write_shard(self, index: int, results: pa.Table, extra: dict | None = None) -> dict:
        """Write shard `index`: `results` to results/, each {folder: table} of `extra` to its folder; returns its entry."""
        name = f"shard-{index:05d}.parquet"
        entry = {"index": index, "file": f"results/{name}", "rows": results.num_rows,
                 "sha256": write_table_atomic(self.out / "results" / name, results), "extra": []}
        for folder, table in (extra or {}).items():
            entry["extra"].append({"file": f"{folder}/{name}", "sha256": write_table_atomic(self.out / folder / name, table)})
        return entry

    def successes(self, entries) -> int:
        return sum(int(pq.read_table(self.out / e["file"], columns=["success"]).column(0).to_numpy().sum()) for e in entries)

    def run(self, task_args: Callable, *, setup: Callable, setup_args: tuple, task: Callable, workers: int,
            overwrite: bool, progress: Callable | None, what: str, backend: str = "local", address: str = "auto") -> dict:
        """Prepare, then run the missing shards (`task(state, *task_args(i)) -> (entry, timings)`); returns
        {"timings", "ran" (rows run now), "wall" (s)}. progress(rows_done, rows_total, successes).
        backend, address: as for `wgp.shards.map_shards` ("local" or "ray"; the Ray cluster)."""
        check_backend(backend)
        with writer_lock(self.out) as created:
            return self._run(task_args, setup=setup, setup_args=setup_args, task=task, workers=workers,
                             overwrite=overwrite, progress=progress, what=what, backend=backend, address=address,
                             created=created)

    def _run(self, task_args, *, setup, setup_args, task, workers, overwrite, progress, what, backend, address,
             created: bool) -> dict:
        self.prepare(overwrite)
        rows = self.identity["shard_rows"]
        total = sum(rows)
        state = {"done": sum(rows[i] for i in self.done), "success": self.successes(self.done.values())}
        timings: dict[str, float] = {}
        if progress:
            progress(state["done"], total, state["success"])

        def finish(result):
            entry, shard_timings = result
            self.done[entry["index"]] = entry
            state["done"] += entry["rows"]
            state["success"] += self.successes([entry])
            for k, v in shard_timings.items():
                timings[k] = timings.get(k, 0.0) + v
            if progress:
                progress(state["done"], total, state["success"])

        todo = [i for i in range(len(rows)) if i not in self.done]
        t0 = time.perf_counter()
        try:
            map_shards(todo, task_args, setup=setup, setup_args=setup_args, task=task, workers=workers,
                       on_result=finish, save=self.write_manifest, what=what, backend=backend, address=address)
            self._remove_temp_files()  # left by a worker killed mid-write (its shard was rerun)
        except BaseException:
            if created and not self.done:  # failed before any shard: leave nothing behind (writer_lock removes the folder)
                self._remove()
            raise
        return {"timings": timings, "ran": sum(rows[i] for i in todo), "wall": time.perf_counter() - t0}


def read_run_manifest(out, manifest_name: str, fmt: str, *, prefix: str = "") -> dict:
    """The manifest of the run directory `out`; DatasetError (message starting with `prefix`) if it is missing,
    unreadable or of another format."""
    out, kind = Path(out), fmt.replace("-", " ", 1)  # "wgp-exec-sim" -> "wgp exec-sim"
    try:
        manifest = json.loads((out / manifest_name).read_text())
    except FileNotFoundError:
        raise DatasetError(f"{prefix}{out} is not a {kind} run: no {manifest_name}") from None
    except (OSError, ValueError) as e:
        raise DatasetError(f"{prefix}{out / manifest_name} cannot be read: {e}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != fmt:
        raise DatasetError(f"{prefix}{out / manifest_name} is not a {kind} manifest")
    return manifest


def read_results(out, manifest_name: str, fmt: str) -> dict[str, np.ndarray]:
    """All result rows of the run at `out` as numpy columns (strings as object arrays), checking its files."""
    out = Path(out)
    manifest = read_run_manifest(out, manifest_name, fmt)
    shards = manifest.get("shards", [])
    good = verified_shards(out, shards, manifest["identity"]["shard_rows"])
    if len(good) != len(shards):
        raise DatasetError(f"{out} has a corrupt or missing shard; rerun the same command into it to repair")
    if not shards:
        raise DatasetError(f"{out} holds no results yet")
    table = pa.concat_tables([pq.read_table(out / good[i]["file"]) for i in sorted(good)])
    cols = {}
    for name in table.column_names:
        col = table.column(name)
        cols[name] = np.asarray(col.to_pylist(), dtype=object) if pa.types.is_string(col.type) else col.to_numpy(zero_copy_only=False)
    return cols
