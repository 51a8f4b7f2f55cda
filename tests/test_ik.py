"""Batched IK and path tracking (`warp_kernels.ik`), residuals checked by independent FK (pytorch-kinematics)."""

import dataclasses
import math

import numpy as np
import pytest
import torch
import warp as wp

from conftest import random_q
from warp_kernels import (
    IK_SEED_DETERMINISTIC,
    IK_SELECT_NEAREST,
    IKChainData,
    IKConditioning,
    IKConfig,
    IKPathResult,
    IKResult,
    IKSettings,
    InputError,
    eval_conditioning,
    eval_fk,
    eval_jacobian,
    ik_chain_data,
    ik_lm_solve,
    ik_multi_seed_solve,
    solve_ik,
    solve_ik_path,
    vec_q,
)
from warp_kernels._validate import value_checks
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
    with pytest.raises(InputError, match=r"^targets must have unit quaternions \[qx, qy, qz, qw\] \(norm within ±0\.001\), got norm 1\.500000 at \[1\]$"):
        solve_ik(chain, bad_quat, **kw)
    nan = good.copy()
    nan[0, 0] = np.nan
    with pytest.raises(InputError, match=r"^targets must hold finite values, got nan at \[0, 0\]$"):
        solve_ik(chain, nan, **kw)
    with pytest.raises(InputError, match=r"^targets must have shape \(batch, 7\), got \(2, 6\)$"):
        solve_ik(chain, good[:, :6], **kw)
    with pytest.raises(InputError, match=r"^paths must have shape \(batch, samples, 7\), got \(2, 7\)$"):
        solve_ik_path(chain, good, **kw)
    paths = np.repeat(good[:, None], 3, axis=1)
    paths[1, 2, 3:] *= 0.5
    with pytest.raises(InputError, match=r"^paths must have unit quaternions .*, got norm 0\.500000 at \[1, 2\]$"):
        solve_ik_path(chain, paths, **kw)
    with pytest.raises(InputError, match=r"^targets must be a transformf wp.array of shape \(batch,\), got a float32 wp.array of shape \(2, 7\)$"):
        solve_ik(chain, wp.array(good, dtype=wp.float32), **kw)
    with pytest.raises(InputError, match=r"^link must be one of panda_link0, .*, got 'panda_nose' \(unknown link\)$"):
        solve_ik(chain, good, link="panda_nose", offset=robot.tcp_offset)
    with pytest.raises(InputError, match=r"^seeds must have shape \(2, seeds, 7\) or \(2, 7\), got \(3, 1, 7\)$"):
        solve_ik(chain, good, seeds=np.zeros((3, 1, chain.dof)), **kw)
    with pytest.raises(InputError, match=r"^seeds must be a float32 wp.array of shape \(2, seeds, 7\), got a float32 wp.array of shape \(2, 1, 6\)$"):
        solve_ik(chain, good, seeds=wp.zeros((2, 1, 6), dtype=float), **kw)
    with pytest.raises(InputError, match=r"^problem must hold keys in \[0, 2\*\*31\), got values in \[-1, 0\]$"):
        solve_ik(chain, good, problem=np.array([0, -1]), **kw)
    with pytest.raises(InputError, match=r"^problem must have shape \(2,\), got \(3,\)$"):
        solve_ik(chain, good, problem=np.arange(3), **kw)
    with pytest.raises(InputError, match=r"^config must be an IKConfig or None, got dict$"):
        solve_ik(chain, good, config={"seed_count": 4}, **kw)
    with pytest.raises(InputError, match=r"^offset must be 3 finite numbers \(m\), got \[0\.0, 0\.1\]$"):
        solve_ik(chain, good, link=robot.tool_link, offset=(0.0, 0.1))
    with pytest.raises(InputError, match=r"^IKConfig.pos_tol must be a finite number in \(0, inf\] m, got -1\.0$"):
        IKConfig(pos_tol=-1.0)
    with pytest.raises(InputError, match="seed_mode"):
        IKConfig(seed_mode="sobol")
    with pytest.raises(InputError, match=r"^config.seed_count must be >= 1 when no seeds are given, got 0$"):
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
    with pytest.raises(InputError, match=r"^IKConfig.track_damping must be in \[damping_min, damping\] = \[1e-07, 0\.1\], got 1\.0$"):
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
    with pytest.raises(InputError, match=r"^seeds must be finite, or all NaN for an absent seed, got an inf or a partly NaN seed$"):
        solve(robot, chain, targets, device, seeds=np.where(np.arange(7) == 2, np.nan, q))


