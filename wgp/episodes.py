"""Raw episodes: the (p, g, o) pick and place sets of the paper's "Raw Episode Collection".

An episode is a triple of a position p (a pedestal index into `Scene.pedestal_centers`), a grasp g
(a row of the `GraspSet`, with its stable `grasp_id`) and an orientation o (a support face 0..5 =
+X, -X, +Y, -Y, +Z, -Z resting down, spun about world +Z). Orientations form one table shared by
all positions: `spin_count` spins per support face, either on a fixed grid
``spin_k = spin_offset + 2πk / spin_count`` or drawn uniformly in [0, 2π) from the run seed (a
separate stream per role, so pick and place sets differ in random mode and coincide in grid mode).

Episodes are enumerated position-major, then orientation, then grasp:
``episode = (p · O + o) · G + g``. The pick and place sets are built by the same procedure; only
their role (and so their random stream) differs.

Basic validity (`valid_pick_basic`, `valid_place_basic`; the paper's ValidPickBasic /
ValidPlaceBasic, the same test at either end of a transfer):

- **Jaw opening fits:** ``closing_width + width_margin <= max_opening``.
- **Support unobstructed:** the gripper must not reach the grasp through the pedestal. The
  approach direction a = +Z_tool in world (it points from the gripper into the object) must not
  point up out of the support: the angle between a and world +Z must exceed
  `support_cone_angle`. For the cuboid's axis-aligned resting poses this angle is 0 (the grasped
  face is the support face), π/2 (a side face) or π (the top face), so any cone in (0, π/2)
  rejects exactly the grasps on the support face.

Whether a finger or the hand then collides with the pedestal is a label (`wgp.labels`), not a
basic check.
"""

import math
import zlib
from dataclasses import dataclass
from enum import Enum

import numpy as np

from .fields import integer, integers, member, number
from .errors import ConfigError
from .grasps import GraspSet
from .scene import Scene
from .transforms import pose_mul, quat_rotate

__all__ = [
    "SpinMode",
    "EpisodeConfig",
    "EpisodeSet",
    "seeded_rng",
    "select_grasps",
    "episode_spins",
    "build_episodes",
    "valid_pick_basic",
    "valid_place_basic",
]


class SpinMode(str, Enum):
    """How the spins about world +Z of each support face are chosen."""

    GRID = "grid"
    """spin_k = spin_offset + 2πk / spin_count."""
    RANDOM = "random"
    """spin_count spins drawn uniformly in [0, 2π) per face from the run seed."""


def seeded_rng(seed: int, *stream: str) -> np.random.Generator:
    """A generator for the named random stream of a run: a pure function of (seed, stream names).

    Each consumer of randomness takes its own stream, so adding one never shifts another's draws.
    """
    keys = tuple(zlib.crc32(s.encode()) for s in stream)
    return np.random.default_rng(np.random.SeedSequence(entropy=int(seed), spawn_key=keys))


