"""What the labeller and the executed simulation share: the [labels] settings, the robot context and seed streams.

`LabelConfig` holds every IK and collision setting of the labels (the run config's [labels] table); the IK
gate and the planner of `sims` run on the same values. `make_robot_context` builds, once per worker, the
`RobotContext` both sides use: the robot, its collision checker of the scene, the template, the IK
configs and the reach certificate. Random IK starts and planner seeds are keyed by content
(`content_keys`) and purpose (`seed_keys` with one of the `SALT_*` streams), never by a row id.
"""

import math
import time
from dataclasses import dataclass, field

import numpy as np

from warp_kernels.ik import IKConfig, solve_ik_path

from .collision import DEFAULT_MARGIN, DEFAULT_NARROW_TOL, DEFAULT_SUPPORT_TOL, DEFAULT_SURFACE_SPACING, CollisionChecker
from .errors import ConfigError
from .fields import integer, number
from .robot import ReachBound, Robot, load_robot, reach_bound
from .template import TemplateConfig

__all__ = ["LabelConfig", "RobotContext", "EpisodeMemo", "make_robot_context", "ik_configs", "content_keys", "seed_keys", "track_ik",
           "SALT_PICK", "SALT_CHAIN", "SALT_PLACE", "SALT_PLAN", "SALT_GATE"]

# the seed streams of `seed_keys`, one per purpose (salts in [0, 64)): the labeller's pick track, its chains
# (pick side, place side = +2), its place-side starts (forward start at P(f) = +1); exec-sim's planner seeds;
# the IK gate's place-side starts
SALT_PICK, SALT_CHAIN, SALT_PLACE, SALT_PLAN, SALT_GATE = 0, 1, 16, 40, 48


@dataclass(kw_only=True, frozen=True)
class LabelConfig:
    """Settings of the geometric labels: every value that changes a label (part of the run's config hash)."""

    margin: float = DEFAULT_MARGIN
    """Outward error of the robot's sphere cover (m), in [0, 0.05]: spheres are that much conservative."""
    clearance: float = 0.0
    """Extra distance (m) below which robot/object ↔ environment counts as a collision, in [0, 0.1]."""
    support_tol: float = DEFAULT_SUPPORT_TOL
    """Allowed object ↔ support penetration (m) where the object rests or slides on it, in [0, 0.01]."""
    finger_opening: float = 0.08
    """Finger distance (m) while approaching and carrying, in (0, 0.08]."""
    ik_pos_tol: float = 1.0e-3
    """IK success: position error (m), in (0, 0.01]."""
    ik_rot_tol: float = math.radians(1.0)
    """IK success: orientation error (rad), in (0, 0.1]."""
    ik_max_iters: int = 16
    """LM iterations per start of a fresh solve, in [1, 1000]."""
    ik_track_iters: int = 30
    """LM iterations per warm-started sample (path tracking and chained waypoints), in [1, 1000]."""
    ik_seeds: int = 16
    """IK starts per fresh solve (the pick track at P(i), the place search at G(f) and P(f)), in [1, 1024].
    16 solve 99.9 % of random reachable targets (32: 99.99 %) at half the cost on unreachable ones, which try
    every seed."""
    ik_starts: int = 32
    """Distinct branches tried on the place sweep before ik = 0, in [1, 64]: each is the first converged
    of the next `ik_seeds` starts at G(f), tracked to P(f); tried only while the row still fails."""
    chain_seeds: int = 128
    """IK starts of each choice of the ground-truth chain, in [1, 1024]: its P(i) is the converged solution nearest
    the mid-range configuration, and a later waypoint whose warm start does not converge keeps the converged solution
    nearest the previous one. More starts find the nearest one more surely (`bench/label_noise.py`)."""
    ik_rng_seed: int = 0
    """Seed of the IK seed generator, in [0, 2**31)."""
    max_joint_jump: float = 0.5
    """Largest joint change between successive samples on one branch (rad), in (0, π]."""
    gt_joint_step: float = 0.05
    """Largest joint change (rad) between collision samples of the ground-truth joint-space segments, in (0, 0.5]."""
    sphere_spacing: float = DEFAULT_SURFACE_SPACING
    """Spacing of the surface points the sphere cover must contain (m), in [0.002, 0.02] (`fit_link_spheres`)."""
    narrow_tol: float = DEFAULT_NARROW_TOL
    """Tolerance of the exact narrow phase (m), in [0, 0.005]: it may call a pair within `narrow_tol` of
    touching a collision, never miss one (`wgp.collision.CollisionChecker`)."""
    clearance_cutoff: float = 0.05
    """Distances saturate here (m), in (clearance, 0.2]: `min_clearance` reads at most this; smaller is faster."""

    def __post_init__(self):
        for name, lo, hi, open_lo in (
            ("margin", 0.0, 0.05, False),
            ("clearance", 0.0, 0.1, False),
            ("support_tol", 0.0, 0.01, False),
            ("finger_opening", 0.0, 0.08, True),
            ("ik_pos_tol", 0.0, 0.01, True),
            ("narrow_tol", 0.0, 0.005, False),
            ("sphere_spacing", 0.002, 0.02, False),
            ("clearance_cutoff", 1e-3, 0.2, False),
        ):
            object.__setattr__(self, name, number(f"labels.{name}", getattr(self, name), lo, hi, "m", open_lo=open_lo))
        for name, hi, text in (("max_joint_jump", math.pi + 1e-12, "(0, π] rad"), ("ik_rot_tol", 0.1, "(0, 0.1] rad"),
                               ("gt_joint_step", 0.5, "(0, 0.5] rad")):
            object.__setattr__(self, name, number(f"labels.{name}", getattr(self, name), 0.0, hi, open_lo=True, text=text))
        for name, lo, hi in (("ik_seeds", 1, 1024), ("chain_seeds", 1, 1024), ("ik_starts", 1, 64), ("ik_max_iters", 1, 1000),
                             ("ik_track_iters", 1, 1000), ("ik_rng_seed", 0, 2**31 - 1)):
            object.__setattr__(self, name, integer(f"labels.{name}", getattr(self, name), lo, hi))
        if self.clearance_cutoff <= self.clearance:
            raise ConfigError(f"labels.clearance_cutoff must be > labels.clearance ({self.clearance} m), got {self.clearance_cutoff}")


