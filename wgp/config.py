"""The run configuration of `wgp label`: presets, TOML loading, the seed and a stable hash.

A run config is the scene, grasp, template, episode, pairing and label configs plus the seed and
the shard size. It is resolved in three layers, later ones winning field by field:

1. the preset ("tiny": 216 candidates for tests and examples; "quick": a small run for the README,
   under 2 minutes on 2 CPU cores; "paper": about 10^6 candidates), see `PRESETS`;
2. a TOML file: top-level ``seed`` and ``shard_candidates``, and one table per section, e.g.::

       seed = 7
       [episodes]
       spin_count = 2
       pedestals = [0, 5, 9]
       [pairing]
       pairs_per_pick = 6

3. an explicit seed (the CLI's ``--seed``).

Unknown sections or keys, wrong types and out-of-range values raise `ConfigError` naming the
field. `config_hash` is the sha256 of the canonical JSON of `config_to_dict`; the dataset manifest
stores both, and resuming a run checks the hash.
"""

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from .fields import integer
from .runs import canonical_sha256
from .episodes import EpisodeConfig
from .errors import ConfigError
from .grasps import GraspConfig
from .context import LabelConfig
from .pairing import PairingConfig
from .scene import SceneConfig
from .template import TemplateConfig

__all__ = ["RunConfig", "PRESETS", "load_run_config", "run_config_from_dict", "config_to_dict", "config_hash"]


_SECTIONS = {
    "scene": SceneConfig,
    "grasps": GraspConfig,
    "template": TemplateConfig,
    "episodes": EpisodeConfig,
    "pairing": PairingConfig,
    "labels": LabelConfig,
}


