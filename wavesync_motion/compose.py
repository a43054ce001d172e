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
is checked once more (:func:`~.feasibility.check_limits`) and
:class:`InfeasibleTrajectory` is raised rather than returned when it fails.

Gestures are consumed through the small :class:`GestureMotion` protocol
(:class:`DMPMotion` for DMP rollouts, :class:`KeyframeMotion` for the ``no_dmp``
ablation's raw keyframes), so the composer knows nothing of libraries or files.
Design notes and measurements: ``docs/composition.md``.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from ._errors import InfeasibleGesture, InputError, WavesyncError
from .dmp import DMP, Modulation
from .feasibility import POSITION_TOL_RAD, LimitReport, check_limits
from .timeline import Pause, merge_pauses, word_shifts
from .wavefront import Plan, ScheduledWord

logger = logging.getLogger(__name__)

__all__ = [
    "BLEND_GRID_POINTS",
    "BLEND_LIMIT_FRACTION",
    "DEFAULT_MIN_BLEND_S",
    "DEFAULT_RATE_HZ",
    "MAX_BLEND_S",
    "MAX_TRIM_FRACTION",
    "Blend",
    "Composition",
    "ComposeParams",
    "DMPMotion",
    "GestureMotion",
    "InfeasibleBlend",
    "InfeasibleTrajectory",
    "JointLimits",
    "KeyframeMotion",
    "Trajectory",
    "compose",
    "quintic_blend",
]

DEFAULT_RATE_HZ = 100.0
"""Control rate in [Hz] of the written trajectory (DESIGN.md: default 100 Hz)."""

DEFAULT_MIN_BLEND_S = 0.2
"""Shortest blend in [s] the composer starts from at any boundary.

A hand-over at a crossover has no gap at all; the blend then takes this long,
cut symmetrically out of the end of one window and the start of the next (within
:data:`MAX_TRIM_FRACTION`).  0.2 s is a fifth of the shortest gestures of the
library (~1 s) and the time a quintic needs to absorb a 1 rad/s velocity
difference at 10 rad/s^2 (1.5 * 1 / 0.2 / 0.2 ... see docs/composition.md)."""

MAX_TRIM_FRACTION = 0.5
"""A blend may take at most this fraction of the time between a window's edge
and the gesture's stroke peak, so every stroke is played as scheduled."""

TRIM_STEPS = (0.25, 0.5, 0.75, 1.0)
"""Fractions of a window's trimmable edge tried, in order, when a hand-over blend
needs more time than the gap between the windows: the first that needs no delay
wins, else the one that needs the least (the rest becomes a delay)."""

BLEND_COLLISION_RATE_HZ = 50.0
"""Rate [Hz] at which candidate blends are sampled for the ``clearance`` check."""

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

_TIME_TOL_S = 1e-9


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
        report: the failed :class:`~.feasibility.LimitReport`.
    """

    def __init__(self, report: LimitReport):
        self.report = report
        w = report.worst_joint()
        super().__init__(
            f"composed trajectory violates the limits: max velocity ratio {report.max_velocity_ratio:.3f}, "
            f"max acceleration ratio {report.max_acceleration_ratio:.3f}, {report.position_violations} "
            f"position violation(s); worst joint {w.name}")


# --------------------------------------------------------------------------- inputs

@runtime_checkable
class GestureMotion(Protocol):
    """A gesture the composer can play at any duration.

    Attributes:
        label: the gesture's label (for messages).
        nominal_duration_s: D0 in [s], the styled clip's own duration.
        stroke_phase: phase phi in (0, 1) of the stroke within the clip.
    """

    label: str
    nominal_duration_s: float
    stroke_phase: float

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
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    rest: np.ndarray
    joint_names: tuple[str, ...]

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
        if np.any(self.rest < self.lower) or np.any(self.rest > self.upper):
            raise InputError("joint limits", "rest", "the rest pose is outside the position limits")

    @classmethod
    def from_robot(cls, robot) -> "JointLimits":
        """From a :class:`~.robot.Robot` (effective limits, neutral pose)."""
        return cls(robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit, robot.neutral,
                   tuple(robot.joint_names))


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
    """

    rate_hz: float = DEFAULT_RATE_HZ
    min_blend_s: float = DEFAULT_MIN_BLEND_S
    max_trim_fraction: float = MAX_TRIM_FRACTION
    limit_fraction: float = BLEND_LIMIT_FRACTION
    max_blend_s: float = MAX_BLEND_S
    audio_rate_hz: int | None = None

    def __post_init__(self) -> None:
        for name in ("rate_hz", "min_blend_s", "max_blend_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError("compose parameters", name, f"expected a positive number, got {v!r}")
        if not 0.0 <= self.max_trim_fraction < 1.0:
            raise InputError("compose parameters", "max_trim_fraction", f"expected in [0, 1), got {self.max_trim_fraction!r}")
        if not 0.0 < self.limit_fraction <= 1.0:
            raise InputError("compose parameters", "limit_fraction", f"expected in (0, 1], got {self.limit_fraction!r}")
        if self.max_blend_s < self.min_blend_s:
            raise InputError("compose parameters", "max_blend_s", "must be >= min_blend_s")


# --------------------------------------------------------------------------- blends

@dataclass(frozen=True, eq=False)
class Blend:
    """A quintic from state A at ``t0_s`` to state B at ``t0_s + duration_s``.

    Attributes:
        t0_s: start time in [s] (final timeline).
        duration_s: length T in [s] (> 0).
        coeffs: coefficients of x(u) = sum_k c_k u^k in the blend phase
            u = (t - t0)/T, shape (6, n_joints).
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
    coeffs: np.ndarray
    kind: str
    before: int | None
    after: int | None
    delay_s: float = 0.0

    @property
    def t1_s(self) -> float:
        """End time in [s]."""
        return self.t0_s + self.duration_s

    def evaluate(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at absolute times ``t_s`` (shape (K,)), each (K, n_joints)."""
        u = (np.asarray(t_s, dtype=float) - self.t0_s) / self.duration_s
        return _quintic_eval(self.coeffs, u, self.duration_s)


def quintic_blend(q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, q1: np.ndarray, v1: np.ndarray,
                  a1: np.ndarray, duration_s: float) -> np.ndarray:
    """Coefficients (6, n) of the quintic matching (q, v, a) at both ends of ``duration_s``.

    In the phase u = t / T the boundary values are (q0, T v0, T^2 a0) and
    (q1, T v1, T^2 a1); the quintic is unique.  Rest to rest it is the minimum-jerk
    profile ``q0 + (q1 - q0)(10u^3 - 15u^4 + 6u^5)``.
    """
    T = float(duration_s)
    h = q1 - q0
    V0, V1 = v0 * T, v1 * T
    A0, A1 = a0 * (T * T), a1 * (T * T)
    return np.stack([
        q0, V0, 0.5 * A0,
        10.0 * h - 6.0 * V0 - 4.0 * V1 - 1.5 * A0 + 0.5 * A1,
        -15.0 * h + 8.0 * V0 + 7.0 * V1 + 1.5 * A0 - A1,
        6.0 * h - 3.0 * V0 - 3.0 * V1 - 0.5 * A0 + 0.5 * A1,
    ])


def _quintic_eval(c: np.ndarray, u: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u = u[:, None]
    q = c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))))
    dq = c[1] + u * (2 * c[2] + u * (3 * c[3] + u * (4 * c[4] + u * 5 * c[5])))
    ddq = 2 * c[2] + u * (6 * c[3] + u * (12 * c[4] + u * 20 * c[5]))
    return q, dq / T, ddq / (T * T)


