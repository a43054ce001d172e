"""SMPL skeleton, AMASS loading and forward kinematics."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from wavesync_motion import InputError
from wavesync_motion._io import write_npz_atomic
from wavesync_motion.mocap.smpl import (
    JOINT_INDEX,
    N_JOINTS,
    PARENTS,
    HumanMotion,
    Skeleton,
    default_skeleton,
    forward_kinematics,
    load_amass,
    rotation_matrices,
    skeleton_from_model,
)


def write_amass(path, poses, fps=30.0, **extra):
    arrays = dict(poses=poses, trans=np.zeros((len(poses), 3)), betas=np.zeros(16),
                  gender=np.array("neutral"), mocap_framerate=np.float64(fps))
    arrays.update(extra)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    write_npz_atomic(path, **arrays)
    return path


def test_rodrigues_matches_scipy():
    rng = np.random.default_rng(0)
    aa = rng.normal(size=(50, 3)) * 1.5
    aa[0] = 0.0
    np.testing.assert_allclose(rotation_matrices(aa), Rotation.from_rotvec(aa).as_matrix(), atol=1e-12)


def test_fk_hand_built_chain():
    """Shoulder 90° about z, elbow 90° about y: wrist position computed by hand."""
    joints = np.zeros((22, 3))
    for i, p in enumerate(PARENTS[1:], start=1):
        joints[i] = joints[p] + [0.0, 0.1, 0.0]  # every bone 0.1 m up (+y)
    i_sh, i_el, i_wr = JOINT_INDEX["left_shoulder"], JOINT_INDEX["left_elbow"], JOINT_INDEX["left_wrist"]
    joints[i_el] = joints[i_sh] + [0.3, 0.0, 0.0]
    joints[i_wr] = joints[i_el] + [0.25, 0.0, 0.0]
    sk = Skeleton(joints, "hand-built")
    poses = np.zeros((1, 22, 3))
    poses[0, i_sh] = [0.0, 0.0, np.pi / 2]   # upper arm +x → +y
    poses[0, i_el] = [0.0, np.pi / 2, 0.0]   # forearm (local +x) rotated about y → local −z
    trans = np.array([[1.0, 2.0, 3.0]])
    pos, rot = forward_kinematics(poses, trans, sk)
    shoulder = trans[0] + joints[i_sh]
    # elbow = shoulder + Rz(90)·(0.3,0,0) = shoulder + (0, 0.3, 0)
    np.testing.assert_allclose(pos[0, i_el], shoulder + [0.0, 0.3, 0.0], atol=1e-12)
    # wrist = elbow + Rz(90)·Ry(90)·(0.25,0,0) = elbow + Rz(90)·(0,0,−0.25) = elbow + (0,0,−0.25)
    np.testing.assert_allclose(pos[0, i_wr], shoulder + [0.0, 0.3, -0.25], atol=1e-12)
    np.testing.assert_allclose(rot[0, i_wr], rotation_matrices(poses[0, i_sh]) @ rotation_matrices(poses[0, i_el]),
                               atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(min_value=0, max_value=2**31 - 1))
def test_fk_vectorized_equals_per_frame(seed):
    rng = np.random.default_rng(seed)
    poses = rng.normal(scale=0.6, size=(4, 22, 3))
    trans = rng.normal(size=(4, 3))
    sk = default_skeleton(1.6)
    pos, rot = forward_kinematics(poses, trans, sk)
    for t in range(4):
        p1, r1 = forward_kinematics(poses[t:t + 1], trans[t:t + 1], sk)
        np.testing.assert_allclose(pos[t], p1[0], atol=1e-12)
        np.testing.assert_allclose(rot[t], r1[0], atol=1e-12)
    # bone lengths are preserved by any pose
    lengths = np.linalg.norm(sk.offsets, axis=1)
    for i, p in enumerate(PARENTS[1:], start=1):
        np.testing.assert_allclose(np.linalg.norm(pos[:, i] - pos[:, p], axis=1), lengths[i], atol=1e-12)


def test_default_skeleton_proportions():
    sk = default_skeleton(1.80)
    upper_arm = np.linalg.norm(sk.joints[JOINT_INDEX["left_elbow"]] - sk.joints[JOINT_INDEX["left_shoulder"]])
    forearm = np.linalg.norm(sk.joints[JOINT_INDEX["left_wrist"]] - sk.joints[JOINT_INDEX["left_elbow"]])
    assert upper_arm == pytest.approx(0.186 * 1.80)
    assert forearm == pytest.approx(0.146 * 1.80)
    assert sk.joints[JOINT_INDEX["head"], 1] > sk.joints[JOINT_INDEX["neck"], 1] > 0  # y-up rest frame
    assert sk.joints[JOINT_INDEX["left_shoulder"], 0] > 0 > sk.joints[JOINT_INDEX["right_shoulder"], 0]  # +x = left
    with pytest.raises(InputError, match="height_m"):
        default_skeleton(7.0)


def test_z_up_convention(tmp_path):
    """AMASS's root orientation carries y-up → z-up: the head ends up along +z."""
    poses = np.zeros((3, 156))
    poses[:, :3] = [np.pi / 2, 0.0, 0.0]
    motion = load_amass(write_amass(tmp_path / "a.npz", poses))
    assert motion.up == "z"
    pos, _ = forward_kinematics(motion.poses, motion.trans, default_skeleton())
    up = pos[0, JOINT_INDEX["head"]] - pos[0, JOINT_INDEX["pelvis"]]
    assert up[2] > 0.5 and abs(up[1]) < 0.05
    # the same body stored y-up (identity root) maps onto the z-up one exactly
    y_up = HumanMotion(np.zeros((3, 22, 3)), np.zeros((3, 3)), 30.0, up="y")
    pos_y, _ = forward_kinematics(y_up.to_z_up().poses, y_up.to_z_up().trans, default_skeleton())
    np.testing.assert_allclose(pos_y, pos, atol=1e-12)


