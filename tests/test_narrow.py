"""The exact narrow phase (`warp_kernels.narrow`): hand-made contacts with known answers, and the collision
checker against python-fcl on the real Panda meshes (`fcl_reference`)."""

from types import SimpleNamespace

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation

from fcl_reference import FclReference, near_contact_configs
from warp_kernels import DEFAULT_NARROW_TOL, InputError, LinkHulls, eval_fk
from warp_kernels.narrow import eval_hull_box_within, eval_hulls_within
from wgp.collision import CollisionChecker, robot_hulls
from wgp.errors import ConfigError
from wgp.scene import build_scene
from wgp.transforms import matrix_to_quat, quat_to_matrix

_BAND = DEFAULT_NARROW_TOL + 2e-5  # m: a narrow-phase hit may have this much true clearance (tolerance + float32 rounding)
_CUBE = 0.05 * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)  # half 5 cm
_BOX_HALF = np.array([0.1, 0.1, 0.1])
_DIAGONAL_TO_MINUS_X = Rotation.align_vectors([[-1.0, 0, 0]], [[1.0, 1, 1]])[0]  # cube corner (1, 1, 1) points at -x


def _pose(p, rot=Rotation.identity()):
    return np.concatenate([p, rot.as_quat()])


def _cube_cases():
    """(pose of the cube in the frame of the box at the origin, clearance, expected hit), face, edge and corner contacts."""
    cases = []
    for name, rot, reach in [("face", Rotation.identity(), 0.05), ("edge 45°", Rotation.from_euler("z", 45, degrees=True), 0.05 * np.sqrt(2)),
                             ("corner", _DIAGONAL_TO_MINUS_X, 0.05 * np.sqrt(3))]:
        x = 0.1 + reach  # cube touches the box's +x face
        cases += [
            (name, _pose([x - 0.001, 0.01, 0.02], rot), 0.0, True),  # 1 mm inside
            (name, _pose([x + 0.001, 0.01, 0.02], rot), 0.0, False),  # 1 mm clear
            (name, _pose([x + 2 * DEFAULT_NARROW_TOL, 0.01, 0.02], rot), 0.0, False),  # clear by twice the tolerance
            (name, _pose([x, 0.01, 0.02], rot), 0.0005, True),  # just touching, 0.5 mm clearance
            (name, _pose([x + 0.001, 0.01, 0.02], rot), 0.002, True),  # 1 mm clear, within a 2 mm clearance
            (name, _pose([x + 0.003, 0.01, 0.02], rot), 0.002, False),  # 3 mm clear, beyond it
        ]
    return cases


def test_cube_hull_against_box_known_contacts(device):
    hulls = LinkHulls.from_parts(1, [0], [_CUBE], device=device)
    for name, X, clearance, expected in _cube_cases():
        hit = eval_hull_box_within(hulls, 0, X[None], np.zeros(3), _BOX_HALF, clearance=clearance).numpy() == 1
        assert hit[0] == expected, f"{name}: pose {X[:3]}, clearance {clearance}: expected {expected}"


def test_two_box_hulls_known_contacts(device):
    """The same contacts between two links whose parts are boxes (link 1: the 10 cm box; link 0: the cube)."""
    box = _CUBE * 2.0
    hulls = LinkHulls.from_parts(2, [0, 1], [_CUBE, box], device=device)
    for name, X, clearance, expected in _cube_cases():
        hit = eval_hulls_within(hulls, 0, 1, X[None], clearance=clearance).numpy() == 1
        assert hit[0] == expected, f"{name}: pose {X[:3]}, clearance {clearance}: expected {expected}"
    # a part of several: link 0 gets a second cube far away, which changes nothing; and an empty link never hits
    two = LinkHulls.from_parts(3, [0, 0, 1], [_CUBE, _CUBE + [5.0, 0, 0], box], device=device)
    X = np.array([case[1] for case in _cube_cases()])
    np.testing.assert_array_equal(eval_hulls_within(two, 0, 1, X).numpy(), eval_hulls_within(hulls, 0, 1, X).numpy())
    assert not eval_hulls_within(two, 2, 1, X).numpy().any()


