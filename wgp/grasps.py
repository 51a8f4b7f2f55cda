"""Grasp candidates on the cuboid: Algorithm 1 (GenerateGrasps) of the paper, in the object frame O.

Per face f ∈ {+X, -X, +Y, -Y, +Z, -Z} (index 0..5, `wgp.scene.FACES`):

- n = outward normal; L, S = the longer / shorter of the two in-plane object axes (positive
  direction; on a tie the lower axis index is L); approach a = -n.
- Lattice point (contact on the face)::

      c = FaceCenter(f) + (u_frac - 0.5)·|L|·L + (v_frac - 0.5)·|S|·S

  with |L|, |S| the edge lengths, so u_frac, v_frac ∈ [0, 1] run from one edge to the other.
- TCP position p_loc = c - grasp_depth·n. **Sign convention:** the paper writes p_loc = … + d_off·n
  ("slightly offset outward"); we store the opposite, `grasp_depth = -d_off` > 0, which puts the
  TCP inside the face so that the Panda finger pads (the TCP is ~9 mm short of the fingertips)
  overlap the object for a friction grasp.
- Base tool frame R_base = [x, y, z] with z = a (approach, +Z_tool), y = S (closing axis, the
  Panda hand's Y) and x = y × z. Tool rotations R = {Rz(roll) · Ry(tilt)} applied in the tool
  frame: roll about the approach axis, tilt about the closing axis, so every rotation keeps the
  fingers closing along S. Default R = rolls {0, π} × tilts {0} (|R| = 2; the two rolls are the
  same finger contact with the wrist turned half a turn, which IK sees differently).
- Filter by the gripper opening: keep a grasp iff the object's far side along the closing axis
  fits in the open jaw, |S|/2 + |v_frac - 0.5|·|S| + clearance <= max_opening / 2. For the
  14.3 × 9.15 × 5.1 cm cuboid the ±Z faces (|S| = 9.15 cm > 8 cm) drop and every survivor closes
  across the 5.1 cm object Z edge.

Grasp ids are a pure function of the lattice indices,
``grasp_id = ((face · |U| + iu) · |V| + iv) · |R| + r``: the same config gives the same ids in the
same (ascending) order on every run; ids of filtered grasps are skipped, not reused.
"""

import math
from dataclasses import dataclass

import numpy as np

from .fields import number, numbers
from .errors import ConfigError, InputError
from .robot import PANDA_MAX_OPENING, PANDA_TCP_OFFSET
from .scene import FACE_NORMALS, SceneConfig
from .transforms import matrix_to_quat, pose_mul, quat_from_axis_angle, quat_mul, quat_to_matrix

__all__ = ["GraspConfig", "GraspSet", "HALF_TURNS", "face_frames", "tool_rotations", "generate_grasps", "in_half_turned_frame"]


@dataclass(kw_only=True, frozen=True)
class GraspConfig:
    """The grasp lattice of Algorithm 1. Lengths in m, angles in rad."""

    u_fracs: tuple[float, ...] = (0.25, 0.5, 0.75)
    """Lattice fractions along the long in-plane edge L, strictly increasing in [0, 1]."""
    v_fracs: tuple[float, ...] = (0.25, 0.5, 0.75)
    """Lattice fractions along the short in-plane edge S (the closing axis), strictly increasing in [0, 1]."""
    rolls: tuple[float, ...] = (0.0, math.pi)
    """Tool rotations about the approach axis +Z_tool (rad), distinct, each in [-2π, 2π]."""
    tilts: tuple[float, ...] = (0.0,)
    """Tool tilts about the closing axis Y_tool (rad), distinct, each in [-π/4, π/4]."""
    grasp_depth: float = 0.018
    """TCP depth inside the face along -n (m), in [-0.05, 0.05]; the paper's d_off = -grasp_depth."""
    max_opening: float = PANDA_MAX_OPENING
    """Gripper maximum opening (m), in (0, 0.3]."""
    clearance: float = 0.001
    """Margin between the object and each open finger (m), in [0, max_opening / 2)."""
    tcp_offset: float = PANDA_TCP_OFFSET[2]
    """TCP distance from the hand frame along hand +Z (m), in [0, 0.3]; gives T_O_H."""

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("u_fracs", numbers("u_fracs", self.u_fracs, 0.0, 1.0, nonempty=True, order="increasing"))
        set_("v_fracs", numbers("v_fracs", self.v_fracs, 0.0, 1.0, nonempty=True, order="increasing"))
        turn, eighth = 2 * math.pi + 1e-12, math.pi / 4 + 1e-12
        set_("rolls", numbers("rolls", self.rolls, -turn, turn, text="[-2π, 2π] rad", nonempty=True, order="distinct"))
        set_("tilts", numbers("tilts", self.tilts, -eighth, eighth, text="[-π/4, π/4] rad", nonempty=True, order="distinct"))
        set_("grasp_depth", number("grasp_depth", self.grasp_depth, -0.05, 0.05, "m"))
        mo = number("max_opening", self.max_opening, 0.0, 0.3, "m", open_lo=True)
        set_("max_opening", mo)
        text = f"[0, max_opening / 2 = {mo / 2}) m"
        set_("clearance", number("clearance", self.clearance, 0.0, mo / 2, open_hi=True, text=text))
        set_("tcp_offset", number("tcp_offset", self.tcp_offset, 0.0, 0.3, "m"))


