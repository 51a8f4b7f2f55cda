"""The reach certificate (`wgp.robot.ReachBound`): it never rejects a pose the real FK reaches, and it rejects
hand-made poses the arm provably cannot reach.

References: pytorch-kinematics' FK of the URDF (float64) for the reachable poses; for the rejected ones, lengths
read off the URDF's joint origins by hand (triangle inequality) and the labeller's IK failing from many seeds."""

import numpy as np
import pytest
import torch

from wgp.robot import load_robot, reach_bound
from wgp.transforms import matrix_to_quat, pose_mul, quat_from_axis_angle, quat_mul

TOL = dict(pos_tol=1e-3, rot_tol=np.radians(1.0))  # the labeller's default IK success tolerances


@pytest.fixture(scope="module")
def bound(robot):
    return reach_bound(robot)


def _tcp_poses(pk_chain, robot, q) -> np.ndarray:
    """(n, 7) tool-point poses of joint positions q (n, 7) by pytorch-kinematics."""
    M = pk_chain.forward_kinematics(torch.tensor(q, dtype=torch.float64)).get_matrix().numpy()
    hand = np.concatenate([M[:, :3, 3], matrix_to_quat(M[:, :3, :3])], axis=1)
    return pose_mul(hand, np.array([*robot.tcp_offset, 0.0, 0.0, 0.0, 1.0]))


def _random_rotations(rng, n) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_no_pose_the_arm_reaches_is_rejected(robot, pk_chain, bound):
    rng = np.random.default_rng(0)
    lo, hi = robot.q_lower, robot.q_upper
    q = rng.uniform(lo, hi, (10_000, 7))
    # and 4,000 with every joint at a limit or uniform: the arm stretched (joint 4 at -0.0698) or folded (-3.0718)
    corner = rng.uniform(lo, hi, (4_000, 7))
    pick = rng.integers(0, 3, corner.shape)
    corner = np.where(pick == 0, lo, np.where(pick == 1, hi, corner))
    T = _tcp_poses(pk_chain, robot, np.concatenate([q, corner]))
    assert not bound.unreachable(T, pos_tol=0.0, rot_tol=0.0).any()
    # a pose within the IK tolerances of a reached one counts as reached: moved by pos_tol, turned by rot_tol
    d = rng.normal(size=(len(T), 3))
    moved = T.copy()
    moved[:, :3] += TOL["pos_tol"] * d / np.linalg.norm(d, axis=1, keepdims=True)
    axis = rng.normal(size=(len(T), 3))
    turn = quat_from_axis_angle(axis / np.linalg.norm(axis, axis=1, keepdims=True), np.full(len(T), TOL["rot_tol"]))
    moved[:, 3:] = quat_mul(turn, T[:, 3:])
    assert not bound.unreachable(moved, **TOL).any()


def test_the_wrist_shell_is_the_extremes_of_the_real_fk_over_joint_4(robot, pk_chain, bound):
    """r_min, r_max: the closest and farthest the wrist (panda_link6's origin) gets to the shoulder (panda_link2's
    origin), swept over joint 4's limits at 20,001 steps with the other joints random."""
    rng = np.random.default_rng(1)
    n = 20_001
    q = rng.uniform(robot.q_lower, robot.q_upper, (n, 7))
    q[:, 3] = np.linspace(robot.q_lower[3], robot.q_upper[3], n)
    frames = pk_chain.forward_kinematics(torch.tensor(q, dtype=torch.float64), end_only=False)
    W = frames["panda_link6"].get_matrix()[:, :3, 3].numpy()
    S = frames["panda_link2"].get_matrix()[:, :3, 3].numpy()
    eps = 1e-7  # m: pytorch-kinematics parses the URDF's offsets in float32 before the float64 cast
    np.testing.assert_allclose(S, np.broadcast_to(bound.shoulder, S.shape), atol=eps)  # the shoulder is fixed
    d = np.linalg.norm(W - S, axis=1)
    step = (robot.q_upper[3] - robot.q_lower[3]) / (n - 1)  # |W - S| moves < 0.4 m/rad with joint 4
    assert bound.r_min - eps <= d.min() <= bound.r_min + 0.4 * step + eps
    assert bound.r_max - 0.4 * step - eps <= d.max() <= bound.r_max + eps
    assert 0.71 < bound.r_max < 0.72 and 0.19 < bound.r_min < 0.21  # the Panda: stretched 0.7194 m, folded 0.2011 m


