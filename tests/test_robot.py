"""The Panda model from example-robot-data, another URDF by path, and the `wgp robot` command."""

import subprocess
import sys

import numpy as np
import pytest

from warp_kernels import eval_fk
from wgp.errors import ModelError
from wgp.robot import load_robot

# Franka's published joint limits (rad), https://frankaemika.github.io/docs/control_parameters.html
PANDA_LOWER = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
PANDA_UPPER = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]


def test_panda_joints_limits_tool_and_fingers(robot):
    assert robot.arm_joints == tuple(f"panda_joint{i}" for i in range(1, 8))
    np.testing.assert_allclose(robot.q_lower, PANDA_LOWER)
    np.testing.assert_allclose(robot.q_upper, PANDA_UPPER)
    np.testing.assert_allclose(robot.velocity_limit, [2.175] * 4 + [2.61] * 3)
    assert robot.tool_link == "panda_hand" and robot.tcp_offset == (0.0, 0.0, 0.1034)
    assert robot.finger_joints == ("panda_finger_joint1", "panda_finger_joint2")
    assert robot.max_opening == pytest.approx(0.08)


def test_tcp_matches_the_urdf_tcp_link(robot):
    """The URDF has its own panda_hand_tcp link; our hand + offset must land on it."""
    chain = robot.chain()
    q = np.random.default_rng(0).uniform(chain.q_lower, chain.q_upper, (50, 7))
    X = eval_fk(chain, q).numpy()
    hand, tcp = X[:, chain.link_index("panda_hand")], X[:, chain.link_index("panda_hand_tcp")]
    from wgp.transforms import pose_apply

    np.testing.assert_allclose(pose_apply(hand, robot.tcp_offset), tcp[:, :3], atol=1e-5)


def test_finger_opening_moves_the_fingers_apart(robot):
    q = np.zeros((1, 7))
    for opening in (0.0, 0.05, 0.08):
        chain = robot.chain(finger_opening=opening)
        X = eval_fk(chain, q).numpy()[0]
        gap = np.linalg.norm(X[chain.link_index("panda_leftfinger"), :3] - X[chain.link_index("panda_rightfinger"), :3])
        assert gap == pytest.approx(opening, abs=1e-6)
    with pytest.raises(ModelError, match=r"finger_opening must be in \[0, 0.08\]"):
        robot.chain(finger_opening=0.1)


def test_collision_meshes_and_allowed_pairs(robot):
    meshes = robot.collision_meshes
    assert set(meshes) == {f"panda_link{i}" for i in range(8)} | {"panda_hand", "panda_leftfinger", "panda_rightfinger"}
    for name, mesh in meshes.items():
        assert mesh.is_watertight or name.endswith("finger"), name
        assert 1e-5 < mesh.volume < 0.01, name
    assert frozenset(("panda_link0", "panda_link1")) in robot.allowed_collisions
    assert frozenset(("panda_link0", "panda_link5")) not in robot.allowed_collisions


def test_missing_files_and_unknown_names_are_clear_errors(tmp_path, robot):
    with pytest.raises(ModelError, match="URDF file not found"):
        load_robot(tmp_path / "nope.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link")
    with pytest.raises(ModelError, match="not valid XML"):
        load_robot(bad)
    with pytest.raises(ModelError, match="unknown tool link 'gripper'"):
        load_robot(robot.urdf_path, tool_link="gripper")
    with pytest.raises(ModelError, match="unknown link 'nose'"):
        robot.check_link("nose")
    with pytest.raises(ModelError, match="SRDF file not found"):
        load_robot(robot.urdf_path, srdf_path=tmp_path / "x.srdf")


def test_another_urdf_by_path(tmp_path):
    """A hand-written 1-DoF pendulum about +Y: the tip at q sits at (-0.4 sin q, 0, 1 - 0.4 cos q)."""
    urdf = tmp_path / "pendulum.urdf"
    urdf.write_text(
        """<robot name="pendulum">
          <link name="base"/><link name="arm"/><link name="tip"/>
          <joint name="hinge" type="revolute"><parent link="base"/><child link="arm"/>
            <origin xyz="0 0 1" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="2"/></joint>
          <joint name="rod" type="fixed"><parent link="arm"/><child link="tip"/><origin xyz="0 0 -0.4"/></joint>
        </robot>"""
    )
    robot = load_robot(urdf, tool_link="tip", tcp_offset=(0, 0, 0))
    assert robot.arm_joints == ("hinge",) and robot.finger_joints == () and robot.srdf_path is None
    q = np.array([[0.3], [-0.7]])
    tip = eval_fk(robot.chain(), q).numpy()[:, 2, :3]
    np.testing.assert_allclose(tip, np.stack([-0.4 * np.sin(q[:, 0]), 0 * q[:, 0], 1 - 0.4 * np.cos(q[:, 0])], 1), atol=1e-6)


def test_wgp_robot_command():
    ok = subprocess.run([sys.executable, "-m", "cli.main", "robot", "--batch", "2000"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "panda_joint4" in ok.stdout and "-3.0718" in ok.stdout and "M configurations/s" in ok.stdout
