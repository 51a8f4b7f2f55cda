"""Training pairs: Algorithm 2 ("Pair episodes") of the paper.

For each valid pick (p, g, o), in a seeded order:

1. **Pool:** the place episodes (p2, g, o2) that share the grasp g and differ in pose
   (p2 ≠ p, or the orientations differ by more than `_SAME_POSE_ANGLE`).
2. **Candidates:** the pool restricted to ValidPlaceBasic and to the allowed route list: the
   position-to-position edge p → p2 must be a route (`build_routes`).
3. **Buckets:** each candidate is tagged with d = ‖p2 − p‖ (pedestal top centres, m) and
   θ = QuatAngle(o, o2) (geodesic angle of the object orientations, rad) and grouped by
   (DistBin(d), AngBin(θ)); `bin = dist_bin · n_ang + ang_bin`. Bin edges are the config's
   thresholds: DistBin(d) = #{edges ≤ d}, so d = 0 (same pedestal) is bin 0.
4. **Selection:** the bins are visited in passes, in order (ascending bin key, as the paper's
   Ordered(buckets); or a seeded per-pick permutation with `bin_order = "shuffled"`). In each pass
   each non-empty bin gives one representative, the next of its candidates (in a seeded random
   order) whose place episode has been used fewer than R_cap times so far; passes repeat until the
   pick has K pairs or every bin is exhausted. A place episode is never taken twice for one pick.

Because a pick's own selections only change the use counts of episodes it has just taken (and
will not take again), the passes of one pick are equivalent to: drop the candidates already at
R_cap, rank each remaining candidate within its bin, and take the first K by (rank, bin position).
That is what `pair_episodes` computes, with one small vectorised step per pick. Picks of different
grasps never share a place episode, so grasp groups are independent; within a group the picks run
in a seeded order, which makes the use counts (and so the result) a pure function of config and
seed.

The output lists the pairs grouped by pick, the picks in a seeded global order (so any contiguous
run of picks mixes grasps and positions), each pick's pairs in selection order.

Routes: every ordered pair of configured positions (p, p2) with p ≠ p2 whose centre distance lies in
[route_min_distance, route_max_distance], plus (p, p) in-place reorientation when
`same_pedestal` is on; or exactly the `routes` list when given. A route's id is its row in the
lexicographically sorted edge list.
"""

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from .episodes import EpisodeSet, seeded_rng
from .fields import integer, member, number, numbers
from .errors import ConfigError
from .transforms import quat_angle

__all__ = ["BinOrder", "PairingConfig", "Routes", "PairSet", "build_routes", "pair_episodes", "distance_bin", "angle_bin"]

_SAME_POSE_ANGLE = 1e-6  # rad; orientations closer than this at the same position are the same pose


class BinOrder(str, Enum):
    """Order in which the bins are visited in each pass."""

    SORTED = "sorted"
    """Ascending bin key (near before far, small before large): the paper's Ordered(buckets)."""
    SHUFFLED = "shuffled"
    """A seeded permutation per pick, the same in every pass of that pick."""