@dataclass(kw_only=True, frozen=True)
class EpisodeConfig:
    """Which positions, orientations and grasps make the pick and place sets, and the basic checks."""

    pedestals: tuple[int, ...] = ()
    """Pedestal indices to use as positions, each in [0, 1000); empty = every pedestal of the scene."""
    support_faces: tuple[int, ...] = (0, 1, 2, 3)
    """Support faces (0..5 = +X, -X, +Y, -Y, +Z, -Z) the cuboid may rest on; non-empty, distinct.
    Default ±X, ±Y, as in the paper's trials (three grasp faces survive the support filter): lying on
    ±Z, every surviving grasp closes across the 5.1 cm height, so its lower finger enters the support."""
    spin_count: int = 4
    """Spins about world +Z per support face, in [1, 360]."""
    spin_mode: SpinMode = SpinMode.GRID
    """"grid" (fixed, evenly spaced) or "random" (seeded uniform draws)."""
    spin_offset: float = 0.0
    """First grid spin (rad), in [0, 2π); grid mode only."""
    max_grasps: int = 0
    """Use at most this many grasps, evenly spaced over the ascending grasp ids, in [0, 10^6];
    0 = all grasps."""
    max_opening: float = 0.08
    """Gripper maximum opening (m), in (0, 0.3]; the Panda opens 0.08 m."""
    width_margin: float = 0.002
    """Jaw check: closing_width + width_margin <= max_opening (m), in [0, 0.1]."""
    support_cone_angle: float = math.pi / 4
    """A grasp whose approach direction lies within this angle of world +Z (pointing up out of the
    support, i.e. the gripper would come through the pedestal) is invalid (rad), in (0, π/2)."""

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("pedestals", integers("pedestals", self.pedestals, 0, 999))
        faces = integers("support_faces", self.support_faces, 0, 5)
        if not faces:
            raise ConfigError(f"support_faces must list at least one face in 0..5 (+X, -X, +Y, -Y, +Z, -Z), got {list(faces)}")
        set_("support_faces", faces)
        set_("spin_count", integer("spin_count", self.spin_count, 1, 360))
        set_("spin_mode", member("spin_mode", self.spin_mode, SpinMode))
        set_("spin_offset", number("spin_offset", self.spin_offset, 0.0, 2 * math.pi, open_hi=True, text="[0, 2π) rad"))
        set_("max_grasps", integer("max_grasps", self.max_grasps, 0, 10**6))
        set_("max_opening", number("max_opening", self.max_opening, 0.0, 0.3, "m", open_lo=True))
        set_("width_margin", number("width_margin", self.width_margin, 0.0, 0.1, "m"))
        cone = number("support_cone_angle", self.support_cone_angle, 0.0, math.pi / 2, open_lo=True, open_hi=True, text="(0, π/2) rad")
        set_("support_cone_angle", cone)


@dataclass(frozen=True, eq=False)
class EpisodeSet:
    """N = P·O·G episodes of one role, enumerated position-major, then orientation, then grasp.

    Attributes:
        role: "pick" or "place".
        pedestal: (N,) int32 pedestal index (position p).
        orientation: (N,) int32 row of the orientation table (o).
        grasp: (N,) int32 row of the run's `GraspSet` (g).
        grasp_id: (N,) int64 stable grasp id.
        support_face: (N,) int8 face resting on the pedestal, 0..5.
        spin: (N,) float64 spin about world +Z (rad).
        T_W_O: (N, 7) float64 object pose in the world.
        valid: (N,) bool, ValidPickBasic / ValidPlaceBasic.
        orientation_face: (O,) int8 support face of each orientation.
        orientation_spin: (O,) float64 spin of each orientation (rad).
    """

    role: str
    pedestal: np.ndarray
    orientation: np.ndarray
    grasp: np.ndarray
    grasp_id: np.ndarray
    support_face: np.ndarray
    spin: np.ndarray
    T_W_O: np.ndarray
    valid: np.ndarray
    orientation_face: np.ndarray
    orientation_spin: np.ndarray

    def __len__(self) -> int:
        return len(self.pedestal)


def select_grasps(grasps: GraspSet, config: EpisodeConfig) -> np.ndarray:
    """Rows of `grasps` used by the episodes: all, or `max_grasps` evenly spaced over the ascending ids."""
    n = len(grasps)
    if config.max_grasps == 0 or config.max_grasps >= n:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, config.max_grasps)).astype(np.int64))


def episode_spins(config: EpisodeConfig, *, seed: int, role: str) -> np.ndarray:
    """(F, S) spins (rad) of each configured support face (F = len(config.support_faces)) for `role` "pick" or "place"."""
    F, S = len(config.support_faces), config.spin_count
    if config.spin_mode is SpinMode.GRID:
        grid = config.spin_offset + 2 * math.pi * np.arange(S) / S
        return np.broadcast_to(np.mod(grid, 2 * math.pi), (F, S)).copy()
    return seeded_rng(seed, "episodes", role, "spin").uniform(0.0, 2 * math.pi, size=(F, S))