def test_device_inputs_and_caller_outputs_never_copy_to_the_host(device, no_host_copy):
    """wp.array poses / boxes and caller-owned outputs pre-filled with -7: no `.numpy()`, the same answers as numpy inputs."""
    hulls = LinkHulls.from_parts(2, [0, 1], [_CUBE, _CUBE * 2.0], device=device)
    X = np.array([case[1] for case in _cube_cases()], np.float32)
    n = len(X)
    ref_box = eval_hull_box_within(hulls, 0, X, np.zeros(3), _BOX_HALF).numpy()
    ref_pair = eval_hulls_within(hulls, 0, 1, X).numpy()
    assert 0 < ref_box.sum() < n, "the cases must hold hits and misses"
    X_wp = wp.array(X, dtype=wp.transform, device=device)
    center = wp.zeros(n, dtype=wp.vec3, device=device)
    half = wp.array(np.tile(_BOX_HALF, (n, 1)).astype(np.float32), dtype=wp.vec3, device=device)
    hit_box, hit_pair = (wp.full(n, -7, dtype=wp.int32, device=device) for _ in range(2))
    with no_host_copy():
        got_box = eval_hull_box_within(hulls, 0, X_wp, center, half, hit=hit_box)
        got_pair = eval_hulls_within(hulls, 0, 1, X_wp, hit=hit_pair)
    assert got_box is hit_box and got_pair is hit_pair
    np.testing.assert_array_equal(hit_box.numpy(), ref_box)
    np.testing.assert_array_equal(hit_pair.numpy(), ref_pair)


_HULLS = LinkHulls.from_parts(2, [0, 1], [_CUBE, _CUBE])
_X = np.array([[0.3, 0, 0, 0, 0, 0, 1.0]] * 2)
_BAD = [  # (launcher, keywords, message pattern: "<name> must <what is allowed>, got <what it was>")
    ("box", dict(X=[[0, 0, 0, 0, 0, 0, 2.0]]),
     r"^X must have unit quaternions \[qx, qy, qz, qw\] \(norm within ±0\.001\), got norm 2\.000000 at \[0\]$"),
    ("box", dict(X=np.zeros((2, 6))), r"^X must have shape \(batch, 7\), got \(2, 6\)$"),
    ("box", dict(center=np.zeros((3, 3))), r"^center must have shape \(2, 3\), got \(3, 3\)$"),
    ("box", dict(half=[0.1, -0.1, 0.1]), r"^half must hold values >= 0, got -0\.1 at \[0, 1\]$"),
    ("box", dict(link=2), r"^link must be a link index in \[0, 2\), got 2$"),
    ("box", dict(clearance=-0.001), r"^clearance must be a finite number in \[0, inf\] m, got -0\.001$"),
    ("box", dict(hit=wp.zeros(2, dtype=float)), r"^hit must be an int32 wp\.array of shape \(2,\) on cpu, got a float32 wp\.array of shape \(2,\) on cpu$"),
    ("pair", dict(X_b_a=[[0, 0, np.nan, 0, 0, 0, 1.0]]), r"^X_b_a must hold finite values, got nan at \[0, 2\]$"),
    ("pair", dict(link_b="panda_hand"), r"^link_b must be a link index in \[0, 2\), got 'panda_hand'$"),
    ("pair", dict(tol=np.inf), r"^tol must be a finite number in \[0, inf\] m, got inf$"),
    ("pair", dict(hulls=None), r"^hulls must be a LinkHulls, got NoneType$"),
]


@pytest.mark.parametrize("launcher, change, pattern", _BAD, ids=[f"{c[0]}-{'-'.join(c[1])}" for c in _BAD])
def test_bad_launcher_inputs_raise_one_line_errors(launcher, change, pattern):
    fn, args = {"box": (eval_hull_box_within, dict(hulls=_HULLS, link=0, X=_X, center=np.zeros(3), half=_BOX_HALF)),
                "pair": (eval_hulls_within, dict(hulls=_HULLS, link_a=0, link_b=1, X_b_a=_X))}[launcher]
    kw = args | change
    with pytest.raises(InputError, match=pattern):
        fn(*[kw.pop(k) for k in args], **kw)


@pytest.mark.parametrize("link", ["panda_hand", "panda_link5", "panda_leftfinger"])
def test_rotated_link_hull_above_a_box_top(robot, device, link):
    """A real link, randomly rotated, its lowest vertex (numpy) 1 mm into / 1 mm above a wide box's top face."""
    chain = robot.chain(device=device)
    hulls = robot_hulls(robot, chain)
    verts = np.asarray(robot.collision_meshes[link].vertices)
    rots = Rotation.random(20, random_state=3)
    top_half = np.array([1.0, 1.0, 0.1])  # top face at z = 0, far wider than the link
    for gap, expected in ((-0.001, True), (0.001, False), (3 * DEFAULT_NARROW_TOL, False)):
        lowest = np.array([(r.apply(verts))[:, 2].min() for r in rots])
        X = np.hstack([np.column_stack([np.zeros((20, 2)), gap - lowest]), rots.as_quat()])
        hit = eval_hull_box_within(hulls, chain.link_index(link), X, [0, 0, -0.1], top_half).numpy() == 1
        assert np.all(hit == expected), f"{link}, gap {gap}: {hit}"


