"""Run folders: atomic writes, named formats, manifests, one writer per folder, resume.

Every `wgp` command that writes results writes one run folder through this module:

- ``wgp label``: a label dataset (`LABEL_FORMAT`, ``manifest.json`` + ``shards/``; the schema and the
  loader are in `wgp.dataset`), written by `wgp.pipeline`;
- ``wgp train`` / ``wgp ablate``: a model run (`MODEL_FORMAT`, ``run.json`` + ``model.pt``), by `wgp.train`;
- ``wgp exec-sim`` / ``wgp compare``: a `RunDir` (`EXEC_FORMAT` / `COMPARE_FORMAT`: ``exec.json`` /
  ``compare.json`` + ``results/`` and ``trajectories/``), by `sims.exec_sim` and `sims.compare`.

Files are written atomically (`atomic_file`: a hidden temporary file in the same folder, fsync,
`os.replace`), so a killed run never leaves a half-written file under its final name and a full disk
leaves the files already there untouched. A manifest lists each finished shard with its sha256; a rerun
with the same identity checks the folder (`resume_folder`), keeps the intact shards (`verified_shards`)
and runs only the others. `writer_lock` keeps a second command out of a folder being written.
"""

import fcntl
import hashlib
import json
import os
import secrets
import shutil
import time
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .errors import DatasetError, InputError, WgpError
from .parallel import check_backend, map_shards
from .versions import package_versions

__all__ = [
    "LABEL_FORMAT", "MODEL_FORMAT", "EXEC_FORMAT", "COMPARE_FORMAT", "MODEL_MANIFEST", "EXEC_MANIFEST", "COMPARE_MANIFEST",
    "KINDS", "TEMP_GLOB", "FolderBusyError", "RunDir", "atomic_file", "canonical_sha256", "file_sha256", "read_run_manifest",
    "read_results", "remove_temp_files", "resume_folder", "verified_shards", "write_json_atomic", "write_table_atomic",
    "writer_lock",
]

LABEL_FORMAT = "wgp-label-dataset"
"""The "format" of a label dataset's manifest.json (`wgp label`)."""
MODEL_FORMAT, MODEL_MANIFEST = "wgp-feasibility-model", "run.json"
"""The format and manifest name of a model run (`wgp train`)."""
EXEC_FORMAT, EXEC_MANIFEST = "wgp-exec-sim", "exec.json"
"""The format and manifest name of an executed-simulation run (`wgp exec-sim`)."""
COMPARE_FORMAT, COMPARE_MANIFEST = "wgp-compare", "compare.json"
"""The format and manifest name of a Table 1 run (`wgp compare`)."""
KINDS = {LABEL_FORMAT: "wgp label dataset", MODEL_FORMAT: "trained run", EXEC_FORMAT: "wgp exec-sim run",
         COMPARE_FORMAT: "wgp compare run"}
"""What each format is called in messages."""
_FOLDERS = ("results", "trajectories")  # the shard folders of a RunDir


# ---- atomic writes ---------------------------------------------------------------------------------

def file_sha256(path) -> str:
    """sha256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


TEMP_GLOB = ".*.tmp"
"""Names of the temporary files `atomic_file` writes (a killed writer may leave one behind)."""


@contextmanager
def atomic_file(path) -> Iterator[Path]:
    """A hidden temporary path next to `path` to write to; on success it is fsynced and renamed onto `path`.

    Datasets, run directories, checkpoints, tables and viewer pages are written through here, so a killed
    run never leaves a half-written file under its final name. The parent folders are created. An OSError (a full disk, a read-only or unwritable
    folder) becomes a one-line DatasetError and the temporary file is removed; `path` is untouched.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")  # unguessable, even to a same-pid writer
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
        folder = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(folder)  # the rename itself survives a power loss
        finally:
            os.close(folder)
    except OSError as e:
        reason = os.strerror(e.errno) if e.errno else str(e)
        raise DatasetError(f"cannot write {path}: {reason}; free disk space or choose a writable directory, "
                           f"then rerun the same command") from None
    finally:  # gone after the rename; where it cannot be removed (a read-only or unsearchable folder) the error above stands
        with suppress(OSError):
            tmp.unlink()


def remove_temp_files(folder) -> None:
    """Delete the temporary files (`TEMP_GLOB`) that killed writers left in `folder`, if it exists."""
    folder = Path(folder)
    for tmp in folder.glob(TEMP_GLOB) if folder.is_dir() else ():
        tmp.unlink(missing_ok=True)


