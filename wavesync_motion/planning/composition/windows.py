"""The played windows: which gestures play, how far each window's edges may be trimmed,
and whether each window, at its scheduled duration, is within the limits.

A gesture plays over its crossover window [s] (``Plan`` windows, ``docs/scheduler.md``)
when it has a motion and the window lasts at least :data:`MIN_WINDOW_S`. A blend may
take an edge towards the stroke by at most ``max_trim_fraction`` of the edge -> stroke
time (the stroke is never cut); windows closer than ``min_blend_s`` are trimmed apart
first. Each played window is sampled at :data:`GESTURE_CHECK_RATE_HZ` (analytic
derivatives) and :class:`~wavesync_motion.InfeasibleGesture` is raised for one that
breaks the limits.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from ..._errors import InfeasibleGesture
from ...robot_model.joint_limits import POSITION_TOL_RAD
from ..schedule_types import Plan, ScheduledGesture
from .cache import HANDOVER_KEY_S
from .context import Context, Windows
from .motions import GestureMotion
from .params import ComposeParams

logger = logging.getLogger(__name__)

__all__ = [
    "GESTURE_CHECK_RATE_HZ",
    "MIN_WINDOW_S",
    "check_windows",
    "crossover_windows",
    "played_gestures",
    "trim_short_gaps",
]

MIN_WINDOW_S = 1e-6
"""A playing window shorter than this [s] (possible only in ``no_wavefront``,
where a later gesture may cut in before an earlier one's crossover) is not
played: the neighbours are blended directly."""

GESTURE_CHECK_RATE_HZ = 200.0
"""Rate [Hz] at which each scheduled gesture window is checked before composing
(analytic derivatives; the composed trajectory is checked again at the control rate)."""


def played_gestures(plan: Plan, motions: Sequence[GestureMotion | None]) -> list[int]:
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


def crossover_windows(gs: Sequence[ScheduledGesture], played: Sequence[int], p: ComposeParams) -> Windows:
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
    return Windows(start, end, start_max, end_min)


def trim_short_gaps(played: Sequence[int], win: Windows, p: ComposeParams) -> None:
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


def check_windows(ctx: Context, played: Sequence[int], win: Windows) -> None:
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
