"""The Panda collision model (spheres from the STLs) against the scene: hand-made cases with known answers."""

from types import SimpleNamespace

import numpy as np
import pytest

from warp_kernels import eval_fk
from warp_kernels.sweep import HIT_NONE, HIT_OBJECT_ENV, HIT_ROBOT_ENV, HIT_SELF
from wgp.collision import DEFAULT_MARGIN, CollisionChecker, robot_spheres, support_contact_tol
from wgp.scene import build_scene
from wgp.transforms import matrix_to_quat, pose_inv, pose_mul, quat_to_matrix

HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
HIGH = np.array([0.0, -0.3, 0.0, -1.2, 0.0, 1.0, 0.785])  # TCP at z ≈ 0.76 m
DOWN = np.array([0.0, 1.2, 0.0, -0.8, 0.0, 1.5, 0.785])  # hand folded down into a pedestal (TCP z ≈ 0.06 m)
FOLDED = np.array([0.0, -0.6, 0.0, -3.0, 0.0, 0.5, 0.785])  # hand and fingers inside panda_link1/2 (meshes intersect)
FOLDED_PAIRS = [{"panda_link1", "panda_hand"}, {"panda_link1", "panda_leftfinger"}, {"panda_link2", "panda_hand"},
                {"panda_link2", "panda_rightfinger"}]  # the pairs python-fcl finds intersecting at FOLDED


@pytest.fixture(scope="module")
def checker(robot):
    return CollisionChecker(robot, build_scene())


def _hull_depth(hull, p):
    n = hull.face_normals
    return -np.max(p @ n.T - np.einsum("ij,ij->i", n, hull.triangles[:, 0]), axis=1)


def test_spheres_cover_every_vertex_and_stay_within_margin(robot):
    spheres = robot_spheres(robot)
    for link, mesh in robot.collision_meshes.items():
        s = spheres[link]
        d = np.linalg.norm(mesh.vertices[:, None] - s.centers[None], axis=-1) - s.radii[None]
        assert np.all(d.min(axis=1) <= 1e-6), f"{link}: a mesh vertex lies outside every sphere"
        hull = mesh.convex_hull
        # outward error: radius minus inscribed depth at the centre never exceeds the margin
        assert np.all(s.radii - _hull_depth(hull, s.centers) <= DEFAULT_MARGIN + 1e-6), f"{link}: sphere pokes out more than the margin"
    assert sum(len(s.radii) for s in spheres.values()) <= 120


def test_home_and_high_configurations_are_free(checker):
    res = checker.sweep(np.stack([HOME, HIGH])[:, None])
    assert np.all(res.first_kind == HIT_NONE), f"kinds {res.first_kind}, d_env {res.d_env.ravel()}, d_self {res.d_self.ravel()}"
    assert not checker.check(np.stack([HOME, HIGH])).any()


def test_spheres_only_check_keeps_a_clearance_the_sweep_distances_allow(robot):
    """HOME and HIGH keep > 8 cm from the scene and between links (spheres): free at clearances up to 2 cm.

    A sphere query saturates at clearance + r; in float32 (c + r) - r can round below c, which used to count as
    a hit: the spheres-only check called every configuration colliding at any clearance > 0.
    """
    spheres = CollisionChecker(robot, build_scene(), narrow_phase=False)
    q = np.stack([HOME, HIGH])
    res = spheres.sweep(q[:, None])
    assert res.d_env.min() > 0.08 and res.d_self.min() > 0.08, (res.d_env, res.d_self)
    for clearance in (0.005, 0.01, 0.015, 0.02):
        assert not spheres.check(q, extra_clearance=clearance).any(), f"clearance {clearance} m"


def test_arm_folded_into_pedestal_collides(checker):
    res = checker.sweep(DOWN[None, None])
    assert res.first_kind[0] == HIT_ROBOT_ENV and res.d_env[0, 0] < -0.02
    assert checker.chain.link_names[res.first_link[0]] in ("panda_hand", "panda_leftfinger", "panda_rightfinger")


def test_folded_self_collision_is_detected(checker):
    res = checker.sweep(FOLDED[None, None])
    assert res.first_kind[0] == HIT_SELF
    names = {checker.chain.link_names[res.first_link[0]], checker.chain.link_names[res.hit_other[0, 0]]}
    assert names in FOLDED_PAIRS, names


def _tcp_pose(checker, q):
    bq = eval_fk(checker.chain, q[None]).numpy()[0]
    return pose_mul(bq[checker.chain.link_index("panda_hand")], np.array([*checker.robot.tcp_offset, 0, 0, 0, 1.0]))


