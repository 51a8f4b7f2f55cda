"""Batched forward kinematics and geometric Jacobians of a `KinematicChain`.

Building blocks (`@wp.func`, usable inside other kernels): `joint_transform`, `chain_fk`,
`chain_jacobian`. Launchers: `eval_fk`, `eval_jacobian`.
"""

import numpy as np
import warp as wp

from ._launch import launch_batched
from ._validate import InputError
from .chain import JOINT_FIXED, JOINT_PRISMATIC, JOINT_REVOLUTE, ChainData, KinematicChain

__all__ = ["joint_transform", "chain_fk", "chain_jacobian", "eval_fk", "eval_jacobian"]


@wp.func
def joint_transform(joint_type: int, axis: wp.vec3, X_p: wp.transform, q: float) -> wp.transform:
    """Child frame of a joint in its parent frame: the origin `X_p` followed by the joint motion for q."""
    if joint_type == JOINT_REVOLUTE:
        return X_p * wp.transform(wp.vec3(0.0), wp.quat_from_axis_angle(axis, q))
    if joint_type == JOINT_PRISMATIC:
        return X_p * wp.transform(axis * q, wp.quat_identity())
    return X_p


@wp.func
def chain_fk(
    chain: ChainData,
    q: wp.array2d[float],  # (batch, dof)
    b: int,
    # outputs
    body_q: wp.array2d[wp.transform],  # (batch, link_count) world transform of each link
):
    """Write the world transform of every link for configuration `q[b]` into `body_q[b]`."""
    for i in range(chain.link_count):
        qi = chain.joint_q_index[i]
        qv = float(0.0)
        if qi >= 0:
            qv = q[b, qi]
        X = joint_transform(chain.joint_type[i], chain.joint_axis[i], chain.joint_X_p[i], qv)
        p = chain.parent[i]
        if p >= 0:
            X = body_q[b, p] * X
        body_q[b, i] = X


@wp.func
def chain_jacobian(
    chain: ChainData,
    body_q: wp.array2d[wp.transform],  # (batch, link_count) from chain_fk
    b: int,
    link: int,
    offset: wp.vec3,  # point in the link frame, m
    # outputs
    J: wp.array3d[float],  # (batch, 6, dof) rows [vx, vy, vz, wx, wy, wz], world frame
):
    """Geometric Jacobian of the point `body_q[b, link] * offset` and the link's angular velocity.

    Column j maps dq_j to [linear velocity of the point; angular velocity], both in the world frame.
    Joints that are not ancestors of `link` get zero columns.
    """
    for r in range(6):
        for j in range(chain.dof):
            J[b, r, j] = 0.0
    p_t = wp.transform_point(body_q[b, link], offset)
    i = link
    while i >= 0:
        qi = chain.joint_q_index[i]
        if qi >= 0:
            X = body_q[b, i]
            axis = wp.transform_vector(X, chain.joint_axis[i])
            if chain.joint_type[i] == JOINT_REVOLUTE:
                v = wp.cross(axis, p_t - wp.transform_get_translation(X))
                J[b, 0, qi] = v[0]
                J[b, 1, qi] = v[1]
                J[b, 2, qi] = v[2]
                J[b, 3, qi] = axis[0]
                J[b, 4, qi] = axis[1]
                J[b, 5, qi] = axis[2]
            else:
                J[b, 0, qi] = axis[0]
                J[b, 1, qi] = axis[1]
                J[b, 2, qi] = axis[2]
        i = chain.parent[i]


@wp.kernel
def eval_fk_kernel(
    chain: ChainData,
    q_in: wp.array2d[float],  # (batch, dof)
    # outputs
    body_q_out: wp.array2d[wp.transform],  # (batch, link_count)
):
    b = wp.tid()
    chain_fk(chain, q_in, b, body_q_out)


@wp.kernel
def eval_jacobian_kernel(
    chain: ChainData,
    link: int,
    offset: wp.vec3,
    q_in: wp.array2d[float],  # (batch, dof)
    # outputs
    body_q_out: wp.array2d[wp.transform],  # (batch, link_count)
    J_out: wp.array3d[float],  # (batch, 6, dof)
):
    b = wp.tid()
    chain_fk(chain, q_in, b, body_q_out)
    chain_jacobian(chain, body_q_out, b, link, offset, J_out)


def _link_arg(chain: KinematicChain, link) -> int:
    if isinstance(link, str):
        return chain.link_index(link)
    if not isinstance(link, (int, np.integer)) or not 0 <= int(link) < chain.link_count:
        raise InputError(f"link must be a link name or an index in [0, {chain.link_count}), got {link!r}")
    return int(link)


def eval_fk(chain: KinematicChain, q, *, device=None, body_q: wp.array | None = None, threads: int | None = None) -> wp.array:
    """World transforms of all links for a batch of joint configurations.

    Args:
        chain: the kinematic chain.
        q: (batch, dof) joint positions, rad or m (numpy or `wp.array2d[float]`), finite.
        device: Warp device (default: the chain's); the chain is copied there once.
        body_q: optional (batch, link_count) `wp.transform` output array to fill (differentiable use).
        threads: CPU threads (default: all cores).

    Returns:
        (batch, link_count) `wp.array2d[wp.transform]`, poses [x, y, z, qx, qy, qz, qw] in m.
    """
    chain = chain.on(device)
    q = chain.check_q("q", q)
    batch = q.shape[0]
    if body_q is None:
        body_q = wp.empty((batch, chain.link_count), dtype=wp.transform, device=chain.device, requires_grad=q.requires_grad)
    elif body_q.shape != (batch, chain.link_count) or body_q.dtype != wp.transform:
        raise InputError(f"body_q must be a ({batch}, {chain.link_count}) wp.transform array, got {body_q.shape}")
    launch_batched(eval_fk_kernel, batch, params=[chain.data], batched=[q, body_q], device=chain.device, threads=threads)
    return body_q


def eval_jacobian(
    chain: KinematicChain, q, link, offset=(0.0, 0.0, 0.0), *, device=None, threads: int | None = None
) -> tuple[wp.array, wp.array]:
    """Geometric Jacobians of a point on a link, for a batch of joint configurations.

    Args:
        chain: the kinematic chain.
        q: (batch, dof) joint positions, rad or m, finite.
        link: link name or index.
        offset: (3,) point in the link frame, m (e.g. the TCP).
        device: Warp device (default: the chain's).
        threads: CPU threads (default: all cores).

    Returns:
        J: (batch, 6, dof) `wp.array3d[float]`, rows [v; w] in the world frame.
        body_q: (batch, link_count) world transforms of all links.
    """
    chain = chain.on(device)
    link = _link_arg(chain, link)
    offset = np.asarray(offset, dtype=np.float32)
    if offset.shape != (3,) or not np.isfinite(offset).all():
        raise InputError(f"offset must be 3 finite numbers (m), got {offset.tolist()}")
    q = chain.check_q("q", q)
    batch = q.shape[0]
    body_q = wp.empty((batch, chain.link_count), dtype=wp.transform, device=chain.device)
    J = wp.empty((batch, 6, chain.dof), dtype=float, device=chain.device)
    launch_batched(
        eval_jacobian_kernel,
        batch,
        params=[chain.data, link, wp.vec3(*offset)],
        batched=[q, body_q, J],
        device=chain.device,
        threads=threads,
    )
    return J, body_q
