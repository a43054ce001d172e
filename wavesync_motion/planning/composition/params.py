"""What the composer is given besides the plan and the motions: the robot's joint
limits (with the rest pose and, when its effort limits are enforced, its torque model) and
the composer's parameters, with their defaults.

:class:`JointLimits` holds per-joint arrays of shape (n_joints,) in [rad], [rad/s],
[rad/s^2] (and [rad/s^3] for the jerk), validated and read-only; :class:`ComposeParams`
holds the control rate, the blend lengths and limit fraction, the trims and the kind of
transitions, validated on construction. The defaults are the paper's modes'; ``fluent``
asks for jerk-limited transitions and :data:`FINE_TRIM_STEPS`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from ... import limits
from ..._errors import InputError

if TYPE_CHECKING:
    from ...robot_model.dynamics import TorqueModel

__all__ = [
    "BLEND_LIMIT_FRACTION",
    "DEFAULT_MIN_BLEND_S",
    "DEFAULT_RATE_HZ",
    "FINE_TRIM_STEPS",
    "MAX_BLEND_S",
    "MAX_TRIM_FRACTION",
    "TRIM_STEPS",
    "ComposeParams",
    "JointLimits",
]

DEFAULT_RATE_HZ = 100.0
"""Control rate in [Hz] of the written trajectory."""

DEFAULT_MIN_BLEND_S = 0.2
"""Shortest blend in [s] the composer starts from at any boundary.

A hand-over at a crossover has no gap at all; the blend then takes this long,
cut symmetrically out of the end of one window and the start of the next (within
:data:`MAX_TRIM_FRACTION`).  0.2 s is a fifth of the shortest gestures of the
library (~1 s); a smoothstep velocity change of 1 rad/s over 0.2 s peaks at
1.5 * 1 / 0.2 = 7.5 rad/s^2, within a 10 rad/s^2 acceleration limit."""

MAX_TRIM_FRACTION = 0.5
"""A blend may take at most this fraction of the time between a window's edge
and the gesture's stroke peak, so every stroke is played as scheduled."""

TRIM_STEPS = (0.25, 0.5, 0.75, 1.0)
"""Fractions of a window's trimmable edge tried, in order, when a hand-over blend
needs more time than the gap between the windows: the first that needs no delay
wins, else the one that needs the least (the rest becomes a delay)."""

FINE_TRIM_STEPS = tuple(float(x) for x in np.round(np.linspace(0.0625, 1.0, 16), 6))
"""A finer trim search (16 steps) for the ``fluent`` mode."""

BLEND_LIMIT_FRACTION = 0.97
"""Blends are planned to this fraction of the velocity and acceleration limits:
the check runs on :data:`~.blends.BLEND_GRID_POINTS` points, and 3 % covers what a sample
grid can miss between them (the sampled trajectory is re-checked at 100 %)."""

MAX_BLEND_S = 10.0
"""Longest blend in [s] tried before :class:`~.blends.InfeasibleBlend` is raised."""


