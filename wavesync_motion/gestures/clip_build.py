"""Building one clip from a demonstration (:func:`build_clip`), and the settings a build records.

1. the sidecar ``<demo>.toml`` is validated (:class:`~.sidecar.Sidecar`);
2. an SMPL demonstration is retargeted with PlaCo IK (a robot-space clip is loaded
   as is); a hand error above :data:`UNREACHABLE_HAND_ERROR_FRACTION` of the arm
   length, a joint-limit excursion or a self-collision rejects it (on a robot
   retargeted to its reach, after scaling the gesture down, and also a hand-path
   similarity below :data:`MIN_SIMILARITY`);
3. a DMP is fitted to the joint trajectory (:func:`fit_clip_dmp`,
   :meth:`~.dmp.DMP.fit_smoothest`);
4. φ is detected as the frame of greatest hand excursion from the first (rest)
   frame (:func:`detect_stroke_phase`), unless the sidecar's ``stroke_s`` overrides it;
5. the nominal duration is the demonstration's, stretched if needed so that the
   nominal DMP rollout respects the velocity/acceleration limits
   (:func:`nominal_duration`).

A rejected demonstration is :class:`~.errors.DemoRejected` with a ``kind`` and a
one-line reason. :func:`build_settings` records this module's constants (and the
retargeting options) in the manifest, so changing one makes a library stale
(:mod:`.staleness`).
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InfeasibleGesture, InputError
from ..checks.topp import DEFAULT_LIMIT_MARGIN
from ..mocap.quality import REACH_REPORT_FIELDS, TORQUE_FIELDS, describe_limits, motion_limits
from ..mocap.reach import UNREACHABLE_HAND_ERROR_FRACTION as _UNREACHABLE_FRACTION
from ..mocap.retargeting import (
    WORKSPACE_SCALES,
    Retargeter,
    RetargetOptions,
    RobotMotion,
    arm_length,
    fits_to_reach,
    size_scaling,
)
from ..mocap.robot_motion import load_robot_motion
from ..mocap.smpl import is_robot_motion_file, load_amass
from ..planning.composition.motions import DMPMotion
from ..planning.composition.params import JointLimits
from ..robot_model.joint_limits import position_report
from .canonical_json import SIGNIFICANT_DIGITS, round_floats
from .clip import CLIP_FORMAT, Clip
from .dmp import DMP, SMOOTH_FIT_N_BASIS, SMOOTH_FIT_RIDGE_RANGE
from .errors import DemoRejected
from .modulation import Modulation
from .preparation import POSITION_MARGIN_RAD, path_bounds
from .sidecar import Sidecar
from .sources import display_path, relative_source

__all__ = [
    "FEASIBILITY_RATE_HZ",
    "MIN_SIMILARITY",
    "NOMINAL_DURATION_MARGIN",
    "UNREACHABLE_HAND_ERROR_FRACTION",
    "build_clip",
    "build_settings",
    "detect_stroke_phase",
    "fit_clip_dmp",
    "hand_frames",
    "nominal_duration",
]

UNREACHABLE_HAND_ERROR_FRACTION = _UNREACHABLE_FRACTION
"""A demonstration is unreachable when the 95th percentile of the IK hand position
error exceeds this fraction of the robot's arm length (shoulder to hand at the
T-pose): 61 mm on the G1 (0.41 m arm), 95 mm on Talos (0.63 m), 44 mm on iCub
(0.29 m). Above it the hand misses the gesture's shape (e.g. ``think`` on Talos ends
16 cm from the chin). On a robot retargeted to its reach the error is against the
scaled-down targets (:data:`~.reach.WORKSPACE_SCALES`)."""

MIN_SIMILARITY = 0.8
"""On a robot retargeted to its reach, a clip whose hand paths correlate with the
demonstration's less than this (:func:`~.quality.path_similarity`) is rejected as
``dissimilar``: its shape is not the gesture's any more."""

NOMINAL_DURATION_MARGIN = 0.05
"""Relative margin on the feasibility bounds when a clip is too fast for the robot
and its nominal duration is stretched (:func:`nominal_duration`)."""

FEASIBILITY_RATE_HZ = 200.0
"""Rate [Hz] at which a clip's nominal rollout is checked against the position
limits and two builds' rollouts are compared (twice the control rate)."""

STROKE_PHASE_BOUNDS = (0.05, 0.95)
"""A detected stroke phase is clipped into this range (a DMP's stroke must lie
strictly inside the clip); a sidecar's ``stroke_s`` must lie strictly inside the clip."""

