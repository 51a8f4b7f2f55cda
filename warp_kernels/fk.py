"""Batched forward kinematics and geometric Jacobians of a `KinematicChain`.

Building blocks (`@wp.func`, usable inside other kernels): `joint_transform`, `chain_fk`,
`chain_jacobian`. Launchers: `eval_fk`, `eval_jacobian`.
"""

import numpy as np
import warp as wp

from ._launch import launch_batched
from ._validate import InputError, check_output
from .chain import JOINT_PRISMATIC, JOINT_REVOLUTE, ChainData, KinematicChain

__all__ = ["joint_transform", "chain_fk", "chain_jacobian", "eval_fk", "eval_jacobian"]


@wp.func
def _axis_quat(axis: wp.vec3, angle: float) -> wp.quat:
    """Rotation by `angle` (rad) about the unit `axis`."""
    h = 0.5 * angle
    return wp.quat(axis * wp.sin(h), wp.cos(h))


@wp.func
def joint_transform(joint_type: int, axis: wp.vec3, X_p: wp.transform, q: float) -> wp.transform:
    """Child frame of a joint in its parent frame: the origin `X_p` followed by the joint motion for q."""
    if joint_type == JOINT_REVOLUTE:
        return wp.transform(wp.transform_get_translation(X_p), wp.transform_get_rotation(X_p) * _axis_quat(axis, q))
    if joint_type == JOINT_PRISMATIC:
        return wp.transform(wp.transform_point(X_p, axis * q), wp.transform_get_rotation(X_p))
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


# Plain kernels over the data-driven building blocks: the reference the unrolled launch kernels are tested against.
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


_UNROLLED: dict = {}


def _fk_func(chain: KinematicChain, module: str):
    """`chain_fk` with this chain's structure and constants compiled in (loops unrolled), in `module`.

    Warp does not hash `wp.static` closure values, so every chain gets its own module name.
    """
    n = chain.link_count
    parent = chain.parent.tolist()
    jtype = chain.joint_type.tolist()
    qidx = chain.joint_q_index.tolist()
    axis = [wp.vec3(*a) for a in chain.joint_axis.tolist()]
    X_p = [wp.transform(wp.vec3(*x[:3]), wp.quat(*x[3:])) for x in chain.joint_X_p.tolist()]

    @wp.func(module=module)
    def fk(q: wp.array2d[float], b: int, body_q: wp.array2d[wp.transform]):
        for i in range(wp.static(n)):
            X = wp.static(X_p[i])
            if wp.static(jtype[i] == 1):
                X = wp.transform(wp.transform_get_translation(X), wp.transform_get_rotation(X) * _axis_quat(wp.static(axis[i]), q[b, wp.static(qidx[i])]))
            if wp.static(jtype[i] == 2):
                X = wp.transform(wp.transform_point(X, wp.static(axis[i]) * q[b, wp.static(qidx[i])]), wp.transform_get_rotation(X))
            if wp.static(parent[i] >= 0):
                X = body_q[b, wp.static(parent[i])] * X
            body_q[b, i] = X

    return fk


def _unrolled_fk(chain: KinematicChain):
    """FK kernel with the chain compiled in: computes exactly what `eval_fk_kernel` computes, ~1.7x faster on the CPU.

    Cached per chain structure, so device copies share it.
    """
    module = f"warp_kernels.fk_{chain.digest}"
    if module in _UNROLLED:
        return _UNROLLED[module]
    fk = _fk_func(chain, module)

    @wp.kernel(module=module)
    def fk_kernel(
        q_in: wp.array2d[float],  # (batch, dof)
        # outputs
        body_q_out: wp.array2d[wp.transform],  # (batch, link_count)
    ):
        b = wp.tid()
        fk(q_in, b, body_q_out)

    _UNROLLED[module] = fk_kernel
    return fk_kernel


def _unrolled_jacobian(chain: KinematicChain, link: int):
    """Jacobian kernel of `link` with the chain compiled in; computes what `eval_jacobian_kernel` computes."""
    module = f"warp_kernels.jacobian_{chain.digest}_{link}"
    if module in _UNROLLED:
        return _UNROLLED[module]
    fk = _fk_func(chain, module)
    parent = chain.parent.tolist()
    jtype = chain.joint_type.tolist()
    qidx = chain.joint_q_index.tolist()
    axis = [wp.vec3(*a) for a in chain.joint_axis.tolist()]
    path, i = [], link
    while i >= 0:
        if qidx[i] >= 0:
            path.append(i)
        i = parent[i]
    zero_cols = sorted(set(range(chain.dof)) - {qidx[i] for i in path})

    @wp.kernel(module=module)
    def jacobian_kernel(
        offset: wp.vec3,
        q_in: wp.array2d[float],  # (batch, dof)
        # outputs
        body_q_out: wp.array2d[wp.transform],  # (batch, link_count)
        J_out: wp.array3d[float],  # (batch, 6, dof)
    ):
        b = wp.tid()
        fk(q_in, b, body_q_out)
        p_t = wp.transform_point(body_q_out[b, wp.static(link)], offset)
        for k in range(wp.static(len(path))):
            X = body_q_out[b, wp.static(path[k])]
            a = wp.transform_vector(X, wp.static(axis[path[k]]))
            c = wp.static(qidx[path[k]])
            v = a
            w = wp.vec3(0.0)
            if wp.static(jtype[path[k]] == 1):
                v = wp.cross(a, p_t - wp.transform_get_translation(X))
                w = a
            for r in range(3):
                J_out[b, r, c] = v[r]
                J_out[b, r + 3, c] = w[r]
        for k in range(wp.static(len(zero_cols))):
            for r in range(6):
                J_out[b, r, wp.static(zero_cols[k])] = 0.0

    _UNROLLED[module] = jacobian_kernel
    return jacobian_kernel


def _link_arg(chain: KinematicChain, link) -> int:
    """Index of `link`, a link name or index; the one link-argument check of the FK and IK launchers."""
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
    body_q = check_output(body_q, "body_q", (batch, chain.link_count), wp.transform, chain.device, requires_grad=q.requires_grad)
    fk_kernel = _unrolled_fk(chain)
    launch_batched(fk_kernel, batch, params=[], batched=[q, body_q], device=chain.device, threads=threads)
    return body_q


def eval_jacobian(
    chain: KinematicChain,
    q,
    link,
    offset=(0.0, 0.0, 0.0),
    *,
    device=None,
    J: wp.array | None = None,
    body_q: wp.array | None = None,
    threads: int | None = None,
) -> tuple[wp.array, wp.array]:
    """Geometric Jacobians of a point on a link, for a batch of joint configurations.

    Args:
        chain: the kinematic chain.
        q: (batch, dof) joint positions, rad or m, finite.
        link: link name or index.
        offset: (3,) point in the link frame, m (e.g. the TCP).
        device: Warp device (default: the chain's).
        J, body_q: optional output arrays to fill, shapes as returned.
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
    body_q = check_output(body_q, "body_q", (batch, chain.link_count), wp.transform, chain.device)
    J = check_output(J, "J", (batch, 6, chain.dof), wp.float32, chain.device)
    jacobian_kernel = _unrolled_jacobian(chain, link)
    launch_batched(
        jacobian_kernel,
        batch,
        params=[wp.vec3(*offset)],
        batched=[q, body_q, J],
        device=chain.device,
        threads=threads,
    )
    return J, body_q