def _rest_to_rest_time(h: np.ndarray, lim: JointLimits, frac: float) -> float:
    """Shortest minimum-jerk rest-to-rest time for the displacement ``h`` [s]:
    max |v| = 1.875 |h| / T and max |a| = 5.7735 |h| / T^2 (a first guess)."""
    ah = np.abs(h)
    return float(max(np.max(1.875 * ah / (frac * lim.velocity)),
                     np.sqrt(np.max(5.7735 * ah / (frac * lim.acceleration)))))


def _coeffs_many(state_a, state_b, Ts: np.ndarray) -> np.ndarray:
    """Quintic coefficients for several durations at once, shape (K, 6, n)."""
    qa, va, aa = state_a
    qb, vb, ab = state_b
    T = Ts[:, None]
    h = (qb - qa)[None, :]
    V0, V1 = va[None, :] * T, vb[None, :] * T
    A0, A1 = aa[None, :] * T * T, ab[None, :] * T * T
    q0 = np.broadcast_to(qa, V0.shape)
    return np.stack([q0, V0, 0.5 * A0,
                     10.0 * h - 6.0 * V0 - 4.0 * V1 - 1.5 * A0 + 0.5 * A1,
                     -15.0 * h + 8.0 * V0 + 7.0 * V1 + 1.5 * A0 - A1,
                     6.0 * h - 3.0 * V0 - 3.0 * V1 - 0.5 * A0 + 0.5 * A1], axis=1)


