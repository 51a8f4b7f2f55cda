"""Batched IK and path tracking (`warp_kernels.ik`), residuals checked by independent FK (pytorch-kinematics)."""

import math

import numpy as np
import pytest
import torch

from conftest import random_q
from warp_kernels import InputError, eval_fk, eval_jacobian
from warp_kernels.ik import IKConfig, solve_ik, solve_ik_path
from wgp.transforms import pose_apply, pose_mul, quat_angle, quat_from_axis_angle, slerp

POS_TOL = 1e-3  # m, IK success
ROT_TOL = math.radians(1.0)  # rad, IK success
FK_SLACK = 2e-5  # float32 kernel residuals vs float64 pytorch-kinematics FK (m or rad)


def tcp_poses(robot, chain, q):
    """TCP poses [x, y, z, qx, qy, qz, qw] of configurations q, from our FK."""
    hand = eval_fk(chain, np.asarray(q, dtype=np.float32)).numpy()[:, chain.link_index(robot.tool_link)].astype(np.float64)
    return np.concatenate([pose_apply(hand, np.array(robot.tcp_offset)), hand[:, 3:]], axis=1)


def pk_tcp_errors(pk_chain, robot, q, targets):
    """Position (m) and rotation (rad) errors of the TCP at q against targets, by pytorch-kinematics FK."""
    M = pk_chain.forward_kinematics(torch.tensor(np.asarray(q, dtype=np.float64))).get_matrix().numpy()
    p = M[:, :3, 3] + M[:, :3, :3] @ np.array(robot.tcp_offset)
    R_t = _quat_matrix(targets[:, 3:])
    cos = np.clip((np.einsum("nij,nij->n", M[:, :3, :3], R_t) - 1.0) / 2.0, -1.0, 1.0)
    return np.linalg.norm(p - targets[:, :3], axis=1), np.arccos(cos)


def _quat_matrix(q):
    x, y, z, w = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def assert_within_limits(chain, q, what):
    q = np.asarray(q)
    assert np.all(q >= chain.q_lower) and np.all(q <= chain.q_upper), f"{what}: joint limits violated"


def solve(robot, chain, targets, device, **kw):
    return solve_ik(chain, targets, link=robot.tool_link, offset=robot.tcp_offset, device=device, **kw).numpy()


def test_random_reachable_targets_are_solved(device, robot, chain, pk_chain):
    targets = tcp_poses(robot, chain, random_q(chain, 600, seed=11))
    r = solve(robot, chain, targets, device)
    assert r["success"].mean() >= 0.99, f"success {r['success'].mean():.4f} < 0.99"
    pe, re = pk_tcp_errors(pk_chain, robot, r["q"], targets)
    ok = r["success"]
    assert np.all(pe[ok] <= POS_TOL + FK_SLACK), f"pk position error {pe[ok].max()} m above tolerance"
    assert np.all(re[ok] <= ROT_TOL + FK_SLACK), f"pk rotation error {re[ok].max()} rad above tolerance"
    np.testing.assert_allclose(r["pos_err"], pe, atol=FK_SLACK, err_msg="reported position residual vs pk FK")
    np.testing.assert_allclose(r["rot_err"], re, atol=1e-3, err_msg="reported rotation residual vs pk FK")
    assert_within_limits(chain, r["q"], "random targets")
    assert np.all(r["iters"] >= 0) and np.all(r["seeds_tried"] >= 1)
    assert np.all(r["iters"][r["seeds_tried"] == 1] <= IKConfig().max_iters)


def test_deterministic_seeds_and_tighter_tolerance(device, robot, chain, pk_chain):
    targets = tcp_poses(robot, chain, random_q(chain, 200, seed=12))
    cfg = IKConfig(seed_mode="deterministic", pos_tol=1e-4, rot_tol=math.radians(0.1))
    r = solve(robot, chain, targets, device, config=cfg)
    assert r["success"].mean() >= 0.98
    pe, re = pk_tcp_errors(pk_chain, robot, r["q"], targets)
    assert np.all(pe[r["success"]] <= 1e-4 + FK_SLACK) and np.all(re[r["success"]] <= math.radians(0.1) + FK_SLACK)


def test_seed_at_solution_takes_no_iterations(device, robot, chain):
    q = random_q(chain, 32, seed=13)
    r = solve(robot, chain, tcp_poses(robot, chain, q), device, seeds=q)
    assert r["success"].all()
    assert np.all(r["iters"] == 0) and np.all(r["seeds_tried"] == 1)
    np.testing.assert_array_equal(r["q"], q)


