"""wgp.template: P/G/L waypoints on hand-made cases, interpolation step bounds, exact endpoints and padding."""

import math

import numpy as np
import pytest

from wgp.errors import ConfigError, InputError
from wgp.template import (
    SEGMENTS,
    SWEEPS,
    WAYPOINTS,
    TemplateConfig,
    grasp_waypoints,
    interpolate,
    interpolate_waypoints,
    template_path,
    template_waypoints,
)
from wgp.transforms import quat_angle, quat_from_axis_angle

_TOL = 1e-12
CFG = TemplateConfig()
IDENT = np.array([0, 0, 0, 0, 0, 0, 1.0])
DOWN = np.array([1.0, 0, 0, 0])  # 180° about X: tool +Z points down
H = math.sqrt(0.5)


def assert_close(actual, expected, msg="", tol=_TOL):
    np.testing.assert_allclose(actual, expected, rtol=0, atol=tol, err_msg=msg)


def pose(p, q):
    return np.concatenate([p, q])


def rot_z(deg):
    return quat_from_axis_angle([0, 0, 1.0], math.radians(deg))


# ---------------------------------------------------------------- waypoints


def test_waypoints_top_down_identity_object():
    T_O_G = pose([0.01, 0.02, 0.03], DOWN)
    G, P, L = grasp_waypoints(IDENT, T_O_G, CFG)
    assert_close(G, T_O_G)
    assert_close(P, pose([0.01, 0.02, 0.13], DOWN))  # 0.10 m back along -Z_tool = up
    assert_close(L, pose([0.01, 0.02, 0.18], DOWN))  # 0.15 m up


def test_waypoints_side_grasp_rotated_object():
    # Object at (0.5, 0, 0.1) turned 90° about Z; tool approaches along object -X (z_tool = -X_O).
    T_W_O = pose([0.5, 0.0, 0.1], [0, 0, H, H])
    T_O_G = pose([0.05, 0.0, 0.0], [0.5, -0.5, -0.5, 0.5])  # columns x=-Y, y=+Z, z=-X
    G, P, L = grasp_waypoints(T_W_O, T_O_G, CFG)
    # World: the object's +X is world +Y, so the TCP is at (0.5, 0.05, 0.1) and z_tool = -Y.
    assert_close(G[:3], [0.5, 0.05, 0.1], tol=1e-12)
    assert_close(P[:3], [0.5, 0.15, 0.1], tol=1e-12)
    assert_close(L[:3], [0.5, 0.05, 0.25], tol=1e-12)
    assert_close(P[3:], G[3:])
    assert_close(L[3:], G[3:])


def test_waypoints_broadcast():
    T_W_O = np.tile(IDENT, (4, 1))
    T_O_G = np.tile(pose([0, 0, 0], DOWN), (3, 1, 1))
    G, P, L = grasp_waypoints(T_W_O, T_O_G, CFG)
    assert G.shape == P.shape == L.shape == (3, 4, 7)


def test_template_sequence_and_sweeps():
    assert WAYPOINTS == ("P_i", "G_i", "L_i", "L_f", "P_f", "G_f")
    assert [(s.start, s.end) for s in SEGMENTS] == [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5)]
    T_W_Oi, T_W_Of = IDENT, pose([0.3, -0.2, 0.0], rot_z(90))
    T_O_G = pose([0, 0, 0.02], DOWN)
    Gi, Pi, Li = grasp_waypoints(T_W_Oi, T_O_G, CFG)
    Gf, Pf, Lf = grasp_waypoints(T_W_Of, T_O_G, CFG)
    assert_close(template_waypoints(T_W_Oi, T_W_Of, T_O_G, CFG), [Pi, Gi, Li, Lf, Pf, Gf])
    assert_close(template_waypoints(T_W_Oi, T_W_Of, T_O_G, CFG, "collision"), [Li, Lf, Pf, Gf])
    assert_close(template_waypoints(None, T_W_Of, T_O_G, CFG, "place"), [Pf, Gf])
    assert_close(template_waypoints(T_W_Oi, None, T_O_G, CFG, "pick"), [Pi, Gi, Li])
    assert_close(template_waypoints(None, T_W_Of, T_O_G, CFG, "descend"), [Lf, Pf, Gf])
    with pytest.raises(InputError, match="T_W_Oi"):
        template_waypoints(None, T_W_Of, T_O_G, CFG, "collision")
    with pytest.raises(InputError, match="sweep"):
        template_waypoints(T_W_Oi, T_W_Of, T_O_G, CFG, "nope")
    assert set(SWEEPS) == {"full", "pick", "collision", "place", "descend"}


# ---------------------------------------------------------------- interpolation


def test_counts_hand_made():
    A = np.tile(IDENT, (5, 1))
    B = np.array(
        [
            pose([0.055, 0, 0], [0, 0, 0, 1]),  # 5.5 steps of 1 cm -> 6 steps, 7 samples
            pose([0, 0, 0], rot_z(12)),  # 2.4 steps of 5° -> 3 steps, 4 samples
            IDENT,  # no motion -> 1 step, 2 samples
            pose([0.03, 0, 0], [0, 0, 0, 1]),  # exactly 3 steps, 4 samples
            pose([0, 0.02, 0], rot_z(30)),  # rotation dominates: 6 steps, 7 samples
        ]
    )
    samples, counts = interpolate(A, B, CFG)
    assert counts.tolist() == [7, 4, 2, 4, 7]
    assert samples.shape == (5, 7, 7)