def _valid_basic(T_W_O, T_O_G, closing_width, config: EpisodeConfig) -> np.ndarray:
    """Jaw opening fits and the approach does not come up through the support (see the module docstring)."""
    width_ok = np.asarray(closing_width) + config.width_margin <= config.max_opening + 1e-12
    T_W_G = pose_mul(T_W_O, T_O_G)
    approach = quat_rotate(T_W_G[..., 3:], np.array([0.0, 0.0, 1.0]))
    support_ok = approach[..., 2] < math.cos(config.support_cone_angle)
    return width_ok & support_ok


def valid_pick_basic(T_W_O, T_O_G, closing_width, config: EpisodeConfig) -> np.ndarray:
    """ValidPickBasic: (...) bool for object poses `T_W_O` (..., 7), grasps `T_O_G` (..., 7) and their closing widths (m)."""
    return _valid_basic(T_W_O, T_O_G, closing_width, config)


def valid_place_basic(T_W_O, T_O_G, closing_width, config: EpisodeConfig) -> np.ndarray:
    """ValidPlaceBasic: the same endpoint checks as `valid_pick_basic`, at the place pose."""
    return _valid_basic(T_W_O, T_O_G, closing_width, config)


def build_episodes(scene: Scene, grasps: GraspSet, config: EpisodeConfig, *, seed: int, role: str) -> EpisodeSet:
    """The (p, g, o) episodes of one role ("pick" or "place") with their basic validity.

    Args:
        scene: gives the positions (pedestal tops) and the resting poses.
        grasps: the run's grasp set; `EpisodeSet.grasp` indexes its rows.
        config: positions, orientations, grasp subset and basic-check settings.
        seed: the run seed (random spins only).
        role: "pick" or "place"; selects the random stream and the validity check.
    """
    if role not in ("pick", "place"):
        raise ConfigError(f"role must be 'pick' or 'place', got {role!r}")
    pedestals = np.array(config.pedestals or range(scene.pedestal_count), dtype=np.int64)
    if pedestals.size and pedestals.max() >= scene.pedestal_count:
        raise ConfigError(
            f"episodes.pedestals must be indices in [0, {scene.pedestal_count}) of this scene's pedestals, "
            f"got {list(config.pedestals)}"
        )
    rows = select_grasps(grasps, config)
    spins = episode_spins(config, seed=seed, role=role)
    o_face = np.repeat(np.array(config.support_faces, dtype=np.int64), config.spin_count)
    o_spin = spins.reshape(-1)
    P, O, G = len(pedestals), len(o_face), len(rows)
    p_idx, o_idx, g_idx = (a.ravel() for a in np.meshgrid(np.arange(P), np.arange(O), np.arange(G), indexing="ij"))
    T_W_O_po = scene.object_pose(pedestals[:, None], o_face[None, :], o_spin[None, :])  # (P, O, 7)
    T_W_O = T_W_O_po[p_idx, o_idx]
    g_rows = rows[g_idx]
    check = valid_pick_basic if role == "pick" else valid_place_basic
    valid = check(T_W_O, grasps.T_O_G[g_rows], grasps.closing_width[g_rows], config)
    return EpisodeSet(
        role=role,
        pedestal=pedestals[p_idx].astype(np.int32),
        orientation=o_idx.astype(np.int32),
        grasp=g_rows.astype(np.int32),
        grasp_id=np.asarray(grasps.grasp_id)[g_rows].astype(np.int64),
        support_face=o_face[o_idx].astype(np.int8),
        spin=o_spin[o_idx],
        T_W_O=T_W_O,
        valid=valid,
        orientation_face=o_face.astype(np.int8),
        orientation_spin=o_spin,
    )
