"""Sweep kernels on a hand-made 2-link chain and plain-array environments: known distances, consistency, the launcher contract
(device inputs, caller-owned outputs, no host copies, one error format, CUDA graph capture)."""

import dataclasses

import numpy as np
import pytest
import warp as wp

from warp_kernels import InputError, KinematicChain, LinkHulls, value_checks
from warp_kernels.sdf import BoxEnvironment, MeshEnvironment, ObjectGeometry
from warp_kernels.spheres import SphereModel
from warp_kernels.sweep import (
    HIT_NONE, HIT_OBJECT_ENV, HIT_ROBOT_ENV, HIT_ROBOT_OBJECT, HIT_SELF, OBJECT_FIXED, OBJECT_HELD, SweepResult, check_collisions,
    sweep_collisions,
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
    res = sweep_collisions(model, env, q, segment=[[3, 4]]).numpy()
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
    res = sweep_collisions(model, env, q, segment=[[0, 0, 1, 2], [0, 0, 0, 0]]).numpy()
    assert res.first_sample.tolist() == [2, -1] and res.first_segment.tolist() == [1, -1]
    assert res.first_link[0] == 1 and res.first_kind[0] == HIT_ROBOT_ENV
    np.testing.assert_allclose(res.d_env[0, 2], 0.5 - 0.47 - 0.05, atol=_TOL)
    hits = check_collisions(model, env, q.reshape(-1, 2)).numpy()
    assert np.array_equal(hits != 0, res.hit_kind.reshape(-1) != 0), "boolean check == sweep"
    mesh = MeshEnvironment.from_boxes([[0.35, 0.0, 0.25]], [[0.05, 0.05, 0.22]], plane_z=0.0, device=device)
    res_m = sweep_collisions(model, mesh, q).numpy()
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
        res = sweep_collisions(model, env, q[i : i + 1], object=obj, object_mode=OBJECT_HELD, T_G_O=T_G_O, object_tol=tol).numpy()
        assert res.first_kind[0] == kind, (push, res.d_object_env)
        np.testing.assert_allclose(res.d_object_env[0, 0], -push, atol=_TOL)
        mesh = MeshEnvironment.from_boxes([[0.7, 0, 0.5 * top]], [[0.2, 0.2, 0.5 * top]], plane_z=None, device=device)
        res_m = sweep_collisions(model, mesh, q[i : i + 1], object=obj, object_mode=OBJECT_HELD, T_G_O=T_G_O, object_tol=tol).numpy()
        assert res_m.first_kind[0] == kind
    # the gripper link touches the object by design, held or resting; another link touching it collides
    far = BoxEnvironment.from_boxes([[5, 5, 0.1]], [[0.1, 0.1, 0.1]], plane_z=None, device=device)
    T_on_tool = [0, 0, 0, 0, 0, 0, 1.0]
    held = sweep_collisions(model, far, q[:1], object=obj, object_mode=OBJECT_HELD, T_G_O=T_on_tool).numpy()
    at_gripper = sweep_collisions(model, far, q[:1], object=obj, object_mode=OBJECT_FIXED, T_W_O=[0.7, 0, 0.5, 0, 0, 0, 1.0]).numpy()
    at_link1 = sweep_collisions(model, far, q[:1], object=obj, object_mode=OBJECT_FIXED, T_W_O=[0.25, 0, 0.5, 0, 0, 0, 1.0]).numpy()
    assert held.first_kind[0] == HIT_NONE and at_gripper.first_kind[0] == HIT_NONE
    assert at_link1.first_kind[0] == HIT_ROBOT_OBJECT and at_link1.first_link[0] == 1


def test_self_collision_and_batched_equals_loop(device):
    model = _model(device)
    env = BoxEnvironment.from_boxes([[5, 5, 0.1]], [[0.1, 0.1, 0.1]], plane_z=0.0, device=device)
    rng = np.random.default_rng(0)
    q = rng.uniform(-3.1, 3.1, (64, 3, 2))
    res = sweep_collisions(model, env, q).numpy()
    for b in range(0, 64, 9):
        one = sweep_collisions(model, env, q[b : b + 1]).numpy()
        np.testing.assert_allclose(one.d_self, res.d_self[b : b + 1], atol=_TOL)
        assert one.first_sample[0] == res.first_sample[b]
    folded = sweep_collisions(model, env, np.array([[[0.0, np.pi]]])).numpy()
    assert folded.first_kind[0] == HIT_SELF and folded.hit_other[0, 0] == 2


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
    res = sweep_collisions(model, env, q, object=obj, object_mode=mode, T_G_O=T_G_O, T_W_O=T_W_O).numpy()
    hits = check_collisions(model, env, q[:, 0], object=obj, object_mode=mode[:, 0], T_G_O=T_G_O, T_W_O=T_W_O).numpy()
    assert np.array_equal(hits != 0, res.hit_kind[:, 0] != 0), "boolean check == sweep"
    assert 0 < np.mean(hits != 0) < 1, "the sample must hold free and colliding configurations"
    assert {HIT_ROBOT_ENV, HIT_OBJECT_ENV, HIT_ROBOT_OBJECT} <= set(res.hit_kind[:, 0].tolist())


def test_device_copies_are_cached(device):
    model = _model("cpu")
    env = BoxEnvironment.from_boxes([[0, 0, 0]], [[0.1, 0.1, 0.1]])
    assert model.on("cpu") is model and env.on("cpu") is env
    assert model.on(device) is model.on(device) and env.on(device) is env.on(device)


# ------------------------------------------------------------------------------------------- launcher contract


def _scene(device):
    """The test model, a post it can hit, a cuboid, and 2 paths x 4 samples (object none / held / resting) as numpy inputs."""
    model = _model(device)
    env = BoxEnvironment.from_boxes([[0.35, 0.0, 0.25]], [[0.05, 0.05, 0.22]], plane_z=0.0, device=device)
    obj = ObjectGeometry.cuboid([0.1, 0.08, 0.06], device=device)
    q = np.zeros((2, 4, 2), np.float32)
    q[0, :, 0] = [np.pi / 2, np.pi / 4, 0.0, 0.0]
    q[1, :, 0] = np.pi / 2
    q[1, 2] = [np.pi, np.pi]  # folded away from the post: a self hit (sample 3 of this path is skipped)
    inputs = dict(
        segment=np.array([[0, 0, 1, 2], [0, 1, 1, 1]], np.int32), object_mode=np.array([[0, 1, 1, 2], [1, 1, 0, 0]], np.int32),
        T_G_O=np.array([[0, 0, -0.1, 0, 0, 0, 1.0]] * 2, np.float32), T_W_O=np.array([[0.3, 0.3, 0.5, 0, 0, 0, 1.0]] * 2, np.float32),
        object_tol=np.full((2, 4), 0.002, np.float32), sample_count=np.array([4, 3], np.int32),
    )
    return model, env, obj, q, inputs


def _on_device(a: np.ndarray, device) -> wp.array:
    """An input of `_scene` as a `wp.array`: int32 stays int32, (n, 7) poses become `wp.transform`s, the rest float32."""
    if a.dtype == np.int32:
        return wp.array(a, dtype=wp.int32, device=device)
    return wp.array(a, dtype=wp.transform if a.ndim == 2 and a.shape[1] == 7 else float, device=device)


def _check_inputs(inputs, q):
    """The sweep inputs as check_collisions inputs: every sample of the batch as one configuration."""
    n = q.shape[0] * q.shape[1]
    rows = np.repeat(np.arange(q.shape[0]), q.shape[1])
    return q.reshape(n, -1), dict(object_mode=inputs["object_mode"].reshape(-1), T_G_O=inputs["T_G_O"][rows],
                                  T_W_O=inputs["T_W_O"][rows], object_tol=inputs["object_tol"].reshape(-1))


def _assert_same(a: SweepResult, b: SweepResult):
    for f in dataclasses.fields(SweepResult):
        np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name), err_msg=f.name)