def test_endpoints_exact_and_padding_repeats_end():
    rng = np.random.default_rng(0)
    A = np.concatenate([rng.uniform(-0.5, 0.5, (50, 3)), rng.normal(size=(50, 4))], axis=1)
    B = np.concatenate([rng.uniform(-0.5, 0.5, (50, 3)), rng.normal(size=(50, 4))], axis=1)
    A[:, 3:] /= np.linalg.norm(A[:, 3:], axis=1, keepdims=True)
    B[:, 3:] /= np.linalg.norm(B[:, 3:], axis=1, keepdims=True)
    samples, counts = interpolate(A, B, CFG)
    assert len(set(counts.tolist())) > 1, "the batch should mix sample counts"
    assert np.array_equal(samples[:, 0], A)
    for r in range(50):
        c = counts[r]
        assert np.array_equal(samples[r, c - 1 :], np.tile(B[r], (samples.shape[1] - c + 1, 1)))
    # Step bounds on the valid part (the padding repeats, so steps there are zero).
    dp = np.linalg.norm(np.diff(samples[..., :3], axis=1), axis=-1)
    da = quat_angle(samples[:, 1:, 3:], samples[:, :-1, 3:])
    assert dp.max() <= CFG.step_position + 1e-12
    assert da.max() <= CFG.step_angle + 1e-9
    # Fewer samples would break a bound: the count is minimal.
    dist = np.linalg.norm(B[:, :3] - A[:, :3], axis=1)
    ang = quat_angle(A[:, 3:], B[:, 3:])
    n = counts - 1
    assert np.all((n == 1) | (dist / (n - 1) > CFG.step_position) | (ang / (n - 1) > CFG.step_angle))


def test_slerp_midpoint_and_straight_line():
    A = pose([0.0, 0.0, 0.2], [0, 0, 0, 1])
    B = pose([0.02, -0.04, 0.2], rot_z(40))  # 8 steps of 5°
    samples, counts = interpolate(A, B, CFG)
    assert counts == 9
    assert_close(samples[4, :3], [0.01, -0.02, 0.2], tol=1e-12)
    assert quat_angle(samples[4, 3:], rot_z(20)) < 1e-7
    for k in range(9):
        assert quat_angle(samples[k, 3:], rot_z(5 * k)) < 1e-7


def test_slerp_takes_the_short_arc():
    A = pose([0, 0, 0], [0, 0, 0, 1])
    B = pose([0, 0, 0], -rot_z(20))  # same rotation as +20°, opposite quaternion sign
    samples, counts = interpolate(A, B, CFG)
    assert counts == 5
    assert quat_angle(samples[2, 3:], rot_z(10)) < 1e-7
    assert np.array_equal(samples[-1], B)


def test_batched_equals_per_row():
    rng = np.random.default_rng(1)
    A = np.concatenate([rng.uniform(-0.3, 0.3, (6, 3)), np.tile([0, 0, 0, 1.0], (6, 1))], axis=1)
    B = np.concatenate([rng.uniform(-0.3, 0.3, (6, 3)), rng.normal(size=(6, 4))], axis=1)
    B[:, 3:] /= np.linalg.norm(B[:, 3:], axis=1, keepdims=True)
    samples, counts = interpolate(A, B, CFG)
    for r in range(6):
        s1, c1 = interpolate(A[r], B[r], CFG)
        assert c1 == counts[r]
        assert_close(samples[r, :c1], s1, tol=1e-12)


def test_leading_shape():
    A = np.tile(IDENT, (2, 3, 1))
    B = np.tile(pose([0.05, 0, 0], [0, 0, 0, 1]), (2, 3, 1))
    samples, counts = interpolate(A, B, CFG)
    assert samples.shape == (2, 3, 6, 7) and counts.shape == (2, 3)


def test_template_path_full():
    T_W_Oi = pose([0.3, 0.3, 0.1255], [0, 0, 0, 1])
    T_W_Of = pose([0.5, -0.3, 0.1255], rot_z(90))
    T_O_G = pose([0, 0, 0.0075], DOWN)
    path = template_path(T_W_Oi, T_W_Of, T_O_G, CFG)
    W = template_waypoints(T_W_Oi, T_W_Of, T_O_G, CFG)
    # Per segment: approach 0.10 m -> 10, lift 0.15 m -> 15, transit √(0.2²+0.6²)=0.632 m -> 64,
    # (the 90° turn, 18 steps of 5°, is inside it), descend 0.05 m -> 5, approach 10.
    seg_steps = [10, 15, 64, 5, 10]
    assert int(path.counts) == sum(seg_steps) + 1
    starts = np.cumsum([0] + seg_steps)
    for k in range(6):
        assert np.array_equal(path.samples[starts[k]], W[k]), f"waypoint {WAYPOINTS[k]} not exact"
    assert path.segment.tolist() == sum(([k] * n for k, n in enumerate(seg_steps)), []) + [4]
    col = template_path(T_W_Oi, T_W_Of, T_O_G, CFG, "collision")
    assert int(col.counts) == 64 + 5 + 10 + 1
    assert set(col.segment.tolist()) == {2, 3, 4}
    assert_close(col.samples, path.samples[starts[2] :])


def test_interpolate_waypoints_needs_two():
    with pytest.raises(InputError, match="K >= 2"):
        interpolate_waypoints(np.tile(IDENT, (3, 1, 1)), CFG)
    with pytest.raises(InputError, match=r"must have unit quaternions .*, got norm 2\.000000"):
        interpolate(IDENT, pose([0, 0, 0], [0, 0, 0, 2.0]), CFG)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"approach_distance": -0.1}, "approach_distance"),
        ({"lift_height": math.nan}, "lift_height"),
        ({"step_position": 0.0}, "step_position"),
        ({"step_angle": 4.0}, "step_angle"),
        ({"step_angle": "x"}, "step_angle"),
    ],
)
def test_bad_config_raises(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        TemplateConfig(**kwargs)
