"""Retargeting human demonstrations onto a robot with PlaCo inverse kinematics.

Pipeline per clip:

1. SMPL forward kinematics of the demonstration (:mod:`wavesync_motion.smpl`).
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

The velocity limit holds across a whole frame, not just one iteration: the solver's
``dt`` is ``1 / (fps · max_iterations)``, so the iterations of one frame together
move each joint at most ``v_max / fps``.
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

from ._errors import InputError
from ._io import atomic_path, write_json_atomic, write_npz_atomic
from .feasibility import check_limits
from .robot import Robot, native_loading, use_convex_hulls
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
    """

    joint_names: tuple[str, ...]
    q: np.ndarray
    fps: float
    source: str = ""
    profile_hash: str = ""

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
                         format=np.array(MOTION_FORMAT))


@dataclasses.dataclass(frozen=True)
class RetargetReport:
    """Quality of one retargeted clip (what ``--report`` writes).

    Errors in mm, distances in m, ratios against the robot's effective limits.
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
        for name, lo, hi, v in zip(robot.joint_names, robot.lower, robot.upper, robot.velocity_limit):
            w.set_joint_limits(name, float(lo), float(hi))
            w.set_velocity_limit(name, float(v))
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
        for kp in profile.keypoints:
            if kp.position_weight <= 0 and kp.orientation_weight <= 0:
                continue
            T = np.array(w.get_T_world_frame(kp.robot))
            if kp.orientation_weight > 0:
                task = solver.add_frame_task(kp.robot, T)
                task.configure(kp.robot, "soft", kp.position_weight, kp.orientation_weight)
            else:
                task = solver.add_position_task(kp.robot, T[:3, 3])
                task.configure(kp.robot, "soft", kp.position_weight)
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
        """Retarget one human motion; returns the joint trajectory and its report."""
        targets = self.targets(motion)
        q, reached, target_world, elapsed = self.solve_targets(targets, motion.fps)
        result = RobotMotion(self.robot.joint_names, q, motion.fps, source=motion.source,
                             profile_hash=self.robot.profile_hash)
        return result, self._report(result, target_world, reached, elapsed, motion.source)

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
        pos_world = {k: v @ R_wb.T + p_wb for k, v in targets.positions.items()}
        rot_world = {k: np.einsum("ij,tjk->tik", R_wb, v) for k, v in targets.rotations.items()}
        torso_world = np.einsum("ij,tjk->tik", R_wb, targets.torso) if targets.torso is not None else None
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

    def _report(self, result: RobotMotion, pos_world, reached, elapsed: float, source: str) -> RetargetReport:
        robot = self.robot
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
        )


def motion_limits(q: np.ndarray, fps: float, robot: Robot):
    """:func:`~.feasibility.check_limits` of a motion sampled at ``fps`` [Hz] against the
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
        See :func:`~.feasibility.self_collision_distances`, which this calls.
    """
    from .feasibility import self_collision_distances  # looked up per call (tests patch it)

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
