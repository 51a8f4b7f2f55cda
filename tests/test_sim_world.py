"""sims.world: the Newton/MuJoCo world on hand-made cases with known answers (real physics, no mocks).

Each case runs a second or two of simulated time on one `World` per device, reset between cases.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import DEVICES

from sims.world import (
    CONTACT_FINGER_OBJECT,
    CONTACT_OBJECT_ENV,
    CONTACT_ROBOT_ENV,
    CONTACT_ROBOT_OBJECT,
    CONTACT_SELF,
    SimConfig,
    World,
)
from warp_kernels.ik import IKConfig, solve_ik, solve_ik_path
from wgp.errors import ConfigError, InputError
from wgp.grasps import generate_grasps
from wgp.scene import build_scene
from wgp.template import TemplateConfig, template_path

_OPEN = 0.04  # m, each finger fully open
_HOME = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])  # rad: the hand high above the pedestals
_DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # tool +Z pointing down (half a turn about world X)
_FRONT, _SIDE = 16, 0  # pedestals at (0.5, -0.1) in front of the robot and at (-0.1, -0.5) beside its base
_ROBOT_HITS = CONTACT_ROBOT_ENV | CONTACT_SELF | CONTACT_ROBOT_OBJECT


@pytest.fixture(scope="module")
def scene():
    return build_scene()


# MuJoCo stepped directly (the CPU default) and Newton's SolverMuJoCo.step every physics step (CPU and CUDA)
_WORLDS = [("cpu", "mujoco")] + [(d, "newton") for d in DEVICES]


@pytest.fixture(scope="module", params=_WORLDS, ids=lambda p: "-".join(p))
def world(request, scene, robot):
    """One world per device and stepping, reused by every case (each starts with `reset`)."""
    device, stepping = request.param
    return World(scene, robot, SimConfig(stepping=stepping), device=device)


def _rows(q_a, q_b, steps: int) -> np.ndarray:
    """(steps, n) joint targets from q_a (excluded) to q_b (included) in equal steps."""
    a = np.arange(1, steps + 1)[:, None] / steps
    return np.asarray(q_a) + a * (np.asarray(q_b) - np.asarray(q_a))


def _hold(q, steps: int) -> np.ndarray:
    return np.tile(q, (steps, 1))


def _fingers(q_arm, opening) -> np.ndarray:
    """(9,) arm joints with both fingers at `opening` (m each)."""
    return np.r_[q_arm, opening, opening]


def _ik(robot, chain, poses) -> np.ndarray:
    """(n, 7) IK solutions of tool poses (n, 7); every one must solve."""
    res = solve_ik(chain, np.asarray(poses), link=robot.tool_link, offset=robot.tcp_offset, config=IKConfig()).numpy()
    assert res["success"].all(), f"IK failed for {poses}"
    return res["q"].astype(np.float64)


def test_resting_object_stays_put(world, scene):
    T_W_O = scene.object_pose(_FRONT, 1, 0.3)  # standing on its -X face
    world.reset(_fingers(_HOME, _OPEN), T_W_O)
    r = world.run(_hold(_fingers(_HOME, _OPEN), 50))  # 1 s
    assert not r.blew_up and len(r) == 50
    drift = np.linalg.norm(r.object_pose[:, :3] - T_W_O[:3], axis=1).max()
    assert drift < 1e-3, f"the resting object drifted {drift * 1e3:.2f} mm"
    assert np.abs(np.abs(r.object_pose[-1, 3:] @ T_W_O[3:]) - 1.0) < 1e-5, "the resting object turned"
    assert (r.contacts == CONTACT_OBJECT_ENV).all(), f"contacts {np.unique(r.contacts)}: want only object-environment"
    np.testing.assert_allclose(world.object_pose(), r.object_pose[-1], atol=1e-6)
    np.testing.assert_allclose(world.joint_q(), r.q[-1], atol=1e-6)


def _grasp_and_lift(scene, robot, chain):
    """A top-down grasp of the cuboid on the front pedestal: (q0 (9,), T_W_O (7,), targets (T, 9), lift rows)."""
    T_W_O = scene.object_pose(_FRONT, 1, 0.3)  # on its -X face: the +X face is on top
    grasps = generate_grasps()
    pick = np.flatnonzero((grasps.face == 0) & (grasps.u_frac == 0.5) & (grasps.v_frac == 0.5) & (grasps.roll == 0.0))
    T_O_G = grasps.T_O_G[pick[0]]
    path = template_path(T_W_O[None], None, T_O_G[None], TemplateConfig(), "pick")  # P(i) -> G(i) -> L(i)
    ik = solve_ik_path(chain, path.samples, link=robot.tool_link, offset=robot.tcp_offset, config=IKConfig()).numpy()
    assert ik["path_success"][0], "the pick path has no IK branch"
    q_path, at_G = ik["q"][0].astype(np.float64), int(np.argmax(path.segment[0] == 1))

    def along(samples, steps):  # (steps, 7): the IK samples resampled to `steps` control rows
        s = np.linspace(0, len(samples) - 1, steps + 1)[1:]
        return np.stack([np.interp(s, np.arange(len(samples)), samples[:, j]) for j in range(7)], axis=1)

    q_G = q_path[at_G]
    down = np.column_stack([along(q_path[: at_G + 1], 50), np.full((50, 2), _OPEN)])  # 0.1 m in 1 s
    close = _rows(_fingers(q_G, _OPEN), _fingers(q_G, 0.0), 15)  # squeeze: fingers commanded to 0
    up = np.column_stack([along(q_path[at_G:], 50), np.zeros((50, 2))])  # 0.15 m in 1 s
    phases = [down, _hold(down[-1], 10), close, _hold(close[-1], 15), up, _hold(up[-1], 25)]
    return _fingers(q_path[0], _OPEN), T_W_O, np.vstack(phases), len(up) + 25


def test_top_down_grasp_lifts_the_object(world, scene, robot, chain):
    q0, T_W_O, targets, lift_rows = _grasp_and_lift(scene, robot, chain)
    world.reset(q0, T_W_O)
    r = world.run(targets)
    assert not r.blew_up
    rise = r.object_pose[-1, 2] - T_W_O[2]
    assert rise >= 0.13, f"the object rose {rise:.3f} m for a 0.15 m lift"
    lift = len(r) - lift_rows
    assert (r.contacts[lift:] & CONTACT_FINGER_OBJECT).all(), "the fingers let go while lifting"
    assert not (r.contacts[lift + 10 :] & CONTACT_OBJECT_ENV).any(), "the lifted object still touches its pedestal"
    assert not (r.contacts & _ROBOT_HITS).any(), f"unintended robot contacts {np.unique(r.contacts)}"
    assert (r.contacts[:40] == CONTACT_OBJECT_ENV).all(), "the open fingers touched the object on the way down"


def test_direct_mujoco_stepping_matches_newton_step(scene, robot, chain):
    """The reference: Newton's SolverMuJoCo.step every physics step; the CPU default steps MuJoCo directly."""
    world, newton_world = (World(scene, robot, SimConfig(stepping=s)) for s in ("mujoco", "newton"))
    q0, T_W_O, targets, _ = _grasp_and_lift(scene, robot, chain)
    runs = []
    for sim in (world, newton_world):
        sim.reset(q0, T_W_O)
        runs.append(sim.run(targets))
    direct, ref = runs
    assert len(direct) == len(ref) == len(targets)
    np.testing.assert_allclose(direct.q, ref.q, atol=1e-4)  # rad / m: Newton rounds the state to float32 each step
    np.testing.assert_allclose(direct.object_pose[:, :3], ref.object_pose[:, :3], atol=1e-4)
    turn = np.abs(np.sum(direct.object_pose[:, 3:] * ref.object_pose[:, 3:], axis=1))  # |cos(half the angle between)|
    assert (turn > 1 - 1e-6).all(), f"the object's orientations differ by up to {np.degrees(2 * np.arccos(turn.min())):.3f}°"
    assert (direct.contacts != ref.contacts).mean() <= 0.01, "the contact kinds differ in more than 1 % of the steps"
    np.testing.assert_allclose(world.joint_q(), newton_world.joint_q(), atol=1e-4)


