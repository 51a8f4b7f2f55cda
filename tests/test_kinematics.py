"""FK and Jacobian kernels against pytorch-kinematics, finite differences and wp.Tape."""

import numpy as np
import pytest
import torch
import warp as wp

from conftest import random_q
from warp_kernels import InputError, KinematicChain, eval_fk, eval_jacobian
from warp_kernels._launch import MIN_CHUNK_LIGHT
from wgp.transforms import quat_to_matrix

POS_TOL = 1e-5  # m
ROT_TOL = 1e-5  # rotation-matrix entries
JAC_TOL = 1e-5  # Jacobian entries vs pytorch-kinematics (float32 vs float64)
FD_TOL = 5e-4  # Jacobian / gradient entries vs central differences of float32 FK


def assert_close(actual, expected, tol, what):
    np.testing.assert_allclose(actual, expected, atol=tol, rtol=0, err_msg=what)


def test_fk_matches_pytorch_kinematics(device, chain, pk_chain):
    q = random_q(chain, 1000)
    body_q = eval_fk(chain, q, device=device).numpy()
    ref = pk_chain.forward_kinematics(torch.tensor(q, dtype=torch.float64), end_only=False)
    for name in pk_chain.get_link_names():
        M = ref[name].get_matrix().numpy()
        X = body_q[:, chain.link_index(name)]
        assert_close(X[:, :3], M[:, :3, 3], POS_TOL, f"position of {name}")
        assert_close(quat_to_matrix(X[:, 3:]), M[:, :3, :3], ROT_TOL, f"rotation of {name}")


def test_jacobian_matches_pytorch_kinematics(device, robot, chain, pk_chain):
    q = random_q(chain, 1000, seed=1)
    J, _ = eval_jacobian(chain, q, robot.tool_link, robot.tcp_offset, device=device)
    ref = pk_chain.jacobian(torch.tensor(q, dtype=torch.float64), locations=torch.tensor([robot.tcp_offset], dtype=torch.float64))
    assert_close(J.numpy(), ref.numpy(), JAC_TOL, "TCP Jacobian vs pytorch-kinematics")


def test_jacobian_matches_finite_differences(device, robot, chain):
    q = random_q(chain, 64, seed=2).astype(np.float64)
    link = chain.link_index(robot.tool_link)
    J, X = eval_jacobian(chain, q.astype(np.float32), link, robot.tcp_offset, device=device)
    h = 1e-3
    fd = np.zeros((q.shape[0], 6, chain.dof))
    R0 = quat_to_matrix(X.numpy()[:, 3:])

    def tcp(X):
        return X[:, :3] + np.einsum("bij,j->bi", quat_to_matrix(X[:, 3:]), robot.tcp_offset)

    X_link = eval_fk(chain, q.astype(np.float32), device=device).numpy()[:, link]
    assert_close(X.numpy()[:, :3], tcp(X_link), POS_TOL, "the Jacobian's point vs FK")
    assert_close(R0, quat_to_matrix(X_link[:, 3:]), ROT_TOL, "the Jacobian's frame vs FK")
    for j in range(chain.dof):
        dq = np.zeros(chain.dof)
        dq[j] = h
        Xp = eval_fk(chain, (q + dq).astype(np.float32), device=device).numpy()[:, link]
        Xm = eval_fk(chain, (q - dq).astype(np.float32), device=device).numpy()[:, link]
        fd[:, :3, j] = (tcp(Xp) - tcp(Xm)) / (2 * h)
        dR = (quat_to_matrix(Xp[:, 3:]) - quat_to_matrix(Xm[:, 3:])) / (2 * h)
        W = dR @ np.transpose(R0, (0, 2, 1))  # skew(omega)
        fd[:, 3:, j] = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
    assert_close(J.numpy(), fd, FD_TOL, "Jacobian vs central differences of FK")


@wp.kernel
def _tcp_loss(body_q: wp.array2d[wp.transform], link: int, offset: wp.vec3, weight: wp.vec3, loss: wp.array[float]):
    b = wp.tid()
    wp.atomic_add(loss, 0, wp.dot(weight, wp.transform_point(body_q[b, link], offset)))


def test_tape_gradient_matches_finite_differences(device, robot, chain):
    q_np = random_q(chain, 16, seed=3)
    link = chain.link_index(robot.tool_link)
    weight, offset = wp.vec3(0.3, -0.5, 0.8), wp.vec3(*robot.tcp_offset)

    def loss_of(q_values):
        loss = wp.zeros(1, dtype=float, device=device)
        body_q = eval_fk(chain, q_values, device=device)
        wp.launch(_tcp_loss, dim=q_values.shape[0], inputs=[body_q, link, offset, weight, loss], device=device)
        return loss.numpy()[0]

    q = wp.array(q_np, dtype=float, device=device, requires_grad=True)
    loss = wp.zeros(1, dtype=float, device=device, requires_grad=True)
    tape = wp.Tape()
    with tape:
        body_q = eval_fk(chain, q, device=device)
        wp.launch(_tcp_loss, dim=q.shape[0], inputs=[body_q, link, offset, weight, loss], device=device)
    tape.backward(loss)
    grad = q.grad.numpy()
    h = 1e-3
    fd = np.zeros_like(grad)
    for b in range(0, q_np.shape[0], 5):
        for j in range(chain.dof):
            qp, qm = q_np.copy(), q_np.copy()
            qp[b, j] += h
            qm[b, j] -= h
            fd[b, j] = (loss_of(qp) - loss_of(qm)) / (2 * h)
        assert_close(grad[b], fd[b], FD_TOL * 10, f"wp.Tape gradient of row {b}")  # loss sums 16 rows in float32


