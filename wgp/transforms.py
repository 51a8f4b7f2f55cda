"""Batched rigid-transform helpers in numpy. Poses are 7-vectors [x, y, z, qx, qy, qz, qw] (Warp order).

Every function takes arrays with any leading batch shape, `(..., 4)` quaternions or `(..., 7)` poses.
"""

import numpy as np

from .errors import InputError

__all__ = [
    "check_poses",
    "quat_mul",
    "quat_conj",
    "quat_rotate",
    "quat_to_matrix",
    "matrix_to_quat",
    "quat_from_axis_angle",
    "quat_angle",
    "slerp",
    "pose_mul",
    "about_z_axis",
    "turned_about_z",
    "pose_inv",
    "pose_apply",
    "pose_from_matrix",
    "pose_to_matrix",
]

_UNIT_TOL = 1e-3


def check_poses(name: str, poses, *, shape_tail=(7,)) -> np.ndarray:
    """Return `poses` as float64 after checking the last axis is 7, values are finite and quaternions are unit."""
    arr = np.asarray(poses, dtype=np.float64)
    if arr.shape[-1:] != tuple(shape_tail):
        raise InputError(f"{name} must have shape (..., 7) [x, y, z, qx, qy, qz, qw], got {arr.shape}")
    if not np.isfinite(arr).all():
        idx = ", ".join(str(int(i)) for i in np.argwhere(~np.isfinite(arr))[0])
        raise InputError(f"{name} must hold finite poses, got {arr[~np.isfinite(arr)][0]:g} at [{idx}]")
    norm = np.linalg.norm(arr[..., 3:], axis=-1)
    if np.any(np.abs(norm - 1.0) > _UNIT_TOL):
        first = np.argwhere(np.abs(norm - 1.0) > _UNIT_TOL)[0]
        raise InputError(f"{name} must have unit quaternions [qx, qy, qz, qw] (norm within ±{_UNIT_TOL:g}), "
                         f"got norm {norm[tuple(first)]:.6f} at [{', '.join(str(int(i)) for i in first)}]")
    return arr


