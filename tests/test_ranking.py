"""Ranking for the baseline-model comparison: hand-made scores, pools and face arrays with known answers."""

import subprocess
import sys

import numpy as np
import pytest

from wgp.errors import InputError
from wgp.grasps import generate_grasps
from wgp.ranking import baseline_per_face, combine_scores, rank_pool, rank_pool_diverse, surviving_pool, top_k

PX, MX, PY, MY, PZ, MZ = range(6)


@pytest.fixture(scope="module")
def faces():
    """(72,) face of each real grasp: 18 on each of ±X, ±Y, none on ±Z."""
    return generate_grasps().face


# --- combine_scores ---------------------------------------------------------------------------------


def test_combine_rules_known_values():
    p_ik, p_col = [0.5, 1.0, 0.2, 0.0], [0.4, 0.5, 1.0, 0.7]
    np.testing.assert_allclose(combine_scores(p_ik, p_col), [0.2, 0.5, 0.2, 0.0])
    np.testing.assert_allclose(combine_scores(p_ik, p_col, rule="min"), [0.4, 0.5, 0.2, 0.0])
    np.testing.assert_allclose(combine_scores(p_ik, p_col, rule="ik"), [0.5, 1.0, 0.2, 0.0])
    np.testing.assert_allclose(combine_scores(p_ik, p_col, rule="col"), [0.4, 0.5, 1.0, 0.7])


def test_product_and_min_rank_differently():
    # product: 0.45 vs 0.36 -> grasp 0 first; min: 0.5 vs 0.6 -> grasp 1 first
    p_ik, p_col = [0.9, 0.6], [0.5, 0.6]
    assert top_k(combine_scores(p_ik, p_col), 2).tolist() == [0, 1]
    assert top_k(combine_scores(p_ik, p_col, rule="min"), 2).tolist() == [1, 0]


@pytest.mark.parametrize(
    "p_ik, p_col, rule",
    [
        ([0.5], [0.5], "sum"),
        ([0.5, 0.5], [0.5], "product"),
        ([[0.5]], [[0.5]], "product"),
        ([1.1], [0.5], "product"),
        ([0.5], [-0.1], "min"),
        ([np.nan], [0.5], "ik"),
        ([0.5], [np.inf], "col"),
    ],
)
def test_combine_bad_inputs(p_ik, p_col, rule):
    with pytest.raises(InputError):
        combine_scores(p_ik, p_col, rule=rule)


# --- top_k --------------------------------------------------------------------------------------------


def test_top_k_order_and_ties():
    scores = [0.1, 0.9, 0.5, 0.9, 0.5]
    assert top_k(scores, 1).tolist() == [1]
    assert top_k(scores, 3).tolist() == [1, 3, 2]
    assert top_k(scores, 5).tolist() == [1, 3, 2, 4, 0]


def test_top_k_tie_break_key_then_index():
    scores = [0.5, 0.5, 0.5, 0.2, 0.9]
    tie = [0.1, 0.3, 0.3, 1.0, 0.0]
    # 0.9 first; among the three 0.5: key 0.3 (grasps 1, 2 by index) before 0.1; key never beats a score
    assert top_k(scores, 5, tie_break=tie).tolist() == [4, 1, 2, 0, 3]


def test_top_k_many_ties_keep_index_order():
    scores = np.tile([0.2, 0.7, 0.2, 0.7], 25)  # 100 scores, two tied levels
    high, low = np.arange(1, 100, 2), np.arange(0, 100, 2)
    assert top_k(scores, 100).tolist() == high.tolist() + low.tolist()


@pytest.mark.parametrize("k", [0, -1, 1.5, True, "2"])
def test_top_k_bad_k(k):
    with pytest.raises(InputError):
        top_k([0.3, 0.2], k)


def test_top_k_k_above_pool_names_pool_size():
    with pytest.raises(InputError, match="pool of 4 grasps"):
        top_k([0.1, 0.2, 0.3, 0.4], 5)


