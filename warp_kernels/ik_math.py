"""The common math of the IK kernels: the tool point's folded joint chain, its FK and Jacobian in registers,
the pose error, a 6x6 Cholesky solve and the Jacobian conditioning.

A tool point is a point `offset` on a link with the link's orientation (e.g. the Panda TCP: `panda_hand`
plus 0.1034 m along +Z). `ik_chain_data(chain, link, offset)` folds the fixed joints between the
link's movable ancestor joints on the host, so FK and the Jacobian of the tool point touch only those
joints and no global memory beyond the small `IKChainData` arrays.

Building blocks (`@wp.func`): `ik_tip_fk`, `ik_tip_fk_jacobian`, `pose_error`, `cholesky6_solve`,
`ik_conditioning`. Joint vectors are `vec_q` (length `IK_MAX_DOF`; entries >= dof are unused).
"""

import math

import numpy as np
import warp as wp

from ._validate import InputError, check_vec3
from .chain import JOINT_FIXED, JOINT_REVOLUTE, KinematicChain, _link_arg

__all__ = [
    "IK_MAX_DOF",
    "vec_q",
    "mat_J",
    "IKChainData",
    "ik_chain_data",
    "ik_tip_fk",
    "ik_tip_fk_jacobian",
    "pose_error",
    "cholesky6_solve",
    "ik_conditioning",
]

wp.set_module_options({"enable_backward": False})

IK_MAX_DOF = 12  # largest chain dof the register kernels hold
vec_q = wp.types.vector(length=IK_MAX_DOF, dtype=wp.float32)
mat_J = wp.types.matrix(shape=(IK_MAX_DOF, 6), dtype=wp.float32)  # row k = Jacobian column of path joint k


@wp.struct
class IKChainData:
    """The movable ancestor joints of one tool point, fixed joints folded in (build with `ik_chain_data`)."""

    joint_X_p: wp.array[wp.transform]  # (count,) joint origin in the previous movable joint's child frame
    joint_axis: wp.array[wp.vec3]  # (count,) unit axis in the joint frame
    joint_type: wp.array[wp.int32]  # (count,) JOINT_REVOLUTE / JOINT_PRISMATIC
    joint_q_index: wp.array[wp.int32]  # (count,) column of q
    q_lower: wp.array[float]  # (dof,) rad or m
    q_upper: wp.array[float]  # (dof,) rad or m
    X_tip: wp.transform  # tool point and link orientation in the last movable joint's child frame
    count: int
    dof: int


def _tip_walk(jacobian: bool):
    """The one walk along the folded joints: `ik_tip_fk` (jacobian False) and `ik_tip_fk_jacobian` (True).

    Generated twice: `ik_tip_fk` taking the pose of `ik_tip_fk_jacobian` would run ~17 % slower
    (4.7 vs 3.9 M poses/s, Panda, CPU, 1 thread).
    """

    @wp.func(name="ik_tip_fk_jacobian" if jacobian else "ik_tip_fk")
    def walk(ik: IKChainData, q: vec_q):
        """World pose of the tool point for joint positions `q`, in registers (only the tool's ancestor joints
        are evaluated); `ik_tip_fk_jacobian` also returns its geometric Jacobian `J` (`mat_J`, row k = column
        of path joint k, [v; w] in the world frame, rows >= count zero).
        """
        X = wp.transform_identity()
        if wp.static(jacobian):
            J = mat_J()
        for k in range(ik.count):
            qv = q[ik.joint_q_index[k]]
            X = X * ik.joint_X_p[k]
            if wp.static(jacobian):
                axis = wp.quat_rotate(wp.transform_get_rotation(X), ik.joint_axis[k])
            if ik.joint_type[k] == JOINT_REVOLUTE:
                o = wp.transform_get_translation(X)
                if wp.static(jacobian):
                    J[k] = wp.spatial_vector(o[0], o[1], o[2], axis[0], axis[1], axis[2])  # origin, fixed up below
                # X * (0, rotation): the same numbers as the full transform product, without rotating a zero vector
                X = wp.transform(o, wp.transform_get_rotation(X) * wp.quat_from_axis_angle(ik.joint_axis[k], qv))
            else:
                if wp.static(jacobian):
                    J[k] = wp.spatial_vector(axis[0], axis[1], axis[2], 0.0, 0.0, 0.0)
                X = X * wp.transform(ik.joint_axis[k] * qv, wp.quat_identity())
        X = X * ik.X_tip
        if wp.static(jacobian):
            p = wp.transform_get_translation(X)
            for k in range(ik.count):
                if ik.joint_type[k] == JOINT_REVOLUTE:
                    w = wp.vec3(J[k, 3], J[k, 4], J[k, 5])
                    v = wp.cross(w, p - wp.vec3(J[k, 0], J[k, 1], J[k, 2]))
                    J[k] = wp.spatial_vector(v[0], v[1], v[2], w[0], w[1], w[2])
            return X, J
        else:
            return X

    return walk


