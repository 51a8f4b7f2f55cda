"""Per-chain `@wp.func` building blocks that work in registers, for use inside any `@wp.kernel`: forward
kinematics, the tool Jacobian and the environment distance of one configuration.

`chain_functions(chain, tool_link, tool_offset)` compiles the chain's structure and constants into the
functions (`wp.static`, loops unrolled) and returns them as a frozen `ChainFunctions`::

    fns = wk.chain_functions(chain, "panda_hand", (0.0, 0.0, 0.1034))

    @wp.kernel
    def tool_poses(q_in: wp.array2d[float], X_out: wp.array[wp.transform]):
        b = wp.tid()
        X_out[b] = fns.fk_tool(q_in[b])

Every function takes `q`, anything indexable holding at least `dof` joint positions (rad or m) in q
order: a row `q_in[b]` of a `wp.array2d[float]` (read in place), a `fns.vec_q`, or any longer float
vector. Only `fk_links` writes memory (the output the caller passes); the others keep every pose in
registers and evaluate only the links they need. `eval_fk`, `eval_jacobian` and the collision sweeps
launch these same functions, so a user kernel reproduces their numbers bit for bit. `fk_tool` and
`jacobian_at` are one walk along the tool path (`tool_walk`); `env_distance` is the sweeps'
`spheres.links_env_distance` on the link poses in registers.

The IK step is not generated per chain: `ik_lm_solve` / `ik_multi_seed_solve` (`warp_kernels.ik_lm`)
take the tool's `ik_chain_data(chain, link, offset)` and `IKConfig().settings()` as kernel arguments,
with their own FK of the folded joints (`ik_math`).
"""

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from ._launch import chain_kernels
from ._validate import check_poses, check_vec3
from .chain import JOINT_FIXED, JOINT_REVOLUTE, KinematicChain, _link_arg, joint_transform, link_pose
from .spheres import SphereModelData, links_env_distance

__all__ = ["ChainFunctions", "chain_functions"]


@dataclass(frozen=True, eq=False)
class ChainFunctions:
    """The generated `@wp.func`s of one chain and tool frame G = tool link * tool offset.

    Call them inside a `@wp.kernel` (`q`: see the module docstring):

    - `fk_tool(q) -> wp.transform`: world pose of G; only the tool link's ancestor joints are evaluated.
    - `fk_links(q, body_q)`: writes the world pose of every link into `body_q[i]`, i < `link_count`
      (e.g. a row `body_q_out[b]` of a `wp.array2d[wp.transform]`).
    - `jacobian_tool(q) -> (wp.transform, mat_J)`: the pose of G and its geometric Jacobian, 6 x dof,
      rows [v; w] = linear velocity of G's origin (m/s) and angular velocity (rad/s) per unit joint
      velocity, world frame; joints that do not move the tool link get zero columns.
    - `jacobian_at(q, X_L_G)`: the same for a frame `X_L_G` (wp.transform) in the tool link frame
      given at run time (`eval_jacobian` launches this one).
    - `env_distance(model, env, q, cutoff, stop_below) -> (float, int)`: the smallest signed distance
      (m, negative = penetration) of the environment-flagged links' spheres (`model`: the
      `SphereModelData` of this chain) to `env` (`BoxEnvData` or `MeshEnvData`), saturated at
      `cutoff`, and its link (-1 if nothing came below `cutoff`). Returns as soon as the distance is
      below `stop_below` (pass -inf for the exact minimum, the `d_env` of `sweep_collisions`).
    """

    dof: int
    link_count: int
    tool_link: int
    tool_offset: tuple  # (7,) G in the tool link frame, [x, y, z, qx, qy, qz, qw], m
    vec_q: type  # wp.types.vector(length=dof, dtype=float32): a configuration in registers
    mat_J: type  # wp.types.matrix(shape=(6, dof), dtype=float32): what jacobian_tool returns
    fk_tool: Any
    fk_links: Any
    jacobian_tool: Any
    env_distance: Any
    jacobian_at: Any


def _tool_offset(value) -> np.ndarray:
    """(7,) float32 pose of G in the tool link frame from a (3,) position (m) or a (7,) pose."""
    if np.shape(value) == (3,):
        return np.concatenate([check_vec3("tool_offset", value), np.float32([0, 0, 0, 1])])
    return check_poses("tool_offset", value, 1, "cpu").numpy()[0]


def chain_functions(chain: KinematicChain, tool_link=None, tool_offset=(0.0, 0.0, 0.0)) -> ChainFunctions:
    """The register-level building blocks of `chain` with tool frame G = `tool_link` * `tool_offset`.

    Built once per chain structure and tool (cached), whatever the chain's device.

    Args:
        chain: the kinematic chain.
        tool_link: link name or index carrying G; default the last link.
        tool_offset: (3,) position (m) or (7,) pose [x, y, z, qx, qy, qz, qw] of G in the tool link frame.
    """
    tool = chain.link_count - 1 if tool_link is None else _link_arg(chain, tool_link)
    offset = _tool_offset(tool_offset)
    key = hashlib.sha1(offset.tobytes()).hexdigest()[:8]
    return chain_kernels("functions", chain, lambda module: _build(chain, tool, offset, module), tool, key)