def test_top_k_bad_scores_and_tie_break():
    with pytest.raises(InputError):
        top_k([0.1, np.nan], 1)
    with pytest.raises(InputError):
        top_k([[0.1, 0.2]], 1)
    with pytest.raises(InputError):
        top_k([0.1, 0.2], 1, tie_break=[0.1])


# --- surviving_pool --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "support, kept",
    [(PX, {MX, PY, MY}), (MX, {PX, PY, MY}), (PY, {PX, MX, MY}), (MY, {PX, MX, PY})],
)
def test_pool_side_supports_real_grasps(faces, support, kept):
    mask = surviving_pool(faces, support)
    assert set(faces[mask].tolist()) == kept
    assert mask.sum() == 54  # 3 faces x 18 grasps
    assert not np.any(mask[faces == support])


@pytest.mark.parametrize("support", [PZ, MZ])
def test_pool_z_supports(faces, support):
    assert surviving_pool(faces, support).all()  # the real set has no ±Z grasps: all four side faces stay
    hand = np.array([PX, MX, PY, MY, PZ, MZ, PZ, PX])
    assert surviving_pool(hand, support).tolist() == [True, True, True, True, False, False, False, True]


def test_pool_drops_z_grasps_on_side_support():
    hand = np.array([PZ, MX, PX, MZ, MY])
    assert surviving_pool(hand, MX).tolist() == [False, False, True, False, True]


@pytest.mark.parametrize(
    "grasp_face, support",
    [([0, 1, 6], 0), ([0, -1], 0), ([0.0, 1.0], 0), ([[0, 1]], 0), ([0, 1], 6), ([0, 1], -1), ([0, 1], 1.0), ([0, 1], True)],
)
def test_pool_bad_inputs(grasp_face, support):
    with pytest.raises(InputError):
        surviving_pool(np.asarray(grasp_face), support)


# --- baseline_per_face ------------------------------------------------------------------------------


def test_baseline_one_per_surviving_face(faces):
    mask = surviving_pool(faces, MX)
    for seed in range(20):
        picks = baseline_per_face(faces, mask, rng=np.random.default_rng(seed))
        assert picks.dtype == np.int64 and picks.shape == (3,)
        assert faces[picks].tolist() == [PX, PY, MY]  # ascending face order
        assert mask[picks].all()


def test_baseline_refills_empty_face():
    # support -X removes grasp 3; -Y has no grasp at all: one pick from +X, one from +Y, one refill
    hand = np.array([PX, PX, PX, MX, PY, PY, PY])
    mask = surviving_pool(hand, MX)
    seen_refill = set()
    for seed in range(200):
        picks = baseline_per_face(hand, mask, rng=np.random.default_rng(seed))
        assert len(set(picks.tolist())) == 3
        assert hand[picks[0]] == PX and hand[picks[1]] == PY
        assert picks[2] in {0, 1, 2, 4, 5, 6}
        seen_refill.add(int(picks[2]))
    assert seen_refill == {0, 1, 2, 4, 5, 6}  # refill uniform over the 4 not-yet-picked survivors


def test_baseline_two_empty_faces_draws_three_distinct_from_one_face():
    hand = np.array([MX, PX, PX, PX, PX])
    mask = surviving_pool(hand, MX)
    for seed in range(50):
        picks = baseline_per_face(hand, mask, rng=np.random.default_rng(seed))
        assert len(set(picks.tolist())) == 3 and set(picks.tolist()) <= {1, 2, 3, 4}


def test_baseline_more_faces_than_attempts(faces):
    mask = surviving_pool(faces, PZ)  # all four side faces survive
    drawn = set()
    for seed in range(100):
        picks = baseline_per_face(faces, mask, rng=np.random.default_rng(seed))
        f = faces[picks].tolist()
        assert len(set(f)) == 3 and f == sorted(f)
        drawn |= set(f)
    assert drawn == {PX, MX, PY, MY}


