"""Retargeting human demonstrations onto a robot with PlaCo inverse kinematics.

Pipeline per clip:

1. SMPL forward kinematics of the demonstration (:mod:`wavesync_motion.mocap.smpl`).
2. Keypoint targets in the robot's base frame (:func:`compute_targets`): the pelvis
   is kept fixed, the human's heading (first frame) is turned onto the robot's
   forward axis, and every limb segment (anchor → keypoint, e.g. elbow → wrist) is
   scaled by the ratio of robot to human segment lengths. Orientations are
   calibrated with the profile's ``tpose`` (the robot posture matching SMPL's rest
   T-pose).
3. Per frame, a PlaCo ``KinematicsSolver`` (floating base and non-controlled joints
   masked) with soft frame tasks for the hands, soft position tasks for the
   elbows, a soft torso orientation task, a posture task toward the neutral pose,
   hard joint and velocity limits and (optionally) soft self-collision avoidance,
   warm-started from the previous frame and iterated until converged or
   :attr:`RetargetOptions.max_iterations`.

4. On a robot retargeted *to its reach* (smaller than the reference size, or the
   profile's ``retarget.fit_to_reach``), a clip whose hands miss their targets by more
   than :data:`UNREACHABLE_HAND_ERROR_FRACTION` of the arm is solved again with the
   gesture's excursions from its first frame scaled down (:data:`WORKSPACE_SCALES`)
   until the hands can follow; the report gives the scale and the similarity of the
   robot's hand paths to the demonstration's (:func:`path_similarity`).

The velocity limit holds across a whole frame, not just one iteration: the solver's
``dt`` is ``1 / (fps · max_iterations)``, so the iterations of one frame together
move each joint at most ``v_max / fps`` (times the profile's
``retarget.velocity_stretch`` for a robot too slow to follow a human at the
demonstration's speed; the library then slows the clip to its limits).
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .._io import atomic_path, write_json_atomic, write_npz_atomic
from ..checks.limit_checks import check_limits
from ..robot_model.robot import Robot, native_loading, use_convex_hulls
from .smpl import (
    JOINT_INDEX,
    HumanMotion,
    Skeleton,
    _open_npz,
    default_skeleton,
    forward_kinematics,
    load_amass,
    read_frames,
    read_rate,
    skeleton_from_model,
)

logger = logging.getLogger(__name__)

#: Format tag of robot motion files written by this module.
MOTION_FORMAT = "wavesync-robot-motion/1"

#: Arm length [m] (shoulder to hand at the T-pose) that profile task weights and the
#: reach thresholds are written for: about the G1's (0.41 m). Robots with shorter arms
#: have their position weights scaled up (:func:`size_scaling`) and, by default, are
#: retargeted to their reach.
REFERENCE_ARM_LENGTH_M = 0.40

#: A clip's hands miss their targets when the 95th percentile of the IK hand position
#: error exceeds this fraction of the robot's arm length (61 mm on the G1, 95 mm on
#: TALOS, 44 mm on iCub). The gesture library rejects such a clip as unreachable; a
#: robot retargeted to its reach first scales the gesture down.
UNREACHABLE_HAND_ERROR_FRACTION = 0.15

#: Amplitude scales tried in turn on a robot retargeted to its reach, without the hand
#: orientation tasks (a small robot's wrist ranges are the first to run out, and the
#: IK then trades hand position for hand attitude): the keypoint targets' excursions
#: from their first frame (the rest pose the clip starts from) are multiplied by the
#: scale. The first scale whose hand error p95 is within the unreachable threshold is
#: kept.
WORKSPACE_SCALES = (1.0, 0.85, 0.7, 0.55, 0.4)

#: A robot retargeted to its reach is held this far [rad] inside its effective limits:
#: its joints sit at their limits for whole clips (an idle iCub arm on its shoulder
#: pitch stop). A DMP whose start lies on a limit, once its 9 stored digits round it a
#: hair outside, leaves no room for a style (every rollout is infeasible), and one
#: that ripples along a limit (it reproduces the clip to ~1 % of the joint's range)
#: leaves the composer none: 0.02 rad is about that ripple on a 2 rad range.
LIMIT_HOLD_OFF_RAD = 0.02

#: A joint is "at its limit" in a frame when within this distance [rad] of an
#: effective limit (the report's ``limiting_joints``).
AT_LIMIT_RAD = 0.01

#: A joint is reported as limiting when it sits at a limit in at least this fraction
#: of the frames.
LIMITING_FRAME_FRACTION = 0.05

#: Report fields of the reach-aware retargeting, recorded in a library only for robots
#: retargeted to their reach (so the G1 and TALOS libraries built before them stay
#: current).
REACH_REPORT_FIELDS = ("similarity", "amplitude_ratio", "workspace_scale", "hand_orientation", "limiting_joints",
                       "calibration")


@dataclasses.dataclass(frozen=True)
class SizeScaling:
    """How a robot's size scales the retargeting's tasks and thresholds.

    Attributes:
        arm_length_m: shoulder-to-hand distance at the T-pose [m].
        factor: ``max(1, REFERENCE_ARM_LENGTH_M / arm_length_m)`` (1 for the G1 and
            larger robots).
        unreachable_hand_error_m: the hand error p95 above which the hands miss
            their targets, ``UNREACHABLE_HAND_ERROR_FRACTION * arm_length_m`` [m].
    """

    arm_length_m: float
    factor: float
    unreachable_hand_error_m: float

    @property
    def position_weight_factor(self) -> float:
        """Multiplier of the profile's position weights [1/m]: ``factor ** 2``.

        PlaCo weighs a soft task's squared residual, so a weight w on a robot whose arm
        is k times shorter than the reference's, times k², makes an error of one
        percent of the arm cost what it costs on the reference robot (relative to the
        orientation [1/rad] and posture tasks, which do not depend on size).
        """
        return self.factor ** 2

    @property
    def small(self) -> bool:
        """True for robots with arms shorter than :data:`REFERENCE_ARM_LENGTH_M`."""
        return self.factor > 1.0


def size_scaling(arm_length_m: float, fraction: float = UNREACHABLE_HAND_ERROR_FRACTION) -> SizeScaling:
    """The :class:`SizeScaling` of a robot whose arm is ``arm_length_m`` [m] long.

    Raises:
        ValueError: a non-positive or non-finite arm length.
    """
    if not (np.isfinite(arm_length_m) and arm_length_m > 0):
        raise ValueError(f"arm length must be a positive length [m], got {arm_length_m}")
    factor = max(1.0, REFERENCE_ARM_LENGTH_M / float(arm_length_m))
    return SizeScaling(float(arm_length_m), float(factor), float(fraction * arm_length_m))


def arm_length(robot: Robot) -> float:
    """Shoulder-to-hand distance [m] at the T-pose, mean over the arms with keypoints
    (``inf`` without shoulder and wrist keypoints)."""
    by_human = {kp.human: kp.robot for kp in robot.profile.keypoints}
    q_t = np.asarray(robot.tpose_full)[robot.q_index]
    lengths = []
    for side in ("left", "right"):
        if f"{side}_shoulder" in by_human and f"{side}_wrist" in by_human:
            p, _ = robot.frame_placements(q_t, [by_human[f"{side}_shoulder"], by_human[f"{side}_wrist"]])
            lengths.append(float(np.linalg.norm(p[1] - p[0])))
    return float(np.mean(lengths)) if lengths else float("inf")


def fits_to_reach(robot: Robot) -> bool:
    """Whether ``robot`` is retargeted to its reach: the profile's
    ``retarget.fit_to_reach`` when set, else True for robots smaller than the reference."""
    setting = robot.profile.fit_to_reach
    if setting is not None:
        return bool(setting)
    length = arm_length(robot)
    return bool(np.isfinite(length) and size_scaling(length).small)


def path_similarity(demo: Mapping[str, np.ndarray], reached: Mapping[str, np.ndarray]) -> float:
    """Similarity of the robot's hand paths to the demonstration's, in [-1, 1].

    The correlation of the centred paths: with ``a`` the demonstration's hand
    positions minus their mean over the clip and ``b`` the reached ones (each of shape
    (n_frames, 3) [m] per hand, hands concatenated), ``Σ a·b / (|a| |b|)``. It does
    not change when the robot's path is shifted or uniformly scaled (a smaller copy of
    the gesture scores 1) and falls as the shape departs; hands weigh by how much
    they move. 1 for a demonstration that does not move.

    Args:
        demo, reached: per hand frame, shape (n_frames, 3) [m], the same keys.
    """
    a = np.concatenate([demo[k] - demo[k].mean(axis=0) for k in demo])
    b = np.concatenate([reached[k] - reached[k].mean(axis=0) for k in demo])
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < 1e-9:
        return 1.0
    if nb < 1e-12:
        return 0.0
    return float(np.sum(a * b) / (na * nb))


#: Seeded random configurations used to measure each arm's reach (:func:`arm_reach`).
REACH_SAMPLES = 4000
#: Hand targets are kept this far inside the measured reach shell (fraction of its
#: inner and outer radius).
REACH_SHELL_MARGIN = 0.03


def arm_reach(robot: Robot, samples: int = REACH_SAMPLES, seed: int = 0) -> dict[str, tuple[str, float, float]]:
    """Per hand frame, ``(shoulder frame, r_min, r_max)``: the closest and farthest the
    hand comes to its shoulder [m] over ``samples`` seeded random configurations of the
    controlled joints within their effective limits (an elbow that stops at 106° keeps
    the hand 0.17 m from an iCub shoulder). Deterministic."""
    by_human = {kp.human: kp.robot for kp in robot.profile.keypoints}
    pairs = [(by_human[f"{side}_wrist"], by_human[f"{side}_shoulder"]) for side in ("left", "right")
             if f"{side}_wrist" in by_human and f"{side}_shoulder" in by_human]
    if not pairs:
        return {}
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower, robot.upper, size=(samples, robot.n_joints))
    frames = [f for pair in pairs for f in pair]
    pos, _ = robot.frame_placements(q, frames)
    out = {}
    for k, (hand, shoulder) in enumerate(pairs):
        r = np.linalg.norm(pos[:, 2 * k] - pos[:, 2 * k + 1], axis=1)
        out[hand] = (shoulder, float(r.min()), float(r.max()))
    return out


def clamp_to_reach(targets: Targets, reach: Mapping[str, tuple[str, float, float]],
                   margin: float = REACH_SHELL_MARGIN) -> Targets:
    """``targets`` with each hand's distance from its shoulder target kept inside the
    arm's reach shell ``[r_min (1 + margin), r_max (1 - margin)]``, direction kept.

    Args:
        reach: per hand frame ``(shoulder frame, r_min, r_max)`` [m] (:func:`arm_reach`).
    """
    positions = dict(targets.positions)
    for hand, (shoulder, r_min, r_max) in reach.items():
        if hand not in positions or shoulder not in positions:
            continue
        d = positions[hand] - positions[shoulder]
        r = np.linalg.norm(d, axis=1, keepdims=True)
        r_c = np.clip(r, r_min * (1 + margin), r_max * (1 - margin))
        positions[hand] = positions[shoulder] + d * (r_c / np.maximum(r, 1e-12))
    return Targets(positions, targets.rotations, targets.torso)


def scale_targets(targets: Targets, scale: float) -> Targets:
    """``targets`` with every keypoint's excursion from its first frame times ``scale``.

    Positions become ``p[0] + scale * (p[t] - p[0])``; orientations and the torso are
    unchanged (the hands keep their attitude, the gesture shrinks toward its rest).
    """
    if scale == 1.0:
        return targets
    positions = {k: v[:1] + scale * (v - v[:1]) for k, v in targets.positions.items()}
    return Targets(positions, targets.rotations, targets.torso)


@dataclasses.dataclass(frozen=True)
class RetargetOptions:
    """Settings of :class:`Retargeter`.

    Attributes:
        self_collision: enable PlaCo's soft self-collision avoidance.
        collision_weight: weight of that soft constraint (large: it dominates the
            tracking tasks).
        max_iterations: solver iterations per frame (the velocity budget of a frame
            is split over them). Always all of them: an early exit on "moved less
            than a threshold" is a discontinuity that turns last-bit rounding
            differences between CPUs into 1e-3 rad differences (docs/determinism.md).
        first_frame_iterations: iterations for the first frame, solved without the
            velocity limit (the robot starts from its neutral pose).
        height_m: body height of the default anthropometric skeleton [m].
        smpl_model: optional SMPL model ``.npz`` for exact joints from ``betas``.
    """

    self_collision: bool = True
    collision_weight: float = 1000.0
    max_iterations: int = 3
    first_frame_iterations: int = 100
    height_m: float = 1.70
    smpl_model: str | None = None


@dataclasses.dataclass(frozen=True)
class RobotMotion:
    """A robot joint-space motion.

    Attributes:
        joint_names: joints in column order.
        q: joint angles, shape (n_frames, n_joints) [rad].
        fps: frame rate [Hz].
        source: the demonstration it came from.
        profile_hash: hash of the robot profile and URDF it was made for.
        robot: the robot's name ("" when unknown).
        robot_profile: the path of its profile ("" when unknown); with the hash, it
            lets a reader of the saved file load the robot without being told
            (:func:`~wavesync_motion.robot_model.robot.recorded_robot`).
    """

    joint_names: tuple[str, ...]
    q: np.ndarray
    fps: float
    source: str = ""
    profile_hash: str = ""
    robot: str = ""
    robot_profile: str = ""

    def __post_init__(self):
        q = np.array(self.q, dtype=float)
        q.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "joint_names", tuple(self.joint_names))

    @property
    def duration_s(self) -> float:
        """Duration of the motion [s]: (n_frames - 1) / fps."""
        return (self.q.shape[0] - 1) / self.fps

    def save(self, path: str | os.PathLike) -> None:
        """Write the motion ``.npz`` atomically (deterministic bytes)."""
        write_npz_atomic(path, joint_names=np.array(self.joint_names), q=self.q, fps=np.float64(self.fps),
                         source=np.array(self.source), profile_hash=np.array(self.profile_hash),
                         robot=np.array(self.robot), robot_profile=np.array(self.robot_profile),
                         format=np.array(MOTION_FORMAT))


@dataclasses.dataclass(frozen=True)
class RetargetReport:
    """Quality of one retargeted clip (what ``--report`` writes).

    Errors in mm, distances in m, ratios against the robot's effective limits. The
    hand and elbow errors are against the targets the IK tracked (scaled by
    ``workspace_scale`` on a robot retargeted to its reach); ``similarity``
    (:func:`path_similarity`) and ``amplitude_ratio`` (RMS excursion of the reached
    hand paths over the demonstration's, both at robot scale) compare with the
    unscaled demonstration. ``limiting_joints``: joint → ``{"limit": "lower"|"upper",
    "frames_fraction"}`` for joints at a limit in at least
    :data:`LIMITING_FRAME_FRACTION` of the frames. ``hand_orientation``: false when
    the hand orientation tasks were given up. ``calibration``: what the T-pose
    calibration did (:meth:`~.robot.TposeCalibration.to_json`). ``max_torque_ratio``:
    max |tau| / effort limit of the retargeted motion at the demonstration's rate (RNEA
    on finite differences, :mod:`.dynamics`; 0 without effort limits), peaking at
    ``torque_joint`` at ``torque_time_s`` [s] (:data:`TORQUE_FIELDS`).
    """

    frames: int
    solve_fps: float
    hand_position_error_mm: Mapping[str, float]
    elbow_position_error_mm: Mapping[str, float]
    joint_limit_violations: int
    max_velocity_ratio: float
    max_acceleration_ratio: float
    min_self_distance_m: float | None
    self_collision_frames: int | None
    source: str = ""
    robot: str = ""
    similarity: float = 1.0
    amplitude_ratio: float = 1.0
    workspace_scale: float = 1.0
    hand_orientation: bool = True
    limiting_joints: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    calibration: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    max_torque_ratio: float | None = None
    torque_joint: str = ""
    torque_time_s: float | None = None

    def to_json(self) -> dict[str, Any]:
        """The report as a JSON-ready dict."""
        return dataclasses.asdict(self)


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


#: IK targets are rounded to multiples of this before PlaCo sees them [m, or unit-free
#: for rotation-matrix entries]: 2**-30, about 0.93 nm.
TARGET_GRID = 2.0 ** -30


def on_target_grid(x: np.ndarray) -> np.ndarray:
    """``x`` rounded to the nearest multiple of :data:`TARGET_GRID` (any shape).

    The targets come out of numpy products whose last bit depends on the BLAS
    kernel (OpenBLAS picks it by CPU), and PlaCo's self-collision constraint can
    amplify a last-bit difference into 1e-3 rad on a robot whose hands work near its
    body. On the grid, two kernels' targets are the same numbers unless a value lies
    within a rounding error of a grid midpoint (about one value in 10**7), so the
    IK, which runs in PlaCo's own code, gives the same joint angles. Multiplying by a
    power of two is exact, so the rounding itself is the same everywhere; the
    change it makes (< 0.5 nm, < 5e-10 in a rotation entry) is far below anything
    the IK resolves.
    """
    return np.round(np.asarray(x, dtype=float) / TARGET_GRID) * TARGET_GRID


@contextlib.contextmanager
def _quiet_native_output():
    """Silence what C++ code writes to stdout/stderr (file descriptors 1 and 2)."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved + [devnull]:
            os.close(fd)


