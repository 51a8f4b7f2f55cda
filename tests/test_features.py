"""Model input encodings (`wgp.features`): dims of every variant, round trips, hand-computed Rel and Gpose Place."""

import math

import numpy as np
import pytest

from wgp.errors import InputError
from wgp.features import VARIANTS, Normalization, Rotation, encode, feature_spec, rotation_decode, rotation_encode
from wgp.transforms import quat_from_axis_angle, quat_to_matrix

NORM = Normalization(cuboid_size=(0.143, 0.0915, 0.051), workspace=(0.0, 0.8, -0.6, 0.6))
# the paper's Table 2 dims (quat) and ours with the 6D rotations
DIMS = {"quat": {"main": 53, "a1": 29, "a2": 46, "a3": 45, "a4": 53, "ik_wrist": 61},
        "6d": {"main": 59, "a1": 35, "a2": 50, "a3": 51, "a4": 59, "ik_wrist": 67}}  # ik_wrist: ours, main + 8


def _random_poses(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.concatenate([rng.uniform(-0.5, 0.5, (n, 3)), q], axis=1)


@pytest.mark.parametrize("rotation", ["quat", "6d"])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_dims_of_every_variant(variant, rotation):
    spec = feature_spec(variant, rotation)
    assert spec.dim == DIMS[rotation][variant]
    rng = np.random.default_rng(0)
    out = encode(spec, NORM, _random_poses(rng, 5), _random_poses(rng, 5), _random_poses(rng, 5), rng.uniform(0, 1, (5, 8)))
    assert sum(v.shape[1] for v in out.values()) == spec.dim and all(v.dtype == np.float32 for v in out.values())
    assert set(out) == ({"pose"} | ({"corners"} if spec.corners else set()) | ({"meta"} if spec.meta else set())
                        | ({"ik_wrist"} if spec.ik_wrist else set()))


@pytest.mark.parametrize("rotation", list(Rotation))
def test_rotation_encodings_round_trip(rotation):
    rng = np.random.default_rng(1)
    q = _random_poses(rng, 200)[:, 3:]
    R = quat_to_matrix(q)
    r = rotation_encode(R, rotation)
    np.testing.assert_allclose(rotation_decode(r, rotation), R, atol=1e-12)
    if rotation is Rotation.QUAT:
        assert (r[:, 3] >= 0).all()  # one of the two quaternions of each rotation
        np.testing.assert_allclose(np.abs(np.sum(r * q, axis=1)), 1.0, atol=1e-12)


def test_rel_and_gpose_place_against_hand_computed_poses():
    """O_i at (0.3, -0.2, 0.15) unrotated; O_f at (0.5, 0.2, 0.15) turned 90° about z; the grasp 5 cm above O's
    centre, pointing down (180° about x)."""
    T_W_Oi = np.array([[0.3, -0.2, 0.15, 0, 0, 0, 1]])
    T_W_Of = np.array([[0.5, 0.2, 0.15, *quat_from_axis_angle([0, 0, 1], math.pi / 2)]])
    T_Oi_G = np.array([[0.0, 0.0, 0.05, 1, 0, 0, 0]])
    s = NORM.world_scale  # (0.4, 0.6, 0.6)
    rel = encode(feature_spec("a2", "6d"), NORM, T_W_Oi, T_Oi_G, T_W_Of, np.zeros((1, 8)))["pose"][0]
    # grasp block, then t_Δ = (0.2, 0.4, 0) / s and R_Δ = Rz(90°): columns (0, 1, 0), (-1, 0, 0)
    np.testing.assert_allclose(rel[:3], [0, 0, 0.05 / 0.051], atol=1e-6)
    np.testing.assert_allclose(rel[3:9], [1, 0, 0, 0, -1, 0], atol=1e-6)  # Rx(180°): columns (1,0,0), (0,-1,0)
    np.testing.assert_allclose(rel[9:12], [0.2 / 0.4, 0.4 / 0.6, 0.0], atol=1e-6)
    np.testing.assert_allclose(rel[12:18], [0, 1, 0, -1, 0, 0], atol=1e-6)
    place = encode(feature_spec("a4", "6d"), NORM, T_W_Oi, T_Oi_G, T_W_Of, np.zeros((1, 8)))["pose"][0]
    # the grasp at place in O_i: Δ = T_Oi^-1 T_Of = translation (0.2, 0.4, 0), Rz(90°); G_f = Δ G: position
    # (0.2, 0.4, 0.05), rotation Rz(90°) Rx(180°): columns (0, 1, 0), (1, 0, 0)
    np.testing.assert_allclose(place[:3], [0.2 / 0.4, 0.4 / 0.6, 0.05 / 0.6], atol=1e-6)
    np.testing.assert_allclose(place[3:9], [0, 1, 0, 1, 0, 0], atol=1e-6)
    main = encode(feature_spec("main", "6d"), NORM, T_W_Oi, T_Oi_G, T_W_Of, np.zeros((1, 8)))
    np.testing.assert_allclose(main["pose"][0, 9:12], [(0.3 - 0.4) / 0.4, -0.2 / 0.6, 0.15 / 0.6], atol=1e-6)
    # corner e = (-,-,+) of the turned cuboid: Rz(90°) (-sx/2, -sy/2, sz/2) = (sy/2, -sx/2, sz/2)
    e = np.array([0.5 + 0.0915 / 2, 0.2 - 0.143 / 2, 0.15 + 0.051 / 2])
    np.testing.assert_allclose(main["corners"][0, :3], (e - NORM.world_centre) / s, atol=1e-6)


def test_ik_wrist_block_against_a_hand_computed_pose():
    """O_f at (0.5, 0.2, 0.15) turned 90° about z, the grasp 5 cm above its centre pointing down: G(f) at
    (0.5, 0.2, 0.2), approach −z, so the wrist centre (0.2104 m behind the TCP, panda.urdf) is at (0.5, 0.2, 0.4104),
    √0.29 m from the base axis at azimuth φ = atan2(0.2, 0.5). The rotation's columns (0, 1, 0), (1, 0, 0) turned
    back by φ: (sin φ, cos φ, 0), (cos φ, −sin φ, 0). Distance and height over the workspace's z scale (0.6)."""
    T_W_Oi = np.array([[0.3, -0.2, 0.15, 0, 0, 0, 1]])
    T_W_Of = np.array([[0.5, 0.2, 0.15, *quat_from_axis_angle([0, 0, 1], math.pi / 2)]])
    T_Oi_G = np.array([[0.0, 0.0, 0.05, 1, 0, 0, 0]])
    block = encode(feature_spec("ik_wrist", "6d"), NORM, T_W_Oi, T_Oi_G, T_W_Of, np.zeros((1, 8)))["ik_wrist"][0]
    r = math.hypot(0.5, 0.2)
    sin, cos = 0.2 / r, 0.5 / r
    np.testing.assert_allclose(block, [r / 0.6, 0.4104 / 0.6, sin, cos, 0, cos, -sin, 0], atol=1e-6)


def test_bad_inputs():
    with pytest.raises(InputError, match="variant must be one of"):
        feature_spec("a9")
    with pytest.raises(InputError, match="rotation must be one of"):
        feature_spec("main", "euler")
    pose = np.array([[0.3, 0, 0.1, 0, 0, 0, 1.0]])
    with pytest.raises(InputError, match="needs the grasp meta"):
        encode(feature_spec(), NORM, pose, pose, pose)
    with pytest.raises(InputError, match=r"^T_W_Oi must have unit quaternions .*, got norm 2\.0"):
        encode(feature_spec("a3"), NORM, pose * 2, pose, pose)
