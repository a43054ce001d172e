"""Robot profiles and the Robot model."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion import ProfileError
from wavesync_motion._paths import cmeel_share, data_dir
from wavesync_motion.robot_model.model import JERK_PER_ACCELERATION_HZ, Robot


def test_builtin_robots(g1, talos):
    assert g1.joint_names[0] == "waist_yaw_joint" and g1.n_joints == 17
    assert talos.n_joints == 16
    for robot in (g1, talos):
        n = robot.n_joints
        for arr in (robot.neutral, robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit):
            assert arr.shape == (n,)
            assert not arr.flags.writeable
        assert np.all(robot.lower < robot.neutral) and np.all(robot.neutral < robot.upper)
        assert np.all(robot.velocity_limit > 0) and np.all(robot.acceleration_limit > 0)


def test_neutral_is_not_urdf_zero_and_arms_hang(g1):
    assert not np.allclose(g1.neutral, 0.0)
    (left, right), _ = g1.frame_placements(g1.neutral, ["left_rubber_hand", "right_rubber_hand"])
    shoulder, _ = g1.frame_placements(g1.neutral, ["left_shoulder_roll_link"])
    assert left[2] < shoulder[0][2] - 0.3  # hands well below the shoulders
    assert left[1] > 0 > right[1]


def test_effective_limits_intersect_urdf(g1, talos):
    # G1: the URDF's 20-37 rad/s are motor limits; the profile's gesture limits win.
    assert np.all(g1.urdf_velocity_limit >= 20.0)
    assert np.all(g1.velocity_limit <= 12.0)
    # TALOS: its URDF is lower than the profile default (3 rad/s) on the wrists.
    i = talos.joint_names.index("arm_left_7_joint")
    assert talos.urdf_velocity_limit[i] == pytest.approx(1.76)
    assert talos.velocity_limit[i] == pytest.approx(1.76)
    assert np.all(talos.velocity_limit <= np.minimum(talos.urdf_velocity_limit, 3.0) + 1e-12)
    assert np.all(g1.lower >= g1.urdf_lower) and np.all(g1.upper <= g1.urdf_upper)


def test_urdf_resolves_in_example_robot_data(g1):
    assert g1.urdf_path.is_relative_to(cmeel_share() / "example-robot-data")


def _copy_profile(tmp_path: Path, edit) -> Path:
    text = (data_dir("robots") / "g1.toml").read_text()
    path = tmp_path / "robot.toml"
    path.write_text(edit(text))
    return path


def test_unknown_joint_lists_valid_names(tmp_path):
    path = _copy_profile(tmp_path, lambda t: t.replace('"waist_yaw_joint", "waist_roll', '"waist_twist_joint", "waist_roll'))
    with pytest.raises(ProfileError) as err:
        Robot.load(path)
    msg = str(err.value)
    assert "robot.toml" in msg and "joints.controlled" in msg and "waist_twist_joint" in msg
    assert "left_elbow_joint" in msg  # the valid names are listed


def test_unknown_frame_lists_valid_names(tmp_path):
    path = _copy_profile(tmp_path, lambda t: t.replace('robot = "left_rubber_hand"', 'robot = "left_paw"'))
    with pytest.raises(ProfileError) as err:
        Robot.load(path)
    msg = str(err.value)
    assert "keypoints[2].robot" in msg and "left_paw" in msg and "left_rubber_hand" in msg


@pytest.mark.parametrize("edit, field", [
    (lambda t: t.replace("default = 8.0", "default = -1.0"), "limits.velocity.default"),
    (lambda t: t.replace('[urdf]', '[urdf_]'), "urdf"),
    (lambda t: t + "\n[[[broken", ""),
    (lambda t: t.replace("left_elbow_joint = 1.20", "left_elbow_joint = 9.0"), "neutral.left_elbow_joint"),
    (lambda t: t.replace('human = "left_wrist"', 'human = "left_paw"'), "keypoints[2].human"),
    (lambda t: t.replace('path = "robots/g1_description', 'path = "robots/nothing'), "urdf"),
    (lambda t: t.replace("default = 8.0", 'default = "8"'), "limits.velocity.default"),
    (lambda t: t.replace("forward = [1.0, 0.0, 0.0]", "forward = [0.0, 0.0, 2.0]"), "base.forward"),
    (lambda t: t.replace('human = "left_shoulder"\nrobot = "left_shoulder_roll_link"',
                         'human = "left_shoulder"\nrobot = "left_shoulder_roll_link"\nanchor = "left_elbow"'),
     "anchor"),
    (lambda t: t.replace("left_elbow_joint = 1.20", "left_elbow_joint = 2.09"), "neutral.left_elbow_joint"),
    (lambda t: t.replace("default = 3000.0", "default = -1.0"), "limits.jerk.default"),
    (lambda t: t.replace("waist_yaw_joint = 400.0", "waist_yawn_joint = 400.0"), "limits.jerk.joint"),
])
def test_broken_profiles(tmp_path, edit, field):
    path = _copy_profile(tmp_path, edit)
    with pytest.raises(ProfileError) as err:
        Robot.load(path)
    assert "robot.toml" in str(err.value) and field in str(err.value) and "\n" not in str(err.value)


def test_unknown_robot_name():
    with pytest.raises(ProfileError, match="known robots: baxter, g1, icub, talos"):
        Robot.load("nao")


def test_profile_with_file_urdf(tmp_path, g1):
    """A user robot: a URDF file next to its profile, no code."""
    shutil.copy(g1.urdf_path, tmp_path / "my_robot.urdf")
    path = _copy_profile(tmp_path, lambda t: t.replace('package = "example-robot-data"\npath = "robots/g1_description/urdf/g1_29dof_rev_1_0.urdf"',
                                                       'file = "my_robot.urdf"'))
    robot = Robot.load(path)
    assert robot.urdf_path == (tmp_path / "my_robot.urdf").resolve()
    np.testing.assert_array_equal(robot.velocity_limit, g1.velocity_limit)


def test_jerk_limits_from_the_profile_or_from_the_acceleration(tmp_path, g1):
    assert g1.jerk_limit[g1.joint_names.index("left_elbow_joint")] == 3000.0
    assert g1.jerk_limit[g1.joint_names.index("waist_yaw_joint")] == 400.0
    start, end = "# Jerk limits", "# A margin kept inside"

    def no_jerk(t: str) -> str:
        return t[:t.index(start)] + t[t.index(end):]

    bare = Robot.load(_copy_profile(tmp_path, no_jerk))
    np.testing.assert_allclose(bare.jerk_limit, JERK_PER_ACCELERATION_HZ * bare.acceleration_limit)


def test_collision_pairs_curated(g1):
    pairs = set(g1.collision_pairs)
    assert 20 < len(pairs) < 300
    names = {n for p in pairs for n in p}
    # rigidly attached links (legs are locked) never pair with each other
    assert ("left_knee_link", "right_knee_link") not in pairs
    # adjacent links are excluded, far-reaching pairs kept
    assert ("left_elbow_link", "left_shoulder_yaw_link") not in pairs
    assert any({"torso_link", "left_wrist_yaw_link"} == set(p) for p in pairs)
    assert "left_ankle_roll_link" not in names  # hands never reach the ankles


def test_shipped_collision_pairs_match_a_fresh_curation(g1, talos):
    """robots/collision_pairs/ spares a fresh machine the curation; it must not be stale."""
    import json

    from wavesync_motion.robot_model.collision_pairs import (
        SHIPPED_PAIRS_FOLDER,
        CollisionCuration,
        curate_collision_pairs,
    )
    from wavesync_motion.robot_model.model import Robot

    for robot in (g1, talos, Robot.load("baxter")):     # Baxter: boxes (as convex hulls) among its geometry
        shipped = robot.profile.path.parent / SHIPPED_PAIRS_FOLDER / robot.collision_pairs_file_name
        assert shipped.is_file(), f"run tools/curate_collision_pairs.py --robot {robot.name}"
        recorded = CollisionCuration.from_json(json.loads(shipped.read_text()))
        assert recorded == curate_collision_pairs(robot)
        assert recorded.dropped, "the shipped file records the dropped pairs"


def test_style_offset_moves_the_hands_as_mirror_images(g1, talos):
    """The posture direction of the style's spatial offset opens both arms alike."""
    for robot, hands in ((g1, ("left_rubber_hand", "right_rubber_hand")),
                         (talos, ("gripper_left_base_link", "gripper_right_base_link"))):
        d = np.asarray(robot.posture_direction)
        (l0, r0), _ = robot.frame_placements(robot.neutral, hands)
        (l1, r1), _ = robot.frame_placements(robot.neutral + 0.2 * d, hands)
        dl, dr = l1 - l0, r1 - r0
        np.testing.assert_allclose(dl * [1, -1, 1], dr, atol=2e-3, err_msg=robot.name)
        assert np.linalg.norm(dl) > 0.02, robot.name          # it moves the hands noticeably


def test_frame_placements_rejects_q_of_the_wrong_shape(g1):
    from wavesync_motion import InputError

    with pytest.raises(InputError, match=r"^q: expected shape \(\.\.\., 17\)") as err:
        g1.frame_placements(np.zeros(3), ["left_rubber_hand"])
    assert isinstance(err.value, ValueError)
