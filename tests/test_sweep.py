"""Sweep kernels on a hand-made 2-link chain and plain-array environments: known distances, consistency, errors."""

import numpy as np
import pytest

from warp_kernels import InputError, KinematicChain
from warp_kernels.sdf import BoxEnvironment, MeshEnvironment, ObjectGeometry
from warp_kernels.sweep import (
    HIT_NONE, HIT_OBJECT_ENV, HIT_ROBOT_ENV, HIT_ROBOT_OBJECT, HIT_SELF, OBJECT_FIXED, OBJECT_HELD, SphereModel,
    check_collisions, sweep_collisions,
)

_TOL = 1e-5


def _model(device):
    # base (fixed) -> link1 revolute about z at height 0.5 -> link2 revolute about z at x = 0.4 -> tool at x = 0.3
    chain = KinematicChain.from_arrays(
        parent=[-1, 0, 1, 2], joint_type=[0, 1, 1, 0], joint_axis=[[0, 0, 1]] * 4,
        joint_X_p=[[0, 0, 0, 0, 0, 0, 1], [0, 0, 0.5, 0, 0, 0, 1], [0.4, 0, 0, 0, 0, 0, 1], [0.3, 0, 0, 0, 0, 0, 1]],
        q_lower=[-3.2, -3.2], q_upper=[3.2, 3.2], device=device,
    )
    return SphereModel.from_arrays(
        chain, sphere_link=[0, 1, 1, 2, 2], sphere_center=[[0, 0, 0.45], [0.1, 0, 0], [0.3, 0, 0], [0.1, 0, 0], [0.35, 0, 0]],
        sphere_radius=[0.1, 0.05, 0.05, 0.04, 0.04], self_pairs=[(0, 2)], env_links=[1, 2], gripper_links=[2], tool_link=3,
    )


def test_distances_match_hand_computed_values(device):
    model = _model(device)
    env = BoxEnvironment.from_boxes([[0.3, 0.0, 0.1]], [[0.1, 0.1, 0.1]], plane_z=0.0, max_cutoff=1.0, device=device)
    # link1 sphere (0.3, 0, 0.5), r 0.05, is 0.3 above the box top: 0.25 at both samples
    q = np.zeros((1, 2, 2))
    q[0, 1] = [0.0, np.pi]  # link2 folded back: its sphere at x = 0.4 - 0.35 = 0.05 meets the base sphere at (0, 0, 0.45)
    res = sweep_collisions(model, env, q, segment=[[3, 4]])
    np.testing.assert_allclose(res.d_env[0], [0.25, 0.25], atol=_TOL)
    np.testing.assert_allclose(res.d_self[0], [np.hypot(0.5, 0.05) - 0.14, np.hypot(0.05, 0.05) - 0.14], atol=_TOL)
    assert res.first_sample[0] == 1 and res.first_segment[0] == 4 and res.first_kind[0] == HIT_SELF
    assert res.first_link[0] == 0 and res.hit_other[0, 1] == 2


def test_first_hit_sample_segment_and_link(device):
    model = _model(device)
    env = BoxEnvironment.from_boxes([[0.35, 0.0, 0.25]], [[0.05, 0.05, 0.22]], plane_z=0.0, device=device)  # top at 0.47
    q = np.zeros((2, 4, 2))
    q[0, :, 0] = [np.pi / 2, np.pi / 4, 0.0, 0.0]  # reaches the post at the third sample
    q[1, :, 0] = np.pi / 2
    res = sweep_collisions(model, env, q, segment=[[0, 0, 1, 2], [0, 0, 0, 0]])
    assert res.first_sample.tolist() == [2, -1] and res.first_segment.tolist() == [1, -1]
    assert res.first_link[0] == 1 and res.first_kind[0] == HIT_ROBOT_ENV
    np.testing.assert_allclose(res.d_env[0, 2], 0.5 - 0.47 - 0.05, atol=_TOL)
    hits = check_collisions(model, env, q.reshape(-1, 2)).numpy()
    assert np.array_equal(hits != 0, res.hit_kind.reshape(-1) != 0), "boolean check == sweep"
    mesh = MeshEnvironment.from_boxes([[0.35, 0.0, 0.25]], [[0.05, 0.05, 0.22]], plane_z=0.0, device=device)
    res_m = sweep_collisions(model, mesh, q)
    np.testing.assert_allclose(res_m.d_env, np.minimum(res.d_env, mesh.max_dist), atol=_TOL)