def quat_mul(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b of (..., 4) xyzw quaternions."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conj(q) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_rotate(q, v) -> np.ndarray:
    """Rotate (..., 3) vectors by (..., 4) unit quaternions."""
    q, v = np.asarray(q, dtype=np.float64), np.asarray(v, dtype=np.float64)
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_to_matrix(q) -> np.ndarray:
    """(..., 4) unit quaternions -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def matrix_to_quat(R) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions with qw >= 0."""
    R = np.asarray(R, dtype=np.float64)
    m = R.reshape(-1, 3, 3)
    t = np.trace(m, axis1=1, axis2=2)
    # Pick the largest of 4w², 4x², 4y², 4z² for numerical stability.
    cand = np.stack([t, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((m.shape[0], 4))
    for case in range(4):
        s = k == case
        if not s.any():
            continue
        a = m[s]
        if case == 0:
            r = np.sqrt(1.0 + t[s]) * 2
            q[s] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / r, (a[:, 0, 2] - a[:, 2, 0]) / r, (a[:, 1, 0] - a[:, 0, 1]) / r, 0.25 * r], 1)
        elif case == 1:
            r = np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2]) * 2
            q[s] = np.stack([0.25 * r, (a[:, 0, 1] + a[:, 1, 0]) / r, (a[:, 0, 2] + a[:, 2, 0]) / r, (a[:, 2, 1] - a[:, 1, 2]) / r], 1)
        elif case == 2:
            r = np.sqrt(1.0 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2]) * 2
            q[s] = np.stack([(a[:, 0, 1] + a[:, 1, 0]) / r, 0.25 * r, (a[:, 1, 2] + a[:, 2, 1]) / r, (a[:, 0, 2] - a[:, 2, 0]) / r], 1)
        else:
            r = np.sqrt(1.0 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1]) * 2
            q[s] = np.stack([(a[:, 0, 2] + a[:, 2, 0]) / r, (a[:, 1, 2] + a[:, 2, 1]) / r, 0.25 * r, (a[:, 1, 0] - a[:, 0, 1]) / r], 1)
    q *= np.where(q[:, 3:] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(R.shape[:-2] + (4,))


def quat_from_axis_angle(axis, angle) -> np.ndarray:
    """Quaternion of a rotation by `angle` (rad, (...)) about unit `axis` ((..., 3))."""
    axis = np.asarray(axis, dtype=np.float64)
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([axis * np.sin(half), np.cos(half) * np.ones_like(axis[..., :1])], axis=-1)


def quat_angle(a, b) -> np.ndarray:
    """Geodesic angle between rotations a and b, rad in [0, π]."""
    d = np.abs(np.sum(np.asarray(a, dtype=np.float64) * np.asarray(b, dtype=np.float64), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def slerp(a, b, t) -> np.ndarray:
    """Spherical interpolation from a (t=0) to b (t=1) along the shorter arc; t broadcasts over (...)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-6
    wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(small, 1.0, s))
    wb = np.where(small, t, np.sin(t * theta) / np.where(small, 1.0, s))
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def pose_mul(a, b) -> np.ndarray:
    """Compose (..., 7) poses: T_A_C = T_A_B ∘ T_B_C."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    p = a[..., :3] + quat_rotate(a[..., 3:], b[..., :3])
    return np.concatenate([p, quat_mul(a[..., 3:], b[..., 3:])], axis=-1)


def about_z_axis(a, point=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(..., 7) poses seen from the world z axis at the (3,) `point` of their own frame (m): (..., 2) that point's
    distance from the axis and height (m), and (..., 3, 3) rotation turned back by its azimuth φ, Rz(−φ) R. Neither
    changes when a pose turns about the axis."""
    a = np.asarray(a, dtype=np.float64)
    p = pose_apply(a, np.broadcast_to(np.asarray(point, np.float64), a.shape[:-1] + (3,)))
    phi = np.arctan2(p[..., 1], p[..., 0])
    c, s, zero, one = np.cos(phi), np.sin(phi), np.zeros_like(phi), np.ones_like(phi)
    R_back = np.stack([np.stack([c, s, zero], -1), np.stack([-s, c, zero], -1), np.stack([zero, zero, one], -1)], -2)
    return np.stack([np.hypot(p[..., 0], p[..., 1]), p[..., 2]], -1), R_back @ quat_to_matrix(a[..., 3:])


def turned_about_z(a, angle) -> np.ndarray:
    """(n, 7) poses `a` turned about the world z axis by (n,) angles (rad): Rz(angle) ∘ a."""
    q = quat_from_axis_angle((0.0, 0.0, 1.0), angle)
    return pose_mul(np.concatenate([np.zeros(q.shape[:-1] + (3,)), q], axis=-1), a)


def pose_inv(a) -> np.ndarray:
    """Inverse of (..., 7) poses."""
    a = np.asarray(a, dtype=np.float64)
    qi = quat_conj(a[..., 3:])
    return np.concatenate([-quat_rotate(qi, a[..., :3]), qi], axis=-1)


def pose_apply(a, points) -> np.ndarray:
    """Transform (..., 3) points by (..., 7) poses."""
    a = np.asarray(a, dtype=np.float64)
    return a[..., :3] + quat_rotate(a[..., 3:], points)


def pose_from_matrix(M) -> np.ndarray:
    """(..., 4, 4) homogeneous matrices -> (..., 7) poses."""
    M = np.asarray(M, dtype=np.float64)
    return np.concatenate([M[..., :3, 3], matrix_to_quat(M[..., :3, :3])], axis=-1)


def pose_to_matrix(a) -> np.ndarray:
    """(..., 7) poses -> (..., 4, 4) homogeneous matrices."""
    a = np.asarray(a, dtype=np.float64)
    M = np.zeros(a.shape[:-1] + (4, 4))
    M[..., :3, :3] = quat_to_matrix(a[..., 3:])
    M[..., :3, 3] = a[..., :3]
    M[..., 3, 3] = 1.0
    return M