def test_unreachable_targets_fail(device, robot, chain, pk_chain):
    reach = tcp_poses(robot, chain, random_q(chain, 20, seed=14))
    far = reach.copy()
    direction = far[:, :3] / np.linalg.norm(far[:, :3], axis=1, keepdims=True)
    far[:, :3] = 2.0 * direction + np.array([0.0, 0.0, 0.333])  # 2 m from the shoulder: the Panda reaches ~0.86 m
    targets = np.concatenate([reach, far])
    r = solve(robot, chain, targets, device, config=IKConfig(seed_count=8))
    assert not r["success"][20:].any(), "an unreachable target was reported solved"
    assert r["success"][:20].all()
    pe, _ = pk_tcp_errors(pk_chain, robot, r["q"], targets)
    assert np.all(pe[20:] > 0.9), "unreachable targets must keep a large residual"
    np.testing.assert_allclose(r["pos_err"], pe, atol=FK_SLACK, err_msg="reported residual vs pk FK")
    assert np.all(r["seeds_tried"][20:] == 8), "an unsolved problem tries every seed"
    assert_within_limits(chain, r["q"], "unreachable targets")


def test_limits_never_violated(device, robot, chain):
    q = random_q(chain, 300, seed=15)
    q[:100] = np.where(np.random.default_rng(0).random((100, chain.dof)) < 0.5, chain.q_lower, chain.q_upper)  # at the limits
    targets = tcp_poses(robot, chain, q)
    targets[250:, :3] *= 2.0 / np.linalg.norm(targets[250:, :3], axis=1, keepdims=True)  # out of reach
    span = chain.q_upper - chain.q_lower
    wild = random_q(chain, 300, seed=16)[:, None, :] + span * np.random.default_rng(1).choice([-2.0, 2.0], (300, 1, chain.dof))
    r = solve(robot, chain, targets, device, seeds=wild)
    assert_within_limits(chain, r["q"], "seeds outside limits, targets at limits")
    assert r["success"][:100].mean() >= 0.9, "targets of configurations with every joint at a limit"
    assert r["success"][100:250].mean() >= 0.99
    assert not r["success"][250:].any()


def test_same_seeds_same_output(device, robot, chain):
    targets = tcp_poses(robot, chain, random_q(chain, 600, seed=17))
    cfg = IKConfig(max_iters=6, seed_count=8, rng_seed=3)  # a short budget so many problems use random seeds
    a = solve(robot, chain, targets, device, config=cfg)
    b = solve(robot, chain, targets, device, config=cfg, threads=1)
    for k in ("q", "success", "pos_err", "rot_err", "iters", "seeds_tried"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=f"{k} differs between runs / thread counts")
    assert (a["seeds_tried"] > 2).any(), "the test must exercise random seeds"
    c = solve(robot, chain, targets, device, config=IKConfig(max_iters=6, seed_count=8, rng_seed=4))
    assert not np.array_equal(a["q"], c["q"]), "another rng_seed must draw other seeds"


def test_conditioning_matches_svd(device, robot, chain):
    q = random_q(chain, 50, seed=18)
    q[0] = [0.0, 0.0, 0.0, chain.q_upper[3], 0.0, 0.0, 0.0]  # arm stretched straight up: near singular
    targets = tcp_poses(robot, chain, q)
    r = solve(robot, chain, targets, device, seeds=q, conditioning=True)
    np.testing.assert_array_equal(r["q"], q)
    J, _ = eval_jacobian(chain, r["q"], robot.tool_link, robot.tcp_offset)
    sv = np.linalg.svd(J.numpy().astype(np.float64), compute_uv=False)
    np.testing.assert_allclose(r["cond"], sv[:, 0] / sv[:, -1], rtol=2e-2, err_msg="condition number vs SVD")
    np.testing.assert_allclose(r["manipulability"], np.prod(sv, axis=1), rtol=2e-2, err_msg="manipulability")
    assert r["manipulability"][0] < 0.1 * np.median(r["manipulability"]) and r["cond"][0] > np.median(r["cond"])
    assert solve(robot, chain, targets, device, seeds=q)["cond"] is None


def straight_paths(robot, chain, q0, samples=11, drop=0.10, turn=math.radians(20)):
    """From the TCP pose at q0: a straight 10 cm move along world -Z with a 20° turn about world Z (slerp)."""
    start = tcp_poses(robot, chain, q0)
    t = np.linspace(0.0, 1.0, samples)
    paths = np.repeat(start[:, None, :], samples, axis=1)
    paths[:, :, 2] -= drop * t
    end_q = np.array([quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), turn)])
    end_rot = pose_mul(np.concatenate([np.zeros((1, 3)), end_q], 1), np.concatenate([np.zeros_like(start[:, :3]), start[:, 3:]], 1))[:, 3:]
    paths[:, :, 3:] = slerp(start[:, None, 3:], end_rot[:, None, :], t[None, :])
    return paths