def test_baseline_seeded_determinism_and_variation(faces):
    mask = surviving_pool(faces, MY)
    a = baseline_per_face(faces, mask, rng=np.random.default_rng(7))
    b = baseline_per_face(faces, mask, rng=np.random.default_rng(7))
    assert a.tolist() == b.tolist()
    runs = {tuple(baseline_per_face(faces, mask, rng=np.random.default_rng(s)).tolist()) for s in range(50)}
    assert len(runs) > 40


def test_baseline_uniform_within_face(faces):
    mask = surviving_pool(faces, MX)
    n = 3600
    picks = np.array([baseline_per_face(faces, mask, rng=np.random.default_rng(s)) for s in range(n)])
    for attempt, face in enumerate([PX, PY, MY]):
        members = np.flatnonzero(faces == face)
        counts = np.array([(picks[:, attempt] == g).sum() for g in members])
        assert counts.sum() == n  # every draw of this attempt is from its face
        expected = n / members.size  # 200
        sigma = np.sqrt(n * (1 / members.size) * (1 - 1 / members.size))  # ~13.7
        assert np.all(np.abs(counts - expected) < 5 * sigma), counts


def test_baseline_bad_inputs(faces):
    mask = surviving_pool(faces, MX)
    rng = np.random.default_rng(0)
    small = np.zeros(faces.size, dtype=bool)
    small[[0, 30]] = True
    with pytest.raises(InputError, match="2 grasps"):
        baseline_per_face(faces, small, rng=rng)
    with pytest.raises(InputError):
        baseline_per_face(faces, mask, rng=0)
    with pytest.raises(InputError):
        baseline_per_face(faces, mask, rng=np.random.RandomState(0))
    with pytest.raises(InputError):
        baseline_per_face(faces, mask.astype(int), rng=rng)
    with pytest.raises(InputError):
        baseline_per_face(faces, mask[:-1], rng=rng)
    with pytest.raises(InputError):
        baseline_per_face(faces, mask, attempts=0, rng=rng)


# --- rank_pool ----------------------------------------------------------------------------------------


def test_rank_pool_indices_into_full_arrays():
    scores = [0.9, 0.1, 0.8, 0.95, 0.3, 0.7]
    mask = np.array([True, True, True, False, True, True])  # the best grasp (3) is filtered out
    assert rank_pool(scores, mask).tolist() == [0, 2, 5]
    assert rank_pool(scores, mask, k=1).tolist() == [0]


def test_rank_pool_ties_by_lower_full_index():
    scores = [0.5, 0.7, 0.5, 0.5]
    mask = np.array([False, True, True, True])
    assert rank_pool(scores, mask).tolist() == [1, 2, 3]


def test_rank_pool_bad_inputs():
    with pytest.raises(InputError, match="pool of 2 grasps"):
        rank_pool([0.1, 0.2, 0.3], np.array([True, False, True]))
    with pytest.raises(InputError):
        rank_pool([0.1, 0.2], np.array([True, True, True]))


def test_no_torch_import():
    code = "import sys, wgp.ranking; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_diverse_ranking_takes_each_faces_best_first():
    faces = np.array([0, 0, 0, 1, 1, 2])
    scores = np.array([0.9, 0.8, 0.7, 0.6, 0.5, 0.1])
    everything = np.ones(6, bool)
    assert rank_pool(scores, everything, 3).tolist() == [0, 1, 2]  # the pure top 3: one face
    assert rank_pool_diverse(scores, faces, everything, 3).tolist() == [0, 3, 5]  # one per face, best face first
    assert rank_pool_diverse(scores, faces, everything, 5).tolist() == [0, 3, 5, 1, 2]  # then the best of the rest
    no_face_2 = faces != 2
    assert rank_pool_diverse(scores, faces, no_face_2, 3).tolist() == [0, 3, 1]  # only the pooled faces count
    assert rank_pool_diverse(scores[::-1].copy(), faces, everything, 3).tolist() == [5, 4, 2]  # face 2 now leads
    with pytest.raises(InputError, match="grasp_face must have the shape of scores"):
        rank_pool_diverse(scores, faces[:5], everything, 3)
