"""Fault tolerance: real faults injected into the real `wgp label` (the real labeller) and `wgp exec-sim`.

- a worker process of the local pool is SIGKILLed mid-run: its shards are rerun, the shards' sha256 equal
  those of an uninterrupted run;
- the whole `wgp label` run is SIGKILLed and resumed: the same (exec-sim: tests/test_exec_sim.py);
- the driver alone is SIGKILLed: its workers end within 2 s and write nothing more;
- a second writer on a busy `--out` is refused, and a killed holder's lock is taken over;
- a shard whose bytes changed after writing is found on resume and labelled again;
- a full disk (the kernel's file-size limit, RLIMIT_FSIZE, everywhere; a full tmpfs where a private mount
  namespace can be made) and a read-only output directory (a read-only bind mount: chmod does not stop
  root) end `wgp label` with one line and exit code 2, the files already there untouched;
- a Ray cluster recorded for `--address auto` that no longer answers: a local one is started instead;
- a physics blow-up and a planner crash in one exec-sim candidate are that candidate's `physics_error`;
  the run completes and the other candidates' outcomes are those of a clean run.
"""

import importlib.util
import json
import os
import resource
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from test_ray import ray_env  # noqa: F401 - the fixture
from wgp.config import load_run_config
from wgp.dataset import MANIFEST_NAME, open_dataset
from wgp.runs import atomic_file, file_sha256
from wgp.errors import DatasetError
from wgp.pipeline import run_label
from wgp.parallel import RAY_TEMP_PREFIX, _processes_under

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
FAULT_TOML = "shard_candidates = 30\n"  # over the tiny preset: 216 candidates in 7 shards
_TIMING = ("planning_time", "physics_time")  # exec-sim columns that hold wall-clock times


class _Stop(Exception):
    """Ends a run from its progress callback (to leave a partial dataset on disk)."""


def _stop_after(shards: int):
    """A run_label progress callback that ends the run after `shards` finished shards."""
    calls = []

    def progress(done, total):  # first called with the rows already on disk, then once per shard
        calls.append(done)
        if len(calls) == shards + 1:
            raise _Stop

    return progress