# ------------------------------------------------------------------------------ the library API of the IK


def assert_path_summary(r, chain, max_jump):
    """The kernel's per-path reductions against numpy over its per-sample outputs."""
    np.testing.assert_array_equal(r["max_jump"], r["jump"].max(axis=1), err_msg="max_jump vs the largest jump")
    within = np.all((r["q"] >= chain.q_lower) & (r["q"] <= chain.q_upper), axis=(1, 2))
    np.testing.assert_array_equal(r["within_limits"], within, err_msg="within_limits vs the limits")
    ok = r["success"].all(axis=1) & (r["max_jump"] <= np.float32(max_jump)) & within
    np.testing.assert_array_equal(r["path_success"], ok, err_msg="path_success vs its definition")


def test_path_summary_is_computed_on_the_device(device, robot, chain):
    """max_jump, within_limits and path_success are wp.arrays filled by the kernel, with and without stop_on_failure."""
    qa = random_q(chain, 40, seed=25)
    qb = qa.copy()
    qb[::2, 0] = np.where(qa[::2, 0] > 0, qa[::2, 0] - 1.5, qa[::2, 0] + 1.5)  # every other path jumps about the base
    pa, pb = tcp_poses(robot, chain, qa), tcp_poses(robot, chain, qb)
    paths = np.concatenate([np.repeat(pa[:, None], 3, axis=1), np.repeat(pb[:, None], 3, axis=1)], axis=1)
    for stop in (False, True):
        res = solve_ik_path(chain, paths, link=robot.tool_link, offset=robot.tcp_offset, seeds=qa, stop_on_failure=stop,
                            device=device)
        for name in ("max_jump", "within_limits", "path_success"):
            assert isinstance(getattr(res, name), wp.array) and getattr(res, name).device == wp.get_device(device)
        r = res.numpy()
        assert_path_summary(r, chain, IKConfig().max_jump)
        assert r["path_success"][1::2].mean() > 0.9 and not r["path_success"][::2].any(), "the case must have both outcomes"


