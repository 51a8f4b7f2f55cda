"""Joint-space RRT-Connect (OMPL) whose collision checks are batched Warp launches, and a time parameterisation.

`Planner.plan(q_start, q_goal, T_O_G=...)` plans the Panda's 7 arm joints inside their URDF limits,
robot and held cuboid against the scene and itself (the `wgp.collision.CollisionChecker` geometry):

- The state space is OMPL's `RealVectorStateSpace(7)`: every distance (the RRT-Connect `range`, the
  edge `resolution`) is the joint-space Euclidean (L2) norm, in rad.
- An edge (s1, s2) is checked by `_EdgeValidator`, a Python subclass of `ompl.base.MotionValidator`:
  its states lie at most `resolution` apart (s1 excluded: OMPL only asks about edges from valid
  states) and are all checked in ONE `warp_kernels.check_collisions` launch, so OMPL calls Python
  once per edge, not once per state (a launch costs ≈ 0.3–0.5 ms up to ~50 states on this CPU). The
  single-state validity checker is set too: RRT-Connect asks it about the goal tree's new states.
- Clearance: checks at states can miss a graze between them, and path shortcutting finds such grazes
  (with no clearance, 11 of 42 simplified paths planned at 0.02 rad collided under a 0.0005 rad
  re-check; none with 0.015 m). So every checked state but the query's start and goal keeps
  `clearance` from the scene and between links. Between two checked states δ apart, no point of the
  arm or the held cuboid moves more than L·δ/2 from where it is at the nearer one, L ≈ 1.4 m/rad
  (the largest gain from joint-space L2 motion to the motion of a point of the collision meshes or
  the cuboid, in the world or relative to another link, measured over random configurations);
  clearance >= L·resolution/2 (0.014 m at 0.02 rad) therefore keeps each checked edge free all
  along, except the steps next to a start or goal that is itself closer than that to an obstacle.
  The start and goal are checked without clearance (`invalid_start` / `invalid_goal` mean a real
  collision; such a query fails at once, with no solve).
- Tight endpoints: a start or goal that is collision-free but within `clearance` (of the scene, the held
  cuboid or another link) is valid, yet the checked states next to it must keep a clearance it lacks,
  so the trees can leave (or reach) it only by a step that gains the margin at once. A query that times
  out is checked for that afterwards (one launch of its two endpoints) and reports `tight_start` /
  `tight_goal` instead of `timeout`. On the paper preset's 10,000 executed candidates every one of the 54
  timeouts was one (44 within 15 mm of another link, 9 of the scene, 1 of the held cuboid), as were 24 of
  the 5,488 solved transits (one of them on its second solve): tight endpoints make a narrow passage,
  not a hopeless one, so their solves are not cut short.
- Determinism: OMPL seeds each RNG it creates (state sampler, nearest-neighbour structure, path
  simplifier) from one global seed generator, which `ompl.util.RNG.setSeed` reseeds; `plan` reseeds
  it with the query's seed and then builds every OMPL object, so the same seed gives the same path
  whenever a solve ends before its timeout (the only thing that depends on time). The seed is
  process-global: plan in separate processes, not threads.
- Each solve gets `timeout` s; a failed one is cleared and retried (fresh trees, the RNG streams
  continue), up to `attempts` solves. The solution is simplified by OMPL's `PathSimplifier` without a
  time limit (`simplifyMax`, deterministic), then re-checked as a whole with the same rules.

`time_parameterize` samples a path at a fixed rate within per-joint velocity and acceleration limits:
rest-to-rest at every waypoint, each segment a straight joint-space line with a trapezoidal (or
triangular) speed profile whose slowest joint sets the pace, stretched to a whole number of samples.

OMPL 2.0.1 binding facts this relies on: the `MotionValidator` trampoline overrides only
`checkMotion(s1, s2)`; its `lastValid` overload calls that and never fills `lastValid`, which
RRT-Connect and `PathSimplifier` never read (planners that do, like the KPIECE family, need more).
The motion counters (`getValidMotionCount`, ...) are C++-side and stay 0 for a Python validator, so
`PlanResult.states_checked` is counted here. `RNG.setSeed` after the first RNG exists logs an error
but does reseed; OMPL's console is silenced while planning. Every OMPL object lives inside
`Planner._solve` and holds no Python reference back to the `SpaceInformation`, so nothing outlives
the call (nanobind's leak warnings at exit stay silent).
"""

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from wgp.fields import integer, number, numbers
from wgp.collision import CollisionChecker
from wgp.errors import ConfigError, InputError
from wgp.transforms import check_poses

