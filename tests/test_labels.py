"""Path-aware labels on hand-made candidates whose answers are known from the geometry."""

import dataclasses

import numpy as np
import pytest
import warp as wp

from wgp.dataset import UNKNOWN, y_col_exec
from wgp.errors import ConfigError, InputError
from wgp.grasps import generate_grasps
from wgp.context import LabelConfig
from wgp.labels import FAIL_REASONS, label_shard, make_label_context
from wgp.scene import FACES, build_scene
from wgp.template import SEGMENTS, TemplateConfig

PLUS_X, MINUS_X, PLUS_Y, MINUS_Z = FACES.index("+X"), FACES.index("-X"), FACES.index("+Y"), FACES.index("-Z")


@pytest.fixture(scope="module")
def scene():
    return build_scene()


@pytest.fixture(scope="module")
def grasps():
    return generate_grasps()


@pytest.fixture(scope="module")
def ctx(scene, device_module):
    return make_label_context(scene, template=TemplateConfig(), labels=LabelConfig(), device=device_module)


@pytest.fixture(scope="module", params=[d.alias for d in wp.get_devices()])
def device_module(request):
    """Each available Warp device (one label context per device and module)."""
    return request.param


def pedestal_at(scene, x, y):
    d = np.linalg.norm(scene.pedestal_centers[:, :2] - [x, y], axis=1)
    assert d.min() < 1e-9, f"no pedestal at ({x}, {y})"
    return int(np.argmin(d))


def centre_grasps(grasps, face):
    """The grasps at the centre (u = v = 0.5) of one face, one per tool roll."""
    return np.flatnonzero((grasps.face == face) & np.isclose(grasps.u_frac, 0.5) & np.isclose(grasps.v_frac, 0.5) & (grasps.tilt == 0))


def random_candidates(scene, grasps, n, rng):
    """(T_W_Oi, T_O_G, T_W_Of), each (n, 7): random pedestals, ±X/±Y supports, spins and grasps."""
    ped = rng.integers(0, scene.pedestal_count, (2, n))
    faces = rng.integers(0, 4, (2, n))
    spins = rng.uniform(0, 2 * np.pi, (2, n))
    g = rng.integers(0, len(grasps), n)
    return scene.object_pose(ped[0], faces[0], spins[0]), grasps.T_O_G[g], scene.object_pose(ped[1], faces[1], spins[1])


def label(ctx, T_W_Oi, T_O_G, T_W_Of, ids=None):
    """Label candidate k = (T_W_Oi[k], T_O_G[k], T_W_Of[k]) as pick k and candidate `ids[k]` (default k)."""
    T_W_Oi, T_O_G, T_W_Of = (np.atleast_2d(a) for a in (T_W_Oi, T_O_G, T_W_Of))
    n = len(T_W_Of)
    ids = np.arange(n) if ids is None else np.asarray(ids)
    return label_shard(ctx, {"pick_id": ids, "T_W_Oi": T_W_Oi, "T_O_G": T_O_G},
                       {"candidate_id": ids, "pick_row": np.arange(n), "T_W_Of": T_W_Of})


def test_short_clear_top_down_transfer_is_feasible_and_free(ctx, scene, grasps):
    """A cuboid standing on -X, grasped top-down at the centre of its +X face, moved 0.2 m to the next pedestal."""
    a, b = pedestal_at(scene, 0.3, -0.1), pedestal_at(scene, 0.3, 0.1)
    top = centre_grasps(grasps, PLUS_X)
    assert len(top) == 2  # rolls 0 and π
    T_W_Oi = scene.object_pose(a, MINUS_X, 0.0)
    T_W_Of = scene.object_pose(b, MINUS_X, 0.0)
    out = label(ctx, np.repeat(T_W_Oi[None], 2, 0), grasps.T_O_G[top], np.repeat(T_W_Of[None], 2, 0))
    assert out["y_ik"].tolist() == [1, 1] and out["y_col"].tolist() == [1, 1]
    assert out["ik_full"].all() and not out["collision_full"].any()
    assert out["fail_reason"].tolist() == [FAIL_REASONS.index("none")] * 2 and (out["fail_segment"] == -1).all()
    assert (out["pos_err"] <= 1e-3).all() and (out["rot_err"] <= np.radians(1.0)).all()
    assert (out["min_clearance"] > 0).all() and np.isfinite(out["cond_max"]).all()