def test_held_object_support_tolerance_and_gripper_contact(device):
    model = _model(device)
    size = np.array([0.1, 0.08, 0.06])
    obj = ObjectGeometry.cuboid(size, device=device)
    # tool at (0.7, 0, 0.5); object hangs 0.2 below it; a box whose top is at the object bottom minus `push`
    T_G_O = [0, 0, -0.2, 0, 0, 0, 1.0]
    bottom = 0.5 - 0.2 - 0.03
    q = np.zeros((3, 1, 2))
    for i, (push, tol, kind) in enumerate([(0.0, 0.002, HIT_NONE), (0.001, 0.002, HIT_NONE), (0.004, 0.002, HIT_OBJECT_ENV)]):
        top = bottom + push
        env = BoxEnvironment.from_boxes([[0.7, 0, 0.5 * top]], [[0.2, 0.2, 0.5 * top]], plane_z=None, device=device)
        res = sweep_collisions(model, env, q[i : i + 1], object=obj, object_mode=OBJECT_HELD, T_G_O=T_G_O, object_tol=tol)
        assert res.first_kind[0] == kind, (push, res.d_object_env)
        np.testing.assert_allclose(res.d_object_env[0, 0], -push, atol=_TOL)
        mesh = MeshEnvironment.from_boxes([[0.7, 0, 0.5 * top]], [[0.2, 0.2, 0.5 * top]], plane_z=None, device=device)
        res_m = sweep_collisions(model, mesh, q[i : i + 1], object=obj, object_mode=OBJECT_HELD, T_G_O=T_G_O, object_tol=tol)
        assert res_m.first_kind[0] == kind
    # the gripper link touches the object by design, held or resting; another link touching it collides
    far = BoxEnvironment.from_boxes([[5, 5, 0.1]], [[0.1, 0.1, 0.1]], plane_z=None, device=device)
    T_on_tool = [0, 0, 0, 0, 0, 0, 1.0]
    held = sweep_collisions(model, far, q[:1], object=obj, object_mode=OBJECT_HELD, T_G_O=T_on_tool)
    at_gripper = sweep_collisions(model, far, q[:1], object=obj, object_mode=OBJECT_FIXED, T_W_O=[0.7, 0, 0.5, 0, 0, 0, 1.0])
    at_link1 = sweep_collisions(model, far, q[:1], object=obj, object_mode=OBJECT_FIXED, T_W_O=[0.25, 0, 0.5, 0, 0, 0, 1.0])
    assert held.first_kind[0] == HIT_NONE and at_gripper.first_kind[0] == HIT_NONE
    assert at_link1.first_kind[0] == HIT_ROBOT_OBJECT and at_link1.first_link[0] == 1


def test_self_collision_and_batched_equals_loop(device):
    model = _model(device)
    env = BoxEnvironment.from_boxes([[5, 5, 0.1]], [[0.1, 0.1, 0.1]], plane_z=0.0, device=device)
    rng = np.random.default_rng(0)
    q = rng.uniform(-3.1, 3.1, (64, 3, 2))
    res = sweep_collisions(model, env, q)
    for b in range(0, 64, 9):
        one = sweep_collisions(model, env, q[b : b + 1])
        np.testing.assert_allclose(one.d_self, res.d_self[b : b + 1], atol=_TOL)
        assert one.first_sample[0] == res.first_sample[b]
    folded = sweep_collisions(model, env, np.array([[[0.0, np.pi]]]))
    assert folded.first_kind[0] == HIT_SELF and folded.hit_other[0, 0] == 2


def test_bad_inputs_raise():
    model = _model("cpu")
    env = BoxEnvironment.from_boxes([[0, 0, 0]], [[0.1, 0.1, 0.1]])
    with pytest.raises(InputError, match="batch, samples"):
        sweep_collisions(model, env, np.zeros((3, 2)))
    with pytest.raises(InputError, match="finite"):
        sweep_collisions(model, env, np.full((1, 1, 2), np.nan))
    with pytest.raises(InputError, match="object_mode"):
        check_collisions(model, env, np.zeros((2, 2)), object_mode=[0, 5])
    with pytest.raises(InputError, match="non-unit"):
        check_collisions(model, env, np.zeros((2, 2)), object_mode=1, T_G_O=[0, 0, 0, 0, 0, 0, 2.0])


def test_boolean_check_equals_sweep_with_objects(device):
    """Random configurations, held and resting object: check_collisions (early exit) agrees with the sweep's hits."""
    model = _model(device)
    env = BoxEnvironment.from_boxes([[0.6, 0.0, 0.3], [-0.6, 0.0, 0.2]], [[0.1, 0.1, 0.3], [0.1, 0.1, 0.2]], plane_z=0.0, device=device)
    obj = ObjectGeometry.cuboid([0.1, 0.08, 0.06], device=device)
    rng = np.random.default_rng(1)
    n = 512
    q = rng.uniform(-3.1, 3.1, (n, 1, 2))
    mode = rng.integers(0, 3, (n, 1)).astype(np.int32)
    T_G_O = [0, 0, -0.1, 0, 0, 0, 1.0]
    T_W_O = [0.3, 0.3, 0.5, 0, 0, 0, 1.0]
    res = sweep_collisions(model, env, q, object=obj, object_mode=mode, T_G_O=T_G_O, T_W_O=T_W_O)
    hits = check_collisions(model, env, q[:, 0], object=obj, object_mode=mode[:, 0], T_G_O=T_G_O, T_W_O=T_W_O).numpy()
    assert np.array_equal(hits != 0, res.hit_kind[:, 0] != 0), "boolean check == sweep"
    assert 0 < np.mean(hits != 0) < 1, "the sample must hold free and colliding configurations"
    assert {HIT_ROBOT_ENV, HIT_OBJECT_ENV, HIT_ROBOT_OBJECT} <= set(res.hit_kind[:, 0].tolist())


def test_device_copies_are_cached(device):
    model = _model("cpu")
    env = BoxEnvironment.from_boxes([[0, 0, 0]], [[0.1, 0.1, 0.1]])
    assert model.on("cpu") is model and env.on("cpu") is env
    assert model.on(device) is model.on(device) and env.on(device) is env.on(device)