def test_config_is_frozen_and_replace_revalidates():
    cfg = IKConfig(seed_count=4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed_count = 8
    assert dataclasses.replace(cfg, seed_offset=8).seed_offset == 8 and cfg.seed_offset == 0
    with pytest.raises(InputError, match=r"^IKConfig.max_iters must be an integer >= 1, got 0$"):
        dataclasses.replace(cfg, max_iters=0)
    with pytest.raises(InputError, match=r"^IKConfig.seed_mode must be one of random, deterministic, got 'sobol'$"):
        IKConfig(seed_mode="sobol")
    with pytest.raises(InputError, match=r"^IKConfig.damping_down must be a number in \(0, 1\), got 1.0$"):
        IKConfig(damping_down=1.0)
    with pytest.raises(InputError, match=r"^IKConfig.rng_seed must be an integer in \[0, 2147483647\], got 2147483648$"):
        IKConfig(rng_seed=2**31)
    with pytest.raises(InputError, match=r"^IKConfig.active_set must be True or False, got 1$"):
        IKConfig(active_set=1)
    assert IKConfig(select="nearest").select.value == "nearest"


def test_settings_hold_every_config_field():
    """`IKConfig.settings()` fills the kernel struct, one field per config field with the same name."""
    assert list(IKSettings.vars) == [f.name for f in dataclasses.fields(IKConfig)]
    cfg = IKConfig(pos_tol=2e-3, max_iters=7, seed_count=3, seed_offset=5, select="nearest", seed_mode="deterministic",
                   rng_seed=9, max_jump=0.3, track_iters=11, active_set=False, seed_spread=0.5)
    s = cfg.settings()
    for f in dataclasses.fields(IKConfig):
        v = getattr(cfg, f.name)
        if f.name == "select":
            assert s.select == IK_SELECT_NEAREST
        elif f.name == "seed_mode":
            assert s.seed_mode == IK_SEED_DETERMINISTIC
        elif isinstance(v, float):
            assert getattr(s, f.name) == pytest.approx(v, rel=1e-7), f.name
        else:
            assert getattr(s, f.name) == v, f.name


@wp.kernel(enable_backward=False)
def user_multi_seed_kernel(
    ik: IKChainData,
    s: IKSettings,
    given: int,
    targets_in: wp.array[wp.transform],  # (batch,)
    seeds_in: wp.array3d[float],  # (batch, given, dof)
    problem_in: wp.array[wp.int32],  # (batch,)
    # outputs
    q_out: wp.array2d[float],  # (batch, dof)
    success_out: wp.array[wp.bool],  # (batch,)
    pos_err_out: wp.array[float],  # (batch,)
    iters_out: wp.array[wp.int32],  # (batch,)
):
    b = wp.tid()
    X = targets_in[b]
    q, ok, pe, re, it, tried = ik_multi_seed_solve(
        ik, s, wp.transform_get_translation(X), wp.normalize(wp.transform_get_rotation(X)), seeds_in, given, b, problem_in[b])
    for j in range(ik.dof):
        q_out[b, j] = q[j]
    success_out[b] = ok
    pos_err_out[b] = pe
    iters_out[b] = it


@wp.kernel(enable_backward=False)
def user_lm_kernel(
    ik: IKChainData,
    s: IKSettings,
    targets_in: wp.array[wp.transform],  # (batch,)
    q_init_in: wp.array2d[float],  # (batch, dof)
    # outputs
    q_out: wp.array2d[float],  # (batch, dof)
    pos_err_out: wp.array[float],  # (batch,)
    rot_err_out: wp.array[float],  # (batch,)
    iters_out: wp.array[wp.int32],  # (batch,)
):
    b = wp.tid()
    q0 = vec_q()
    for j in range(ik.dof):
        q0[j] = q_init_in[b, j]
    X = targets_in[b]
    q, pe, re, it = ik_lm_solve(ik, s, wp.transform_get_translation(X), wp.normalize(wp.transform_get_rotation(X)), q0, s.max_iters)
    for j in range(ik.dof):
        q_out[b, j] = q[j]
    pos_err_out[b] = pe
    rot_err_out[b] = re
    iters_out[b] = it


def test_building_blocks_in_a_user_kernel_equal_solve_ik(device, robot, chain):
    """`ik_multi_seed_solve` and `ik_lm_solve` in a user's own kernel, fed by the public builders, equal `solve_ik` bit for bit."""
    n = 200
    targets = tcp_poses(robot, chain, random_q(chain, n, seed=26))
    seeds = random_q(chain, n, seed=27)
    cfg = IKConfig(max_iters=8, seed_count=5, rng_seed=5)  # a short budget: many rows go through generated seeds
    ik = ik_chain_data(chain.on(device), robot.tool_link, robot.tcp_offset)
    X = wp.array(targets.astype(np.float32), dtype=wp.transform, device=device)
    seeds3 = wp.array(seeds[:, None, :], dtype=float, device=device)
    keys = wp.array(np.arange(100, 100 + n, dtype=np.int32), dtype=wp.int32, device=device)
    q = wp.full((n, chain.dof), np.nan, dtype=float, device=device)
    ok, pe, re = wp.zeros(n, dtype=wp.bool, device=device), wp.full(n, np.nan, dtype=float, device=device), wp.full(n, np.nan, dtype=float, device=device)
    it = wp.full(n, -1, dtype=wp.int32, device=device)
    wp.launch(user_multi_seed_kernel, dim=n, inputs=[ik, cfg.settings(), 1, X, seeds3, keys], outputs=[q, ok, pe, it], device=device)
    ref = solve(robot, chain, targets, device, seeds=seeds, config=cfg, problem=np.arange(100, 100 + n))
    assert (ref["seeds_tried"] > 2).sum() > 10, "the case must exercise the generated seeds"
    for name, got in (("q", q), ("success", ok), ("pos_err", pe), ("iters", it)):
        np.testing.assert_array_equal(got.numpy(), ref[name], err_msg=f"user multi-seed kernel: {name}")

    one = IKConfig(max_iters=12, seed_count=0)
    q_init = wp.array(seeds, dtype=float, device=device)
    wp.launch(user_lm_kernel, dim=n, inputs=[ik, one.settings(), X, q_init], outputs=[q, pe, re, it], device=device)
    ref = solve(robot, chain, targets, device, seeds=seeds, config=one)
    for name, got in (("q", q), ("pos_err", pe), ("rot_err", re), ("iters", it)):
        np.testing.assert_array_equal(got.numpy(), ref[name], err_msg=f"user LM kernel: {name}")


def _device_inputs(robot, chain, device, n=48, samples=4, seed=28):
    """Host and `wp.array` versions of targets, paths, seeds and keys on `device`."""
    q = random_q(chain, n, seed=seed)
    host = dict(targets=tcp_poses(robot, chain, q), paths=straight_paths(robot, chain, q, samples=samples),
                seeds=np.stack([np.full_like(q, np.nan), q], axis=1), problem=np.arange(7, 7 + n, dtype=np.int32), q=q)
    dev = dict(targets=wp.array(host["targets"].astype(np.float32), dtype=wp.transform, device=device),
               paths=wp.array(host["paths"].astype(np.float32), dtype=wp.transform, device=device),
               seeds=wp.array(host["seeds"], dtype=float, device=device),
               problem=wp.array(host["problem"], dtype=wp.int32, device=device),
               q=wp.array(q, dtype=float, device=device))
    return host, dev


def _assert_same(a: dict, b: dict, what: str):
    assert a.keys() == b.keys()
    for k in a:
        if a[k] is None:
            assert b[k] is None, f"{what}: {k}"
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"{what}: {k}")


