"""Installed package versions, recorded with every dataset and model run."""

from importlib import metadata

__version__ = "0.1.0"
"""wgp's version (`wgp.__version__`)."""


def package_versions(*dists: str) -> dict:
    """{"wgp": its version, dist: installed version or None, ...}."""
    out = {"wgp": __version__}
    for dist in dists:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out