def test_checker_link_just_above_a_pedestal(robot, device):
    """A hand-made scene: one box whose top is 1 mm below / above the lowest point of the real meshes at HOME
    (the base link, bolted to the ground, is not checked against the environment)."""
    q = np.array([[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]])
    chain = robot.chain()
    body = eval_fk(chain, q).numpy()[0].astype(np.float64)
    lowest, where = np.inf, None
    for link, mesh in robot.collision_meshes.items():
        if link == robot.root_link:
            continue
        X = body[chain.link_index(link)]
        w = np.asarray(mesh.vertices) @ quat_to_matrix(X[3:]).T + X[:3]
        if w[:, 2].min() < lowest:
            lowest, where = w[:, 2].min(), w[np.argmin(w[:, 2])]
    kinds = {}
    for push in (0.001, -0.001):  # box top 1 mm above the lowest point (collides) / 1 mm below (free)
        top = lowest + push
        scene = SimpleNamespace(environment_boxes=lambda top=top: (np.array([[where[0], where[1], 0.5 * top]]), np.array([[0.1, 0.1, 0.5 * top]])),
                                ground_z=0.0, cuboid_size=np.array([0.143, 0.0915, 0.051]))
        exact = CollisionChecker(robot, scene, device=device)
        spheres = CollisionChecker(robot, scene, narrow_phase=False, device=device)
        kinds[push] = (bool(exact.check(q)[0]), bool(spheres.check(q)[0]), int(exact.sweep(q[:, None]).first_kind[0]))
    assert kinds[0.001] == (True, True, 1), kinds
    assert kinds[-0.001] == (False, True, 0), kinds  # spheres (25 mm margin) call it a hit; the meshes are 1 mm clear


def _side_grasp():
    tool_z, tool_y = np.array([-1.0, 0, 0]), np.array([0, 0, 1.0])
    R = np.stack([np.cross(tool_y, tool_z), tool_y, tool_z], axis=1)
    return np.concatenate([[0.5 * 0.143 - 0.018, 0, 0], matrix_to_quat(R)])


@pytest.fixture(scope="module")
def fcl_sets(robot):
    """Near-contact (robot only) and uniform random (cuboid held) configurations with their python-fcl answers."""
    scene = build_scene()
    ref = FclReference(robot, scene)
    near = near_contact_configs(robot, scene, 400, seed=7)
    rand = np.random.default_rng(7).uniform(robot.q_lower, robot.q_upper, (400, 7))
    grasp = _side_grasp()
    return scene, {"near-contact": (near, None, ref.query(near)), "random": (rand, grasp, ref.query(rand, grasp))}


@pytest.mark.parametrize("name", ["near-contact", "random"])
def test_checker_matches_fcl_reference(robot, device, fcl_sets, name):
    scene, sets = fcl_sets
    q, grasp, exact = sets[name]
    truth, clear = exact["collides"], exact["clearance"]
    assert 0.1 < truth.mean() < 0.9, "the set must hold colliding and free configurations"
    chk = CollisionChecker(robot, scene, device=device)
    ours = chk.check(q, T_O_G=grasp)
    missed = np.flatnonzero(truth & ~ours)
    assert len(missed) == 0, f"{name}: missed collisions at {missed[:5]}"
    false = np.flatnonzero(ours & ~truth)
    assert np.all(clear[false] < _BAND), f"{name}: false collisions with clearance {clear[false][clear[false] >= _BAND]} m"
    sweep = chk.sweep(q[:, None], T_O_G=grasp, object_tol=0.0)
    np.testing.assert_array_equal(sweep.hit_kind[:, 0] != 0, ours, err_msg="sweep hits == boolean check")
    spheres = CollisionChecker(robot, scene, narrow_phase=False, device=device).check(q, T_O_G=grasp)
    assert not np.any(truth & ~spheres), "the sphere broad phase is conservative"
    assert np.mean(spheres & (clear > 0.005)) > 0.01, "the set must hold sphere hits that the meshes clear by > 5 mm"


def test_narrow_tol_is_validated(robot):
    with pytest.raises(ConfigError, match="narrow_tol"):
        CollisionChecker(robot, build_scene(), narrow_tol=-1e-3)
    with pytest.raises(InputError, match=r"^part_link must hold link indices in \[0, 2\), got 5$"):
        LinkHulls.from_parts(2, [0, 5], [_CUBE, _CUBE])
