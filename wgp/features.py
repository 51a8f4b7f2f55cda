"""Input encodings of the feasibility model (paper, "Model Architecture" and "Ablation Studies").

A candidate (ᵂT_Oi, ᴼⁱT_G, ᵂT_Of) becomes three blocks, each a batch of float32 rows:

- ``pose``: φ_G = [t_G, r(R_G)], then φ_i = [t_i, r(R_i)] and φ_f = [t_f, r(R_f)] (Frms Abs), or the
  one relative block φ_Δ = [t_Δ, r(R_Δ)] with t_Δ = t_f − t_i and R_Δ = R_f R_iᵀ (Frms Rel, which
  replaces both object blocks);
- ``corners`` (Crn on): the 8 × 3 world corners of the cuboid at ᵂT_Of, order e a d h f b c g
  (`wgp.scene.cuboid_corners`), flattened to 24;
- ``meta`` (Meta on): the dataset's [u_frac, v_frac, onehot(face)] (8);
- ``ik_wrist`` (variant ik_wrist only, ours): the gripper's pose at G(f), ᵂT_Of ᴼⁱT_G, seen from the robot
  base's z axis at the Panda's wrist centre (`gripper_about_base`: distance and height over the workspace
  scale, the turned-back rotation's first two columns; 8), read by the model's IK tower alone.

Rotations r(·): ``6d`` = the first two columns of R (Zhou et al., the paper's text; the default), or
``quat`` = [qx, qy, qz, qw] with qw ≥ 0 (the dims of the paper's table). Gpose Pick uses ᴼⁱT_G;
Gpose Place uses the grasp carried to the place stage, expressed in O_i: ᴼⁱT_Gf = Δ ᴼⁱT_G with
Δ = ᵂT_Oi⁻¹ ᵂT_Of.

Positions are normalised by fixed scales (`Normalization`, stored with a checkpoint): the grasp at
pick by the cuboid size (t_G / size, per axis); world positions (t_i, t_f, corners) by the workspace,
(t − c) / s with c the workspace centre at z = 0 and s = its half-spans (z uses the larger one); the
transport-sized vectors t_Δ and the Gpose-Place grasp by s alone.

Variants (the paper's Table 2): main = Abs, Meta, Crn, Pick; a1 = main without Crn; a2 = Rel;
a3 = main without Meta; a4 = Gpose Place. Dims (`FeatureSpec.dims`): quat 53, 29, 46, 45, 53; 6d 59,
35, 50, 51, 59. Not in the paper: ik_wrist = main whose IK head is a separate MLP on the ``ik_wrist`` block
(joint 1 is the base axis, so IK feasibility does not depend on the azimuth that block forgets; on unseen
poses the trunk's IK head keys on the poses it has seen, docs/model.md).
"""

import enum
import functools
from dataclasses import asdict, dataclass

import numpy as np

from .errors import InputError
from .scene import cuboid_corners
from .transforms import about_z_axis, check_poses, matrix_to_quat, pose_inv, pose_mul, quat_to_matrix

__all__ = ["Rotation", "VARIANTS", "FeatureSpec", "Normalization", "feature_spec", "encode", "gripper_about_base",
           "rotation_encode", "rotation_decode"]


class Rotation(str, enum.Enum):
    """Rotation encoding r(R)."""

    SIXD = "6d"
    QUAT = "quat"


VARIANTS = {
    "main": dict(frames="abs", meta=True, corners=True, gpose="pick"),
    "a1": dict(frames="abs", meta=True, corners=False, gpose="pick"),
    "a2": dict(frames="rel", meta=True, corners=True, gpose="pick"),
    "a3": dict(frames="abs", meta=False, corners=True, gpose="pick"),
    "a4": dict(frames="abs", meta=True, corners=True, gpose="place"),
    "ik_wrist": dict(frames="abs", meta=True, corners=True, gpose="pick", ik_wrist=True),
}
"""Variant name -> its Frms / Meta / Crn / Gpose settings (the paper's Table 2 rows; ik_wrist is ours)."""


