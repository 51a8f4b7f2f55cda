"""Batched forward kinematics and geometric Jacobians of a `KinematicChain`.

Launchers: `eval_fk`, `eval_jacobian`. They launch the chain's generated building blocks
(`chain_functions`: `fk_links`, `jacobian_at`), so a user kernel calling those (or `jacobian_tool`)
reproduces them bit for bit. They take `wp.array` (or host) inputs and optional caller-owned outputs, return `wp.array`s
on the chain's device and never copy to the host, so they can be captured in a CUDA graph.
"""

import warp as wp

from ._launch import chain_kernels, launch_batched
from ._validate import check_output, check_vec3
from .chain import KinematicChain, _link_arg
from .functions import chain_functions

__all__ = ["eval_fk", "eval_jacobian"]


def _build_fk(chain: KinematicChain, module: str):
    fk_links = chain_functions(chain).fk_links

    @wp.kernel(module=module)
    def fk_kernel(
        q_in: wp.array2d[float],  # (batch, dof)
        # outputs
        body_q_out: wp.array2d[wp.transform],  # (batch, link_count)
    ):
        b = wp.tid()
        fk_links(q_in[b], body_q_out[b])

    return fk_kernel


def _build_jacobian(chain: KinematicChain, link: int, module: str):
    fns = chain_functions(chain, link)

    @wp.kernel(module=module)
    def jacobian_kernel(
        X_L_G: wp.transform,  # the Jacobian's point (and frame) in the link frame
        q_in: wp.array2d[float],  # (batch, dof)
        # outputs
        J_out: wp.array3d[float],  # (batch, 6, dof)
        X_out: wp.array[wp.transform],  # (batch,) world pose of the point's frame
    ):
        b = wp.tid()
        X, J = fns.jacobian_at(q_in[b], X_L_G)
        X_out[b] = X
        for r in range(6):
            for c in range(wp.static(chain.dof)):
                J_out[b, r, c] = J[r, c]

    return jacobian_kernel


def eval_fk(chain: KinematicChain, q, *, device=None, body_q: wp.array | None = None, threads: int | None = None) -> wp.array:
    """World transforms of all links for a batch of joint configurations.

    Args:
        chain: the kinematic chain.
        q: (batch, dof) joint positions, rad or m (numpy or `wp.array2d[float]`), finite.
        device: Warp device (default: the chain's); the chain is copied there once.
        body_q: optional (batch, link_count) `wp.transform` output array to fill (caller-owned).
        threads: CPU threads (default: all cores).

    Returns:
        (batch, link_count) `wp.array2d[wp.transform]` on the chain's device, poses [x, y, z, qx, qy, qz, qw] in m.
    """
    chain = chain.on(device)
    q = chain.check_q("q", q)
    batch = q.shape[0]
    body_q = check_output(body_q, "body_q", (batch, chain.link_count), wp.transform, chain.device, requires_grad=q.requires_grad)
    kernel = chain_kernels("fk", chain, lambda module: _build_fk(chain, module))
    launch_batched(kernel, batch, params=[], batched=[q, body_q], device=chain.device, threads=threads)
    return body_q


def eval_jacobian(
    chain: KinematicChain,
    q,
    link,
    offset=(0.0, 0.0, 0.0),
    *,
    device=None,
    J: wp.array | None = None,
    X: wp.array | None = None,
    threads: int | None = None,
) -> tuple[wp.array, wp.array]:
    """Geometric Jacobians of a point on a link, and the point's pose, for a batch of joint configurations.

    Args:
        chain: the kinematic chain.
        q: (batch, dof) joint positions, rad or m (numpy or `wp.array2d[float]`), finite.
        link: link name or index.
        offset: (3,) point in the link frame, m (e.g. the TCP).
        device: Warp device (default: the chain's).
        J, X: optional caller-owned output arrays to fill, shapes as returned.
        threads: CPU threads (default: all cores).

    Returns:
        J: (batch, 6, dof) `wp.array3d[float]`, rows [v; w] = velocity of the point (m/s) and angular
            velocity of the link (rad/s) per unit joint velocity, world frame; zero columns for the
            joints that do not move the link.
        X: (batch,) `wp.transform` world pose of the point with the link's orientation, m.
    """
    chain = chain.on(device)
    link = _link_arg(chain, link)
    offset = check_vec3("offset", offset)
    q = chain.check_q("q", q)
    batch = q.shape[0]
    J = check_output(J, "J", (batch, 6, chain.dof), wp.float32, chain.device)
    X = check_output(X, "X", (batch,), wp.transform, chain.device)
    kernel = chain_kernels("jacobian", chain, lambda module: _build_jacobian(chain, link, module), link)
    X_L_G = wp.transform(*offset.tolist(), 0.0, 0.0, 0.0, 1.0)  # the type's constructor: no builtin dispatch per call
    launch_batched(kernel, batch, params=[X_L_G], batched=[q, J, X], device=chain.device, threads=threads)
    return J, X