def write_table_atomic(path, table: pa.Table) -> str:
    """Write `table` as zstd Parquet to `path` through `atomic_file`; returns its sha256."""
    with atomic_file(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
        digest = file_sha256(tmp)
    return digest


def write_json_atomic(path, data: dict) -> None:
    """Write `data` as JSON to `path` through `atomic_file`."""
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def canonical_sha256(obj) -> str:
    """sha256 (hex) of the canonical JSON of `obj` (sorted keys, no spaces): the hash of a stored config."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()




def read_run_manifest(out, manifest_name: str, fmt: str, *, error=DatasetError, prefix: str = "") -> dict:
    """The manifest `manifest_name` of the run folder `out`, of format `fmt`; `error` (one line, starting with `prefix`)
    if it is missing, unreadable or of another format."""
    out, kind = Path(out), KINDS[fmt]
    file = out / manifest_name
    try:
        manifest = json.loads(file.read_text())
    except FileNotFoundError:
        raise error(f"{prefix}{out} is not a {kind}: no {manifest_name}") from None
    except (OSError, ValueError) as e:
        raise error(f"{prefix}{file} cannot be read: {e}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != fmt:
        raise error(f"{prefix}{file} is not a {kind} manifest")
    return manifest


def resume_folder(out: Path, manifest_name: str, kind: str, *, read: Callable[[Path], dict],
                  differ: Callable[[dict], list[str]], overwrite: bool, remove: Callable[[], None],
                  shard_folders=()) -> dict | None:
    """Check the output folder `out` of a resumable run; returns the manifest to resume from, or None for a fresh start.

    `out` may be missing or empty (a fresh start). Otherwise it must hold `manifest_name` (`read(out)` reads and
    checks it); with `overwrite` the old run's files are removed (`remove()`), else `differ(manifest)` (the identity
    fields that differ from this run's) must be empty and the killed writers' temporary files in `shard_folders`
    are deleted. `kind` names the run in errors ("wgp dataset").
    """
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a directory")
    if not out.exists() or not any(out.iterdir()):
        return None
    if not (out / manifest_name).is_file():
        raise DatasetError(f"--out {out} is not empty and holds no {kind}; choose a new or empty directory")
    manifest = read(out)
    if overwrite:
        remove()
        return None
    diff = differ(manifest)
    if diff:
        raise DatasetError(f"--out {out} holds a {kind} of a different run ({', '.join(diff)} differ); "
                           f"pass --overwrite to replace it or choose another directory")
    for folder in shard_folders:
        remove_temp_files(out / folder)
    return manifest


# ---- one writer per folder -------------------------------------------------------------------------

# The lock is an advisory `flock` on the folder itself, so it leaves no file behind and the operating system drops
# it when its holder ends, however it ends (a `kill -9` included): a folder whose last writer was killed is simply
# taken by the next command. A second writer is refused with one line that names the holder's pid and command line
# (read from /proc/locks where there is one).
_COMMAND_CHARS = 160
"""Longest holder command line quoted in the error."""


class FolderBusyError(WgpError):
    """Another process is writing the folder."""


@contextmanager
def writer_lock(folder) -> Iterator[bool]:
    """Hold the writer lock of `folder` for the block, which gets whether the folder was made for it; raises
    FolderBusyError if another process holds the lock.

    A missing folder (and missing parents) is made first; the ones made are removed again at the end if
    they are still empty, so a command that fails before writing leaves nothing behind.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise WgpError(f"--out {folder} exists and is not a directory")
    made = [p for p in (folder, *folder.parents) if not p.exists()]  # leaf first
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder, os.O_RDONLY)
    except OSError as e:
        raise WgpError(f"--out {folder} cannot be made or opened: {e.strerror}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderBusyError(f"--out {folder} is being written by {_holder(fd)}; wait for it to end or stop "
                                  "it, or choose another --out") from None
        yield bool(made)
    finally:
        os.close(fd)  # releases the lock
        for p in made:
            try:
                p.rmdir()
            except OSError:
                break


def _holder(fd: int) -> str:
    """'process PID (COMMAND)' of the flock holder of the open folder `fd`, from /proc/locks where readable."""
    st = os.fstat(fd)
    ident = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return "another process"
    for line in lines:
        fields = line.split()  # "1: FLOCK  ADVISORY  WRITE 2729 00:2d:1234 0 EOF"
        if len(fields) >= 6 and fields[1] == "FLOCK" and fields[5] == ident:
            pid = fields[4]
            try:
                command = " ".join(Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").replace("\0", " ").split())
            except OSError:
                command = ""
            if len(command) > _COMMAND_CHARS:
                command = command[: _COMMAND_CHARS - 1] + "…"
            return f"process {pid}" + (f" ({command})" if command else "")
    return "another process"


# ---- resume ----------------------------------------------------------------------------------------

def _intact(out: Path, file: str, sha256: str) -> bool:
    path = Path(out) / file
    return path.is_file() and file_sha256(path) == sha256


def verified_shards(out: Path, entries: list[dict], shard_rows: list[int]) -> dict[int, dict]:
    """The manifest `entries` whose files are intact: {index: entry}.

    An entry is {"index", "file", "rows", "sha256"}, optionally with "extra": [{"file", "sha256"}, ...]
    (more files of the same shard); its row count must be `shard_rows[index]`.
    """
    done = {}
    for entry in entries:
        i = int(entry["index"])
        files = [entry, *entry.get("extra", [])]
        if 0 <= i < len(shard_rows) and entry["rows"] == shard_rows[i] and all(_intact(out, f["file"], f["sha256"]) for f in files):
            done[i] = entry
    return done


# ---- exec-sim and compare run folders --------------------------------------------------------------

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
        manifest = resume_folder(
            self.out, self.manifest_name, KINDS[self.format], overwrite=overwrite, remove=self._remove,
            read=lambda out: read_run_manifest(out, self.manifest_name, self.format),
            differ=lambda m: [k for k, v in self.identity.items() if m.get("identity", {}).get(k) != v],
            shard_folders=_FOLDERS)
        if manifest is not None:
            self.done = verified_shards(self.out, manifest.get("shards", []), self.identity["shard_rows"])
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
        backend, address: as for `wgp.parallel.map_shards` ("local" or "ray"; the Ray cluster)."""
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
