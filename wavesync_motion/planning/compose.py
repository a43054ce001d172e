"""Composition: scheduled gestures + minimum-jerk blends -> one joint trajectory.

Each scheduled gesture plays its (styled, time-scaled) motion from its
crossover-in to its crossover-out (``Plan`` windows, ``docs/scheduler.md``).
Every boundary -- rest -> first gesture, gesture -> gesture (gap or hand-over at
a crossover), last gesture -> rest -- is bridged by a quintic (minimum-jerk
shaped) polynomial that matches position, velocity and acceleration at both
ends, so the result is C2.  The trajectory is sampled at the control rate.

Feasibility is enforced, never assumed: every blend is checked against the
position, velocity and acceleration limits on a fine grid (at
:data:`BLEND_LIMIT_FRACTION` of the limits); a blend that violates them is
lengthened by *delaying* the next gesture, every later gesture and every later
word (a pause, exactly like the scheduler's Eq. 10 delay); if no length up to
:data:`MAX_BLEND_S` works, :class:`InfeasibleBlend` is raised.  The sampled result
is checked once more (:func:`~.limit_checks.check_limits`) and
:class:`InfeasibleTrajectory` is raised rather than returned when it fails.

Gestures are consumed through the small :class:`GestureMotion` protocol
(:class:`DMPMotion` for DMP rollouts, :class:`KeyframeMotion` for the ``no_dmp``
ablation's raw keyframes), so the composer knows nothing of libraries or files.
Design notes and measurements: ``docs/composition.md``.
"""
from __future__ import annotations

import hashlib
import logging
import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, Protocol, runtime_checkable

import numpy as np

from .. import limits
from .._errors import InfeasibleGesture, InputError, WavesyncError
from .._parallel import fork_map
from ..checks.feasibility import POSITION_TOL_RAD
from ..checks.limit_checks import LimitReport, check_limits
from ..gestures import quintic
from ..gestures.dmp import DMP, Modulation
from .jerkmove import JerkLimitedMove, jerk_limited_move
from .timeline import Pause, merge_pauses, word_shifts
from .trajectory import Trajectory
from .wavefront import Plan, ScheduledGesture, ScheduledWord

if TYPE_CHECKING:
    from ..robot_model.dynamics import TorqueModel

logger = logging.getLogger(__name__)

