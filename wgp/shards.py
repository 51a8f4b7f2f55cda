"""Run shards of a resumable job in the calling process or a pool of processes (`wgp label`, `wgp exec-sim`).

A job is a list of shard indices, a worker `setup(*setup_args) -> state` run once per process, and a
task `task(state, *task_args(i)) -> result` per shard. Both must be module-level functions (the pool
uses `spawn`). Each worker's Warp kernels get cores // workers CPU threads, so the processes do not
oversubscribe the cores. Results reach `on_result` in the calling process as shards finish; that is
where the caller records them (its manifest), so a killed job resumes from the shards it recorded.

`backend="ray"` runs the same shards on `workers` Ray actors instead (the `ray` extra): each actor runs
`setup` once and pins its kernel threads the same way; a shard whose actor dies is retried on the
restarted actor. `address="auto"` joins a running cluster or starts a local one bound to 127.0.0.1
(shut down at the end); the tasks write their shards themselves, so every node must see the output
directory (one machine, or a shared filesystem).
"""

import multiprocessing
import os
import socket
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Callable

from warp_kernels import cpu_thread_count

from .dataset import file_sha256
from .errors import ConfigError, WgpError

__all__ = ["BACKENDS", "check_backend", "map_shards", "verified_shards"]

BACKENDS = ("local", "ray")
_RAY_RETRIES = 3  # restarts of a dead actor, and retries of the shards it held

_STATE: dict = {}


def _init(setup: Callable, setup_args: tuple, threads: int) -> None:
    import warp as wp

    wp.config.log_level = wp.LOG_ERROR  # no Warp banner or CUDA-driver warning from every worker process
    os.environ["WARP_KERNELS_THREADS"] = str(threads)
    _STATE["state"] = setup(*setup_args)


def _run(task: Callable, args: tuple):
    return task(_STATE["state"], *args)


def check_backend(backend: str) -> str:
    """`backend` if it is one of `BACKENDS`, else a ConfigError."""
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    return backend


def map_shards(todo: list[int], task_args: Callable[[int], tuple], *, setup: Callable, setup_args: tuple,
               task: Callable, workers: int, on_result: Callable, what: str, backend: str = "local",
               address: str = "auto") -> None:
    """Run `task` on every shard of `todo`, calling `on_result(result)` in this process as each finishes.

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
    if backend == "ray":
        _map_ray(todo, task_args, setup=setup, setup_args=setup_args, task=task, workers=workers,
                 on_result=on_result, what=what, address=address)
        return
    if workers == 1:
        state = setup(*setup_args)
        for i in todo:
            on_result(task(state, *task_args(i)))
        return
    pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init, initargs=(setup, setup_args, max(1, cpu_thread_count() // workers)))
    try:
        queue, running = list(todo), set()
        while queue or running:
            while queue and len(running) < 2 * workers:
                running.add(pool.submit(_run, task, task_args(queue.pop(0))))
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                on_result(fut.result())
    except BrokenProcessPool:
        raise WgpError(f"a {what} worker process died; rerun the same command to resume") from None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


class _ShardWorker:
    """A Ray actor (wrapped by `ray.remote` in `_map_ray`): the per-process state of one worker."""

    def __init__(self, setup: Callable, setup_args: tuple, threads: int):
        try:
            _init(setup, setup_args, threads)
            self.error = None
        except Exception as e:  # raised on the first shard, like a setup error with workers = 1
            self.error = e

    def run(self, task: Callable, args: tuple):
        if self.error is not None:
            raise self.error
        return _run(task, args)


def _ray_connect(ray, address: str, workers: int) -> bool:
    """Connect to the cluster at `address`, or start a local one; True when this call started it."""
    if ray.is_initialized():  # the caller's own ray.init()
        return False
    quiet = {"logging_level": "warning"}
    if address == "auto":
        try:
            ray.init(address="auto", **quiet)
            return False
        except ConnectionError:
            pass
        from ray._private import ray_constants

        # Ray binds every port to its node IP, and turns 127.0.0.1 into the machine's address unless
        # multi-node clusters are off (its Windows / macOS default): so they are, while this node starts.
        multi_node, ray_constants.ENABLE_RAY_CLUSTER = getattr(ray_constants, "ENABLE_RAY_CLUSTER", True), False
        try:
            ray.init(num_cpus=max(workers, cpu_thread_count()), include_dashboard=False, dashboard_host="127.0.0.1",
                     _node_ip_address="127.0.0.1", **quiet)
        finally:
            ray_constants.ENABLE_RAY_CLUSTER = multi_node
        return True
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:  # Ray itself retries an unreachable address for minutes
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=10).close()
    except (OSError, ValueError) as e:
        raise ConfigError(f"cannot reach the Ray cluster at address {address!r} (host:port or auto): {e}") from None
    try:
        ray.init(address=address, **quiet)
    except ConnectionError as e:
        raise ConfigError(f"cannot join the Ray cluster at {address!r}: {e}") from None
    return False


def _ray_threads(ray, workers: int) -> int:
    """Kernel threads (and CPUs reserved) per actor: the cluster's CPUs // workers, at most one node's CPUs."""
    total = int(ray.cluster_resources().get("CPU", 0))
    if total < workers:
        raise ConfigError(f"workers must be at most the Ray cluster's {total} CPUs, got {workers}")
    node = max(int(n["Resources"].get("CPU", 0)) for n in ray.nodes() if n.get("Alive"))
    return max(1, min(total // workers, node))


def _map_ray(todo: list[int], task_args: Callable[[int], tuple], *, setup: Callable, setup_args: tuple,
             task: Callable, workers: int, on_result: Callable, what: str, address: str) -> None:
    """`map_shards` on `workers` Ray actors: two shards in flight per actor, results in completion order."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--backend ray needs the ray extra: pip install -e '.[ray]'") from None
    from ray.exceptions import RayActorError, RayTaskError

    started = _ray_connect(ray, address, workers)
    actors = []
    try:
        threads = _ray_threads(ray, workers)
        cls = ray.remote(num_cpus=threads, max_restarts=_RAY_RETRIES, max_task_retries=_RAY_RETRIES)(_ShardWorker)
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
                raise WgpError(f"a {what} worker process died {_RAY_RETRIES + 1} times; rerun the same command "
                               f"to resume") from None
            if queue:
                running[actors[k].run.remote(task, task_args(queue.pop(0)))] = k
            on_result(result)
    finally:
        for actor in actors:
            ray.kill(actor, no_restart=True)
        if started:
            ray.shutdown()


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