def test_cuboid_pushed_into_its_pedestal_collides(checker):
    T_W_G = _tcp_pose(checker, HOME)  # TCP over the pedestals at x ≈ 0.31 m
    half_z = 0.5 * 0.051
    cases = {0.0: HIT_NONE, 0.001: HIT_NONE, 0.005: HIT_OBJECT_ENV, 0.02: HIT_OBJECT_ENV}  # push depth -> kind (tol 2 mm)
    q = np.repeat(HOME[None, None], len(cases), 0)
    T_O_G = []
    for push in cases:
        T_W_O = np.array([T_W_G[0], T_W_G[1], 0.1 + half_z - push, 0, 0, 0, 1.0])  # resting on the top at z = 0.1
        T_O_G.append(pose_mul(pose_inv(T_W_O), T_W_G))
    res = checker.sweep(q, T_O_G=np.array(T_O_G), object_tol=0.002)
    assert res.first_kind.tolist() == list(cases.values()), res.d_object_env.ravel()
    np.testing.assert_allclose(res.d_object_env.ravel(), -np.array(list(cases)), atol=1e-4)


def test_finger_under_object_resting_on_z_face_collides(robot):
    """A side grasp closing across the 5.1 cm height puts the lower open finger inside the pedestal."""
    base = CollisionChecker(robot, build_scene())
    rng = np.random.default_rng(0)
    q = rng.uniform(base.chain.q_lower, base.chain.q_upper, (100000, 7))
    bq = eval_fk(base.chain, q).numpy()
    R = quat_to_matrix(bq[:, base.chain.link_index("panda_hand"), 3:])
    tcp = bq[:, base.chain.link_index("panda_hand_tcp"), :3]
    score = np.abs(R[:, 2, 2]) + (1 - np.abs(R[:, 2, 1])) + 5 * (np.abs(tcp[:, 2] - 0.35) > 0.1) + 5 * (tcp[:, 0] < 0.35)
    k = int(np.argmin(score))
    assert score[k] < 0.15, "no horizontal side-grasp configuration found"
    a = R[k, :, 2] * np.array([1, 1, 0])
    a /= np.linalg.norm(a)  # approach, horizontal
    z = np.array([0, 0, 1.0])
    Ro = np.stack([a, np.cross(z, a), z], axis=1)  # object x along the approach, lying on its -Z face
    size = np.array([0.143, 0.0915, 0.051])
    c = tcp[k] + a * (0.5 * size[0] - 0.018)  # TCP 18 mm inside the -X face
    T_W_O = np.concatenate([c, matrix_to_quat(Ro)])
    T_W_G = pose_mul(bq[k, base.chain.link_index("panda_hand")], np.array([0, 0, 0.1034, 0, 0, 0, 1.0]))
    T_O_G = pose_mul(pose_inv(T_W_O), T_W_G)
    kinds = []
    # pedestal top at the object bottom, then 15 cm lower (below the hand body too); its 14 cm footprint
    # under the object holds the finger (53.5 mm from the centre along the approach), not the hand (>= 127 mm)
    for drop in (0.0, 0.15):
        top = c[2] - 0.5 * size[2] - drop
        scene = SimpleNamespace(
            environment_boxes=lambda top=top: (np.array([[c[0], c[1], 0.5 * top]]), np.array([[0.07, 0.07, 0.5 * top]])),
            ground_z=0.0, cuboid_size=size,
        )
        chk = CollisionChecker(robot, scene)
        res = chk.sweep(q[k][None, None], T_O_G=T_O_G, object_tol=0.002)
        kinds.append((res.first_kind[0], chk.chain.link_names[res.first_link[0]] if res.first_link[0] >= 0 else None))
    assert kinds[0][0] == HIT_ROBOT_ENV and kinds[0][1] in ("panda_leftfinger", "panda_rightfinger"), kinds
    assert kinds[1][0] == HIT_NONE, kinds


def test_support_contact_tol_marks_first_and_last_held_sample():
    mode = np.array([[0, 0, 1, 1, 1, 1], [0, 0, 0, 0, 0, 0]])
    tol = support_contact_tol(mode, tol=0.002)
    assert tol.tolist() == [[0, 0, 0.002, 0, 0, 0.002], [0] * 6] or np.allclose(tol, [[0, 0, 0.002, 0, 0, 0.002], [0] * 6])


def test_mesh_path_agrees_on_hand_made_cases(checker):
    q = np.stack([HOME, HIGH, DOWN, FOLDED])
    assert checker.check(q).tolist() == checker.check(q, use_mesh=True).tolist() == [False, False, True, True]
