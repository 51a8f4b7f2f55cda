"""The deterministic P/G/L motion template and its batched straight-line interpolation.

For a phase x ∈ {i (pick), f (place)} and a grasp ᴼT_G (paper, "Deterministic motion primitives")::

    G(x) = ᵂT_Oₓ ∘ ᴼT_G                      grasp
    P(x) = G(x) moved by -approach_distance along its own +Z_tool (away from the object)
    L(x) = G(x) moved by +lift_height along world +Z (same orientation)

The canonical sequence is P(i) → G(i) → L(i) → L(f) → P(f) → G(f) (`WAYPOINTS`, five `SEGMENTS`).
The labels use contiguous parts of it (`SWEEPS`): "full" (IK along the whole template), "pick"
P(i)→G(i)→L(i), "collision" L(i)→L(f)→P(f)→G(f) (the paper's y_COL sweep), "place" P(f)→G(f) and "descend"
L(f)→P(f)→G(f) (the executed simulation's place side).

Each segment is sampled with straight-line positions and slerp orientations, n = ceil(max(dist /
step_position, angle / step_angle)) steps (at least 1), so consecutive samples are at most one
step apart; a row through K waypoints has Σ n + 1 samples (shared waypoints once, both ends in). Rows of a batch have their own counts; the output is padded to the batch's longest row
by repeating the row's last pose, so padded samples are harmless to IK tracking and collision
checks. Endpoints (and the intermediate waypoints) are reproduced exactly. The output is
(batch, S, 7) float64: chunk batches of ~10^6 candidates to bound memory.
"""

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .fields import number
from .errors import InputError
from .transforms import check_poses, pose_mul, quat_angle, quat_rotate

__all__ = [
    "TemplateConfig",
    "WAYPOINTS",
    "SEGMENTS",
    "SWEEPS",
    "Segment",
    "Path",
    "grasp_waypoints",
    "template_waypoints",
    "interpolate",
    "interpolate_waypoints",
    "template_path",
]


@dataclass(kw_only=True, frozen=True)
class TemplateConfig:
    """Offsets and interpolation steps of the P/G/L template."""

    approach_distance: float = 0.10
    """Pre-grasp P back-off from G along -Z_tool (m), in (0, 1]."""
    lift_height: float = 0.15
    """Lift L height above G along world +Z (m), in (0, 1]."""
    step_position: float = 0.01
    """Largest translation between consecutive samples (m), in [0.001, 0.5] (finer steps would take
    gigabytes per shard)."""
    step_angle: float = math.radians(5.0)
    """Largest rotation between consecutive samples (rad), in [0.1°, π]."""

    def __post_init__(self):
        for name, lo, hi, text in (
            ("approach_distance", 0.0, 1.0, "(0, 1] m"),
            ("lift_height", 0.0, 1.0, "(0, 1] m"),
            ("step_position", 1e-3, 0.5, "[0.001, 0.5] m"),
            ("step_angle", math.radians(0.1), math.pi + 1e-12, "[0.1°, π] rad"),
        ):
            object.__setattr__(self, name, number(name, getattr(self, name), lo, hi, open_lo=lo == 0.0, text=text))


class Segment(NamedTuple):
    """A named template segment from waypoint `start` to waypoint `end` (indices into WAYPOINTS)."""

    name: str
    start: int
    end: int


WAYPOINTS = ("P_i", "G_i", "L_i", "L_f", "P_f", "G_f")
SEGMENTS = (
    Segment("approach_i", 0, 1),  # P(i) -> G(i)
    Segment("lift_i", 1, 2),  # G(i) -> L(i)
    Segment("transit", 2, 3),  # L(i) -> L(f)
    Segment("descend_f", 3, 4),  # L(f) -> P(f)
    Segment("approach_f", 4, 5),  # P(f) -> G(f)
)
SWEEPS = {
    "full": (0, 5),  # P(i) -> G(i) -> L(i) -> L(f) -> P(f) -> G(f)
    "pick": (0, 2),  # P(i) -> G(i) -> L(i)
    "collision": (2, 5),  # L(i) -> L(f) -> P(f) -> G(f)
    "place": (4, 5),  # P(f) -> G(f)
    "descend": (3, 5),  # L(f) -> P(f) -> G(f) (the executed simulation's place side)
}
"""Sweep name -> (first, last) waypoint index (inclusive); its segments are SEGMENTS[first:last]."""


