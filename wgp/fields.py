"""Checkers of config fields, shared by every config's `__post_init__`.

Each returns the field's normalised value (float, int, tuple, enum member) or raises `ConfigError`
with a one-line message in the grammar ``"NAME must ALLOWED, got VALUE"``, e.g.
``max_opening must be in (0, 0.3] m, got 0.0``. A range is [lo, hi] unless `open_lo` / `open_hi`
make an end open; `text` replaces the range's generated wording (for bounds such as π).

`warp_kernels._validate` (the kernel inputs' `InputError`s) follows the same grammar; a config
check written by hand in a config's `__post_init__` follows it too. `ConfigError` is for a setting
of a config / TOML field only; data and arguments raise `InputError` (`wgp.errors`).
"""

import math
from enum import Enum

import numpy as np

from .errors import ConfigError

__all__ = ["number", "integer", "numbers", "integers", "member"]


def _range(lo, hi, unit: str, open_lo: bool, open_hi: bool, text: str | None) -> str:
    if text is None:
        text = f"{'(' if open_lo else '['}{lo:g}, {hi:g}{')' if open_hi else ']'}"
        text += f" {unit}" if unit else ""
    return text


def _inside(v: float, lo, hi, open_lo: bool, open_hi: bool) -> bool:
    return math.isfinite(v) and (lo < v if open_lo else lo <= v) and (v < hi if open_hi else v <= hi)


def number(name: str, value, lo=-math.inf, hi=math.inf, unit: str = "", *, open_lo=False, open_hi=False, text=None) -> float:
    """`value` as a finite float in the range."""
    rng = _range(lo, hi, unit, open_lo, open_hi, text)
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number in {rng}, got {value!r}") from None
    if not _inside(v, lo, hi, open_lo, open_hi):
        raise ConfigError(f"{name} must be in {rng}, got {value!r}")
    return v


def integer(name: str, value, lo: int, hi: int) -> int:
    """`value` as an int in [lo, hi]; bools and floats are refused."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= int(value) <= hi:
        raise ConfigError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    return int(value)


def numbers(
    name: str,
    value,
    lo=-math.inf,
    hi=math.inf,
    unit: str = "",
    *,
    open_lo=False,
    open_hi=False,
    text=None,
    size: int | None = None,
    nonempty=False,
    order: str | None = None,
) -> tuple[float, ...]:
    """`value` as a tuple of finite floats, each in the range.

    Args:
        size: required length, or None for any length.
        nonempty: refuse an empty sequence.
        order: None, "distinct" (no repeats) or "increasing" (strictly).
    """
    rng = _range(lo, hi, unit, open_lo, open_hi, text)
    kind = {None: "", "distinct": "distinct ", "increasing": "strictly increasing "}[order]
    count = f"{size} " if size is not None else "a non-empty sequence of " if nonempty else "a sequence of "
    bad = ConfigError(f"{name} must be {count}{kind}numbers in {rng}, got {value!r}")
    try:
        vals = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise bad from None
    if (
        (size is not None and len(vals) != size)
        or (nonempty and not vals)
        or not all(_inside(v, lo, hi, open_lo, open_hi) for v in vals)
        or (order == "distinct" and len(set(vals)) != len(vals))
        or (order == "increasing" and any(b <= a for a, b in zip(vals, vals[1:])))
    ):
        raise bad
    return vals


def integers(name: str, value, lo: int, hi: int) -> tuple[int, ...]:
    """`value` as a tuple of distinct ints, each in [lo, hi] (entry k is checked as `name[k]`)."""
    try:
        vals = tuple(value)
    except TypeError:
        raise ConfigError(f"{name} must be a list of integers in [{lo}, {hi}], got {value!r}") from None
    out = tuple(integer(f"{name}[{k}]", v, lo, hi) for k, v in enumerate(vals))
    if len(set(out)) != len(out):
        raise ConfigError(f"{name} must not repeat entries, got {value!r}")
    return out


def member(name: str, value, enum: type[Enum]) -> Enum:
    """`value` as a member of `enum` (a member or its value)."""
    try:
        return enum(value)
    except ValueError:
        raise ConfigError(f"{name} must be one of {', '.join(str(m.value) for m in enum)}, got {value!r}") from None
