"""`KinematicChain`: a kinematic tree as flat Warp arrays, buildable from plain arrays by any Warp project.

Links are numbered in topological order (a parent comes before its children). Link `i` hangs from
link `parent[i]` (-1 for a root) through joint `i`, whose origin `X_p[i]` is expressed in the parent
frame. A revolute joint rotates about `axis[i]` by q, a prismatic one slides along it; a fixed joint
has no coordinate. The joint's child frame is `X_p[i] * motion(q)`, so its axis passes through the
child frame origin and has the same coordinates in parent-origin and child frames.

Building blocks (`@wp.func`): `joint_transform`, that motion; `link_pose`, link l's world pose from the
link poses, held in a `wp.array[wp.transform]` or in registers. `chain_functions` (functions.py)
compiles them into per-chain forward kinematics.
"""

import hashlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import warp as wp

from ._validate import UNIT_QUAT_TOL, InputError, cached_copy, check_batch, resolve_device

__all__ = ["JOINT_FIXED", "JOINT_REVOLUTE", "JOINT_PRISMATIC", "ChainData", "KinematicChain", "joint_transform", "link_pose"]

JOINT_FIXED = wp.constant(0)
JOINT_REVOLUTE = wp.constant(1)
JOINT_PRISMATIC = wp.constant(2)


@wp.func
def _axis_quat(axis: wp.vec3, angle: float) -> wp.quat:
    """Rotation by `angle` (rad) about the unit `axis`."""
    h = 0.5 * angle
    return wp.quat(axis * wp.sin(h), wp.cos(h))


@wp.func
def joint_transform(joint_type: int, axis: wp.vec3, X_p: wp.transform, q: float) -> wp.transform:
    """Child frame of a joint in its parent frame: the origin `X_p` followed by the joint motion for q (rad or m)."""
    if joint_type == JOINT_REVOLUTE:
        return wp.transform(wp.transform_get_translation(X_p), wp.transform_get_rotation(X_p) * _axis_quat(axis, q))
    if joint_type == JOINT_PRISMATIC:
        return wp.transform(wp.transform_point(X_p, axis * q), wp.transform_get_rotation(X_p))
    return X_p


@wp.func
def link_pose(body_q: wp.array[wp.transform], l: int) -> wp.transform:
    """World pose of link l from `body_q`, (link_count,) world link poses in memory."""
    return body_q[l]


@wp.func
def link_pose(P: Any, l: int) -> wp.transform:
    """World pose of link l from `P`, a (link_count, 7) float matrix in registers, row l = [x, y, z, qx, qy, qz, qw]."""
    return wp.transform(wp.vec3(P[l, 0], P[l, 1], P[l, 2]), wp.quat(P[l, 3], P[l, 4], P[l, 5], P[l, 6]))


@wp.struct
class ChainData:
    """The chain's arrays as one kernel argument (pass `chain.data`)."""

    parent: wp.array[wp.int32]  # (link_count,) parent link index, -1 for a root
    joint_type: wp.array[wp.int32]  # (link_count,) JOINT_FIXED / JOINT_REVOLUTE / JOINT_PRISMATIC
    joint_axis: wp.array[wp.vec3]  # (link_count,) unit axis in the joint frame
    joint_X_p: wp.array[wp.transform]  # (link_count,) joint origin in the parent link frame
    joint_q_index: wp.array[wp.int32]  # (link_count,) column of q driving the joint, -1 if fixed
    q_lower: wp.array[float]  # (dof,) rad or m
    q_upper: wp.array[float]  # (dof,) rad or m
    link_count: int
    dof: int