@dataclass(frozen=True, eq=False)
class GraspSet:
    """G grasp candidates in the object frame O (read-only arrays, enumeration order = ascending grasp_id).

    Attributes:
        T_O_G: (G, 7) tool (TCP) pose in O; +Z_tool = approach, Y_tool = closing axis.
        T_O_H: (G, 7) panda_hand pose in O (T_O_G moved back by tcp_offset along -Z_tool).
        contact: (G, 3) lattice point on the face surface in O (m).
        face: (G,) int face index 0..5 (+X, -X, +Y, -Y, +Z, -Z).
        u_frac, v_frac: (G,) lattice fractions along L and S.
        rotation_index: (G,) int index into `tool_rotations(config)` (roll-major, then tilt).
        roll, tilt: (G,) rad of that rotation.
        meta: (G, 8) [u_frac, v_frac, onehot(face)].
        closing_width: (G,) object extent along the closing axis (m).
        grasp_id: (G,) int64 stable id (see module docstring).
    """

    T_O_G: np.ndarray
    T_O_H: np.ndarray
    contact: np.ndarray
    face: np.ndarray
    u_frac: np.ndarray
    v_frac: np.ndarray
    rotation_index: np.ndarray
    roll: np.ndarray
    tilt: np.ndarray
    meta: np.ndarray
    closing_width: np.ndarray
    grasp_id: np.ndarray

    def __len__(self) -> int:
        return len(self.grasp_id)

    def take(self, index) -> "GraspSet":
        """A GraspSet of the rows `index` (int array or boolean mask)."""
        return GraspSet(**{k: _ro(np.asarray(v)[index]) for k, v in vars(self).items()})

    def index_of(self, grasp_id) -> np.ndarray:
        """Row index of each id in `grasp_id` (...) int; raises InputError for an id not in the set."""
        ids = np.asarray(grasp_id, dtype=np.int64)
        pos = np.clip(np.searchsorted(self.grasp_id, ids), 0, max(len(self) - 1, 0))
        if len(self) == 0 or np.any(self.grasp_id[pos] != ids):
            raise InputError(f"grasp ids not in this GraspSet: {np.setdiff1d(ids, self.grasp_id)[:10].tolist()}")
        return pos


HALF_TURNS = np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
"""(4, 4) [qx, qy, qz, qw]: the turns about the cuboid's centre that map it onto itself, the identity and the half
turns about O's x, y and z axes."""
_HALF_TURN_SIGNS = np.rint(np.diagonal(quat_to_matrix(HALF_TURNS), axis1=1, axis2=2)).astype(np.int64)  # (4, 3): ±1 on O's axes


