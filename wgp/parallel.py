"""Run shards of a resumable job in the calling process or a pool of processes (`wgp label`, `wgp exec-sim`).

A job is a list of shard indices, a worker `setup(*setup_args) -> state` run once per process, and a
task `task(state, *task_args(i)) -> result` per shard. Both must be module-level functions (the pool
uses `spawn`). Each worker's Warp kernels get cores // workers CPU threads, so the processes do not
oversubscribe the cores. Results reach `on_result` in the calling process as shards finish; that is
where the caller records them (its manifest), so a killed job resumes from the shards it recorded.
A worker ends with its driver (`_die_with_parent`): killing the driver, even with SIGKILL, leaves no
process behind and no shard written after it. A worker process that dies (killed, out of memory, a crash in native code) takes its pool down: the
shards that were in flight are run again on a new pool, each at most `RETRIES` times. An error that
`setup` or `task` raises is raised in the calling process, as with workers = 1.

`backend="ray"` runs the same shards on `workers` Ray actors instead (the `ray` extra): each actor runs
`setup` once and pins its kernel threads the same way; a shard whose actor dies is retried on the
restarted actor (`RETRIES` times). `address="auto"` joins a running cluster (one that answers) or
starts a local one bound to 127.0.0.1 (shut down at the end); the tasks write their shards themselves,
so every node must see the output directory (one machine, or a shared filesystem). A local cluster lives in a
private temp folder (`RAY_TEMP_PREFIX`, mode 0700, removed with its processes at the end); where its driver
was killed instead, the next local start ends its processes and removes the folder (`reap_ray_leftovers`).
"""

import ctypes
import math
import multiprocessing
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

from warp_kernels import cpu_thread_count

from ._warp import init_warp
from .errors import ConfigError, WgpError

__all__ = ["BACKENDS", "CHECKPOINT_SECONDS", "RETRIES", "RAY_TEMP_PREFIX", "check_backend", "map_shards", "ray_session",
           "reap_ray_leftovers"]

BACKENDS = ("local", "ray")
CHECKPOINT_SECONDS = 1.0
"""Least time between two `save()`s of `map_shards` (s)."""
RETRIES = 3
"""Reruns of a shard whose worker process died (local: on a new pool; Ray: on the restarted actor)."""

_STATE: dict = {}
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_PARENT_POLL_S = 0.5


def _die_with_parent() -> None:
    """End this process as soon as the process that started it dies, whatever the signal, so that no worker
    writes a shard for a driver that is gone: the kernel's parent-death signal where there is one (Linux),
    and a watcher thread that checks the parent every `_PARENT_POLL_S` everywhere."""
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)

    def watch():
        while os.getppid() == parent:
            time.sleep(_PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="wgp-parent-watch", daemon=True).start()


def _init(setup: Callable, setup_args: tuple, threads: int) -> None:
    """A worker process's start: its state, or the error `setup` raised (raised again by each `_run`)."""
    _die_with_parent()
    init_warp()  # no Warp banner or CUDA-driver warning from every worker process
    os.environ["WARP_KERNELS_THREADS"] = str(threads)
    try:
        _STATE["state"], _STATE["error"] = setup(*setup_args), None
    except Exception as e:  # noqa: BLE001 - reported with the first shard, like a setup error with workers = 1
        _STATE["error"] = e


def _run(task: Callable, args: tuple):
    if _STATE["error"] is not None:
        raise _STATE["error"]
    return task(_STATE["state"], *args)


def _died(what: str) -> WgpError:
    return WgpError(f"a {what} worker process died {RETRIES + 1} times running the same shard; rerun the same "
                    f"command to resume")


def check_backend(backend: str) -> str:
    """`backend` if it is one of `BACKENDS`, else a ConfigError."""
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    return backend