def test_device_inputs_and_caller_outputs_never_copy_to_the_host(device, no_host_copy):
    """wp.array inputs and caller-owned outputs (pre-filled with NaN / -7): no `.numpy()`, same bits as numpy inputs."""
    model, env, obj, q, inputs = _scene(device)
    ref = sweep_collisions(model, env, q, object=obj, **inputs).numpy()
    q_check, check_kw = _check_inputs(inputs, q)
    ref_hit = check_collisions(model, env, q_check, object=obj, **check_kw).numpy()
    assert {HIT_ROBOT_ENV, HIT_SELF} <= set(ref.first_kind.tolist()) | set(ref_hit.tolist()), "the case must hold hits"
    B, S = q.shape[:2]
    out = SweepResult(**{f.name: wp.full((B,) if f.name.startswith("first_") else (B, S), np.nan if f.name.startswith("d_") else -7,
                                         dtype=float if f.name.startswith("d_") else wp.int32, device=device)
                         for f in dataclasses.fields(SweepResult)})
    hit = wp.full(len(q_check), -7, dtype=wp.int32, device=device)
    body_q = wp.empty((len(q_check), model.chain.link_count), dtype=wp.transform, device=device)
    q_wp, q_check_wp = wp.array(q, dtype=float, device=device), wp.array(q_check, dtype=float, device=device)
    inputs_wp = {k: _on_device(v, device) for k, v in inputs.items()}
    check_wp = {k: _on_device(v, device) for k, v in check_kw.items()}
    with no_host_copy():
        with pytest.raises(AssertionError, match="host"):
            q_wp.numpy()  # the guard is live
        res = sweep_collisions(model, env, q_wp, object=obj, out=out, **inputs_wp)
        got_hit = check_collisions(model, env, q_check_wp, object=obj, hit=hit, body_q=body_q, **check_wp)
        defaults = sweep_collisions(model, env, q_wp), check_collisions(model, env, q_check_wp)  # device-filled defaults
    assert res is out and got_hit is hit
    _assert_same(res.numpy(), ref)
    np.testing.assert_array_equal(got_hit.numpy(), ref_hit)
    _assert_same(defaults[0].numpy(), sweep_collisions(model, env, q).numpy())
    np.testing.assert_array_equal(defaults[1].numpy(), check_collisions(model, env, q_check).numpy())