@pytest.fixture(scope="module")
def toml(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cfg") / "fault.toml"
    path.write_text(FAULT_TOML)
    return path


@pytest.fixture(scope="module")
def reference(toml, tmp_path_factory) -> Path:
    """The uninterrupted real-labeller dataset (one process: the same shards as any worker count)."""
    out = tmp_path_factory.mktemp("ref") / "data"
    s = run_label(load_run_config(toml, preset="tiny"), out)
    assert s.shards >= 6, "the fault tests need several shards"
    return out


@pytest.fixture(scope="module")
def partial(toml, tmp_path_factory) -> Path:
    """A real interrupted run: 3 of its shards are on disk and in the manifest."""
    out = tmp_path_factory.mktemp("partial") / "data"

    with pytest.raises(_Stop):
        run_label(load_run_config(toml, preset="tiny"), out, progress=_stop_after(3), preset="tiny")  # as `wgp label` records it
    assert len(json.loads((out / MANIFEST_NAME).read_text())["shards"]) == 3
    return out


def _wgp(*args, prefix=(), **kw) -> subprocess.Popen:
    """The real CLI `wgp ARGS` (after `prefix`, e.g. unshare) in its own process group."""
    wgp = Path(sys.executable).with_name("wgp")
    cmd = [str(wgp)] if wgp.is_file() else [sys.executable, "-m", "cli.main"]
    return subprocess.Popen([*prefix, *cmd, *args], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, **kw)


def _finish(p: subprocess.Popen, timeout=300) -> subprocess.CompletedProcess:
    out, err = p.communicate(timeout=timeout)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def _digests(out: Path) -> dict:
    return {s["index"]: (s["rows"], s["sha256"]) for s in json.loads((out / MANIFEST_NAME).read_text())["shards"]}


def _tree(out: Path) -> dict:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def _shards_recorded(out: Path) -> int:
    try:
        return len(json.loads((out / MANIFEST_NAME).read_text())["shards"])
    except (OSError, ValueError, KeyError):
        return 0


def _wait_for_shards(p: subprocess.Popen, out: Path, n: int, timeout=120) -> None:
    deadline = time.time() + timeout
    while _shards_recorded(out) < n:
        if p.poll() is not None:
            pytest.fail(f"the run ended before {n} shards: {p.stderr.read()}")
        if time.time() > deadline:
            pytest.fail(f"fewer than {n} shards finished in {timeout} s")
        time.sleep(0.02)


def _pool_workers(pid: int) -> list[int]:
    """The pids of the `spawn` pool workers that are children of process `pid` (from /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid and b"spawn_main" in cmdline:
            found.append(int(stat.parent.name))
    return sorted(found)


def _assert_one_line_error(r: subprocess.CompletedProcess, *phrases: str) -> None:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in r.stderr, r.stderr
    for phrase in phrases:
        assert phrase in lines[0], (phrase, lines[0])


# ---- killed processes --------------------------------------------------------------------------------

def test_a_killed_pool_worker_is_replaced_and_its_shards_rerun(toml, reference, tmp_path):
    out = tmp_path / "o"
    p = _wgp("label", "--preset", "tiny", "--config", str(toml), "--out", str(out), "--workers", "2")
    try:
        _wait_for_shards(p, out, 1)
        workers = _pool_workers(p.pid)
        assert len(workers) == 2, workers
        os.kill(workers[0], signal.SIGKILL)  # mid-run: every other shard is queued or in flight
        assert _shards_recorded(out) < len(_digests(reference))
        replaced = set()
        while not replaced and p.poll() is None:
            replaced = set(_pool_workers(p.pid)) - set(workers)
            time.sleep(0.02)
        assert replaced, "no new worker process was started"
        r = _finish(p)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()
    assert r.returncode == 0, r.stderr
    assert _digests(out) == _digests(reference)
    assert json.loads((out / MANIFEST_NAME).read_text())["complete"]
    assert not list((out / "shards").glob(".*.tmp")), "a temporary file of the killed worker was left"


def test_a_killed_label_run_resumes_to_the_uninterrupted_shards(toml, reference, tmp_path):
    out = tmp_path / "o"
    args = ("label", "--preset", "tiny", "--config", str(toml), "--out", str(out), "--workers", "2")
    p = _wgp(*args)
    try:
        _wait_for_shards(p, out, 1)
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # the driver and its workers, mid-run
        p.communicate()
    part = json.loads((out / MANIFEST_NAME).read_text())
    assert not part["complete"] and 1 <= len(part["shards"]) < part["shards_total"]
    with pytest.raises(DatasetError, match="incomplete"):
        open_dataset(out)
    r = _finish(_wgp(*args[:-1], "1"))  # resumed in one process: the shards do not depend on the worker count
    assert r.returncode == 0, r.stderr
    assert _digests(out) == _digests(reference)  # the same bytes
    ids = open_dataset(out).read(["candidate_id"]).column(0).to_numpy()
    np.testing.assert_array_equal(ids, np.arange(len(open_dataset(reference))))  # nothing lost or duplicated
    assert not list((out / "shards").glob(".*.tmp"))
    unknown = open_dataset(out).read(["min_clearance", "cond_max", "cond_G_f"])  # diagnostics the labeller lacks
    assert sum(c.null_count for c in unknown.columns) > 0, "no unknown diagnostic: the check below cannot tell"
    assert not any(np.isnan(c.drop_null().to_numpy()).any() for c in unknown.columns), "an unknown stored as NaN"


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_workers_end_with_a_killed_driver_and_write_nothing_after(toml, tmp_path):
    """SIGKILL of the driver alone (not its process group): its pool workers end within 2 s, and the output
    folder does not change afterwards."""
    out = tmp_path / "o"
    p = _wgp("label", "--preset", "tiny", "--config", str(toml), "--out", str(out), "--workers", "2")
    try:
        _wait_for_shards(p, out, 1)
        workers = _pool_workers(p.pid)
        assert len(workers) == 2
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        p.stdout.close()  # not read: a surviving worker would hold the pipes open
        p.stderr.close()
    deadline = time.time() + 2.0
    while any(_alive(w) for w in workers) and time.time() < deadline:
        time.sleep(0.05)
    survivors = [w for w in workers if _alive(w)]
    for w in survivors:
        os.kill(w, signal.SIGKILL)
    assert not survivors, "pool workers outlived their driver"
    after_kill = _tree(out)
    time.sleep(3.0)
    assert _tree(out) == after_kill
    assert not json.loads((out / MANIFEST_NAME).read_text())["complete"]  # the run was cut off mid-way


def test_one_writer_per_folder_and_a_killed_holders_lock_is_taken_over(toml, reference, tmp_path):
    """While a process holds `--out`, label, train, ablate, exec-sim and compare into it are each refused with one
    line naming that process, and touch nothing; once the holder is SIGKILLed, the next command takes the folder."""
    out = tmp_path / "busy"
    r = _finish(_wgp("train", "--data", str(reference), "--out", str(tmp_path / "m"), "--epochs", "1"))
    assert r.returncode == 0, r.stderr
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from wgp.runs import writer_lock\n"
                               f"with writer_lock({str(out)!r}):\n    print('held', flush=True); time.sleep(300)"],
                              cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        commands = {
            "label": ["label", "--preset", "tiny", "--config", str(toml), "--out", str(out)],
            "train": ["train", "--data", str(reference), "--out", str(out), "--epochs", "1"],
            "ablate": ["ablate", "--data", str(reference), "--out", str(out), "--epochs", "1"],
            "exec-sim": ["exec-sim", "--data", str(reference), "--n", "2", "--out", str(out)],
            "compare": ["compare", "--ckpt", str(tmp_path / "m"), "--trials", "1", "--out", str(out)],
        }
        for name, args in commands.items():
            r = _finish(_wgp(*args))
            _assert_one_line_error(r, f"--out {out} is being written by process {holder.pid}")
            assert _tree(out) == {}, name
    finally:
        holder.kill()
        holder.wait()
    r = _finish(_wgp(*commands["label"]))
    assert r.returncode == 0, r.stderr
    assert _digests(out) == _digests(reference)


def test_a_shard_changed_after_writing_is_found_and_labelled_again(toml, reference, tmp_path):
    out = tmp_path / "o"
    shutil.copytree(reference, out)
    shard = out / "shards" / "shard-00001.parquet"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte, same length
    shard.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="corrupt"):
        open_dataset(out)
    s = run_label(load_run_config(toml, preset="tiny"), out)
    assert s.shards_skipped == s.shards - 1
    assert _digests(out) == _digests(reference)
    assert shard.read_bytes() == (reference / "shards" / shard.name).read_bytes()


def test_manifest_checkpoints_are_throttled_and_a_failed_run_still_records_its_shards(toml, reference, tmp_path,
                                                                                       monkeypatch):
    """With one checkpoint an hour, the manifest is written before labelling, after the first shard and at
    the end (also when the run fails): every finished shard is recorded, and only those."""
    import wgp.pipeline
    import wgp.parallel

    writes = []
    real = wgp.pipeline._write_manifest
    monkeypatch.setattr(wgp.parallel, "CHECKPOINT_SECONDS", 3600.0)
    monkeypatch.setattr(wgp.pipeline, "_write_manifest", lambda *a, **k: (writes.append(len(a[3])), real(*a, **k)))
    run_label(load_run_config(toml, preset="tiny"), tmp_path / "all")
    n = len(_digests(reference))
    assert writes == [0, 1, n]
    assert _digests(tmp_path / "all") == _digests(reference)

    writes.clear()
    with pytest.raises(_Stop):
        run_label(load_run_config(toml, preset="tiny"), tmp_path / "stopped", progress=_stop_after(4))
    assert writes == [0, 1, 4]
    recorded = _digests(tmp_path / "stopped")
    assert len(recorded) == 4 and all(_digests(reference)[f] == h for f, h in recorded.items())


# ---- a full disk, a read-only directory ----------------------------------------------------------------

def _can_unshare() -> bool:
    """Whether this machine lets us make a private mount namespace (as root, or as a user namespace's root)."""
    try:
        return subprocess.run(["unshare", "--map-root-user", "--mount", "true"], capture_output=True, timeout=30,
                              check=False).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


needs_unshare = pytest.mark.skipif(not _can_unshare(), reason="no private mount namespace here (unshare -rm fails)")


def _sha256_tree(out: Path) -> dict:
    return {str(p.relative_to(out)): file_sha256(p) for p in sorted(out.rglob("*")) if p.is_file()}


def test_a_full_disk_is_one_line_and_leaves_the_files_untouched(toml, partial, tmp_path):
    """The kernel refuses writes beyond RLIMIT_FSIZE (EFBIG): the manifest (rewritten as it is) fits, the next
    shard does not."""
    out = tmp_path / "o"
    shutil.copytree(partial, out)
    before = _tree(out)
    limit = (out / MANIFEST_NAME).stat().st_size + 1024
    assert limit < min((out / f).stat().st_size for f in before if f.startswith("shards/"))

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    r = _finish(_wgp("label", "--preset", "tiny", "--config", str(toml), "--out", str(out), preexec_fn=small_files))
    _assert_one_line_error(r, "cannot write", "shard-00003.parquet", "File too large", "free disk space")
    assert _tree(out) == before


def test_a_temporary_file_that_cannot_be_removed_leaves_the_write_error_standing(tmp_path, monkeypatch):
    """`atomic_file`: where the failed write's temporary file cannot be removed either (a folder the process may
    not search, another user's file in a sticky folder: EACCES, EPERM), the one-line DatasetError of the write is
    what the caller gets, and two writers of one file never share a temporary name."""
    import errno
    import os

    names = []
    for _ in range(2):
        with atomic_file(tmp_path / "a.bin") as tmp:
            names.append(tmp.name)
            tmp.write_bytes(b"x")
    assert names[0] != names[1] and all(n.startswith(f".a.bin.{os.getpid()}.") and n.endswith(".tmp") for n in names)

    def unremovable(self, missing_ok=False):
        raise PermissionError(errno.EPERM, "Operation not permitted", str(self))

    monkeypatch.setattr(Path, "unlink", unremovable)
    with pytest.raises(DatasetError, match=r"^cannot write .*b\.bin: No space left on device; free disk space"):
        with atomic_file(tmp_path / "b.bin") as tmp:
            tmp.write_bytes(b"partial")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert not (tmp_path / "b.bin").exists()


@needs_unshare
def test_a_full_tmpfs_is_one_line_and_leaves_the_files_untouched(toml, partial, tmp_path):
    """A real full disk: a tmpfs with room for the partial dataset and one manifest rewrite, not for a shard."""
    mnt, report = tmp_path / "mnt", tmp_path / "after.sha256"
    mnt.mkdir()
    pages = sum(-(-p.stat().st_size // 4096) for p in partial.rglob("*") if p.is_file())
    pages += -(-(partial / MANIFEST_NAME).stat().st_size // 4096)  # the manifest's temporary copy
    script = (f'mount -t tmpfs -o size={4 * pages}k tmpfs "{mnt}" && cp -r "{partial}" "{mnt}/o" && "$@"; rc=$?; '
              f'cd "{mnt}/o" && find . -type f -exec sha256sum {{}} + > "{report}"; exit $rc')
    prefix = ["unshare", "--map-root-user", "--mount", "sh", "-c", script, "sh"]
    r = _finish(_wgp("label", "--preset", "tiny", "--config", str(toml), "--out", str(mnt / "o"), prefix=prefix))
    _assert_one_line_error(r, "cannot write", "No space left on device", "free disk space")
    after = dict(line.split()[::-1] for line in report.read_text().splitlines())
    assert {k.removeprefix("./"): v for k, v in after.items()} == _sha256_tree(partial)


def _read_only_mount(folder: Path) -> list[str]:
    """A command prefix that runs the command with `folder` bind-mounted read-only onto itself (root ignores chmod)."""
    script = f'mount --bind "{folder}" "{folder}" && mount -o remount,bind,ro "{folder}" && exec "$@"'
    return ["unshare", "--map-root-user", "--mount", "sh", "-c", script, "sh"]


@needs_unshare
def test_a_read_only_output_dir_is_one_line_and_leaves_the_files_untouched(toml, partial, tmp_path):
    """The dataset directory bind-mounted read-only onto itself (root ignores chmod; not a read-only mount)."""
    out = tmp_path / "o"
    shutil.copytree(partial, out)
    before = _tree(out)
    r = _finish(_wgp("label", "--preset", "tiny", "--config", str(toml), "--out", str(out), prefix=_read_only_mount(out)))
    _assert_one_line_error(r, "cannot write", str(out / MANIFEST_NAME), "Read-only file system")
    assert _tree(out) == before


@needs_unshare
def test_a_complete_dataset_on_a_read_only_mount_is_summarised_not_rewritten(toml, reference, tmp_path):
    """Rerunning `wgp label` on a finished dataset writes nothing, so it works on a read-only mount."""
    out = tmp_path / "o"
    shutil.copytree(reference, out)
    before = _tree(out)
    r = _finish(_wgp("label", "--preset", "tiny", "--config", str(toml), "--out", str(out), prefix=_read_only_mount(out)))
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    assert f"{len(open_dataset(reference)):,} candidates in 7 shards" in text and "(7 already done)" in text, text
    assert _tree(out) == before


# ---- Ray: a cluster that died ------------------------------------------------------------------------------

@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (pip install -e '.[ray]')")
@pytest.mark.usefixtures("ray_env")
def test_ray_auto_with_a_dead_cluster_recorded_starts_a_local_one(toml, reference, tmp_path, monkeypatch):
    """RAY_ADDRESS (like /tmp/ray/ray_current_cluster after a crash) names a port nobody listens on: `auto` must
    not wait on it (Ray retries for minutes) but start its own cluster; the shards equal the local ones."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        dead = s.getsockname()[1]
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{dead}")
    import ray

    real_init, addresses = ray.init, []

    def init(*args, **kw):  # the real ray.init, recording the address it was asked for
        addresses.append(kw.get("address", args[0] if args else None))
        return real_init(*args, **kw)

    monkeypatch.setattr(ray, "init", init)
    run_label(load_run_config(toml, preset="tiny"), tmp_path / "ray", workers=2, backend="ray")
    assert addresses == ["local"]  # never the dead address, on which Ray would retry for minutes
    assert _digests(tmp_path / "ray") == _digests(reference)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (pip install -e '.[ray]')")
@pytest.mark.usefixtures("ray_env")
def test_a_killed_ray_driver_leaves_nothing_once_the_next_command_starts(toml, reference, tmp_path):
    """`wgp label --backend ray` killed with SIGKILL leaves the processes of the cluster it started (some rename
    themselves ray::...) and that cluster's private folder; the next `wgp label --backend ray` ends them before it
    starts its own, resumes to the uninterrupted shards, and leaves no process and no folder behind."""
    temp = Path(tempfile.gettempdir())
    before = set(temp.glob(RAY_TEMP_PREFIX + "*"))
    out = tmp_path / "o"
    args = ("label", "--preset", "tiny", "--config", str(toml), "--out", str(out), "--workers", "2", "--backend", "ray")
    p = _wgp(*args)
    try:
        _wait_for_shards(p, out, 1, timeout=300)
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        p.stdout.close()
        p.stderr.close()
    (folder,) = set(temp.glob(RAY_TEMP_PREFIX + "*")) - before
    assert _processes_under(str(folder)), "nothing was left: the test cannot tell"
    r = _finish(_wgp(*args))
    assert r.returncode == 0, r.stderr
    assert not folder.exists() and _processes_under(str(folder)) == []
    assert set(temp.glob(RAY_TEMP_PREFIX + "*")) == before, "the second run left its cluster's folder"
    assert _digests(out) == _digests(reference)


# ---- exec-sim: one candidate's physics or planner fails --------------------------------------------------

def test_a_blow_up_and_a_planner_crash_are_one_candidates_failures(reference, tmp_path, monkeypatch):
    """The first planner call raises inside OMPL's solve (from the collision check); the first physics run starts
    with the object at 500 m/s (exploding velocities). Both are recorded; the third candidate is untouched."""
    from sims import planner, world
    from sims.exec_sim import read_exec_results, run_exec_sim

    run_exec_sim(reference, tmp_path / "clean", n=3, shard_size=3)
    clean = read_exec_results(tmp_path / "clean")
    crashed = int(np.argmax(clean["gate"]))  # the first candidate that is planned
    blown = next(i for i in range(3) if i != crashed and clean["plan"][i])  # then the first run in physics
    assert blown != crashed and clean["plan"].sum() == 3, "the sample needs three planned candidates"

    clear, reset, state = planner._Checks.clear, world.World.reset, {"checks": 0, "resets": 0}

    def crashing_clear(self, q):
        state["checks"] += 1
        if state["checks"] == 1:
            raise RuntimeError("injected: the collision check crashed")
        return clear(self, q)

    def exploding_reset(self, q, T_W_O):
        reset(self, q, T_W_O)
        state["resets"] += 1
        if state["resets"] == 1:  # MuJoCo's velocities: the CPU world steps MuJoCo directly
            self._solver.mj_data.qvel[-6:-3] = (0.0, 0.0, 500.0)  # the object's free joint (the last): linear, m/s

    monkeypatch.setattr(planner._Checks, "clear", crashing_clear)
    monkeypatch.setattr(world.World, "reset", exploding_reset)
    summary = run_exec_sim(reference, tmp_path / "faulty", n=3, shard_size=3)
    res = read_exec_results(tmp_path / "faulty")
    assert summary["candidates"] == 3 and json.loads((tmp_path / "faulty" / "exec.json").read_text())["complete"]
    assert summary["failures"]["physics_error"] == 2
    assert res["failure"][crashed] == "physics_error" and not res["plan"][crashed]
    assert res["error"][crashed] == "RuntimeError: injected: the collision check crashed"
    assert res["failure"][blown] == "physics_error" and res["plan"][blown] and res["error"][blown] is None
    traj = pq.read_table(tmp_path / "faulty" / "trajectories").to_pydict()
    ref = pq.read_table(tmp_path / "clean" / "trajectories").to_pydict()
    rows = {cid: len(q) for cid, q in zip(traj["candidate_id"], traj["q"], strict=True)}
    ref_rows = {cid: len(q) for cid, q in zip(ref["candidate_id"], ref["q"], strict=True)}
    cid = int(res["candidate_id"][blown])
    assert rows[cid] < ref_rows[cid], "the blown-up rollout was not cut short"
    (other,) = set(range(3)) - {crashed, blown}
    for k in res:
        if k not in _TIMING:
            a, b = res[k][other], clean[k][other]
            assert a == b or (isinstance(a, float) and np.isnan(a) and np.isnan(b)), (k, a, b)
