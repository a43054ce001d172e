"""The blends at the ends of the motion: from the rest pose into the first played
gesture, and from the last one back to rest.

The blend from rest ends where the first window starts; when it would start before the
speech (a silent lead-in) or come closer than the clearance, the window's start moves
into the gesture's preparation (by the parameters' trim steps) for the clear blend
that starts latest. ``jerk_limited`` (``fluent``) first looks for the blend that trims
the least and still starts with the speech. The blend back to rest starts where the
last window ends; ``jerk_limited`` takes the smoothest there, a quintic (it comes after
the speech).
"""
from __future__ import annotations

from typing import Any

from ..schedule_types import Plan
from .blends import TIME_TOL_S, Blend, InfeasibleBlend, rest_to_rest_time
from .context import Context, Delays, Windows

__all__ = [
    "MOVE_LENGTH_SLACK_S",
    "end_blend",
    "start_blend",
]

MOVE_LENGTH_SLACK_S = 1e-6
"""How much shorter [s] than the length it is asked for a jerk-limited transition may
come out (Ruckig fills a minimum duration to its own time precision, well below
this); only used to prove that a candidate cannot start in time, so that it is not
computed."""


def start_blend(ctx: Context, plan: Plan, j0: int, win: Windows) -> Blend:
    """The blend from rest into the first played gesture ``j0``, ending where its window starts.

    When it would start before the speech (needing a silent lead-in) or comes closer
    than the clearance, the window's start moves into the preparation (by
    :data:`~.params.TRIM_STEPS` of its room; ``win`` is updated) for the clear blend that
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


def _smoothest_start(ctx: Context, j0: int, win: Windows, t_needed: float, label: str) -> Blend | None:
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
        for found in (ctx.quintic(ctx.rest, state, length0) if e0 - length0 >= t_needed - TIME_TOL_S else None,
                      ctx.move(ctx.rest, state, p.min_blend_s)
                      if e0 - (p.min_blend_s - MOVE_LENGTH_SLACK_S) >= t_needed - TIME_TOL_S else None):
            if found is not None and e0 - found[0] >= t_needed - TIME_TOL_S and ctx.clear(found):
                win.start[j0] = e0
                return Blend(e0 - found[0], found[0], found[1], "start", None, j0)
    return None


def end_blend(ctx: Context, jl: int, win: Windows, delays: Delays) -> Blend:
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
