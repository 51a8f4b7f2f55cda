"""wgp.scene: corner order, pedestal grid, stable object poses, config validation, and the scene picture example."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from wgp.errors import ConfigError, InputError
from wgp.scene import CORNER_NAMES, FACE_NORMALS, FACES, SceneConfig, build_scene, cuboid_corners, support_quat
from wgp.transforms import pose_to_matrix, quat_from_axis_angle, quat_mul, quat_rotate

_TOL = 1e-12
SIZE = np.array([0.143, 0.0915, 0.051])


def assert_close(actual, expected, msg="", tol=_TOL):
    np.testing.assert_allclose(actual, expected, rtol=0, atol=tol, err_msg=msg)


# ---------------------------------------------------------------- corners


def test_face_constants():
    assert FACES == ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
    assert_close(FACE_NORMALS, [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])


def test_corners_identity_hand_made():
    hx, hy, hz = SIZE / 2
    # Box letters: a b c d around the bottom (-Z) face, e f g h above them.
    expected = {
        "a": (-hx, -hy, -hz), "b": (hx, -hy, -hz), "c": (hx, hy, -hz), "d": (-hx, hy, -hz),
        "e": (-hx, -hy, hz), "f": (hx, -hy, hz), "g": (hx, hy, hz), "h": (-hx, hy, hz),
    }
    c = cuboid_corners(SIZE, [0, 0, 0, 0, 0, 0, 1])
    assert CORNER_NAMES == ("e", "a", "d", "h", "f", "b", "c", "g")
    assert c.shape == (8, 3)
    for name, corner in zip(CORNER_NAMES, c):
        assert_close(corner, expected[name], f"corner {name}")


def test_corner_faces_and_clockwise():
    c = cuboid_corners(SIZE, [0, 0, 0, 0, 0, 0, 1])
    assert np.all(c[:4, 0] < 0), "the first four corners must be the -X face [e, a, d, h]"
    assert np.all(c[4:, 0] > 0), "the last four corners must be the +X face [f, b, c, g]"
    # Seen along +X with z up, +Y points left: screen coordinates (-y, z). Clockwise = negative area.
    for face, quad in (("-X", c[:4]), ("+X", c[4:])):
        u, v = -quad[:, 1], quad[:, 2]
        area = 0.5 * np.sum(u * np.roll(v, -1) - np.roll(u, -1) * v)
        assert area < 0, f"{face} face corners are not clockwise seen along +X"
    # Matching corners of the two faces differ only in x (e-f, a-b, d-c, h-g are X edges).
    assert_close(c[4:, 1:], c[:4, 1:])


def test_corners_follow_pose():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    T = np.concatenate([rng.normal(size=(5, 3)), q], axis=1)
    scene = build_scene()
    local = cuboid_corners(SIZE, [0, 0, 0, 0, 0, 0, 1])
    M = pose_to_matrix(T)
    expected = np.einsum("bij,kj->bki", M[:, :3, :3], local) + M[:, None, :3, 3]
    assert scene.corners(T).shape == (5, 8, 3)
    assert_close(scene.corners(T), expected, tol=1e-12)


# ---------------------------------------------------------------- pedestal grid


def test_default_grid_drops_the_four_cells_at_the_base():
    scene = build_scene()
    # 1.0 m x 1.2 m span / 0.2 m cells = 5 x 6; the base at (0, 0) is the corner of four cells.
    assert scene.grid_shape == (5, 6)
    assert scene.pedestal_count == 26
    all_cells = {(i, j) for i in range(5) for j in range(6)}
    kept = {tuple(c) for c in scene.pedestal_cells.tolist()}
    assert all_cells - kept == {(0, 2), (0, 3), (1, 2), (1, 3)}
    # Cell (0, 0) is x in [-0.2, 0], y in [-0.6, -0.4]: centre (-0.1, -0.5), top at 0.1 m.
    i = scene.pedestal_cells.tolist().index([0, 0])
    assert_close(scene.pedestal_centers[i], [-0.1, -0.5, 0.1])
    assert_close(scene.grid_origin, [-0.2, -0.6])


def test_base_on_the_top_edge_leaves_no_pedestal_behind_it():
    # The paper's layout: x in [0, 0.8] / 0.2 m = 4 cells, y in [-0.6, 0.6] / 0.2 m = 6 cells. The
    # base footprint x in [-0.16, 0.08], y in [-0.1, 0.1] overlaps only cells (0, 2) (x in [0, 0.2],
    # y in [-0.2, 0]) and (0, 3) (y in [0, 0.2]): 24 - 2 = 22 pedestals, centres x in {0.1, ..., 0.7}.
    scene = build_scene(SceneConfig(workspace_x=(0.0, 0.8)))
    assert scene.grid_shape == (4, 6)
    assert scene.pedestal_count == 22
    kept = {tuple(c) for c in scene.pedestal_cells.tolist()}
    assert {(i, j) for i in range(4) for j in range(6)} - kept == {(0, 2), (0, 3)}
    assert_close(np.unique(np.round(scene.pedestal_centers[:, 0], 9)), [0.1, 0.3, 0.5, 0.7], tol=1e-9)
    assert_close(scene.grid_origin, [0.0, -0.6])


def test_grid_is_zero_gap_and_largest():
    scene = build_scene()
    c = scene.pedestal_centers
    # Centres on the 0.2 m lattice whose cells tile [-0.2, 0.8] x [-0.6, 0.6] exactly.
    assert_close(np.sort(np.unique(np.round(c[:, 0], 9))), [-0.1, 0.1, 0.3, 0.5, 0.7], tol=1e-9)
    assert_close(np.sort(np.unique(np.round(c[:, 1], 9))), [-0.5, -0.3, -0.1, 0.1, 0.3, 0.5], tol=1e-9)
    assert_close(scene.pedestal_half_extents, np.tile([0.1, 0.1, 0.05], (26, 1)))
    assert_close(scene.pedestal_box_centers[:, 2], 0.05)
    assert_close(scene.pedestal_box_centers[:, :2], c[:, :2])


def test_grid_custom_span_centred_and_wide_base():
    # 1.05 m span / 0.2 m -> 5 cells centred: edges start at 0.225 - 0.5 = -0.275.
    # y: 1.0 m / 0.25 m -> 4 cells; a base 0.6 m wide overlaps all 4 y cells of x cells 0 and 1.
    cfg = SceneConfig(workspace_x=(-0.3, 0.75), workspace_y=(-0.5, 0.5), pedestal_size=(0.2, 0.25),
                      base_footprint=(-0.16, 0.08, -0.3, 0.3))
    scene = build_scene(cfg)
    assert scene.grid_shape == (5, 4)
    assert_close(scene.grid_origin, [-0.275, -0.5], tol=1e-12)
    assert scene.pedestal_count == 20 - 8
    assert set(scene.pedestal_cells[:, 0].tolist()) == {2, 3, 4}
    assert_close(np.unique(np.round(scene.pedestal_centers[:, 0], 9)), [0.225, 0.425, 0.625], tol=1e-9)


def test_touching_the_base_footprint_edge_is_not_overlap():
    # A footprint exactly covering the 4 cells at the origin touches 8 more cells only along edges.
    scene = build_scene(SceneConfig(base_footprint=(-0.2, 0.2, -0.2, 0.2)))
    assert scene.pedestal_count == 26


def test_table_and_environment_boxes():
    scene = build_scene()
    assert scene.ground_z == 0.0
    assert_close(scene.table_center + scene.table_half_extents, [0.8, 0.6, 0.0])
    assert_close(scene.table_center - scene.table_half_extents, [-0.2, -0.6, -0.05])
    c, h = scene.environment_boxes()
    assert c.shape == h.shape == (27, 3)
    assert_close(c[-1], scene.table_center)
    c, h = scene.environment_boxes(include_table=False)
    assert c.shape == (26, 3)
    with pytest.raises(ValueError):
        scene.pedestal_centers[0, 0] = 1.0  # read-only


# ---------------------------------------------------------------- stable poses


@pytest.mark.parametrize("face", range(6))
def test_object_pose_rests_on_the_pedestal(face):
    scene = build_scene()
    spins = np.linspace(0, 2 * np.pi, 7, endpoint=False)
    ped = np.array([0, 5, 25, 11, 3, 17, 8])
    T = scene.object_pose(ped, face, spins)
    assert T.shape == (7, 7)
    corners = scene.corners(T)
    assert_close(corners[..., 2].min(axis=-1), 0.1, "lowest corner must touch the pedestal top")
    # The whole support face touches: its 4 corners are at the pedestal top.
    k, sign = face // 2, 1 if face % 2 == 0 else -1
    local = cuboid_corners(SIZE, [0, 0, 0, 0, 0, 0, 1])
    on_face = np.sign(local[:, k]) == sign
    assert_close(corners[:, on_face, 2], 0.1)
    # The support normal points down; x, y equal the pedestal centre's.
    assert_close(quat_rotate(T[:, 3:], FACE_NORMALS[face]), np.tile([0, 0, -1.0], (7, 1)))
    assert_close(T[:, :2], scene.pedestal_centers[ped, :2])
    assert_close(T[:, 2], 0.1 + SIZE[k] / 2)


def test_spin_is_about_world_z():
    scene = build_scene()
    for face in range(6):
        q0 = scene.object_pose(4, face, 0.0)[3:]
        for spin in (0.4, 2.5, 5.9):
            q = scene.object_pose(4, face, spin)[3:]
            expected = quat_mul(quat_from_axis_angle([0, 0, 1.0], spin), q0)
            assert_close(q, expected)


def test_stable_orientations_match_object_pose():
    scene = build_scene()
    spins = np.array([0.0, 1.0, 3.0])
    q = scene.stable_orientations(spins)
    assert q.shape == (6, 3, 4)
    for face in range(6):
        assert_close(q[face], scene.object_pose(0, face, spins)[:, 3:])
    assert_close(np.linalg.norm(q, axis=-1), 1.0)


def test_object_pose_bad_inputs():
    scene = build_scene()
    with pytest.raises(InputError, match="pedestal_index"):
        scene.object_pose(26, 0, 0.0)
    with pytest.raises(InputError, match="support_face"):
        support_quat(6, 0.0)
    with pytest.raises(InputError, match="support_face"):
        support_quat(1.5, 0.0)


# ---------------------------------------------------------------- config


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"workspace_x": (0.8, -0.2)}, "workspace_x"),
        ({"workspace_x": (0.05, 0.8)}, "workspace_x"),  # the base at x = 0 outside the span
        ({"workspace_y": (0.1, 0.6)}, "workspace_y"),
        ({"workspace_x": (-0.2, math.nan)}, "workspace_x"),
        ({"base_footprint": (0.1, 0.2, -0.1, 0.1)}, "base_footprint"),
        ({"base_footprint": (0.1, 0.2)}, "base_footprint"),
        ({"pedestal_size": (0.2, -0.2)}, "pedestal_size"),
        ({"pedestal_size": (1.5, 0.2)}, "pedestal_size"),
        ({"pedestal_height": 0.0}, "pedestal_height"),
        ({"table_thickness": -1.0}, "table_thickness"),
        ({"cuboid_size": (0.1, 0.1)}, "cuboid_size"),
        ({"cuboid_size": (0.1, 0.1, 0.9)}, "cuboid_size"),
    ],
)
def test_bad_config_raises(kwargs, field):
    with pytest.raises(ConfigError, match=field) as info:
        SceneConfig(**kwargs)
    assert isinstance(info.value, ValueError)


def test_config_is_frozen_and_normalised():
    cfg = SceneConfig(pedestal_size=[0.2, 0.2])
    assert cfg.pedestal_size == (0.2, 0.2)
    with pytest.raises(AttributeError):
        cfg.pedestal_height = 0.2


# ---------------------------------------------------------------- example


def test_plot_scene_example(tmp_path):
    path = Path(__file__).resolve().parents[1] / "examples" / "plot_scene.py"
    spec = importlib.util.spec_from_file_location("plot_scene", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    written = module.main(["--test", "--out", str(tmp_path)])
    assert written and all(p.is_file() and p.stat().st_size > 10_000 for p in written)


def test_object_pose_broadcasts_its_arguments():
    scene = build_scene()
    faces, spins = np.array([0, 3, 5]), np.array([0.0, 0.4, 2.0])
    grid = scene.object_pose(np.arange(4)[:, None], faces[None, :], spins[None, :])
    assert grid.shape == (4, 3, 7)
    for p in range(4):
        np.testing.assert_array_equal(grid[p], scene.object_pose(np.full(3, p), faces, spins))
