"""Robot-space motions: joint trajectories of one robot, their ``.npz`` file and its reader.

A :class:`RobotMotion` holds joint angles [rad], shape (n_frames, n_joints), in the
order of its ``joint_names``, sampled at ``fps`` [Hz], with the robot it was made
for (name, profile path and profile + URDF hash). The retargeting writes them
(:meth:`RobotMotion.save`); :func:`load_robot_motion` reads a robot-space clip,
retargeted or authored, and validates it against a robot.
"""
from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .._io import open_npz, write_npz_atomic
from ..robot_model.model import Robot
from .smpl import read_frames, read_rate

logger = logging.getLogger(__name__)

#: Format tag of robot motion files (:meth:`RobotMotion.save`).
MOTION_FORMAT = "wavesync-robot-motion/1"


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
            (:func:`~wavesync_motion.robot_model.model.recorded_robot`).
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


def load_robot_motion(path: str | os.PathLike, robot: Robot) -> tuple[RobotMotion, dict[str, Any]]:
    """Load and validate a robot-space clip (``joint_names``, ``q`` (T, n), ``fps``).

    Unknown joints are an error naming them; controlled joints the clip lacks take
    the neutral pose; frames outside the effective position limits are *reported*
    in the returned dict (never silently clamped).
    """
    path = Path(path)
    data = open_npz(path)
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