class Retargeter:
    """PlaCo IK retargeting of human motions onto one robot.

    Build once per robot (loading the URDF and meshes takes about a second), then
    call :meth:`retarget` for each clip.
    """

    def __init__(self, robot: Robot, options: RetargetOptions = RetargetOptions()):
        import placo

        self.robot = robot
        self.options = options
        # PlaCo reads the URDF with every mesh path made absolute by the shared resolver
        # (robot.resolve_mesh), so it finds the same files as the collision model and
        # the preview; a missing mesh is a one-line ProfileError before PlaCo runs.
        urdf_text = robot.resolved_urdf()
        with native_loading(robot.profile.path, "urdf", f"PlaCo cannot load {robot.urdf_path}"), \
                _quiet_native_output():  # PlaCo prints its all-pairs neutral contacts
            self.wrapper = placo.RobotWrapper(str(robot.urdf_path), 0, urdf_text)
        w = self.wrapper
        model = w.model
        self._idx = np.array([model.joints[model.getJointId(n)].idx_q for n in robot.joint_names])
        #: Whether clips are retargeted to the robot's reach (see :func:`fits_to_reach`).
        self.fit_to_reach = fits_to_reach(robot)
        #: How far [rad] the IK keeps inside the effective limits (:data:`LIMIT_HOLD_OFF_RAD`
        #: on a robot retargeted to its reach, else 0), at most a quarter of a joint's range.
        self.hold_off_rad = LIMIT_HOLD_OFF_RAD if self.fit_to_reach else 0.0
        for name, lo, hi, v in zip(robot.joint_names, robot.lower, robot.upper, robot.velocity_limit):
            hold = min(self.hold_off_rad, 0.25 * float(hi - lo))
            w.set_joint_limits(name, float(lo) + hold, float(hi) - hold)
            w.set_velocity_limit(name, float(v) * robot.profile.velocity_stretch)
        self._collision_pairs: tuple[tuple[str, str], ...] = ()
        if options.self_collision:
            self._collision_pairs = robot.collision_pairs
            with native_loading(robot.profile.path, "urdf", f"cannot load the collision meshes of {robot.urdf_path}"):
                use_convex_hulls(self.wrapper.collision_model)
            with tempfile.TemporaryDirectory() as tmp:
                pairs_file = Path(tmp) / "pairs.json"
                pairs_file.write_text(json.dumps([list(p) for p in self._collision_pairs]))
                w.load_collision_pairs(str(pairs_file))
        self._full_names = [model.names[i] for i in range(2, model.njoints)]  # skip universe + floating base
        length = arm_length(robot)
        #: How the robot's size scales weights and thresholds (see :func:`size_scaling`).
        self.scaling = size_scaling(length) if np.isfinite(length) else SizeScaling(length, 1.0, float("inf"))
        #: Per hand frame ``(shoulder frame, r_min, r_max)`` [m] (:func:`arm_reach`), when fitting.
        self.reach = arm_reach(robot) if self.fit_to_reach else {}
        self._build_solver()

    def _reset_state(self) -> None:
        w = self.wrapper
        w.set_T_world_fbase(np.eye(4))
        full = self.robot.neutral_full
        model = self.robot.model
        for name in self._full_names:
            w.set_joint(name, float(full[model.joints[model.getJointId(name)].idx_q]))
        w.update_kinematics()

    def _build_solver(self) -> None:
        import placo

        robot, w, opt = self.robot, self.wrapper, self.options
        profile = robot.profile
        self._reset_state()
        solver = placo.KinematicsSolver(w)
        solver.mask_fbase(True)
        controlled = set(robot.joint_names)
        for name in self._full_names:
            if name not in controlled:
                solver.mask_dof(name)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(True)
        self.T_world_base = np.array(w.get_T_world_frame(profile.base_frame))
        self.tasks: dict[str, Any] = {}
        k = self.scaling.position_weight_factor   # 1 for robots at or above the reference size
        for kp in profile.keypoints:
            if kp.position_weight <= 0 and kp.orientation_weight <= 0:
                continue
            T = np.array(w.get_T_world_frame(kp.robot))
            if kp.orientation_weight > 0:
                task = solver.add_frame_task(kp.robot, T)
                task.configure(kp.robot, "soft", kp.position_weight * k, kp.orientation_weight)
            else:
                task = solver.add_position_task(kp.robot, T[:3, 3])
                task.configure(kp.robot, "soft", kp.position_weight * k)
            self.tasks[kp.robot] = task
        self.torso_task = None
        if profile.torso is not None and profile.torso.orientation_weight > 0:
            R = np.array(w.get_T_world_frame(profile.torso.robot))[:3, :3]
            self.torso_task = solver.add_orientation_task(profile.torso.robot, R)
            self.torso_task.configure("torso", "soft", profile.torso.orientation_weight)
        if profile.posture_weight > 0:
            posture = solver.add_joints_task()
            posture.set_joints({n: float(v) for n, v in zip(robot.joint_names, robot.neutral)})
            posture.configure("posture", "soft", profile.posture_weight)
        if profile.regularization > 0:
            solver.add_regularization_task(profile.regularization)
        if opt.self_collision:
            constraint = solver.add_avoid_self_collisions_constraint()
            constraint.configure("self_collisions", "soft", opt.collision_weight)
            constraint.self_collisions_margin = profile.collisions.margin_m
            constraint.self_collisions_trigger = max(0.05, 3 * profile.collisions.margin_m)
        self.solver = solver

    # ------------------------------------------------------------------ solve
    def _skeleton(self, motion: HumanMotion) -> Skeleton:
        if self.options.smpl_model:
            return skeleton_from_model(self.options.smpl_model, motion.betas)
        return default_skeleton(self.options.height_m)

    def targets(self, motion: HumanMotion) -> Targets:
        """Robot-frame keypoint targets of ``motion`` (see :func:`compute_targets`)."""
        motion = motion.to_z_up()
        skeleton = self._skeleton(motion)
        positions, rotations = forward_kinematics(motion.poses, motion.trans, skeleton)
        return compute_targets(positions, rotations, skeleton, self.robot, motion.source)

    def retarget(self, motion: HumanMotion) -> tuple[RobotMotion, RetargetReport]:
        """Retarget one human motion; returns the joint trajectory and its report.

        On a robot retargeted to its reach (:attr:`fit_to_reach`), the hand targets
        are kept in the arm's reach shell (:func:`clamp_to_reach`); a clip whose hand
        error p95 then exceeds the unreachable threshold is solved again without the
        hand orientation tasks, with its targets scaled by each of
        :data:`WORKSPACE_SCALES` in turn (:func:`scale_targets`); the first solve
        within the threshold is kept, else the one with the smallest hand error (the
        library then rejects it, naming what stops the hands).
        """
        targets = self.targets(motion)
        demo_world = self._world_positions(targets)
        scale = 1.0
        hand_orientation = True
        if not self.fit_to_reach:
            q, reached, target_world, elapsed = self.solve_targets(targets, motion.fps)
        else:
            q, reached, target_world, elapsed = self.solve_targets(clamp_to_reach(targets, self.reach), motion.fps)
            best = (self._hand_p95(reached, target_world), 1.0, True, q, reached, target_world)
            try:
                for s in WORKSPACE_SCALES:   # the hand attitude goes first, then the amplitude
                    if best[0] <= self.scaling.unreachable_hand_error_m:
                        break
                    self._hand_orientation_tasks(False)
                    q_s, reached_s, world_s, el = self.solve_targets(clamp_to_reach(scale_targets(targets, s),
                                                                                    self.reach), motion.fps)
                    elapsed += el
                    err = self._hand_p95(reached_s, world_s)
                    logger.debug("%s: workspace scale %.2f: hand p95 %.1f mm", motion.source, s, err * 1000)
                    if err < best[0]:
                        best = (err, s, False, q_s, reached_s, world_s)
            finally:
                self._hand_orientation_tasks(True)
            _, scale, hand_orientation, q, reached, target_world = best
        result = RobotMotion(self.robot.joint_names, q, motion.fps, source=motion.source,
                             profile_hash=self.robot.profile_hash, robot=self.robot.name,
                             robot_profile=str(self.robot.profile.path))
        return result, self._report(result, target_world, reached, elapsed, motion.source, demo_world, scale,
                                    hand_orientation)

    def _hand_orientation_tasks(self, on: bool) -> None:
        """Switch the orientation part of the hand frame tasks on (profile weights) or off."""
        k = self.scaling.position_weight_factor
        for kp in self.robot.profile.keypoints:
            if kp.orientation_weight > 0 and kp.robot in self.tasks:
                self.tasks[kp.robot].configure(kp.robot, "soft", kp.position_weight * k,
                                               kp.orientation_weight if on else 0.0)

    def _world_positions(self, targets: Targets) -> dict[str, np.ndarray]:
        """The task frames' target positions in PlaCo's world frame, (n_frames, 3) [m]."""
        R_wb, p_wb = self.T_world_base[:3, :3], self.T_world_base[:3, 3]
        return {k: targets.positions[k] @ R_wb.T + p_wb for k in self.tasks}

    def _hand_frames(self) -> list[str]:
        return [kp.robot for kp in self.robot.profile.keypoints
                if kp.human.endswith("wrist") and kp.robot in self.tasks]

    def _hand_p95(self, reached, target_world) -> float:
        """95th percentile of the hand position error over hands and frames [m]."""
        hands = self._hand_frames()
        if not hands:
            return 0.0
        return float(np.percentile(np.concatenate([np.linalg.norm(reached[f] - target_world[f], axis=1)
                                                   for f in hands]), 95))

    def solve_targets(self, targets: Targets, fps: float):
        """Track keypoint targets (robot base frame) frame by frame.

        Args:
            targets: per-frame keypoint targets (see :func:`compute_targets`).
            fps: their frame rate [Hz] (sets the per-frame velocity budget).

        Returns:
            ``(q, reached, targets_world, seconds)``: joint angles (n_frames, n) [rad],
            the reached position of each task frame (n_frames, 3) [m] and its target,
            both in PlaCo's world frame, and the solve time [s].
        """
        robot, w, solver, opt = self.robot, self.wrapper, self.solver, self.options
        n = len(next(iter(targets.positions.values())))
        R_wb, p_wb = self.T_world_base[:3, :3], self.T_world_base[:3, 3]
        # on a fixed grid: PlaCo then receives the same numbers on any BLAS kernel (see on_target_grid)
        pos_world = {k: on_target_grid(v @ R_wb.T + p_wb) for k, v in targets.positions.items()}
        rot_world = {k: on_target_grid(np.einsum("ij,tjk->tik", R_wb, v)) for k, v in targets.rotations.items()}
        torso_world = (on_target_grid(np.einsum("ij,tjk->tik", R_wb, targets.torso)) if targets.torso is not None
                       else None)
        if self.torso_task is not None and torso_world is None:
            raise InputError("targets", "torso",
                             "the robot profile has a torso task but the targets have no torso rotation")
        self._reset_state()
        q_out = np.empty((n, robot.n_joints))
        reached = {k: np.empty((n, 3)) for k in self.tasks}
        idx = self._idx
        T = np.eye(4)
        solver.dt = 1.0 / (fps * opt.max_iterations)
        t0 = time.perf_counter()
        for t in range(n):
            for name, task in self.tasks.items():
                if name in rot_world:
                    T[:3, :3] = rot_world[name][t]
                    T[:3, 3] = pos_world[name][t]
                    task.T_world_frame = T
                else:
                    task.target_world = pos_world[name][t]
            if self.torso_task is not None and torso_world is not None:
                self.torso_task.R_world_frame = torso_world[t]
            first = t == 0
            solver.enable_velocity_limits(not first)
            for _ in range(opt.first_frame_iterations if first else opt.max_iterations):
                solver.solve(True)
                w.update_kinematics()
            q_out[t] = w.state.q[idx]
            for name in self.tasks:
                reached[name][t] = w.get_T_world_frame(name)[:3, 3]
        elapsed = time.perf_counter() - t0
        return q_out, reached, {k: pos_world[k] for k in self.tasks}, elapsed

    def _report(self, result: RobotMotion, pos_world, reached, elapsed: float, source: str,
                demo_world=None, scale: float = 1.0, hand_orientation: bool = True) -> RetargetReport:
        robot = self.robot
        demo_world = pos_world if demo_world is None else demo_world
        hands = [kp.robot for kp in robot.profile.keypoints if kp.human.endswith("wrist") and kp.robot in reached]
        elbows = [kp.robot for kp in robot.profile.keypoints if kp.human.endswith("elbow") and kp.robot in reached]

        def errors(frames: list[str]) -> np.ndarray:
            if not frames:
                return np.zeros(1)
            return np.concatenate([np.linalg.norm(reached[f] - pos_world[f], axis=1) for f in frames]) * 1000.0

        hand, elbow = errors(hands), errors(elbows)
        ratios = motion_limits(result.q, result.fps, robot)
        distances = None
        colliding = None
        if self.options.self_collision:
            d = self_distances(robot, result.q, self._collision_pairs)
            distances = float(d.min()) if d.size else None
            colliding = int(np.sum(d < 0.0)) if d.size else 0
        return RetargetReport(
            frames=int(result.q.shape[0]),
            solve_fps=float(result.q.shape[0] / max(elapsed, 1e-9)),
            hand_position_error_mm={"mean": float(hand.mean()), "median": float(np.median(hand)),
                                    "p95": float(np.percentile(hand, 95)), "max": float(hand.max())},
            elbow_position_error_mm={"mean": float(elbow.mean()), "max": float(elbow.max())},
            joint_limit_violations=robot.limit_report(result.q).violations,
            max_velocity_ratio=ratios.max_velocity_ratio,
            max_acceleration_ratio=ratios.max_acceleration_ratio,
            min_self_distance_m=distances,
            self_collision_frames=colliding,
            source=source,
            robot=robot.name,
            similarity=path_similarity({f: demo_world[f] for f in hands}, {f: reached[f] for f in hands})
            if hands else 1.0,
            amplitude_ratio=_amplitude_ratio({f: demo_world[f] for f in hands}, {f: reached[f] for f in hands}),
            workspace_scale=float(scale),
            hand_orientation=bool(hand_orientation),
            limiting_joints=limiting_joints(robot, result.q, self.hold_off_rad),
            **_torque_fields(robot, result.q, result.fps),
            calibration=robot.calibration.to_json(),
        )