class _Checkpoints:
    """`on_result` for every result, and `save()` (the caller's manifest write) at most once per
    `CHECKPOINT_SECONDS` after results (the first at once), plus once by `flush()` if results are unsaved."""

    def __init__(self, on_result: Callable, save: Callable[[], None]):
        self.on_result, self.save, self.last, self.unsaved = on_result, save, -math.inf, False

    def __call__(self, result) -> None:
        self.on_result(result)
        self.unsaved = True
        if time.monotonic() - self.last >= CHECKPOINT_SECONDS:
            self.flush()

    def flush(self) -> None:
        if self.unsaved:
            self.unsaved, self.last = False, time.monotonic()
            self.save()


def map_shards(todo: list[int], task_args: Callable[[int], tuple], *, setup: Callable, setup_args: tuple,
               task: Callable, workers: int, on_result: Callable, what: str, save: Callable[[], None] | None = None,
               backend: str = "local", address: str = "auto") -> None:
    """Run `task` on every shard of `todo`, calling `on_result(result)` in this process as each finishes.

    `save()` records the results so far (the caller's manifest): after a result at most once per
    `CHECKPOINT_SECONDS`, and at the end, also when the run fails; so the driver's cost per shard does
    not grow with the run, and a killed run loses at most the last seconds' shards (a resume reruns
    them, with the same bytes).

    Args:
        todo: shard indices, in submission order.
        task_args: shard index -> the task's arguments after the state (built in this process, picklable).
        setup, setup_args: the per-process state.
        workers: processes; 1 runs in the calling process.
        what: the job's name for the error when a worker process dies ("label", "exec-sim").
        backend: "local" (this machine's processes) or "ray" (Ray actors).
        address: the Ray cluster (backend "ray"): "auto" joins a running one or starts a local one.
    """
    check_backend(backend)
    if not todo:
        return
    on_result = _Checkpoints(on_result, save or (lambda: None))
    try:
        _dispatch(todo, task_args, setup=setup, setup_args=setup_args, task=task, workers=workers,
                  on_result=on_result, what=what, backend=backend, address=address)
    finally:
        on_result.flush()


def _dispatch(todo: list[int], task_args: Callable[[int], tuple], *, setup: Callable, setup_args: tuple,
              task: Callable, workers: int, on_result: Callable, what: str, backend: str, address: str) -> None:
    """`map_shards` on the backend, without the checkpoints."""
    if backend == "ray":
        _map_ray(todo, task_args, setup=setup, setup_args=setup_args, task=task, workers=workers,
                 on_result=on_result, what=what, address=address)
        return
    if workers == 1:
        state = setup(*setup_args)
        for i in todo:
            on_result(task(state, *task_args(i)))
        return
    _map_local(todo, task_args, setup=setup, setup_args=setup_args, task=task, workers=workers, on_result=on_result,
               what=what)


