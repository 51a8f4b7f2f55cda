"""The executed-simulation world: one Newton model of the Panda, the pedestals, table and ground, and the cuboid.

The model is built once per `World` and reused for every candidate: `reset` writes the joint
positions and the object pose into the physics state (no rebuild), `run` steps the physics under
joint targets and records one row per control step::

    world = World(build_scene())                  # ~2 s on the CPU
    world.reset(q0, T_W_O)                        # q0: (9,) arm 7 (rad) + fingers 2 (m); < 1 ms
    rollout = world.run(targets)                  # (T, 9) targets at 50 Hz -> Rollout of T rows

Physics (DESIGN.md, "Facts measured"): Newton's `SolverMuJoCo` (MuJoCo's C library on the CPU,
MuJoCo-Warp on CUDA) with MuJoCo's own collision detection, an elliptic friction cone, impratio 100,
the implicitfast integrator, 50 solver and line-search iterations, dt = 1/1000 s.

Stepping (`SimConfig.stepping`): Newton builds the MuJoCo model (URDF, actuators and gains, gravity
compensation, collision filters) and maps joint targets to MuJoCo's controls. On the CPU `run` then
steps MuJoCo's C library directly, with the controls Newton's mapping gives for each physics step's
interpolated target (the mapping is affine; it is read once at construction through
`control.joint_target_q` / `joint_target_qd` and `SolverMuJoCo.step`). That skips Newton's seven
Warp launches and float32 state round trip per physics step: 12x faster on executed candidates
(bench/exec_sim.py), within 1e-4 rad and 0.1 mm of stepping through `SolverMuJoCo.step` on a grasp
and lift (tests/test_sim_world.py; a friction grasp that slips can end millimetres apart). "newton" steps through `SolverMuJoCo.step` every physics step, the path
MuJoCo-Warp takes on CUDA.

- Robot: the URDF of `robot` without its visuals (`Robot.collision_urdf()`: collision geometry only, as Newton
  would otherwise load every visual mesh; fixed base at the world origin, as in `wgp.robot`).
  Each arm and finger joint has MuJoCo position and velocity actuators (Newton's POSITION_VELOCITY
  target mode) with the config's gains ke, kd: torque = ke (q_target - q) + kd (qd_target - qd), the
  sum clamped to the joint's effort limit (the URDF's for the arm, `finger_effort` for the fingers).
  `run` interpolates each control row linearly over its physics steps and feeds the matching
  constant velocity forward, so a ramp is tracked without the ke / kd lag of a pure PD. The two
  fingers are independent prismatic joints (Newton does not turn the URDF's mimic tag into a
  constraint); commanding them to 0 squeezes with `finger_effort` each.
- Gravity compensation: MuJoCo's per-body `gravcomp` = 1 on every robot link (Newton's
  `mujoco:gravcomp` attribute) with `actuatorgravcomp` on the arm joints (`mujoco:jnt_actgravcomp`):
  MuJoCo adds the links' gravity torques (not a held object's) to the arm's actuator forces, inside
  their effort limits, as the robot's own controller does.
- Self-collision is simulated, except between the robot's allowed pairs (SRDF `disable_collisions`
  and parent-child links), which are filtered out of the model.
- Environment: the pedestals and the table slab as static boxes, a ground plane at `ground_z`.
- Object: the cuboid as a free box of `object_density`, with torsional friction `torsional_friction`
  on its contacts (MuJoCo condim 4; MuJoCo takes the larger condim of a pair). Every shape has friction `friction` and
  MuJoCo's default soft contact (solref 0.02 s, damping ratio 1): a resting or squeezed contact
  sinks a fraction of a millimetre, an arm driven into a pedestal with full torque some centimetres.

Contacts are generated inside MuJoCo. After every physics step the contacts in MuJoCo's data
(`mjData.contact`, MuJoCo-Warp's `Data.contact` on CUDA) with a signed distance <= `contact_dist`
are mapped MuJoCo geom -> Newton shape -> body -> `CONTACT_*` kind by a table built once, and OR-ed
into the control step's bitmask.
"""