_OUT_FORMAT = r"^{name} must be an? {dtype} wp\.array of shape \({shape}\) on cpu, got {got}$"


def test_wrong_caller_outputs_are_rejected():
    model, env, obj, q, inputs = _scene("cpu")
    good = sweep_collisions(model, env, q)
    cases = [
        (dataclasses.replace(good, d_self=wp.zeros((2, 3), dtype=float)), "out.d_self", r"a float32 wp\.array of shape \(2, 3\) on cpu", "float32", "2, 4"),
        (dataclasses.replace(good, first_kind=wp.zeros(2, dtype=float)), "out.first_kind", r"a float32 wp\.array of shape \(2,\) on cpu", "int32", "2,"),
        (dataclasses.replace(good, hit_link=np.zeros((2, 4), np.int32)), "out.hit_link", "ndarray", "int32", "2, 4"),
    ]
    for out, name, got, dtype, shape in cases:
        with pytest.raises(InputError, match=_OUT_FORMAT.format(name=name, got=got, dtype=dtype, shape=shape)):
            sweep_collisions(model, env, q, out=out)
    with pytest.raises(InputError, match=r"^out must be a SweepResult of wp\.arrays or None, got dict$"):
        sweep_collisions(model, env, q, out={})
    with pytest.raises(InputError, match=_OUT_FORMAT.format(name="hit", got=r"an int32 wp\.array of shape \(3,\) on cpu", dtype="int32", shape="8,")):
        check_collisions(model, env, q.reshape(8, 2), hit=wp.zeros(3, dtype=wp.int32))
    with pytest.raises(InputError, match=_OUT_FORMAT.format(name="body_q", got=r"a transformf wp\.array of shape \(8, 3\) on cpu", dtype="transformf",
                                                            shape="8, 4")):
        check_collisions(model, env, q.reshape(8, 2), body_q=wp.zeros((8, 3), dtype=wp.transform))