def _amplitude_ratio(demo: Mapping[str, np.ndarray], reached: Mapping[str, np.ndarray]) -> float:
    """RMS excursion (about the mean) of the reached hand paths over the demonstration's."""
    if not demo:
        return 1.0
    na = float(np.linalg.norm(np.concatenate([v - v.mean(axis=0) for v in demo.values()])))
    nb = float(np.linalg.norm(np.concatenate([reached[k] - reached[k].mean(axis=0) for k in demo])))
    return nb / na if na > 1e-9 else 1.0


def limiting_joints(robot: Robot, q: np.ndarray, hold_off_rad: float = 0.0) -> dict[str, dict[str, Any]]:
    """Joints that sit at an effective position limit (within :data:`AT_LIMIT_RAD` of
    the limit moved ``hold_off_rad`` [rad] inside) in at least
    :data:`LIMITING_FRAME_FRACTION` of the frames of ``q`` (n_frames, n) [rad].

    Returns:
        ``{joint: {"limit": "lower"|"upper", "frames_fraction": f}}``, most limited first.
    """
    q = np.asarray(q, dtype=float)
    near = AT_LIMIT_RAD + hold_off_rad
    low = np.mean(q <= robot.lower + near, axis=0)
    high = np.mean(q >= robot.upper - near, axis=0)
    out = []
    for k, name in enumerate(robot.joint_names):
        side, frac = ("upper", high[k]) if high[k] >= low[k] else ("lower", low[k])
        if frac >= LIMITING_FRAME_FRACTION:
            out.append((-float(frac), name, side))
    return {name: {"limit": side, "frames_fraction": -f} for f, name, side in sorted(out)}