@dataclass(frozen=True, eq=False)
class JointLimits:
    """The limits a composed trajectory must respect, and the rest pose.

    Attributes:
        lower, upper: position limits in [rad], shape (n_joints,).
        velocity: [rad/s], shape (n_joints,).
        acceleration: [rad/s^2], shape (n_joints,).
        rest: rest (neutral) pose in [rad], shape (n_joints,), held before the
            first and after the last gesture.
        joint_names: names, length n_joints.
        jerk: [rad/s^3], shape (n_joints,), or None: no jerk limit (the paper's
            modes; the ``fluent`` mode sets it).
        torque: the robot's :class:`~.dynamics.TorqueModel` when its effort limits
            are enforced (:attr:`~.model.Robot.torque_limited`), else None.
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    rest: np.ndarray
    joint_names: tuple[str, ...]
    jerk: np.ndarray | None = None
    torque: TorqueModel | None = None

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        for name in ("lower", "upper", "velocity", "acceleration", "rest"):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise InputError("joint limits", name, f"expected {n} finite values, got shape {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if np.any(self.velocity <= 0) or np.any(self.acceleration <= 0):
            raise InputError("joint limits", "velocity/acceleration", "expected positive limits")
        if self.jerk is not None:
            j = np.array(self.jerk, dtype=float)
            if j.shape != (n,) or not np.all(np.isfinite(j)) or np.any(j <= 0):
                raise InputError("joint limits", "jerk", f"expected {n} finite positive values, got {j}")
            j.setflags(write=False)
            object.__setattr__(self, "jerk", j)
        if np.any(self.rest < self.lower) or np.any(self.rest > self.upper):
            raise InputError("joint limits", "rest", "the rest pose is outside the position limits")

    @classmethod
    def from_robot(cls, robot, *, jerk: bool = False) -> JointLimits:
        """From a :class:`~.model.Robot` (effective limits, neutral pose; its jerk limits with ``jerk``)."""
        return cls(robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit, robot.neutral,
                   tuple(robot.joint_names), robot.jerk_limit if jerk else None,
                   robot.torque_model if robot.torque_limited else None)


@dataclass(frozen=True)
class ComposeParams:
    """Composer parameters (units in the names; defaults documented at module level).

    Args:
        rate_hz: control rate in [Hz].
        min_blend_s: shortest blend in [s] at any boundary.
        max_trim_fraction: fraction of a window edge -> stroke time a blend may take.
        limit_fraction: fraction of the velocity/acceleration limits blends are planned to.
        max_blend_s: longest blend in [s] before :class:`~.blends.InfeasibleBlend`.
        audio_rate_hz: when given, every delay the composer adds is rounded *up* to
            whole audio samples, so the motion shifts exactly as much as
            :func:`~.pauses.insert_pauses` shifts the audio.
        transitions: ``"quintic"`` (the paper's minimum-jerk-shaped blends, length
            searched within the limits) or ``"jerk_limited"`` (Ruckig's time-optimal
            jerk-limited moves, :mod:`.jerkmove`; needs jerk limits; ``fluent``).
        max_start_trim_fraction: the share of the first gesture's preparation the
            blend from rest may take (None: ``max_trim_fraction``); rest has no pulse
            to cross, so ``fluent`` lets the hands approach the first stroke directly.
        trim_steps: the fractions of a window's trimmable edge tried, increasing
            (default :data:`TRIM_STEPS`; ``fluent``, whose jerk-limited moves cost
            0.1 ms each, tries :data:`FINE_TRIM_STEPS`).
    """

    rate_hz: float = DEFAULT_RATE_HZ
    min_blend_s: float = DEFAULT_MIN_BLEND_S
    max_trim_fraction: float = MAX_TRIM_FRACTION
    limit_fraction: float = BLEND_LIMIT_FRACTION
    max_blend_s: float = MAX_BLEND_S
    audio_rate_hz: int | None = None
    transitions: Literal["quintic", "jerk_limited"] = "quintic"
    max_start_trim_fraction: float | None = None
    trim_steps: tuple[float, ...] = TRIM_STEPS

    def __post_init__(self) -> None:
        if isinstance(self.rate_hz, (int, float)) and math.isfinite(self.rate_hz):
            if self.rate_hz < limits.MIN_RATE_HZ:
                raise InputError("compose parameters", "rate_hz",
                                 f"expected at least {limits.MIN_RATE_HZ:g} Hz, got {self.rate_hz!r}")
            limits.check("RATE_HZ", self.rate_hz, "compose parameters", "rate_hz", f"{self.rate_hz:g} Hz")
        for name in ("rate_hz", "min_blend_s", "max_blend_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError("compose parameters", name, f"expected a positive number, got {v!r}")
        if not 0.0 <= self.max_trim_fraction < 1.0:
            raise InputError("compose parameters", "max_trim_fraction",
                             f"expected in [0, 1), got {self.max_trim_fraction!r}")
        steps = tuple(self.trim_steps)
        if not steps or any(not 0.0 < x <= 1.0 for x in steps) or list(steps) != sorted(steps):
            raise InputError("compose parameters", "trim_steps",
                             f"expected increasing fractions in (0, 1], got {steps}")
        if self.max_start_trim_fraction is not None and not 0.0 <= self.max_start_trim_fraction <= 1.0:
            raise InputError("compose parameters", "max_start_trim_fraction",
                             f"expected in [0, 1], got {self.max_start_trim_fraction!r}")
        if not 0.0 < self.limit_fraction <= 1.0:
            raise InputError("compose parameters", "limit_fraction", f"expected in (0, 1], got {self.limit_fraction!r}")
        if self.max_blend_s < self.min_blend_s:
            raise InputError("compose parameters", "max_blend_s", "must be >= min_blend_s")
        if self.transitions not in ("quintic", "jerk_limited"):
            raise InputError("compose parameters", "transitions",
                             f"expected 'quintic' or 'jerk_limited', got {self.transitions!r}")