_BAD_INPUTS = [  # (launcher, keyword changes, message pattern: "<name> must <what is allowed>, got <what it was>")
    ("sweep", dict(q=np.zeros((3, 2))), r"^q must have shape \(batch, samples, 2\), got \(3, 2\)$"),
    ("sweep", dict(q=np.full((1, 1, 2), np.nan)), r"^q must hold finite values, got nan at \[0, 0, 0\]$"),
    ("sweep", dict(q=wp.zeros((2, 4), dtype=float)),
     r"^q must be a float32 wp\.array of shape \(batch, samples, 2\), got a float32 wp\.array of shape \(2, 4\)$"),
    ("check", dict(q=np.zeros((2, 3))), r"^q must have shape \(batch, 2\), got \(2, 3\)$"),
    ("check", dict(object_mode=[0, 5]), r"^object_mode must hold only 0 \(none\), 1 \(held\), 2 \(fixed\), got 5 at \[1\]$"),
    ("sweep", dict(object_mode=0.5), r"^object_mode must hold only 0 \(none\), 1 \(held\), 2 \(fixed\), got dtype float64$"),
    ("check", dict(object_mode=1, T_G_O=[0, 0, 0, 0, 0, 0, 2.0]),
     r"^T_G_O must have unit quaternions \[qx, qy, qz, qw\] \(norm within ±0\.001\), got norm 2\.000000 at \[0\]$"),
    ("sweep", dict(T_W_O=np.zeros((2, 6))), r"^T_W_O must have shape \(2, 7\), got \(2, 6\)$"),
    ("sweep", dict(T_G_O=[0, np.nan, 0, 0, 0, 0, 1.0]), r"^T_G_O must hold finite values, got nan at \[0, 1\]$"),
    ("sweep", dict(object_tol=-0.001), r"^object_tol must hold values >= 0, got -0\.001 at \[0, 0\]$"),
    ("check", dict(object_tol=[0.0, np.inf]), r"^object_tol must hold finite values, got inf at \[1\]$"),
    ("sweep", dict(segment=[[0.5, 0, 0, 0]] * 2), r"^segment must hold integers, got dtype float64$"),
    ("sweep", dict(sample_count=[1, 2, 3]), r"^sample_count must have shape \(2,\), got \(3,\)$"),
    ("sweep", dict(cutoff=0.5), r"^cutoff must be a finite number in \(0, 0\.2\] m, got 0\.5$"),
    ("sweep", dict(cutoff=0.01, clearance=0.02), r"^cutoff must be a finite number in \(0\.02, 0\.2\] m, got 0\.01$"),
    ("sweep", dict(cutoff=0.1, contact_cutoff=0.15), r"^contact_cutoff must be a finite number in \(0, 0\.1\] m, got 0\.15$"),
    ("sweep", dict(cutoff=np.nan), r"^cutoff must be a finite number in \(0, 0\.2\] m, got nan$"),
    ("check", dict(clearance=np.nan), r"^clearance must be a finite number in \[-inf, inf\] m, got nan$"),
    ("check", dict(narrow_tol=-1e-3), r"^narrow_tol must be a finite number in \[0, inf\] m, got -0\.001$"),
    ("check", dict(env="boxes"), r"^env must be a BoxEnvironment or MeshEnvironment, got str$"),
    ("sweep", dict(object="cuboid"), r"^object must be an ObjectGeometry or None, got str$"),
    ("check", dict(hulls=LinkHulls.empty(2)), r"^hulls must be LinkHulls for the chain's 4 links or None, got LinkHulls of 2 links$"),
]


