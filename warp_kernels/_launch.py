"""Launch a batch kernel over every CPU core: Warp runs one CPU launch on one thread and releases the GIL."""

import os
from concurrent.futures import ThreadPoolExecutor

import warp as wp

__all__ = ["launch_batched", "chain_kernels", "cpu_thread_count", "MIN_CHUNK_LIGHT", "MIN_CHUNK_HEAVY"]

MIN_CHUNK_LIGHT = 4096  # rows per thread for ~1 µs rows (FK, Jacobians): a split launch costs ~0.5 ms here
MIN_CHUNK_HEAVY = 32  # rows per thread for rows of ~10 µs and more (IK solves, paths, collision checks)
_pool: ThreadPoolExecutor | None = None
_launched: set = set()  # (kernel, device alias, param types) launched at least once
_chain_kernels: dict = {}  # module name -> what its builder returned


def cpu_thread_count() -> int:
    """Threads used for CPU launches: `WARP_KERNELS_THREADS` if set, else the cores this process may use."""
    env = os.environ.get("WARP_KERNELS_THREADS")
    if env:
        return max(1, int(env))
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def chain_kernels(kind: str, chain, build, *key):
    """What `build(module)` returns for this chain structure and `key`, built once and cached.

    The one per-chain kernel cache of FK, the Jacobian, `chain_functions` and the sweeps. `build`
    defines its `@wp.func`s and `@wp.kernel`s with the chain compiled in (`wp.static`) in `module`.
    Warp does not hash `wp.static` closure values, so each (kind, chain digest, key) gets its own
    module name; device copies of a chain share the digest and so the kernels.
    """
    module = "_".join([f"warp_kernels.{kind}", chain.digest, *(str(k) for k in key)])
    if module not in _chain_kernels:
        _chain_kernels[module] = build(module)
    return _chain_kernels[module]


def _executor(threads: int) -> ThreadPoolExecutor:
    global _pool
    if _pool is None or _pool._max_workers < threads:
        _pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="warp_kernels")
    return _pool


def launch_batched(kernel, batch: int, *, params: list, batched: list, extra_dim: tuple = (), device=None, threads=None,
                   min_chunk: int = MIN_CHUNK_LIGHT):
    """Launch `kernel` with dim `(batch, *extra_dim)` and arguments `params + batched`.

    `params` are passed as they are (chain data, scalars); every array in `batched` has the batch as its
    first axis. On the CPU the batch is cut into contiguous chunks, one launch per thread, each on views
    of the batched arrays, so the result is identical to one launch; on CUDA it is one launch.
    A chunk has at least `min_chunk` rows: below that the split costs more than it saves.
    """
    device = wp.get_device(device)
    threads = cpu_thread_count() if threads is None else threads
    chunks = min(threads, max(1, batch // min_chunk)) if device.is_cpu else 1
    if chunks <= 1:
        wp.launch(kernel, dim=(batch, *extra_dim), inputs=[*params, *batched], device=device)
        return
    bounds = [batch * k // chunks for k in range(chunks + 1)]

    def run(k):
        lo, hi = bounds[k], bounds[k + 1]
        wp.launch(kernel, dim=(hi - lo, *extra_dim), inputs=[*params, *[a[lo:hi] for a in batched]], device=device)

    first = 0
    key = (kernel, device.alias, tuple(type(p) for p in params))
    if key not in _launched:
        # A kernel's first launch (and a generic kernel's first launch with new struct types: a new
        # overload) compiles/loads its module and sets lazy state, which Warp does not guard against
        # concurrent launches: do it on this thread, then fan out.
        run(0)
        _launched.add(key)
        first = 1
    list(_executor(chunks).map(run, range(first, chunks)))