from dataclasses import dataclass, replace

import numpy as np
import warp as wp

from wgp.fields import integer, number, numbers
from wgp.errors import ConfigError, InputError
from wgp.robot import Robot, load_robot
from wgp.transforms import check_poses

__all__ = [
    "CONTACT_FINGER_OBJECT",
    "CONTACT_OBJECT_ENV",
    "CONTACT_ROBOT_ENV",
    "CONTACT_ROBOT_OBJECT",
    "CONTACT_SELF",
    "Rollout",
    "SimConfig",
    "World",
]

CONTACT_ROBOT_ENV = 1
"""A robot link (not the fixed base) touches a pedestal, the table or the ground."""
CONTACT_SELF = 2
"""Two robot links touch that are neither adjacent nor an allowed (SRDF) pair."""
CONTACT_OBJECT_ENV = 4
"""The object touches a pedestal, the table or the ground."""
CONTACT_FINGER_OBJECT = 8
"""The hand or a finger (the tool link and the links below it) touches the object."""
CONTACT_ROBOT_OBJECT = 16
"""Another robot link (an arm link) touches the object."""

_MAX_SPEED = 50.0  # rad/s or m/s: any joint or object velocity coordinate above this is a blow-up
_MAX_DISTANCE = 5.0  # m: an object centre farther from the origin than this is a blow-up
_ENV, _OBJECT = "<environment>", "<object>"  # contact partners that are not robot links


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Settings of the physics world. SI units; the defaults held a friction grasp (DESIGN.md)."""

    dt: float = 1.0 / 1000.0
    """Physics step (s), in (0, 0.01]. Halving 1/1000 changed 1 of 100 executed outcomes (1/500: 2 of 100; BENCHMARKS.md)."""
    control_substeps: int = 20
    """Physics steps per control target, in [1, 1000]; control and record rate = 1 / (dt * control_substeps) (50 Hz)."""
    arm_ke: tuple[float, ...] = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)
    """Position gain of each arm joint (N·m/rad), one per arm joint, each in [0, 1e6]."""
    arm_kd: tuple[float, ...] = (450.0, 450.0, 350.0, 350.0, 200.0, 200.0, 200.0)
    """Velocity gain of each arm joint (N·m·s/rad), one per arm joint, each in [0, 1e5]."""
    finger_ke: float = 1000.0
    """Position gain of each finger joint (N/m), in [0, 1e6]. 1000 (with closing commanded to 0) squeezes at the
    20 N effort limit; DESIGN.md's 200 (≈ 5 N on the cuboid's 0.051 m side) let 7 of 17 side grasps slip out."""
    finger_kd: float = 40.0
    """Velocity gain of each finger joint (N·s/m), in [0, 1e5]."""
    finger_effort: float = 20.0
    """Force limit of each finger joint (N), in (0, 1000]: the squeeze of a finger commanded to 0."""
    friction: float = 1.0
    """Coulomb friction coefficient of every shape, in [0, 5]."""
    torsional_friction: float = 0.01
    """Torsional friction of the cuboid's contacts (m, MuJoCo condim 4), in [0, 0.1]: without it a two-finger
    grasp off the centre of mass swings freely about the closing axis (point contacts carry no twist)."""
    object_density: float = 300.0
    """Density of the cuboid (kg/m³), in (0, 20000]: 300 makes the 14.3 × 9.15 × 5.1 cm cuboid 0.2 kg."""
    gravity_compensation: bool = True
    """Compensate the robot links' weight in the arm actuators (MuJoCo gravcomp)."""
    contact_gap: float = 0.002
    """Distance (m) within which MuJoCo's collision detection reports a pair, in [0, 0.1]; a wider gap finds
    more (inactive) pairs and costs time."""
    contact_dist: float = 0.0
    """A MuJoCo contact counts in the bitmask where its signed distance is at most this (m), in [-0.01, contact_gap]."""
    iterations: int = 50
    """MuJoCo constraint-solver iterations, in [1, 1000]."""
    ls_iterations: int = 50
    """MuJoCo line-search iterations, in [1, 1000]."""
    impratio: float = 100.0
    """Ratio of frictional to normal constraint impedance, in [1, 1e4] (high: little slip in a grasp)."""
    cone: str = "elliptic"
    """Friction cone, "elliptic" or "pyramidal"."""
    integrator: str = "implicitfast"
    """MuJoCo integrator: "implicitfast", "implicit" or "euler"."""
    stepping: str = "auto"
    """How `World.run` advances the physics: "mujoco" steps MuJoCo's C library directly (CPU only; about 12x
    faster, one Python call per physics step instead of Newton's Warp launches), "newton" calls
    `SolverMuJoCo.step` every physics step (CPU or CUDA, MuJoCo-Warp), "auto" takes "mujoco" on the CPU and
    "newton" on CUDA. Both feed the same targets through Newton's control mapping (tests/test_sim_world.py)."""

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)
        set_("dt", number("sim.dt", self.dt, 0.0, 0.01, "s", open_lo=True))
        set_("control_substeps", integer("sim.control_substeps", self.control_substeps, 1, 1000))
        set_("arm_ke", numbers("sim.arm_ke", self.arm_ke, 0.0, 1e6, "N·m/rad", nonempty=True))
        set_("arm_kd", numbers("sim.arm_kd", self.arm_kd, 0.0, 1e5, "N·m·s/rad", size=len(self.arm_ke)))
        set_("finger_ke", number("sim.finger_ke", self.finger_ke, 0.0, 1e6, "N/m"))
        set_("finger_kd", number("sim.finger_kd", self.finger_kd, 0.0, 1e5, "N·s/m"))
        set_("finger_effort", number("sim.finger_effort", self.finger_effort, 0.0, 1000.0, "N", open_lo=True))
        set_("friction", number("sim.friction", self.friction, 0.0, 5.0))
        set_("torsional_friction", number("sim.torsional_friction", self.torsional_friction, 0.0, 0.1, "m"))
        set_("object_density", number("sim.object_density", self.object_density, 0.0, 20000.0, "kg/m³", open_lo=True))
        if not isinstance(self.gravity_compensation, bool):
            raise ConfigError(f"sim.gravity_compensation must be True or False, got {self.gravity_compensation!r}")
        set_("contact_gap", number("sim.contact_gap", self.contact_gap, 0.0, 0.1, "m"))
        set_("contact_dist", number("sim.contact_dist", self.contact_dist, -0.01, self.contact_gap, "m"))
        set_("iterations", integer("sim.iterations", self.iterations, 1, 1000))
        set_("ls_iterations", integer("sim.ls_iterations", self.ls_iterations, 1, 1000))
        set_("impratio", number("sim.impratio", self.impratio, 1.0, 1e4))
        for name, allowed in (
            ("cone", ("elliptic", "pyramidal")),
            ("integrator", ("implicitfast", "implicit", "euler")),
            ("stepping", ("auto", "mujoco", "newton")),
        ):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"sim.{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")

    @property
    def control_dt(self) -> float:
        """Duration of one control step (s)."""
        return self.dt * self.control_substeps


