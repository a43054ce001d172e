"""Robot size and reach: how a robot's arm length scales the retargeting, and the
reachable workspace a small robot is retargeted to.

The profile's task weights and the reach thresholds are written for an arm of
:data:`REFERENCE_ARM_LENGTH_M` [m]; a robot with shorter arms has its position
weights scaled up (:class:`SizeScaling`) and, by default, is retargeted *to its
reach* (:func:`fits_to_reach`): its hand targets are kept inside each arm's measured
reach shell (:func:`arm_reach`, :func:`clamp_to_reach`) and, when the hands still
miss them, the gesture is scaled down toward its rest (:func:`scale_targets`,
:data:`WORKSPACE_SCALES`). See docs/retargeting.md, "Small robots".
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from ..robot_model.model import Robot
from .targets import Targets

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
