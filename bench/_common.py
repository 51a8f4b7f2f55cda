"""Shared benchmark helpers: machine info and median timing."""

import os
import platform
import statistics
import time
from importlib import metadata


def machine_info() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    versions = []
    for pkg in ("warp-lang", "torch", "pytorch-kinematics", "newton", "numpy"):
        try:
            versions.append(f"{pkg} {metadata.version(pkg)}")
        except metadata.PackageNotFoundError:
            pass
    return f"machine: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}; " + ", ".join(versions)


def median_time(fn, *, repeats: int = 7, warmup: int = 1) -> float:
    """Median wall time of `fn()` in seconds, after `warmup` untimed calls (compiles kernels, fills caches)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)