def test_arm_driven_into_a_pedestal_reports_robot_env(world, scene, robot, chain):
    top = scene.pedestal_centers[_FRONT]
    q_above, q_inside = _ik(robot, chain, [np.r_[top + [0.0, 0.0, 0.10], _DOWN], np.r_[top + [0.0, 0.0, -0.05], _DOWN]])
    world.reset(_fingers(q_above, _OPEN), scene.object_pose(_SIDE, 1, 0.0))
    r = world.run(np.vstack([_rows(_fingers(q_above, _OPEN), _fingers(q_inside, _OPEN), 50), _hold(_fingers(q_inside, _OPEN), 10)]))
    assert not r.blew_up
    hit = r.contacts & CONTACT_ROBOT_ENV != 0
    assert hit[-10:].all(), "pushing into the pedestal is not reported"
    # the fingertips (about 1 cm beyond the TCP) reach the top after ~0.09 of the 0.15 m descent, at row ~30
    assert not hit[:25].any() and hit[:35].any(), f"first robot-environment contact at row {np.argmax(hit)}, expected ~30"


@pytest.mark.parametrize("compensate", [True, False])
def test_arm_tracks_targets_with_gravity_compensation(world, scene, compensate):
    target = np.array([0.4, 0.2, -0.3, -1.8, 0.3, 1.9, 0.3])
    sim = world if compensate else World(scene, world.robot, replace(world.config, gravity_compensation=False), device=world.device)
    sim.reset(_fingers(_HOME, _OPEN), scene.object_pose(_SIDE, 1, 0.0))
    r = sim.run(np.vstack([_rows(_fingers(_HOME, _OPEN), _fingers(target, _OPEN), 50), _hold(_fingers(target, _OPEN), 50)]))
    assert not r.blew_up
    lag = np.abs(r.q[:50, :7] - r.q_target[:50, :7]).max()
    settled = np.abs(r.q[-1, :7] - target).max()
    if compensate:
        assert lag < 0.01, f"tracking error while moving {lag:.4f} rad"
        assert settled < 1e-3, f"settled error {settled:.5f} rad with gravity compensation"
    else:  # the reference: without compensation the arm sags by the gravity torque / gain
        assert settled > 5e-3, f"settled error {settled:.5f} rad without gravity compensation: compensation is not what holds the arm"