__all__ = ["PANDA_ACCELERATION_LIMIT", "PLAN_STATUSES", "PlannerConfig", "PlanResult", "Planner", "time_parameterize", "path_is_valid"]

PANDA_ACCELERATION_LIMIT = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)  # rad/s², joints 1..7, Franka datasheet
PLAN_STATUSES = ("exact", "timeout", "tight_start", "tight_goal", "invalid_start", "invalid_goal", "invalid_path")
_BOUNDS_TOL = 1e-6  # rad: a joint this far outside its limit (float32 rounding of a limit) is clipped onto it


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    """Settings of `Planner`: the RRT-Connect search, the edge checks and the time parameterisation."""

    range: float = 0.5
    """Largest RRT-Connect extension (rad, joint-space L2 norm), in (0, 10]."""
    timeout: float = 2.0
    """Wall time of one solve (s), in (0, 600]."""
    resolution: float = 0.02
    """Largest joint-space (L2) step between checked states along an edge (rad), in (0, 0.5]."""
    clearance: float = 0.015
    """Distance (m) every checked state but the query's start and goal keeps from the scene and between
    links and the held cuboid, in [0, 0.1]; at least 0.7 m/rad × `resolution` keeps the edges free
    between their checked states (module docstring)."""
    seed: int = 0
    """OMPL seed of a query that names none, in [0, 2**31)."""
    simplify: bool = True
    """Shortcut and smooth the solution (OMPL `PathSimplifier`, no time limit)."""
    attempts: int = 3
    """Solves per query before giving up, each with `timeout`, in [1, 100]."""
    velocity_scale: float = 0.3
    """Fraction of the URDF velocity limits the time parameterisation uses, in (0, 1]."""
    acceleration_limit: tuple[float, ...] = PANDA_ACCELERATION_LIMIT
    """Joint acceleration limits (rad/s²), one per arm joint, each in (0, 1000]."""
    acceleration_scale: float = 0.2
    """Fraction of `acceleration_limit` the time parameterisation uses, in (0, 1]. Gentle: at 0.5 (with velocity
    0.5) 5 of 17 friction grasps swung out of the fingers when the transit started; at 0.2 / 0.3 none did."""

    def __post_init__(self):
        for name, hi, unit in (("range", 10.0, "rad"), ("timeout", 600.0, "s"), ("resolution", 0.5, "rad"),
                               ("velocity_scale", 1.0, ""), ("acceleration_scale", 1.0, "")):
            object.__setattr__(self, name, number(f"planner.{name}", getattr(self, name), 0.0, hi, unit, open_lo=True))
        object.__setattr__(self, "clearance", number("planner.clearance", self.clearance, 0.0, 0.1, "m"))
        object.__setattr__(self, "seed", integer("planner.seed", self.seed, 0, 2**31 - 1))
        object.__setattr__(self, "attempts", integer("planner.attempts", self.attempts, 1, 100))
        if not isinstance(self.simplify, bool):
            raise ConfigError(f"planner.simplify must be True or False, got {self.simplify!r}")
        limit = numbers("planner.acceleration_limit", self.acceleration_limit, 0.0, 1000.0, "rad/s²", open_lo=True, nonempty=True)
        object.__setattr__(self, "acceleration_limit", limit)


@dataclass
class PlanResult:
    """The outcome of one `Planner.plan` query.

    Attributes:
        success: a collision-free path was found (status "exact").
        path: (K, dof) float64 waypoints, rad, from q_start to q_goal (simplified if configured); None on failure.
        planning_time: wall time of the whole query (s): checks, solves, simplification, re-check.
        calls: OMPL `solve()` calls made (0 where the start or goal is invalid).
        states_checked: configurations sent to the collision checker.
        status: one of PLAN_STATUSES: "exact" (solved), "timeout" (`attempts` solves found none, both
            endpoints clear), "tight_start" / "tight_goal" (the same, with the start / else the goal
            collision-free but within `clearance`), "invalid_start" / "invalid_goal" (in collision or outside
            the joint limits; no solve), "invalid_path" (the final path failed its re-check).
    """

    success: bool
    path: np.ndarray | None
    planning_time: float
    calls: int
    states_checked: int
    status: str


