"""wgp.grasps: Algorithm 1 face frames, lattice counts, the opening filter, tool frames and stable ids."""

import math

import numpy as np
import pytest

from wgp.errors import ConfigError, InputError
from wgp.grasps import GraspConfig, face_frames, generate_grasps, tool_rotations
from wgp.scene import FACE_NORMALS
from wgp.transforms import pose_inv, pose_mul, quat_to_matrix

_TOL = 1e-12
SIZE = np.array([0.143, 0.0915, 0.051])
HALF = SIZE / 2
EX, EY, EZ = np.eye(3)


def assert_close(actual, expected, msg="", tol=_TOL):
    np.testing.assert_allclose(actual, expected, rtol=0, atol=tol, err_msg=msg)


def test_face_frames_hand_made():
    L, S, n = face_frames(SIZE)
    # ±X: in-plane Y (9.15 cm) and Z (5.1 cm); ±Y: X (14.3) and Z; ±Z: X and Y (9.15).
    assert_close(L, [EY, EY, EX, EX, EX, EX])
    assert_close(S, [EZ, EZ, EZ, EZ, EY, EY])
    assert_close(n, FACE_NORMALS)


def test_default_counts_and_z_faces_drop():
    g = generate_grasps()
    # U = V = {0.25, 0.5, 0.75}, R = rolls {0, π} × tilts {0}: 3·3·2 = 18 per surviving face.
    assert np.bincount(g.face, minlength=6).tolist() == [18, 18, 18, 18, 0, 0]
    assert len(g) == 72


def test_custom_lattice_counts():
    cfg = GraspConfig(u_fracs=(0.3, 0.7), v_fracs=(0.5,), rolls=(0.0, 1.0, 2.0), tilts=(-0.1, 0.1))
    g = generate_grasps(cfg, SIZE)
    assert np.bincount(g.face, minlength=6).tolist() == [12, 12, 12, 12, 0, 0]
    assert len(tool_rotations(cfg)) == 6


def test_closing_width():
    g = generate_grasps()
    assert_close(g.closing_width, 0.051)
    assert np.all(g.closing_width < 0.08)
    # A wider gripper keeps the ±Z faces, which close across the 9.15 cm Y edge.
    wide = generate_grasps(GraspConfig(max_opening=0.1, v_fracs=(0.5,)), SIZE)
    assert np.bincount(wide.face, minlength=6).tolist() == [6] * 6
    assert_close(wide.closing_width[wide.face >= 4], 0.0915)


def test_off_centre_v_must_fit_the_open_jaw():
    # v = 0 puts the TCP on the edge: far side 5.1 cm away > 4 cm half opening -> dropped.
    g = generate_grasps(GraspConfig(v_fracs=(0.0, 0.5, 1.0)), SIZE)
    assert set(g.v_frac.tolist()) == {0.5}
    # v = 0.25: 2.55 + 1.275 cm + 0.1 cm clearance = 3.925 cm <= 4 cm kept; 0.2 cm clearance drops it.
    assert set(generate_grasps(GraspConfig(clearance=0.002), SIZE).v_frac.tolist()) == {0.5}


def test_hand_made_grasp_on_plus_x():
    g = generate_grasps()
    row = np.flatnonzero((g.face == 0) & (g.u_frac == 0.25) & (g.v_frac == 0.75) & (g.roll == 0.0))
    assert len(row) == 1
    T = g.T_O_G[row[0]]
    # u along L = +Y: (0.25 - 0.5)·0.0915; v along S = +Z: (0.75 - 0.5)·0.051; TCP 18 mm inside +X.
    assert_close(T[:3], [0.0715 - 0.018, -0.022875, 0.01275], tol=1e-12)
    # z_tool = -X (approach), y_tool = +Z (closing), x_tool = y × z = -Y.
    assert_close(quat_to_matrix(T[3:]), [[0, 0, -1], [-1, 0, 0], [0, 1, 0]], tol=1e-12)
    assert_close(g.contact[row[0]], [0.0715, -0.022875, 0.01275])
    assert_close(g.meta[row[0]], [0.25, 0.75, 1, 0, 0, 0, 0, 0])