def test_self_collision_counts_but_allowed_pairs_do_not(world, scene):
    folded = np.array([0.0, -0.3, 0.0, -3.05, 0.0, 0.5, 0.785])  # the fingers fold into links 1 and 2
    world.reset(_fingers(_HOME, _OPEN), scene.object_pose(_SIDE, 1, 0.0))
    closing = world.run(np.vstack([_rows(_fingers(_HOME, _OPEN), _fingers(_HOME, 0.0), 15), _hold(_fingers(_HOME, 0.0), 10)]))
    assert (closing.contacts == CONTACT_OBJECT_ENV).all(), "closed fingers / hand (allowed pairs) reported as contacts"
    r = world.run(_rows(_fingers(_HOME, 0.0), _fingers(folded, 0.0), 50))
    assert not r.blew_up
    assert (r.contacts & CONTACT_SELF)[-5:].all(), "the arm folded onto itself without a self contact"
    assert not (r.contacts[:20] & CONTACT_SELF).any()


def test_reset_repeats_a_run_exactly(world, scene):
    T_W_O = scene.object_pose(_FRONT, 1, 0.3)
    targets = _rows(_fingers(_HOME, _OPEN), _fingers(_HOME + 0.2, 0.01), 25)
    runs = []
    for _ in range(2):
        world.reset(_fingers(_HOME, _OPEN), T_W_O)
        runs.append(world.run(targets))
    for name in ("q", "object_pose", "contacts"):
        np.testing.assert_array_equal(getattr(runs[0], name), getattr(runs[1], name), err_msg=name)