@dataclass(frozen=True)
class FeatureSpec:
    """Which blocks a model sees (build with `feature_spec`)."""

    variant: str
    rotation: Rotation
    frames: str  # "abs" | "rel"
    meta: bool
    corners: bool
    gpose: str  # "pick" | "place"
    ik_wrist: bool = False  # an IK tower on G(f) seen from the base axis at the wrist centre (ours)

    @property
    def rot_dim(self) -> int:
        return 6 if self.rotation is Rotation.SIXD else 4

    @property
    def dims(self) -> dict:
        """Width of each block: {"pose": ..., "corners": 24 or 0, "meta": 8 or 0, "ik_wrist": 8 or 0}."""
        blocks = 2 if self.frames == "rel" else 3
        return {"pose": blocks * (3 + self.rot_dim), "corners": 24 * self.corners, "meta": 8 * self.meta,
                "ik_wrist": 8 * self.ik_wrist}

    @property
    def dim(self) -> int:
        """Total input width."""
        return sum(self.dims.values())

    def to_dict(self) -> dict:
        return {**asdict(self), "rotation": self.rotation.value}


def feature_spec(variant: str = "main", rotation: str = "6d") -> FeatureSpec:
    """The FeatureSpec of a Table 2 variant ("main", "a1" … "a4"; or ours, "ik_wrist") and rotation encoding ("6d" or
    "quat")."""
    if variant not in VARIANTS:
        raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    try:
        rot = Rotation(rotation)
    except ValueError:
        raise InputError(f"rotation must be one of {', '.join(r.value for r in Rotation)}, got {rotation!r}") from None
    return FeatureSpec(variant=variant, rotation=rot, **VARIANTS[variant])


@dataclass(frozen=True)
class Normalization:
    """Fixed position scales (m): the cuboid size and the workspace rectangle (x_min, x_max, y_min, y_max)."""

    cuboid_size: tuple[float, float, float]
    workspace: tuple[float, float, float, float]

    @staticmethod
    def from_scene(scene) -> "Normalization":
        return Normalization(tuple(float(v) for v in scene.cuboid_size), tuple(float(v) for v in scene.workspace))

    @property
    def world_centre(self) -> np.ndarray:
        x0, x1, y0, y1 = self.workspace
        return np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0])

    @property
    def world_scale(self) -> np.ndarray:
        x0, x1, y0, y1 = self.workspace
        hx, hy = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
        return np.array([hx, hy, max(hx, hy)])

    def to_dict(self) -> dict:
        return {"cuboid_size": list(self.cuboid_size), "workspace": list(self.workspace)}


def rotation_encode(R: np.ndarray, rotation: Rotation) -> np.ndarray:
    """(n, 3, 3) rotation matrices -> (n, 6) first two columns, or (n, 4) quaternions with qw >= 0."""
    if rotation is Rotation.SIXD:
        return np.concatenate([R[:, :, 0], R[:, :, 1]], axis=1)
    q = matrix_to_quat(R)
    return np.where(q[:, 3:4] < 0, -q, q)


def rotation_decode(r: np.ndarray, rotation: Rotation) -> np.ndarray:
    """Inverse of `rotation_encode` (6d by Gram–Schmidt): (n, 6) or (n, 4) -> (n, 3, 3)."""
    if rotation is Rotation.QUAT:
        return quat_to_matrix(r / np.linalg.norm(r, axis=1, keepdims=True))
    a, b = r[:, :3], r[:, 3:]
    b1 = a / np.linalg.norm(a, axis=1, keepdims=True)
    b2 = b - np.sum(b1 * b, axis=1, keepdims=True) * b1
    b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
    return np.stack([b1, b2, np.cross(b1, b2)], axis=2)


@functools.cache
def _panda_wrist_centre() -> np.ndarray:
    """(3,) the Panda's wrist centre in its TCP frame (m), read once: `encode` runs it on every batch it encodes."""
    from .robot import load_robot, reach_bound  # only here: the robot model imports Warp

    return reach_bound(load_robot()).wrist_centre


