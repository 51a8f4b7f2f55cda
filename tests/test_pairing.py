"""Algorithm 2 invariants: same g, different pose, routes, bins, R_cap, ≤ K per pick, bins cycled one per pass."""

import math
from collections import Counter

import numpy as np
import pytest

from wgp.episodes import EpisodeConfig, build_episodes
from wgp.errors import ConfigError
from wgp.grasps import generate_grasps
from wgp.pairing import PairingConfig, angle_bin, build_routes, distance_bin, pair_episodes
from wgp.scene import build_scene
from wgp.transforms import quat_angle

EPISODES = EpisodeConfig(pedestals=(0, 9, 11, 16, 22), spin_count=2, max_grasps=4)


@pytest.fixture(scope="module")
def sets():
    scene = build_scene()
    grasps = generate_grasps(None, scene.cuboid_size)
    picks = build_episodes(scene, grasps, EPISODES, seed=0, role="pick")
    places = build_episodes(scene, grasps, EPISODES, seed=0, role="place")
    return scene, picks, places


def _candidates(scene, picks, places, cfg, i):
    """Brute-force candidate list of pick i: (place rows, bin keys)."""
    routes = build_routes(scene.pedestal_centers, np.union1d(picks.pedestal, places.pedestal), cfg)
    rows = []
    for j in range(len(places)):
        if not places.valid[j] or places.grasp[j] != picks.grasp[i]:
            continue
        theta = quat_angle(picks.T_W_O[i, 3:], places.T_W_O[j, 3:])
        if picks.pedestal[i] == places.pedestal[j] and theta < 1e-6:
            continue
        if routes.lookup[picks.pedestal[i], places.pedestal[j]] < 0:
            continue
        d = np.linalg.norm(scene.pedestal_centers[picks.pedestal[i], :2] - scene.pedestal_centers[places.pedestal[j], :2])
        rows.append((j, int(distance_bin(d, cfg)) * (len(cfg.angle_edges) + 1) + int(angle_bin(theta, cfg))))
    return rows


def _passes(keys):
    """Split a pick's bin sequence (sorted bin order) into passes."""
    out = [[keys[0]]]
    for k in keys[1:]:
        (out[-1].append(k) if k > out[-1][-1] else out.append([k]))
    return out


@pytest.mark.parametrize("cap", [1, 3, 1000])
def test_invariants(sets, cap):
    scene, picks, places = sets
    cfg = PairingConfig(pairs_per_pick=6, reuse_cap=cap)
    ps = pair_episodes(picks, places, scene.pedestal_centers, cfg, seed=0)
    assert len(ps) > 0
    # same grasp, different pose, both ends valid
    np.testing.assert_array_equal(picks.grasp[ps.pick], places.grasp[ps.place])
    assert picks.valid[ps.pick].all() and places.valid[ps.place].all()
    same_pose = (picks.pedestal[ps.pick] == places.pedestal[ps.place]) & (ps.angle < 1e-6)
    assert not same_pose.any()
    # no duplicate pair, ≤ K per pick, R_cap per place episode
    assert len(set(zip(ps.pick.tolist(), ps.place.tolist()))) == len(ps)
    assert max(Counter(ps.pick.tolist()).values()) <= cfg.pairs_per_pick
    assert np.bincount(ps.place).max() <= cap
    # bins and route kept on each row
    d = np.linalg.norm(scene.pedestal_centers[picks.pedestal[ps.pick], :2] - scene.pedestal_centers[places.pedestal[ps.place], :2], axis=1)
    np.testing.assert_allclose(ps.distance, d)
    np.testing.assert_allclose(ps.angle, quat_angle(picks.T_W_O[ps.pick, 3:], places.T_W_O[ps.place, 3:]))
    np.testing.assert_array_equal(ps.dist_bin, distance_bin(d, cfg))
    np.testing.assert_array_equal(ps.ang_bin, angle_bin(ps.angle, cfg))
    assert (ps.route_id >= 0).all()
    np.testing.assert_array_equal(ps.routes.src[ps.route_id], picks.pedestal[ps.pick])
    np.testing.assert_array_equal(ps.routes.dst[ps.route_id], places.pedestal[ps.place])
    # pairs grouped by pick; each pick's bins cycle: one per bin per pass, passes nested
    starts = np.flatnonzero(np.r_[True, ps.pick[1:] != ps.pick[:-1]])
    assert len(starts) == len(np.unique(ps.pick)), "a pick's pairs are not contiguous"
    keys = ps.dist_bin.astype(int) * (len(cfg.angle_edges) + 1) + ps.ang_bin
    for a, b in zip(starts, np.r_[starts[1:], len(ps)]):
        passes = _passes(keys[a:b].tolist())
        for p, q in zip(passes, passes[1:]):
            assert set(q) <= set(p), f"pass {q} uses a bin the pass before ({p}) found empty"


