"""The one exception hierarchy of wgp. The CLI turns any `WgpError` into a one-line message and exit 2.

One rule picks the type of a bad value:

- `ConfigError`: a setting, i.e. a field of one of wgp's frozen configs (`RunConfig` and its sections,
  `TrainConfig`, `SimConfig`, ...) or of a TOML file that fills one; checked by `wgp.fields`.
- `InputError`: data or an argument given to a function or command: arrays, poses, devices, paths,
  options of a single call. `warp_kernels` has only its own `InputError` (it cannot import wgp);
  wgp's `InputError` subclasses it, so `except warp_kernels.InputError` catches both.

`warp_kernels.ik.IKConfig` is a launcher argument, so a bad option raises the kernel-level
`InputError`. wgp never passes it a value the user chose unchecked: every `[labels]` field it is
built from (`ik_pos_tol`, `ik_rot_tol`, `ik_max_iters`, `ik_track_iters`, `ik_seeds`, `chain_seeds`, `ik_rng_seed`,
`max_joint_jump`) is range-checked by `wgp.context.LabelConfig` first, as a `ConfigError`, within
the ranges IKConfig accepts.

Every one-line message reads ``"NAME must ALLOWED, got VALUE"`` (`wgp.fields`,
`warp_kernels._validate`), e.g. ``"q must have shape (batch, 7), got (3, 2)"``.
"""

from warp_kernels import InputError as KernelInputError

__all__ = ["WgpError", "ConfigError", "InputError", "ModelError", "DatasetError"]


class WgpError(Exception):
    """Base class of every error wgp raises on purpose."""


class ConfigError(WgpError, ValueError):
    """A setting (a config or TOML field) is outside what it allows."""


class InputError(WgpError, KernelInputError):
    """Data or an argument (array, pose, device, path) has the wrong shape, dtype or value (NaN, non-unit quaternion, ...)."""


class ModelError(WgpError):
    """A robot model file is missing or does not contain what was asked for."""


class DatasetError(WgpError):
    """A dataset directory is missing, corrupt or would be overwritten."""
