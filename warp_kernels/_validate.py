"""The one validation layer of the launchers: named tolerances and checks that raise one-line `InputError`s.

Every message has the form ``"NAME must ALLOWED, got VALUE"`` (`_fail`), for example
``"q must have shape (batch, 7), got (3, 2)"``,
``"T_W_O must have unit quaternions [qx, qy, qz, qw] (norm within ±0.001), got norm 1.021000 at [4]"`` or
``"device must be one of cpu, cuda:0, got 'cuda:9' (not available)"``: one line that names the input,
what it may be and what it was (a bad entry's index follows its value: ``"got nan at [1, 3]"``). `wgp.fields` (wgp's config fields) writes its `ConfigError`s in the
same grammar; every other message of `warp_kernels` follows it too.

Error types: `warp_kernels` raises only its own `InputError`, for data and arguments given to a
function (arrays, poses, devices, links, `IKConfig` options: it cannot import wgp, and so never
raises wgp's `ConfigError`); `wgp.errors.InputError` subclasses it.

Host inputs (numpy arrays, sequences) are checked fully here. `wp.array` inputs are checked for
dtype, shape and device only, from their metadata, so a launcher never copies them to the host or
syncs. Their values (NaN, inf, non-unit quaternions) are checked only while `value_checks(True)` is
on, by a kernel that counts bad entries into one flag.
"""

import contextlib

import numpy as np
import warp as wp

__all__ = [
    "UNIT_QUAT_TOL",
    "InputError",
    "check_array",
    "check_batch",
    "check_int_array",
    "check_output",
    "check_poses",
    "check_scalar",
    "check_vec3",
    "cached_copy",
    "resolve_device",
    "value_checks",
]

UNIT_QUAT_TOL = 1.0e-3  # allowed |‖quat‖ - 1| of every input quaternion (poses, joint origins, tool offsets)


class InputError(ValueError):
    """A kernel input has the wrong shape, dtype, device or value (NaN, non-unit quaternion, ...)."""


def _fail(name: str, allowed: str, got: str) -> InputError:
    """The one message grammar: ``"{name} must {allowed}, got {got}"``, e.g. ``_fail("q", "have shape (batch, 7)", "(3, 2)")``."""
    return InputError(f"{name} must {allowed}, got {got}")


_value_checks = False


@contextlib.contextmanager
def value_checks(enabled: bool = True):
    """Check the values of `wp.array` inputs too (one small kernel and one flag read per array: a sync on CUDA).

    Off by default, so launchers stay free of host round trips and can be captured in CUDA graphs.
    """
    global _value_checks
    previous, _value_checks = _value_checks, bool(enabled)
    try:
        yield
    finally:
        _value_checks = previous


def resolve_device(device) -> wp.Device:
    """The Warp device for `device` (None = Warp's default), or an `InputError` naming the known ones."""
    known = ", ".join(str(d) for d in wp.get_devices())
    if isinstance(device, str) and device.startswith("cuda") and not wp.is_cuda_available():
        # asking Warp for a CUDA device without a driver prints driver errors before it fails
        raise _fail("device", f"be one of {known}", f"{device!r} (no CUDA driver)")
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError, KeyError):
        raise _fail("device", f"be one of {known}", f"{device!r} (not available)") from None


def cached_copy(obj, device, build):
    """`obj` itself if it lives on `device`, else its copy there, built once by `build(device)` and cached in `obj._copies`."""
    device = obj.device if device is None else resolve_device(device)
    if device == obj.device:
        return obj
    if device.alias not in obj._copies:
        obj._copies[device.alias] = build(device)
    return obj._copies[device.alias]


# ------------------------------------------------------------------------------------------ value flag kernels


@wp.kernel
def _count_nonfinite(a: wp.array[float], flag: wp.array[wp.int32]):
    i = wp.tid()
    if not wp.isfinite(a[i]):
        wp.atomic_add(flag, 0, 1)


@wp.kernel
def _count_below(a: wp.array[float], lo: float, flag: wp.array[wp.int32]):
    i = wp.tid()
    if a[i] < lo:
        wp.atomic_add(flag, 0, 1)


@wp.kernel
def _count_bad_poses(a: wp.array[wp.transform], tol: float, flag: wp.array[wp.int32]):
    i = wp.tid()
    X = a[i]
    p = wp.transform_get_translation(X)
    r = wp.transform_get_rotation(X)
    ok = wp.isfinite(p) and wp.isfinite(r)
    if ok:
        ok = wp.abs(wp.length(r) - 1.0) <= tol
    if not ok:
        wp.atomic_add(flag, 0, 1)


def _device_values_ok(kernel, flat: wp.array, *extra) -> bool:
    flag = wp.zeros(1, dtype=wp.int32, device=flat.device)
    wp.launch(kernel, dim=flat.shape[0], inputs=[flat, *extra, flag], device=flat.device)
    return int(flag.numpy()[0]) == 0


