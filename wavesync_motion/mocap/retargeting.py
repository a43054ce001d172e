"""Retargeting human demonstrations onto a robot with PlaCo inverse kinematics.

Pipeline per clip:

1. SMPL forward kinematics of the demonstration (:mod:`wavesync_motion.mocap.smpl`).
2. Keypoint targets in the robot's base frame (:func:`~.targets.compute_targets`): the pelvis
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
   than :data:`~.reach.UNREACHABLE_HAND_ERROR_FRACTION` of the arm is solved again with the
   gesture's excursions from its first frame scaled down (:data:`~.reach.WORKSPACE_SCALES`)
   until the hands can follow (:mod:`.reach`); the report gives the scale and the
   similarity of the robot's hand paths to the demonstration's
   (:func:`~.quality.path_similarity`).

5. The clip's quality report (:mod:`.quality`), and the motion in the robot's joint
   space (:class:`~.robot_motion.RobotMotion`).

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
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .._io import atomic_path, write_json_atomic
from ..robot_model.collision import use_convex_hulls
from ..robot_model.meshes import native_loading
from ..robot_model.model import Robot
from .quality import RetargetReport, retarget_report
from .reach import (
    LIMIT_HOLD_OFF_RAD,
    WORKSPACE_SCALES,
    SizeScaling,
    arm_length,
    arm_reach,
    clamp_to_reach,
    fits_to_reach,
    scale_targets,
    size_scaling,
)
from .robot_motion import RobotMotion
from .smpl import HumanMotion, Skeleton, default_skeleton, forward_kinematics, load_amass, skeleton_from_model
from .targets import Targets, compute_targets

logger = logging.getLogger(__name__)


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
        # (meshes.resolve_mesh), so it finds the same files as the collision model and
        # the preview; a missing mesh is a one-line ProfileError before PlaCo runs.
        urdf_text = robot.resolved_urdf()
        with native_loading(robot.profile.path, "urdf", f"PlaCo cannot load {robot.urdf_path}"), \
                _quiet_native_output():  # PlaCo prints its all-pairs neutral contacts
            self.wrapper = placo.RobotWrapper(str(robot.urdf_path), 0, urdf_text)
        w = self.wrapper
        model = w.model
        self._idx = np.array([model.joints[model.getJointId(n)].idx_q for n in robot.joint_names])
        #: Whether clips are retargeted to the robot's reach (see :func:`~.reach.fits_to_reach`).
        self.fit_to_reach = fits_to_reach(robot)
        #: How far [rad] the IK keeps inside the effective limits (:data:`~.reach.LIMIT_HOLD_OFF_RAD`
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
        #: How the robot's size scales weights and thresholds (see :func:`~.reach.size_scaling`).
        self.scaling = size_scaling(length) if np.isfinite(length) else SizeScaling(length, 1.0, float("inf"))
        #: Per hand frame ``(shoulder frame, r_min, r_max)`` [m] (:func:`~.reach.arm_reach`), when fitting.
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
        """Robot-frame keypoint targets of ``motion`` (see :func:`~.targets.compute_targets`)."""
        motion = motion.to_z_up()
        skeleton = self._skeleton(motion)
        positions, rotations = forward_kinematics(motion.poses, motion.trans, skeleton)
        return compute_targets(positions, rotations, skeleton, self.robot, motion.source)

    def retarget(self, motion: HumanMotion) -> tuple[RobotMotion, RetargetReport]:
        """Retarget one human motion; returns the joint trajectory and its report.

        On a robot retargeted to its reach (:attr:`fit_to_reach`), the hand targets
        are kept in the arm's reach shell (:func:`~.reach.clamp_to_reach`); a clip whose hand
        error p95 then exceeds the unreachable threshold is solved again without the
        hand orientation tasks, with its targets scaled by each of
        :data:`~.reach.WORKSPACE_SCALES` in turn (:func:`~.reach.scale_targets`); the first solve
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
        return result, retarget_report(self.robot, result, target_world, reached, elapsed, motion.source, demo_world,
                                       scale, hand_orientation, self_collision=self.options.self_collision,
                                       collision_pairs=self._collision_pairs, hold_off_rad=self.hold_off_rad)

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
            targets: per-frame keypoint targets (see :func:`~.targets.compute_targets`).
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