def _map_local(todo: list[int], task_args: Callable[[int], tuple], *, setup: Callable, setup_args: tuple,
               task: Callable, workers: int, on_result: Callable, what: str) -> None:
    """`map_shards` on a spawn pool of `workers` processes, two shards in flight per process. Where a worker
    dies, the pool breaks: its finished shards are recorded, the others rerun on a new pool (`RETRIES`)."""
    threads = max(1, cpu_thread_count() // workers)
    queue, reruns = list(todo), dict.fromkeys(todo, 0)
    while queue:
        pool = ProcessPoolExecutor(max_workers=min(workers, len(queue)), mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init, initargs=(setup, setup_args, threads))
        running: dict = {}  # future -> shard
        try:
            while queue or running:
                while queue and len(running) < 2 * workers:
                    fut = pool.submit(_run, task, task_args(queue[0]))  # raises BrokenProcessPool once broken
                    running[fut] = queue.pop(0)
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    if isinstance(fut.exception(), BrokenProcessPool):
                        raise fut.exception()
                    on_result(fut.result())  # raises the task's own error
                    del running[fut]
        except BrokenProcessPool:
            pool.shutdown(wait=True, cancel_futures=True)
            lost = []
            for fut, i in running.items():  # all done now: finished before the break, or lost with it
                if not fut.cancelled() and fut.exception() is None:
                    on_result(fut.result())
                else:
                    lost.append(i)
            for i in lost:
                reruns[i] += 1
                if reruns[i] > RETRIES:
                    raise _died(what) from None
            queue = sorted(lost) + queue
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


class _ShardWorker:
    """A Ray actor (wrapped by `ray.remote` in `_map_ray`): the per-process state of one worker."""

    def __init__(self, setup: Callable, setup_args: tuple, threads: int):
        _init(setup, setup_args, threads)

    def run(self, task: Callable, args: tuple):
        return _run(task, args)


@contextmanager
def _loopback(on: bool):
    """Inside, Ray keeps 127.0.0.1 as this node's address where `on`: Ray binds every port to its node IP and
    turns 127.0.0.1 into the machine's address unless multi-node clusters are off (its Windows / macOS default)."""
    from ray._private import ray_constants

    multi_node = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = multi_node and not on
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = multi_node


def _host_port(address: str) -> tuple[str, int]:
    """(host, port) of "host:port" or "ray://host:port"; ValueError if there is no port."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    return host.strip("[]") or "127.0.0.1", int(port)


def _running_cluster() -> str | None:
    """The address `auto` finds (RAY_ADDRESS, the last `ray start`, a running GCS on this machine) if it answers."""
    from ray._private.services import get_ray_address_from_environment

    try:
        address = get_ray_address_from_environment("auto", None)
        socket.create_connection(_host_port(address), timeout=2).close()  # a stale record: Ray would retry for minutes
    except (ConnectionError, OSError, ValueError):
        return None
    return address


RAY_TEMP_PREFIX = "wgp-ray-"
"""Name prefix of the temp folder of a local Ray cluster started here (its `owner.pid` names the driver)."""
_RAY_OWNER = "owner.pid"


def _processes_under(folder: str) -> list[int]:
    """Pids of this user's other processes whose command line names `folder` or that hold a file in it (a Ray
    cluster's processes name its temp dir or log into it; its agents rename themselves "ray::...")."""
    found = []
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            if entry.stat().st_uid != os.getuid() or int(entry.name) == os.getpid():
                continue
            if folder.encode() in (entry / "cmdline").read_bytes() or any(
                    os.readlink(fd).startswith(folder + "/") for fd in (entry / "fd").iterdir()):
                found.append(int(entry.name))
        except (OSError, ValueError):
            continue
    return found


def _end_cluster(folder: str) -> None:
    """SIGKILL the processes of the local cluster living in `folder`, then remove the folder."""
    for pid in _processes_under(folder):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    shutil.rmtree(folder, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def reap_ray_leftovers() -> list[str]:
    """End the local Ray clusters started here whose driver is gone (killed): their processes and temp folders.
    Returns the folders removed."""
    reaped = []
    for folder in Path(tempfile.gettempdir()).glob(RAY_TEMP_PREFIX + "*"):
        try:
            if folder.stat().st_uid != os.getuid() or _alive(int((folder / _RAY_OWNER).read_text())):
                continue
        except (OSError, ValueError):
            continue
        _end_cluster(str(folder))
        reaped.append(str(folder))
    return reaped


def _ray_connect(ray, address: str, workers: int) -> str | None:
    """Connect to the cluster at `address`, or start a local one; the local cluster's temp folder when this call
    started it, else None."""
    if ray.is_initialized():  # the caller's own ray.init()
        return None
    quiet = {"logging_level": "warning"}
    if address == "auto":
        reap_ray_leftovers()  # first: a killed run's cluster must not be joined while it dies
        address = _running_cluster()
        if address is None:
            folder = tempfile.mkdtemp(prefix=RAY_TEMP_PREFIX)  # mode 0700: not the world-writable /tmp/ray
            (Path(folder) / _RAY_OWNER).write_text(str(os.getpid()))
            try:
                with _loopback(True):
                    ray.init(address="local", num_cpus=max(workers, cpu_thread_count()), include_dashboard=False,
                             dashboard_host="127.0.0.1", _node_ip_address="127.0.0.1", _temp_dir=folder,
                             **quiet)  # "local": not a stale record
            except BaseException:
                _end_cluster(folder)
                raise
            return folder
    try:  # Ray itself retries an unreachable address for minutes
        host, port = _host_port(address)
        socket.create_connection((host, port), timeout=10).close()
    except (OSError, ValueError) as e:
        raise ConfigError(f"cannot reach the Ray cluster at address {address!r} (host:port or auto): {e}") from None
    try:
        with _loopback(host in ("localhost", "::1") or host.startswith("127.")):  # a cluster started on 127.0.0.1
            ray.init(address=address, **quiet)
    except ConnectionError as e:
        raise ConfigError(f"cannot join the Ray cluster at {address!r}: {e}") from None
    return None


def _ray_threads(ray, workers: int) -> int:
    """Kernel threads (and CPUs reserved) per actor: the cluster's CPUs // workers, at most one node's CPUs."""
    total = int(ray.cluster_resources().get("CPU", 0))
    if total < workers:
        raise ConfigError(f"workers must be at most the Ray cluster's {total} CPUs, got {workers}")
    node = max(int(n["Resources"].get("CPU", 0)) for n in ray.nodes() if n.get("Alive"))
    return max(1, min(total // workers, node))


@contextmanager
def ray_session(address: str = "auto", workers: int = 1):
    """Ray, connected to the cluster at `address` for the block ("auto": a running one, else a local one bound to
    127.0.0.1 with at least `workers` CPUs, shut down after the block). Inside it, `map_shards(backend="ray")`
    uses this connection (a benchmark starts the cluster once for several runs)."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--backend ray needs the ray extra: pip install -e '.[ray]'") from None
    folder = _ray_connect(ray, address, workers)
    try:
        yield ray
    finally:
        if folder is not None:
            ray.shutdown()
            _end_cluster(folder)  # what shutdown leaves (agents that outlive it), and the folder


def _map_ray(todo: list[int], task_args: Callable[[int], tuple], *, setup: Callable, setup_args: tuple,
             task: Callable, workers: int, on_result: Callable, what: str, address: str) -> None:
    """`map_shards` on `workers` Ray actors: two shards in flight per actor, results in completion order."""
    with ray_session(address, workers) as ray:
        _run_actors(ray, todo, task_args, setup=setup, setup_args=setup_args, task=task, workers=workers,
                    on_result=on_result, what=what)


def _run_actors(ray, todo: list[int], task_args: Callable[[int], tuple], *, setup: Callable, setup_args: tuple,
                task: Callable, workers: int, on_result: Callable, what: str) -> None:
    from ray.exceptions import RayActorError, RayTaskError

    actors = []
    try:
        threads = _ray_threads(ray, workers)
        cls = ray.remote(num_cpus=threads, max_restarts=RETRIES, max_task_retries=RETRIES)(_ShardWorker)
        actors = [cls.remote(setup, setup_args, threads) for _ in range(min(workers, len(todo)))]
        queue, running = list(todo), {}
        for k, actor in enumerate(actors):
            for _ in range(2):
                if queue:
                    running[actor.run.remote(task, task_args(queue.pop(0)))] = k
        while running:
            (ref,), _ = ray.wait(list(running), num_returns=1)
            k = running.pop(ref)
            try:
                result = ray.get(ref)
            except RayTaskError as e:  # the task raised: the same exception as the local backend
                raise e.cause from None
            except RayActorError:
                raise _died(what) from None
            if queue:
                running[actors[k].run.remote(task, task_args(queue.pop(0)))] = k
            on_result(result)
    finally:
        for actor in actors:
            ray.kill(actor, no_restart=True)