def test_batched_equals_per_sample_loop(device, robot, chain):
    q = random_q(chain, 40, seed=4)
    body_q = eval_fk(chain, q, device=device).numpy()
    J, _ = eval_jacobian(chain, q, robot.tool_link, robot.tcp_offset, device=device)
    for b in range(q.shape[0]):
        np.testing.assert_array_equal(eval_fk(chain, q[b], device=device).numpy()[0], body_q[b])
        Jb, _ = eval_jacobian(chain, q[b], robot.tool_link, robot.tcp_offset, device=device)
        np.testing.assert_array_equal(Jb.numpy()[0], J.numpy()[b])


def test_threaded_launch_equals_single_launch(robot, chain):
    q = random_q(chain, 3 * MIN_CHUNK_LIGHT + 7, seed=5)  # three chunks
    one = eval_fk(chain, q, threads=1).numpy()
    np.testing.assert_array_equal(eval_fk(chain, q, threads=3).numpy(), one)
    J1, _ = eval_jacobian(chain, q, robot.tool_link, threads=1)
    J3, _ = eval_jacobian(chain, q, robot.tool_link, threads=3)
    np.testing.assert_array_equal(J3.numpy(), J1.numpy())


def test_every_output_entry_is_written(device, robot, chain):
    q = random_q(chain, 500, seed=7)
    body_q = wp.array(np.full((500, chain.link_count, 7), np.nan, np.float32), dtype=wp.transform, device=device)
    J = wp.array(np.full((500, 6, chain.dof), np.nan, np.float32), dtype=float, device=device)
    eval_fk(chain, q, device=device, body_q=body_q)
    assert np.isfinite(body_q.numpy()).all()
    X = wp.full(500, wp.transform(wp.vec3(np.nan), wp.quat(np.nan, np.nan, np.nan, np.nan)), dtype=wp.transform, device=device)
    eval_jacobian(chain, q, "panda_link4", device=device, J=J, X=X)  # columns 4..6 must be zeroed
    assert np.isfinite(X.numpy()).all() and np.isfinite(J.numpy()).all()
    assert not J.numpy()[:, :, 4:].any()


def test_planar_two_link_chain_from_plain_arrays(device):
    """A 2R planar arm built by hand: the tip is at (l1 cos a + l2 cos(a+b), l1 sin a + l2 sin(a+b))."""
    l1, l2 = 0.5, 0.3
    chain = KinematicChain.from_arrays(
        parent=[-1, 0, 1, 2],
        joint_type=[0, 1, 1, 0],
        joint_axis=[[0, 0, 1]] * 4,
        joint_X_p=[[0, 0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0, 1], [l1, 0, 0, 0, 0, 0, 1], [l2, 0, 0, 0, 0, 0, 1]],
        q_lower=[-np.pi, -np.pi],
        q_upper=[np.pi, np.pi],
        device=device,
    )
    q = np.array([[0.3, 0.9], [-1.2, 0.4]], np.float32)
    tip = eval_fk(chain, q).numpy()[:, 3, :3]
    a, b = q[:, 0].astype(np.float64), q[:, 1].astype(np.float64)
    expected = np.stack([l1 * np.cos(a) + l2 * np.cos(a + b), l1 * np.sin(a) + l2 * np.sin(a + b), 0 * a], 1)
    assert_close(tip, expected, POS_TOL, "planar 2R tip")
    J, _ = eval_jacobian(chain, q, 3)
    Jxy = np.stack(
        [
            np.stack([-l1 * np.sin(a) - l2 * np.sin(a + b), -l2 * np.sin(a + b)], 1),
            np.stack([l1 * np.cos(a) + l2 * np.cos(a + b), l2 * np.cos(a + b)], 1),
        ],
        1,
    )
    assert_close(J.numpy()[:, :2], Jxy, POS_TOL, "planar 2R Jacobian")
    assert_close(J.numpy()[:, 5], np.ones((2, 2)), POS_TOL, "planar 2R angular rows")


