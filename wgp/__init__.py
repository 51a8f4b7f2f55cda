"""wgp: grasp-dependent placement feasibility for a Franka Panda moving a cuboid between pedestals."""

from ._warp import init_warp, kernel_cache_is_cold
from .errors import WgpError
from .versions import __version__

__all__ = ["WgpError", "init_warp", "kernel_cache_is_cold", "rank", "Ranker", "__version__"]


def __getattr__(name: str):
    """`wgp.rank` and `wgp.Ranker` (`wgp.ranker`), imported on first use: torch loads only when asked for."""
    if name in ("rank", "Ranker"):
        from . import ranker

        return getattr(ranker, name)
    raise AttributeError(f"module 'wgp' has no attribute {name!r}")
