"""The per-candidate protocol of the executed simulation: IK gate, RRT-Connect transit, physics, outcome.

For one candidate (ᵂT_Oi, ᴼT_G, ᵂT_Of), after the batched IK gate (`sims.gate`) of its shard:

1. the gate fails → `ik_gate`, no planning;
2. the transit L(i) → L(f) between the gate's two branches is planned with RRT-Connect (`sims.planner`)
   with the held cuboid; its start or goal in collision or outside the joint limits → `plan_invalid` (at
   once, no solve); no path → `plan_timeout` (`plan_status` says why: "timeout", "tight_start",
   "tight_goal", "invalid_path");
3. in physics (`sims.world`), the object a free body held by friction only, from P(i) with open fingers:
   P(i)→G(i) on the gate's branch (a straight Cartesian line), close the gripper, G(i)→L(i), the planned
   transit, L(f)→P(f)→G(f), open the gripper, retreat G(f)→P(f), settle;
4. the outcome (`FAILURES`, first that applies):
   `physics_error` (a blow-up, NaN, or an exception in the candidate), `collision` (robot ↔ environment
   or robot self contact at any time, or object ↔ environment during the transit), `drop` (the object
   left the hand: more than `drop_distance` from where the grasp holds it, between G(i) and G(f)),
   `pose_error` (the object is not within `position_tol` / `angle_tol` of ᵂT_Of, or not resting, after
   settling), else success (the DESIGN.md rule).

Straight segments follow the gate's joint samples at `cartesian_speed` (slower where a joint's velocity
limit needs it) with a smooth start and stop; the transit is the planner's time-parameterised path.
Targets are at the control rate of `SimConfig`; the trajectory is recorded at that rate.
"""

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from warp_kernels import eval_fk
from wgp.fields import number
from wgp.config import config_section, read_toml
from wgp.errors import ConfigError
from wgp.context import RobotContext
from wgp.transforms import pose_inv, pose_mul, quat_angle

from .gate import GateResult, ik_gate
from .planner import Planner, PlannerConfig
from .world import CONTACT_OBJECT_ENV, CONTACT_ROBOT_ENV, CONTACT_SELF, SimConfig, World

__all__ = ["EXECUTOR_VERSION", "PHASES", "FAILURES", "RECORD_TYPES", "ExecConfig", "Executor", "exec_config_from_dict", "load_exec_config"]

EXECUTOR_VERSION = 2
"""Bumped whenever the same settings give another outcome (2: an invalid transit endpoint fails as plan_invalid at
once, a timeout names a tight endpoint); part of the identity of exec-sim and compare runs."""
PHASES = ("approach_i", "grip", "lift_i", "transit", "descend_f", "release", "retreat", "settle")
"""Phase of each control step of an executed trajectory (its index is stored)."""
FAILURES = ("none", "ik_gate", "plan_invalid", "plan_timeout", "collision", "drop", "pose_error", "physics_error")
"""Values of `failure`: why a candidate did not succeed ("none" = success)."""
_HELD = (PHASES.index("lift_i"), PHASES.index("transit"), PHASES.index("descend_f"))
_APPROACH_F = 4  # segment id of P(f) -> G(f) (`wgp.template.SEGMENTS`)