def test_device_inputs_never_copy_to_the_host(device, robot, chain, monkeypatch):
    """With wp.array inputs (and with caller-owned outputs) no launcher calls `.numpy()`; the results equal numpy inputs'."""
    host, dev = _device_inputs(robot, chain, device)
    kw = dict(link=robot.tool_link, offset=robot.tcp_offset, device=device, config=IKConfig(seed_count=4))
    want = dict(ik=solve_ik(chain, host["targets"], seeds=host["seeds"], problem=host["problem"], conditioning=True, **kw).numpy(),
                path=solve_ik_path(chain, host["paths"], seeds=host["seeds"][:, 1], problem=host["problem"], **kw).numpy(),
                default=solve_ik_path(chain, host["paths"], **kw).numpy())
    cond_kw = {k: kw[k] for k in ("link", "offset", "device")}
    want_cond = eval_conditioning(chain, host["q"], **cond_kw).numpy()
    out = IKResult(**{k: wp.empty_like(v) for k, v in vars(solve_ik(chain, dev["targets"], conditioning=True, **kw)).items()})

    def no_host_copy(self):
        raise AssertionError("a launcher copied a device array to the host")

    monkeypatch.setattr(wp.array, "numpy", no_host_copy)
    got = dict(ik=solve_ik(chain, dev["targets"], seeds=dev["seeds"], problem=dev["problem"], conditioning=True, out=out, **kw),
               path=solve_ik_path(chain, dev["paths"], seeds=dev["seeds"][:, 1], problem=dev["problem"], **kw),
               default=solve_ik_path(chain, dev["paths"], **kw))
    cond = eval_conditioning(chain, dev["q"], **cond_kw)
    with pytest.raises(AssertionError, match="copied"), value_checks():
        solve_ik(chain, dev["targets"], **kw)  # the patch bites: opt-in value checks read their flag back
    monkeypatch.undo()
    assert got["ik"].q is out.q and got["ik"].cond is out.cond
    for name in want:
        _assert_same(got[name].numpy(), want[name], f"{name}: device vs host inputs")
    assert isinstance(cond, IKConditioning) and cond.cond.device == wp.get_device(device)
    _assert_same(cond.numpy(), want_cond, "eval_conditioning: device vs host inputs")
    np.testing.assert_array_equal(want_cond["cond"], want["ik"]["cond"], err_msg="eval_conditioning vs solve_ik conditioning")


