"""Keypoint targets: where each robot frame should be, per frame of a human motion.

:func:`compute_targets` turns SMPL joint positions [m] and orientations (z-up world,
shapes (n_frames, 22, 3) and (n_frames, 22, 3, 3)) into :class:`Targets` in the
robot's base frame: the pelvis is kept fixed, the human's heading (first frame) is
turned onto the robot's forward axis (:func:`heading_alignment`), and every limb
segment (anchor → keypoint, e.g. elbow → wrist) is scaled by the ratio of robot to
human segment lengths. Orientations are calibrated with the profile's ``tpose`` (the
robot posture matching SMPL's rest T-pose), through forward kinematics only.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from .._errors import InputError
from ..robot_model.model import Robot
from .smpl import JOINT_INDEX, Skeleton


@dataclasses.dataclass(frozen=True)
class Targets:
    """Keypoint targets in the robot's base frame.

    Attributes:
        positions: per keypoint (by robot frame name), shape (n_frames, 3) [m].
        rotations: per keypoint with an orientation task, shape (n_frames, 3, 3).
        torso: torso orientation targets, shape (n_frames, 3, 3), or None.
    """

    positions: Mapping[str, np.ndarray]
    rotations: Mapping[str, np.ndarray]
    torso: np.ndarray | None


def _basis(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Columns (forward, left, up) of a right-handed frame (forward made ⟂ up)."""
    up = up / np.linalg.norm(up)
    f = forward - up * (forward @ up)
    n = np.linalg.norm(f)
    if n < 1e-6:
        raise ValueError("forward is parallel to up")
    f = f / n
    return np.column_stack([f, np.cross(up, f), up])


#: Smallest horizontal part of the human's forward axis at the first frame for a
#: heading to exist (sin of ~6 degrees from vertical).
HEADING_MIN_HORIZONTAL = 0.1


def heading_alignment(motion_rotations: np.ndarray, robot: Robot, source: str = "motion") -> np.ndarray:
    """Rotation W (3, 3) from the (z-up) human world into the robot's base frame.

    The human's forward direction is the horizontal part of SMPL's +z axis of the
    root at the first frame; W turns it onto the robot's forward axis about up.
    """
    forward_h = motion_rotations[0, 0] @ np.array([0.0, 0.0, 1.0])
    if np.linalg.norm(forward_h[:2]) < HEADING_MIN_HORIZONTAL:
        raise InputError(source, "poses", "the body faces straight up or down at frame 0 (its root orientation "
                                          "has no heading): a y-up file? load it with up='y'")
    b_h = _basis(forward_h, np.array([0.0, 0.0, 1.0]))
    b_r = _basis(np.asarray(robot.profile.forward), np.asarray(robot.profile.up))
    return b_r @ b_h.T


def smpl_axes_in_robot(robot: Robot) -> np.ndarray:
    """M (3, 3): SMPL's rest axes (x left, y up, z forward) as robot base vectors."""
    b_r = _basis(np.asarray(robot.profile.forward), np.asarray(robot.profile.up))
    forward, left, up = b_r.T
    return np.column_stack([left, up, forward])


def compute_targets(positions: np.ndarray, rotations: np.ndarray, skeleton: Skeleton, robot: Robot,
                    source: str = "motion") -> Targets:
    """Robot keypoint targets from human joint positions/orientations (all frames).

    Args:
        positions: SMPL joint positions, shape (n_frames, 22, 3) [m], z-up world.
        rotations: SMPL joint orientations, shape (n_frames, 22, 3, 3).
        skeleton: the human's rest skeleton (for segment lengths).
        robot: the target robot.
    """
    profile = robot.profile
    w = heading_alignment(rotations, robot, source)
    m = smpl_axes_in_robot(robot)
    rel = (positions - positions[:, :1]) @ w.T                    # pelvis fixed, robot axes
    q_orient = np.einsum("ij,tkjl,ml->tkim", w, rotations, m)      # W R M^T per joint

    frames = [kp.robot for kp in profile.keypoints]
    torso_frame = profile.torso.robot if profile.torso else None
    all_frames = frames + ([torso_frame] if torso_frame else [])
    tpose = np.asarray(robot.tpose_full)[robot.q_index]
    pos_t, rot_t = robot.frame_placements(tpose, all_frames)
    pos_of = dict(zip(all_frames, pos_t))
    rot_of = dict(zip(all_frames, rot_t))
    by_human = {kp.human: kp for kp in profile.keypoints}

    out_pos: dict[str, np.ndarray] = {}
    out_rot: dict[str, np.ndarray] = {}
    torso_rot = q_orient[:, JOINT_INDEX[profile.torso.human]] if profile.torso else None

    def target(kp) -> np.ndarray:
        if kp.robot in out_pos:
            return out_pos[kp.robot]
        if kp.anchor is None:
            if torso_rot is None or torso_frame is None:
                p = np.broadcast_to(pos_of[kp.robot], rel[:, 0].shape).copy()
            else:
                pivot = pos_of[torso_frame]
                # the T-pose offset is expressed relative to the torso's T-pose orientation
                offset = rot_of[torso_frame].T @ (pos_of[kp.robot] - pivot)
                p = pivot + np.einsum("tij,jk,k->ti", torso_rot, rot_of[torso_frame], offset)
        else:
            anchor = by_human[kp.anchor]
            h_seg = skeleton.joints[JOINT_INDEX[kp.human]] - skeleton.joints[JOINT_INDEX[kp.anchor]]
            r_seg = pos_of[kp.robot] - pos_of[anchor.robot]
            scale = np.linalg.norm(r_seg) / max(float(np.linalg.norm(h_seg)), 1e-9)
            p = target(anchor) + scale * (rel[:, JOINT_INDEX[kp.human]] - rel[:, JOINT_INDEX[kp.anchor]])
        out_pos[kp.robot] = p
        return p

    for kp in profile.keypoints:
        target(kp)
        if kp.orientation_weight > 0:
            out_rot[kp.robot] = q_orient[:, JOINT_INDEX[kp.human]] @ rot_of[kp.robot]
    torso = torso_rot @ rot_of[torso_frame] if torso_rot is not None and torso_frame is not None else None
    return Targets(out_pos, out_rot, torso)