#: A stroke detected from the demonstration starts at the first frame whose hand
#: excursion is within this distance [m] of the greatest (0.1 mm: far above the
#: micrometre differences between CPUs, far below any visible stroke).
STROKE_HOLD_TOLERANCE_M = 1e-4
#: Rate [Hz] (over the nominal duration) at which a clip's DMP rollout is checked
#: for self-collision at build time.
CLEARANCE_RATE_HZ = 50.0


def nominal_duration(demo_duration_s: float, topp_min_s: float, uniform_min_s: float,
                     margin: float = NOMINAL_DURATION_MARGIN) -> float:
    """The nominal DMP duration [s]: the demonstration's, unless that is too fast.

    ``max(demo, (1 + margin) * topp_min, (1 + margin) * uniform_min)`` where
    ``topp_min`` is the TOPP-RA minimum of the nominal path (at 80 % of the limits)
    and ``uniform_min`` the shortest duration at which the uniformly scaled DMP
    rollout respects the velocity and acceleration limits, so the nominal rollout is
    always feasible.
    """
    return float(max(demo_duration_s, (1.0 + margin) * topp_min_s, (1.0 + margin) * uniform_min_s))


def hand_frames(robot, hands: str) -> list[str]:
    """Robot frames of the sidecar's ``hands`` (the keypoints mapped from SMPL wrists)."""
    sides = ("left", "right") if hands == "both" else (hands,)
    by_human = {kp.human: kp.robot for kp in robot.profile.keypoints}
    frames = [by_human[f"{side}_wrist"] for side in sides if f"{side}_wrist" in by_human]
    if not frames:
        raise InputError(robot.profile.path, "keypoints", f"no wrist keypoint for hands={hands!r}")
    return frames


def detect_stroke_phase(robot, q: np.ndarray, hands: str) -> float:
    """φ of the first frame that reaches the greatest hand excursion from the first
    (rest) frame, within :data:`STROKE_HOLD_TOLERANCE_M`.

    The excursion of a frame is the sum over the gesture's hands of the distance [m]
    of the hand frame (FK in the base frame) from its position at frame 0; φ is that
    frame's index over ``n_frames - 1``, clipped into :data:`STROKE_PHASE_BOUNDS`.
    The tolerance makes a held stroke start at the hold's onset, and keeps a plateau
    of near-equal frames from picking a different frame on another CPU.
    """
    pos, _ = robot.frame_placements(np.asarray(q), hand_frames(robot, hands))   # (T, h, 3)
    excursion = np.linalg.norm(pos - pos[:1], axis=2).sum(axis=1)                 # (T,)
    first = int(np.argmax(excursion >= excursion.max() - STROKE_HOLD_TOLERANCE_M))
    phase = first / (len(q) - 1)
    return float(np.clip(phase, *STROKE_PHASE_BOUNDS))


def _arm_length(robot) -> float:
    """Shoulder-to-hand distance [m] at the T-pose (:func:`~.reach.arm_length`)."""
    return arm_length(robot)


#: Required reproduction: RMS error / range of motion, per joint.
REPRODUCTION_TOLERANCE = 0.01
#: The fit aims at this fraction of :data:`REPRODUCTION_TOLERANCE` (0.9 % RMS), so the
#: 9-digit rounding of the files and another CPU's last bits cannot push a clip over.
FIT_TARGET_FRACTION = 0.9


def fit_clip_dmp(q: np.ndarray, fps: float, source: str) -> tuple[DMP, Any, float]:
    """The smoothest DMP of a clip that reproduces it within
    ``FIT_TARGET_FRACTION * REPRODUCTION_TOLERANCE`` (:meth:`~.dmp.DMP.fit_smoothest`).

    Args:
        q: the joint trajectory, shape (n_frames, n_joints) [rad].
        fps: its frame rate [Hz].

    Returns:
        ``(dmp, reproduction_report, ridge)``; a clip that even the lowest ridge does
        not reproduce within the tolerance is recorded as ``reproduction_ok: false``.
    """
    dmp, ridge = DMP.fit_smoothest(q, 1.0 / fps, FIT_TARGET_FRACTION * REPRODUCTION_TOLERANCE, source=source)
    return dmp, dmp.reproduction_error(q, 1.0 / fps), ridge


