"""Episode sets: enumeration, spins, and the basic validity checks ValidPickBasic / ValidPlaceBasic."""

import math

import numpy as np
import pytest

from wgp.episodes import EpisodeConfig, build_episodes, select_grasps, valid_pick_basic, valid_place_basic
from wgp.errors import ConfigError
from wgp.grasps import generate_grasps
from wgp.scene import build_scene
from wgp.transforms import pose_mul, quat_rotate


@pytest.fixture(scope="module")
def scene():
    return build_scene()


@pytest.fixture(scope="module")
def grasps(scene):
    return generate_grasps(None, scene.cuboid_size)


def test_enumeration_is_position_orientation_grasp(scene, grasps):
    cfg = EpisodeConfig(pedestals=(3, 10), support_faces=(0, 1, 2, 3, 4, 5), spin_count=3, max_grasps=5)
    e = build_episodes(scene, grasps, cfg, seed=0, role="pick")
    P, O, G = 2, 6 * 3, 5
    assert len(e) == P * O * G
    k = np.arange(len(e))
    np.testing.assert_array_equal(e.pedestal, np.array([3, 10])[k // (O * G)])
    np.testing.assert_array_equal(e.orientation, (k // G) % O)
    np.testing.assert_array_equal(e.grasp, select_grasps(grasps, cfg)[k % G])
    np.testing.assert_array_equal(e.grasp_id, grasps.grasp_id[e.grasp])
    np.testing.assert_allclose(e.T_W_O, scene.object_pose(e.pedestal.astype(np.int64), e.support_face.astype(np.int64), e.spin))
    np.testing.assert_allclose(e.T_W_O[:, :2], scene.pedestal_centers[e.pedestal, :2])


def test_grid_spins_and_seeded_random_spins(scene, grasps):
    grid = build_episodes(scene, grasps, EpisodeConfig(spin_count=4, spin_offset=0.1), seed=0, role="pick")
    np.testing.assert_allclose(grid.orientation_spin[:4], 0.1 + np.arange(4) * math.pi / 2)
    place = build_episodes(scene, grasps, EpisodeConfig(spin_count=4, spin_offset=0.1), seed=0, role="place")
    np.testing.assert_array_equal(grid.T_W_O, place.T_W_O)  # grid: pick and place sets coincide

    cfg = EpisodeConfig(spin_count=3, spin_mode="random")
    a = build_episodes(scene, grasps, cfg, seed=1, role="pick")
    b = build_episodes(scene, grasps, cfg, seed=1, role="pick")
    c = build_episodes(scene, grasps, cfg, seed=2, role="pick")
    d = build_episodes(scene, grasps, cfg, seed=1, role="place")
    np.testing.assert_array_equal(a.spin, b.spin)
    assert not np.allclose(a.orientation_spin, c.orientation_spin)
    assert not np.allclose(a.orientation_spin, d.orientation_spin)
    assert np.all((a.spin >= 0) & (a.spin < 2 * math.pi))


def test_support_check_rejects_exactly_grasps_through_the_support(scene, grasps):
    e = build_episodes(scene, grasps, EpisodeConfig(), seed=0, role="pick")
    np.testing.assert_array_equal(e.valid, grasps.face[e.grasp] != e.support_face)
    T_W_G = pose_mul(e.T_W_O, grasps.T_O_G[e.grasp])
    approach_z = quat_rotate(T_W_G[:, 3:], np.array([0.0, 0.0, 1.0]))[:, 2]
    assert np.all(approach_z[e.valid] < math.cos(math.pi / 4))
    np.testing.assert_allclose(approach_z[~e.valid], 1.0, atol=1e-9)  # approach straight up through the pedestal
    assert 0 < e.valid.sum() < len(e)


def test_jaw_check(scene, grasps):
    T = np.tile(scene.object_pose(0, 5, 0.0), (len(grasps), 1))  # resting on -Z: no grasp goes through the support
    w = grasps.closing_width
    ok = valid_pick_basic(T, grasps.T_O_G, w, EpisodeConfig(width_margin=0.0))
    assert ok.all()
    tight = EpisodeConfig(max_opening=float(w.max()) + 0.001, width_margin=0.002)
    assert not valid_place_basic(T, grasps.T_O_G, w, tight).any()
    np.testing.assert_array_equal(valid_pick_basic(T, grasps.T_O_G, w, tight), valid_place_basic(T, grasps.T_O_G, w, tight))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"spin_count": 0}, "spin_count"),
        ({"spin_mode": "spiral"}, "spin_mode"),
        ({"support_faces": ()}, "support_faces"),
        ({"support_faces": (0, 6)}, "support_faces"),
        ({"pedestals": (1, 1)}, "pedestals"),
        ({"width_margin": -0.1}, "width_margin"),
        ({"support_cone_angle": math.pi / 2}, "support_cone_angle"),
        ({"spin_offset": 7.0}, "spin_offset"),
    ],
)
def test_config_validation(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        EpisodeConfig(**kwargs)


def test_pedestal_out_of_scene(scene, grasps):
    with pytest.raises(ConfigError, match="episodes.pedestals"):
        build_episodes(scene, grasps, EpisodeConfig(pedestals=(scene.pedestal_count,)), seed=0, role="pick")
