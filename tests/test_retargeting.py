"""PlaCo retargeting: round trips, limits, conventions, robot-space clips, CLI."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wavesync_motion import InputError
from wavesync_motion._io import write_npz_atomic
from wavesync_motion.cli import main
from wavesync_motion.mocap.robot_motion import load_robot_motion
from wavesync_motion.mocap.smpl import HumanMotion
from wavesync_motion.mocap.targets import Targets

FPS = 30.0


def arm_demo(n=60, raise_deg=100.0, elbow_deg=60.0, fps=FPS):
    """Relaxed arms; the right arm rises sideways and the elbow bends (AMASS z-up)."""
    s = np.sin(np.linspace(0, np.pi, n))
    poses = np.zeros((n, 22, 3))
    poses[:, 0] = [np.pi / 2, 0, 0]
    poses[:, 16, 2] = np.deg2rad(-75)
    poses[:, 17, 2] = np.deg2rad(75) - np.deg2rad(raise_deg) * s
    poses[:, 19, 1] = np.deg2rad(elbow_deg) * s
    poses[:, 18, 1] = -np.deg2rad(20) * s
    return HumanMotion(poses, np.tile([0, 0, 0.95], (n, 1)), fps)


def save_amass(path, motion: HumanMotion):
    poses = np.zeros((motion.n_frames, 156))
    poses[:, :66] = motion.poses.reshape(motion.n_frames, -1)
    write_npz_atomic(path, poses=poses, trans=motion.trans, betas=np.zeros(16), gender=np.array("neutral"),
                     mocap_framerate=np.float64(motion.fps))
    return path


def test_round_trip_recovers_robot_hand_poses(g1, g1_retargeter):
    """Targets made by the robot's own FK of known joint angles are tracked closely."""
    n = 90
    t = np.linspace(0, 1, n)[:, None]
    amplitude = np.zeros(g1.n_joints)
    for name, a in {"left_shoulder_pitch_joint": -0.8, "left_shoulder_roll_joint": 0.5, "left_elbow_joint": -0.6,
                    "right_shoulder_pitch_joint": -1.0, "right_shoulder_yaw_joint": 0.4, "right_elbow_joint": -0.7,
                    "waist_yaw_joint": 0.2}.items():
        amplitude[g1.joint_names.index(name)] = a
    q_true = g1.neutral + amplitude * np.sin(np.pi * t) ** 2
    kps = [kp for kp in g1.profile.keypoints if kp.position_weight > 0 or kp.orientation_weight > 0]
    frames = [kp.robot for kp in kps] + [g1.profile.torso.robot]
    pos, rot = g1.frame_placements(q_true, frames)
    targets = Targets(
        positions={f: pos[:, i] for i, f in enumerate(frames[:-1])},
        rotations={kp.robot: rot[:, i] for i, kp in enumerate(kps) if kp.orientation_weight > 0},
        torso=rot[:, -1],
    )
    q, reached, target_world, _ = g1_retargeter.solve_targets(targets, FPS)
    for hand in ("left_rubber_hand", "right_rubber_hand"):
        err_mm = np.linalg.norm(reached[hand] - target_world[hand], axis=1) * 1000
        assert np.median(err_mm) < 5.0 and err_mm.max() < 20.0, (hand, np.median(err_mm), err_mm.max())
    _, rot_reached = g1.frame_placements(q, ["left_rubber_hand", "right_rubber_hand"])
    for k in range(2):
        angle = Rotation.from_matrix(np.einsum("tji,tjk->tik", rot_reached[:, k], rot[:, (1, 3)[k]])
                                     ).magnitude()
        assert np.degrees(np.median(angle)) < 15.0


def test_retarget_demo_report(g1_retargeter):
    motion, report = g1_retargeter.retarget(arm_demo())
    assert motion.q.shape == (60, 17)
    assert report.hand_position_error_mm["median"] <= 10.0
    assert report.joint_limit_violations == 0
    assert report.max_velocity_ratio <= 1.0 + 1e-6
    assert report.self_collision_frames == 0 and report.min_self_distance_m > 0
    assert set(report.to_json()) >= {"frames", "solve_fps", "hand_position_error_mm", "elbow_position_error_mm",
                                      "joint_limit_violations", "max_velocity_ratio", "max_acceleration_ratio",
                                      "min_self_distance_m", "self_collision_frames"}


