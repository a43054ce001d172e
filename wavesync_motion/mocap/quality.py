"""The quality report of a retargeted clip: tracking errors, limits, torques, collisions.

A :class:`RetargetReport` (what ``wavesync retarget --report`` writes, and what the
gesture library records and judges a clip by) measures one retargeted motion against
the targets the IK tracked and against the robot: hand and elbow position errors
[mm], position-limit violations, velocity and acceleration ratios against the
effective limits, joints that sit at a limit, the torque ratio against the effort
limits (RNEA), the closest self-collision distance [m], and, for a robot retargeted
to its reach, how much of the demonstration's hand paths survived
(:func:`path_similarity`, the amplitude ratio, the workspace scale).
:func:`retarget_report` computes it.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..checks.limit_checks import check_limits
from ..robot_model.model import Robot
from .robot_motion import RobotMotion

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
    calibration did (:meth:`~.model.TposeCalibration.to_json`). ``max_torque_ratio``:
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


def retarget_report(robot: Robot, result: RobotMotion, pos_world: Mapping[str, np.ndarray],
                    reached: Mapping[str, np.ndarray], elapsed: float, source: str,
                    demo_world: Mapping[str, np.ndarray] | None = None, scale: float = 1.0,
                    hand_orientation: bool = True, *, self_collision: bool,
                    collision_pairs: Sequence[tuple[str, str]], hold_off_rad: float) -> RetargetReport:
    """The :class:`RetargetReport` of one retargeted clip.

    Args:
        robot: the robot it was retargeted onto.
        result: the retargeted motion.
        pos_world: per task frame, the target positions the IK tracked, shape
            (n_frames, 3) [m], in PlaCo's world frame.
        reached: per task frame, the positions reached, same shapes and frame.
        elapsed: the solve time [s].
        source: the demonstration, for the report.
        demo_world: per task frame, the unscaled demonstration's targets (default
            ``pos_world``), which ``similarity`` and ``amplitude_ratio`` compare with.
        scale: the workspace scale the kept solve used.
        hand_orientation: whether the hand orientation tasks were kept.
        self_collision: whether the IK avoided self-collisions (only then are the
            distances measured).
        collision_pairs: the link pairs it avoided.
        hold_off_rad: how far [rad] the IK kept inside the effective limits
            (see :func:`limiting_joints`).
    """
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
    if self_collision:
        d = self_distances(robot, result.q, collision_pairs)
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
        limiting_joints=limiting_joints(robot, result.q, hold_off_rad),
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