@dataclass(kw_only=True, frozen=True)
class RunConfig:
    """Everything that determines the contents of a label dataset (not the worker count or device)."""

    seed: int = 0
    """Seed of every random choice, in [0, 2^63)."""
    shard_candidates: int = 20000
    """Target candidates per Parquet shard, in [1, 10^7]; shards hold whole picks, so a shard may
    run over by less than one pick's K pairs. Also the unit of resume and of work per process."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    grasps: GraspConfig = field(default_factory=GraspConfig)
    template: TemplateConfig = field(default_factory=TemplateConfig)
    episodes: EpisodeConfig = field(default_factory=EpisodeConfig)
    pairing: PairingConfig = field(default_factory=PairingConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)

    def __post_init__(self):
        object.__setattr__(self, "seed", integer("seed", self.seed, 0, 2**63 - 1))
        object.__setattr__(self, "shard_candidates", integer("shard_candidates", self.shard_candidates, 1, 10**7))
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")


PRESETS: dict[str, dict] = {
    # 216 candidates in 4 shards, labelled in seconds once the kernels are compiled: the tests' and the
    # examples' run (3 pedestals, ±X/±Y supports, 1 spin, 6 of the 72 grasps, K = 4).
    "tiny": {
        "shard_candidates": 60,
        "episodes": {"pedestals": [9, 11, 16], "spin_count": 1, "max_grasps": 6},
        "pairing": {"pairs_per_pick": 4, "reuse_cap": 6},
    },
    # 6,912 candidates: the library's default layout, 4 pedestals 0.2-0.6 m apart
    # (every distance bin), ±X/±Y supports × 3 grid spins, 12 of the 72 grasps (3 per grasp face, so
    # 9 clear the support face): 4 × 12 orientations × 9 = 432 valid picks × K = 16 (K >= the 15
    # non-empty bins; grid spins coincide for pick and place, so the same-pedestal < 30° bin is empty).
    "quick": {
        "shard_candidates": 2000,
        "episodes": {"pedestals": [9, 11, 12, 16], "spin_count": 3, "max_grasps": 12},
        "pairing": {"pairs_per_pick": 16, "reuse_cap": 32},
    },
    # 921,600 candidates sampled as the paper's "Object pose and pedestal generation" does, across the
    # *reachable* workspace (L188, L192): the span x in [0, 0.6] m, y in [-0.6, 0.6] m is the largest
    # rectangle of cells (the base on its top edge) where at least half of the side-support poses and
    # grasp faces have a feasible pick template (`wgp reach`, wgp.reach; docs/scene.md): 3 × 6 cells less
    # the 2 at the base = 16 pedestals, centres at most 0.71 m out. All six support faces (training data;
    # ±X/±Y only is what is executed), 5 spins per face drawn uniformly in [0, 2π) from the seed, all 72
    # grasps (54 clear a ±X/±Y support, 72 a ±Z one): 16 × (4 × 54 + 2 × 72) × 5 = 28,800 valid picks ×
    # K = 32. Random pick and place spins differ, so all 16 bins are non-empty (K >= 16). R_cap = 2K.
    # The library default workspace stays x in [-0.2, 0.8] (26 pedestals): pedestal indices (the
    # quick preset's, users' TOML files) number that grid, and a new default would move them silently.
    "paper": {
        "shard_candidates": 5000,
        "scene": {"workspace_x": [0.0, 0.6], "workspace_y": [-0.6, 0.6]},
        "episodes": {"support_faces": [0, 1, 2, 3, 4, 5], "spin_count": 5, "spin_mode": "random"},
        "pairing": {"pairs_per_pick": 32, "reuse_cap": 64},
    },
}
"""Preset name -> overrides of the RunConfig defaults, in the TOML layout."""


def _tuples(value):
    """TOML arrays (lists) -> tuples, recursively, to match the frozen configs' tuple fields."""
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def config_section(key: str, cls, value):
    """The frozen config `cls` of the TOML table [key] (a dict); ConfigError naming `key.field` for bad content."""
    if not isinstance(value, dict):
        raise ConfigError(f"[{key}] must be a table of settings, got {value!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(value) - names)
    if unknown:
        raise ConfigError(f"[{key}] must hold only the keys {', '.join(sorted(names)) or '(none)'}, got {key}.{unknown[0]}")
    try:
        return cls(**{k: _tuples(v) for k, v in value.items()})
    except ConfigError as e:
        raise ConfigError(str(e) if str(e).startswith(f"{key}.") else f"{key}.{e}") from None
    except (TypeError, ValueError) as e:
        raise ConfigError(f"[{key}]: {e}") from None


def read_toml(path) -> dict:
    """The TOML file at `path` as a dict; ConfigError if it is missing, unreadable or not TOML."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file {path} is not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"config file {path} is not valid TOML: not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise ConfigError(f"config file {path} cannot be read: {e}") from None


def run_config_from_dict(values: dict) -> RunConfig:
    """A RunConfig from a dict in the TOML layout (top-level seed / shard_candidates, one table per section)."""
    top = {}
    sections = {}
    for key, value in values.items():
        if key in _SECTIONS:
            sections[key] = config_section(key, _SECTIONS[key], value)
        elif key in ("seed", "shard_candidates"):
            top[key] = value
        else:
            allowed = ["seed", "shard_candidates"] + [f"[{s}]" for s in _SECTIONS]
            raise ConfigError(f"the run config must hold only the keys {', '.join(allowed)}, got {key!r}")
    return RunConfig(**top, **sections)


def load_run_config(path: str | Path | None = None, *, preset: str = "quick", seed: int | None = None,
                    overrides: dict | None = None) -> RunConfig:
    """Resolve preset, then the TOML file at `path` (if any), then `overrides` (a dict in the TOML layout,
    e.g. ``{"episodes": {"max_grasps": 2}}``), then `seed` (if given) into a RunConfig."""
    if preset not in PRESETS:
        raise ConfigError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    values = PRESETS[preset]
    if path is not None:
        values = _merge(values, read_toml(path))
    if overrides is not None:
        values = _merge(values, overrides)
    if seed is not None:
        values = _merge(values, {"seed": seed})
    return run_config_from_dict(values)


def _plain(value):
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def config_to_dict(config: RunConfig) -> dict:
    """The resolved config as plain JSON/TOML values in the TOML layout; `run_config_from_dict` inverts it."""
    return _plain(config)


def config_hash(config: RunConfig) -> str:
    """sha256 (hex) of the canonical JSON of `config_to_dict(config)`."""
    return canonical_sha256(config_to_dict(config))