def test_limits_hold_when_the_demo_asks_too_much(g1, g1_retargeter):
    """Arms flung far beyond the joint ranges, faster than the velocity limits."""
    n = 40
    s = np.sin(np.linspace(0, 6 * np.pi, n))
    poses = np.zeros((n, 22, 3))
    poses[:, 0] = [np.pi / 2, 0, 0]
    poses[:, 16] = np.c_[2.5 * s, 2.0 * s, -1.3 + 2.5 * s]
    poses[:, 17] = np.c_[-2.5 * s, 2.0 * s, 1.3 - 2.5 * s]
    poses[:, 18, 1] = -2.8 * s
    poses[:, 19, 1] = 2.8 * s
    poses[:, 9] = np.c_[0.8 * s, 0.8 * s, 0.8 * s]  # torso twists far past the waist limits
    motion, report = g1_retargeter.retarget(HumanMotion(poses, np.zeros((n, 3)), 30.0))
    assert report.joint_limit_violations == 0
    assert np.all(motion.q >= g1.lower - 1e-9) and np.all(motion.q <= g1.upper + 1e-9)
    v = np.abs(np.diff(motion.q, axis=0)) * 30.0
    assert np.all(v <= g1.velocity_limit * (1 + 1e-6))
    assert report.max_velocity_ratio <= 1.0 + 1e-6
    assert report.self_collision_frames == 0


def test_heading_and_up_axis_do_not_change_targets(g1_retargeter):
    base = arm_demo(n=20)
    t0 = g1_retargeter.targets(base)
    # the same motion facing another way (yaw about z) gives the same robot targets
    yaw = Rotation.from_euler("z", 70, degrees=True)
    poses = base.poses.copy()
    poses[:, 0] = (yaw * Rotation.from_rotvec(np.array(base.poses[:, 0]))).as_rotvec()
    turned = HumanMotion(poses, yaw.apply(np.array(base.trans)), base.fps)
    t1 = g1_retargeter.targets(turned)
    # and stored y-up (root without the y→z rotation)
    poses_y = base.poses.copy()
    poses_y[:, 0] = 0.0
    t2 = g1_retargeter.targets(HumanMotion(poses_y, base.trans @ Rotation.from_euler("x", -90, degrees=True).as_matrix().T,
                                           base.fps, up="y"))
    for other in (t1, t2):
        for name, p in t0.positions.items():
            np.testing.assert_allclose(other.positions[name], p, atol=1e-9)
        np.testing.assert_allclose(other.torso, t0.torso, atol=1e-9)
    # the raised right hand is to the robot's right (−y) and goes up
    right = t0.positions["right_rubber_hand"]
    assert right[:, 1].mean() < 0 and right[10, 2] > right[0, 2] + 0.2


def test_robot_space_clip_validation(tmp_path, g1):
    n = 10
    q = np.zeros((n, 2))
    q[:, 1] = np.linspace(0.0, 3.0, n)  # elbow beyond its 2.09 rad limit
    path = tmp_path / "clip.npz"
    write_npz_atomic(path, joint_names=np.array(["waist_yaw_joint", "left_elbow_joint"]), q=q, fps=np.float64(30))
    motion, info = load_robot_motion(path, g1)
    assert motion.q.shape == (n, g1.n_joints)
    np.testing.assert_array_equal(motion.q[:, g1.joint_names.index("left_elbow_joint")], q[:, 1])  # never clamped
    np.testing.assert_array_equal(motion.q[:, g1.joint_names.index("right_elbow_joint")],
                                  g1.neutral[g1.joint_names.index("right_elbow_joint")])
    assert "right_elbow_joint" in info["missing_joints"]
    assert info["limit_violations"].violations > 0 and info["limit_violations"].joints == ("left_elbow_joint",)
    write_npz_atomic(path, joint_names=np.array(["left_knee_joint"]), q=np.zeros((n, 1)), fps=np.float64(30))
    with pytest.raises(InputError, match="joint_names.*left_knee_joint"):
        load_robot_motion(path, g1)
    write_npz_atomic(path, joint_names=np.array(["left_elbow_joint"]), q=np.zeros((n, 2)), fps=np.float64(30))
    with pytest.raises(InputError, match="clip.npz: q"):
        load_robot_motion(path, g1)