def test_branching_tree_from_plain_arrays(device):
    """A planar tree: link 1 turns by a about z; link 2 is fixed at (l1, 0) on it; link 3 hangs from link 1 (not from
    link 2) at (0, l2) and turns by b; link 4 is fixed at (l3, 0) on link 3. Known tips, and the Jacobians of both branches."""
    l1, l2, l3 = 0.5, 0.3, 0.2
    chain = KinematicChain.from_arrays(
        parent=[-1, 0, 1, 1, 3],
        joint_type=[0, 1, 0, 1, 0],
        joint_axis=[[0, 0, 1]] * 5,
        joint_X_p=[[0, 0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0, 1], [l1, 0, 0, 0, 0, 0, 1], [0, l2, 0, 0, 0, 0, 1], [l3, 0, 0, 0, 0, 0, 1]],
        q_lower=[-np.pi, -np.pi],
        q_upper=[np.pi, np.pi],
        device=device,
    )
    q = np.array([[0.3, 0.9], [-1.2, 0.4], [2.0, -2.5]], np.float32)
    a, b = q[:, 0].astype(np.float64), q[:, 1].astype(np.float64)
    body_q = eval_fk(chain, q).numpy()
    tip2 = np.stack([l1 * np.cos(a), l1 * np.sin(a), 0 * a], 1)
    tip4 = np.stack([-l2 * np.sin(a) + l3 * np.cos(a + b), l2 * np.cos(a) + l3 * np.sin(a + b), 0 * a], 1)
    assert_close(body_q[:, 2, :3], tip2, POS_TOL, "tree: fixed child of link 1")
    assert_close(body_q[:, 4, :3], tip4, POS_TOL, "tree: tip of the branch from link 1")
    yaw4 = 2 * np.arctan2(body_q[:, 4, 5], body_q[:, 4, 6])
    assert_close(np.angle(np.exp(1j * (yaw4 - a - b))), 0 * a, ROT_TOL, "tree: orientation of the branch tip")
    J2, _ = eval_jacobian(chain, q, 2)
    assert_close(J2.numpy()[:, :2, 0], np.stack([-tip2[:, 1], tip2[:, 0]], 1), POS_TOL, "tree: Jacobian of link 2")
    assert not J2.numpy()[:, :, 1].any(), "joint 3 does not move link 2"
    J4, _ = eval_jacobian(chain, q, 4)
    elbow = np.stack([-l2 * np.sin(a), l2 * np.cos(a)], 1)
    assert_close(J4.numpy()[:, :2, 0], np.stack([-tip4[:, 1], tip4[:, 0]], 1), POS_TOL, "tree: Jacobian of link 4, joint 1")
    assert_close(J4.numpy()[:, :2, 1], np.stack([-(tip4[:, 1] - elbow[:, 1]), tip4[:, 0] - elbow[:, 0]], 1), POS_TOL,
                 "tree: Jacobian of link 4, joint 3")


@pytest.mark.parametrize(
    "q, match",
    [
        (np.zeros((4, 6), np.float32), r"^q must have shape \(batch, 7\), got \(4, 6\)$"),
        (np.zeros((2, 3, 7), np.float32), r"^q must have shape \(batch, 7\), got \(2, 3, 7\)$"),
        (np.full((2, 7), "a"), r"^q must hold real numbers, got dtype <U1$"),
        (np.array([[0, 0, np.nan, 0, 0, 0, 0]], np.float32), r"^q must hold finite values, got nan at \[0, 2\]$"),
        (np.zeros((0, 7), np.float32), r"^q must have at least one row, got shape \(0, 7\)$"),
    ],
)
def test_bad_joint_input_is_a_clear_error(chain, q, match):
    with pytest.raises(InputError, match=match):
        eval_fk(chain, q)
    with pytest.raises(InputError, match=match):
        eval_jacobian(chain, q, "panda_hand")


def test_bad_arrays_links_and_devices_are_clear_errors(chain):
    with pytest.raises(InputError, match=r"^q must be a float32 wp.array of shape \(batch, 7\), got a float64 wp.array of shape \(3, 7\)$"):
        eval_fk(chain, wp.zeros((3, 7), dtype=wp.float64))
    with pytest.raises(InputError, match=r"^link must be one of panda_link0, .*panda_hand.*, got 'panda_link9' \(unknown link\)$"):
        eval_jacobian(chain, np.zeros(7), "panda_link9")
    with pytest.raises(InputError, match="link must be"):
        eval_jacobian(chain, np.zeros(7), 99)
    with pytest.raises(InputError, match=r"^device must be one of cpu.*, got 'cuda:7' \((not available|no CUDA driver)\)$"):
        eval_fk(chain, np.zeros(7), device="cuda:7")
    with pytest.raises(InputError, match="body_q must be a transformf wp.array of shape .*, got a transformf"):
        eval_fk(chain, np.zeros((2, 7)), body_q=wp.empty((3, chain.link_count), dtype=wp.transform))
    with pytest.raises(InputError, match=r"^parent\[0\] must be -1 or an index < 0 \(links in topological order\), got 0$"):
        KinematicChain.from_arrays(parent=[0], joint_type=[0], joint_axis=[[0, 0, 1]], joint_X_p=[[0] * 6 + [1]], q_lower=[], q_upper=[])
    with pytest.raises(InputError, match=r"^joint_X_p must have unit quaternions .*, got norm 0\.000000 at \[0\]$"):
        KinematicChain.from_arrays(parent=[-1], joint_type=[0], joint_axis=[[0, 0, 1]], joint_X_p=[[0] * 7], q_lower=[], q_upper=[])
