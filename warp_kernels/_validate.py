"""Input checks shared by the launchers: one-line errors that name what is wrong and what is allowed."""

import numpy as np
import warp as wp

__all__ = ["InputError", "as_batch_array", "cached_copy", "resolve_device"]


class InputError(ValueError):
    """A kernel input has the wrong shape, dtype or value (NaN, non-unit quaternion, ...)."""


def resolve_device(device) -> wp.Device:
    """Return the Warp device for `device` (None = Warp's default), or raise `InputError` naming the known ones."""
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError, KeyError):
        known = ", ".join(str(d) for d in wp.get_devices())
        raise InputError(f"unknown device {device!r}; available: {known}") from None


def cached_copy(obj, device, build):
    """`obj` itself if it lives on `device`, else its copy there, built once by `build(device)` and cached in `obj._copies`."""
    device = obj.device if device is None else resolve_device(device)
    if device == obj.device:
        return obj
    if device.alias not in obj._copies:
        obj._copies[device.alias] = build(device)
    return obj._copies[device.alias]


def as_batch_array(name: str, value, width: int, device, *, finite: bool = True) -> wp.array:
    """Check a (batch, width) array of floats and return it as a contiguous float32 `wp.array2d` on `device`.

    Accepts numpy arrays, sequences and `wp.array`s; a 1-D input of length `width` is a batch of one.
    Raises `InputError` for a wrong shape, a non-float dtype or (with `finite`) NaN/inf values.
    """
    if isinstance(value, wp.array):
        if value.dtype != wp.float32 or value.ndim != 2 or value.shape[1] != width:
            raise InputError(
                f"{name} must be a float32 wp.array2d with shape (batch, {width}), "
                f"got {wp.types.type_repr(value.dtype)} with shape {tuple(value.shape)}"
            )
        if finite and not np.isfinite(value.numpy()).all():
            raise InputError(f"{name} contains NaN or inf; all values must be finite")
        return value if value.device == device else value.to(device)
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu":
        raise InputError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.ndim == 1 and arr.shape[0] == width:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width:
        raise InputError(f"{name} must have shape (batch, {width}), got {arr.shape}")
    if arr.shape[0] == 0:
        raise InputError(f"{name} is empty; the batch needs at least one row")
    if finite and not np.isfinite(arr).all():
        raise InputError(f"{name} contains NaN or inf; all values must be finite")
    return wp.array(np.ascontiguousarray(arr, dtype=np.float32), dtype=wp.float32, device=device)