def test_robot_clip_with_non_string_joint_names(tmp_path, g1):
    path = tmp_path / "clip.npz"
    np.savez(path, joint_names=np.array([1.0, 2.0]), q=np.zeros((5, 2)), fps=np.float64(30))
    with pytest.raises(InputError, match="clip.npz: joint_names: expected a vector of strings"):
        load_robot_motion(path, g1)
    np.savez(path, joint_names=np.array(["a", None], dtype=object), q=np.zeros((5, 2)), fps=np.float64(30))
    with pytest.raises(InputError, match="clip.npz: joint_names: unreadable"):
        load_robot_motion(path, g1)


def test_a_motion_without_heading_is_a_clear_error(g1_retargeter):
    """SMPL's rest pose stored y-up but read as z-up: the body 'faces' the sky."""
    motion = HumanMotion(np.zeros((5, 22, 3)), np.zeros((5, 3)), 30.0, source="lying.npz")
    with pytest.raises(InputError, match="lying.npz: poses: .*heading.*up='y'"):
        g1_retargeter.targets(motion)


def test_cli_retarget(tmp_path, capsys):
    demo = save_amass(tmp_path / "demo.npz", arm_demo(n=30))
    out = tmp_path / "out" / "demo_g1.npz"
    assert main(["retarget", str(demo), "--robot", "g1", "--out", str(out)]) == 0
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert report["frames"] == 30 and report["joint_limit_violations"] == 0
    data = np.load(out)
    assert data["q"].shape == (30, 17) and list(data["joint_names"])[0] == "waist_yaw_joint"
    assert float(data["fps"]) == 30.0
    assert "hand error" in capsys.readouterr().out


@pytest.mark.parametrize("case", ["nan", "missing", "robot", "text"])
def test_cli_retarget_bad_input(tmp_path, capsys, case):
    demo = save_amass(tmp_path / "demo.npz", arm_demo(n=10))
    args = ["retarget", str(demo), "--out", str(tmp_path / "o.npz")]
    if case == "nan":
        data = dict(np.load(demo))
        data["poses"][3, 7] = np.nan
        write_npz_atomic(demo, **data)
    elif case == "missing":
        args[1] = str(tmp_path / "none.npz")
    elif case == "robot":
        args += ["--robot", "asimo"]
    elif case == "text":
        demo.write_text("not an archive")
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("wavesync retarget: error:") and len(err.splitlines()) == 1
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.npz"]  # nothing written, no temp files


@pytest.mark.parametrize("name", ["g1", "talos"])
def test_human_t_pose_maps_onto_the_robot_t_pose(name):
    """SMPL's rest T-pose, z-up as in AMASS: every keypoint target lands on the robot's
    own T-pose (profile [tpose]) up to the robot's link offsets, hand orientations
    exactly. A swapped axis, sign or scale would be off by tens of centimetres."""
    from wavesync_motion.mocap.smpl import default_skeleton, forward_kinematics
    from wavesync_motion.mocap.targets import compute_targets
    from wavesync_motion.robot_model.model import Robot

    robot, skeleton = Robot.load(name), default_skeleton()
    poses = np.zeros((1, 22, 3))
    poses[:, 0] = [np.pi / 2, 0.0, 0.0]
    targets = compute_targets(*forward_kinematics(poses, np.zeros((1, 3)), skeleton), skeleton, robot)
    frames = list(targets.positions)
    pos, rot = robot.frame_placements(np.asarray(robot.tpose_full)[robot.q_index], frames)
    for f, p in zip(frames, pos):
        assert np.linalg.norm(targets.positions[f][0] - p) < 0.025, f
    for f, r in targets.rotations.items():
        angle = Rotation.from_matrix(r[0].T @ rot[frames.index(f)]).magnitude()
        assert np.degrees(angle) < 0.5, f