@dataclass
class Rollout:
    """What `World.run` recorded, one row per control step (at the end of the step).

    Attributes:
        q: (T, 9) float32 joint positions, the arm's 7 (rad) then the 2 fingers (m).
        q_target: (T, 9) float32 joint targets commanded during each step (the input rows).
        object_pose: (T, 7) float32 object pose T_W_O [x, y, z, qx, qy, qz, qw].
        contacts: (T,) int32 bitmask of the `CONTACT_*` kinds seen during each step (any physics step).
        blew_up: True where the physics diverged (NaN/inf, a speed above 50 m/s or rad/s, the object
            beyond 5 m, or MuJoCo's own instability reset); the rows then stop before the bad step.
    """

    q: np.ndarray
    q_target: np.ndarray
    object_pose: np.ndarray
    contacts: np.ndarray
    blew_up: bool

    def __len__(self) -> int:
        return len(self.q)


class World:
    """A Newton model of the scene built once; `reset` and `run` it for each candidate.

    Args:
        scene: a `wgp.scene.Scene` (pedestals, table, ground height, cuboid size).
        robot: a `wgp.robot.Robot` (default `load_robot()`, the Panda).
        config: `SimConfig`.
        device: Warp device: "cpu" runs MuJoCo's C library, a CUDA device MuJoCo-Warp.
    """

    def __init__(self, scene, robot: Robot | None = None, config: SimConfig = SimConfig(), device="cpu"):
        import newton

        robot = load_robot() if robot is None else robot
        if len(config.arm_ke) != len(robot.arm_joints):
            raise ConfigError(f"sim.arm_ke must have one gain per arm joint ({len(robot.arm_joints)}), got {len(config.arm_ke)}")
        self.scene, self.robot, self.config = scene, robot, config
        self.device = wp.get_device(device)
        if config.stepping == "mujoco" and not self.device.is_cpu:
            raise ConfigError(f"sim.stepping must be 'newton' or 'auto' on {self.device} ('mujoco' runs on the CPU only), got 'mujoco'")
        builder = newton.ModelBuilder()
        newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
        shape_cfg = newton.ModelBuilder.ShapeConfig(mu=config.friction, gap=config.contact_gap)
        builder.default_shape_cfg = shape_cfg
        builder.add_urdf(robot.collision_urdf(), floating=False, enable_self_collisions=True)
        robot_bodies = builder.body_count
        link = {builder.body_label[b].rsplit("/", 1)[-1]: b for b in range(robot_bodies)}
        joint = {label.rsplit("/", 1)[-1]: j for j, label in enumerate(builder.joint_label)}
        names = (*robot.arm_joints, *robot.finger_joints)
        self._q_index = np.array([builder.joint_q_start[joint[n]] for n in names])  # (9,) into joint_q
        self._qd_index = np.array([builder.joint_qd_start[joint[n]] for n in names])
        dof = self._qd_index
        n_arm = len(robot.arm_joints)
        for k, d in enumerate(dof):
            arm = k < n_arm
            builder.joint_target_mode[d] = int(newton.JointTargetMode.POSITION_VELOCITY)
            builder.joint_target_ke[d] = config.arm_ke[k] if arm else config.finger_ke
            builder.joint_target_kd[d] = config.arm_kd[k] if arm else config.finger_kd
            if not arm:
                builder.joint_effort_limit[d] = config.finger_effort
        if config.gravity_compensation:
            builder.custom_attributes["mujoco:gravcomp"].values = {b: 1.0 for b in range(robot_bodies)}
            builder.custom_attributes["mujoco:jnt_actgravcomp"].values = {int(d): True for d in dof[:n_arm]}
        allowed = set(robot.allowed_collisions) | {frozenset((j.parent, j.child)) for j in robot.joints}
        shapes_of = {}
        for s, b in enumerate(builder.shape_body):
            shapes_of.setdefault(b, []).append(s)
        for a, b in (tuple(pair) for pair in allowed):
            for sa in shapes_of.get(link[a], []):
                for sb in shapes_of.get(link[b], []):
                    builder.add_shape_collision_filter_pair(sa, sb)

        centers, half = scene.environment_boxes()
        for c, h in zip(centers, half):
            builder.add_shape_box(-1, xform=wp.transform(wp.vec3(*c), wp.quat_identity()), hx=h[0], hy=h[1], hz=h[2])
        builder.add_ground_plane(height=float(scene.ground_z))
        self._object_body = builder.add_body(label="object")
        sx, sy, sz = (0.5 * float(v) for v in scene.cuboid_size)
        obj = builder.add_shape_box(self._object_body, hx=sx, hy=sy, hz=sz,
                                    cfg=replace(shape_cfg, density=config.object_density, mu_torsional=config.torsional_friction))
        builder.custom_attributes["mujoco:condim"].values = {obj: 4}  # sliding + torsional friction on its contacts
        self._object_q = builder.joint_q_start[-1]  # the object's free joint: [x, y, z, qx, qy, qz, qw]

        self.model = builder.finalize(device=self.device)
        self._solver = newton.solvers.SolverMuJoCo(
            self.model,
            use_mujoco_cpu=self.device.is_cpu,
            cone=config.cone,
            impratio=config.impratio,
            integrator=config.integrator,
            iterations=config.iterations,
            ls_iterations=config.ls_iterations,
        )
        self._state, self._next = self.model.state(), self.model.state()
        self._control = self.model.control()
        self._joint_q = self.model.joint_q.numpy().copy()  # (coords,) host buffer of positions / targets
        self._joint_qd = np.zeros(self.model.joint_dof_count, np.float32)  # (dofs,) host buffer of target velocities
        self._pair_bits = self._contact_table(link, allowed)
        self._q_lower = self.model.joint_limit_lower.numpy()[self._qd_index]
        self._q_upper = self.model.joint_limit_upper.numpy()[self._qd_index]
        self._direct = self.device.is_cpu and config.stepping != "newton"
        if self._direct:
            mj_q = self._solver.mj_q_start.numpy()  # (joints,) MuJoCo qpos address of each Newton joint
            self._mj_q = mj_q[[joint[n] for n in names]]  # (9,) qpos = qvel address of the arm and finger joints
            self._mj_object = int(mj_q[-1])  # the object's free joint: [x, y, z, qw, qx, qy, qz] in qpos
            self._solver.mj_model.opt.timestep = config.dt
            self._ctrl = self._control_map()
        self._target = None  # (9,) last commanded target, set by reset
        self._diverged = False

    def _control_map(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Newton's joint-target -> MuJoCo ctrl mapping as (c, A, B): ctrl = c + A q_target + B qd_target.

        Read once by stepping Newton's own control path (`control.joint_target_q` / `joint_target_qd` ->
        `SolverMuJoCo.step` -> `mjData.ctrl`) with unit targets; the mapping is affine (position actuators take
        the target plus the joint's reference, velocity actuators the target velocity). Shapes (nu,), (nu, 9), (nu, 9).
        """
        def ctrl(q, qd):
            self._joint_q[self._q_index], self._joint_qd[self._qd_index] = q, qd
            self._control.joint_target_q.assign(self._joint_q)
            self._control.joint_target_qd.assign(self._joint_qd)
            self._solver.step(self._state, self._next, self._control, None, self.config.dt)
            return self._solver.mj_data.ctrl.astype(np.float64)

        n = len(self._q_index)
        eye, zero = np.eye(n), np.zeros(n)
        c = ctrl(zero, zero)
        A = np.stack([ctrl(e, zero) - c for e in eye], axis=1)
        B = np.stack([ctrl(zero, e) - c for e in eye], axis=1)
        self._joint_qd[:] = 0.0
        return c, A, B

    def _contact_table(self, link: dict, allowed: set) -> np.ndarray:
        """(ngeom, ngeom) int32 `CONTACT_*` bit of a contact between two MuJoCo geoms (0: does not count)."""
        robot = self.robot
        children = {}
        for j in robot.joints:
            children.setdefault(j.parent, []).append(j.child)
        gripper, todo = set(), [robot.tool_link]
        while todo:  # the tool link and every link below it
            name = todo.pop()
            gripper.add(name)
            todo += children.get(name, [])

        def bit(a: str, b: str) -> int:
            if {a, b} == {_OBJECT, _ENV}:
                return CONTACT_OBJECT_ENV
            if _ENV in (a, b):
                other = b if a == _ENV else a
                return 0 if other in (_ENV, robot.root_link) else CONTACT_ROBOT_ENV  # the base stands on the ground
            if _OBJECT in (a, b):
                other = b if a == _OBJECT else a
                return CONTACT_FINGER_OBJECT if other in gripper else CONTACT_ROBOT_OBJECT
            return CONTACT_SELF if a != b and frozenset((a, b)) not in allowed else 0

        shape = self._solver.mjc_geom_to_newton_shape.numpy()[0]  # (ngeom,) Newton shape of each MuJoCo geom
        name_of = {b: n for n, b in link.items()} | {self._object_body: _OBJECT, -1: _ENV}
        who = [name_of[int(b)] for b in self.model.shape_body.numpy()[shape]]
        return np.array([[bit(a, b) for b in who] for a in who], dtype=np.int32)

    def _contact_bits(self) -> int:
        """Bitmask of the contacts MuJoCo used in the last physics step."""
        if self.device.is_cpu:
            contact = self._solver.mj_data.contact
            geom, dist = contact.geom, contact.dist
        else:
            data = self._solver.mjw_data
            n = int(data.nacon.numpy()[0])
            geom, dist = data.contact.geom.numpy()[:n], data.contact.dist.numpy()[:n]
        bits = self._pair_bits[geom[:, 0], geom[:, 1]][dist <= self.config.contact_dist]
        return int(np.bitwise_or.reduce(bits, initial=0))

    def _mujoco_reset_count(self, clear: bool = False) -> int:
        """How often MuJoCo (CPU) reset its data on a NaN/huge position, velocity or acceleration; 0 on CUDA."""
        if not self.device.is_cpu:
            return 0
        import mujoco

        w = self._solver.mj_data.warning
        kinds = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)
        count = sum(int(w[k].number) for k in kinds)
        if clear:
            for k in kinds:
                w[k].number = 0
        return count

    def reset(self, q, T_W_O) -> None:
        """Put the robot at rest at `q` holding targets `q`, and the object at rest at `T_W_O`.

        Args:
            q: (9,) the arm's 7 joint positions (rad) and the 2 finger positions (m), within the joint limits.
            T_W_O: (7,) object pose [x, y, z, qx, qy, qz, qw] in the world frame (m).
        """
        import newton

        q = self._joints("q", q, rows=False)
        if np.any(q < self._q_lower - 1e-6) or np.any(q > self._q_upper + 1e-6):
            raise InputError(f"q must be within the joint limits [{self._q_lower.round(4)}, {self._q_upper.round(4)}], got {q.round(4)}")
        T = check_poses("T_W_O", T_W_O)
        if T.shape != (7,):
            raise InputError(f"T_W_O must have shape (7,), got {T.shape}")
        pose = np.concatenate([T[:3], T[3:] / np.linalg.norm(T[3:])])
        if self._direct:
            data = self._solver.mj_data
            data.qvel[:] = 0.0
            data.qpos[self._mj_q] = q
            data.qpos[self._mj_object : self._mj_object + 7] = np.r_[pose[:3], pose[6], pose[3:6]]  # quaternion w first
        else:
            jq = self._joint_q
            jq[self._q_index] = q
            jq[self._object_q : self._object_q + 7] = pose
            self._state.joint_q.assign(jq)
            self._state.joint_qd.zero_()
            newton.eval_fk(self.model, self._state.joint_q, self._state.joint_qd, self._state)
            self._control.joint_target_q.assign(jq)
            self._control.joint_target_qd.zero_()
        self._solver.reset(self._state, flags=0)  # clears MuJoCo's warm start, controls and applied forces only
        self._target = q
        self._diverged = False

    def run(self, targets) -> Rollout:
        """Track `targets` at the control rate, linearly interpolating each row from the previous target.

        Row t is reached at the end of control step t; its `control_substeps` physics steps move the
        target linearly from row t - 1 (the last target of the previous run, or the reset `q`).

        Args:
            targets: (T, 9) joint targets, the arm's 7 (rad) then the 2 fingers (m).

        Returns:
            `Rollout` of up to T rows; fewer, with `blew_up`, where the physics diverged (reset before the next run).
        """
        if self._target is None:
            raise InputError("World.run needs a World.reset first")
        targets = self._joints("targets", targets, rows=True)
        T, n = len(targets), self.config.control_substeps
        q_out = np.full((T, len(self._q_index)), np.nan, np.float32)
        pose_out = np.full((T, 7), np.nan, np.float32)
        bits_out = np.zeros(T, np.int32)
        done, diverged = 0, self._diverged
        alpha = (np.arange(1, n + 1) / n)[:, None]
        self._mujoco_reset_count(clear=True)
        for t in range(T if not diverged else 0):
            path = self._target + alpha * (targets[t] - self._target)  # (n, 9)
            bits = self._advance(path, (targets[t] - self._target) / self.config.control_dt)
            self._target = targets[t]
            q, pose, coords, speeds = self._read_state()
            if (
                not (np.isfinite(coords).all() and np.isfinite(speeds).all())
                or np.abs(speeds).max() > _MAX_SPEED
                or np.linalg.norm(pose[:3]) > _MAX_DISTANCE
                or self._mujoco_reset_count() > 0
            ):
                diverged = True
                break
            q_out[t], pose_out[t], bits_out[t] = q, pose, bits
            done = t + 1
        self._diverged = diverged
        return Rollout(q=q_out[:done], q_target=targets[:done].astype(np.float32), object_pose=pose_out[:done],
                       contacts=bits_out[:done], blew_up=diverged)

    def _joints(self, name: str, value, *, rows: bool) -> np.ndarray:
        """`value` as finite float64 joint values, (T, 9) where `rows` else (9,)."""
        arr = np.asarray(value, dtype=np.float64)
        width = len(self._q_index)
        if arr.ndim != (2 if rows else 1) or arr.shape[-1] != width:
            want = f"(T, {width})" if rows else f"({width},)"
            raise InputError(f"{name} must have shape {want}: the arm joints (rad) then the fingers (m), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise InputError(f"{name} must be finite, got NaN or inf")
        return arr

    def _advance(self, path: np.ndarray, qd: np.ndarray) -> int:
        """Run one physics step per row of `path` (n, 9) with target velocity `qd` (9,); returns the contact bits."""
        bits = 0
        if self._direct:
            import mujoco

            model, data = self._solver.mj_model, self._solver.mj_data
            c, A, B = self._ctrl
            for ctrl in c + path @ A.T + qd @ B.T:  # (n, nu)
                data.ctrl[:] = ctrl
                mujoco.mj_step(model, data)
                bits |= self._contact_bits()
            return bits
        self._joint_qd[self._qd_index] = qd
        self._control.joint_target_qd.assign(self._joint_qd)
        for row in path:
            self._joint_q[self._q_index] = row
            self._control.joint_target_q.assign(self._joint_q)
            self._solver.step(self._state, self._next, self._control, None, self.config.dt)
            self._state, self._next = self._next, self._state
            bits |= self._contact_bits()
        return bits

    def _read_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(q (9,), object pose (7,) [x, y, z, qx, qy, qz, qw], all coordinates, all velocities) now."""
        if self._direct:
            data, o = self._solver.mj_data, self._mj_object
            pose = np.r_[data.qpos[o : o + 3], data.qpos[o + 4 : o + 7], data.qpos[o + 3]]
            return data.qpos[self._mj_q].copy(), pose, data.qpos, data.qvel
        jq, jqd = self._state.joint_q.numpy(), self._state.joint_qd.numpy()
        return jq[self._q_index], jq[self._object_q : self._object_q + 7], jq, jqd

    def object_pose(self) -> np.ndarray:
        """(7,) current object pose T_W_O [x, y, z, qx, qy, qz, qw] (m)."""
        return self._read_state()[1].astype(np.float64)

    def joint_q(self) -> np.ndarray:
        """(9,) current joint positions, the arm's 7 (rad) then the 2 fingers (m)."""
        return self._read_state()[0].astype(np.float64)