def test_caller_owned_outputs_are_filled_and_checked(device, robot, chain):
    """Outputs pre-filled with NaN / -1 come back fully written and equal to fresh ones; wrong ones are rejected."""
    host, dev = _device_inputs(robot, chain, device, n=16, samples=3, seed=29)
    kw = dict(link=robot.tool_link, offset=robot.tcp_offset, device=device)
    fresh = solve_ik_path(chain, dev["paths"], seeds=dev["seeds"], conditioning=True, **kw)

    def prefilled(a):
        """An array like `a` whose every entry differs from `a`'s: NaN, -1 or the negated bool."""
        if a.dtype == wp.bool:
            return wp.array(~a.numpy(), dtype=wp.bool, device=a.device)
        return wp.full(a.shape, -1 if a.dtype == wp.int32 else np.nan, dtype=a.dtype, device=a.device)

    out = IKPathResult(**{k: prefilled(v) for k, v in vars(fresh).items()})
    got = solve_ik_path(chain, dev["paths"], seeds=dev["seeds"], conditioning=True, out=out, **kw)
    assert all(getattr(got, k) is getattr(out, k) for k in vars(fresh))
    _assert_same(got.numpy(), fresh.numpy(), "caller-owned path outputs vs fresh")
    partial = IKPathResult(**{**{k: None for k in vars(fresh)}, "q": prefilled(fresh.q)})  # None fields are allocated
    got = solve_ik_path(chain, dev["paths"], seeds=dev["seeds"], conditioning=True, out=partial, **kw)
    assert got.q is partial.q
    _assert_same(got.numpy(), fresh.numpy(), "partly caller-owned path outputs vs fresh")

    res = solve_ik(chain, dev["targets"], **kw)
    bad = dataclasses.replace(res, q=wp.empty((16, 6), dtype=float, device=device))
    with pytest.raises(InputError, match=rf"^out.q must be a float32 wp.array of shape \(16, 7\) on {device}, got a float32 wp.array of shape \(16, 6\) on {device}$"):
        solve_ik(chain, dev["targets"], out=bad, **kw)
    bad = dataclasses.replace(res, success=wp.empty(16, dtype=wp.int32, device=device))
    with pytest.raises(InputError, match=r"^out.success must be a bool wp.array of shape \(16,\) on .*, got an int32 wp.array of shape \(16,\) on "):
        solve_ik(chain, dev["targets"], out=bad, **kw)
    with pytest.raises(InputError, match=r"^out.pos_err must be a float32 wp.array of shape \(16,\) on .*, got ndarray$"):
        solve_ik(chain, dev["targets"], out=dataclasses.replace(res, pos_err=np.zeros(16, np.float32)), **kw)
    with pytest.raises(InputError, match=r"^out must be an IKResult or None, got IKPathResult$"):
        solve_ik(chain, dev["targets"], out=fresh, **kw)
    with pytest.raises(InputError, match=r"^out.cond must be a float32 wp.array of shape \(16,\) on .*, got a float32 wp.array of shape \(8,\)"):
        eval_conditioning(chain, dev["q"], out=IKConditioning(cond=wp.empty(8, dtype=float, device=device),
                                                              manipulability=wp.empty(16, dtype=float, device=device)), **kw)


@pytest.mark.skipif(not wp.is_cuda_available(), reason="CUDA graph capture needs a CUDA device; none is available here")
def test_solve_ik_and_path_capture_in_a_cuda_graph(robot, chain):
    """Captured once, a graph of solve_ik + solve_ik_path replays on new inputs (written into the same arrays) like direct calls."""
    device = "cuda:0"
    host, dev = _device_inputs(robot, chain, device, n=64, samples=5, seed=30)
    kw = dict(link=robot.tool_link, offset=robot.tcp_offset, device=device, config=IKConfig(seed_count=4), conditioning=True)
    args = dict(seeds=dev["seeds"], problem=dev["problem"])
    res = solve_ik(chain, dev["targets"], **args, **kw)  # first calls load the modules and build the chain data
    path = solve_ik_path(chain, dev["paths"], **args, **kw)
    with wp.ScopedCapture(device=device) as capture:
        solve_ik(chain, dev["targets"], out=res, **args, **kw)
        solve_ik_path(chain, dev["paths"], out=path, **args, **kw)
    new, _ = _device_inputs(robot, chain, "cpu", n=64, samples=5, seed=31)
    wp.copy(dev["targets"], wp.array(new["targets"].astype(np.float32), dtype=wp.transform, device=device))
    wp.copy(dev["paths"], wp.array(new["paths"].astype(np.float32), dtype=wp.transform, device=device))
    wp.capture_launch(capture.graph)
    _assert_same(res.numpy(), solve_ik(chain, new["targets"], **args, **kw).numpy(), "graph replay vs solve_ik")
    _assert_same(path.numpy(), solve_ik_path(chain, new["paths"], **args, **kw).numpy(), "graph replay vs solve_ik_path")