def _flat(a: wp.array) -> wp.array:
    """A 1-D contiguous float32 view (or copy, for strided views) of a float `wp.array`, on its device."""
    if not a.is_contiguous:
        a = wp.clone(a)
    return wp.array(ptr=a.ptr, dtype=wp.float32, shape=(a.size * wp.types.type_size(a.dtype),), device=a.device)


# ------------------------------------------------------------------------------------------------ checks


def _first(arr: np.ndarray, bad: np.ndarray) -> str:
    """The first flagged entry of `arr`, e.g. ``"nan at [1, 3]"``."""
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    v = arr[idx]
    return f"{v:g} at [{', '.join(map(str, idx))}]" if arr.dtype.kind == "f" else f"{v} at [{', '.join(map(str, idx))}]"


def _shape_text(shape) -> str:
    return "(" + ", ".join("batch" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def _shape_ok(shape, expected) -> bool:
    return len(shape) == len(expected) and all(e is None or isinstance(e, str) or s == e for s, e in zip(shape, expected))


def _type_text(t) -> str:
    return "bool" if t is wp.bool else wp.types.type_repr(t)  # type_repr spells wp.bool as its module path


def _a(t) -> str:
    """``"a float32"`` / ``"an int32"``: the dtype `t`'s name with its article."""
    text = _type_text(t)
    return f"{'an' if text[0] in 'aeiou' else 'a'} {text}"


def _device_array(name: str, value: wp.array, shape: tuple, dtype, device) -> wp.array:
    """`value` on `device` after checking its dtype and shape from its metadata (no host copy)."""
    if value.dtype != dtype or not _shape_ok(value.shape, shape):
        raise _fail(name, f"be {_a(dtype)} wp.array of shape {_shape_text(shape)}",
                    f"{_a(value.dtype)} wp.array of shape {tuple(value.shape)}")
    return value if value.device == device else value.to(device)


def _broadcast(arr: np.ndarray, shape: tuple) -> np.ndarray:
    """`arr` broadcast to `shape` (a None or named axis takes arr's leading length, or 1), or `arr` unchanged if it does not."""
    if _shape_ok(arr.shape, shape):
        return arr
    target = tuple(s if not (s is None or isinstance(s, str)) else (arr.shape[0] if arr.ndim == len(shape) else 1) for s in shape)
    try:
        return np.broadcast_to(arr, target)
    except ValueError:
        return arr


def check_array(name: str, value, shape: tuple, device, *, dtype=wp.float32, finite: bool = True, broadcast: bool = False,
                lo: float | None = None) -> wp.array:
    """Check a float array of `shape` (None or an axis name = any length) and return it as a contiguous `wp.array` on `device`.

    `dtype` is a float scalar or vector/transform type whose components fill the trailing axes of a
    host input (e.g. `wp.transform`: host shape (n, 7) for `shape` (n,)). A host input may broadcast to
    `shape` when `broadcast`. A `wp.array` must already have `dtype` and `shape` and is moved only if it
    lives on another device. `lo`: every value must be >= lo.
    """
    device = resolve_device(device)
    width = 0 if wp.types.type_is_scalar(dtype) else wp.types.type_size(dtype)
    if isinstance(value, wp.array):
        value = _device_array(name, value, shape, dtype, device)
        if finite and _value_checks and not _device_values_ok(_count_nonfinite, _flat(value)):
            raise _fail(name, "hold finite values", "NaN or inf")
        if lo is not None and _value_checks and not _device_values_ok(_count_below, _flat(value), float(lo)):
            raise _fail(name, f"hold values >= {lo:g}", f"a value below {lo:g}")
        return value
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiub":
        raise _fail(name, "hold real numbers", f"dtype {arr.dtype}")
    host_shape = tuple(shape) + ((width,) if width else ())
    if broadcast:
        arr = _broadcast(arr, host_shape)
    if not _shape_ok(arr.shape, host_shape):
        raise _fail(name, f"have shape {_shape_text(host_shape)}", str(arr.shape))
    if arr.size == 0:
        raise _fail(name, "have at least one row", f"shape {arr.shape}")
    if finite and not np.isfinite(arr).all():
        raise _fail(name, "hold finite values", _first(arr, ~np.isfinite(arr)))
    if lo is not None and np.any(arr < lo):
        raise _fail(name, f"hold values >= {lo:g}", _first(arr, arr < lo))
    return wp.array(np.ascontiguousarray(arr, dtype=np.float32), dtype=dtype, device=device)


def check_batch(name: str, value, width: int, device, *, finite: bool = True) -> wp.array:
    """Check a (batch, width) float array and return it as a `wp.array2d[float]`; a 1-D host input of length `width` is a batch of one."""
    if not isinstance(value, wp.array):
        value = np.asarray(value)
        if value.ndim == 1 and value.shape[0] == width:
            value = value[None, :]
    return check_array(name, value, (None, width), device, finite=finite)


def check_poses(name: str, value, n: int | None | tuple, device) -> wp.array:
    """Check poses [x, y, z, qx, qy, qz, qw] (m) with unit quaternions and return a (n,) `wp.array[wp.transform]`.

    A host input is (n, 7), or (7,) for one pose used n times; `n` None takes the batch from the input.
    `n` may also be a shape tuple as in `check_array`, e.g. (None, "samples"): host input (batch, samples, 7).
    """
    shape = n if isinstance(n, tuple) else (n,)
    if isinstance(value, wp.array):
        poses = check_array(name, value, shape, device, dtype=wp.transform, finite=False)
        flat = (poses if poses.is_contiguous else wp.clone(poses)).flatten() if _value_checks else None
        if flat is not None and not _device_values_ok(_count_bad_poses, flat, UNIT_QUAT_TOL):
            raise _fail(name, f"hold finite poses with unit quaternions (norm within ±{UNIT_QUAT_TOL:g})",
                        "NaN, inf or a non-unit quaternion")
        return poses
    arr = np.asarray(value, dtype=np.float64) if np.asarray(value).dtype.kind in "fiu" else np.asarray(value)
    if len(shape) == 1 and arr.shape == (7,):
        arr = np.broadcast_to(arr, (1 if n is None else n, 7))
    poses = check_array(name, arr, shape, device, dtype=wp.transform)
    norms = np.linalg.norm(arr[..., 3:], axis=-1)
    bad = np.argwhere(np.abs(norms - 1.0) > UNIT_QUAT_TOL)
    if bad.size:
        idx = tuple(int(i) for i in bad[0])
        raise _fail(name, f"have unit quaternions [qx, qy, qz, qw] (norm within ±{UNIT_QUAT_TOL:g})",
                    f"norm {norms[idx]:.6f} at [{', '.join(map(str, idx))}]")
    return poses


def check_int_array(name: str, value, shape: tuple, device, *, allowed: dict | None = None, broadcast: bool = True) -> wp.array:
    """Check an int32 array of `shape` (host inputs may broadcast) whose values are keys of `allowed` ({value: meaning})."""
    device = resolve_device(device)
    text = ", ".join(f"{k} ({v})" for k, v in allowed.items()) if allowed else ""
    if isinstance(value, wp.array):
        return _device_array(name, value, shape, wp.int32, device)
    arr = np.asarray(value)
    if arr.dtype.kind == "b":
        arr = arr.astype(np.int32)
    if arr.dtype.kind not in "iu":
        raise _fail(name, f"hold only {text}" if text else "hold integers", f"dtype {arr.dtype}")
    if broadcast:
        arr = _broadcast(arr, shape)
    if not _shape_ok(arr.shape, shape):
        raise _fail(name, f"have shape {_shape_text(shape)}", str(arr.shape))
    if allowed is not None and arr.size and not np.isin(arr, list(allowed)).all():
        raise _fail(name, f"hold only {text}", _first(arr, ~np.isin(arr, list(allowed))))
    return wp.array(np.ascontiguousarray(arr, dtype=np.int32), dtype=wp.int32, device=device)


def check_output(arr, name: str, shape: tuple, dtype, device, *, requires_grad: bool = False) -> wp.array:
    """A new output array, or the caller's after checking its shape, dtype and device."""
    if arr is None:
        return wp.empty(shape, dtype=dtype, device=device, requires_grad=requires_grad)
    if not isinstance(arr, wp.array) or tuple(arr.shape) != tuple(shape) or arr.dtype != dtype or arr.device != device:
        got = (f"{_a(arr.dtype)} wp.array of shape {tuple(arr.shape)} on {arr.device}" if isinstance(arr, wp.array)
               else type(arr).__name__)
        raise _fail(name, f"be {_a(dtype)} wp.array of shape {tuple(shape)} on {device}", got)
    return arr


def check_scalar(name: str, value, *, lo: float | None = None, hi: float | None = None, lo_open: bool = False, unit: str = "") -> float:
    """A finite float within [lo, hi] ((lo, hi] with `lo_open`)."""
    unit = f" {unit}" if unit else ""
    bounds = f"{'(' if lo_open else '['}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise _fail(name, f"be a finite number in {bounds}{unit}", repr(value)) from None
    if not np.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi):
        raise _fail(name, f"be a finite number in {bounds}{unit}", repr(value))
    return v


def check_vec3(name: str, value, *, unit: str = "m") -> np.ndarray:
    """Three finite numbers, as a float32 (3,) array."""
    arr = np.asarray(value, dtype=np.float64).reshape(-1) if np.asarray(value).dtype.kind in "fiu" else None
    if arr is None or arr.shape != (3,) or not np.isfinite(arr).all():
        raise _fail(name, f"be 3 finite numbers ({unit})", str(np.asarray(value).tolist()))
    return arr.astype(np.float32)