def test_path_tracking_keeps_continuity(device, robot, chain, pk_chain):
    rng = np.random.default_rng(19)
    mid = 0.5 * (chain.q_lower + chain.q_upper)
    q0 = (mid + 0.4 * (rng.random((40, chain.dof)) - 0.5) * (chain.q_upper - chain.q_lower)).astype(np.float32)
    q0[:, 3] = rng.uniform(-2.3, -1.2, 40)  # elbow bent: away from the straight-arm singularity
    paths = straight_paths(robot, chain, q0)
    res = solve_ik_path(chain, paths, link=robot.tool_link, offset=robot.tcp_offset, seeds=q0, device=device)
    r = res.numpy()
    assert r["path_success"].mean() >= 0.95
    ok = r["path_success"]
    assert r["success"][ok].all() and np.all(r["max_jump"][ok] <= IKConfig().max_jump) and r["within_limits"].all()
    assert np.all(r["max_jump"][ok] < 0.2), "a 1 cm / 2° step must not need a large joint change"
    dq = np.abs(np.diff(r["q"], axis=1)).max(axis=2)
    np.testing.assert_allclose(r["jump"][:, 1:], dq, atol=1e-6, err_msg="reported jump vs q differences")
    assert np.all(r["jump"][:, 0] == 0.0) and np.allclose(r["max_jump"], dq.max(axis=1))
    n, s = paths.shape[:2]
    pe, re = pk_tcp_errors(pk_chain, robot, r["q"].reshape(n * s, -1), paths.reshape(n * s, 7))
    good = r["success"].reshape(-1)
    assert np.all(pe[good] <= POS_TOL + FK_SLACK) and np.all(re[good] <= ROT_TOL + FK_SLACK)
    # joint-space interpolation between successive samples stays within the (convex, box) limits
    mid_q = 0.5 * (r["q"][:, 1:] + r["q"][:, :-1])
    assert_within_limits(chain, mid_q, "interpolated path")


def test_path_discontinuity_is_flagged(device, robot, chain):
    qa = random_q(chain, 20, seed=21)
    qb = qa.copy()
    qb[:, 0] = np.where(qa[:, 0] > 0, qa[:, 0] - 1.5, qa[:, 0] + 1.5)  # same arm shape, base turned 1.5 rad
    pa, pb = tcp_poses(robot, chain, qa), tcp_poses(robot, chain, qb)
    paths = np.concatenate([np.repeat(pa[:, None], 3, axis=1), np.repeat(pb[:, None], 3, axis=1)], axis=1)
    r = solve_ik_path(chain, paths, link=robot.tool_link, offset=robot.tcp_offset, seeds=qa, device=device).numpy()
    assert not r["path_success"].any(), "a path that jumps 1.5 rad about the base must fail"
    assert np.all((r["jump"][:, 3] > IKConfig().max_jump) | ~r["success"][:, 3])
    assert r["success"][:, :3].all() and np.all(r["jump"][:, 1:3] == 0.0)


def test_path_past_wrist_limit_and_jump_threshold(device, robot, chain):
    """Spinning the tool about its approach axis past joint 7's limit: j7 stops at the limit and the other
    joints take over with one larger joint change, which a tight `max_jump` flags and the default accepts."""
    q0 = np.array([[0.0, -0.3, 0.0, -2.2, 0.0, 2.0, chain.q_upper[6] - 0.3]], dtype=np.float32)
    start = tcp_poses(robot, chain, q0)
    angles = np.linspace(0.0, 1.2, 13)  # rad about the tool's own +Z, 0.1 rad per sample
    spin = np.concatenate([np.zeros((13, 3)), quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), angles)], 1)
    paths = pose_mul(np.repeat(start, 13, axis=0), spin)[None]
    assert np.allclose(quat_angle(paths[0, -1, 3:], start[0, 3:]), 1.2)
    kw = dict(link=robot.tool_link, offset=robot.tcp_offset, seeds=q0, device=device)
    r = solve_ik_path(chain, paths, **kw).numpy()
    assert r["success"][0].all() and r["path_success"][0]
    assert np.all(r["jump"][0, 1:4] < 0.15), "while joint 7 can follow, each 0.1 rad spin costs ~0.1 rad"
    assert r["max_jump"][0] > 0.2, "past the limit the other joints must reconfigure"
    np.testing.assert_allclose(r["q"][0, 4:, 6], chain.q_upper[6], atol=1e-6, err_msg="joint 7 stays at its limit")
    tight = solve_ik_path(chain, paths, config=IKConfig(max_jump=0.2), **kw).numpy()
    assert not tight["path_success"][0] and tight["success"][0].all()
    assert_within_limits(chain, r["q"][0], "wrist limit path")