def ik_configs(labels: LabelConfig) -> dict:
    """The IKConfigs of the labeller: "fresh" (multi-start), "track" (warm start only), "chain" (warm, then nearest)."""
    common = dict(pos_tol=labels.ik_pos_tol, rot_tol=labels.ik_rot_tol, max_iters=labels.ik_max_iters,
                  track_iters=labels.ik_track_iters, max_jump=labels.max_joint_jump, rng_seed=labels.ik_rng_seed)
    return {
        "fresh": IKConfig(seed_count=labels.ik_seeds, **common),
        "track": IKConfig(seed_count=0, **common),
        "chain": IKConfig(seed_count=labels.chain_seeds, select="nearest", **common),
    }


@dataclass
class RobotContext:
    """What a worker builds once: the robot, its collision model of the scene, the template, IK settings and reach
    certificate. The labeller (`wgp.labels`) and the executed simulation (`sims`) both run on it.

    `timings` accumulates seconds per stage ("template", "ik", "collision") over `label_shard` calls. `memos`
    holds the labeller's `EpisodeMemo`s by name, filled as the worker labels its shards; `dataclasses.replace`
    gives the copy empty ones.
    """

    robot: Robot
    checker: CollisionChecker
    template: TemplateConfig
    labels: LabelConfig
    ik: dict  # name -> IKConfig, see `ik_configs`
    reach: ReachBound  # the robot's certificate of unreachable tool poses
    timings: dict = field(default_factory=lambda: {"template": 0.0, "ik": 0.0, "collision": 0.0})
    memos: dict = field(default_factory=dict, init=False, repr=False)

    def memo(self, name: str) -> "EpisodeMemo":
        """The memo `name` of this worker (created empty on first use)."""
        return self.memos.setdefault(name, EpisodeMemo())

    @property
    def chain(self):
        return self.checker.chain