def in_half_turned_frame(turn, T_O_G, meta, cuboid_size) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same grasps described in the object frame O' = O · HALF_TURNS[turn], from which the cuboid looks the same.

    An object pose ᵂT_O is ᵂT_O' = ᵂT_O S in that frame, so the candidate (ᵂT_Oi S, S⁻¹ ᴼⁱT_G, ᵂT_Of S) puts the
    cuboid and the gripper where (ᵂT_Oi, ᴼⁱT_G, ᵂT_Of) does: every label of it is the same. On a lattice whose u and v
    fractions are symmetric about 0.5 and whose rolls are closed under +π (the default) it is again a grasp of the
    lattice.

    Args:
        turn: (n,) int in 0..3, rows of HALF_TURNS.
        T_O_G: (n, 7) grasps in O; meta: (n, 8) their [u_frac, v_frac, onehot(face)].
        cuboid_size: (3,) edge lengths, m (which in-plane axis of a face is L, which S).

    Returns:
        S: (n, 7) the turn as the pose ᴼT_O'; T_O'_G: (n, 7) = S⁻¹ ᴼT_G; meta: (n, 8) in O'.
    """
    turn = np.asarray(turn, dtype=np.int64)
    if turn.size and (turn.min() < 0 or turn.max() >= len(HALF_TURNS)):
        raise InputError(f"turn must index HALF_TURNS (0..{len(HALF_TURNS) - 1}), got values in [{turn.min()}, {turn.max()}]")
    meta = np.array(meta, dtype=np.float32)
    S = np.zeros((len(turn), 7))
    S[:, 3:] = HALF_TURNS[turn]
    signs = _HALF_TURN_SIGNS[turn]  # (n, 3): a half turn is its own inverse, S⁻¹ n = signs · n
    L, S_axis, normal = face_frames(cuboid_size)
    face = meta[:, 2:].argmax(axis=1)
    rows = np.arange(len(turn))
    new_normal = signs * normal[face]
    new_face = np.argmax(new_normal @ normal.T, axis=1)
    meta[:, 0] = 0.5 + signs[rows, L[face].argmax(axis=1)] * (meta[:, 0] - 0.5)
    meta[:, 1] = 0.5 + signs[rows, S_axis[face].argmax(axis=1)] * (meta[:, 1] - 0.5)
    meta[:, 2:] = np.eye(6, dtype=np.float32)[new_face]
    return S, pose_mul(S, np.asarray(T_O_G, dtype=np.float64)), meta


def _ro(a) -> np.ndarray:
    a = np.array(a)
    a.flags.writeable = False
    return a


def face_frames(cuboid_size) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-face unit axes (L, S, n), each (6, 3): long and short in-plane edge directions and outward normal."""
    size = np.asarray(cuboid_size, dtype=np.float64)
    eye = np.eye(3)
    L, S = np.empty((6, 3)), np.empty((6, 3))
    for f in range(6):
        a, b = [k for k in range(3) if k != f // 2]
        if size[b] > size[a]:
            a, b = b, a
        L[f], S[f] = eye[a], eye[b]
    return L, S, FACE_NORMALS.copy()


def tool_rotations(config: GraspConfig) -> np.ndarray:
    """The tool rotation set R as (|R|, 4) quaternions Rz(roll) ⊗ Ry(tilt), roll-major order."""
    roll = np.repeat(config.rolls, len(config.tilts))
    tilt = np.tile(config.tilts, len(config.rolls))
    qz = quat_from_axis_angle(np.tile([0.0, 0.0, 1.0], (len(roll), 1)), roll)
    qy = quat_from_axis_angle(np.tile([0.0, 1.0, 0.0], (len(tilt), 1)), tilt)
    return quat_mul(qz, qy)


def generate_grasps(config: GraspConfig | None = None, cuboid_size=None) -> GraspSet:
    """Algorithm 1: the grasp candidates of a cuboid of edge lengths `cuboid_size` (3,) m (default: SceneConfig's)."""
    config = GraspConfig() if config is None else config
    size = np.asarray(SceneConfig().cuboid_size if cuboid_size is None else cuboid_size, dtype=np.float64)
    if size.shape != (3,) or not np.all(np.isfinite(size) & (size > 0)):
        raise InputError(f"cuboid_size must be 3 positive lengths in m, got {cuboid_size!r}")
    L, S, n = face_frames(size)
    lenL, lenS = L @ size, S @ size  # (6,) edge lengths
    half_n = 0.5 * np.abs(n) @ size  # (6,) centre-to-face distance

    U, V = np.asarray(config.u_fracs), np.asarray(config.v_fracs)
    R_q = tool_rotations(config)
    nU, nV, nR = len(U), len(V), len(R_q)
    f, iu, iv, r = (a.ravel() for a in np.meshgrid(np.arange(6), np.arange(nU), np.arange(nV), np.arange(nR), indexing="ij"))
    grasp_id = ((f * nU + iu) * nV + iv) * nR + r

    v_off = (V[iv] - 0.5) * lenS[f]
    keep = 0.5 * lenS[f] + np.abs(v_off) + config.clearance <= 0.5 * config.max_opening + 1e-12
    if np.any(keep) and config.grasp_depth >= half_n[f[keep]].min():
        raise ConfigError(
            f"grasp_depth must be less than half the cuboid extent along every grasped face's normal "
            f"({half_n[f[keep]].min()} m) so the TCP stays inside the object, got {config.grasp_depth}"
        )
    f, iu, iv, r, grasp_id, v_off = (a[keep] for a in (f, iu, iv, r, grasp_id, v_off))

    contact = half_n[f, None] * n[f] + ((U[iu] - 0.5) * lenL[f])[:, None] * L[f] + v_off[:, None] * S[f]
    p_loc = contact - config.grasp_depth * n[f]
    z = -n[f]
    y = S[f]
    x = np.cross(y, z)
    q_base = matrix_to_quat(np.stack([x, y, z], axis=-1))  # columns = tool axes in O
    q_tool = quat_mul(q_base, R_q[r])
    T_O_G = np.concatenate([p_loc, q_tool], axis=1)
    T_O_H = pose_mul(T_O_G, np.array([0.0, 0.0, -config.tcp_offset, 0.0, 0.0, 0.0, 1.0]))
    meta = np.concatenate([U[iu][:, None], V[iv][:, None], np.eye(6)[f]], axis=1)
    return GraspSet(
        T_O_G=_ro(T_O_G),
        T_O_H=_ro(T_O_H),
        contact=_ro(contact),
        face=_ro(f.astype(np.int64)),
        u_frac=_ro(U[iu]),
        v_frac=_ro(V[iv]),
        rotation_index=_ro(r.astype(np.int64)),
        roll=_ro(np.repeat(config.rolls, len(config.tilts))[r]),
        tilt=_ro(np.tile(config.tilts, len(config.rolls))[r]),
        meta=_ro(meta),
        closing_width=_ro(lenS[f]),
        grasp_id=_ro(grasp_id.astype(np.int64)),
    )