def _feasible_mask(c: np.ndarray, Ts: np.ndarray, lim: JointLimits, frac: float) -> np.ndarray:
    """Which of the K quintics (c: (K, 6, n)) pass the grid check, shape (K,)."""
    u = np.linspace(0.0, 1.0, BLEND_GRID_POINTS)
    P = u[None, :] ** np.arange(6)[:, None]                     # (6, G)
    D1 = np.zeros_like(P)
    D1[1:] = np.arange(1, 6)[:, None] * P[:-1]
    D2 = np.zeros_like(P)
    D2[2:] = (np.arange(2, 6) * np.arange(1, 5))[:, None] * P[:-2]
    q = np.einsum("kcn,cg->kgn", c, P)
    qd = np.einsum("kcn,cg->kgn", c, D1) / Ts[:, None, None]
    qdd = np.einsum("kcn,cg->kgn", c, D2) / (Ts * Ts)[:, None, None]
    ok = (np.abs(qd) <= frac * lim.velocity).all(axis=(1, 2))
    ok &= (np.abs(qdd) <= frac * lim.acceleration).all(axis=(1, 2))
    # between grid points a position can exceed its grid maximum by at most
    # h^2/8 * max|qdd| (h = grid step in [s]); keep that much from the limits
    slack = ((Ts / (BLEND_GRID_POINTS - 1)) ** 2 / 8.0)[:, None, None] * lim.acceleration
    ok &= ((q >= lim.lower + slack) & (q <= lim.upper - slack)).all(axis=(1, 2))
    return ok