class EpisodeMemo:
    """Results of work that depends only on an episode (its content key), computed once per episode.

    A worker keeps its memos across the shards it labels. Results must be a function of the key alone, so
    what a row gets does not depend on which rows, shards or workers came before.
    """

    def __init__(self):
        self._where: dict[int, int] = {}  # key -> row of `_rows`
        self._rows: dict = {}  # column -> (episodes computed, ...) array
        self.served = 0  # rows answered so far

    def __len__(self) -> int:
        """Episodes computed so far."""
        return len(self._where)

    def lookup(self, keys: np.ndarray, compute) -> dict:
        """Per-row results for rows with episode `keys` (n,) uint64.

        `compute(rows)` gets the indices (into `keys`) of one row per episode not yet stored and returns a
        dict of (len(rows), ...) arrays, the same columns on every call. Returns that dict for all n rows.
        """
        self.served += len(keys)
        uniq, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        new = np.array([k not in self._where for k in uniq.tolist()], bool)
        if new.any():
            found, base = compute(first[new]), len(self._where)
            self._where.update((k, base + j) for j, k in enumerate(uniq[new].tolist()))
            self._rows = {c: np.concatenate([self._rows[c], v]) if self._rows else v for c, v in found.items()}
        rows = np.array([self._where[k] for k in uniq.tolist()], np.int64)
        return {c: v[rows[inverse]] for c, v in self._rows.items()}


def make_robot_context(scene, *, template: TemplateConfig, labels: LabelConfig, device="cpu", robot: Robot | None = None) -> RobotContext:
    """Build the per-worker context for `scene` (a `wgp.scene.Scene`) on a Warp device."""
    robot = load_robot() if robot is None else robot
    checker = CollisionChecker(robot, scene, margin=labels.margin, finger_opening=labels.finger_opening,
                               clearance=labels.clearance, narrow_tol=labels.narrow_tol,
                               surface_spacing=labels.sphere_spacing, device=device)
    return RobotContext(robot=robot, checker=checker, template=template, labels=labels, ik=ik_configs(labels),
                        reach=reach_bound(robot))


def content_keys(*arrays: np.ndarray) -> np.ndarray:
    """(n,) uint64 keys of the rows of float arrays (n, k_j): a splitmix64 hash of their float64 bits.

    Equal rows give equal keys in any dataset and order; -0.0 is taken as 0.0.
    """
    cols = np.concatenate([np.asarray(a, np.float64).reshape(len(a), -1) for a in arrays], axis=1) + 0.0
    bits = np.ascontiguousarray(cols).view(np.uint64)
    h = np.full(len(cols), 0x243F6A8885A308D3, np.uint64)
    with np.errstate(over="ignore"):
        for c in bits.T:
            z = (h ^ c) + np.uint64(0x9E3779B97F4A7C15)
            z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            h = z ^ (z >> np.uint64(31))
    return h


def seed_keys(ids: np.ndarray, salt: int) -> np.ndarray:
    """(n,) int32 seed-stream keys in [0, 2**31) of (id, salt): a splitmix64 hash, stable across shards and orders."""
    with np.errstate(over="ignore"):
        z = np.asarray(ids, dtype=np.uint64) * np.uint64(64) + np.uint64(salt) + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z & np.uint64(0x7FFFFFFF)).astype(np.int32)


def track_ik(ctx: RobotContext, samples: np.ndarray, seeds, config: IKConfig, keys=None) -> dict:
    """Path-track IK along (batch, S, 7) samples, stopping each path at its first failure."""
    t0 = time.perf_counter()
    res = solve_ik_path(ctx.chain, samples, link=ctx.robot.tool_link, offset=ctx.robot.tcp_offset, seeds=seeds,
                        config=config, stop_on_failure=True, problem=keys)
    out = res.numpy()
    ctx.timings["ik"] += time.perf_counter() - t0
    out["bad"] = ~out["success"] | (out["jump"] > config.max_jump)
    return out