def test_target_out_of_reach_is_ik_infeasible_and_its_collision_unknown(ctx, scene, grasps):
    """The same grasp, but the target is 1.6 m from the base: no IK anywhere on the place sweep."""
    top = centre_grasps(grasps, PLUS_X)[0]
    T_W_Oi = scene.object_pose(pedestal_at(scene, 0.3, -0.1), MINUS_X, 0.0)
    T_W_Of = scene.object_pose(pedestal_at(scene, 0.3, 0.1), MINUS_X, 0.0)
    T_W_Of[:2] = [1.6, 0.0]
    out = label(ctx, T_W_Oi, grasps.T_O_G[top], T_W_Of)
    assert out["y_ik"][0] == 0 and not out["ik"][0] and not out["ik_full"][0] and out["y_ik_gt"][0] == 0
    # nothing reaches G(f): its collision is unknown, not a collision
    assert out["col_collision"][0] is None and out["pt_collision"][0] is None
    assert out["y_col"][0] == UNKNOWN and out["y_col_gt"][0] == UNKNOWN
    assert out["place_pos_err"][0] > 0.5  # the best attempt stays far away
    assert FAIL_REASONS[out["fail_reason"][0]] == "ik" and SEGMENTS[out["fail_segment"][0]].name == "transit"
    assert out["ik_approach_i"][0] and out["ik_lift_i"][0] and not out["ik_approach_f"][0]
    q_wp = out["q_waypoints"][0]
    assert np.isfinite(q_wp[:3]).all() and np.isnan(q_wp[3:]).all()  # the chain stops at L(f)


def test_finger_through_the_support_collides(ctx, scene, grasps):
    """Placed lying flat (on -Z), a side grasp closes across the 5.1 cm height: its lower finger is in the pedestal."""
    side = centre_grasps(grasps, PLUS_Y)
    T_W_Oi = scene.object_pose(pedestal_at(scene, 0.3, -0.1), MINUS_X, 0.0)
    T_W_Of = scene.object_pose(pedestal_at(scene, 0.3, 0.1), MINUS_Z, 0.0)
    out = label(ctx, np.repeat(T_W_Oi[None], len(side), 0), grasps.T_O_G[side], np.repeat(T_W_Of[None], len(side), 0))
    assert (out["y_col"] == 0).all() and (out["y_col_gt"] == 0).all()
    assert np.where(out["ik"], out["pt_collision"], out["col_collision"]).all()


def test_a_pick_side_collision_is_in_y_col_exec_only(ctx, scene, grasps):
    """Picked lying flat (on -Z) with a side grasp across its 5.1 cm height, placed standing (on -X): the lower finger
    goes into the pick pedestal on the approach to G(i), which y_col_gt (from L(i) on) does not see; y_col_exec does."""
    side = centre_grasps(grasps, PLUS_Y)
    T_W_Oi = scene.object_pose(pedestal_at(scene, 0.3, -0.1), MINUS_Z, 0.0)
    T_W_Of = scene.object_pose(pedestal_at(scene, 0.3, 0.1), MINUS_X, 0.0)
    out = label(ctx, np.repeat(T_W_Oi[None], len(side), 0), grasps.T_O_G[side], np.repeat(T_W_Of[None], len(side), 0))
    assert [SEGMENTS[s].name for s in out["fail_segment"]] == ["approach_i"] * len(side)
    assert [FAIL_REASONS[r] for r in out["fail_reason"]] == ["robot_env"] * len(side)
    assert (out["y_col_gt"] == 1).any(), "want a grasp whose place side is clear"
    assert (y_col_exec(out["y_col_gt"], out["fail_segment"], out["fail_reason"]) == 0).all()
    # the clear top-down transfer keeps its y_col_gt
    top = centre_grasps(grasps, PLUS_X)
    clear = label(ctx, scene.object_pose(pedestal_at(scene, 0.3, -0.1), MINUS_X, 0.0), grasps.T_O_G[top[0]], T_W_Of)
    assert clear["y_col_gt"][0] == 1 and y_col_exec(clear["y_col_gt"], clear["fail_segment"], clear["fail_reason"])[0] == 1