def build_settings(robot, retarget_options=None) -> dict[str, Any]:
    """The settings a build depends on (recorded in the manifest)."""
    opts = retarget_options or RetargetOptions()
    arm = _arm_length(robot)
    return {
        "dmp_n_basis": SMOOTH_FIT_N_BASIS,
        "dmp_ridge_range": list(SMOOTH_FIT_RIDGE_RANGE),
        "reproduction_tolerance": REPRODUCTION_TOLERANCE,
        "fit_target_fraction": FIT_TARGET_FRACTION,
        "nominal_duration_margin": NOMINAL_DURATION_MARGIN,
        "topp_limit_margin": DEFAULT_LIMIT_MARGIN,
        "position_margin_rad": POSITION_MARGIN_RAD,
        "unreachable_hand_error_fraction": UNREACHABLE_HAND_ERROR_FRACTION,
        "unreachable_hand_error_p95_mm": UNREACHABLE_HAND_ERROR_FRACTION * arm * 1000.0,
        "arm_length_m": arm,
        "significant_digits": SIGNIFICANT_DIGITS,
        "retarget_options": dataclasses.asdict(opts),
        **_reach_settings(robot, arm),
    }


def _reach_settings(robot, arm: float) -> dict[str, Any]:
    """The settings of retargeting to the robot's reach, for robots retargeted so
    (empty for the others, so their libraries' recorded settings do not change)."""
    if not fits_to_reach(robot):
        return {}
    scaling = size_scaling(arm)
    return {"fit_to_reach": {"reference_arm_length_m": arm * scaling.factor if scaling.small else None,
                             "size_factor": scaling.factor,
                             "position_weight_factor": scaling.position_weight_factor,
                             "workspace_scales": list(WORKSPACE_SCALES), "min_similarity": MIN_SIMILARITY,
                             "calibration": robot.calibration.to_json()}}


def _motion_report(robot, q: np.ndarray, fps: float) -> dict[str, Any]:
    ratios = motion_limits(q, fps, robot)
    return {"frames": int(q.shape[0]), "joint_limit_violations": ratios.position_violations,
            "max_velocity_ratio": ratios.max_velocity_ratio,
            "max_acceleration_ratio": ratios.max_acceleration_ratio}


