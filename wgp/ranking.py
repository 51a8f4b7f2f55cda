"""Grasp ranking for the baseline-model comparison (paper, "Baseline–Model Comparison"). Pure numpy.

Faces are indexed 0..5 = +X, -X, +Y, -Y, +Z, -Z (`wgp.scene.FACES`). The surviving pool of a trial is
filtered by the initial pose only: the support face at T_W_Oi and the ±Z faces are removed. From that
pool the baseline draws one grasp at random per surviving face; the model takes the top-k by score.
"""

import numpy as np

from .errors import InputError

__all__ = ["RULES", "RANKINGS", "combine_scores", "top_k", "surviving_pool", "baseline_per_face", "rank_pool",
           "rank_pools", "rank_pool_diverse"]

RULES = ("product", "min", "ik", "col")
_N_FACES = 6
_SIDE_FACES = 4  # faces 0..3 (±X, ±Y); 4, 5 (±Z) never survive


def _vector(name: str, x) -> np.ndarray:
    """`x` as a finite (n,) float64 array."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise InputError(f"{name} must be a 1-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be finite, got NaN or inf at index {int(np.flatnonzero(~np.isfinite(a))[0])}")
    return a


def _probability(name: str, x) -> np.ndarray:
    a = _vector(name, x)
    if np.any((a < 0.0) | (a > 1.0)):
        raise InputError(f"{name} must lie in [0, 1], got values in [{a.min()}, {a.max()}]")
    return a


def _count(name: str, k, low: int, high: int | None = None) -> int:
    """`k` as an int in [low, high] (no upper bound where high is None)."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < low or (high is not None and k > high):
        allowed = f"in [{low}, {high}]" if high is not None else f">= {low}"
        raise InputError(f"{name} must be an integer {allowed}, got {k!r}")
    return int(k)


def _faces(grasp_face) -> np.ndarray:
    f = np.asarray(grasp_face)
    if f.ndim != 1 or not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"grasp_face must be a 1-D integer array, got shape {f.shape} dtype {f.dtype}")
    if np.any((f < 0) | (f >= _N_FACES)):
        raise InputError(f"grasp_face values must be face indices 0..5, got values in [{f.min()}, {f.max()}]")
    return f.astype(np.int64)


def _mask(pool_mask, n: int) -> np.ndarray:
    m = np.asarray(pool_mask)
    if m.dtype != np.bool_ or m.shape != (n,):
        raise InputError(f"pool_mask must be a ({n},) bool array, got shape {m.shape} dtype {m.dtype}")
    return m


def combine_scores(p_ik, p_col, *, rule: str = "product") -> np.ndarray:
    """(n,) feasibility score from the two heads' (n,) probabilities in [0, 1] (1 = feasible / collision-free).

    Rules: "product" p_ik * p_col (both must hold, heads treated as independent); "min" min(p_ik, p_col)
    (the weaker head decides); "ik" p_ik only; "col" p_col only.
    """
    if rule not in RULES:
        raise InputError(f"rule must be one of {RULES}, got {rule!r}")
    p_ik, p_col = _probability("p_ik", p_ik), _probability("p_col", p_col)
    if p_ik.shape != p_col.shape:
        raise InputError(f"p_ik and p_col must have the same shape, got {p_ik.shape} and {p_col.shape}")
    if rule == "product":
        return p_ik * p_col
    if rule == "min":
        return np.minimum(p_ik, p_col)
    return p_ik if rule == "ik" else p_col


def top_k(scores, k: int, *, tie_break=None) -> np.ndarray:
    """(k,) int64 indices of the k highest of the (n,) `scores`, highest first, 1 <= k <= n.

    Equal scores are ordered by the optional (n,) `tie_break` key, higher first; remaining ties by the
    lower index.
    """
    s = _vector("scores", scores)
    k = _count(f"k (pool of {s.size} grasps)", k, 1, s.size)
    if tie_break is None:
        order = np.argsort(-s, kind="stable")
    else:
        t = _vector("tie_break", tie_break)
        if t.shape != s.shape:
            raise InputError(f"tie_break must have the shape of scores {s.shape}, got {t.shape}")
        order = np.lexsort((-t, -s))  # stable: last key primary, equal keys keep index order
    return order[:k].astype(np.int64)