@dataclass(kw_only=True, frozen=True)
class PairingConfig:
    """Algorithm 2 settings: K, R_cap, bins and the route list."""

    pairs_per_pick: int = 12
    """K: at most this many pairs per pick, in [1, 10000]."""
    reuse_cap: int = 8
    """R_cap: each place episode is used by at most this many picks, in [1, 10^6]."""
    distance_edges: tuple[float, ...] = (0.1, 0.3, 0.5)
    """Distance-bin thresholds (m), strictly increasing in (0, 10); len + 1 bins, near to far. The
    defaults split a 0.2 m pedestal grid into same pedestal (0), neighbours (0.2, 0.28), two cells
    away (0.4, 0.45) and farther (≥ 0.57)."""
    angle_edges: tuple[float, ...] = (math.pi / 6, 7 * math.pi / 12, 5 * math.pi / 6)
    """Orientation-change-bin thresholds (rad), strictly increasing in (0, π); len + 1 bins, small to
    large. The defaults (30°, 105°, 150°) sit between the angles that grid spins produce (0°, 45°,
    90°, 98°, 120°, 135°, 149°, 180° for 4 or 8 spins), so no angle lands on an edge."""
    bin_order: BinOrder = BinOrder.SORTED
    """"sorted" (the paper's Ordered) or "shuffled" (seeded per pick)."""
    same_pedestal: bool = True
    """Allow the in-place route p → p (reorientation on the same pedestal)."""
    route_min_distance: float = 0.0
    """Shortest allowed edge between distinct pedestals (m), in [0, 10]."""
    route_max_distance: float = 10.0
    """Longest allowed edge between distinct pedestals (m), in [route_min_distance, 10]."""
    routes: tuple[tuple[int, int], ...] = ()
    """Explicit route list of (from, to) pedestal indices, each in [0, 1000); when non-empty it
    replaces the distance rule and `same_pedestal`."""

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("pairs_per_pick", integer("pairs_per_pick", self.pairs_per_pick, 1, 10000))
        set_("reuse_cap", integer("reuse_cap", self.reuse_cap, 1, 10**6))
        set_("distance_edges", numbers("distance_edges", self.distance_edges, 0.0, 10.0, "m", open_lo=True, open_hi=True, order="increasing"))
        set_("angle_edges", numbers("angle_edges", self.angle_edges, 0.0, math.pi, open_lo=True, open_hi=True, text="(0, π) rad", order="increasing"))
        set_("bin_order", member("bin_order", self.bin_order, BinOrder))
        if not isinstance(self.same_pedestal, (bool, np.bool_)):
            raise ConfigError(f"same_pedestal must be true or false, got {self.same_pedestal!r}")
        set_("same_pedestal", bool(self.same_pedestal))
        lo = number("route_min_distance", self.route_min_distance, 0.0, 10.0, "m")
        hi = number("route_max_distance", self.route_max_distance, 0.0, 10.0, "m")
        if hi < lo:
            raise ConfigError(f"route_max_distance must be in [route_min_distance = {lo}, 10] m, got {hi}")
        set_("route_min_distance", lo)
        set_("route_max_distance", hi)
        try:
            routes = tuple((int(a), int(b)) for a, b in self.routes)
        except (TypeError, ValueError):
            raise ConfigError(f"routes must be a list of [from, to] pedestal index pairs, got {self.routes!r}") from None
        if any(not (0 <= a < 1000 and 0 <= b < 1000) for a, b in routes) or len(set(routes)) != len(routes):
            raise ConfigError(f"routes must be distinct [from, to] pairs of pedestal indices in [0, 1000), got {self.routes!r}")
        set_("routes", routes)

    @property
    def bin_count(self) -> int:
        """Number of (distance, angle) bins."""
        return (len(self.distance_edges) + 1) * (len(self.angle_edges) + 1)


def distance_bin(d, config: PairingConfig) -> np.ndarray:
    """DistBin: (...) int8 bin of distances `d` (m), 0 = nearest."""
    return np.searchsorted(np.asarray(config.distance_edges), np.asarray(d), side="right").astype(np.int8)


def angle_bin(theta, config: PairingConfig) -> np.ndarray:
    """AngBin: (...) int8 bin of orientation changes `theta` (rad), 0 = smallest."""
    return np.searchsorted(np.asarray(config.angle_edges), np.asarray(theta), side="right").astype(np.int8)


@dataclass(frozen=True, eq=False)
class Routes:
    """The allowed position-to-position edges.

    Attributes:
        src, dst: (E,) int32 pedestal indices of each route; the route id is the row.
        lookup: (P, P) int32 route id of (src, dst), -1 where not allowed.
    """

    src: np.ndarray
    dst: np.ndarray
    lookup: np.ndarray

    def __len__(self) -> int:
        return len(self.src)


def build_routes(pedestal_centers, positions, config: PairingConfig) -> Routes:
    """The route list over the used `positions` (pedestal indices) of a scene with `pedestal_centers` (P, 3)."""
    centers = np.asarray(pedestal_centers, dtype=np.float64)
    P = len(centers)
    used = np.zeros(P, dtype=bool)
    used[np.asarray(positions, dtype=np.int64)] = True
    if config.routes:
        pairs = np.array(config.routes, dtype=np.int64).reshape(-1, 2)
        if pairs.max() >= P:
            raise ConfigError(f"pairing.routes must use pedestal indices in [0, {P}), got {list(config.routes)}")
        allowed = np.zeros((P, P), dtype=bool)
        allowed[pairs[:, 0], pairs[:, 1]] = True
    else:
        d = np.linalg.norm(centers[:, None, :2] - centers[None, :, :2], axis=-1)
        eye = np.eye(P, dtype=bool)
        allowed = ~eye & (d >= config.route_min_distance - 1e-9) & (d <= config.route_max_distance + 1e-9)
        allowed |= eye & config.same_pedestal
    allowed &= used[:, None] & used[None, :]
    src, dst = np.nonzero(allowed)  # row-major = lexicographic (src, dst)
    lookup = np.full((P, P), -1, dtype=np.int32)
    lookup[src, dst] = np.arange(len(src), dtype=np.int32)
    return Routes(src=src.astype(np.int32), dst=dst.astype(np.int32), lookup=lookup)