__all__ = [
    "BLEND_GRID_POINTS",
    "BLEND_LIMIT_FRACTION",
    "CACHE_MAX_ENTRIES",
    "DEFAULT_MIN_BLEND_S",
    "DEFAULT_RATE_HZ",
    "FINE_TRIM_STEPS",
    "HANDOVER_KEY_S",
    "MAX_BLEND_S",
    "MAX_TRIM_FRACTION",
    "Blend",
    "ComposeCache",
    "ComposeMemo",
    "Composition",
    "ComposeParams",
    "DMPMotion",
    "GestureMotion",
    "GesturePiece",
    "InfeasibleBlend",
    "InfeasibleTrajectory",
    "JointLimits",
    "KeyframeMotion",
    "Timeline",
    "Trajectory",
    "compose",
    "quintic_blend",
    "rest_to_rest_time",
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

BLEND_COLLISION_RATE_HZ = 50.0
"""Rate [Hz] at which candidate blends are sampled for the ``clearance`` check."""

HANDOVER_KEY_S = 1e-9
"""Resolution [s] of the times a memoized hand-over is looked up by (relative to its
first gesture's start). A pause earlier in the speech moves a pair by a float sum, which
changes its relative times by rounding (~1e-15 s); the memo answers it with the
hand-over computed before, whose inputs differed by at most this much."""

_PARALLEL_HANDOVERS = 64
"""Hand-overs to compute from which they are computed in forked workers (a hand-over
takes ~5 ms; fewer are not worth a fork)."""

BLEND_LIMIT_FRACTION = 0.97
"""Blends are planned to this fraction of the velocity and acceleration limits:
the check runs on :data:`BLEND_GRID_POINTS` points, and 3 % covers what a sample
grid can miss between them (the sampled trajectory is re-checked at 100 %)."""

BLEND_GRID_POINTS = 129
"""Points of the uniform grid (in blend phase) on which a blend is checked."""

BLEND_GROWTH = 1.25
"""Factor by which a failing blend is lengthened before the bisection."""

BLEND_BISECTION_STEPS = 10
"""Bisection steps between the last failing and first passing blend length
(resolution (BLEND_GROWTH - 1) / 2^10 of the length, ~0.02 %)."""

MAX_BLEND_S = 10.0
"""Longest blend in [s] tried before :class:`InfeasibleBlend` is raised."""

MIN_WINDOW_S = 1e-6
"""A playing window shorter than this [s] (possible only in ``no_wavefront``,
where a later gesture may cut in before an earlier one's crossover) is not
played: the neighbours are blended directly."""

GESTURE_CHECK_RATE_HZ = 200.0
"""Rate [Hz] at which each scheduled gesture window is checked before composing
(analytic derivatives; the composed trajectory is checked again at the control rate)."""

BLEND_TORQUE_POINTS = 129
"""Points (uniform in time) at which a blend's joint torques are checked when the
robot's effort limits are enforced (:attr:`JointLimits.torque`), against
:data:`BLEND_LIMIT_FRACTION` of them. A jerk-limited move's acceleration has corners,
and its torque peaks sharply at them: measured on a G1 hand-over, 33 points saw 0.916
of a limit, 100 points 0.994 and 1,000 points 1.008; 129 points with the 3 % margin
cover what the 100 Hz re-check of the whole trajectory sees."""

BLEND_TORQUE_SCREEN_POINTS = 33
"""Points of the first, coarse torque check of a blend (see :func:`blend_torque_ratio`)."""

TORQUE_SLOWDOWN = 0.8
"""Smallest factor applied in one step to the acceleration and jerk limits of a blend
whose torques exceed the effort limits (see :func:`_slower`); the steps repeat (up to
:data:`TORQUE_SLOWDOWN_STEPS` times) before the blend is given up (the caller then
takes another route, e.g. through the rest pose)."""

TORQUE_SLOWDOWN_MIN_STEP = 0.02
"""Least relative lowering of the limits per step (so the steps always progress)."""

TORQUE_SLOWDOWN_STEPS = 30

_TIME_TOL_S = 1e-9

MOVE_LENGTH_SLACK_S = 1e-6
"""How much shorter [s] than the length it is asked for a jerk-limited transition may
come out (Ruckig fills a minimum duration to its own time precision, well below
this); only used to prove that a candidate cannot start in time, so that it is not
computed."""


# --------------------------------------------------------------------------- errors

class InfeasibleBlend(InfeasibleGesture):
    """No blend up to :data:`MAX_BLEND_S` between two states respects the limits.

    Args:
        label: ``"a -> b"`` (gesture labels or ``rest``).
        reason: the failing limit of the longest blend tried.
        duration_s: the longest blend duration tried [s].
    """

    def __init__(self, label: str, reason: str, duration_s: float):
        self.duration_s = duration_s
        super().__init__(label, f"{reason} (blend lengthened up to {duration_s:.3f} s)")


class InfeasibleTrajectory(WavesyncError):
    """The composed, sampled trajectory violates the limits (it is never written).

    Args:
        report: the failed :class:`~.limit_checks.LimitReport`.
    """

    def __init__(self, report: LimitReport):
        self.report = report
        w = report.worst_joint()
        torque = "" if report.torque is None else f", {report.torque.describe()}"
        super().__init__(
            f"composed trajectory violates the limits: max velocity ratio {report.max_velocity_ratio:.3f}, "
            f"max acceleration ratio {report.max_acceleration_ratio:.3f}, {report.position_violations} "
            f"position violation(s); worst joint {w.name}{torque}")


# --------------------------------------------------------------------------- inputs

@runtime_checkable
class GestureMotion(Protocol):
    """A gesture the composer can play at any duration.

    Attributes:
        label: the gesture's label (for messages).
        nominal_duration_s: D0 in [s], the styled clip's own duration.
        stroke_phase: phase phi in (0, 1) of the stroke within the clip.
    """

    @property
    def label(self) -> str:
        """The gesture's label (for messages)."""
        ...

    @property
    def nominal_duration_s(self) -> float:
        """D0 in [s], the styled clip's own duration."""
        ...

    @property
    def stroke_phase(self) -> float:
        """Phase phi in (0, 1) of the stroke within the clip."""
        ...

    def sample(self, t_local_s: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions [rad], velocities [rad/s], accelerations [rad/s^2], each (K, n_joints).

        Args:
            t_local_s: times in [s] from the gesture's start, shape (K,), in [0, duration_s].
            duration_s: the scheduled duration D in [s] (the motion is time-scaled to it).
        """
        ...


@dataclass(frozen=True, eq=False)
class DMPMotion:
    """A styled DMP rollout, time-scaled uniformly to the scheduled duration.

    Attributes:
        dmp: the clip's DMP (nominal duration T = ``dmp.duration_s``).
        modulation: its style (amplitude, anticipation, offset, weight noise).
        nominal_duration_s: styled nominal duration D0 in [s] (``T / tempo``).
        stroke_phase: stroke phase phi in (0, 1).
        label: the gesture label.
    """

    dmp: DMP
    modulation: Modulation
    nominal_duration_s: float
    stroke_phase: float
    label: str = "gesture"

    def sample(self, t_local_s: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`GestureMotion.sample`; ``tau = duration_s / T`` (exact time scaling)."""
        t = np.clip(np.asarray(t_local_s, dtype=float), 0.0, duration_s)
        r = self.dmp.rollout(t, tau=self.dmp.tau_for_duration(duration_s), modulation=self.modulation)
        if r.qd is None or r.qdd is None:  # derivatives=True (the default) always fills them
            raise RuntimeError("DMP.rollout returned no derivatives")
        return r.q, r.qd, r.qdd


class KeyframeMotion:
    """Raw keyframes (the ``no_dmp`` ablation): a C2 cubic spline through the clip.

    The spline has zero end velocities (``bc_type="clamped"``: clips start and end
    at rest); asked for another duration it is scaled uniformly in time, but the
    ``no_dmp`` schedule always plays it at its nominal duration.

    Args:
        q: keyframes in [rad], shape (n_frames >= 2, n_joints).
        fps: keyframe rate in [Hz].
        stroke_phase: stroke phase phi in (0, 1).
        label: the gesture label.
    """

    def __init__(self, q: np.ndarray, fps: float, stroke_phase: float = 0.5, label: str = "gesture"):
        from scipy.interpolate import CubicSpline

        q = np.asarray(q, dtype=float)
        if q.ndim != 2 or q.shape[0] < 2:
            raise InputError(label, "q", f"expected shape (n_frames >= 2, n_joints), got {q.shape}")
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(label, "fps", f"expected > 0, got {fps!r}")
        self.label = label
        self.stroke_phase = float(stroke_phase)
        self.nominal_duration_s = (q.shape[0] - 1) / float(fps)
        t = np.arange(q.shape[0]) / float(fps)
        self._spline = CubicSpline(t, q, axis=0, bc_type="clamped")

    def sample(self, t_local_s: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`GestureMotion.sample`."""
        c = self.nominal_duration_s / duration_s
        t = np.clip(np.asarray(t_local_s, dtype=float) * c, 0.0, self.nominal_duration_s)
        return self._spline(t), self._spline(t, 1) * c, self._spline(t, 2) * (c * c)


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
            are enforced (:attr:`~.robot.Robot.torque_limited`), else None.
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
        """From a :class:`~.robot.Robot` (effective limits, neutral pose; its jerk limits with ``jerk``)."""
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
        max_blend_s: longest blend in [s] before :class:`InfeasibleBlend`.
        audio_rate_hz: when given, every delay the composer adds is rounded *up* to
            whole audio samples, so the motion shifts exactly as much as
            :func:`~.speech.insert_pauses` shifts the audio.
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


# --------------------------------------------------------------------------- blends

State = tuple[np.ndarray, np.ndarray, np.ndarray]
"""An instant of the trajectory: (q [rad], qd [rad/s], qdd [rad/s^2]), each of shape (n_joints,)."""


@dataclass(frozen=True, eq=False)
class Blend:
    """A transition from state A at ``t0_s`` to state B at ``t0_s + duration_s``.

    Attributes:
        t0_s: start time in [s] (final timeline).
        duration_s: length T in [s] (> 0).
        coeffs: a quintic's coefficients of x(u) = sum_k c_k u^k in the blend phase
            u = (t - t0)/T, shape (6, n_joints) (:func:`.quintic.coefficients`), or a
            :class:`~.jerkmove.JerkLimitedMove` (``transitions="jerk_limited"``).
        kind: ``"start"`` (rest -> gesture), ``"handover"`` (gesture -> gesture at
            their crossover windows), ``"via_rest"`` (one of a pair: gesture -> rest
            pose, then rest pose -> next gesture, with the rest pose held between,
            when no direct hand-over respects the limits and the clearance),
            ``"end"`` (gesture -> rest).
        before, after: gesture indices on either side (None for rest).
        delay_s: time in [s] this blend added to the timeline (a pause).
    """

    t0_s: float
    duration_s: float
    coeffs: np.ndarray | JerkLimitedMove
    kind: str
    before: int | None
    after: int | None
    delay_s: float = 0.0

    @property
    def t1_s(self) -> float:
        """End time in [s]."""
        return self.t0_s + self.duration_s

    def evaluate(self, t_s: np.ndarray) -> State:
        """Q [rad], qd [rad/s], qdd [rad/s^2] at absolute times ``t_s`` [s] (shape (K,)), each (K, n_joints)."""
        x = _evaluate_blend(self.coeffs, np.asarray(t_s, dtype=float) - self.t0_s, self.duration_s)
        return x[:, 0], x[:, 1], x[:, 2]


def _evaluate_blend(c: np.ndarray | JerkLimitedMove, t_local_s: np.ndarray, duration_s: float,
                    order: int = 2) -> np.ndarray:
    """A blend (quintic coefficients or a jerk-limited move) at local times [s]: shape (K, order + 1, n)."""
    if isinstance(c, JerkLimitedMove):
        return c.evaluate(t_local_s, order)
    return quintic.evaluate(c, np.asarray(t_local_s) / duration_s, duration_s, order=order)


def quintic_blend(q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, q1: np.ndarray, v1: np.ndarray,
                  a1: np.ndarray, duration_s: float) -> np.ndarray:
    """Coefficients (6, n) of the quintic matching (q, v, a) at both ends of ``duration_s``.

    Positions [rad], velocities [rad/s] and accelerations [rad/s^2] of shape (n,);
    :func:`.quintic.coefficients` for one duration [s]. Rest to rest it is the
    minimum-jerk profile ``q0 + (q1 - q0)(10u^3 - 15u^4 + 6u^5)``.
    """
    return quintic.coefficients(q0, v0, a0, q1, v1, a1, float(duration_s))


def rest_to_rest_time(h: np.ndarray, lim: JointLimits, frac: float = BLEND_LIMIT_FRACTION) -> float:
    """Shortest minimum-jerk rest-to-rest time for the displacement ``h`` [s]:
    max |v| = 1.875 |h| / T, max |a| = 5.7735 |h| / T^2 and max |j| = 60 |h| / T^3."""
    ah = np.abs(h)
    T = max(np.max(1.875 * ah / (frac * lim.velocity)), np.sqrt(np.max(5.7735 * ah / (frac * lim.acceleration))))
    if lim.jerk is not None:
        T = max(T, np.cbrt(np.max(60.0 * ah / (frac * lim.jerk))))
    return float(T)


_GRID_BASIS = quintic.power_basis(np.linspace(0.0, 1.0, BLEND_GRID_POINTS), 3, 1.0)
"""Powers of the blend phase and their phase derivatives on the check grid, shape (G, 4, 6)."""


def _feasible_mask(c: np.ndarray, Ts: np.ndarray, lim: JointLimits, frac: float) -> np.ndarray:
    """Which of K quintics pass the grid check, shape (K,).

    Args:
        c: coefficients, shape (K, 6, n_joints).
        Ts: their durations [s], shape (K,).
        lim: the limits (velocity and acceleration at ``frac`` of them).
        frac: fraction of the velocity and acceleration limits allowed.
    """
    basis = _GRID_BASIS if lim.jerk is not None else _GRID_BASIS[:, :3]
    x = np.einsum("grm,kmn->rkgn", basis, c)                            # (3 or 4, K, G, n), phase derivatives
    q = x[0]
    qd = x[1] / Ts[:, None, None]
    qdd = x[2] / (Ts * Ts)[:, None, None]
    ok = (np.abs(qd) <= frac * lim.velocity).all(axis=(1, 2))
    ok &= (np.abs(qdd) <= frac * lim.acceleration).all(axis=(1, 2))
    if lim.jerk is not None:       # a quintic's jerk is quadratic in u: the grid sees its peak
        ok &= (np.abs(x[3] / (Ts ** 3)[:, None, None]) <= frac * lim.jerk).all(axis=(1, 2))
    # between grid points a position can exceed its grid maximum by at most
    # h^2/8 * max|qdd| (h = grid step in [s]); keep that much from the limits
    slack = ((Ts / (BLEND_GRID_POINTS - 1)) ** 2 / 8.0)[:, None, None] * lim.acceleration
    ok &= ((q >= lim.lower + slack) & (q <= lim.upper - slack)).all(axis=(1, 2))
    return ok


def _shortest_quintic_kinematic(state_a: State, state_b: State, length0: float, lim: JointLimits,
                                p: ComposeParams, t_max: float) -> tuple[float, np.ndarray] | None:
    """Shortest single quintic of length >= length0 (<= t_max) [s] passing the check, or None.

    Returns ``(T [s], coefficients (6, n_joints))``.  Feasibility is not monotone in
    the length (long blends let the boundary accelerations build up velocity: their
    terms scale with a*T), so the lengths are scanned on a geometric grid, then
    bisected below the first feasible one."""
    def coeffs(Ts: np.ndarray) -> np.ndarray:
        return quintic.coefficients(*state_a, *state_b, Ts)

    T0 = max(length0, _TIME_TOL_S)
    c0 = coeffs(np.array([T0]))
    if _feasible_mask(c0, np.array([T0]), lim, p.limit_fraction)[0]:
        return T0, c0[0]
    start = max(T0, p.min_blend_s)
    k = max(1, int(math.ceil(math.log(max(t_max, start * BLEND_GROWTH) / start) / math.log(BLEND_GROWTH))))
    Ts = start * BLEND_GROWTH ** np.arange(0, k + 1)
    Ts = Ts[(Ts > T0) & (Ts <= t_max * (1 + 1e-12))]
    if Ts.size == 0:
        return None
    ok = _feasible_mask(coeffs(Ts), Ts, lim, p.limit_fraction)
    if not ok.any():
        return None
    i = int(np.argmax(ok))
    lo, hi = (Ts[i - 1] if i > 0 else T0), Ts[i]
    for _ in range(BLEND_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if _feasible_mask(coeffs(np.array([mid])), np.array([mid]), lim, p.limit_fraction)[0]:
            hi = mid
        else:
            lo = mid
    return hi, coeffs(np.array([hi]))[0]


def _shortest_move_kinematic(state_a: State, state_b: State, length0: float, lim: JointLimits,
                             p: ComposeParams) -> tuple[float, JerkLimitedMove | np.ndarray] | None:
    """Ruckig's time-optimal jerk-limited move from A to B, lasting at least ``length0`` [s]
    (and at most ``max_blend_s``), as ``(T [s], move)``; None when there is none."""
    if lim.jerk is None:
        raise InputError("compose parameters", "transitions", "jerk-limited transitions need jerk limits")
    fastest = jerk_limited_move(state_a, state_b, lim.velocity, lim.acceleration, lim.jerk, lower=lim.lower,
                                upper=lim.upper)
    if fastest is None or fastest.duration_s > p.max_blend_s:
        return None
    T = max(length0, fastest.duration_s, _TIME_TOL_S)
    # the smoothest transition of that length is the quintic (minimum jerk for its end
    # states); Ruckig's profile rides on the jerk limit, so it is used only where no
    # quintic of the length fits the limits
    c = quintic.coefficients(*state_a, *state_b, np.array([T]))
    if _feasible_mask(c, np.array([T]), lim, p.limit_fraction)[0]:
        return T, c[0]
    if T > fastest.duration_s + _TIME_TOL_S:
        move = jerk_limited_move(state_a, state_b, lim.velocity, lim.acceleration, lim.jerk, lower=lim.lower,
                                 upper=lim.upper, minimum_duration_s=T)
        if move is None:
            return None
        return move.duration_s, move
    return fastest.duration_s, fastest


def blend_torque_ratio(blend: tuple[float, Any], lim: JointLimits, below: float | None = None) -> float:
    """Largest |torque| / effort limit over a blend ``(T [s], coefficients or move)``
    (0 when the limits carry no torque model).

    Measured at :data:`BLEND_TORQUE_POINTS` instants; with ``below``, first at
    :data:`BLEND_TORQUE_SCREEN_POINTS`, and that coarse maximum is returned when it plus
    the largest change between neighbouring samples stays under ``below`` (a smooth
    curve cannot rise between two samples by more than about that much), which most
    blends, far from their motors' limits, do at a quarter of the cost.
    """
    if lim.torque is None:
        return 0.0
    T, c = blend

    def ratios(n: int) -> np.ndarray:
        x = _evaluate_blend(c, np.linspace(0.0, T, n), T, order=2)
        assert lim.torque is not None
        return lim.torque.ratios(lim.torque.torques(x[:, 0], x[:, 1], x[:, 2])).max(axis=1, initial=0.0)

    if below is not None:
        coarse = ratios(BLEND_TORQUE_SCREEN_POINTS)
        if float(coarse.max(initial=0.0) + np.abs(np.diff(coarse)).max(initial=0.0)) <= below:
            return float(coarse.max(initial=0.0))
    return float(ratios(BLEND_TORQUE_POINTS).max(initial=0.0))


def _within_torque(find: Callable[[JointLimits], tuple[float, Any] | None], lim: JointLimits,
                   frac: float) -> tuple[float, Any] | None:
    """``find(lim)``, or, when its blend needs more than ``frac`` of an effort limit,
    ``find`` with the acceleration and jerk limits lowered (:func:`_slower`) in turn
    until it does not; None when none within :data:`TORQUE_SLOWDOWN_STEPS` does.

    Lower accelerations lower the inertial part of the torques (``M(q) qdd``); what
    gravity alone needs along the blend cannot be lowered by slowing it, so such a
    blend is given up.  Where the torques fit at once, the blend is the kinematic one,
    unchanged.
    """
    return _within_torque_limits(find, lim, frac)[0]


def _within_torque_limits(find: Callable[[JointLimits], tuple[float, Any] | None], lim: JointLimits,
                          frac: float) -> tuple[tuple[float, Any] | None, JointLimits]:
    """:func:`_within_torque`, and the (lowered) limits its blend was planned to."""
    found = find(lim)
    if found is None or lim.torque is None:
        return found, lim
    scaled = lim
    for _ in range(TORQUE_SLOWDOWN_STEPS):
        ratio = blend_torque_ratio(found, lim, frac)
        if ratio <= frac:
            return found, scaled
        scaled = _slower(scaled, ratio, frac)
        found = find(scaled)
        if found is None:
            return None, scaled
    return (found if blend_torque_ratio(found, lim, frac) <= frac else None), scaled


def _slower(lim: JointLimits, ratio: float, frac: float) -> JointLimits:
    """``lim`` with its acceleration and jerk limits lowered for a blend at ``ratio`` of
    its effort limits: by ``frac / ratio`` (the inertial torques scale with the
    acceleration, so this is about what is missing when gravity is small), at least
    :data:`TORQUE_SLOWDOWN_MIN_STEP` and at most :data:`TORQUE_SLOWDOWN`."""
    k = min(1.0 - TORQUE_SLOWDOWN_MIN_STEP, max(TORQUE_SLOWDOWN, frac / ratio))
    return replace(lim, acceleration=lim.acceleration * k, jerk=None if lim.jerk is None else lim.jerk * k)


def _shortest_quintic(state_a: State, state_b: State, length0: float, lim: JointLimits, p: ComposeParams,
                      t_max: float) -> tuple[float, np.ndarray] | None:
    """:func:`_shortest_quintic_kinematic`, slowed where the blend's torques exceed the
    effort limits (:func:`_within_torque`)."""
    return _within_torque(lambda lm: _shortest_quintic_kinematic(state_a, state_b, length0, lm, p, t_max), lim,
                          p.limit_fraction)


def _shortest_move(state_a: State, state_b: State, length0: float, lim: JointLimits,
                   p: ComposeParams) -> tuple[float, JerkLimitedMove | np.ndarray] | None:
    """:func:`_shortest_move_kinematic`, slowed where the blend's torques exceed the
    effort limits (:func:`_within_torque`)."""
    return _within_torque(lambda lm: _shortest_move_kinematic(state_a, state_b, length0, lm, p), lim,
                          p.limit_fraction)


def _exact_move(state_a: State, state_b: State, duration_s: float, lim: JointLimits,
                p: ComposeParams) -> tuple[float, JerkLimitedMove | np.ndarray] | None:
    """The transition from A to B lasting ``duration_s`` [s] (at least its shortest) within
    the limits, the effort limits included.

    The kinematic one where its torques fit; else, lowering the acceleration and jerk
    limits in turn while a move still fits the duration; else Ruckig's move of that
    duration under the lowered limits of the shortest move that fits the torques (the
    one the composer measured the slot by). Where none fits the margin, the candidate
    of the slot's length with the least torque (the trajectory's own check has the last
    word).
    """
    kinematic = _shortest_move_kinematic(state_a, state_b, duration_s, lim, p)
    if kinematic is None or lim.torque is None:
        return kinematic
    found, scaled = kinematic, lim
    best: tuple[float, tuple[float, Any]] = (math.inf, kinematic)     # (ratio, move) of the slot's length
    for _ in range(TORQUE_SLOWDOWN_STEPS + 1):
        if found[0] > duration_s + _TIME_TOL_S:
            break
        ratio = blend_torque_ratio(found, lim, p.limit_fraction)
        if ratio <= p.limit_fraction:
            return found
        best = min(best, (ratio, found), key=lambda rb: rb[0])
        scaled = _slower(scaled, ratio, p.limit_fraction)
        nxt = _shortest_move_kinematic(state_a, state_b, duration_s, scaled, p)
        if nxt is None:
            break
        found = nxt
    fastest, slow = _within_torque_limits(lambda lm: _shortest_move_kinematic(state_a, state_b, 0.0, lm, p),
                                          lim, p.limit_fraction)
    if fastest is not None and fastest[0] <= duration_s + _TIME_TOL_S and slow.jerk is not None:
        move = jerk_limited_move(state_a, state_b, slow.velocity, slow.acceleration, slow.jerk, lower=slow.lower,
                                 upper=slow.upper, minimum_duration_s=duration_s)
        if move is not None and blend_torque_ratio((move.duration_s, move), lim, p.limit_fraction) <= p.limit_fraction:
            return move.duration_s, move
    return best[1]      # the least torque of the slot's length (within the margin, or refused later)


def _bridge(state_a: State, state_b: State, length0: float, lim: JointLimits, p: ComposeParams,
            label: str) -> tuple[float, np.ndarray]:
    """The shortest quintic ``(T [s], coefficients (6, n_joints))`` of length >= length0
    from A to B within the limits, or :class:`InfeasibleBlend` when none up to
    ``max_blend_s`` exists."""
    one = _shortest_quintic(state_a, state_b, length0, lim, p, p.max_blend_s)
    if one is None:
        raise InfeasibleBlend(label, "no quintic respects the limits", p.max_blend_s)
    return one


# --------------------------------------------------------------------------- results

@dataclass(frozen=True, eq=False)
class GesturePiece:
    """A gesture's motion, played over its window of the final timeline.

    Attributes:
        t0_s, t1_s: the window in [s] (final timeline).
        index: the gesture's index in the plan.
        motion: its motion.
        start_s: the gesture's start in [s] (final timeline), the motion's local time 0.
        duration_s: its scheduled duration D in [s] (the motion is time-scaled to it).
    """

    t0_s: float
    t1_s: float
    index: int
    motion: GestureMotion
    start_s: float
    duration_s: float

    def evaluate(self, t_s: np.ndarray) -> State:
        """Q [rad], qd [rad/s], qdd [rad/s^2] at absolute times ``t_s`` [s] (shape (K,)), each (K, n_joints)."""
        return self.motion.sample(np.asarray(t_s, dtype=float) - self.start_s, self.duration_s)


@dataclass(frozen=True, eq=False)
class Timeline:
    """The composed motion as ordered pieces, evaluated analytically at any time.

    Attributes:
        pieces: the blends and the gesture windows, in time order (ascending ``t0_s``).
        rest: the rest pose in [rad], shape (n_joints,) (read-only), held with zero
            velocity and acceleration outside every piece: before the first, after
            the last, and between the two blends of a pass through the rest pose.
    """

    pieces: tuple[Blend | GesturePiece, ...]
    rest: np.ndarray

    def __post_init__(self) -> None:
        rest = np.array(self.rest, dtype=float)
        rest.setflags(write=False)
        object.__setattr__(self, "pieces", tuple(self.pieces))
        object.__setattr__(self, "rest", rest)

    @property
    def end_s(self) -> float:
        """End in [s] of the last piece (0 without pieces)."""
        return self.pieces[-1].t1_s if self.pieces else 0.0

    def evaluate(self, t_s: float | np.ndarray) -> State:
        """Q [rad], qd [rad/s], qdd [rad/s^2] at times ``t_s`` [s] (scalar or shape (K,)), each (K, n_joints).

        A time belongs to the last piece that starts at or before it when it is
        not past that piece's end (by more than 1e-9 s), else to the rest pose.
        """
        ts = np.atleast_1d(np.asarray(t_s, dtype=float))
        n = len(self.rest)
        q = np.broadcast_to(self.rest, (len(ts), n)).copy()
        qd = np.zeros((len(ts), n))
        qdd = np.zeros((len(ts), n))
        if not self.pieces:
            return q, qd, qdd
        starts = np.array([pc.t0_s for pc in self.pieces])
        idx = np.searchsorted(starts, ts, side="right") - 1
        for k, piece in enumerate(self.pieces):
            sel = np.flatnonzero((idx == k) & (ts <= piece.t1_s + _TIME_TOL_S))
            if sel.size:
                q[sel], qd[sel], qdd[sel] = piece.evaluate(ts[sel])
        return q, qd, qdd


@dataclass(frozen=True, eq=False)
class Composition:
    """What :func:`compose` returns.

    Attributes:
        trajectory: the sampled trajectory.
        plan: the input plan with every composer delay applied (gestures, words,
            pauses, ``total_delay_s``; a lengthened blend adds to the delay of the
            gesture after it), times in the final timeline (t = 0 is the start of
            both the trajectory and the audio).
        blends: every blend, in time order.
        windows: per gesture, the interval ``(t0, t1)`` [s] it actually plays
            (its crossover window minus the blends' trims), or None if not played.
        lead_in_s: silence in [s] inserted before the first word so that the motion
            (rest -> first gesture) starts at t >= 0; included in the plan's pauses.
        report: :func:`~.limit_checks.check_limits` of the sampled trajectory.
        timeline: the blends and the played windows as one piecewise function
            (what ``trajectory`` samples).
    """

    trajectory: Trajectory
    plan: Plan
    blends: tuple[Blend, ...]
    windows: tuple[tuple[float, float] | None, ...]
    lead_in_s: float
    report: LimitReport
    timeline: Timeline

    def state_at(self, t_s: float | np.ndarray) -> State:
        """The composed motion at any times [s] (scalar or shape (K,)): q, qd, qdd, each (K, n_joints)."""
        return self.timeline.evaluate(t_s)


# --------------------------------------------------------------------------- composer steps

def _round_up(x: float, rate: int | None) -> float:
    """``x`` [s] rounded up to whole samples of ``rate`` [Hz] (unchanged without a rate or when <= 0)."""
    if rate is None or x <= 0:
        return x
    return math.ceil(x * rate - 1e-9) / rate


CACHE_MAX_ENTRIES = 4096
"""Entries a :class:`ComposeCache` keeps per kind of answer (the oldest go first): the
answers of a few dialogues (a 10-word sentence leaves ~100 states and ~60 blends), a
few tens of MB at most."""


class _Bounded(dict):
    """A dict that forgets its oldest entries beyond ``max_entries`` (a cache: an
    answer forgotten is computed again, the same). Writes hold a lock: planners in
    several threads share one cache (two threads that compute the same answer store
    equal values)."""

    def __init__(self, max_entries: int = CACHE_MAX_ENTRIES):
        super().__init__()
        self.max_entries = max_entries
        self._lock = threading.Lock()

    def __setitem__(self, key, value) -> None:
        with self._lock:
            if key not in self and len(self) >= self.max_entries:
                del self[next(iter(self))]
            super().__setitem__(key, value)

    def setdefault(self, key, default=None):
        with self._lock:
            if key not in self:
                if len(self) >= self.max_entries:
                    del self[next(iter(self))]
                super().__setitem__(key, default)
            return self[key]


def _limits_fingerprint(limits: JointLimits) -> bytes:
    """The values of everything in ``limits`` that a blend or a state depends on (the
    torque model by its :attr:`~.dynamics.TorqueModel.fingerprint`)."""
    arrays = (limits.lower, limits.upper, limits.velocity, limits.acceleration, limits.rest,
              np.zeros(0) if limits.jerk is None else limits.jerk)
    torque = b"none" if limits.torque is None else limits.torque.fingerprint
    return hashlib.blake2b(b"|".join([*(np.ascontiguousarray(a, dtype=float).tobytes() for a in arrays),
                                      "\0".join(limits.joint_names).encode(), torque]), digest_size=16).digest()


@dataclass(eq=False)
class ComposeCache:
    """The answers of the composer's pure steps, kept across dialogues (``fluent`` streaming).

    A gesture's state at a local time, the shortest blend or move between two states,
    a blend's clearance and a window's limit check are pure functions of their inputs,
    and these dicts are keyed by those inputs exactly (the motion object, the floats
    and array bytes as they are, the composer parameters): an answer found here is the
    answer a fresh computation gives, bit for bit, so a composition does not depend on
    what was composed before with the same cache. (A :class:`ComposeMemo` alone also
    answers hand-overs and window checks by *rounded* relative times; those answers
    stay with the memo of one dialogue and are never put here.)

    One cache serves one set of limits (checked by value); the answers of different
    limits never mix. Each kind keeps its newest :data:`CACHE_MAX_ENTRIES` answers.

    Attributes:
        states, blends, moves, quintics, clearances: as in :class:`ComposeMemo`.
        windows: the played windows found within the limits, by exact times
            ``(motion, window start, window end, gesture start, duration)`` [s].
        distances: for the pipeline's audit, the smallest self-distance [m] and the
            torque report of a trajectory by the digest of its samples (and the robot
            and stride).
        transitions: for the pipeline's scheduler, the stroke-to-stroke transition
            estimate [s] by the exact poses and composer parameters.
    """

    states: dict[tuple, State] = field(default_factory=_Bounded)
    blends: dict[tuple, tuple[float, Any] | None] = field(default_factory=_Bounded)
    moves: dict[tuple, tuple[float, Any] | None] = field(default_factory=_Bounded)
    quintics: dict[tuple, tuple[float, Any] | None] = field(default_factory=_Bounded)
    clearances: dict[Callable[[np.ndarray], float], dict[bytes, float]] = field(default_factory=_Bounded)
    windows: dict[tuple, None] = field(default_factory=_Bounded)
    distances: dict[tuple, Any] = field(default_factory=_Bounded)
    transitions: dict[tuple, float] = field(default_factory=_Bounded)
    fingerprint: bytes | None = None

    def memo(self, limits: JointLimits) -> ComposeMemo:
        """A fresh :class:`ComposeMemo` (for the compositions of one dialogue under
        ``limits``) that reads and fills this cache.

        Raises:
            InputError: the cache has served other limits.
        """
        fp = _limits_fingerprint(limits)
        if self.fingerprint is None:
            self.fingerprint = fp
        elif self.fingerprint != fp:
            raise InputError("compose", "cache", "a compose cache serves compositions under one set of limits")
        return ComposeMemo(states=self.states, blends=self.blends, moves=self.moves, quintics=self.quintics,
                           clearances=self.clearances, limits=limits, cache=self)


@dataclass(eq=False)
class ComposeMemo:
    """What the composer computed, kept for a later composition of the same gestures.

    A long dialogue is composed again after some gestures give way (the fluent pass);
    most hand-overs are then asked the same questions. Gesture states, blends and
    clearance answers are looked up by their exact inputs. Hand-overs and window checks
    are looked up by their times relative to the pair (or the gesture), rounded to
    :data:`HANDOVER_KEY_S`: a pause earlier in the speech moves them by a float sum,
    and the memo then answers with what it computed for inputs that differ by rounding
    (the result differs from recomputing it by rounding too). The same plan composed
    twice with one memo gives the same composition. Pass one memo to every
    :func:`compose` of one set of motions and limits; it holds them alive.

    Attributes:
        states: ``(motion, t_local [s], duration [s]) -> State``.
        blends: ``(state bytes, gap [s], params) -> (T [s], blend) | None``.
        moves, quintics: ``(state bytes, length [s], params) -> (T [s], blend) | None``:
            the shortest jerk-limited move (:func:`_shortest_move`) and quintic
            (:func:`_shortest_quintic`) between two states.
        clearances: per clearance function, the digest of a blend's sampled
            configurations -> its clearance [m].
        handovers: a hand-over's inputs -> its blends, trimmed windows and delay.
        windows: the played windows found within the limits (motion, edges, duration).
        limits: the limits it serves (set by the first :func:`compose`).
        cache: the :class:`ComposeCache` whose dicts it shares (:meth:`ComposeCache.memo`),
            or None.
    """

    states: dict[tuple, State] = field(default_factory=dict)
    blends: dict[tuple, tuple[float, Any] | None] = field(default_factory=dict)
    moves: dict[tuple, tuple[float, Any] | None] = field(default_factory=dict)
    quintics: dict[tuple, tuple[float, Any] | None] = field(default_factory=dict)
    clearances: dict[Callable[[np.ndarray], float], dict[bytes, float]] = field(default_factory=dict)
    handovers: dict[tuple, Any] = field(default_factory=dict)
    windows: set[tuple] = field(default_factory=set)
    limits: JointLimits | None = None
    cache: ComposeCache | None = None


@dataclass(frozen=True, eq=False)
class _Context:
    """What every composer step reads: the schedule, the motions, the limits, the parameters.

    Attributes:
        gestures: ``plan.gestures`` (schedule timeline, before the composer's delays).
        motions: one per gesture (None: not played).
        limits: joint limits and rest pose.
        params: composer parameters.
        clearance: ``clearance(q (K, n_joints)) -> float`` [m], or None.
        rest: the rest pose as a state (zero velocity and acceleration).
        memo: answers of earlier compositions (:class:`ComposeMemo`).
    """

    gestures: tuple[ScheduledGesture, ...]
    motions: tuple[GestureMotion | None, ...]
    limits: JointLimits
    params: ComposeParams
    clearance: Callable[[np.ndarray], float] | None
    rest: State
    memo: ComposeMemo

    def motion(self, j: int) -> GestureMotion:
        """Gesture ``j``'s motion; only played gestures (which have one) are asked for it."""
        motion = self.motions[j]
        if motion is None:
            raise RuntimeError(f"gesture {j} is not played and has no motion")
        return motion

    def state(self, j: int, t_s: float, shift_s: float) -> State:
        """Gesture ``j``'s state at time ``t_s`` [s] of a timeline that delays it by ``shift_s`` [s]."""
        g = self.gestures[j]
        motion, t_local = self.motion(j), t_s - (g.start_s + shift_s)
        key = (motion, t_local, g.duration_s)
        hit = self.memo.states.get(key)
        if hit is None:
            q, qd, qdd = motion.sample(np.array([t_local]), g.duration_s)
            hit = (q[0], qd[0], qdd[0])
            for a in hit:
                a.setflags(write=False)
            self.memo.states[key] = hit
        return hit

    def gap(self, a: int, b: int, end_a: float, start_b: float, delays: _Delays) -> _Gap:
        """From gesture ``a`` at its window end ``end_a`` to ``b`` at its window start ``start_b``
        (schedule times [s]), on the timeline with the delays so far."""
        ta, tb = end_a + delays.shift[a], start_b + delays.total
        return _Gap(ta, tb, self.state(a, ta, delays.shift[a]), self.state(b, tb, delays.total))

    def clear(self, blend: tuple[float, Any]) -> bool:
        """Whether the blend ``(T [s], coefficients (6, n_joints))`` keeps the clearance
        >= 0 at :data:`BLEND_COLLISION_RATE_HZ` (always True without a clearance)."""
        if self.clearance is None:
            return True
        T, c = blend
        u = np.linspace(0.0, 1.0, max(3, int(math.ceil(T * BLEND_COLLISION_RATE_HZ)) + 1))
        q = np.ascontiguousarray(_evaluate_blend(c, u * T, T, order=0)[:, 0])
        key = hashlib.blake2b(q.tobytes(), digest_size=16).digest()
        answers = self.memo.clearances.setdefault(self.clearance, _Bounded())
        if key not in answers:       # a recomposition asks again about the blends it did not change
            answers[key] = self.clearance(q)
        return answers[key] >= 0.0

    def shortest(self, gap: _Gap) -> tuple[float, Any] | None:
        """The shortest blend over at least ``gap`` within the limits (see :func:`_shortest_quintic`
        and :func:`_shortest_move`)."""
        key = (b"".join(a.tobytes() for a in (*gap.state0, *gap.state1)), gap.length_s, self.params)
        if key in self.memo.blends:
            return self.memo.blends[key]
        found: tuple[float, Any] | None
        if self.params.transitions == "jerk_limited":
            found = _shortest_move(gap.state0, gap.state1, gap.length_s, self.limits, self.params)
        else:
            found = _shortest_quintic(gap.state0, gap.state1, gap.length_s, self.limits, self.params,
                                      self.params.max_blend_s)
        self.memo.blends[key] = _read_only(found)
        return found

    def exactly(self, state_a: State, state_b: State, duration_s: float) -> Any:
        """The blend from A to B lasting exactly ``duration_s`` [s] (longer than the shortest)."""
        if self.params.transitions == "jerk_limited":
            found = _exact_move(state_a, state_b, duration_s, self.limits, self.params)
            if found is None:
                raise InfeasibleBlend("blend", "no jerk-limited move", duration_s)
            return found[1]
        return quintic_blend(*state_a, *state_b, duration_s)

    def move(self, state_a: State, state_b: State, length0: float) -> tuple[float, Any] | None:
        """:func:`_shortest_move` from A to B of at least ``length0`` [s], memoized by its exact inputs."""
        key = (b"".join(a.tobytes() for a in (*state_a, *state_b)), float(length0), self.params)
        if key not in self.memo.moves:
            self.memo.moves[key] = _read_only(_shortest_move(state_a, state_b, length0, self.limits, self.params))
        return self.memo.moves[key]

    def quintic(self, state_a: State, state_b: State, length0: float) -> tuple[float, Any] | None:
        """:func:`_shortest_quintic` from A to B of at least ``length0`` [s] (up to
        ``max_blend_s``), memoized by its exact inputs."""
        key = (b"".join(a.tobytes() for a in (*state_a, *state_b)), float(length0), self.params)
        if key not in self.memo.quintics:
            self.memo.quintics[key] = _read_only(_shortest_quintic(state_a, state_b, length0, self.limits,
                                                                   self.params, self.params.max_blend_s))
        return self.memo.quintics[key]

    def bridge_rest(self, state_a: State, state_b: State, label: str) -> tuple[float, Any]:
        """The shortest blend ``(T [s], coefficients)`` between a gesture state and the rest
        pose (either way), at least ``min_blend_s`` and the minimum-jerk rest-to-rest time
        of the displacement; :class:`InfeasibleBlend` when none exists."""
        p = self.params
        if p.transitions == "jerk_limited":
            found = self.move(state_a, state_b, p.min_blend_s)
            if found is None:
                raise InfeasibleBlend(label, "no jerk-limited move respects the limits", p.max_blend_s)
            return found
        length0 = max(p.min_blend_s, rest_to_rest_time(state_b[0] - state_a[0], self.limits, p.limit_fraction))
        return _bridge(state_a, state_b, length0, self.limits, p, label)


def _read_only(found: tuple[float, Any] | None) -> tuple[float, Any] | None:
    """A memoized blend, its quintic coefficients read-only (memos share them)."""
    if found is not None and isinstance(found[1], np.ndarray):
        found[1].setflags(write=False)
    return found


class _Gap(NamedTuple):
    """The time between two windows' edges [s] (timeline with the delays so far) and the states there."""

    t0_s: float
    t1_s: float
    state0: State
    state1: State

    @property
    def length_s(self) -> float:
        """``t1_s - t0_s`` [s] (0 at a hand-over at the crossover)."""
        return self.t1_s - self.t0_s


@dataclass(eq=False)
class _Windows:
    """The played windows [s] (schedule timeline), trimmed in place by the composer steps.

    Attributes:
        start, end: per played gesture, the window's current edges.
        start_max, end_min: how far they may move towards the stroke.
    """

    start: dict[int, float]
    end: dict[int, float]
    start_max: dict[int, float]
    end_min: dict[int, float]


@dataclass(eq=False)
class _Delays:
    """The composer's delays [s], accumulated left to right.

    Attributes:
        shift: per gesture of the plan, the total composer delay before it.
        own: per gesture, the delay its incoming blend added.
        total: the total so far (the shift of the next gesture reached).
    """

    shift: dict[int, float]
    own: list[float]
    total: float = 0.0

    @classmethod
    def none(cls, n_gestures: int) -> _Delays:
        """No delay for any of ``n_gestures`` gestures."""
        return cls({j: 0.0 for j in range(n_gestures)}, [0.0] * n_gestures)

    def reach(self, first: int, stop: int) -> None:
        """Gestures ``first .. stop - 1`` are delayed by the total so far."""
        for j in range(first, stop):
            self.shift[j] = self.total

    def add(self, j: int, extra_s: float) -> None:
        """Delay gesture ``j`` and every later one by ``extra_s`` [s] more."""
        self.total += extra_s
        self.own[j] += extra_s
        self.reach(j, len(self.own))


def _played(plan: Plan, motions: Sequence[GestureMotion | None]) -> list[int]:
    """Indices of the gestures played: with a motion and a window of at least
    :data:`MIN_WINDOW_S` (a gesture with a motion but no window is logged)."""
    gs = plan.gestures
    played = [j for j, g in enumerate(gs)
              if motions[j] is not None and g.crossover_out_s - g.crossover_in_s >= MIN_WINDOW_S]
    for j, g in enumerate(gs):
        if motions[j] is not None and j not in played:
            logger.warning("gesture %d (%s) has an empty playing window (%s): not played", j, g.label,
                           plan.params.mode)
    return played


def _windows(gs: Sequence[ScheduledGesture], played: Sequence[int], p: ComposeParams) -> _Windows:
    """The crossover windows of the played gestures [s], and how far each edge may be
    trimmed: towards the stroke by at most ``max_trim_fraction`` of the edge -> stroke
    time (the stroke is never cut); the first gesture's start, which the blend from rest
    trims, by ``max_start_trim_fraction`` when that is set."""
    start = {j: gs[j].crossover_in_s for j in played}
    end = {j: gs[j].crossover_out_s for j in played}
    end_min = {j: end[j] - p.max_trim_fraction * max(0.0, end[j] - max(gs[j].peak_s, start[j])) for j in played}
    first = played[0] if played else None

    def share(j: int) -> float:
        return p.max_start_trim_fraction if j == first and p.max_start_trim_fraction is not None \
            else p.max_trim_fraction

    start_max = {j: start[j] + share(j) * max(0.0, min(gs[j].peak_s, end[j]) - start[j]) for j in played}
    return _Windows(start, end, start_max, end_min)


def _trim_short_gaps(played: Sequence[int], win: _Windows, p: ComposeParams) -> None:
    """Where consecutive played windows are closer than ``min_blend_s`` [s], trim the
    missing time from both (half each, within their room; ``win`` is updated)."""
    for a, b in zip(played[:-1], played[1:]):
        need = p.min_blend_s - (win.start[b] - win.end[a])
        if need <= 0:
            continue
        room_a = win.end[a] - win.end_min[a]
        room_b = win.start_max[b] - win.start[b]
        ta = min(room_a, 0.5 * need)
        tb = min(room_b, need - ta)
        ta = min(room_a, need - tb)
        win.end[a] -= ta
        win.start[b] += tb


def _check_windows(ctx: _Context, played: Sequence[int], win: _Windows) -> None:
    """Raise :class:`InfeasibleGesture` when a played window, at its scheduled duration,
    breaks the limits (sampled at :data:`GESTURE_CHECK_RATE_HZ`, analytic derivatives)."""
    lim = ctx.limits
    for j in played:
        g = ctx.gestures[j]
        # the same window of the same motion, checked by an earlier composition, is not checked again
        key = (ctx.motion(j), round((win.start[j] - g.start_s) / HANDOVER_KEY_S),
               round((win.end[j] - g.start_s) / HANDOVER_KEY_S), round(g.duration_s / HANDOVER_KEY_S))
        exact = (ctx.motion(j), win.start[j], win.end[j], g.start_s, g.duration_s)
        if key in ctx.memo.windows or (ctx.memo.cache is not None and exact in ctx.memo.cache.windows):
            ctx.memo.windows.add(key)
        if ctx.memo.cache is not None:
            ctx.memo.cache.windows[exact] = None
            continue
        k = max(2, int(math.ceil((win.end[j] - win.start[j]) * GESTURE_CHECK_RATE_HZ)) + 1)
        q, qd, qdd = ctx.motion(j).sample(np.linspace(win.start[j], win.end[j], k) - g.start_s, g.duration_s)
        rv = float(np.max(np.abs(qd) / lim.velocity))
        ra = float(np.max(np.abs(qdd) / lim.acceleration))
        rj = 0.0
        if lim.jerk is not None and k > 2:    # finite differences of the analytic acceleration
            dt = (win.end[j] - win.start[j]) / (k - 1)
            rj = float(np.max(np.abs(np.diff(qdd, axis=0)) / dt / lim.jerk))
        outside = bool(np.any(q < lim.lower - POSITION_TOL_RAD) or np.any(q > lim.upper + POSITION_TOL_RAD))
        if rv > 1.0 or ra > 1.0 or rj > 1.0 or outside:
            raise InfeasibleGesture(g.label, f"scheduled at {g.duration_s:.3f} s (tau {g.tau:.3f}): velocity ratio "
                                             f"{rv:.3f}, acceleration ratio {ra:.3f}"
                                             + (f", jerk ratio {rj:.3f}" if lim.jerk is not None else "")
                                             + (", outside the position limits" if outside else ""))
        ctx.memo.windows.add(key)
        if ctx.memo.cache is not None:
            ctx.memo.cache.windows[exact] = None


def _start_blend(ctx: _Context, plan: Plan, j0: int, win: _Windows) -> Blend:
    """The blend from rest into the first played gesture ``j0``, ending where its window starts.

    When it would start before the speech (needing a silent lead-in) or comes closer
    than the clearance, the window's start moves into the preparation (by
    :data:`TRIM_STEPS` of its room; ``win`` is updated) for the clear blend that
    starts latest, stopping at the first that starts with the speech.
    """
    t_needed = min(0.0, min((w.start_s for w in plan.words), default=0.0))
    label = f"rest -> {ctx.gestures[j0].label}"
    if ctx.params.transitions == "jerk_limited":
        smooth = _smoothest_start(ctx, j0, win, t_needed, label)
        if smooth is not None:
            return smooth

    def from_rest(e0: float) -> tuple[float, Any]:
        return ctx.bridge_rest(ctx.rest, ctx.state(j0, e0, 0.0), label)

    e0_0 = win.start[j0]
    T, c = from_rest(e0_0)
    if e0_0 - T >= t_needed and ctx.clear((T, c)):
        return Blend(e0_0 - T, T, c, "start", None, j0)
    # Candidates: the untrimmed window (first), then each trim step. The choice is the
    # first clear candidate that starts with the speech, else the clear one that starts
    # latest (the earliest of equals), else the untrimmed one. The clearance (the
    # costly test) is asked in the order that decides, and only until it has decided:
    # for a candidate that starts with the speech at once (trim order), for the others
    # only when none does, latest start first.
    room = win.start_max[j0] - e0_0
    cands = [(e0_0, T, c)]
    chosen = None
    for lam in ctx.params.trim_steps:
        e0 = e0_0 + lam * room
        try:
            T2, c2 = from_rest(e0)
        except InfeasibleBlend:     # too fast a state to reach from rest: trim less
            continue
        cands.append((e0, T2, c2))
        if e0 - T2 >= t_needed and ctx.clear((T2, c2)):
            chosen = len(cands) - 1
            break
    if chosen is None:
        starts = [e0 - T2 for e0, T2, _ in cands]
        early = sorted((k for k in range(len(cands)) if starts[k] < t_needed), key=lambda k: (-starts[k], k))
        chosen = next((k for k in early if ctx.clear(cands[k][1:])), 0)
    win.start[j0], T, c = cands[chosen]
    return Blend(win.start[j0] - T, T, c, "start", None, j0)


def _smoothest_start(ctx: _Context, j0: int, win: _Windows, t_needed: float, label: str) -> Blend | None:
    """``jerk_limited``: the blend from rest that trims the least of the first gesture's
    preparation and still starts with the speech, a quintic (the shortest within the
    limits, jerk included) where one fits, else a jerk-limited move; None when no trim
    gives one (the caller then minimizes the lead-in). ``win`` is updated."""
    e0_0 = win.start[j0]
    room = win.start_max[j0] - e0_0
    lims, p = ctx.limits, ctx.params
    for lam in (0.0, *p.trim_steps):
        e0 = e0_0 + lam * room
        state = ctx.state(j0, e0, 0.0)
        length0 = max(p.min_blend_s, rest_to_rest_time(state[0] - ctx.rest[0], lims, p.limit_fraction))
        # a blend is never shorter than the length it is asked for (a move: than
        # min_blend_s, less MOVE_LENGTH_SLACK_S): one that cannot start with the speech
        # is not computed
        for found in (ctx.quintic(ctx.rest, state, length0) if e0 - length0 >= t_needed - _TIME_TOL_S else None,
                      ctx.move(ctx.rest, state, p.min_blend_s)
                      if e0 - (p.min_blend_s - MOVE_LENGTH_SLACK_S) >= t_needed - _TIME_TOL_S else None):
            if found is not None and e0 - found[0] >= t_needed - _TIME_TOL_S and ctx.clear(found):
                win.start[j0] = e0
                return Blend(e0 - found[0], found[0], found[1], "start", None, j0)
    return None


def _direct_handover(ctx: _Context, a: int, b: int, win: _Windows,
                     delays: _Delays) -> tuple[tuple[float, Any] | None, _Gap]:
    """The shortest clear quintic from gesture ``a``'s window end to ``b``'s window start.

    When it needs more time than the gap, or comes closer than the clearance, the
    time is taken from the windows first (``a``'s retraction, ``b``'s preparation, by
    :data:`TRIM_STEPS` of their room; ``win`` is updated): the first candidate that
    needs no delay wins, else the one that needs the least.

    Returns:
        ``((T [s], coefficients (6, n_joints)), gap)``, the blend and the gap it
        bridges; the blend is None when no quintic up to ``max_blend_s`` respects the
        limits from the window edges, or when every candidate brushes the body.
    """
    gap = ctx.gap(a, b, win.end[a], win.start[b], delays)
    found = ctx.shortest(gap)
    if found is None:
        return None, gap
    fits = found[0] <= gap.length_s + _TIME_TOL_S
    if fits and ctx.clear(found):
        return found, gap
    if ctx.params.transitions == "jerk_limited":
        smooth = _smoothest_handover(ctx, a, b, win, delays)
        if smooth is not None:
            return smooth
    base_clear = not fits and ctx.clear(found)      # (when it fits, it was not clear)
    best = found[0] - gap.length_s if base_clear else math.inf
    e1_0, e0_0 = win.end[a], win.start[b]
    for lam in ctx.params.trim_steps:
        e1 = e1_0 - lam * (e1_0 - win.end_min[a])
        e0 = e0_0 + lam * (win.start_max[b] - e0_0)
        trimmed = ctx.gap(a, b, e1, e0, delays)
        alt = ctx.shortest(trimmed)
        if alt is None or not ctx.clear(alt):
            continue
        if alt[0] - trimmed.length_s < best - _TIME_TOL_S:
            best = alt[0] - trimmed.length_s
            win.end[a], win.start[b] = e1, e0
            gap, found = trimmed, alt
        if best <= _TIME_TOL_S:
            break
    if not math.isfinite(best):
        logger.info("blend %s -> %s: every direct candidate comes closer than the clearance",
                    ctx.gestures[a].label, ctx.gestures[b].label)
        return None, gap
    return found, gap


def _smoothest_handover(ctx: _Context, a: int, b: int, win: _Windows,
                        delays: _Delays) -> tuple[tuple[float, Any], _Gap] | None:
    """``jerk_limited`` hand-overs: the longest trim whose gap a clear quintic bridges
    within the limits (a longer quintic has less jerk: its jerk scales as 1/T^3), or
    else the least trim that a clear jerk-limited move bridges without a delay;
    None when neither exists (the caller then looks for the least delay). ``win`` is
    updated with the chosen trim."""
    e1_0, e0_0 = win.end[a], win.start[b]
    moves = []                                       # jerk-limited candidates, largest trim first
    for lam in reversed(ctx.params.trim_steps):
        e1 = e1_0 - lam * (e1_0 - win.end_min[a])
        e0 = e0_0 + lam * (win.start_max[b] - e0_0)
        trimmed = ctx.gap(a, b, e1, e0, delays)
        alt = ctx.shortest(trimmed)
        if alt is None or alt[0] > trimmed.length_s + _TIME_TOL_S:
            continue
        if isinstance(alt[1], JerkLimitedMove):
            moves.append((alt, trimmed, e1, e0))     # clearance checked only if no quintic fits
            continue
        if ctx.clear(alt):
            win.end[a], win.start[b] = e1, e0
            return alt, trimmed
    for alt, trimmed, e1, e0 in reversed(moves):     # the least trim that is clear
        if ctx.clear(alt):
            win.end[a], win.start[b] = e1, e0
            return alt, trimmed
    return None


def _via_rest(ctx: _Context, a: int, b: int, gap: _Gap, win: _Windows, delays: _Delays) -> list[Blend]:
    """Gesture ``a`` -> rest pose, held -> gesture ``b``: two blends over ``gap``.

    Used when no single quintic joins the two states within the limits (e.g. over a
    long gap, where a long quintic lets the boundary accelerations build up velocity)
    or every one brushes the body.  When the blends fail from the window edges they
    are planned from ``a``'s own end to ``b``'s own start (slow, near rest; ``win`` is
    updated).  Only the time the two need beyond the gap delays ``b`` and every later
    gesture (``delays`` is updated).

    Raises:
        InfeasibleBlend: not even the blends between the gestures' own ends and rest exist.
    """
    gs, p = ctx.gestures, ctx.params
    label = f"{gs[a].label} -> {gs[b].label}"
    for own_ends in (False, True):
        if own_ends:
            win.end[a], win.start[b] = gs[a].end_s, gs[b].start_s
            gap = ctx.gap(a, b, win.end[a], win.start[b], delays)
        try:
            out_T, out_c = ctx.bridge_rest(gap.state0, ctx.rest, f"{label} (to rest)")
            in_T, in_c = ctx.bridge_rest(ctx.rest, gap.state1, f"{label} (from rest)")
            break
        except InfeasibleBlend:
            if own_ends:
                raise
    if not (ctx.clear((out_T, out_c)) and ctx.clear((in_T, in_c))):
        logger.warning("blend %s: the way through the rest pose comes closer than the clearance", label)
    need = out_T + in_T
    extra = _round_up(need - gap.length_s, p.audio_rate_hz) if need > gap.length_s + _TIME_TOL_S else 0.0
    if extra > 0:
        delays.add(b, extra)
    logger.info("blend %s: no direct hand-over within the limits; through the rest pose", label)
    return [Blend(gap.t0_s, out_T, out_c, "via_rest", a, None, 0.0),
            Blend(win.start[b] + delays.total - in_T, in_T, in_c, "via_rest", None, b, extra)]


def _handover(ctx: _Context, a: int, b: int, win: _Windows, delays: _Delays) -> list[Blend]:
    """The blend (or the two via-rest blends) from played gesture ``a`` to the next played
    gesture ``b``; time the blend needs beyond the gap (rounded up to whole audio
    samples) delays ``b`` and every later gesture (``delays`` is updated)."""
    found, gap = _direct_handover(ctx, a, b, win, delays)
    if found is None:
        return _via_rest(ctx, a, b, gap, win, delays)
    T, c = found
    extra = _round_up(T - gap.length_s, ctx.params.audio_rate_hz) if T > gap.length_s + _TIME_TOL_S else 0.0
    if extra > 0:
        T = gap.length_s + extra
        c = ctx.exactly(gap.state0, gap.state1, T)
        delays.add(b, extra)
        logger.debug("blend %s -> %s lengthened by %.1f ms", ctx.gestures[a].label, ctx.gestures[b].label,
                     1e3 * extra)
    return [Blend(gap.t0_s, T, c, "handover", a, b, extra)]


def _end_blend(ctx: _Context, jl: int, win: _Windows, delays: _Delays) -> Blend:
    """The blend from the last played gesture ``jl``, where its window ends, back to rest."""
    t0 = win.end[jl] + delays.shift[jl]
    state = ctx.state(jl, t0, delays.shift[jl])
    label = f"{ctx.gestures[jl].label} -> rest"
    if ctx.params.transitions == "jerk_limited":      # after the speech: the smoothest, a quintic
        p = ctx.params
        length0 = max(p.min_blend_s, rest_to_rest_time(ctx.rest[0] - state[0], ctx.limits, p.limit_fraction))
        found = ctx.quintic(state, ctx.rest, length0)
        if found is not None:
            return Blend(t0, found[0], found[1], "end", jl, None)
    T, c = ctx.bridge_rest(state, ctx.rest, label)
    return Blend(t0, T, c, "end", jl, None)


_Handover = tuple[tuple[Blend, ...], float | None, float | None, float, float]
"""A hand-over computed on its own (:func:`_local_handover`)."""


def _handover_key(ctx: _Context, a: int, b: int, win: _Windows) -> tuple:
    """Everything :func:`_handover` reads about the pair, in times relative to ``a``'s
    start (besides the context's limits, parameters and clearance, which one memo
    shares): a pause earlier in the speech moves the pair, not its hand-over."""
    ga, gb = ctx.gestures[a], ctx.gestures[b]
    r = ga.start_s
    times = (win.end[a], win.end_min[a], win.start[b], win.start_max[b], ga.end_s, gb.start_s, gb.end_s)
    # relative times rounded to HANDOVER_KEY_S: moving the pair by a pause changes them by rounding only
    rel = tuple(round((t - r) / HANDOVER_KEY_S) for t in times)
    return (ctx.motion(a), ctx.motion(b), rel, round(ga.duration_s / HANDOVER_KEY_S),
            round(gb.duration_s / HANDOVER_KEY_S), ga.label, gb.label)


def _local_handover(ctx: _Context, a: int, b: int, win: _Windows, key: tuple) -> _Handover:
    """The hand-over from ``a`` to ``b``, computed on its own: on the schedule's timeline
    without the delays before it.

    A hand-over reads only its own two windows and the times of its two gestures, so it
    is the same wherever the speech and earlier delays put the pair: computed once per
    pair (memoized across recompositions, looked up by the pair's relative times) and
    moved into place when it is laid.

    Returns:
        (blends; ``a``'s window end and ``b``'s window start, each None when the
        hand-over left it as it was; the delay it adds [s]; ``a``'s start when it was
        computed [s], the origin of those times). ``key`` is :func:`_handover_key`.
    """
    hit = ctx.memo.handovers.get(key)
    if hit is None:
        local = _Windows({b: win.start[b]}, {a: win.end[a]}, {b: win.start_max[b]}, {a: win.end_min[a]})
        delays = _Delays({a: 0.0}, [0.0] * (b + 1))
        blends = _handover(ctx, a, b, local, delays)
        hit = (tuple(blends), None if local.end[a] == win.end[a] else local.end[a],
               None if local.start[b] == win.start[b] else local.start[b], delays.total, ctx.gestures[a].start_s)
        ctx.memo.handovers[key] = hit
    return hit


def _blends(ctx: _Context, plan: Plan, played: Sequence[int], win: _Windows, delays: _Delays) -> list[Blend]:
    """Every blend, left to right (schedule timeline plus the delays; ``win`` and
    ``delays`` are updated): rest -> first gesture, each hand-over, last gesture -> rest.

    The hand-overs are independent of each other (each reads its own two windows), so
    a long dialogue's are computed side by side first (forked workers) and then laid
    left to right, each shifted by the delays before it."""
    if not played:
        return []
    pairs = list(zip(played[:-1], played[1:]))
    # a pair's key reads its own window edges, which no other hand-over trims
    keys = [_handover_key(ctx, a, b, win) for a, b in pairs]
    todo = [k for k, key in enumerate(keys) if key not in ctx.memo.handovers]
    if len(todo) >= _PARALLEL_HANDOVERS:
        done = fork_map(lambda i: _local_handover(ctx, *pairs[todo[i]], win, keys[todo[i]]), len(todo),
                        min_items_per_worker=_PARALLEL_HANDOVERS // 2)
        for k, hit in zip(todo, done):
            ctx.memo.handovers.setdefault(keys[k], hit)
    blends = [_start_blend(ctx, plan, played[0], win)]
    for (a, b), key in zip(pairs, keys):
        delays.reach(a + 1, b + 1)
        local, end_a, start_b, extra, origin = _local_handover(ctx, a, b, win, key)
        moved = ctx.gestures[a].start_s - origin        # 0.0 unless a memo answered for a moved pair
        if end_a is not None:             # trimmed (an untrimmed edge keeps its exact value)
            win.end[a] = end_a + moved
        if start_b is not None:
            win.start[b] = start_b + moved
        shift = delays.total
        if extra > 0:
            delays.add(b, extra)
        # (a memo's blends may come from a composition that numbered the gestures otherwise)
        blends += [replace(bl, t0_s=bl.t0_s + moved + shift, before=None if bl.before is None else a,
                           after=None if bl.after is None else b) for bl in local]
    delays.reach(played[-1] + 1, len(ctx.gestures))
    blends.append(_end_blend(ctx, played[-1], win, delays))
    return blends


def _lead_in(blends: list[Blend], plan: Plan, p: ComposeParams) -> tuple[list[Blend], float]:
    """The blends moved so that the motion and the speech start at t >= 0, and that
    lead-in [s] (rounded up to whole audio samples)."""
    t_first = blends[0].t0_s if blends else 0.0
    t_first = min(t_first, min((w.start_s for w in plan.words), default=0.0))
    lead = _round_up(max(0.0, -t_first), p.audio_rate_hz)
    if lead > 0:
        blends = [replace(bl, t0_s=bl.t0_s + lead) for bl in blends]
    return blends, lead


def _timeline(blends: Sequence[Blend], windows: Sequence[tuple[float, float] | None], plan: Plan,
              motions: Sequence[GestureMotion | None], rest: np.ndarray) -> Timeline:
    """The pieces in time order: each blend, followed by the window of the gesture it
    leads into (``plan`` and ``windows`` in the final timeline)."""
    pieces: list[Blend | GesturePiece] = []
    for bl in blends:
        pieces.append(bl)
        if bl.after is not None:
            j = bl.after
            g = plan.gestures[j]
            window, motion = windows[j], motions[j]
            if window is None or motion is None:  # a blend only leads into a played gesture
                raise RuntimeError(f"gesture {j} follows a blend but is not played")
            pieces.append(GesturePiece(window[0], window[1], j, motion, g.start_s, g.duration_s))
    return Timeline(tuple(pieces), rest)


def _sample(timeline: Timeline, plan: Plan, joint_names: Sequence[str], rate_hz: float) -> Trajectory:
    """The timeline at ``k / rate_hz`` [s] from 0 until the later of its end and the
    last word's end (at least two samples)."""
    t_end_words = max((w.end_s for w in plan.words), default=0.0)
    t_end = max(timeline.end_s, t_end_words, 1.0 / rate_hz)
    n_samples = int(math.ceil(t_end * rate_hz - 1e-9)) + 1
    t = np.arange(n_samples) / rate_hz
    q, qd, qdd = timeline.evaluate(t)
    return Trajectory(t=t, q=q, qd=qd, qdd=qdd, joint_names=tuple(joint_names), rate_hz=float(rate_hz))


# --------------------------------------------------------------------------- composer

def compose(plan: Plan, motions: Sequence[GestureMotion | None], limits: JointLimits,
            params: ComposeParams | None = None,
            clearance: Callable[[np.ndarray], float] | None = None, *,
            memo: ComposeMemo | None = None) -> Composition:
    """Compose the scheduled gestures into one C2 trajectory within the limits.

    Args:
        plan: the schedule (``wavefront.schedule``); times may be negative.
        motions: one motion per ``plan.gestures`` entry (None: the gesture is not
            played, e.g. no clip), same order.
        limits: joint limits and rest pose.
        params: composer parameters (default :class:`ComposeParams()`).
        clearance: optional ``clearance(q) -> float``, the smallest self-collision
            distance [m] over configurations ``q`` of shape (K, n_joints); blends
            chosen among alternatives must keep it >= 0 (sampled at
            :data:`BLEND_COLLISION_RATE_HZ`). None: blends are not collision-checked.
        memo: a :class:`ComposeMemo` shared with earlier compositions of the same
            motions and limits (their answers are reused; see the class
            for when a reused answer differs from a recomputed one by rounding).

    Returns:
        A :class:`Composition` whose plan carries the composer's extra delays.

    Raises:
        InfeasibleBlend: a boundary cannot be bridged within the limits.
        InfeasibleTrajectory: the sampled result violates the limits (e.g. a
            gesture scheduled faster than the robot allows).
        InputError: mismatched inputs.

    Cost: O(n_gestures) blends (each a few grid checks) and one vectorized
    evaluation per piece; the sampled trajectory is O(T * n_joints).
    """
    p = ComposeParams() if params is None else params
    gs = plan.gestures
    if len(motions) != len(gs):
        raise InputError("compose", "motions", f"expected {len(gs)} motions (one per gesture), got {len(motions)}")
    n = len(limits.joint_names)
    if memo is not None:
        if memo.limits is None:
            memo.limits = limits
        elif memo.limits is not limits:
            raise InputError("compose", "memo", "a memo serves compositions under one JointLimits object")
    ctx = _Context(tuple(gs), tuple(motions), limits, p, clearance, (limits.rest, np.zeros(n), np.zeros(n)),
                   ComposeMemo() if memo is None else memo)

    played = _played(plan, motions)
    win = _windows(gs, played, p)
    _trim_short_gaps(played, win, p)
    _check_windows(ctx, played, win)
    delays = _Delays.none(len(gs))
    blends = _blends(ctx, plan, played, win, delays)
    blends, lead = _lead_in(blends, plan, p)
    shift, own_delay = delays.shift, delays.own

    new_plan = _shift_plan(plan, shift, own_delay, lead)
    windows = tuple((win.start[j] + shift[j] + lead, win.end[j] + shift[j] + lead) if j in win.start else None
                    for j in range(len(gs)))
    timeline = _timeline(blends, windows, new_plan, motions, limits.rest)
    traj = _sample(timeline, new_plan, limits.joint_names, p.rate_hz)
    report = check_limits(traj.t, traj.q, limits.lower, limits.upper, limits.velocity, limits.acceleration,
                          limits.joint_names, jerk=limits.jerk)
    if limits.torque is not None:
        report = replace(report, torque=limits.torque.report(traj.t, traj.q, traj.qd, traj.qdd))
    if not report.ok:
        raise InfeasibleTrajectory(report)
    return Composition(traj, new_plan, tuple(blends), windows, lead, report, timeline)


def _shift_plan(plan: Plan, shift: dict[int, float], own_delay: list[float], lead: float) -> Plan:
    """The plan with the composer's delays and the lead-in applied (a new Plan).

    Gesture j moves by ``shift[j] + lead`` [s] and its ``delay_s`` grows by
    ``own_delay[j]``; the lead-in is a pause before the first word, gesture j's own
    delay a pause before the first word of its segment.
    """
    gs = plan.gestures
    new_g = []
    for j, g in enumerate(gs):
        s = shift[j] + lead
        new_g.append(replace(g, target_s=g.target_s + s, peak_s=g.peak_s + s, start_s=g.start_s + s,
                             end_s=g.end_s + s, crossover_in_s=g.crossover_in_s + s,
                             crossover_out_s=g.crossover_out_s + s, delay_s=g.delay_s + own_delay[j]))
    words = plan.words
    seg = np.array([w.segment for w in words], dtype=np.int64)
    lead_in = [Pause(0, lead)] if lead > 0 and words else []
    own = [Pause(int(np.searchsorted(seg, gs[j].segment, side="left")), d) for j, d in enumerate(own_delay) if d > 0]
    cum = word_shifts(len(words), lead_in + own)
    new_w = tuple(ScheduledWord(w.index, w.segment, w.start_s + cum[i], w.end_s + cum[i], w.stress_s + cum[i],
                                w.alpha) for i, w in enumerate(words))
    pauses, total = merge_pauses(lead_in, plan.pauses, own)
    return Plan(gestures=tuple(new_g), words=new_w, pauses=pauses, total_delay_s=total, params=plan.params,
                dropped=plan.dropped)