class Path(NamedTuple):
    """Interpolated poses of a batch of waypoint sequences."""

    samples: np.ndarray  # (..., S, 7) poses; rows padded by repeating their last pose
    counts: np.ndarray  # (...,) int number of valid samples of each row (>= 2)
    segment: np.ndarray  # (..., S) int index into SEGMENTS of each sample (padding: the last one)


def grasp_waypoints(T_W_O, T_O_G, config: TemplateConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(G, P, L) world poses, each (..., 7), for object poses `T_W_O` (..., 7) and grasps `T_O_G` (..., 7) (broadcast)."""
    T_W_O, T_O_G = check_poses("T_W_O", T_W_O), check_poses("T_O_G", T_O_G)
    G = pose_mul(T_W_O, T_O_G)
    z_tool = quat_rotate(G[..., 3:], np.array([0.0, 0.0, 1.0]))
    P = G.copy()
    P[..., :3] -= config.approach_distance * z_tool
    L = G.copy()
    L[..., 2] += config.lift_height
    return G, P, L


def template_waypoints(T_W_Oi, T_W_Of, T_O_G, config: TemplateConfig, sweep: str = "full") -> np.ndarray:
    """The waypoints of `sweep` (a SWEEPS key) as (..., K, 7); T_W_Oi / T_W_Of may be None when the sweep does not use them."""
    if sweep not in SWEEPS:
        raise InputError(f"sweep must be one of {sorted(SWEEPS)}, got {sweep!r}")
    first, last = SWEEPS[sweep]
    need_i, need_f = first <= 2, last >= 3
    if (need_i and T_W_Oi is None) or (need_f and T_W_Of is None):
        raise InputError(f"sweep {sweep!r} needs {'T_W_Oi' if need_i and T_W_Oi is None else 'T_W_Of'}")
    poses = {}
    if need_i:
        poses["G_i"], poses["P_i"], poses["L_i"] = grasp_waypoints(T_W_Oi, T_O_G, config)
    if need_f:
        poses["G_f"], poses["P_f"], poses["L_f"] = grasp_waypoints(T_W_Of, T_O_G, config)
    W = [poses[name] for name in WAYPOINTS[first : last + 1]]
    return np.stack(np.broadcast_arrays(*W), axis=-2)


def _step_counts(A: np.ndarray, B: np.ndarray, config: TemplateConfig) -> np.ndarray:
    """Steps n >= 1 from poses A to B, (...) int."""
    dist = np.linalg.norm(B[..., :3] - A[..., :3], axis=-1)
    ang = quat_angle(A[..., 3:], B[..., 3:])
    n = np.ceil(np.maximum(dist / config.step_position, ang / config.step_angle) - 1e-9)
    return np.maximum(n, 1).astype(np.int64)


def interpolate_waypoints(W, config: TemplateConfig) -> Path:
    """Interpolate each row of waypoints `W` (..., K, 7), K >= 2, through all of them.

    Returns a Path whose `segment` indexes the K - 1 local segments (0 = W[0] -> W[1]).
    """
    W = check_poses("W", W)
    if W.ndim < 2 or W.shape[-2] < 2:
        raise InputError(f"W must have shape (..., K, 7) with K >= 2 waypoints, got {W.shape}")
    lead, K = W.shape[:-2], W.shape[-2]
    W = W.reshape(-1, K, 7)
    nb = W.shape[0]
    n = _step_counts(W[:, :-1], W[:, 1:], config)  # (nb, K-1)
    counts = n.sum(axis=1) + 1  # (nb,)
    S = int(counts.max()) if nb else 1
    # Per-segment constants, once per segment (the nb * (K-1) segments in row-major order).
    A, B = W[:, :-1].reshape(-1, 7), W[:, 1:].reshape(-1, 7)
    qa, qb = A[:, 3:], B[:, 3:]
    dot = np.sum(qa * qb, axis=-1)
    qb = np.where(dot[:, None] < 0, -qb, qb)  # shorter arc
    theta = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
    sin_theta = np.sin(theta)
    slerp = sin_theta >= 1e-6  # else (nearly) no rotation: normalised lerp
    const = np.concatenate([A[:, :3], B[:, :3] - A[:, :3], qa, qb], axis=1).T  # (14, nb * (K-1))
    # Flat samples: every row's samples before its last waypoint, row-major, so segment s owns the
    # ns[s] samples from first[s], at t = i / ns[s], i = 0 .. ns[s] - 1. Each quantity is one long
    # 1-D array (repeated per segment), not a narrow gathered table.
    ns = n.reshape(-1)
    first = np.cumsum(ns) - ns
    total = int(ns.sum())
    per = lambda x: np.repeat(x, ns)  # noqa: E731  per-segment (nb * (K-1),) -> per-sample (total,)
    t = (np.arange(total) - per(first)) / per(ns.astype(np.float64))
    th, st = per(np.where(slerp, theta, 0.0)), per(np.where(slerp, sin_theta, 1.0))
    wa = np.sin((1.0 - t) * th) / st
    wb = np.sin(t * th) / st
    lerp = per(~slerp)
    if lerp.any():
        wa[lerp] = 1.0 - t[lerp]
        wb[lerp] = t[lerp]
    src = np.empty((total + nb, 7))  # the flat samples, then each row's last waypoint
    for c in range(3):
        src[:total, c] = per(const[c]) + t * per(const[3 + c])
    q = [wa * per(const[6 + c]) + wb * per(const[10 + c]) for c in range(4)]
    norm = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for c in range(4):
        src[:total, 3 + c] = q[c] / norm
    src[first] = A  # waypoints exactly: each segment's first sample
    src[total:] = W[:, -1]
    # Padded (nb, S) layout in one gather of whole poses: row r takes its counts[r] - 1 flat
    # samples, then its last waypoint for the rest.
    j = np.arange(S)
    idx = np.where(j < (counts - 1)[:, None], first[:: K - 1, None] + j, total + np.arange(nb)[:, None])
    out = src.view(np.dtype((np.void, src.itemsize * 7)))[idx].view(np.float64).reshape(nb, S, 7)
    start = np.cumsum(n, axis=1) - n  # (nb, K-1) first sample index of each segment in its row
    seg = np.zeros((nb, S), dtype=np.int64)  # segment of each sample (padding: the last)
    for k in range(1, K - 1):
        seg += j >= start[:, k : k + 1]
    return Path(out.reshape(lead + (S, 7)), counts.reshape(lead), seg.reshape(lead + (S,)))


def interpolate(A, B, config: TemplateConfig) -> tuple[np.ndarray, np.ndarray]:
    """Samples (..., S, 7) from poses A to B ((..., 7), broadcast) and the valid count of each row (...)."""
    A, B = np.broadcast_arrays(check_poses("A", A), check_poses("B", B))
    path = interpolate_waypoints(np.stack([A, B], axis=-2), config)
    return path.samples, path.counts


def template_path(T_W_Oi, T_W_Of, T_O_G, config: TemplateConfig, sweep: str = "full") -> Path:
    """Interpolated `sweep` of the template; `segment` indexes the global SEGMENTS."""
    W = template_waypoints(T_W_Oi, T_W_Of, T_O_G, config, sweep)
    path = interpolate_waypoints(W, config)
    return path._replace(segment=path.segment + SWEEPS[sweep][0])