@pytest.mark.parametrize("launcher, change, pattern", _BAD_INPUTS, ids=[f"{c[0]}-{'-'.join(c[1])}" for c in _BAD_INPUTS])
def test_bad_inputs_raise_one_line_errors(launcher, change, pattern):
    model, env, obj, q, _ = _scene("cpu")
    kw = dict(env=env, q=q if launcher == "sweep" else q[:, 0], object=obj) | change
    fn = sweep_collisions if launcher == "sweep" else check_collisions
    with pytest.raises(InputError, match=pattern) as err:
        fn(model, kw.pop("env"), kw.pop("q"), **kw)
    assert "\n" not in str(err.value)


def test_device_input_values_are_checked_only_when_asked():
    """NaN q, a non-unit T_G_O and a negative object_tol in wp.arrays: no check (no sync) by default, an error under value_checks()."""
    model, env, obj, q, _ = _scene("cpu")
    bad_q = q.copy()
    bad_q[1, 2, 0] = np.nan
    cases = [
        (dict(q=wp.array(bad_q, dtype=float)), r"^q must hold finite values, got NaN or inf$"),
        (dict(T_G_O=wp.array(np.array([[0, 0, 0, 0, 0, 0, 1.0], [0, 0, 0, 0, 0, 0.5, 1.0]], np.float32), dtype=wp.transform)),
         r"^T_G_O must hold finite poses with unit quaternions \(norm within ±0\.001\), got NaN, inf or a non-unit quaternion$"),
        (dict(object_tol=wp.array(np.full((2, 4), -1.0, np.float32), dtype=float)), r"^object_tol must hold values >= 0, got a value below 0$"),
    ]
    for change, pattern in cases:
        kw = dict(q=q, object=obj, object_mode=1) | change
        sweep_collisions(model, env, kw.pop("q"), **kw)  # unchecked: runs
        kw = dict(q=q, object=obj, object_mode=1) | change
        with value_checks(), pytest.raises(InputError, match=pattern):
            sweep_collisions(model, env, kw.pop("q"), **kw)


@pytest.mark.skipif(not wp.is_cuda_available(), reason="CUDA graph capture needs a CUDA device; none here")
def test_check_and_sweep_capture_in_a_cuda_graph():
    """Both launchers with device inputs and outputs captured once, replayed on new q: equal to a direct launch."""
    device = "cuda:0"
    model, env, obj, q, inputs = _scene(device)
    q_wp = wp.array(q, dtype=float, device=device)
    inputs_wp = {k: _on_device(v, device) for k, v in inputs.items()}
    q_check, check_kw = _check_inputs(inputs, q)
    q_check_wp = wp.array(q_check, dtype=float, device=device)
    check_wp = {k: _on_device(v, device) for k, v in check_kw.items()}
    out = sweep_collisions(model, env, q_wp, object=obj, **inputs_wp)  # compiles and loads the modules before the capture
    hit = check_collisions(model, env, q_check_wp, object=obj, **check_wp)
    with wp.ScopedCapture(device) as capture:
        sweep_collisions(model, env, q_wp, object=obj, out=out, **inputs_wp)
        check_collisions(model, env, q_check_wp, object=obj, hit=hit, **check_wp)
    q2 = np.random.default_rng(5).uniform(-3.1, 3.1, q.shape).astype(np.float32)
    q_wp.assign(q2)
    q_check_wp.assign(q2.reshape(q_check.shape))
    wp.capture_launch(capture.graph)
    _assert_same(out.numpy(), sweep_collisions(model, env, q2, object=obj, **inputs).numpy())
    np.testing.assert_array_equal(hit.numpy(), check_collisions(model, env, q2.reshape(q_check.shape), object=obj, **check_kw).numpy())