@dataclass(frozen=True, eq=False)
class PairSet:
    """M training pairs, grouped by pick (picks in seeded order), each pick's pairs in selection order.

    Attributes:
        pick: (M,) int64 row of the pick EpisodeSet.
        place: (M,) int64 row of the place EpisodeSet.
        distance: (M,) float64 d = ‖p2 − p‖ between pedestal top centres (m).
        angle: (M,) float64 θ = geodesic angle between the pick and place orientations (rad).
        dist_bin, ang_bin: (M,) int8 DistBin(d), AngBin(θ).
        route_id: (M,) int32 row of `routes`.
        routes: the route list.
        valid_picks: number of picks that passed ValidPickBasic.
    """

    pick: np.ndarray
    place: np.ndarray
    distance: np.ndarray
    angle: np.ndarray
    dist_bin: np.ndarray
    ang_bin: np.ndarray
    route_id: np.ndarray
    routes: Routes
    valid_picks: int

    def __len__(self) -> int:
        return len(self.pick)


def _select(order_row, key_row, bin_pos, used, cap: int, K: int) -> np.ndarray:
    """One pick, exactly: candidates `order_row` (sorted by bin, then random) -> the up to K chosen, in selection order."""
    ok = used[order_row] < cap
    cand, key = order_row[ok], key_row[ok]
    n = np.arange(len(cand))
    starts = np.r_[True, key[1:] != key[:-1]]
    rank = n - np.maximum.accumulate(np.where(starts, n, 0))
    return cand[np.argsort(rank * len(bin_pos) + bin_pos[key], kind="stable")[:K]]


