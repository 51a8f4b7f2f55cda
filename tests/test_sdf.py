"""SDF building blocks: mesh SDF vs analytic boxes, BVH vs brute force, grid fast path vs plain list."""

import numpy as np
import pytest
import warp as wp

from warp_kernels import InputError, value_checks
from warp_kernels.sdf import BoxEnvironment, MeshEnvironment, ObjectGeometry, box_mesh, eval_sdf

_TOL = 1e-5  # m, float32 distance tolerance


def assert_close(actual, expected, what):
    np.testing.assert_allclose(actual, expected, atol=_TOL, rtol=0, err_msg=what)


def _pedestal_grid():
    xs, ys = np.arange(5) * 0.2 - 0.1, np.arange(6) * 0.2 - 0.5
    c = np.array([[x, y, 0.05] for x in xs for y in ys if not (abs(x) < 0.15 and abs(y) < 0.15)])
    return c, np.tile([0.1, 0.1, 0.05], (len(c), 1))


def _point_triangle_distance(p, tri):
    """Brute-force distance from points (n, 3) to triangles (m, 3, 3): min over triangles, numpy (Ericson 5.1.5)."""
    a, b, c = tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]
    p = p[:, None, :]
    ab, ac, ap = b - a, c - a, p - a
    n = np.cross(ab, ac)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    # candidate 1: projection inside the triangle
    proj = p - np.sum(ap * n, -1, keepdims=True) * n
    def inside(q):
        e = [(a, b), (b, c), (c, a)]
        s = [np.sum(np.cross(v1 - v0, q - v0) * n, -1) for v0, v1 in e]
        return (s[0] >= 0) & (s[1] >= 0) & (s[2] >= 0)
    d_face = np.where(inside(proj), np.abs(np.sum(ap * n, -1)), np.inf)
    def seg(p0, p1):
        d = p1 - p0
        t = np.clip(np.sum((p - p0) * d, -1) / np.sum(d * d, -1), 0, 1)[..., None]
        return np.linalg.norm(p - (p0 + t * d), axis=-1)
    d = np.minimum(d_face, np.minimum(seg(a, b), np.minimum(seg(b, c), seg(c, a))))
    return d.min(axis=1)


def test_mesh_sdf_of_box_equals_analytic_box(device):
    rng = np.random.default_rng(0)
    c, h = np.array([[0.1, -0.2, 0.3]]), np.array([[0.12, 0.05, 0.2]])
    box = BoxEnvironment.from_boxes(c, h, plane_z=None, device=device)
    mesh = MeshEnvironment.from_boxes(c, h, plane_z=None, max_dist=2.0, device=device)
    p = np.vstack([rng.uniform(-0.4, 0.7, (3000, 3)), c + rng.uniform(-1, 1, (1000, 3)) * h])
    d_box = eval_sdf(box, p, cutoff=10.0).numpy()
    d_mesh = eval_sdf(mesh, p, cutoff=2.0).numpy()
    d_ref = np.linalg.norm(np.maximum(np.abs(p - c) - h, 0), axis=1) + np.minimum(np.max(np.abs(p - c) - h, axis=1), 0)
    assert_close(d_box, d_ref, "analytic box SDF vs numpy")
    assert_close(d_mesh, d_ref, "mesh SDF (winding number) vs analytic box")
    assert (d_ref < 0).sum() > 100, "the sample must include inside points"


def test_bvh_closest_point_equals_brute_force(device):
    rng = np.random.default_rng(1)
    c, h = _pedestal_grid()
    v, f = box_mesh(c[:6], h[:6])
    mesh = MeshEnvironment.from_mesh(v, f, max_dist=5.0, device=device)
    p = rng.uniform([-0.3, -0.7, -0.2], [0.5, 0.3, 0.4], (600, 3))
    d = np.abs(eval_sdf(mesh, p, cutoff=5.0).numpy())
    assert_close(d, _point_triangle_distance(p, v[f]), "BVH closest-point distance vs brute force over all triangles")


def test_grid_fast_path_equals_plain_box_list(device):
    rng = np.random.default_rng(2)
    c, h = _pedestal_grid()
    grid = BoxEnvironment.from_boxes(np.vstack([c, [[0.3, 0, -0.025]]]), np.vstack([h, [[0.5, 0.6, 0.025]]]), device=device)
    plain = BoxEnvironment.from_boxes(np.vstack([c, [[0.3, 0, -0.025]]]), np.vstack([h, [[0.5, 0.6, 0.025]]]), use_grid=False, device=device)
    assert grid.grid_box_count == len(c) and plain.grid_box_count == 0
    p = rng.uniform([-0.6, -1.0, -0.1], [1.2, 1.0, 0.5], (20000, 3))
    for cutoff in (0.2, 0.05, 0.01):
        assert_close(eval_sdf(grid, p, cutoff=cutoff).numpy(), np.minimum(eval_sdf(plain, p, cutoff=10.0).numpy(), cutoff), f"grid vs list, cutoff {cutoff}")