ik_tip_fk = _tip_walk(False)
ik_tip_fk_jacobian = _tip_walk(True)


@wp.func
def pose_error(X: wp.transform, p_target: wp.vec3, r_target: wp.quat) -> wp.spatial_vector:
    """Error [p_target - p; rotation vector of r_target * r^-1] (m; rad, world frame) of pose `X`."""
    ep = p_target - wp.transform_get_translation(X)
    dq = r_target * wp.quat_inverse(wp.transform_get_rotation(X))
    if dq[3] < 0.0:
        dq = -dq
    v = wp.vec3(dq[0], dq[1], dq[2])
    s = wp.length(v)
    scale = float(2.0)
    if s > 1.0e-7:
        scale = 2.0 * wp.atan2(s, dq[3]) / s
    er = v * scale
    return wp.spatial_vector(ep[0], ep[1], ep[2], er[0], er[1], er[2])


@wp.func
def cholesky6_solve(A: wp.spatial_matrix, b: wp.spatial_vector) -> wp.spatial_vector:
    """Solve A x = b for a symmetric positive definite 6x6 A by Cholesky (pivots floored at 1e-12)."""
    L = wp.spatial_matrix()
    for j in range(6):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        d = wp.sqrt(wp.max(s, 1.0e-12))
        L[j, j] = d
        for i in range(j + 1, 6):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    y = wp.spatial_vector()
    for i in range(6):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * y[k]
        y[i] = t / L[i, i]
    x = wp.spatial_vector()
    for ii in range(6):
        i = 5 - ii
        t = y[i]
        for k in range(i + 1, 6):
            t -= L[k, i] * x[k]
        x[i] = t / L[i, i]
    return x


@wp.func
def _jacobi_eigvals6(A: wp.spatial_matrix) -> wp.spatial_vector:
    """Eigenvalues of a symmetric 6x6 matrix by cyclic Jacobi rotations (8 sweeps)."""
    M = A
    sweeps = int(8)  # a run-time bound: Warp unrolls range(8), and the IK module compiled ~30 % slower
    for _sweep in range(sweeps):
        for p in range(5):
            for r in range(p + 1, 6):
                apr = M[p, r]
                if wp.abs(apr) > 1.0e-30:
                    theta = (M[r, r] - M[p, p]) / (2.0 * apr)
                    t = wp.sign(theta) / (wp.abs(theta) + wp.sqrt(theta * theta + 1.0))
                    c = 1.0 / wp.sqrt(t * t + 1.0)
                    sn = t * c
                    for k in range(6):
                        mkp = M[k, p]
                        mkr = M[k, r]
                        M[k, p] = c * mkp - sn * mkr
                        M[k, r] = sn * mkp + c * mkr
                    for k in range(6):
                        mpk = M[p, k]
                        mrk = M[r, k]
                        M[p, k] = c * mpk - sn * mrk
                        M[r, k] = sn * mpk + c * mrk
    return wp.spatial_vector(M[0, 0], M[1, 1], M[2, 2], M[3, 3], M[4, 4], M[5, 5])


