"""Position-limit excursions of a joint trajectory: reported, never clamped.

:func:`position_report` compares positions [rad] of shape (n_frames, n_joints) with
per-joint ``[lower, upper]`` limits [rad] and says how far, where and which joints
leave them. It lives with the robot model because a :class:`~.model.Robot` reports
its own trajectories with it (:meth:`~.model.Robot.limit_report`); the trajectory
checks (:mod:`~wavesync_motion.checks.limit_checks`) build on it.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._errors import InputError

__all__ = ["POSITION_TOL_RAD", "PositionReport", "position_report"]

POSITION_TOL_RAD = 1e-9
"""Slack [rad] before a position counts as outside its limits (rounding only)."""


@dataclass(frozen=True, eq=False)
class PositionReport:
    """Position-limit excursions of a trajectory (reported, never clamped).

    Attributes:
        ok: True when every sample is within ``[lower, upper]`` (+ tolerance).
        below: how far each joint goes below its lower limit (>= 0) [rad], shape (n_joints,).
        above: how far each joint goes above its upper limit (>= 0) [rad], shape (n_joints,).
        violations: number of (frame, joint) samples outside the limits.
        frames: indices of the frames with a violation, sorted.
        joints: names of the joints that leave their limits, in joint order.
    """

    ok: bool
    below: np.ndarray
    above: np.ndarray
    violations: int
    frames: tuple[int, ...]
    joints: tuple[str, ...]

    @property
    def excess_rad(self) -> float:
        """The largest excursion beyond a limit [rad] (0 when within)."""
        return float(max(self.below.max(initial=0.0), self.above.max(initial=0.0)))

    def describe(self) -> str:
        """The violating joints and the largest excursion, e.g. ``"elbow, wrist (0.031 rad)"``."""
        return f"{', '.join(self.joints)} ({self.excess_rad:.3g} rad)" if self.joints else "within limits"


def position_report(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, *, tolerance: float = POSITION_TOL_RAD,
                    joint_names: Sequence[str] | None = None, source: str = "position_report") -> PositionReport:
    """Position-limit excursions of ``q`` (does not clamp).

    Args:
        q: positions [rad], shape (n_frames, n_joints).
        lower, upper: limits [rad], shape (n_joints,).
        tolerance: excursion [rad] still counted as within (a solver sitting on a limit).
        joint_names: names for :attr:`PositionReport.joints` (default ``joint<i>``).
        source: name used in errors.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2:
        raise InputError(source, "q", f"expected shape (n_frames, n_joints), got {q.shape}")
    n = q.shape[1]
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if lo.shape != (n,) or hi.shape != (n,):
        raise InputError(source, "lower/upper", f"expected shape ({n},), got {lo.shape} and {hi.shape}")
    if np.any(lo > hi):
        raise InputError(source, "lower/upper", "a lower limit exceeds its upper limit")
    names = tuple(joint_names) if joint_names is not None else tuple(f"joint{i}" for i in range(n))
    bad = (q < lo - tolerance) | (q > hi + tolerance)
    below = np.maximum(lo - q.min(axis=0, initial=np.inf), 0.0)   # 0 for no frames
    above = np.maximum(q.max(axis=0, initial=-np.inf) - hi, 0.0)
    frames = tuple(int(f) for f in np.flatnonzero(bad.any(axis=1)))
    joints = tuple(names[j] for j in np.flatnonzero(bad.any(axis=0)))
    return PositionReport(not bad.any(), below, above, int(bad.sum()), frames, joints)

