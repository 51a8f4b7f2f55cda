"""Run shards of a resumable job in the calling process or a pool of processes (`wgp label`, `wgp exec-sim`).

A job is a list of shard indices, a worker `setup(*setup_args) -> state` run once per process, and a
task `task(state, *task_args(i)) -> result` per shard. Both must be module-level functions (the pool
uses `spawn`). Each worker's Warp kernels get cores // workers CPU threads, so the processes do not
oversubscribe the cores. Results reach `on_result` in the calling process as shards finish; that is
where the caller records them (its manifest), so a killed job resumes from the shards it recorded.
"""

import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Callable

from warp_kernels import cpu_thread_count

from .dataset import file_sha256
from .errors import WgpError

__all__ = ["map_shards", "verified_shards"]

_STATE: dict = {}


def _init(setup: Callable, setup_args: tuple, threads: int) -> None:
    import warp as wp

    wp.config.log_level = wp.LOG_ERROR  # no Warp banner or CUDA-driver warning from every worker process
    os.environ["WARP_KERNELS_THREADS"] = str(threads)
    _STATE["state"] = setup(*setup_args)


def _run(task: Callable, args: tuple):
    return task(_STATE["state"], *args)


def map_shards(todo: list[int], task_args: Callable[[int], tuple], *, setup: Callable, setup_args: tuple,
               task: Callable, workers: int, on_result: Callable, what: str) -> None:
    """Run `task` on every shard of `todo`, calling `on_result(result)` in this process as each finishes.

    Args:
        todo: shard indices, in submission order.
        task_args: shard index -> the task's arguments after the state (built in this process, picklable).
        setup, setup_args: the per-process state.
        workers: processes; 1 runs in the calling process.
        what: the job's name for the error when a worker process dies ("label", "exec-sim").
    """
    if not todo:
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