def test_mesh_environment_agrees_with_boxes_outside_and_in_sign(device):
    rng = np.random.default_rng(3)
    c, h = _pedestal_grid()
    box = BoxEnvironment.from_boxes(c, h, plane_z=0.0, device=device)
    mesh = MeshEnvironment.from_boxes(c, h, plane_z=0.0, max_dist=0.2, device=device)
    p = rng.uniform([-0.4, -0.8, -0.05], [1.0, 0.8, 0.4], (5000, 3))
    d_box, d_mesh = eval_sdf(box, p).numpy(), eval_sdf(mesh, p).numpy()
    out = d_box > 1e-4
    assert_close(d_mesh[out], d_box[out], "outside distances")
    assert np.array_equal(d_mesh[d_box < -1e-4] < 0, np.ones((d_box < -1e-4).sum(), bool)), "inside points must be negative"


def test_device_points_and_caller_output_never_copy_to_the_host(device, no_host_copy):
    """wp.vec3 points and a caller-owned output pre-filled with NaN: no `.numpy()`, the same bits as numpy points."""
    c, h = _pedestal_grid()
    p = np.random.default_rng(4).uniform([-0.4, -0.8, -0.05], [1.0, 0.8, 0.4], (500, 3)).astype(np.float32)
    for env in (BoxEnvironment.from_boxes(c, h, device=device), MeshEnvironment.from_boxes(c, h, device=device)):
        ref = eval_sdf(env, p).numpy()
        p_wp = wp.array(p, dtype=wp.vec3, device=device)
        d = wp.full(len(p), np.nan, dtype=float, device=device)
        with no_host_copy():
            got = eval_sdf(env, p_wp, d=d)
        assert got is d
        np.testing.assert_array_equal(d.numpy(), ref)


_ENV = BoxEnvironment.from_boxes([[0, 0, 0]], [[1, 1, 1]])
_BAD = [  # (env, points, keywords, message pattern: "<name> must <what is allowed>, got <what it was>")
    (_ENV, [[np.nan, 0, 0]], {}, r"^points must hold finite values, got nan at \[0, 0\]$"),
    (_ENV, np.zeros((4, 2)), {}, r"^points must have shape \(batch, 3\), got \(4, 2\)$"),
    (_ENV, wp.zeros(4, dtype=float), {}, r"^points must be a vec3f wp\.array of shape \(batch,\), got a float32 wp\.array of shape \(4,\)$"),
    (_ENV, np.zeros((4, 3)), dict(cutoff=0.0), r"^cutoff must be a finite number in \(0, inf\] m, got 0\.0$"),
    (_ENV, np.zeros((4, 3)), dict(d=wp.zeros(3, dtype=float)),
     r"^d must be a float32 wp\.array of shape \(4,\) on cpu, got a float32 wp\.array of shape \(3,\) on cpu$"),
    ("boxes", np.zeros((4, 3)), {}, r"^env must be a BoxEnvironment or MeshEnvironment, got str$"),
]


@pytest.mark.parametrize("env, points, kw, pattern", _BAD)
def test_bad_inputs_raise_one_line_errors(env, points, kw, pattern):
    with pytest.raises(InputError, match=pattern):
        eval_sdf(env, points, **kw)


def test_device_nan_points_are_checked_only_when_asked():
    p = wp.array(np.array([[0.0, 0.0, 2.0], [np.nan, 0.0, 0.0]], np.float32), dtype=wp.vec3)
    assert eval_sdf(_ENV, p).numpy()[0] == pytest.approx(0.2), "unchecked: runs (the first point saturates)"
    with value_checks(), pytest.raises(InputError, match=r"^points must hold finite values, got NaN or inf$"):
        eval_sdf(_ENV, p)


def test_bad_environments_raise_one_line_errors():
    with pytest.raises(InputError, match=r"^half_extents must hold values > 0 \(m\), got -1$"):
        BoxEnvironment.from_boxes([[0, 0, 0]], [[1, -1, 1]])
    with pytest.raises(InputError, match=r"^max_cutoff must be a finite number in \(0, inf\] m, got 0$"):
        BoxEnvironment.from_boxes([[0, 0, 0]], [[1, 1, 1]], max_cutoff=0)
    with pytest.raises(InputError, match=r"^size must be 3 finite edge lengths > 0 \(m\), got \[0.1, 0.0, 0.1\]$"):
        ObjectGeometry.cuboid([0.1, 0.0, 0.1])