def test_collision_at_G_f_is_read_at_each_paths_own_end(ctx, scene, grasps):
    """Paths of different lengths in one batch: G(f) is each path's last real sample, not the batch's padding.

    Rows: the longest path, a 0.6 m clear top-down transfer; 0.2 m and 0.4 m transfers whose place lies
    flat with a side grasp (the lower finger in the pedestal at G(f)); a 0.2 m clear one.
    """
    top, side = centre_grasps(grasps, PLUS_X)[0], centre_grasps(grasps, PLUS_Y)[0]
    a = pedestal_at(scene, 0.3, -0.1)
    near, mid, far = pedestal_at(scene, 0.3, 0.1), pedestal_at(scene, 0.3, -0.5), pedestal_at(scene, 0.3, 0.5)
    T_W_Oi = np.repeat(scene.object_pose(a, MINUS_X, 0.0)[None], 4, 0)
    T_O_G = grasps.T_O_G[[top, side, side, top]]
    T_W_Of = np.stack([scene.object_pose(far, MINUS_X, 0.0), scene.object_pose(near, MINUS_Z, 0.0),
                       scene.object_pose(mid, MINUS_Z, 0.0), scene.object_pose(near, MINUS_X, 0.0)])
    out = label(ctx, T_W_Oi, T_O_G, T_W_Of)
    assert out["ik"].all(), "every row must reach G(f) for this test"
    assert out["col_collision"].tolist() == [False, True, True, False]
    assert out["y_col"].tolist() == [1, 0, 0, 1]