@pytest.mark.parametrize("stepping", ["mujoco", "newton"])
def test_blow_up_is_reported_not_raised(scene, robot, tmp_path, monkeypatch, stepping):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its instability warning to ./MUJOCO_LOG.TXT
    unstable = SimConfig(dt=0.01, integrator="euler", finger_ke=1e6, finger_kd=0.0, finger_effort=1000.0, stepping=stepping)
    sim = World(scene, robot, unstable)
    with pytest.raises(InputError, match="reset"):
        sim.run(_hold(_fingers(_HOME, _OPEN), 1))
    sim.reset(_fingers(_HOME, _OPEN), scene.object_pose(_SIDE, 1, 0.0))
    r = sim.run(_hold(_fingers(_HOME, 0.0), 20))
    assert r.blew_up and len(r) < 20
    assert np.isfinite(r.q).all() and np.isfinite(r.object_pose).all()
    again = sim.run(_hold(_fingers(_HOME, 0.0), 5))
    assert again.blew_up and len(again) == 0, "a diverged world ran on without a reset"


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("dt", 0.0, "sim.dt"),
        ("control_substeps", 0, "sim.control_substeps"),
        ("arm_kd", (1.0,) * 6, "sim.arm_kd"),
        ("finger_effort", 0.0, "sim.finger_effort"),
        ("contact_dist", 0.01, "sim.contact_dist"),
        ("cone", "round", "sim.cone"),
        ("gravity_compensation", 1, "sim.gravity_compensation"),
        ("stepping", "warp", "sim.stepping"),
    ],
)
def test_config_rejects_bad_fields(field, value, message):
    with pytest.raises(ConfigError, match=message):
        SimConfig(**{field: value})


def test_bad_inputs_raise(world, scene):
    T_W_O = scene.object_pose(_FRONT, 1, 0.0)
    with pytest.raises(InputError, match="shape"):
        world.reset(_HOME, T_W_O)
    with pytest.raises(InputError, match="limits"):
        world.reset(_fingers(_HOME, 0.05), T_W_O)
    with pytest.raises(InputError, match=r"^T_W_O must hold finite poses, got nan at \[0\]$"):
        world.reset(_fingers(_HOME, _OPEN), np.full(7, np.nan))
    world.reset(_fingers(_HOME, _OPEN), T_W_O)
    with pytest.raises(InputError, match="shape"):
        world.run(_fingers(_HOME, _OPEN))
    with pytest.raises(InputError, match="NaN"):
        world.run(_hold(np.full(9, np.nan), 2))


def test_the_collision_urdf_imports_the_robot_the_urdf_file_does(robot):
    """`Robot.collision_urdf()` (what World imports: no `<visual>`, absolute mesh paths) against Newton's import of the
    URDF file itself (visuals hidden): the same bodies, joints, masses and inertias, and the same colliding shapes on
    the same bodies at the same poses with the same meshes; only the visual shapes are gone."""
    import xml.etree.ElementTree as ET

    import newton

    def imported(source, **kw):
        b = newton.ModelBuilder()
        b.add_urdf(source, floating=False, enable_self_collisions=True, **kw)
        return b

    ref, ours = imported(str(robot.urdf_path), hide_visuals=True), imported(robot.collision_urdf())
    root = ET.fromstring(robot.collision_urdf())
    assert root.find(".//visual") is None and ET.parse(robot.urdf_path).getroot().find(".//visual") is not None
    assert all(Path(m.get("filename")).is_absolute() and Path(m.get("filename")).is_file() for m in root.iter("mesh"))
    assert ref.body_label == ours.body_label and ref.joint_label == ours.joint_label
    for attr in ("body_mass", "body_com", "body_inertia", "joint_q_start", "joint_limit_lower", "joint_limit_upper"):
        assert np.allclose(np.asarray(getattr(ref, attr), np.float64), np.asarray(getattr(ours, attr), np.float64)), attr

    def colliders(b):
        return [(b.shape_body[s], b.shape_type[s], tuple(np.round(b.shape_transform[s], 9)), tuple(b.shape_scale[s]),
                 None if b.shape_source[s] is None else np.asarray(b.shape_source[s].vertices).tobytes())
                for s in range(b.shape_count) if b.shape_flags[s] & newton.ShapeFlags.COLLIDE_SHAPES]

    assert len(colliders(ours)) == ours.shape_count < ref.shape_count  # every shape left collides; the visuals are gone
    assert colliders(ours) == colliders(ref)