@dataclass(frozen=True, eq=False)
class KinematicChain:
    """An immutable kinematic tree on one Warp device.

    Build it with `KinematicChain.from_arrays(...)`; `wgp.robot` builds the Panda's from its URDF.
    `data` is the `ChainData` struct to pass to kernels; the numpy fields keep the host copy.
    """

    link_names: tuple[str, ...]
    joint_names: tuple[str, ...]  # names of the dof joints, in q order
    parent: np.ndarray  # (link_count,) int32
    joint_type: np.ndarray  # (link_count,) int32
    joint_axis: np.ndarray  # (link_count, 3) float32
    joint_X_p: np.ndarray  # (link_count, 7) float32, [x, y, z, qx, qy, qz, qw]
    joint_q_index: np.ndarray  # (link_count,) int32
    q_lower: np.ndarray  # (dof,) float32
    q_upper: np.ndarray  # (dof,) float32
    device: wp.Device
    data: ChainData = field(repr=False)
    _copies: dict = field(default_factory=dict, repr=False)

    @property
    def link_count(self) -> int:
        return len(self.link_names)

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    @cached_property
    def digest(self) -> str:
        """16 hex digits of the sha1 of the structure and constants (names and limits excluded)."""
        h = hashlib.sha1()
        for a in (self.parent, self.joint_type, self.joint_axis, self.joint_X_p, self.joint_q_index):
            h.update(a.tobytes())
        return h.hexdigest()[:16]

    def link_index(self, name: str) -> int:
        """Index of the link called `name`; raises `InputError` naming the known links."""
        try:
            return self.link_names.index(name)
        except ValueError:
            raise InputError(f"link must be one of {', '.join(self.link_names)}, got {name!r} (unknown link)") from None

    def on(self, device) -> "KinematicChain":
        """This chain on `device` (None = its own); copies are made once and cached."""
        return cached_copy(self, device, self._rebuild)

    def _rebuild(self, device) -> "KinematicChain":
        return KinematicChain.from_arrays(
            link_names=self.link_names,
            joint_names=self.joint_names,
            parent=self.parent,
            joint_type=self.joint_type,
            joint_axis=self.joint_axis,
            joint_X_p=self.joint_X_p,
            joint_q_index=self.joint_q_index,
            q_lower=self.q_lower,
            q_upper=self.q_upper,
            device=device,
        )

    @staticmethod
    def from_arrays(
        *,
        parent,
        joint_type,
        joint_axis,
        joint_X_p,
        q_lower,
        q_upper,
        joint_q_index=None,
        link_names=None,
        joint_names=None,
        device=None,
    ) -> "KinematicChain":
        """Validate plain arrays and upload them.

        Args:
            parent: (link_count,) parent index per link, -1 for a root; parents come first.
            joint_type: (link_count,) 0 fixed, 1 revolute, 2 prismatic.
            joint_axis: (link_count, 3) joint axis (normalised here).
            joint_X_p: (link_count, 7) joint origin in the parent frame, [x, y, z, qx, qy, qz, qw].
            q_lower, q_upper: (dof,) joint limits, rad or m.
            joint_q_index: (link_count,) column of q per joint, -1 if fixed; default: movable joints in order.
            link_names, joint_names: optional names; default "link_i" / "joint_i".
            device: Warp device.
        """
        device = resolve_device(device)
        parent = np.asarray(parent, dtype=np.int32).reshape(-1)
        n = parent.shape[0]
        joint_type = np.asarray(joint_type, dtype=np.int32).reshape(-1)
        joint_axis = np.asarray(joint_axis, dtype=np.float64).reshape(-1, 3) if n else np.zeros((0, 3))
        joint_X_p = np.asarray(joint_X_p, dtype=np.float64).reshape(-1, 7) if n else np.zeros((0, 7))
        if n == 0:
            raise InputError("parent must have at least one link, got 0 links")
        for name, arr in (("joint_type", joint_type), ("joint_axis", joint_axis), ("joint_X_p", joint_X_p)):
            if arr.shape[0] != n:
                raise InputError(f"{name} must have one row per link ({n}, as parent), got {arr.shape[0]} rows")
        bad = np.flatnonzero(~np.isin(joint_type, (0, 1, 2)))
        if bad.size:
            raise InputError(f"joint_type must hold only 0 (fixed), 1 (revolute), 2 (prismatic), got {joint_type[bad[0]]} at [{bad[0]}]")
        bad = np.flatnonzero((parent >= np.arange(n)) | (parent < -1))
        if bad.size:
            i = int(bad[0])
            raise InputError(f"parent[{i}] must be -1 or an index < {i} (links in topological order), got {parent[i]}")
        movable = joint_type != 0
        axis_norm = np.linalg.norm(joint_axis, axis=1)
        bad = np.flatnonzero(movable & (axis_norm < 1e-9))
        if bad.size:
            raise InputError(f"joint_axis must be non-zero for every movable joint, got {joint_axis[bad[0]].tolist()} at [{bad[0]}]")
        joint_axis = np.where(movable[:, None], joint_axis / np.maximum(axis_norm, 1e-12)[:, None], joint_axis)
        quat_norm = np.linalg.norm(joint_X_p[:, 3:], axis=1)
        bad = np.flatnonzero(np.abs(quat_norm - 1.0) > UNIT_QUAT_TOL)
        if bad.size:
            raise InputError(f"joint_X_p must have unit quaternions [qx, qy, qz, qw] (norm within ±{UNIT_QUAT_TOL:g}), "
                             f"got norm {quat_norm[bad[0]]:.6f} at [{bad[0]}]")
        if joint_q_index is None:
            joint_q_index = np.where(movable, np.cumsum(movable) - 1, -1)
        joint_q_index = np.asarray(joint_q_index, dtype=np.int32).reshape(-1)
        dof = int(movable.sum())
        if sorted(joint_q_index[movable].tolist()) != list(range(dof)) or np.any(joint_q_index[~movable] != -1):
            raise InputError(f"joint_q_index must map the movable joints one-to-one onto 0..{dof - 1} and be -1 for fixed joints, "
                             f"got {joint_q_index.tolist()}")
        q_lower = np.asarray(q_lower, dtype=np.float32).reshape(-1)
        q_upper = np.asarray(q_upper, dtype=np.float32).reshape(-1)
        if q_lower.shape != (dof,) or q_upper.shape != (dof,):
            raise InputError(f"q_lower and q_upper must have shape ({dof},) (one entry per movable joint), "
                             f"got {q_lower.shape} and {q_upper.shape}")
        bad = np.flatnonzero(q_lower > q_upper)
        if bad.size:
            raise InputError(f"q_lower[{bad[0]}] must be <= q_upper[{bad[0]}] = {q_upper[bad[0]]:g}, got {q_lower[bad[0]]:g}")
        link_names = tuple(link_names) if link_names is not None else tuple(f"link_{i}" for i in range(n))
        if joint_names is None:
            joint_names = tuple(f"joint_{i}" for i in range(dof))
        joint_names = tuple(joint_names)
        if len(link_names) != n or len(joint_names) != dof:
            raise InputError(f"link_names and joint_names must have {n} and {dof} names, got {len(link_names)} and {len(joint_names)}")

        data = ChainData()
        data.parent = wp.array(parent, dtype=wp.int32, device=device)
        data.joint_type = wp.array(joint_type, dtype=wp.int32, device=device)
        data.joint_axis = wp.array(joint_axis.astype(np.float32), dtype=wp.vec3, device=device)
        data.joint_X_p = wp.array(joint_X_p.astype(np.float32), dtype=wp.transform, device=device)
        data.joint_q_index = wp.array(joint_q_index, dtype=wp.int32, device=device)
        data.q_lower = wp.array(q_lower, dtype=float, device=device)
        data.q_upper = wp.array(q_upper, dtype=float, device=device)
        data.link_count = n
        data.dof = dof
        return KinematicChain(
            link_names=link_names,
            joint_names=joint_names,
            parent=parent,
            joint_type=joint_type,
            joint_axis=joint_axis.astype(np.float32),
            joint_X_p=joint_X_p.astype(np.float32),
            joint_q_index=joint_q_index,
            q_lower=q_lower,
            q_upper=q_upper,
            device=device,
            data=data,
        )

    def check_q(self, name: str, q) -> wp.array:
        """Validate a (batch, dof) joint array (finite floats) and return it as float32 on the chain's device."""
        return check_batch(name, q, self.dof, self.device)


def _link_arg(chain: KinematicChain, link) -> int:
    """Index of `link`, a link name or index: the one link-argument check of the launchers and `chain_functions`."""
    if isinstance(link, str):
        return chain.link_index(link)
    if not isinstance(link, (int, np.integer)) or not 0 <= int(link) < chain.link_count:
        raise InputError(f"link must be a link name or an index in [0, {chain.link_count}), got {link!r}")
    return int(link)