def _build(chain: KinematicChain, tool: int, offset: np.ndarray, module: str) -> ChainFunctions:
    n, dof = chain.link_count, chain.dof
    parent = chain.parent.tolist()
    jtype = chain.joint_type.tolist()
    col = [max(c, 0) for c in chain.joint_q_index.tolist()]  # fixed joints ignore their (unused) q entry
    axis = [wp.vec3(*a) for a in chain.joint_axis.tolist()]
    X_p = [wp.transform(wp.vec3(*x[:3]), wp.quat(*x[3:])) for x in chain.joint_X_p.tolist()]
    X_L_G = wp.transform(wp.vec3(*offset[:3].tolist()), wp.quat(*offset[3:].tolist()))
    path, i = [], tool  # the tool link and its ancestors, root first
    while i >= 0:
        path.insert(0, i)
        i = parent[i]
    revolute = [i for i in path if jtype[i] == JOINT_REVOLUTE]
    vec_q = wp.types.vector(length=max(dof, 1), dtype=wp.float32)
    mat_J = wp.types.matrix(shape=(6, max(dof, 1)), dtype=wp.float32)
    mat_links = wp.types.matrix(shape=(n, 7), dtype=wp.float32)  # row i: link i's world pose [p, quat]

    @wp.func(module=module)
    def _link_poses(q: Any) -> mat_links:
        """World poses of all links, in registers (the running pose carries a serial chain)."""
        P = mat_links()
        X = wp.transform_identity()
        for i in range(wp.static(n)):
            X_j = joint_transform(wp.static(jtype[i]), wp.static(axis[i]), wp.static(X_p[i]), q[wp.static(col[i])])
            if wp.static(parent[i] < 0):
                X = X_j
            elif wp.static(parent[i] == i - 1):
                X = X * X_j
            else:
                X = link_pose(P, wp.static(parent[i])) * X_j
            for c in range(7):
                P[i, c] = X[c]
        return P

    def tool_walk(jacobian: bool):
        """The one walk along the tool path, `(q, X_L_G) ->` the pose of G, with `jacobian` also its Jacobian.

        Generated twice: `fk_tool` calling the Jacobian's walk for the pose alone would run ~2.5 % slower
        (6.2 vs 6.1 M poses/s, Panda, CPU, 1 thread).
        """

        @wp.func(module=module, name="jacobian_at" if jacobian else "_tool_pose")
        def walk(q: Any, X_L_G: wp.transform):
            if wp.static(jacobian):
                J = mat_J()
            X = wp.transform_identity()
            for k in range(wp.static(len(path))):
                X_j = joint_transform(wp.static(jtype[path[k]]), wp.static(axis[path[k]]), wp.static(X_p[path[k]]), q[wp.static(col[path[k]])])
                if wp.static(k == 0):
                    X = X_j
                else:
                    X = X * X_j
                if wp.static(jacobian and jtype[path[k]] != JOINT_FIXED):
                    # the axis in the world; a revolute column holds the joint origin until G is known
                    a = wp.transform_vector(X, wp.static(axis[path[k]]))
                    v = a
                    w = wp.vec3(0.0)
                    if wp.static(jtype[path[k]] == JOINT_REVOLUTE):
                        v = wp.transform_get_translation(X)
                        w = a
                    for r in range(3):
                        J[r, wp.static(col[path[k]])] = v[r]
                        J[r + 3, wp.static(col[path[k]])] = w[r]
            X_G = X * X_L_G
            if wp.static(jacobian):
                p = wp.transform_get_translation(X_G)
                for k in range(wp.static(len(revolute))):
                    c = wp.static(col[revolute[k]])
                    v = wp.cross(wp.vec3(J[3, c], J[4, c], J[5, c]), p - wp.vec3(J[0, c], J[1, c], J[2, c]))
                    for r in range(3):
                        J[r, c] = v[r]
                return X_G, J
            else:
                return X_G

        return walk

    tool_pose, jacobian_at = tool_walk(False), tool_walk(True)

    @wp.func(module=module)
    def fk_tool(q: Any) -> wp.transform:
        return tool_pose(q, wp.static(X_L_G))

    @wp.func(module=module)
    def fk_links(q: Any, body_q: Any):
        P = _link_poses(q)
        for i in range(wp.static(n)):
            body_q[i] = link_pose(P, i)

    @wp.func(module=module)
    def jacobian_tool(q: Any):
        return jacobian_at(q, wp.static(X_L_G))

    @wp.func(module=module)
    def env_distance(model: SphereModelData, env: Any, q: Any, cutoff: float, stop_below: float):
        # the sweeps' link loop, not a copy unrolled here: ~9 % slower than that copy was (CPU, Panda, pedestals)
        return links_env_distance(model, env, _link_poses(q), cutoff, stop_below)

    return ChainFunctions(
        dof=dof, link_count=n, tool_link=tool, tool_offset=tuple(offset.tolist()), vec_q=vec_q, mat_J=mat_J,
        fk_tool=fk_tool, fk_links=fk_links, jacobian_tool=jacobian_tool, env_distance=env_distance, jacobian_at=jacobian_at,
    )
