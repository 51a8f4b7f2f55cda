"""The one exception hierarchy of wgp. The CLI turns any `WgpError` into a one-line message and exit 2."""

from warp_kernels import InputError as KernelInputError

__all__ = ["WgpError", "ConfigError", "InputError", "ModelError", "DatasetError"]


class WgpError(Exception):
    """Base class of every error wgp raises on purpose."""


class ConfigError(WgpError, ValueError):
    """A configuration field is out of its allowed range."""


class InputError(WgpError, KernelInputError):
    """An array or argument has the wrong shape, dtype or value (NaN, non-unit quaternion, ...)."""


class ModelError(WgpError):
    """A robot model file is missing or does not contain what was asked for."""


class DatasetError(WgpError):
    """A dataset directory is missing, corrupt or would be overwritten."""