def test_bad_input_errors(robot, chain):
    good = tcp_poses(robot, chain, random_q(chain, 2))
    kw = dict(link=robot.tool_link, offset=robot.tcp_offset)
    bad_quat = good.copy()
    bad_quat[1, 3:] *= 1.5
    with pytest.raises(InputError, match=r"targets\[1\].*unit"):
        solve_ik(chain, bad_quat, **kw)
    nan = good.copy()
    nan[0, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        solve_ik(chain, nan, **kw)
    with pytest.raises(InputError, match=r"shape \(batch, 7\)"):
        solve_ik(chain, good[:, :6], **kw)
    with pytest.raises(InputError, match=r"\(batch, samples, 7\)"):
        solve_ik_path(chain, good, **kw)
    with pytest.raises(InputError, match="unknown link"):
        solve_ik(chain, good, link="panda_nose", offset=robot.tcp_offset)
    with pytest.raises(InputError, match="seeds must have shape"):
        solve_ik(chain, good, seeds=np.zeros((3, 1, chain.dof)), **kw)
    with pytest.raises(InputError, match="offset"):
        solve_ik(chain, good, link=robot.tool_link, offset=(0.0, 0.1))
    with pytest.raises(InputError, match="IKConfig.pos_tol"):
        IKConfig(pos_tol=-1.0)
    with pytest.raises(InputError, match="seed_mode"):
        IKConfig(seed_mode="sobol")
    with pytest.raises(InputError, match="no seeds"):
        solve_ik(chain, good, config=IKConfig(seed_count=0), **kw)
    with pytest.raises(TypeError):
        solve_ik(chain, good, robot.tool_link)  # options are keyword-only


def test_warm_started_sample_equals_a_fresh_solve_from_the_previous_solution(device, robot, chain):
    """Tracking carries the previous sample's pose, Jacobian and damping over instead of recomputing them.
    With `track_damping = damping` each sample must then be bit-identical to `solve_ik` seeded with the
    previous sample's solution (the plain path); the default warm damping only changes the iterations."""
    rng = np.random.default_rng(23)
    mid = 0.5 * (chain.q_lower + chain.q_upper)
    q0 = (mid + 0.4 * (rng.random((30, chain.dof)) - 0.5) * (chain.q_upper - chain.q_lower)).astype(np.float32)
    q0[:, 3] = rng.uniform(-2.3, -1.2, 30)
    paths = straight_paths(robot, chain, q0, samples=6)
    kw = dict(link=robot.tool_link, offset=robot.tcp_offset, device=device)
    restart = IKConfig(track_damping=IKConfig().damping)
    r = solve_ik_path(chain, paths, seeds=q0, config=restart, **kw).numpy()
    assert r["success"].all()
    plain = IKConfig(seed_count=0, max_iters=restart.track_iters)
    for i in range(1, paths.shape[1]):
        f = solve_ik(chain, paths[:, i], seeds=r["q"][:, i - 1], config=plain, **kw).numpy()
        for k in ("q", "pos_err", "rot_err", "iters"):
            np.testing.assert_array_equal(r[k][:, i], f[k], err_msg=f"sample {i}: {k} of tracking vs a fresh solve")
    warm = solve_ik_path(chain, paths, seeds=q0, **kw).numpy()
    assert warm["path_success"].all() and np.all(warm["max_jump"] < 0.2)
    assert warm["iters"][:, 1:].sum() < 0.7 * r["iters"][:, 1:].sum(), "warm damping must save iterations"
    np.testing.assert_allclose(warm["q"], r["q"], atol=0.1, err_msg="both damping schedules track the same branch (up to null-space drift)")


def test_path_results_identical_across_thread_counts(device, robot, chain):
    q0 = random_q(chain, 600, seed=24)
    paths = straight_paths(robot, chain, q0, samples=5)
    kw = dict(link=robot.tool_link, offset=robot.tcp_offset, config=IKConfig(seed_count=4), stop_on_failure=True, device=device)
    a = solve_ik_path(chain, paths, **kw).numpy()
    b = solve_ik_path(chain, paths, threads=1, **kw).numpy()
    for k in ("q", "success", "pos_err", "rot_err", "iters", "jump", "path_success"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=f"{k} differs between thread counts")


def test_track_damping_is_validated():
    with pytest.raises(InputError, match="IKConfig.track_damping"):
        IKConfig(track_damping=1.0)  # above damping
    with pytest.raises(InputError, match="IKConfig.track_damping"):
        IKConfig(track_damping=0.0)


def test_problem_keys_make_results_independent_of_batch_order(device, robot, chain):
    """Seed streams are keyed by the problem key, not the row: a permuted batch gives the permuted results."""
    targets = tcp_poses(robot, chain, random_q(chain, 64, seed=21))
    keys = np.arange(1000, 1064)
    perm = np.random.default_rng(0).permutation(64)
    cfg = IKConfig(seed_count=6, max_iters=4)  # few iterations: most solves need several random seeds
    a = solve(robot, chain, targets, device, config=cfg, problem=keys)
    b = solve(robot, chain, targets[perm], device, config=cfg, problem=keys[perm])
    assert (a["seeds_tried"] > 1).sum() > 10, "the case must exercise the random seeds"
    for k in ("q", "success", "seeds_tried"):
        np.testing.assert_array_equal(b[k], a[k][perm], err_msg=k)
    c = solve(robot, chain, targets[perm], device, config=cfg)  # default keys = row index: order matters
    assert not np.array_equal(c["q"], a["q"][perm])


def test_seed_offset_gives_distinct_starts(device, robot, chain):
    """A block of generated seeds from `seed_offset` = those seeds one at a time: unsolved, it keeps the lowest-error one."""
    far = tcp_poses(robot, chain, random_q(chain, 32, seed=22))
    far[:, :3] *= 4.0  # unreachable: every seed is tried
    one = [solve(robot, chain, far, device, config=IKConfig(seed_count=1, seed_offset=k, max_iters=3)) for k in (4, 5, 6)]
    block = solve(robot, chain, far, device, config=IKConfig(seed_count=3, seed_offset=4, max_iters=3))
    cost = np.stack([r["pos_err"] ** 2 + 0.2**2 * r["rot_err"] ** 2 for r in one])
    best = np.argmin(cost, axis=0)
    np.testing.assert_array_equal(block["q"], np.stack([one[k]["q"][b] for b, k in enumerate(best)]))
    for a, b in ((0, 1), (1, 2)):
        assert np.all(np.abs(one[a]["q"] - one[b]["q"]).max(axis=1) > 1e-3), "offsets must start from distinct seeds"


def test_nearest_selection_keeps_the_converged_seed_nearest_to_the_reference(device, robot, chain):
    """NEAREST = the nearest (max-abs joint change) of the per-seed solutions, each solved on its own (loop reference)."""
    q_true = random_q(chain, 24, seed=23)
    targets = tcp_poses(robot, chain, q_true)
    ref = np.clip(q_true + 1.2, chain.q_lower, chain.q_upper)  # far from the solution: seed 0 rarely converges
    ref[:4] = q_true[:4]  # these converge from seed 0 and keep it
    cfg = dict(seed_count=8, max_iters=16)
    got = solve(robot, chain, targets, device, seeds=ref, config=IKConfig(select="nearest", **cfg), problem=np.arange(24))
    # reference: seed 0 alone, then each generated seed alone (seed_offset = k, seed_count = 1)
    alone = [solve(robot, chain, targets, device, seeds=ref, config=IKConfig(seed_count=0, max_iters=16))]
    alone += [solve(robot, chain, targets, device, config=IKConfig(seed_count=1, seed_offset=k, max_iters=16),
                    problem=np.arange(24)) for k in range(8)]
    for b in range(24):
        if alone[0]["success"][b]:
            np.testing.assert_array_equal(got["q"][b], alone[0]["q"][b])
            continue
        conv = [r["q"][b] for r in alone[1:] if r["success"][b]]
        assert got["success"][b] == bool(conv)
        if conv:
            change = [np.abs(q - ref[b]).max() for q in conv]
            np.testing.assert_allclose(got["q"][b], conv[int(np.argmin(change))], atol=1e-6)
    assert not all(alone[0]["success"][4:]), "the case must exercise the nearest search"


def test_nan_seed_is_absent(device, robot, chain):
    q = random_q(chain, 8, seed=24)
    targets = tcp_poses(robot, chain, q)
    seeds = np.stack([np.full_like(q, np.nan), q], axis=1)  # seed 0 absent, seed 1 at the solution
    r = solve(robot, chain, targets, device, seeds=seeds, config=IKConfig(seed_count=0))
    assert r["success"].all() and np.all(r["seeds_tried"] == 1) and np.all(r["iters"] == 0)
    with pytest.raises(InputError, match="all NaN"):
        solve(robot, chain, targets, device, seeds=np.where(np.arange(7) == 2, np.nan, q))