@dataclass(frozen=True, kw_only=True)
class ExecConfig:
    """Settings of the executed simulation: every value that changes an outcome (part of the run's identity)."""

    sim: SimConfig = field(default_factory=SimConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    cartesian_speed: float = 0.10
    """TCP speed along the straight segments (m/s), in (0, 1]."""
    finger_open: float = 0.04
    """Open finger joint position (m, each finger), in (0, 0.04]; closing commands 0 (squeeze)."""
    grip_time: float = 0.5
    """Time the fingers get to close, arm still (s), in (0, 5]: their target ramps from open to 0 (a squeeze)."""
    release_time: float = 0.4
    """Time the fingers get to open, arm still (s), in (0, 5]: their target ramps back to open."""
    settle_time: float = 0.5
    """Time after the retreat before the outcome is read (s), in (0, 5]."""
    position_tol: float = 0.02
    """Success: object position error (m), in (0, 1]."""
    angle_tol: float = math.radians(10.0)
    """Success: object orientation error (rad), in (0, π]."""
    rest_speed: float = 0.02
    """Resting: the object's mean speed over the last 0.1 s is below this (m/s), in (0, 1]."""
    drop_distance: float = 0.03
    """Drop: the held object is this far from where the grasp holds it (m), in (0, 1]."""

    def __post_init__(self):
        for name, hi in (("cartesian_speed", 1.0), ("finger_open", 0.04), ("grip_time", 5.0), ("release_time", 5.0),
                         ("settle_time", 5.0), ("position_tol", 1.0), ("angle_tol", math.pi), ("rest_speed", 1.0),
                         ("drop_distance", 1.0)):
            object.__setattr__(self, name, number(f"exec.{name}", getattr(self, name), 0.0, hi, open_lo=True))


def _smooth_follow(q: np.ndarray, duration: float, v_max: np.ndarray, rate: float) -> np.ndarray:
    """Joint samples (S, 7) followed in order with a smoothstep in time, at `rate` Hz -> (T, 7).

    Takes at least `duration` s, longer where a joint would exceed `v_max` (rad/s) at the smoothstep's
    peak speed (1.5 × the mean).
    """
    steps = np.abs(np.diff(q, axis=0))
    need = 1.5 * (len(q) - 1) * float((steps / v_max).max()) if len(q) > 1 else 0.0
    T = max(2, math.ceil(max(duration, need) * rate) + 1)
    u = np.linspace(0.0, 1.0, T)
    s = (3 * u**2 - 2 * u**3) * (len(q) - 1)
    k = np.minimum(s.astype(int), max(len(q) - 2, 0))
    w = (s - k)[:, None]
    return q[k] * (1 - w) + q[np.minimum(k + 1, len(q) - 1)] * w


def _empty_record(gate_ok: bool) -> dict:
    """An outcome record before planning (`RECORD_FIELDS`)."""
    return {"gate": gate_ok, "plan": False, "plan_status": "", "planner_calls": 0, "planning_time": 0.0, "plan_states": 0,
            "plan_waypoints": 0, "contact_robot_env": False, "contact_self": False, "contact_object_env": False,
            "e_t": math.nan, "e_R": math.nan, "resting": False, "success": False, "failure": "ik_gate", "error": None,
            "sim_time": 0.0, "physics_time": 0.0}


RECORD_TYPES = {k: pa.string() if k in ("failure", "error", "plan_status") else pa.bool_() if isinstance(v, bool)
                else pa.int64() if isinstance(v, int) else pa.float64() for k, v in _empty_record(False).items()}
"""Fields of an outcome record (`Executor.run`), in order, with their Arrow types."""


@dataclass
class _Plan:
    """Joint targets (T, 9) at the control rate and the phase of each step (T,)."""

    targets: list = field(default_factory=list)
    phases: list = field(default_factory=list)

    def add(self, q_arm: np.ndarray, finger, phase: str):
        """Arm targets (T, 7) with a finger target (scalar or (T,)), m per finger."""
        q_arm = np.atleast_2d(q_arm)
        fingers = np.broadcast_to(np.asarray(finger, np.float64).reshape(-1, 1), (len(q_arm), 2))
        self.targets.append(np.hstack([q_arm, fingers]))
        self.phases.append(np.full(len(q_arm), PHASES.index(phase), np.int8))

    def hold(self, q_arm: np.ndarray, finger_from: float, finger_to: float, seconds: float, rate: float, phase: str):
        """The arm still at q_arm (7,) while the finger target ramps linearly (no impact) over `seconds`."""
        n = max(1, round(seconds * rate))
        self.add(np.repeat(q_arm[None], n, axis=0), np.linspace(finger_from, finger_to, n), phase)

    def arrays(self):
        return np.vstack(self.targets).astype(np.float32), np.concatenate(self.phases)


class Executor:
    """What a worker builds once: the physics world and the planner, on the label context's robot and scene.

    Args:
        ctx: the run's robot context (`wgp.context.make_robot_context`): robot, collision checker, template.
        scene: the run's `wgp.scene.Scene`.
        config: ExecConfig.
        device: Warp device of the physics ("cpu": MuJoCo on the CPU).
    """

    def __init__(self, ctx: RobotContext, scene, config: ExecConfig = ExecConfig(), device: str = "cpu"):
        self.ctx, self.config = ctx, config
        self.world = World(scene, ctx.robot, config.sim, device=device)
        self.planner = Planner(ctx.checker, config.planner)
        self.rate = 1.0 / config.sim.control_dt  # Hz: control targets and recorded rows
        self._tool = ctx.chain.link_index(ctx.robot.tool_link)
        self._tcp = np.array([*ctx.robot.tcp_offset, 0.0, 0.0, 0.0, 1.0])

    def _tcp_poses(self, q_arm: np.ndarray) -> np.ndarray:
        """(T, 7) TCP poses in W of arm configurations (T, 7)."""
        body = eval_fk(self.ctx.chain, np.ascontiguousarray(q_arm, np.float32)).numpy()[:, self._tool]
        return pose_mul(body.astype(np.float64), self._tcp)

    def _follow(self, q: np.ndarray) -> np.ndarray:
        """A straight Cartesian segment's joint samples (S, 7), each ≤ one template step apart, timed at cartesian_speed."""
        duration = (len(q) - 1) * self.ctx.template.step_position / self.config.cartesian_speed
        return _smooth_follow(q, duration, self.planner.v_max, self.rate)

    def gate(self, T_W_Oi, T_O_G, T_W_Of) -> GateResult:
        """The IK gate of n candidates (`sims.gate.ik_gate`), poses (n, 7)."""
        return ik_gate(self.ctx, T_W_Oi, T_O_G, T_W_Of)

    def run(self, gate: GateResult, k: int, candidate: dict, seed: int) -> tuple[dict, dict | None]:
        """Execute row k of a batch's gate; returns (outcome record, trajectory or None).

        An exception anywhere in the candidate is its `physics_error` (the message in "error"), never the caller's.

        Args:
            gate: the batch's `gate` result.
            k: the row.
            candidate: "T_W_Oi", "T_O_G", "T_W_Of" (7,) of that row.
            seed: the planner's seed for this candidate, in [0, 2**31).
        """
        try:
            return self._run(gate, k, candidate, seed)
        except Exception as e:  # noqa: BLE001 - one candidate's crash is its recorded failure; the run goes on
            return {**_empty_record(bool(gate.ok[k])), "failure": "physics_error", "error": f"{type(e).__name__}: {e}"}, None

    def _run(self, gate: GateResult, k: int, candidate: dict, seed: int) -> tuple[dict, dict | None]:
        rec = _empty_record(bool(gate.ok[k]))
        if not rec["gate"]:
            return rec, None
        cfg = self.config
        q_pick = gate.q_pick[k, : gate.pick_count[k]].astype(np.float64)
        q_place = gate.q_place[k, : gate.place_count[k]].astype(np.float64)
        i_G = int(np.argmax(gate.pick_segment[k, : gate.pick_count[k]] == 1))  # G(i): the lift's first sample
        i_P = int(np.argmax(gate.place_segment[k, : gate.place_count[k]] == _APPROACH_F))  # P(f)
        T_O_G = np.asarray(candidate["T_O_G"], np.float64)
        plan = self.planner.plan(q_pick[-1], q_place[0], T_O_G=T_O_G, seed=seed)
        rec.update(plan=bool(plan.success), plan_status=plan.status, planner_calls=plan.calls, planning_time=plan.planning_time,
                   plan_states=plan.states_checked)
        if not plan.success:
            rec["failure"] = "plan_invalid" if plan.status in ("invalid_start", "invalid_goal") else "plan_timeout"
            return rec, None
        rec["plan_waypoints"] = len(plan.path)
        _, transit = self.planner.trajectory(plan.path, rate=self.rate)

        open_, shut = cfg.finger_open, 0.0
        p = _Plan()
        p.add(self._follow(q_pick[: i_G + 1]), open_, "approach_i")
        p.hold(q_pick[i_G], open_, shut, cfg.grip_time, self.rate, "grip")
        p.add(self._follow(q_pick[i_G:]), shut, "lift_i")
        p.add(transit, shut, "transit")
        p.add(self._follow(q_place), shut, "descend_f")
        p.hold(q_place[-1], shut, open_, cfg.release_time, self.rate, "release")
        p.add(self._follow(q_place[i_P:][::-1]), open_, "retreat")
        p.hold(q_place[i_P], open_, open_, cfg.settle_time, self.rate, "settle")
        targets, phases = p.arrays()

        t0 = time.perf_counter()
        self.world.reset(targets[0], np.asarray(candidate["T_W_Oi"], np.float64))
        roll = self.world.run(targets)
        rec["physics_time"] = time.perf_counter() - t0
        rec["sim_time"] = len(targets) / self.rate
        traj = {"phase": phases[: len(roll.q)], "q": roll.q, "q_target": roll.q_target, "object_pose": roll.object_pose,
                "contacts": roll.contacts}
        if roll.blew_up:
            rec["failure"] = "physics_error"
            return rec, traj
        rec.update(self._outcome(roll, phases, T_O_G, np.asarray(candidate["T_W_Of"], np.float64)))
        return rec, traj

    def _outcome(self, roll, phases: np.ndarray, T_O_G: np.ndarray, T_W_Of: np.ndarray) -> dict:
        """Contacts, drop, final pose error and the failure of a finished rollout."""
        cfg = self.config
        c = roll.contacts
        robot_env = bool((c & CONTACT_ROBOT_ENV).any())
        self_ = bool((c & CONTACT_SELF).any())
        object_env = bool((c[phases == PHASES.index("transit")] & CONTACT_OBJECT_ENV).any())
        held = np.isin(phases, _HELD)
        expect = pose_mul(self._tcp_poses(roll.q[held, :7]), pose_inv(T_O_G))  # where the grasp holds the object
        drift = np.linalg.norm(roll.object_pose[held, :3] - expect[:, :3], axis=1)
        dropped = bool(drift.size and drift.max() > cfg.drop_distance)
        final = roll.object_pose[-1].astype(np.float64)
        e_t = float(np.linalg.norm(final[:3] - T_W_Of[:3]))
        e_R = float(quat_angle(final[3:], T_W_Of[3:]))
        window = max(2, round(0.1 * self.rate))
        tail = roll.object_pose[-window:, :3].astype(np.float64)
        speed = np.linalg.norm(tail[-1] - tail[0]) / ((len(tail) - 1) / self.rate)
        resting = bool(speed < cfg.rest_speed)
        if robot_env or self_ or object_env:
            failure = "collision"
        elif dropped:
            failure = "drop"
        elif e_t > cfg.position_tol or e_R > cfg.angle_tol or not resting:
            failure = "pose_error"
        else:
            failure = "none"
        return {"contact_robot_env": robot_env, "contact_self": self_, "contact_object_env": object_env, "e_t": e_t,
                "e_R": e_R, "resting": resting, "success": failure == "none", "failure": failure}


def exec_config_from_dict(values: dict) -> ExecConfig:
    """An ExecConfig from a dict in the TOML layout: top-level ExecConfig fields, [sim] and [planner] tables."""
    sections = {"sim": SimConfig, "planner": PlannerConfig}
    names = {f.name for f in dataclasses.fields(ExecConfig)}
    kwargs = {}
    for key, value in values.items():
        if key in sections:
            kwargs[key] = config_section(key, sections[key], value)
        elif key in names:
            kwargs[key] = value
        else:
            raise ConfigError(f"exec config keys must be one of {', '.join(sorted(names - set(sections)))}, [sim], [planner], got {key!r}")
    return ExecConfig(**kwargs)


def load_exec_config(path) -> ExecConfig:
    """The ExecConfig of a TOML file, or the defaults where `path` is None."""
    return ExecConfig() if path is None else exec_config_from_dict(read_toml(path))