def _shortest_quintic(state_a, state_b, length0: float, lim: JointLimits, p: ComposeParams,
                      t_max: float) -> tuple[float, np.ndarray] | None:
    """Shortest single quintic of length >= length0 (<= t_max) passing the check, or None.

    Feasibility is not monotone in the length (long blends let the boundary
    accelerations build up velocity: their terms scale with a*T), so the lengths
    are scanned on a geometric grid, then bisected below the first feasible one."""
    T0 = max(length0, _TIME_TOL_S)
    c0 = _coeffs_many(state_a, state_b, np.array([T0]))
    if _feasible_mask(c0, np.array([T0]), lim, p.limit_fraction)[0]:
        return T0, c0[0]
    start = max(T0, p.min_blend_s)
    k = max(1, int(math.ceil(math.log(max(t_max, start * BLEND_GROWTH) / start) / math.log(BLEND_GROWTH))))
    Ts = start * BLEND_GROWTH ** np.arange(0, k + 1)
    Ts = Ts[(Ts > T0) & (Ts <= t_max * (1 + 1e-12))]
    if Ts.size == 0:
        return None
    ok = _feasible_mask(_coeffs_many(state_a, state_b, Ts), Ts, lim, p.limit_fraction)
    if not ok.any():
        return None
    i = int(np.argmax(ok))
    lo, hi = (Ts[i - 1] if i > 0 else T0), Ts[i]
    for _ in range(BLEND_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if _feasible_mask(_coeffs_many(state_a, state_b, np.array([mid])), np.array([mid]), lim,
                          p.limit_fraction)[0]:
            hi = mid
        else:
            lo = mid
    return hi, _coeffs_many(state_a, state_b, np.array([hi]))[0]


def _bridge(state_a, state_b, length0: float, lim: JointLimits, p: ComposeParams,
            label: str) -> tuple[float, np.ndarray]:
    """The shortest quintic of length >= length0 from A to B within the limits, or
    :class:`InfeasibleBlend` when none up to ``max_blend_s`` exists."""
    one = _shortest_quintic(state_a, state_b, length0, lim, p, p.max_blend_s)
    if one is None:
        raise InfeasibleBlend(label, "no quintic respects the limits", p.max_blend_s)
    return one


# --------------------------------------------------------------------------- results

@dataclass(frozen=True, eq=False)
class Trajectory:
    """A joint trajectory sampled at a fixed rate, starting at t = 0.

    Attributes:
        t: sample times in [s], shape (T,), ``k / rate_hz``.
        q: positions in [rad], shape (T, n_joints).
        qd: velocities in [rad/s], shape (T, n_joints) (analytic, not differenced).
        qdd: accelerations in [rad/s^2], shape (T, n_joints) (analytic).
        joint_names: length n_joints.
        rate_hz: sample rate in [Hz].
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    joint_names: tuple[str, ...]
    rate_hz: float

    @property
    def duration_s(self) -> float:
        """t[-1] in [s]."""
        return float(self.t[-1])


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
        report: :func:`~.feasibility.check_limits` of the sampled trajectory.
    """

    trajectory: Trajectory
    plan: Plan
    blends: tuple[Blend, ...]
    windows: tuple[tuple[float, float] | None, ...]
    lead_in_s: float
    report: LimitReport

    def state_at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Evaluate the composed trajectory analytically at any times (shape (K,))."""
        return self._evaluate(np.asarray(t_s, dtype=float))

    # set by compose(): the piecewise evaluator
    _evaluate = None  # type: ignore[assignment]


# --------------------------------------------------------------------------- composer

def _round_up(x: float, rate: int | None) -> float:
    if rate is None or x <= 0:
        return x
    return math.ceil(x * rate - 1e-9) / rate


def compose(plan: Plan, motions: Sequence[GestureMotion | None], limits: JointLimits,
            params: ComposeParams | None = None,
            clearance: Callable[[np.ndarray], float] | None = None) -> Composition:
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

    def clear(found) -> bool:
        if clearance is None:
            return True
        T, c = found
        u = np.linspace(0.0, 1.0, max(3, int(math.ceil(T * BLEND_COLLISION_RATE_HZ)) + 1))
        return clearance(_quintic_eval(c, u, T)[0]) >= 0.0

    if len(motions) != len(gs):
        raise InputError("compose", "motions", f"expected {len(gs)} motions (one per gesture), got {len(motions)}")
    n = len(limits.joint_names)
    rest = (limits.rest, np.zeros(n), np.zeros(n))

    # ---- gestures actually played, with their (unshifted) windows
    played = [j for j, g in enumerate(gs)
              if motions[j] is not None and g.crossover_out_s - g.crossover_in_s >= MIN_WINDOW_S]
    for j, g in enumerate(gs):
        if motions[j] is not None and j not in played:
            logger.warning("gesture %d (%s) has an empty playing window (%s): not played", j, g.label,
                           plan.params.mode)
    w0 = {j: gs[j].crossover_in_s for j in played}
    w1 = {j: gs[j].crossover_out_s for j in played}

    # ---- how far each window may be trimmed: its edges may move towards the stroke
    # by at most max_trim_fraction of the edge -> stroke time (the stroke is never cut)
    w1_floor = {j: w1[j] - p.max_trim_fraction * max(0.0, w1[j] - max(gs[j].peak_s, w0[j])) for j in played}
    w0_ceil = {j: w0[j] + p.max_trim_fraction * max(0.0, min(gs[j].peak_s, w1[j]) - w0[j]) for j in played}

    # ---- trims at hand-overs (shorter gaps than min_blend_s), before any delay
    for a, b in zip(played[:-1], played[1:]):
        gap = w0[b] - w1[a]
        need = p.min_blend_s - gap
        if need <= 0:
            continue
        room_a = w1[a] - w1_floor[a]
        room_b = w0_ceil[b] - w0[b]
        ta = min(room_a, 0.5 * need)
        tb = min(room_b, need - ta)
        ta = min(room_a, need - tb)
        w1[a] -= ta
        w0[b] += tb

    # ---- every played window must itself be within the limits at its scheduled duration
    for j in played:
        g = gs[j]
        k = max(2, int(math.ceil((w1[j] - w0[j]) * GESTURE_CHECK_RATE_HZ)) + 1)
        q, qd, qdd = motions[j].sample(np.linspace(w0[j], w1[j], k) - g.start_s, g.duration_s)
        rv = float(np.max(np.abs(qd) / limits.velocity))
        ra = float(np.max(np.abs(qdd) / limits.acceleration))
        outside = bool(np.any(q < limits.lower - POSITION_TOL_RAD) or np.any(q > limits.upper + POSITION_TOL_RAD))
        if rv > 1.0 or ra > 1.0 or outside:
            raise InfeasibleGesture(g.label, f"scheduled at {g.duration_s:.3f} s (tau {g.tau:.3f}): velocity ratio "
                                             f"{rv:.3f}, acceleration ratio {ra:.3f}"
                                             + (", outside the position limits" if outside else ""))

    def state(j: int, t_abs: float, shift: float):
        g = gs[j]
        t_loc = np.array([t_abs - (g.start_s + shift)])
        q, qd, qdd = motions[j].sample(t_loc, g.duration_s)
        return q[0], qd[0], qdd[0]

    # ---- blends left to right; a handover that needs more time delays b and later
    shift = {j: 0.0 for j in range(len(gs))}     # cumulative composer delay per gesture
    own_delay = [0.0] * len(gs)
    blends: list[Blend] = []
    acc = 0.0

    if played:
        j0 = played[0]
        t_speech = min((w.start_s for w in plan.words), default=0.0)

        def start_blend(e0: float):
            sb = state(j0, e0, 0.0)
            return _bridge(rest, sb, max(p.min_blend_s, _rest_to_rest_time(sb[0] - rest[0], limits,
                                                                            p.limit_fraction)),
                           limits, p, f"rest -> {gs[j0].label}")

        T, c = start_blend(w0[j0])
        if w0[j0] - T < min(0.0, t_speech) or not clear((T, c)):
            # The motion would start before the speech and need a silent lead-in: take
            # that time from the first gesture's preparation where the limits (and the
            # clearance) allow.
            e0_0, best = w0[j0], (w0[j0] - T if clear((T, c)) else -math.inf)
            for lam in TRIM_STEPS:
                e0 = e0_0 + lam * (w0_ceil[j0] - e0_0)
                try:
                    T2, c2 = start_blend(e0)
                except InfeasibleBlend:     # too fast a state to reach from rest: trim less
                    continue
                if clear((T2, c2)) and e0 - T2 > best:
                    w0[j0], T, c, best = e0, T2, c2, e0 - T2
                    if best >= min(0.0, t_speech):
                        break
        blends.append(Blend(w0[j0] - T, T, c, "start", None, j0))
        for a, b in zip(played[:-1], played[1:]):
            for j in range(a + 1, b + 1):
                shift[j] = acc
            label = f"{gs[a].label} -> {gs[b].label}"
            kind = "handover"
            ta, tb = w1[a] + shift[a], w0[b] + acc
            sa, sb = state(a, ta, shift[a]), state(b, tb, acc)
            length0 = tb - ta
            found = _shortest_quintic(sa, sb, length0, limits, p, p.max_blend_s)
            base_clear = found is not None and clear(found)
            if found is not None and (found[0] > length0 + _TIME_TOL_S or not base_clear):
                # A longer blend than the gap (or one that brushes the body): take the
                # time from the windows (a's retraction, b's preparation) before
                # delaying b and everything after it; blends that collide are refused.
                best = found[0] - length0 if base_clear else math.inf
                e1_0, e0_0 = w1[a], w0[b]
                for lam in TRIM_STEPS:
                    e1 = e1_0 - lam * (e1_0 - w1_floor[a])
                    e0 = e0_0 + lam * (w0_ceil[b] - e0_0)
                    ta2, tb2 = e1 + shift[a], e0 + acc
                    sa2, sb2 = state(a, ta2, shift[a]), state(b, tb2, acc)
                    alt = _shortest_quintic(sa2, sb2, tb2 - ta2, limits, p, p.max_blend_s)
                    if alt is None or not clear(alt):
                        continue
                    if alt[0] - (tb2 - ta2) < best - _TIME_TOL_S:
                        best = alt[0] - (tb2 - ta2)
                        w1[a], w0[b] = e1, e0
                        ta, tb, sa, sb, length0, found = ta2, tb2, sa2, sb2, tb2 - ta2, alt
                    if best <= _TIME_TOL_S:
                        break
                if not math.isfinite(best):     # every direct blend brushes the body
                    logger.info("blend %s: every direct candidate comes closer than the clearance", label)
                    found = None
            if found is None:
                # Via-rest fallback: no single quintic joins the two states within the
                # limits (e.g. a long gap: a long quintic lets the boundary
                # accelerations build up velocity), or every one brushes the body. Return to the rest pose, hold it,
                # and start the next gesture from rest, as at the start and the end of
                # the dialogue; only the time the two blends need beyond the gap is a delay.
                for own_ends in (False, True):
                    if own_ends:  # from a's own end, to b's own start: slow, near rest
                        w1[a], w0[b] = gs[a].end_s, gs[b].start_s
                        ta, tb = w1[a] + shift[a], w0[b] + acc
                        sa, sb = state(a, ta, shift[a]), state(b, tb, acc)
                        length0 = tb - ta
                    try:
                        out_T, out_c = _bridge(sa, rest, max(p.min_blend_s, _rest_to_rest_time(
                            rest[0] - sa[0], limits, p.limit_fraction)), limits, p, f"{label} (to rest)")
                        in_T, in_c = _bridge(rest, sb, max(p.min_blend_s, _rest_to_rest_time(
                            sb[0] - rest[0], limits, p.limit_fraction)), limits, p, f"{label} (from rest)")
                        break
                    except InfeasibleBlend:
                        if own_ends:
                            raise
                if not (clear((out_T, out_c)) and clear((in_T, in_c))):
                    logger.warning("blend %s: the way through the rest pose comes closer than the clearance", label)
                extra = _round_up(out_T + in_T - length0, p.audio_rate_hz) \
                    if out_T + in_T > length0 + _TIME_TOL_S else 0.0
                if extra > 0:
                    acc += extra
                    own_delay[b] += extra
                    for j in range(b, len(gs)):
                        shift[j] = acc
                blends.append(Blend(ta, out_T, out_c, "via_rest", a, None, 0.0))
                blends.append(Blend(w0[b] + acc - in_T, in_T, in_c, "via_rest", None, b, extra))
                logger.info("blend %s: no direct hand-over within the limits; through the rest pose", label)
                continue
            T, c = found
            extra = _round_up(T - length0, p.audio_rate_hz) if T > length0 + _TIME_TOL_S else 0.0
            if extra > 0:
                T = length0 + extra
                c = quintic_blend(*sa, *sb, T)
                acc += extra
                own_delay[b] += extra
                for j in range(b, len(gs)):
                    shift[j] = acc
                logger.debug("blend %s lengthened by %.1f ms", label, 1e3 * extra)
            blends.append(Blend(ta, T, c, kind, a, b, extra))
        for j in range(played[-1] + 1, len(gs)):
            shift[j] = acc
        jl = played[-1]
        sa = state(jl, w1[jl] + shift[jl], shift[jl])
        T, c = _bridge(sa, rest, max(p.min_blend_s, _rest_to_rest_time(sa[0] - rest[0], limits, p.limit_fraction)),
                       limits, p, f"{gs[jl].label} -> rest")
        blends.append(Blend(w1[jl] + shift[jl], T, c, "end", jl, None))

    # ---- lead-in: the motion starts at t >= 0 together with the audio
    t_first = blends[0].t0_s if blends else 0.0
    t_first = min(t_first, min((w.start_s for w in plan.words), default=0.0))
    lead = _round_up(max(0.0, -t_first), p.audio_rate_hz)
    if lead > 0:
        blends = [replace(bl, t0_s=bl.t0_s + lead) for bl in blends]

    new_plan = _shift_plan(plan, shift, own_delay, lead)
    windows = tuple((w0[j] + shift[j] + lead, w1[j] + shift[j] + lead) if j in w0 else None
                    for j in range(len(gs)))

    # ---- pieces and sampling
    pieces: list[tuple[float, float, object]] = []
    for bl in blends:
        pieces.append((bl.t0_s, bl.t1_s, bl))
        if bl.after is not None:
            j = bl.after
            pieces.append((windows[j][0], windows[j][1], ("gesture", j)))
    t_end_motion = blends[-1].t1_s if blends else 0.0
    t_end_words = max((w.end_s for w in new_plan.words), default=0.0)
    t_end = max(t_end_motion, t_end_words, 1.0 / p.rate_hz)
    n_samples = int(math.ceil(t_end * p.rate_hz - 1e-9)) + 1
    t = np.arange(n_samples) / p.rate_hz

    starts = np.array([pc[0] for pc in pieces]) if pieces else np.zeros(0)

    def evaluate(ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ts = np.atleast_1d(ts)
        q = np.broadcast_to(limits.rest, (len(ts), n)).copy()
        qd = np.zeros((len(ts), n))
        qdd = np.zeros((len(ts), n))
        if not pieces:
            return q, qd, qdd
        idx = np.searchsorted(starts, ts, side="right") - 1
        last = pieces[-1][1]
        for k, (a, b, what) in enumerate(pieces):
            sel = np.flatnonzero((idx == k) & (ts <= b + _TIME_TOL_S) if k < len(pieces) - 1
                                 else (idx == k) & (ts <= last + _TIME_TOL_S))
            if sel.size == 0:
                continue
            if isinstance(what, Blend):
                r = what.evaluate(ts[sel])
            else:
                j = what[1]
                g = new_plan.gestures[j]
                r = motions[j].sample(ts[sel] - g.start_s, g.duration_s)
            q[sel], qd[sel], qdd[sel] = r
        return q, qd, qdd

    q, qd, qdd = evaluate(t)
    traj = Trajectory(t, q, qd, qdd, tuple(limits.joint_names), float(p.rate_hz))
    for arr in (t, q, qd, qdd):
        arr.setflags(write=False)
    report = check_limits(t, q, limits.lower, limits.upper, limits.velocity, limits.acceleration,
                          limits.joint_names)
    if not report.ok:
        raise InfeasibleTrajectory(report)
    comp = Composition(traj, new_plan, tuple(blends), windows, lead, report)
    object.__setattr__(comp, "_evaluate", evaluate)
    return comp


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
    return Plan(gestures=tuple(new_g), words=new_w, pauses=pauses, total_delay_s=total, params=plan.params)
