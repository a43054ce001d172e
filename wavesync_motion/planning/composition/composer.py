"""The composer: scheduled gestures + blends -> one sampled, checked trajectory.

:func:`compose` runs the steps in order -- the played windows and their checks
(:mod:`.windows`), the blend from rest (:mod:`.ends`), every hand-over (:mod:`.handovers`,
computed side by side in forked workers when there are many), the blend back to rest --
then moves everything so that the motion and the speech start at t >= 0 (the lead-in),
applies the composer's delays to the plan, samples the :class:`~.pieces.Timeline` at
the control rate and checks the samples once more: :class:`InfeasibleTrajectory` is
raised rather than a trajectory that breaks the limits returned. The result is a
:class:`Composition`.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..._errors import InputError, WavesyncError
from ..._parallel import fork_map
from ...checks.limit_checks import LimitReport, check_limits
from ..schedule_types import Plan, ScheduledWord
from ..timeline import Pause, merge_pauses, word_shifts
from ..trajectory import Trajectory
from .blends import Blend, State
from .cache import ComposeMemo
from .context import Context, Delays, Windows, round_up
from .ends import end_blend, start_blend
from .handovers import handover_key, local_handover
from .motions import GestureMotion
from .params import ComposeParams, JointLimits
from .pieces import GesturePiece, Timeline
from .windows import check_windows, crossover_windows, played_gestures, trim_short_gaps

__all__ = [
    "Composition",
    "InfeasibleTrajectory",
    "Trajectory",
    "compose",
]

_PARALLEL_HANDOVERS = 64
"""Hand-overs to compute from which they are computed in forked workers (a hand-over
takes ~5 ms; fewer are not worth a fork)."""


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


def _blends(ctx: Context, plan: Plan, played: Sequence[int], win: Windows, delays: Delays) -> list[Blend]:
    """Every blend, left to right (schedule timeline plus the delays; ``win`` and
    ``delays`` are updated): rest -> first gesture, each hand-over, last gesture -> rest.

    The hand-overs are independent of each other (each reads its own two windows), so
    a long dialogue's are computed side by side first (forked workers) and then laid
    left to right, each shifted by the delays before it."""
    if not played:
        return []
    pairs = list(zip(played[:-1], played[1:]))
    # a pair's key reads its own window edges, which no other hand-over trims
    keys = [handover_key(ctx, a, b, win) for a, b in pairs]
    todo = [k for k, key in enumerate(keys) if key not in ctx.memo.handovers]
    if len(todo) >= _PARALLEL_HANDOVERS:
        done = fork_map(lambda i: local_handover(ctx, *pairs[todo[i]], win, keys[todo[i]]), len(todo),
                        min_items_per_worker=_PARALLEL_HANDOVERS // 2)
        for k, hit in zip(todo, done):
            ctx.memo.handovers.setdefault(keys[k], hit)
    blends = [start_blend(ctx, plan, played[0], win)]
    for (a, b), key in zip(pairs, keys):
        delays.reach(a + 1, b + 1)
        local, end_a, start_b, extra, origin = local_handover(ctx, a, b, win, key)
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
    blends.append(end_blend(ctx, played[-1], win, delays))
    return blends


def _lead_in(blends: list[Blend], plan: Plan, p: ComposeParams) -> tuple[list[Blend], float]:
    """The blends moved so that the motion and the speech start at t >= 0, and that
    lead-in [s] (rounded up to whole audio samples)."""
    t_first = blends[0].t0_s if blends else 0.0
    t_first = min(t_first, min((w.start_s for w in plan.words), default=0.0))
    lead = round_up(max(0.0, -t_first), p.audio_rate_hz)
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
        params: composer parameters (default :class:`~.params.ComposeParams()`).
        clearance: optional ``clearance(q) -> float``, the smallest self-collision
            distance [m] over configurations ``q`` of shape (K, n_joints); blends
            chosen among alternatives must keep it >= 0 (sampled at
            :data:`~.context.BLEND_COLLISION_RATE_HZ`). None: blends are not collision-checked.
        memo: a :class:`~.cache.ComposeMemo` shared with earlier compositions of the same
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
    ctx = Context(tuple(gs), tuple(motions), limits, p, clearance, (limits.rest, np.zeros(n), np.zeros(n)),
                  ComposeMemo() if memo is None else memo)

    played = played_gestures(plan, motions)
    win = crossover_windows(gs, played, p)
    trim_short_gaps(played, win, p)
    check_windows(ctx, played, win)
    delays = Delays.none(len(gs))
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