def test_a_target_beyond_the_arm_is_rejected(robot, bound):
    """Anything farther from the shoulder than the sum of the URDF's link offsets after joint 2 (the arm stretched
    in a straight line, which it cannot even do) is unreachable, whatever the orientation."""
    joints = {j.name: j for j in robot.joints}
    chain = ["panda_joint3", "panda_joint4", "panda_joint5", "panda_joint6", "panda_joint7", "panda_joint8"]
    total = sum(np.linalg.norm(joints[n].origin[:3]) for n in chain) + np.linalg.norm(robot.tcp_offset)
    assert 1.0 < total < 1.1  # 0.316 + 0.0825 + 0.393 + 0 + 0.088 + 0.107 + 0.1034 m
    rng = np.random.default_rng(2)
    d = rng.normal(size=(1000, 3))
    T = np.concatenate([bound.shoulder + (total + 0.01) * d / np.linalg.norm(d, axis=1, keepdims=True),
                        _random_rotations(rng, 1000)], axis=1)
    assert bound.unreachable(T, **TOL).all()


def test_the_orientation_decides_near_the_edge(robot, bound):
    """The TCP 0.7 m in front of the base at 0.2 m height. Pointing away from the base, the labeller's IK solves it.
    Pointing back at the base, the wrist (joint 6's origin) sits 0.2104 m behind the TCP along the approach (0.107 m
    flange + 0.1034 m TCP), only sideways of it (0.088 m, joint 7's offset), so 0.9104 m out in x: beyond upper arm
    + forearm, hypot(0.316, 0.0825) + hypot(0.0825, 0.384) = 0.7194 m from the shoulder."""
    from warp_kernels.ik import IKConfig, solve_ik

    upper = np.hypot(0.316, 0.0825) + np.hypot(0.0825, 0.384)
    assert 0.7 + 0.2104 > upper + 0.1
    away = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), np.pi / 2)  # tool +Z along world +X
    back = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), -np.pi / 2)
    T = np.array([[0.7, 0.0, 0.2, *away], [0.7, 0.0, 0.2, *back]])
    assert bound.unreachable(T, **TOL).tolist() == [False, True]
    res = solve_ik(robot.chain(), T, link=robot.tool_link, offset=robot.tcp_offset,
                   config=IKConfig(seed_count=256, max_iters=100)).numpy()
    assert res["success"].tolist() == [True, False]
    assert res["pos_err"][1] > 0.05  # the best of 256 starts stays far off


def test_a_robot_of_another_shape_gets_the_bound_that_rejects_nothing(robot, tmp_path):
    """The Panda with joint 3 moved 5 cm off joint 2's axis: the shoulder is no longer on axis 3, so no shell."""
    text = robot.urdf_path.read_text()
    old = '<origin rpy="1.5707963267948966 0 0" xyz="0 -0.316 0"/>'
    assert text.count(old) == 1, "the Panda URDF's joint 3 origin is spelled differently"
    urdf = tmp_path / "panda_bent.urdf"
    urdf.write_text(text.replace(old, '<origin rpy="1.5707963267948966 0 0" xyz="0.05 -0.316 0"/>'))
    bent = reach_bound(load_robot(urdf))
    assert bent.r_max == np.inf and bent.r_min == 0.0
    far = np.array([[5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.333, 0.0, 0.0, 0.0, 1.0]])
    assert not bent.unreachable(far, **TOL).any()