def test_tool_frames():
    g = generate_grasps(GraspConfig(tilts=(-0.2, 0.0, 0.2)), SIZE)
    R = quat_to_matrix(g.T_O_G[:, 3:])
    assert_close(np.einsum("gji,gjk->gik", R, R), np.tile(np.eye(3), (len(g), 1, 1)), tol=1e-12)
    assert_close(np.linalg.det(R), 1.0, tol=1e-12)
    y, z = R[..., 1], R[..., 2]
    n = FACE_NORMALS[g.face]
    # Closing axis ∥ object Z for every survivor, approach into the object, tilted by `tilt` from -n.
    assert_close(np.abs(y @ EZ), 1.0)
    assert_close(np.sum(z * -n, axis=1), np.cos(g.tilt), tol=1e-12)
    flat = g.tilt == 0.0
    assert_close(z[flat], -n[flat])
    # TCP inside the box, grasp_depth behind the contact point on the face.
    p = g.T_O_G[:, :3]
    assert np.all(np.abs(p) < HALF + 1e-12)
    assert_close(np.sum(p * n, axis=1), HALF[g.face // 2] - 0.018)
    assert_close(p + 0.018 * n, g.contact)
    assert_close(np.abs(np.sum(g.contact * n, axis=1)), HALF[g.face // 2])


def test_roll_pi_flips_closing_keeps_approach():
    g = generate_grasps()
    R = quat_to_matrix(g.T_O_G[:, 3:])
    r0, r1 = np.flatnonzero(g.roll == 0.0), np.flatnonzero(g.roll == math.pi)
    assert len(r0) == len(r1) == 36
    assert_close(g.grasp_id[r1] - g.grasp_id[r0], 1)  # paired rows: same face/u/v
    assert_close(R[r1, :, 2], R[r0, :, 2], tol=1e-12)
    assert_close(R[r1, :, :2], -R[r0, :, :2], tol=1e-12)
    assert_close(g.T_O_G[r1, :3], g.T_O_G[r0, :3])


def test_hand_pose_is_tcp_offset_behind():
    g = generate_grasps()
    T_H_G = pose_mul(pose_inv(g.T_O_H), g.T_O_G)
    assert_close(T_H_G, np.tile([0, 0, 0.1034, 0, 0, 0, 1.0], (len(g), 1)), tol=1e-12)


def test_meta_matches_fields():
    g = generate_grasps()
    assert g.meta.shape == (72, 8)
    assert_close(g.meta[:, 0], g.u_frac)
    assert_close(g.meta[:, 1], g.v_frac)
    assert_close(g.meta[:, 2:], np.eye(6)[g.face])


def test_grasp_ids_stable_and_unique():
    a, b = generate_grasps(), generate_grasps(GraspConfig())
    assert np.array_equal(a.grasp_id, b.grasp_id) and np.array_equal(a.T_O_G, b.T_O_G)
    assert len(np.unique(a.grasp_id)) == len(a)
    assert np.all(np.diff(a.grasp_id) > 0)
    iu = np.searchsorted([0.25, 0.5, 0.75], a.u_frac)
    iv = np.searchsorted([0.25, 0.5, 0.75], a.v_frac)
    assert np.array_equal(a.grasp_id, ((a.face * 3 + iu) * 3 + iv) * 2 + a.rotation_index)
    # Ids do not depend on which faces survive the filter.
    wide = generate_grasps(GraspConfig(max_opening=0.1))
    keep = wide.face < 4
    assert np.array_equal(wide.grasp_id[keep], a.grasp_id)


def test_take_and_index_of():
    g = generate_grasps()
    sub = g.take(g.face == 2)
    assert len(sub) == 18 and np.all(sub.face == 2)
    assert np.array_equal(g.index_of(sub.grasp_id), np.flatnonzero(g.face == 2))
    with pytest.raises(InputError, match="not in this GraspSet"):
        g.index_of([10_000])
    with pytest.raises(ValueError):
        g.T_O_G[0, 0] = 1.0  # read-only


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"u_fracs": (0.5, 0.25)}, "u_fracs"),
        ({"u_fracs": ()}, "u_fracs"),
        ({"v_fracs": (1.2,)}, "v_fracs"),
        ({"rolls": (0.0, 0.0)}, "rolls"),
        ({"tilts": (1.0,)}, "tilts"),
        ({"grasp_depth": 0.1}, "grasp_depth"),
        ({"max_opening": 0.0}, "max_opening"),
        ({"clearance": 0.04}, "clearance"),
        ({"tcp_offset": -0.1}, "tcp_offset"),
    ],
)
def test_bad_config_raises(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        GraspConfig(**kwargs)


def test_depth_past_the_object_centre_raises():
    # ±Y faces are 4.575 cm from the centre: a 4.6 cm depth would put the TCP past it.
    with pytest.raises(ConfigError, match="grasp_depth"):
        generate_grasps(GraspConfig(grasp_depth=0.046), SIZE)
    with pytest.raises(InputError, match="cuboid_size"):
        generate_grasps(GraspConfig(), (0.1, 0.1))


@pytest.mark.parametrize("size", [SIZE, np.array([0.06, 0.05, 0.12])], ids=["default", "tall"])
def test_half_turned_frames_describe_the_same_grasps(size):
    """`in_half_turned_frame`: in each of the cuboid's four frames, every grasp of Algorithm 1's lattice (with tilts, so
    that the tool rotation is not symmetric by itself) is again a grasp of the lattice, and the meta returned is that
    grasp's meta as Algorithm 1 wrote it; the gripper's pose in the world (ᵂT_O S · T_O'_G) and the cuboid's corners
    (as a set) are where they were."""
    from wgp.grasps import HALF_TURNS, in_half_turned_frame
    from wgp.scene import cuboid_corners

    cfg = GraspConfig(rolls=(0.0, math.pi), tilts=(-0.2, 0.0, 0.2), max_opening=0.2)
    g = generate_grasps(cfg, size)
    q = np.array([0.1, -0.3, 0.5, 0.8])
    T_W_O = np.tile([0.3, -0.2, 0.1, *q / np.linalg.norm(q)], (len(g), 1))
    assert len(np.unique(g.face)) == 6 and len(np.unique(g.tilt)) == 3
    for turn in range(len(HALF_TURNS)):
        S, T_O2_G, meta = in_half_turned_frame(np.full(len(g), turn), g.T_O_G, g.meta, size)
        d = np.linalg.norm(T_O2_G[:, None, :3] - g.T_O_G[None, :, :3], axis=-1) + np.minimum(
            np.linalg.norm(T_O2_G[:, None, 3:] - g.T_O_G[None, :, 3:], axis=-1),
            np.linalg.norm(T_O2_G[:, None, 3:] + g.T_O_G[None, :, 3:], axis=-1))
        match = d.argmin(axis=1)
        assert_close(d[np.arange(len(g)), match], 0.0, f"turn {turn}", tol=1e-9)
        assert_close(meta, g.meta[match], f"turn {turn}", tol=1e-7)
        assert (match == np.arange(len(g))).all() == (turn == 0)
        T_W_O2 = pose_mul(T_W_O, S)
        assert_close(pose_mul(T_W_O2, T_O2_G)[:, :3], pose_mul(T_W_O, g.T_O_G)[:, :3], tol=1e-12)
        assert_close(quat_to_matrix(pose_mul(T_W_O2, T_O2_G)[:, 3:]), quat_to_matrix(pose_mul(T_W_O, g.T_O_G)[:, 3:]), tol=1e-12)
        before, after = cuboid_corners(size, T_W_O[0]), cuboid_corners(size, T_W_O2[0])
        assert_close(np.linalg.norm(after[:, None] - before[None], axis=-1).min(axis=1), 0.0, tol=1e-12)
        assert (np.abs(after - before).max() > 0.01) == (turn > 0)