def test_uncapped_selection_is_exact_round_robin(sets):
    """With R_cap out of reach, each pick takes min(K, |cands|), and per bin exactly the round-robin count."""
    scene, picks, places = sets
    cfg = PairingConfig(pairs_per_pick=9, reuse_cap=10**6)
    ps = pair_episodes(picks, places, scene.pedestal_centers, cfg, seed=3)
    got = {}
    for i, k in zip(ps.pick.tolist(), (ps.dist_bin.astype(int) * 4 + ps.ang_bin).tolist()):
        got.setdefault(i, Counter())[k] += 1
    valid = np.flatnonzero(picks.valid)
    for i in valid[:: max(1, len(valid) // 25)]:
        avail = Counter(k for _, k in _candidates(scene, picks, places, cfg, i))
        want, r = Counter(), 0
        while sum(want.values()) < cfg.pairs_per_pick and any(v > r for v in avail.values()):
            for k in sorted(avail):
                if avail[k] > r and sum(want.values()) < cfg.pairs_per_pick:
                    want[k] += 1
            r += 1
        assert got.get(int(i), Counter()) == want, f"pick {i}: bins {dict(got.get(int(i), {}))} != round robin {dict(want)}"


def test_shuffled_bin_order(sets):
    scene, picks, places = sets
    cfg = PairingConfig(pairs_per_pick=6, reuse_cap=4, bin_order="shuffled")
    ps = pair_episodes(picks, places, scene.pedestal_centers, cfg, seed=0)
    keys = ps.dist_bin.astype(int) * 4 + ps.ang_bin
    starts = np.flatnonzero(np.r_[True, ps.pick[1:] != ps.pick[:-1]])
    firsts = set()
    for a, b in zip(starts, np.r_[starts[1:], len(ps)]):
        k = keys[a:b].tolist()
        n_first = len(set(k)) if len(k) < 6 else None
        if n_first:  # fewer than K: every bin it used appears once before any repeats
            assert len(set(k[:n_first])) == n_first
        firsts.add(k[0])
    assert len(firsts) > 1, "shuffled order should not always start at the same bin"


def test_deterministic_and_seeded(sets):
    scene, picks, places = sets
    cfg = PairingConfig(pairs_per_pick=5, reuse_cap=2)
    a = pair_episodes(picks, places, scene.pedestal_centers, cfg, seed=7)
    b = pair_episodes(picks, places, scene.pedestal_centers, cfg, seed=7)
    c = pair_episodes(picks, places, scene.pedestal_centers, cfg, seed=8)
    np.testing.assert_array_equal(a.pick, b.pick)
    np.testing.assert_array_equal(a.place, b.place)
    assert not (len(a) == len(c) and np.array_equal(a.place, c.place))


def test_routes():
    scene = build_scene()
    used = np.arange(scene.pedestal_count)
    r = build_routes(scene.pedestal_centers, used, PairingConfig(route_max_distance=0.25, same_pedestal=False))
    d = np.linalg.norm(scene.pedestal_centers[r.src, :2] - scene.pedestal_centers[r.dst, :2], axis=1)
    assert len(r) > 0 and np.all((d > 0.1) & (d <= 0.25))
    assert list(zip(r.src, r.dst)) == sorted(zip(r.src, r.dst))
    np.testing.assert_array_equal(r.lookup[r.src, r.dst], np.arange(len(r)))
    explicit = build_routes(scene.pedestal_centers, used, PairingConfig(routes=((3, 4), (1, 2))))
    assert list(zip(explicit.src.tolist(), explicit.dst.tolist())) == [(1, 2), (3, 4)]
    with pytest.raises(ConfigError, match="routes"):
        build_routes(scene.pedestal_centers, used, PairingConfig(routes=((0, 99),)))


def test_same_pedestal_only_route_gives_reorientations(sets):
    scene, picks, places = sets
    cfg = PairingConfig(route_max_distance=0.0, same_pedestal=True)
    ps = pair_episodes(picks, places, scene.pedestal_centers, cfg, seed=0)
    assert len(ps) > 0
    np.testing.assert_array_equal(picks.pedestal[ps.pick], places.pedestal[ps.place])
    assert np.all(ps.angle > 1e-6) and np.all(ps.dist_bin == 0)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"pairs_per_pick": 0}, "pairs_per_pick"),
        ({"reuse_cap": 0}, "reuse_cap"),
        ({"distance_edges": (0.3, 0.1)}, "distance_edges"),
        ({"angle_edges": (4.0,)}, "angle_edges"),
        ({"bin_order": "random"}, "bin_order"),
        ({"route_min_distance": 0.5, "route_max_distance": 0.2}, "route_max_distance"),
    ],
)
def test_config_validation(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        PairingConfig(**kwargs)


def test_bins_are_near_to_far_and_small_to_large():
    cfg = PairingConfig()
    np.testing.assert_array_equal(distance_bin([0.0, 0.2, 0.283, 0.4, 0.447, 0.6], cfg), [0, 1, 1, 2, 2, 3])
    np.testing.assert_array_equal(angle_bin(np.radians([0, 45, 90, 120, 180]), cfg), [0, 1, 1, 2, 3])
    assert cfg.bin_count == 16 and math.isclose(cfg.angle_edges[0], math.pi / 6)
