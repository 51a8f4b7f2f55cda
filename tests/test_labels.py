"""Path-aware labels on hand-made candidates whose answers are known from the geometry."""

import numpy as np
import pytest
import warp as wp

from wgp.errors import ConfigError, InputError
from wgp.grasps import generate_grasps
from wgp.labels import FAIL_REASONS, LabelConfig, label_shard, make_label_context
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


def label(ctx, T_W_Oi, T_O_G, T_W_Of):
    T_W_Oi, T_O_G, T_W_Of = (np.atleast_2d(a) for a in (T_W_Oi, T_O_G, T_W_Of))
    n = len(T_W_Of)
    return label_shard(ctx, {"T_W_Oi": T_W_Oi, "T_O_G": T_O_G}, {"pick_row": np.arange(n), "T_W_Of": T_W_Of})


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


def test_target_out_of_reach_is_ik_infeasible(ctx, scene, grasps):
    """The same grasp, but the target is 1.6 m from the base: no IK anywhere on the place sweep."""
    top = centre_grasps(grasps, PLUS_X)[0]
    T_W_Oi = scene.object_pose(pedestal_at(scene, 0.3, -0.1), MINUS_X, 0.0)
    T_W_Of = scene.object_pose(pedestal_at(scene, 0.3, 0.1), MINUS_X, 0.0)
    T_W_Of[:2] = [1.6, 0.0]
    out = label(ctx, T_W_Oi, grasps.T_O_G[top], T_W_Of)
    assert out["y_ik"][0] == 0 and not out["ik"][0] and not out["ik_full"][0]
    assert out["col_collision"][0] and out["y_col"][0] == 0  # no configuration reaches G(f)
    assert out["place_pos_err"][0] > 0.5  # the best attempt stays far away
    assert FAIL_REASONS[out["fail_reason"][0]] == "ik" and SEGMENTS[out["fail_segment"][0]].name == "transit"
    assert out["ik_approach_i"][0] and out["ik_lift_i"][0] and not out["ik_approach_f"][0]


def test_finger_through_the_support_collides(ctx, scene, grasps):
    """Placed lying flat (on -Z), a side grasp closes across the 5.1 cm height: its lower finger is in the pedestal."""
    side = centre_grasps(grasps, PLUS_Y)
    T_W_Oi = scene.object_pose(pedestal_at(scene, 0.3, -0.1), MINUS_X, 0.0)
    T_W_Of = scene.object_pose(pedestal_at(scene, 0.3, 0.1), MINUS_Z, 0.0)
    out = label(ctx, np.repeat(T_W_Oi[None], len(side), 0), grasps.T_O_G[side], np.repeat(T_W_Of[None], len(side), 0))
    assert (out["y_col"] == 0).all()
    assert np.where(out["ik"], out["pt_collision"], out["col_collision"]).all()


def test_labels_are_deterministic_and_consistent(ctx, scene, grasps):
    rng = np.random.default_rng(3)
    n = 120
    ped = rng.integers(0, scene.pedestal_count, (2, n))
    faces = rng.integers(0, 4, (2, n))
    spins = rng.uniform(0, 2 * np.pi, (2, n))
    g = rng.integers(0, len(grasps), n)
    args = (scene.object_pose(ped[0], faces[0], spins[0]), grasps.T_O_G[g], scene.object_pose(ped[1], faces[1], spins[1]))
    out, again = label(ctx, *args), label(ctx, *args)
    for k in out:
        np.testing.assert_array_equal(out[k], again[k], err_msg=k)
    ik, pt, col = out["ik"], out["pt_collision"], out["col_collision"]
    np.testing.assert_array_equal(out["y_ik"], ik.astype(np.int8))
    np.testing.assert_array_equal(out["y_col"], (~((ik & pt) | (~ik & col))).astype(np.int8))
    segs = np.stack([out[f"ik_{s.name}"] for s in SEGMENTS], 1)
    np.testing.assert_array_equal(out["ik_full"], segs.all(1))
    assert (out["ik"] | ~out["ik_full"]).all()  # a solved full branch solves the place sweep
    np.testing.assert_array_equal(out["fail_reason"] == 0, out["fail_segment"] == -1)
    assert 0 < ik.mean() < 1 and 0 < out["y_col"].mean() < 1  # a random mix has both classes


def test_bad_inputs_and_config_are_clear_errors(ctx):
    with pytest.raises(InputError, match="needs column 'T_W_Of'"):
        label_shard(ctx, {"T_W_Oi": np.zeros((1, 7)), "T_O_G": np.zeros((1, 7))}, {"pick_row": np.zeros(1, int)})
    pose = np.array([[0.3, 0, 0.2, 0, 0, 0, 1.0]])
    with pytest.raises(InputError, match="pick_row must index the 1 picks"):
        label_shard(ctx, {"T_W_Oi": pose, "T_O_G": pose}, {"pick_row": np.array([3]), "T_W_Of": pose})
    with pytest.raises(InputError, match="non-unit quaternion"):
        label_shard(ctx, {"T_W_Oi": pose, "T_O_G": pose * 2}, {"pick_row": np.array([0]), "T_W_Of": pose})
    with pytest.raises(ConfigError, match=r"labels.support_tol must be in \[0, 0.01\] m"):
        LabelConfig(support_tol=0.5)
    with pytest.raises(ConfigError, match="labels.ik_seeds must be an integer"):
        LabelConfig(ik_seeds=0)