def _group_plan(mask, key, tie, bin_pos, n_bins: int, K: int):
    """The selection of every pick of a grasp group as if no place episode were capped.

    Args:
        mask: (n, m) bool candidate matrix; key: (n, m) bin; tie: (n, m) random in [0, 1);
        bin_pos: (n, n_bins) position of each bin in a pass, or None for ascending bin order.
    Returns:
        order: (n, m) columns sorted by (not candidate, bin, tie); keys_sorted: (n, m) their bins;
        counts: (n,) candidates per row; head: (n, H) columns in selection order, -1 padded;
        head_len: (n,) number of head entries that must all be uncapped for `head[:K]` to be exact.
    """
    n, m = mask.shape
    order = np.argsort(np.where(mask, key, n_bins).astype(np.float32) + tie, axis=1)
    keys_sorted = np.take_along_axis(key, order, axis=1)
    counts = mask.sum(axis=1)
    col = np.arange(m)
    valid = col[None, :] < counts[:, None]
    starts = np.ones((n, m), dtype=bool)
    starts[:, 1:] = keys_sorted[:, 1:] != keys_sorted[:, :-1]
    rank = col[None, :] - np.maximum.accumulate(np.where(starts, col[None, :], 0), axis=1)
    big = np.iinfo(np.int64).max
    pos = keys_sorted if bin_pos is None else np.take_along_axis(bin_pos, keys_sorted, axis=1)
    sel = np.where(valid, rank * n_bins + pos, big)
    # Head = every candidate of rank <= the rank (pass) of the K-th selection; at most K + n_bins - 1.
    H = min(m, K + n_bins - 1)
    part = np.argpartition(sel, H - 1, axis=1)[:, :H] if H < m else np.tile(col, (n, 1))
    part = np.take_along_axis(part, np.argsort(np.take_along_axis(sel, part, axis=1), axis=1), axis=1)
    sel_head = np.take_along_axis(sel, part, axis=1)
    last_pass = sel_head[np.arange(n), np.clip(np.minimum(K, counts) - 1, 0, None)] // n_bins
    head_len = np.where(counts > 0, ((sel_head // n_bins) <= last_pass[:, None]).sum(axis=1), 0)
    head = np.where(sel_head < big, np.take_along_axis(order, part, axis=1), -1)
    return order, keys_sorted, counts, head, head_len


def pair_episodes(picks: EpisodeSet, places: EpisodeSet, pedestal_centers, config: PairingConfig, *, seed: int) -> PairSet:
    """Algorithm 2 over the pick and place sets of one run (see the module docstring).

    Args:
        picks, places: episode sets over the same grasp rows.
        pedestal_centers: (P, 3) pedestal top centres of the scene (m).
        config: K, R_cap, bins, routes.
        seed: the run seed.
    """
    centers = np.asarray(pedestal_centers, dtype=np.float64)
    routes = build_routes(centers, np.union1d(picks.pedestal, places.pedestal), config)
    n_ang = len(config.angle_edges) + 1
    n_bins = config.bin_count
    K, cap = config.pairs_per_pick, config.reuse_cap
    # Position and orientation tables: every pair quantity is a lookup.
    dist_pp = np.linalg.norm(centers[:, None, :2] - centers[None, :, :2], axis=-1)
    dkey_pp = distance_bin(dist_pp, config).astype(np.int64) * n_ang
    q_i = picks.T_W_O[:, 3:]
    q_f = places.T_W_O[:, 3:]
    oi = _first_rows(picks.orientation)
    of = _first_rows(places.orientation)
    theta_oo = quat_angle(q_i[oi][:, None, :], q_f[of][None, :, :])
    akey_oo = angle_bin(theta_oo, config).astype(np.int64)
    same_o = theta_oo <= _SAME_POSE_ANGLE

    used = np.zeros(len(places), dtype=np.int64)
    valid_pick = np.nonzero(picks.valid)[0]
    valid_place = np.nonzero(places.valid)[0]
    chosen: dict[int, np.ndarray] = {}
    cached_sig, mask, key = None, None, None  # grasps on one face share the (mask, key) matrices
    for g in np.unique(picks.grasp[valid_pick]):
        rng = seeded_rng(seed, "pairing", str(int(g)))
        gp = valid_pick[picks.grasp[valid_pick] == g]
        gq = valid_place[places.grasp[valid_place] == g]
        if len(gq) == 0:
            continue
        p1, p2 = picks.pedestal[gp][:, None], places.pedestal[gq][None, :]
        o1, o2 = picks.orientation[gp][:, None], places.orientation[gq][None, :]
        sig = b"".join(a.tobytes() for a in (p1, o1, p2, o2))
        if sig != cached_sig:
            mask = (routes.lookup[p1, p2] >= 0) & ((p1 != p2) | ~same_o[o1, o2])
            cached_sig, key = sig, dkey_pp[p1, p2] + akey_oo[o1, o2]
        tie = rng.random(mask.shape, dtype=np.float32)
        if config.bin_order is BinOrder.SHUFFLED:
            bin_pos = np.argsort(rng.random((len(gp), n_bins)), axis=1)
        else:
            bin_pos = None
        order, keys_sorted, counts, head, head_len = _group_plan(mask, key, tie, bin_pos, n_bins, K)
        head = np.where(head >= 0, gq[np.maximum(head, 0)], -1)
        ident = np.arange(n_bins)
        for r in rng.permutation(len(gp)):  # this group's pick order
            pick, c = gp[r], counts[r]
            if c == 0:
                continue
            h = head[r, : head_len[r]]
            if (used[h] < cap).all():
                take = h[:K]
            else:
                pos = ident if bin_pos is None else bin_pos[r]
                take = _select(gq[order[r, :c]], keys_sorted[r, :c], pos, used, cap, K)
            if len(take):
                used[take] += 1
                chosen[int(pick)] = take

    # Global seeded pick order, pairs of each pick in selection order.
    pick_rows = np.array(sorted(chosen), dtype=np.int64)
    pick_rows = pick_rows[seeded_rng(seed, "pairing", "order").permutation(len(pick_rows))]
    if len(pick_rows):
        place = np.concatenate([chosen[int(p)] for p in pick_rows]).astype(np.int64)
        pick = np.repeat(pick_rows, [len(chosen[int(p)]) for p in pick_rows])
    else:
        place = pick = np.zeros(0, dtype=np.int64)
    ped_i, ped_f = picks.pedestal[pick], places.pedestal[place]
    distance = dist_pp[ped_i, ped_f]
    angle = quat_angle(q_i[pick], q_f[place])
    return PairSet(
        pick=pick,
        place=place,
        distance=distance,
        angle=angle,
        dist_bin=distance_bin(distance, config),
        ang_bin=angle_bin(angle, config),
        route_id=routes.lookup[ped_i, ped_f],
        routes=routes,
        valid_picks=len(valid_pick),
    )


def _first_rows(orientation) -> np.ndarray:
    """Row of the first episode of each orientation index 0..O-1."""
    values, first = np.unique(orientation, return_index=True)
    if not np.array_equal(values, np.arange(len(values))):
        raise ConfigError(f"episode orientations must be numbered 0..O-1, got {values[:10].tolist()}")
    return first