@pytest.mark.parametrize("width", [72, 156, 165])
def test_load_amass_widths(tmp_path, width):
    rng = np.random.default_rng(width)
    poses = rng.normal(scale=0.1, size=(5, width))
    motion = load_amass(write_amass(tmp_path / "a.npz", poses, mocap_framerate=None, mocap_frame_rate=np.float64(60)))
    assert motion.poses.shape == (5, N_JOINTS, 3)
    np.testing.assert_array_equal(motion.poses.reshape(5, -1), poses[:, :66])
    assert motion.fps == 60.0 and motion.duration_s == pytest.approx(4 / 60)


@pytest.mark.parametrize("case, field", [
    ("nan", "poses"), ("inf_trans", "trans"), ("shape", "poses"), ("no_fps", "mocap_framerate"),
    ("one_frame", "poses"), ("bad_trans", "trans"), ("zero_fps", "mocap_framerate"),
    ("string_poses", "poses"), ("bool_fps", "mocap_framerate"), ("string_betas", "betas"),
    ("betas_per_frame", "betas"), ("numeric_gender", "gender"),
])
def test_bad_amass(tmp_path, case, field):
    poses = np.zeros((4, 156))
    extra = {}
    if case == "nan":
        poses[2, 5] = np.nan
    elif case == "inf_trans":
        trans = np.zeros((4, 3))
        trans[1, 0] = np.inf
        extra["trans"] = trans
    elif case == "shape":
        poses = np.zeros((4, 70))
    elif case == "no_fps":
        extra["mocap_framerate"] = None
    elif case == "one_frame":
        poses = poses[:1]
    elif case == "bad_trans":
        extra["trans"] = np.zeros((3, 3))
    elif case == "zero_fps":
        extra["mocap_framerate"] = np.float64(0)
    elif case == "string_poses":
        poses = poses.astype(str)
    elif case == "bool_fps":
        extra["mocap_framerate"] = np.bool_(True)
    elif case == "string_betas":
        extra["betas"] = np.array(["0.1"] * 16)
    elif case == "betas_per_frame":
        extra["betas"] = np.zeros((4, 16))
    elif case == "numeric_gender":
        extra["gender"] = np.float64(1.0)
    path = write_amass(tmp_path / "bad.npz", poses, **extra)
    with pytest.raises(InputError) as err:
        load_amass(path)
    message = str(err.value)
    assert "bad.npz" in message and field in message and "\n" not in message


def test_bytes_gender_is_decoded(tmp_path):
    motion = load_amass(write_amass(tmp_path / "a.npz", np.zeros((3, 156)), gender=np.array(b"female")))
    assert motion.gender == "female"


def test_truncated_and_not_npz(tmp_path):
    good = write_amass(tmp_path / "good.npz", np.zeros((4, 156)))
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:200])
    text = tmp_path / "text.npz"
    text.write_text("hello")
    single = tmp_path / "single.npy"
    np.save(single, np.zeros(3))
    for path in (truncated, text, single, tmp_path / "missing.npz"):
        with pytest.raises(InputError, match=path.name):
            load_amass(path)


def test_skeleton_from_model_file(tmp_path):
    """A stand-in model file with the SMPL layout: joints = J_regressor @ (v_template + shapedirs·β)."""
    rng = np.random.default_rng(1)
    n_vertices = 40
    v_template = rng.normal(size=(n_vertices, 3))
    shapedirs = rng.normal(scale=0.01, size=(n_vertices, 3, 10))
    regressor = rng.random(size=(24, n_vertices))
    regressor /= regressor.sum(axis=1, keepdims=True)
    kintree = np.array([[4294967295] + list(PARENTS[1:]) + [20, 21], list(range(24))], dtype=np.int64)
    path = tmp_path / "model.npz"
    np.savez(path, v_template=v_template, shapedirs=shapedirs, J_regressor=regressor, kintree_table=kintree)
    betas = rng.normal(size=10)
    sk = skeleton_from_model(path, betas)
    expected = regressor[:22] @ (v_template + shapedirs @ betas)
    np.testing.assert_allclose(sk.joints, expected - expected[0], atol=1e-12)
    np.savez(path, v_template=v_template, shapedirs=shapedirs, J_regressor=regressor)
    with pytest.raises(InputError, match="kintree_table"):
        skeleton_from_model(path)


def test_skeleton_of_the_wrong_shape_names_its_source():
    with pytest.raises(InputError, match=r"^hand-built: joints: expected shape \(22, 3\)"):
        Skeleton(np.zeros((21, 3)), "hand-built")