def describe_limits(limiting: Mapping[str, Mapping[str, Any]], n: int = 3) -> str:
    """``"l_elbow at its upper limit in 40% of the frames, ..."`` (the ``n`` most limited)."""
    parts = [f"{name} at its {v['limit']} limit in {v['frames_fraction']:.0%} of the frames"
             for name, v in list(limiting.items())[:n]]
    return ", ".join(parts) if parts else "no joint at its limits (the IK trades the hand target for the " \
                                          "other tasks and self-collision avoidance)"


#: The :class:`RetargetReport` fields of the torque check.
TORQUE_FIELDS = ("max_torque_ratio", "torque_joint", "torque_time_s")


def _torque_fields(robot: Robot, q: np.ndarray, fps: float) -> dict[str, Any]:
    """The :data:`TORQUE_FIELDS` of a motion sampled at ``fps`` [Hz]."""
    t = np.arange(np.asarray(q).shape[0]) / float(fps)
    rep = robot.torque_model.report(t, q)
    return {"max_torque_ratio": rep.max_torque_ratio, "torque_joint": rep.joint,
            "torque_time_s": rep.time_s if rep.joint else None}


def motion_limits(q: np.ndarray, fps: float, robot: Robot):
    """:func:`~.limit_checks.check_limits` of a motion sampled at ``fps`` [Hz] against the
    robot's effective limits (positions, finite-difference velocity/acceleration ratios)."""
    q = np.asarray(q, dtype=float)
    t = np.arange(q.shape[0]) / float(fps)
    return check_limits(t, q, robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit,
                        robot.joint_names)