def _interpolate(path: np.ndarray, resolution: float) -> np.ndarray:
    """(N, dof) states along the straight segments of `path` (K, dof), all waypoints included.

    Each segment is split into equal steps of at most `resolution` (joint-space L2, rad).
    """
    d = np.diff(path, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(d, axis=1) / resolution)).astype(np.int64)
    seg = np.repeat(np.arange(len(d)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    return np.vstack([path[seg] + frac[:, None] * d[seg], path[-1:]])


def path_is_valid(checker: CollisionChecker, path, *, T_O_G=None, resolution: float) -> bool:
    """Whether every state along `path`, sampled at most `resolution` apart, is collision-free (one launch).

    Args:
        checker: the collision model.
        path: (K, dof) waypoints, rad, joined by straight joint-space segments.
        T_O_G: (7,) grasp (tool pose in the object frame) of the held cuboid, or None.
        resolution: largest joint-space (L2) step between checked states, rad.
    """
    return not checker.check(_interpolate(np.asarray(path, np.float64), resolution), T_O_G=T_O_G).any()


class _Checks:
    """The collision checks of one query (robot + the held cuboid), counting the states checked.

    `exact` answers as `CollisionChecker.check` does; `clear` also demands `clearance` (scene, self and
    held cuboid) and skips the query's start and goal (checked exactly before planning). Each call is
    one batched `CollisionChecker.check` launch.
    """

    def __init__(self, checker: CollisionChecker, T_O_G, clearance: float, endpoints: np.ndarray):
        self.checker, self.T_O_G, self.clearance, self.endpoints, self.states = checker, T_O_G, clearance, endpoints, 0

    def _collides(self, q: np.ndarray, clearance: float) -> np.ndarray:
        self.states += len(q)
        return self.checker.check(q, T_O_G=self.T_O_G, extra_clearance=clearance)

    def exact(self, q: np.ndarray) -> np.ndarray:
        """(n,) bool: which configurations q (n, dof) collide."""
        return self._collides(q, 0.0)

    def tight(self) -> np.ndarray:
        """(2,) bool: whether the query's start and goal come within the clearance."""
        return self._collides(self.endpoints, self.clearance)

    def clear(self, q: np.ndarray) -> bool:
        """Whether all configurations q (n, dof) other than the query's start and goal keep the clearance."""
        q = q[~np.any(np.all(q[:, None] == self.endpoints[None], axis=-1), axis=1)]
        return len(q) == 0 or not self._collides(q, self.clearance).any()


class _EdgeValidator(ob.MotionValidator):
    """OMPL motion validator: all states of an edge in one collision launch (`_Checks.clear`)."""

    def __init__(self, si, checks: _Checks, resolution: float, dof: int):
        super().__init__(si)
        self._checks, self._resolution, self._dof = checks, resolution, dof

    def checkMotion(self, s1, s2) -> bool:
        edge = np.array([s1[0 : self._dof], s2[0 : self._dof]])
        return self._checks.clear(_interpolate(edge, self._resolution)[1:])


@contextmanager
def _ompl_quiet():
    """Silence OMPL's console (its per-solve INFO lines and `RNG.setSeed`'s error) and restore its level after."""
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        yield
    finally:
        ou.setLogLevel(level)


class Planner:
    """RRT-Connect in joint space for the checker's robot, with batched collision checks (see the module docstring).

    Args:
        checker: the collision model (robot, scene, cuboid); its robot gives the joint and velocity limits.
        config: search, edge-check and time-parameterisation settings.
        batched_edges: check each edge's states in one launch (True); False is OMPL's default motion
            validator, one Python validity call per state (the reference of `bench/exec_sim.py`).

    Attributes:
        v_max: (dof,) velocity limits of `trajectory`, rad/s (`velocity_scale` × URDF limits).
        a_max: (dof,) acceleration limits of `trajectory`, rad/s² (`acceleration_scale` × `acceleration_limit`).
    """

    def __init__(self, checker: CollisionChecker, config: PlannerConfig = PlannerConfig(), *, batched_edges: bool = True):
        robot = checker.robot
        self.batched_edges = batched_edges
        self.q_lower, self.q_upper = robot.q_lower, robot.q_upper
        if len(config.acceleration_limit) != len(self.q_lower):
            raise ConfigError(f"planner.acceleration_limit must have {len(self.q_lower)} values (one per arm joint), "
                              f"got {len(config.acceleration_limit)}")
        self.checker, self.config = checker, config
        self.v_max = config.velocity_scale * robot.velocity_limit
        self.a_max = config.acceleration_scale * np.asarray(config.acceleration_limit)

    def _joints(self, name: str, q):
        """q as (dof,) float64 clipped onto the limits, and whether it was within them (up to _BOUNDS_TOL)."""
        q = np.asarray(q, np.float64)
        if q.shape != self.q_lower.shape or not np.isfinite(q).all():
            raise InputError(f"{name} must be {len(self.q_lower)} finite joint positions (rad), got shape {q.shape}")
        inside = bool(np.all((q >= self.q_lower - _BOUNDS_TOL) & (q <= self.q_upper + _BOUNDS_TOL)))
        return np.clip(q, self.q_lower, self.q_upper), inside

    def plan(self, q_start, q_goal, *, T_O_G=None, seed: int | None = None) -> PlanResult:
        """Plan a joint-space path from q_start to q_goal that keeps `config.clearance` (module docstring).

        Args:
            q_start: (dof,) start joint positions, rad.
            q_goal: (dof,) goal joint positions, rad.
            T_O_G: (7,) grasp of the held cuboid (tool pose in the object frame), or None: no object.
            seed: OMPL seed, in [0, 2**31); None: `config.seed`.

        Returns:
            `PlanResult`; its path starts at q_start and ends at q_goal (clipped onto the joint limits).
        """
        t0 = time.perf_counter()
        seed = self.config.seed if seed is None else seed
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**31:
            raise InputError(f"seed must be an integer in [0, 2**31), got {seed!r}")
        (q_start, start_inside), (q_goal, goal_inside) = self._joints("q_start", q_start), self._joints("q_goal", q_goal)
        if T_O_G is not None:
            T_O_G = check_poses("T_O_G", T_O_G)
            if T_O_G.shape != (7,):
                raise InputError(f"T_O_G must be one pose (7,), got shape {T_O_G.shape}")
        checks = _Checks(self.checker, T_O_G, self.config.clearance, np.stack([q_start, q_goal]))
        hit = checks.exact(checks.endpoints)
        calls, path = 0, None
        if hit[0] or not start_inside:
            status = "invalid_start"
        elif hit[1] or not goal_inside:
            status = "invalid_goal"
        else:
            path, calls = self._solve(q_start, q_goal, checks, int(seed))
            if path is None:
                tight = checks.tight()
                status = "tight_start" if tight[0] else "tight_goal" if tight[1] else "timeout"
            elif checks.clear(_interpolate(path, self.config.resolution)):
                status = "exact"
            else:
                path, status = None, "invalid_path"
        return PlanResult(success=path is not None, path=path, planning_time=time.perf_counter() - t0, calls=calls,
                          states_checked=checks.states, status=status)

    def _solve(self, q_start: np.ndarray, q_goal: np.ndarray, checks: _Checks, seed: int) -> tuple[np.ndarray | None, int]:
        """RRT-Connect, up to `attempts` solves: the (simplified) waypoints (K, dof) or None, and the solves made."""
        cfg, dof = self.config, len(q_start)
        with _ompl_quiet():
            ou.RNG.setSeed(seed + 1)  # OMPL refuses seed 0
            space = ob.RealVectorStateSpace(dof)
            bounds = ob.RealVectorBounds(dof)
            for j in range(dof):
                bounds.setLow(j, float(self.q_lower[j]))
                bounds.setHigh(j, float(self.q_upper[j]))
            space.setBounds(bounds)
            si = ob.SpaceInformation(space)
            si.setStateValidityChecker(lambda s: checks.clear(np.array([s[0:dof]])))
            if self.batched_edges:
                si.setMotionValidator(_EdgeValidator(si, checks, cfg.resolution, dof))
            else:  # OMPL's DiscreteMotionValidator at the same step: one validity call per state
                si.setStateValidityCheckingResolution(cfg.resolution / space.getMaximumExtent())
            planner = og.RRTConnect(si)
            planner.setRange(cfg.range)
            ss = og.SimpleSetup(si)
            ss.setPlanner(planner)
            start, goal = si.allocState(), si.allocState()
            start[0:dof], goal[0:dof] = q_start.tolist(), q_goal.tolist()
            ss.setStartAndGoalStates(start, goal)
            for calls in range(1, cfg.attempts + 1):
                if ss.solve(cfg.timeout) == ob.PlannerStatus.EXACT_SOLUTION:
                    break
                ss.clear()
            else:
                return None, calls
            if cfg.simplify:
                ss.simplifySolution()  # no duration: PathSimplifier.simplifyMax
            p = ss.getSolutionPath()
            return np.array([p.getState(k)[0:dof] for k in range(p.getStateCount())]), calls

    def trajectory(self, path, *, rate: float) -> tuple[np.ndarray, np.ndarray]:
        """`time_parameterize(path, v_max, a_max, rate)` within this planner's scaled limits."""
        return time_parameterize(path, self.v_max, self.a_max, rate)


def _trapezoid(tau: np.ndarray, accel: float, t_acc: float, v_peak: float, duration: float) -> np.ndarray:
    """Rest-to-rest progress s(tau) in [0, 1]: accelerate for t_acc, cruise at v_peak, decelerate to s(duration) = 1."""
    ramp_up = 0.5 * accel * tau**2
    cruise = 0.5 * accel * t_acc**2 + v_peak * (tau - t_acc)
    ramp_down = 1.0 - 0.5 * accel * (duration - tau) ** 2
    return np.where(tau < t_acc, ramp_up, np.where(tau > duration - t_acc, ramp_down, cruise))


def time_parameterize(path, v_max, a_max, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions along `path` sampled every 1/rate s, within the velocity and acceleration limits.

    The motion stops at every waypoint. Segment k, q = path[k] + s (path[k+1] - path[k]), runs the
    fastest rest-to-rest trapezoid (or triangle) in s whose speed and acceleration bounds keep every
    joint within v_max and a_max, then is slowed to a whole number of samples (time stretched by
    λ >= 1: velocities / λ, accelerations / λ²). Every waypoint is a sample; the last sample is
    exactly path[-1]; repeated waypoints take no time. Finite differences of the samples stay within
    the limits too (they average the continuous velocity and acceleration).

    Args:
        path: (K >= 1, dof) waypoints, rad.
        v_max: (dof,) velocity limits, rad/s, > 0.
        a_max: (dof,) acceleration limits, rad/s², > 0.
        rate: sample rate, Hz, > 0.

    Returns:
        t (T,) s from 0 at steps of 1/rate, and q (T, dof) rad.
    """
    path = np.asarray(path, np.float64)
    if path.ndim != 2 or len(path) == 0 or not np.isfinite(path).all():
        raise InputError(f"path must be (K >= 1, dof) finite joint positions (rad), got shape {path.shape}")
    dof = path.shape[1]
    v_max, a_max = np.asarray(v_max, np.float64), np.asarray(a_max, np.float64)
    for name, lim in (("v_max", v_max), ("a_max", a_max)):
        if lim.shape != (dof,) or not (np.isfinite(lim).all() and (lim > 0).all()):
            raise InputError(f"{name} must be {dof} finite limits > 0, got {lim!r}")
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"rate must be > 0 (Hz), got {rate!r}")
    q = [path[:1]]
    for a, b in pairwise(path):
        d = np.abs(b - a)
        moving = d > 0
        if not moving.any():
            continue
        speed, accel = np.min(v_max[moving] / d[moving]), np.min(a_max[moving] / d[moving])  # bounds on ds/dt, d²s/dt²
        t_acc = min(speed / accel, math.sqrt(1.0 / accel))  # reaches `speed`, or turns back at s = 1/2
        v_peak = accel * t_acc
        duration = 2.0 * t_acc + (1.0 - accel * t_acc**2) / v_peak
        n = max(1, math.ceil(duration * rate))
        s = _trapezoid(np.arange(1, n) * (duration / n), accel, t_acc, v_peak, duration)
        q += [a + s[:, None] * (b - a), b[None]]
    q = np.vstack(q)
    return np.arange(len(q)) / rate, q