def gripper_about_base(T_W_O, T_O_G, point=None) -> np.ndarray:
    """(n, 8) float64: the gripper's pose ᵂT_O ᴼT_G ((n, 7) each) seen from the robot base's z axis at the (3,)
    `point` of the TCP frame (m; default the Panda's wrist centre, `wgp.robot.ReachBound.wrist_centre`, 0.21 m
    behind the TCP: joint 1 turns the arm towards the wrist): that point's distance from the axis and height (m),
    then the first two columns of the rotation turned back by its azimuth (`wgp.transforms.about_z_axis`)."""
    point = _panda_wrist_centre() if point is None else point
    radius_height, R = about_z_axis(pose_mul(np.asarray(T_W_O, np.float64), np.asarray(T_O_G, np.float64)), point)
    return np.concatenate([radius_height, R[:, :, 0], R[:, :, 1]], axis=1)


def _block(t: np.ndarray, R: np.ndarray, rotation: Rotation) -> np.ndarray:
    return np.concatenate([t, rotation_encode(R, rotation)], axis=1)


def encode(spec: FeatureSpec, norm: Normalization, T_W_Oi, T_Oi_G, T_W_Of, meta=None) -> dict[str, np.ndarray]:
    """Encode a batch of candidates.

    Args:
        spec: the blocks (`feature_spec`).
        norm: the position scales.
        T_W_Oi, T_Oi_G, T_W_Of: (n, 7) poses [x, y, z, qx, qy, qz, qw] (m, unit quaternions).
        meta: (n, 8) grasp meta, needed when `spec.meta`.

    Returns:
        {"pose": (n, dims["pose"]), "corners": (n, 24), "meta": (n, 8), "ik_wrist": (n, 8)} float32; absent
        blocks are left out.
    """
    T_W_Oi, T_Oi_G, T_W_Of = (check_poses(k, v).reshape(-1, 7) for k, v in
                              (("T_W_Oi", T_W_Oi), ("T_Oi_G", T_Oi_G), ("T_W_Of", T_W_Of)))
    n = len(T_W_Oi)
    if not len(T_Oi_G) == len(T_W_Of) == n:
        raise InputError(f"T_W_Oi, T_Oi_G and T_W_Of must have the same rows, got {n}, {len(T_Oi_G)}, {len(T_W_Of)}")
    c, s, size = norm.world_centre, norm.world_scale, np.asarray(norm.cuboid_size)
    R_i, R_f = quat_to_matrix(T_W_Oi[:, 3:]), quat_to_matrix(T_W_Of[:, 3:])
    if spec.gpose == "pick":
        grasp = _block(T_Oi_G[:, :3] / size, quat_to_matrix(T_Oi_G[:, 3:]), spec.rotation)
    else:
        T_Oi_Gf = pose_mul(pose_mul(pose_inv(T_W_Oi), T_W_Of), T_Oi_G)
        grasp = _block(T_Oi_Gf[:, :3] / s, quat_to_matrix(T_Oi_Gf[:, 3:]), spec.rotation)
    if spec.frames == "abs":
        blocks = [grasp, _block((T_W_Oi[:, :3] - c) / s, R_i, spec.rotation), _block((T_W_Of[:, :3] - c) / s, R_f, spec.rotation)]
    else:
        blocks = [grasp, _block((T_W_Of[:, :3] - T_W_Oi[:, :3]) / s, R_f @ np.swapaxes(R_i, 1, 2), spec.rotation)]
    out = {"pose": np.concatenate(blocks, axis=1).astype(np.float32)}
    if spec.corners:
        local = cuboid_corners(size, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # (8, 3) in O, order e a d h f b c g
        corners = T_W_Of[:, None, :3] + local @ np.swapaxes(R_f, 1, 2)  # (n, 8, 3) in W
        out["corners"] = ((corners - c) / s).reshape(n, 24).astype(np.float32)
    if spec.meta:
        if meta is None:
            raise InputError(f"variant {spec.variant} needs the grasp meta (n, 8)")
        meta = np.array(meta, dtype=np.float32)  # a writable copy (torch wraps it)
        if meta.shape != (n, 8) or not np.isfinite(meta).all():
            raise InputError(f"meta must be ({n}, 8) finite values, got shape {meta.shape}")
        out["meta"] = meta
    if spec.ik_wrist:
        wrist = gripper_about_base(T_W_Of, T_Oi_G)
        wrist[:, :2] /= s[2]
        out["ik_wrist"] = wrist.astype(np.float32)
    return out