def self_distances(robot: Robot, q: np.ndarray, pairs=None) -> np.ndarray:
    """Minimum distance over the curated collision pairs per frame.

    Args:
        q: controlled joint angles, shape (n_frames, n) [rad].
        pairs: link pairs (default: ``robot.collision_pairs``).

    Returns:
        shape (n_frames,) [m]; negative values are penetrations (convex hulls).
        See :func:`~.self_collision.self_collision_distances`, which this calls.
    """
    from ..checks.self_collision import self_collision_distances  # looked up per call (tests patch it)

    return self_collision_distances(robot, q, pairs)


# ---------------------------------------------------------------- robot-space
def load_robot_motion(path: str | os.PathLike, robot: Robot) -> tuple[RobotMotion, dict[str, Any]]:
    """Load and validate a robot-space clip (``joint_names``, ``q`` (T, n), ``fps``).

    Unknown joints are an error naming them; controlled joints the clip lacks take
    the neutral pose; frames outside the effective position limits are *reported*
    in the returned dict (never silently clamped).
    """
    path = Path(path)
    data = _open_npz(path)
    for key in ("joint_names", "q", "fps"):
        if key not in data:
            raise InputError(path, key, "missing (a robot-space clip needs joint_names, q and fps)")
    try:
        raw_names = np.asarray(data["joint_names"])
    except (ValueError, TypeError) as exc:   # e.g. an object array (allow_pickle=False)
        raise InputError(path, "joint_names", f"unreadable ({exc})") from None
    if raw_names.dtype.kind not in "US" or raw_names.ndim != 1:
        raise InputError(path, "joint_names", f"expected a vector of strings, got dtype {raw_names.dtype} "
                                              f"shape {raw_names.shape}")
    names = [n.decode() if isinstance(n, bytes) else str(n) for n in raw_names.tolist()]
    q = read_frames(data, path, "q")
    if q.shape[1] != len(names):
        raise InputError(path, "q", f"expected shape (n_frames, {len(names)}), got {q.shape}")
    fps = read_rate(data, path, "fps")
    full = robot.complete(names, q, source=str(path))
    missing = [n for n in robot.joint_names if n not in names]
    limits = robot.limit_report(full)
    info = {"missing_joints": missing, "limit_violations": limits}
    if limits.violations:
        logger.warning("%s: %d joint values outside %s's limits (frames %s..., joints %s); not clamped",
                       path, limits.violations, robot.name, list(limits.frames[:5]), ", ".join(limits.joints))
    return RobotMotion(robot.joint_names, full, fps, source=str(path), profile_hash=robot.profile_hash), info


def retarget_file(demo: str | os.PathLike, robot: Robot, out: str | os.PathLike,
                  report_path: str | os.PathLike | None = None,
                  options: RetargetOptions = RetargetOptions(),
                  retargeter: Retargeter | None = None) -> RetargetReport:
    """Retarget a demonstration file and write the motion ``.npz`` and report JSON.

    Both outputs are written atomically, and only after the whole clip succeeded.
    """
    motion = load_amass(demo)
    retargeter = retargeter or Retargeter(robot, options)
    result, report = retargeter.retarget(motion)
    out = Path(out)
    report_path = Path(report_path) if report_path else out.with_suffix(".report.json")
    # both written in full before either is renamed into place
    with atomic_path(out) as tmp_motion, atomic_path(report_path) as tmp_report:
        result.save(tmp_motion)
        write_json_atomic(tmp_report, report.to_json())
    return report