def test_labels_do_not_depend_on_batch_order_or_company(ctx, scene, grasps):
    """A row's labels are a function of the row (its ids key the IK starts): permuted or split batches agree."""
    rng = np.random.default_rng(3)
    n = 96
    args = random_candidates(scene, grasps, n, rng)
    ids = np.arange(5000, 5000 + n)
    out = label(ctx, *args, ids=ids)
    perm = rng.permutation(n)
    shuffled = label(ctx, *(a[perm] for a in args), ids=ids[perm])
    half = label(ctx, *(a[: n // 2] for a in args), ids=ids[: n // 2])
    for k in out:
        np.testing.assert_array_equal(shuffled[k], out[k][perm], err_msg=k)
        np.testing.assert_array_equal(half[k], out[k][: n // 2], err_msg=k)
    assert 0 < out["ik"].mean() < 1 and (out["ik_starts"] > 1).any(), "the mix must exercise the branch search"


def test_a_candidate_described_in_another_object_frame_gets_its_labels(ctx, scene, grasps):
    """(ᵂT_Oi S, S⁻¹ ᴼⁱT_G, ᵂT_Of S) for a half turn S of the cuboid about one of its axes (`in_half_turned_frame`,
    what `--cuboid-symmetry` trains on) puts the cuboid and the gripper where they were. The real labeller gives it the
    labels of the candidate as described first, on all but the rows another random IK start decides (its content keys,
    so its starts, differ: about 0.3 % of y_ik, 1 % of y_col): at most 4 of 120 per label and frame (0 to 2 here). A
    wrong frame (the grasp left as it was) moves the gripper and changes far more (57 to 103 per label here)."""
    from wgp.grasps import in_half_turned_frame
    from wgp.transforms import pose_mul

    rng = np.random.default_rng(11)
    n = 120
    T_W_Oi, T_O_G, T_W_Of = random_candidates(scene, grasps, n, rng)
    meta = grasps.meta[[int(np.flatnonzero((grasps.T_O_G == g).all(axis=1))[0]) for g in T_O_G]]
    first = label(ctx, T_W_Oi, T_O_G, T_W_Of)
    names = ("y_ik", "y_col", "y_ik_gt", "y_col_gt")
    assert 0.2 < first["y_ik"].mean() < 0.9 and (first["y_col"] == 0).any() and (first["y_col"] == 1).any()
    for turn in (1, 2, 3):
        S, T_O2_G, _ = in_half_turned_frame(np.full(n, turn), T_O_G, meta, scene.config.cuboid_size)
        again = label(ctx, pose_mul(T_W_Oi, S), T_O2_G, pose_mul(T_W_Of, S))
        for k in names:
            assert (again[k] != first[k]).sum() <= 4, f"{k}, half turn {turn}"
    wrong = label(ctx, pose_mul(T_W_Oi, S), T_O_G, pose_mul(T_W_Of, S))
    assert all((wrong[k] != first[k]).sum() > 20 for k in names)


def test_another_pick_pose_keeps_y_ik_and_changes_the_ground_truth_labels(ctx, scene, grasps):
    """The paper's y_ik looks at the place approach alone, so it depends on the place episode and not on the pick
    (why the route split's test place episodes, all seen in training, make it a recall test; docs/model.md): the real
    labeller gives 120 place episodes, each from another row's pick pose, the y_ik of the first on all but at most 4
    rows (0 here; y_col moves on 7, the place search starting from the chain's G(f)). The Ground Truth labels follow
    the pick: y_ik_gt changes on over 20 (43 here)."""
    rng = np.random.default_rng(13)
    n = 120
    T_W_Oi, T_O_G, T_W_Of = random_candidates(scene, grasps, n, rng)
    first = label(ctx, T_W_Oi, T_O_G, T_W_Of)
    assert 0.2 < first["y_ik"].mean() < 0.9
    other = label(ctx, T_W_Oi[np.roll(np.arange(n), 1)], T_O_G, T_W_Of)
    assert (other["y_ik"] != first["y_ik"]).sum() <= 4
    assert (other["y_ik_gt"] != first["y_ik_gt"]).sum() > 20


def test_pairs_sharing_a_place_episode_get_the_same_labels_together_or_apart(ctx, scene, grasps):
    """The place side's later starts and forward start are searched once per place episode (`ctx.memo`). Pairs
    sharing an episode, labelled in one batch, in a second batch on the warm memo, or each alone on a fresh
    context, get the same labels, column for column; and the memo holds fewer episodes than rows that used it."""
    rng = np.random.default_rng(5)
    T_W_Oi, T_O_G, T_W_Of = random_candidates(scene, grasps, 240, rng)
    screen = label(dataclasses.replace(ctx), T_W_Oi, T_O_G, T_W_Of)
    searched = np.flatnonzero(~screen["ik_full"] & (screen["ik_starts"] > 1))[:8]  # episodes that reached the search
    plain = np.flatnonzero(screen["ik_starts"] <= 1)[:2]
    episodes = np.concatenate([searched, plain])
    assert len(searched) == 8
    e = np.repeat(episodes, 4)  # four pairs per place episode, each from another pick
    picks = random_candidates(scene, grasps, len(e), rng)[0]
    args = (picks, T_O_G[e], T_W_Of[e])
    fresh = dataclasses.replace(ctx)
    together = label(fresh, *args)
    memo = fresh.memo("place_starts")
    assert 0 < len(memo) <= len(searched) and memo.served > len(memo)  # pairs shared an episode's search
    rev, searched_once = np.arange(len(e))[::-1], len(memo)
    again = label(fresh, *(a[rev] for a in args), ids=rev)  # every episode already searched
    assert len(memo) == searched_once
    for k in together:
        np.testing.assert_array_equal(again[k], together[k][rev], err_msg=k)
    for j in range(len(e)):
        alone = label(dataclasses.replace(ctx), *(a[j] for a in args), ids=[j])
        for k in together:
            np.testing.assert_array_equal(alone[k], together[k][j:j + 1], err_msg=f"{k}, pair {j}")
    known = np.array([c is not None for c in together["col_collision"]])
    assert (together["ik"] & (together["ik_starts"] > 1)).any()  # some pairs found a branch by a later start
    assert (~together["ik"] & known & (together["ik_starts"] == ctx.labels.ik_starts)).any()  # some spent them all


def test_the_reach_certificate_changes_no_label(ctx, scene, grasps):
    """Labels with the reach certificate equal, column for column, the labels of the same context with a bound that
    rejects nothing, on a random mix where it fires both ways: rows whose G(f) has IK but whose place sweep has a
    certified sample (their extra starts are counted, not spent) and rows whose G(f) has none (no forward start)."""
    from wgp.robot import ReachBound
    from wgp.template import template_path

    args = random_candidates(scene, grasps, 160, np.random.default_rng(11))
    plain = label(dataclasses.replace(ctx, reach=ReachBound.trivial()), *args)
    out = label(ctx, *args)
    for k in plain:
        np.testing.assert_array_equal(out[k], plain[k], err_msg=k)
    place = template_path(None, args[2], args[1], TemplateConfig(), "place")
    certified = ctx.reach.unreachable(place.samples, pos_tol=ctx.labels.ik_pos_tol, rot_tol=ctx.labels.ik_rot_tol).any(axis=1)
    assert not out["ik"][certified].any()
    known = np.array([c is not None for c in out["col_collision"]])
    assert (certified & known & (out["ik_starts"] == ctx.labels.ik_starts)).sum() >= 3
    assert (certified & ~known).sum() >= 3
    assert out["ik"].sum() >= 0.5 * len(certified)  # and most rows are feasible ones the certificate let through


def test_ik_negatives_have_no_branch_and_the_waypoint_chain_is_real(ctx, scene, grasps, pk_chain, robot):
    """Independent references on a random mix.

    - every y_ik = 0 row whose G(f) is reachable: no branch of the place sweep from 48 further starts
      (another seed stream, tracked from P(f)), allowing the labeller's stated miss rate;
    - the stored chain q_waypoints: each solved waypoint's TCP pose by pytorch-kinematics FK is within
      1 mm / 1° of the template waypoint, within the joint limits; y_ik_gt = 1 iff all six are solved,
      and a 64-seed fresh solve finds no solution at the first waypoint where a y_ik_gt = 0 chain stops.
    """
    import torch

    from warp_kernels.ik import IKConfig, solve_ik, solve_ik_path
    from wgp.template import template_path, template_waypoints

    T_W_Oi, T_O_G, T_W_Of = random_candidates(scene, grasps, 160, np.random.default_rng(8))
    out = label(ctx, T_W_Oi, T_O_G, T_W_Of)
    tool = dict(link=robot.tool_link, offset=robot.tcp_offset)

    neg = np.flatnonzero(~out["ik"] & (out["y_col"] != UNKNOWN))
    assert neg.size >= 5
    place = template_path(None, T_W_Of[neg], T_O_G[neg], TemplateConfig(), "place")
    found = np.zeros(neg.size, bool)
    for k in range(48):
        cfg = IKConfig(seed_count=1, seed_offset=1 + k, rng_seed=777, max_iters=16, track_iters=30, max_jump=0.5)
        found |= solve_ik_path(ctx.chain, place.samples, config=cfg, stop_on_failure=True, **tool).path_success.numpy()
    assert found.sum() <= max(1, 0.1 * neg.size), f"{found.sum()} of {neg.size} y_ik = 0 rows have a branch"

    W = template_waypoints(T_W_Oi, T_W_Of, T_O_G, TemplateConfig(), "full")
    q_wp = out["q_waypoints"]
    ok = ~np.isnan(q_wp[..., 0])
    q = q_wp[ok].astype(np.float64)
    assert np.all(q >= ctx.chain.q_lower - 1e-6) and np.all(q <= ctx.chain.q_upper + 1e-6)
    M = pk_chain.forward_kinematics(torch.tensor(q)).get_matrix().numpy()
    p = M[:, :3, 3] + M[:, :3, :3] @ np.array(robot.tcp_offset)
    target = W[ok]
    assert np.linalg.norm(p - target[:, :3], axis=1).max() <= 1e-3 + 2e-5
    x, y, z, w = target[:, 3:].T
    R_t = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                    np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                    np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)
    cos = np.clip((np.einsum("nij,nij->n", M[:, :3, :3], R_t) - 1) / 2, -1, 1)
    assert np.arccos(cos).max() <= np.radians(1.0) + 2e-5
    np.testing.assert_array_equal(out["y_ik_gt"] == 1, ok.all(axis=1))
    stop = np.flatnonzero(~ok.all(axis=1))
    first = np.argmin(ok[stop], axis=1)
    fresh = solve_ik(ctx.chain, W[stop, first], config=IKConfig(seed_count=64, rng_seed=99), **tool).numpy()
    assert fresh["success"].sum() <= max(1, 0.05 * stop.size), "a chain stopped at a waypoint that has IK solutions"
    assert 0 < out["y_ik_gt"].mean() < 1


def test_the_chain_keeps_the_converged_start_nearest_the_previous_configuration(ctx, scene, grasps, robot):
    """The ground-truth chain's first two choices against a brute force over its starts, one solve per start.

    P(i) starts from the mid-range configuration: its solution where that start converges, else the converged one of
    the `chain_seeds` generated starts nearest it (max-abs joint change). G(i): the warm start from the chain's P(i)
    where it converges, else the converged generated start nearest that P(i). NaN where no start converges.
    """
    from warp_kernels.ik import IKConfig, solve_ik
    from wgp.context import SALT_CHAIN, content_keys, seed_keys
    from wgp.template import template_waypoints

    T_W_Oi, T_O_G, T_W_Of = random_candidates(scene, grasps, 48, np.random.default_rng(21))
    out = label(ctx, T_W_Oi, T_O_G, T_W_Of)
    W = template_waypoints(T_W_Oi, None, T_O_G, TemplateConfig(), "pick")  # P(i), G(i), L(i)
    lab = ctx.labels
    base = dict(pos_tol=lab.ik_pos_tol, rot_tol=lab.ik_rot_tol, max_iters=lab.ik_max_iters, rng_seed=lab.ik_rng_seed)
    tool = dict(link=robot.tool_link, offset=robot.tcp_offset)

    def choice(target, q_prev, keys, salt):
        warm = solve_ik(ctx.chain, target, seeds=q_prev, config=IKConfig(seed_count=0, **base), **tool).numpy()
        best, change = np.where(warm["success"][:, None], warm["q"], np.nan), np.full(len(target), np.inf)
        for k in range(lab.chain_seeds):  # generated start k alone (0 = mid-range), keyed as the chain keys it
            res = solve_ik(ctx.chain, target, config=IKConfig(seed_count=1, seed_offset=k, **base),
                           problem=seed_keys(keys, salt), **tool).numpy()
            d = np.abs(res["q"] - q_prev).max(axis=1)
            take = res["success"] & ~warm["success"] & (d < change)
            best[take], change[take] = res["q"][take], d[take]
        return best

    keys = content_keys(T_W_Oi, T_O_G)
    mid = np.tile(0.5 * (robot.q_lower + robot.q_upper), (len(W), 1)).astype(np.float32)
    q_P = choice(W[:, 0], mid, keys, SALT_CHAIN)
    solved = ~np.isnan(q_P[:, 0])
    q_G = choice(W[solved, 1], q_P[solved].astype(np.float32), keys[solved], SALT_CHAIN + 1)
    q_wp = out["q_waypoints"]
    np.testing.assert_allclose(q_wp[:, 0], q_P, atol=1e-6)
    np.testing.assert_allclose(q_wp[solved, 1], q_G, atol=1e-6)
    assert 0 < solved.mean() < 1 and (~np.isnan(q_G[:, 0])).sum() > 10
    # The mid-range start alone does not converge on some P(i) that another start solves: the rule is exercised
    alone = solve_ik(ctx.chain, W[:, 0], seeds=mid, config=IKConfig(seed_count=0, **base), **tool).numpy()["success"]
    assert (solved & ~alone).sum() >= 3


def test_bad_inputs_and_config_are_clear_errors(ctx):
    with pytest.raises(InputError, match="needs column 'T_W_Of'"):
        label_shard(ctx, {"pick_id": [0], "T_W_Oi": np.zeros((1, 7)), "T_O_G": np.zeros((1, 7))},
                    {"candidate_id": [0], "pick_row": np.zeros(1, int)})
    pose = np.array([[0.3, 0, 0.2, 0, 0, 0, 1.0]])
    with pytest.raises(InputError, match="pick_row must index the 1 picks"):
        label_shard(ctx, {"pick_id": [0], "T_W_Oi": pose, "T_O_G": pose}, {"candidate_id": [0], "pick_row": np.array([3]), "T_W_Of": pose})
    with pytest.raises(InputError, match="must have unit quaternions"):
        label(ctx, pose, pose * 2, pose)
    with pytest.raises(ConfigError, match=r"labels.support_tol must be in \[0, 0.01\] m"):
        LabelConfig(support_tol=0.5)
    with pytest.raises(ConfigError, match="labels.ik_seeds must be an integer"):
        LabelConfig(ik_seeds=0)
