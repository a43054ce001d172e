"""Hand-overs: the blend (or the two blends) from one played gesture to the next.

The shortest clear blend from the first window's end to the next window's start within
the limits; when it needs more time than the gap, or comes closer than the clearance,
the time is taken from the windows first (the retraction and the preparation, by the
parameters' trim steps; ``jerk_limited``: the largest trim a clear quintic bridges,
else the least a clear jerk-limited move bridges), and what is still missing delays the
next gesture and every later one. When no direct blend respects the limits and the
clearance, the hand-over goes through the rest pose (two blends, the rest pose held
between). A hand-over reads only its own two windows and its two gestures' times, so
it is computed on its own (:func:`local_handover`, on the schedule's timeline),
memoized by the pair's relative times (:func:`handover_key`) and moved into place when
the composer lays it.
"""
from __future__ import annotations

import logging
import math
from typing import Any

from ..jerkmove import JerkLimitedMove
from .blends import TIME_TOL_S, Blend, InfeasibleBlend
from .cache import HANDOVER_KEY_S
from .context import Context, Delays, Gap, Windows, round_up

logger = logging.getLogger(__name__)

__all__ = [
    "Handover",
    "handover_key",
    "local_handover",
]

def _direct_handover(ctx: Context, a: int, b: int, win: Windows,
                     delays: Delays) -> tuple[tuple[float, Any] | None, Gap]:
    """The shortest clear quintic from gesture ``a``'s window end to ``b``'s window start.

    When it needs more time than the gap, or comes closer than the clearance, the
    time is taken from the windows first (``a``'s retraction, ``b``'s preparation, by
    :data:`~.params.TRIM_STEPS` of their room; ``win`` is updated): the first candidate that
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
    fits = found[0] <= gap.length_s + TIME_TOL_S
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
        if alt[0] - trimmed.length_s < best - TIME_TOL_S:
            best = alt[0] - trimmed.length_s
            win.end[a], win.start[b] = e1, e0
            gap, found = trimmed, alt
        if best <= TIME_TOL_S:
            break
    if not math.isfinite(best):
        logger.info("blend %s -> %s: every direct candidate comes closer than the clearance",
                    ctx.gestures[a].label, ctx.gestures[b].label)
        return None, gap
    return found, gap


def _smoothest_handover(ctx: Context, a: int, b: int, win: Windows,
                        delays: Delays) -> tuple[tuple[float, Any], Gap] | None:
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
        if alt is None or alt[0] > trimmed.length_s + TIME_TOL_S:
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


def _via_rest(ctx: Context, a: int, b: int, gap: Gap, win: Windows, delays: Delays) -> list[Blend]:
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
    extra = round_up(need - gap.length_s, p.audio_rate_hz) if need > gap.length_s + TIME_TOL_S else 0.0
    if extra > 0:
        delays.add(b, extra)
    logger.info("blend %s: no direct hand-over within the limits; through the rest pose", label)
    return [Blend(gap.t0_s, out_T, out_c, "via_rest", a, None, 0.0),
            Blend(win.start[b] + delays.total - in_T, in_T, in_c, "via_rest", None, b, extra)]


def _handover(ctx: Context, a: int, b: int, win: Windows, delays: Delays) -> list[Blend]:
    """The blend (or the two via-rest blends) from played gesture ``a`` to the next played
    gesture ``b``; time the blend needs beyond the gap (rounded up to whole audio
    samples) delays ``b`` and every later gesture (``delays`` is updated)."""
    found, gap = _direct_handover(ctx, a, b, win, delays)
    if found is None:
        return _via_rest(ctx, a, b, gap, win, delays)
    T, c = found
    extra = round_up(T - gap.length_s, ctx.params.audio_rate_hz) if T > gap.length_s + TIME_TOL_S else 0.0
    if extra > 0:
        T = gap.length_s + extra
        c = ctx.exactly(gap.state0, gap.state1, T)
        delays.add(b, extra)
        logger.debug("blend %s -> %s lengthened by %.1f ms", ctx.gestures[a].label, ctx.gestures[b].label,
                     1e3 * extra)
    return [Blend(gap.t0_s, T, c, "handover", a, b, extra)]


Handover = tuple[tuple[Blend, ...], float | None, float | None, float, float]
"""A hand-over computed on its own (:func:`local_handover`)."""


def handover_key(ctx: Context, a: int, b: int, win: Windows) -> tuple:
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


def local_handover(ctx: Context, a: int, b: int, win: Windows, key: tuple) -> Handover:
    """The hand-over from ``a`` to ``b``, computed on its own: on the schedule's timeline
    without the delays before it.

    A hand-over reads only its own two windows and the times of its two gestures, so it
    is the same wherever the speech and earlier delays put the pair: computed once per
    pair (memoized across recompositions, looked up by the pair's relative times) and
    moved into place when it is laid.

    Returns:
        (blends; ``a``'s window end and ``b``'s window start, each None when the
        hand-over left it as it was; the delay it adds [s]; ``a``'s start when it was
        computed [s], the origin of those times). ``key`` is :func:`handover_key`.
    """
    hit = ctx.memo.handovers.get(key)
    if hit is None:
        local = Windows({b: win.start[b]}, {a: win.end[a]}, {b: win.start_max[b]}, {a: win.end_min[a]})
        delays = Delays({a: 0.0}, [0.0] * (b + 1))
        blends = _handover(ctx, a, b, local, delays)
        hit = (tuple(blends), None if local.end[a] == win.end[a] else local.end[a],
               None if local.start[b] == win.start[b] else local.start[b], delays.total, ctx.gestures[a].start_s)
        ctx.memo.handovers[key] = hit
    return hit
