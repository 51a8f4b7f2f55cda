"""Quiet Warp start-up for every wgp process (the CLI, pool workers, Ray actors).

Warp prints a banner at init, and its native library writes "Warp CUDA warning: Could not find or
load the NVIDIA CUDA driver" straight to file descriptor 2 on a machine without CUDA, whatever
`wp.config.log_level` says. `init_warp` initialises Warp once with the banner off and fd 2 caught,
and passes on everything else it caught.
"""

import os
import sys
import tempfile

__all__ = ["init_warp", "kernel_cache_is_cold"]

_NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"
_done = False


def init_warp() -> None:
    """Initialise Warp (idempotent) without the start-up banner or the no-CUDA-driver line."""
    global _done
    if _done:
        return
    import warp as wp

    wp.config.log_level = wp.LOG_ERROR
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as caught:
        os.dup2(caught.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        caught.seek(0)
        text = caught.read().decode(errors="replace")
    sys.stderr.write("".join(line for line in text.splitlines(keepends=True) if _NO_DRIVER not in line))
    _done = True


def kernel_cache_is_cold() -> bool:
    """True where Warp's kernel cache holds none of `warp_kernels`' sweep kernels: the next labelling run compiles
    them and the IK kernels (about 15 s on 2 cores) before its first shard."""
    import warp as wp

    init_warp()
    cache = wp.config.kernel_cache_dir
    return not cache or not any(p.name.startswith("wp_warp_kernels.sweep") for p in _entries(cache))


def _entries(folder: str):
    from pathlib import Path

    try:
        return list(Path(folder).iterdir())
    except OSError:
        return []