def build_clip(demo: str | os.PathLike | None, robot, retargeter=None, *, sidecar: Sidecar | None = None,
               motion=None) -> tuple[Clip, dict[str, float]]:
    """Build one clip from a demonstration file (SMPL or robot space) or a robot motion.

    Args:
        demo: the ``.npz`` demonstration; its sidecar is ``demo`` with ``.toml``
            unless ``sidecar`` is given. May be None when ``motion`` is given.
        robot: the :class:`~.model.Robot`.
        retargeter: a :class:`~.retargeting.Retargeter` for ``robot`` (built if
            needed; reuse one per process, it takes ~1.5 s).
        sidecar: the clip's meaning (overrides the file).
        motion: a :class:`~.robot_motion.RobotMotion` to add directly (skips IK).

    Returns:
        ``(clip, timings)``; timings (``ik_frames_per_s``, ``build_s``) are for the
        build table and log only, never written to the library.

    Raises:
        DemoRejected: with ``kind`` and a one-line reason naming the file and field.
    """
    t0 = time.perf_counter()
    src = display_path(demo) if demo is not None else (getattr(motion, "source", "") or "<motion>")
    if sidecar is None:
        if demo is None:
            raise DemoRejected(src, "sidecar", "a robot motion needs a sidecar", "sidecar")
        sidecar = Sidecar.from_file(Path(demo).with_suffix(".toml"))
    label = sidecar.label
    timings: dict[str, float] = {}
    source: dict[str, Any] = {}
    if demo is not None:
        demo = Path(demo)
        source = {"path": relative_source(demo), "sha256": _sha256_file(demo) if demo.is_file() else ""}
    try:
        if motion is None and demo is not None and not is_robot_motion_file(demo):
            human = load_amass(demo)
            retargeter = retargeter or Retargeter(robot)
            result, report = retargeter.retarget(human)
            q, fps = np.asarray(result.q), float(result.fps)
            rep = report.to_json()
            timings["ik_frames_per_s"] = float(rep.pop("solve_fps"))
            rep.pop("source", None)
            for key in TORQUE_FIELDS:   # not part of the clip format (checked below and by the audit)
                rep.pop(key, None)
            if not retargeter.fit_to_reach:   # recorded for robots retargeted to their reach only
                for key in REACH_REPORT_FIELDS:
                    rep.pop(key, None)
            else:
                rep.pop("calibration", None)   # one per robot: in the manifest's settings
            source["kind"] = "smpl"
        else:
            if motion is None:
                if demo is None:
                    raise DemoRejected(src, "demo", "a demonstration file or a robot motion is needed", "load")
                motion, info = load_robot_motion(demo, robot)
            else:
                info = {"missing_joints": [n for n in robot.joint_names if n not in motion.joint_names]}
                motion = _complete_motion(motion, robot, src)
            q, fps = np.asarray(motion.q), float(motion.fps)
            rep = {**_motion_report(robot, q, fps), "missing_joints": info["missing_joints"], "robot": robot.name}
            source.setdefault("path", src if demo is None else source["path"])
            source["kind"] = "robot"
    except DemoRejected:
        raise
    except InputError as exc:
        raise DemoRejected(exc.source if demo is None else src, exc.field or "file",
                           exc.message, "load") from None
    n = q.shape[0]
    if n < 4:
        raise DemoRejected(src, "frames", f"need at least 4 frames, got {n}", "load")
    limits = robot.limit_report(q)
    if limits.violations:
        raise DemoRejected(src, "q", f"{limits.violations} joint values outside {robot.name}'s position limits "
                                     f"(frames {list(limits.frames[:5])}..., joints {', '.join(limits.joints)})",
                           "limits")
    hand = rep.get("hand_position_error_mm")
    if hand is not None:
        threshold = UNREACHABLE_HAND_ERROR_FRACTION * _arm_length(robot) * 1000.0
        if hand["p95"] > threshold:
            if "workspace_scale" in rep:
                raise DemoRejected(src, "motion", f"unreachable on {robot.name}: hand error p95 {hand['p95']:.0f} mm "
                                                  f"> {threshold:.0f} mm ({UNREACHABLE_HAND_ERROR_FRACTION:.0%} of "
                                                  f"the arm) at every workspace scale down to "
                                                  f"{min(WORKSPACE_SCALES):.0%} (best at "
                                                  f"{rep['workspace_scale']:.0%}); {_reach_reason(robot, rep)}",
                                   "unreachable")
            raise DemoRejected(src, "motion", f"unreachable on {robot.name}: hand error p95 {hand['p95']:.0f} mm > "
                                              f"{threshold:.0f} mm ({UNREACHABLE_HAND_ERROR_FRACTION:.0%} of the arm)",
                               "unreachable")
    if "similarity" in rep and rep["similarity"] < MIN_SIMILARITY:
        raise DemoRejected(src, "motion", f"the gesture's shape is lost on {robot.name}: hand-path similarity "
                                          f"{rep['similarity']:.2f} < {MIN_SIMILARITY} (scaled to "
                                          f"{rep['workspace_scale']:.0%}); {_reach_reason(robot, rep)}",
                           "dissimilar")
    if rep.get("self_collision_frames"):
        raise DemoRejected(src, "motion", f"{rep['self_collision_frames']} frames in self-collision on {robot.name} "
                                          f"(min distance {rep['min_self_distance_m'] * 1000:.1f} mm)", "collision")
    demo_duration = (n - 1) / fps
    if sidecar.stroke_s is not None:
        lo, hi = (b * demo_duration for b in STROKE_PHASE_BOUNDS)
        if not lo <= sidecar.stroke_s <= hi:
            raise DemoRejected(src, "stroke_s", f"{sidecar.stroke_s} s is not inside the clip: expected "
                                                f"[{lo:.3f}, {hi:.3f}] s ({STROKE_PHASE_BOUNDS[0]:.0%}–"
                                                f"{STROKE_PHASE_BOUNDS[1]:.0%} of {demo_duration:.3f} s; a stroke "
                                                "needs a preparation and a retraction)", "sidecar")
        phase, stroke_source = sidecar.stroke_s / demo_duration, "sidecar"
    detected = detect_stroke_phase(robot, q, sidecar.hands)
    if sidecar.stroke_s is None:
        phase, stroke_source = detected, "detected"
    dmp_demo, fit, ridge = fit_clip_dmp(q, fps, src)
    demo_motion = DMPMotion(dmp_demo, Modulation(stroke_phase=phase), demo_duration, phase, label)
    try:
        topp, uniform = path_bounds(demo_motion, demo_duration, JointLimits.from_robot(robot), label=label)
    except InfeasibleGesture as exc:
        raise DemoRejected(src, "motion", f"infeasible under {robot.name}'s limits: {exc.reason}",
                           "infeasible") from None
    nominal = nominal_duration(demo_duration, topp, uniform)
    dmp = DMP(dmp_demo.weights, dmp_demo.start, dmp_demo.goal, nominal,
              dmp_demo.start_velocity * (demo_duration / nominal),
              alpha_y=dmp_demo.alpha_y, alpha_z=dmp_demo.alpha_z, overlap=dmp_demo.overlap)
    dmp_limits = position_report(dmp.rollout(rate_hz=FEASIBILITY_RATE_HZ, derivatives=False).q,
                                 robot.lower, robot.upper, source=src)
    # The encoded motion must be clear of the body too: the IK kept its frames apart by
    # the profile's margin, but the DMP reproduces them only to ~1% and can cut a
    # corner into the torso; every style is reduced towards this motion, so it must be
    # clear itself.
    from ..checks.self_collision import self_collision_distances  # looked up per call (tests patch it)

    if robot.torque_limited:   # the nominal rollout within the effort limits (TOPP-RA bounds the path's fastest)
        t_nom = np.linspace(0.0, nominal, max(8, int(np.ceil(nominal * FEASIBILITY_RATE_HZ)) + 1))
        roll = dmp.rollout(t_nom)
        torque = robot.torque_model.report(t_nom, roll.q, roll.qd, roll.qdd)
        if not torque.ok:
            raise DemoRejected(src, "motion", f"over {robot.name}'s effort limits at its nominal duration "
                                              f"{nominal:.3f} s: {torque.describe()}", "torque")
    clearance = float(np.min(self_collision_distances(
        robot, dmp.rollout(np.linspace(0.0, nominal, max(8, int(np.ceil(nominal * CLEARANCE_RATE_HZ)) + 1)),
                           derivatives=False).q)))
    if clearance < 0.0:
        raise DemoRejected(src, "motion", f"its DMP comes {-clearance * 1000:.1f} mm into the body on {robot.name} "
                                          "(self-collision; the IK frames were clear)", "collision")
    record = {
        "format": CLIP_FORMAT,
        **sidecar.to_dict(),
        "robot": robot.name,
        "joint_names": list(robot.joint_names),
        "fps": fps,
        "keyframes": q,
        "dmp": dmp.to_dict(),
        "dmp_fit": {"rms_rad": fit.rms, "relative_rms": fit.relative, "max_relative_rms": fit.max_relative,
                    "reproduction_ok": bool(fit.max_relative <= REPRODUCTION_TOLERANCE),
                    "n_basis": dmp.n_basis, "ridge": ridge, "position_limit_ok": bool(dmp_limits.ok),
                    "position_limit_excess_rad": dmp_limits.excess_rad},
        "demo_duration_s": demo_duration,
        "nominal_duration_s": nominal,
        "topp_min_duration_s": topp,
        "uniform_min_duration_s": uniform,
        "stretched": bool(nominal > demo_duration),
        "stroke": {"phase": phase, "source": stroke_source, "detected_phase": detected,
                   "time_s": phase * nominal, "demo_time_s": phase * demo_duration},
        "retarget": rep,
        "source": source,
    }
    clip = Clip(round_floats(record), robot, source=src)
    timings["build_s"] = time.perf_counter() - t0
    return clip, timings


def _reach_reason(robot, rep: Mapping[str, Any]) -> str:
    """What keeps a robot's hands off a clip's targets, from its retarget report: the
    body (self-collision avoidance holding the hands off it) and the joints at their limits."""
    parts = []
    d = rep.get("min_self_distance_m")
    if d is not None and d < 2.0 * robot.profile.collisions.margin_m:
        touching = f", {rep['self_collision_frames']} frames in contact" if rep.get("self_collision_frames") else ""
        parts.append(f"the body is in the way (the targets lie in or against it: the hands come within "
                     f"{d * 1000:.1f} mm of it{touching})")
    parts.append(describe_limits(rep.get("limiting_joints") or {}))
    return "; ".join(parts)


def _complete_motion(motion, robot, src: str):
    """A RobotMotion in the robot's joint order (missing joints at neutral), validated."""
    if not (math.isfinite(motion.fps) and motion.fps > 0):
        raise InputError(src, "fps", f"expected a positive frame rate, got {motion.fps}")
    full = robot.complete(motion.joint_names, motion.q, source=src)
    return RobotMotion(robot.joint_names, full, motion.fps, source=src, profile_hash=robot.profile_hash)


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()