def surviving_pool(grasp_face, support_face_i: int) -> np.ndarray:
    """(G,) bool mask of the grasps whose face (G,) int 0..5 is neither `support_face_i` (0..5) nor ±Z."""
    f = _faces(grasp_face)
    s = _count("support_face_i", support_face_i, 0, _N_FACES - 1)
    return (f != s) & (f < _SIDE_FACES)


def baseline_per_face(grasp_face, pool_mask, *, attempts: int = 3, rng: np.random.Generator) -> np.ndarray:
    """(attempts,) int64 distinct grasp indices, in attempt order: the random per-face baseline.

    One grasp uniformly at random from each face with a pooled grasp, faces in ascending index (if more
    faces than `attempts` have one, `attempts` of them are drawn uniformly first). Missing attempts
    are drawn uniformly without replacement from the pooled grasps not yet picked. grasp_face: (G,)
    int 0..5; pool_mask: (G,) bool. A pool of fewer than `attempts` grasps is an InputError.
    """
    f = _faces(grasp_face)
    pool = np.flatnonzero(_mask(pool_mask, f.size))
    attempts = _count("attempts", attempts, 1)
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if pool.size < attempts:
        raise InputError(f"the surviving pool has {pool.size} grasps, fewer than attempts={attempts}")
    faces = np.unique(f[pool])
    if faces.size > attempts:
        faces = np.sort(rng.choice(faces, attempts, replace=False))
    picks = [rng.choice(pool[f[pool] == face]) for face in faces]
    rest = np.setdiff1d(pool, picks)
    refill = rng.choice(rest, attempts - len(picks), replace=False)
    return np.concatenate([np.asarray(picks, dtype=np.int64), refill.astype(np.int64)])


def rank_pool(scores, pool_mask, k: int = 3) -> np.ndarray:
    """(k,) int64 indices into the (G,) grasp arrays: the top-k `scores` (G,) among `pool_mask` (G,) bool."""
    s = _vector("scores", scores)
    return rank_pools(s[None], _mask(pool_mask, s.size)[None], k)[0]


def rank_pools(scores, pool_mask, k: int = 3) -> np.ndarray:
    """(Q, k) int64 grasp indices: `rank_pool` of each row of the (Q, G) `scores` and (Q, G) bool `pool_mask`, in
    one sort. Equal scores keep the lower index first, as in `top_k`."""
    s = np.asarray(scores, dtype=np.float64)
    m = np.asarray(pool_mask)
    if s.ndim != 2 or m.shape != s.shape or m.dtype != np.bool_:
        raise InputError(f"scores and pool_mask must be (Q, G) float and bool arrays, got {s.shape} and {m.shape} {m.dtype}")
    if not np.isfinite(s).all():
        raise InputError("scores must be finite")
    smallest = int(m.sum(axis=1).min()) if len(m) else 0
    k = _count(f"k (smallest pool of {smallest} grasps)", k, 1, smallest)
    order = np.argsort(np.where(m, -s, np.inf), axis=1, kind="stable")
    return order[:, :k].astype(np.int64)


RANKINGS = ("top", "diverse")
"""How the model's attempts are chosen: the pure top-k (the paper's) or `rank_pool_diverse` (ours)."""


def rank_pool_diverse(scores, grasp_face, pool_mask, k: int = 3) -> np.ndarray:
    """(k,) int64 indices into the (G,) grasp arrays: the best-scoring grasp of each face of `pool_mask`, best
    face first, at most one per face until every surviving face is used; then the best of the rest.
    `grasp_face` (G,) int. Ties as in `top_k`."""
    s = _vector("scores", scores)
    f = _faces(grasp_face)
    if f.shape != s.shape:
        raise InputError(f"grasp_face must have the shape of scores {s.shape}, got {f.shape}")
    pool = np.flatnonzero(_mask(pool_mask, s.size))
    k = _count(f"k (pool of {pool.size} grasps)", k, 1, pool.size)
    order = pool[top_k(s[pool], pool.size)]  # every pooled grasp, best first
    leaders = np.sort(np.unique(f[order], return_index=True)[1])  # positions of each face's best, in score order
    rest = np.delete(np.arange(order.size), leaders)
    return order[np.concatenate([leaders, rest])[:k]].astype(np.int64)