@wp.func
def ik_conditioning(ik: IKChainData, q: vec_q):
    """Condition number sigma_max / sigma_min (inf if singular) and Yoshikawa manipulability sqrt(det(J J^T)).

    Uses the unweighted 6 x dof tool Jacobian (m and rad mixed, as is conventional).
    """
    X, J = ik_tip_fk_jacobian(ik, q)
    A = wp.spatial_matrix()
    for k in range(ik.count):
        A += wp.outer(J[k], J[k])
    ev = _jacobi_eigvals6(A)
    lo = float(1.0e30)
    hi = float(0.0)
    det = float(1.0)
    for i in range(6):
        lo = wp.min(lo, ev[i])
        hi = wp.max(hi, ev[i])
        det *= wp.max(ev[i], 0.0)
    cond = float(wp.inf)
    if lo > 1.0e-12 * wp.max(hi, 1.0e-30):
        cond = wp.sqrt(hi / lo)
    return cond, wp.sqrt(det)


# ---------------------------------------------------------------------------------------------- host side


def _pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    x, y, z, w = pose[3:] / np.linalg.norm(pose[3:])
    M = np.eye(4)
    M[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    M[:3, 3] = pose[:3]
    return M


def _matrix_to_pose(M: np.ndarray) -> np.ndarray:
    R = M[:3, :3]
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q) / np.linalg.norm(q)
    return np.concatenate([M[:3, 3], q])


def ik_chain_data(chain: KinematicChain, link, offset=(0.0, 0.0, 0.0)) -> IKChainData:
    """The `IKChainData` of the tool point `offset` (m, in the link frame) on `link` (name or index), on the chain's device.

    Built once per (chain, link, offset) and kept with the chain (device copies of a chain build their own).
    """
    link = _link_arg(chain, link)
    check_vec3("offset", offset)
    offset = np.asarray(offset, dtype=np.float64).reshape(-1)  # folded in float64, like the joint origins
    key = ("ik_chain_data", link, *offset.tolist())
    if key not in chain._copies:
        chain._copies[key] = _build_ik_chain_data(chain, link, offset)
    return chain._copies[key]


def _build_ik_chain_data(chain: KinematicChain, link: int, offset: np.ndarray) -> IKChainData:
    if chain.dof > IK_MAX_DOF:
        raise InputError(f"chain must have at most {IK_MAX_DOF} dof (the IK kernels' limit), got {chain.dof}")
    path = []
    i = link
    while i >= 0:
        path.append(i)
        i = int(chain.parent[i])
    path.reverse()
    X_p, axes, types, q_index = [], [], [], []
    pending = np.eye(4)  # fixed transform accumulated since the last movable joint's child frame
    for i in path:
        pending = pending @ _pose_to_matrix(chain.joint_X_p[i].astype(np.float64))
        if chain.joint_type[i] != JOINT_FIXED:
            X_p.append(_matrix_to_pose(pending))
            axes.append(chain.joint_axis[i])
            types.append(int(chain.joint_type[i]))
            q_index.append(int(chain.joint_q_index[i]))
            pending = np.eye(4)
    if not X_p:
        raise InputError(f"link must have a movable joint between it and the root (the IK needs one), got {chain.link_names[link]!r}")
    pending = pending @ np.block([[np.eye(3), offset[:, None]], [np.zeros((1, 3)), 1.0]])
    tip = _matrix_to_pose(pending).astype(np.float32)
    dev = chain.device
    data = IKChainData()
    data.joint_X_p = wp.array(np.array(X_p, dtype=np.float32), dtype=wp.transform, device=dev)
    data.joint_axis = wp.array(np.array(axes, dtype=np.float32), dtype=wp.vec3, device=dev)
    data.joint_type = wp.array(np.array(types, dtype=np.int32), dtype=wp.int32, device=dev)
    data.joint_q_index = wp.array(np.array(q_index, dtype=np.int32), dtype=wp.int32, device=dev)
    data.q_lower = chain.data.q_lower
    data.q_upper = chain.data.q_upper
    data.X_tip = wp.transform(wp.vec3(*tip[:3]), wp.quat(*tip[3:]))
    data.count = len(X_p)
    data.dof = chain.dof
    return data
