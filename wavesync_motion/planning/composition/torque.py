"""Blends within the robot's effort limits, and the blend searches the composer calls.

When the limits carry a torque model (:attr:`~.params.JointLimits.torque`), a blend's
joint torques are measured along it (:func:`blend_torque_ratio`, a fraction of each
motor's effort limit); one that needs more than
:data:`~.params.BLEND_LIMIT_FRACTION` of a limit is searched again with lower
acceleration and jerk limits (the inertial torques ``M(q) qdd`` scale with the
acceleration), step by step, until it fits or is given up. What gravity alone needs
cannot be lowered by slowing. Without a torque model, or where the torques fit at once,
each search is the kinematic one of :mod:`.blends`, unchanged.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..jerkmove import JerkLimitedMove, jerk_limited_move
from .blends import (
    TIME_TOL_S,
    InfeasibleBlend,
    State,
    evaluate_blend,
    shortest_move_kinematic,
    shortest_quintic_kinematic,
)
from .params import ComposeParams, JointLimits

__all__ = [
    "BLEND_TORQUE_POINTS",
    "BLEND_TORQUE_SCREEN_POINTS",
    "TORQUE_SLOWDOWN",
    "TORQUE_SLOWDOWN_MIN_STEP",
    "TORQUE_SLOWDOWN_STEPS",
    "blend_torque_ratio",
    "bridge",
    "exact_move",
    "shortest_move",
    "shortest_quintic",
]

BLEND_TORQUE_POINTS = 129
"""Points (uniform in time) at which a blend's joint torques are checked when the
robot's effort limits are enforced (:attr:`~.params.JointLimits.torque`), against
:data:`~.params.BLEND_LIMIT_FRACTION` of them. A jerk-limited move's acceleration has corners,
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
        x = evaluate_blend(c, np.linspace(0.0, T, n), T, order=2)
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


def shortest_quintic(state_a: State, state_b: State, length0: float, lim: JointLimits, p: ComposeParams,
                     t_max: float) -> tuple[float, np.ndarray] | None:
    """:func:`~.blends.shortest_quintic_kinematic`, slowed where the blend's torques exceed the
    effort limits (:func:`_within_torque`)."""
    return _within_torque(lambda lm: shortest_quintic_kinematic(state_a, state_b, length0, lm, p, t_max), lim,
                          p.limit_fraction)


def shortest_move(state_a: State, state_b: State, length0: float, lim: JointLimits,
                  p: ComposeParams) -> tuple[float, JerkLimitedMove | np.ndarray] | None:
    """:func:`~.blends.shortest_move_kinematic`, slowed where the blend's torques exceed the
    effort limits (:func:`_within_torque`)."""
    return _within_torque(lambda lm: shortest_move_kinematic(state_a, state_b, length0, lm, p), lim,
                          p.limit_fraction)


def exact_move(state_a: State, state_b: State, duration_s: float, lim: JointLimits,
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
    kinematic = shortest_move_kinematic(state_a, state_b, duration_s, lim, p)
    if kinematic is None or lim.torque is None:
        return kinematic
    found, scaled = kinematic, lim
    best: tuple[float, tuple[float, Any]] = (math.inf, kinematic)     # (ratio, move) of the slot's length
    for _ in range(TORQUE_SLOWDOWN_STEPS + 1):
        if found[0] > duration_s + TIME_TOL_S:
            break
        ratio = blend_torque_ratio(found, lim, p.limit_fraction)
        if ratio <= p.limit_fraction:
            return found
        best = min(best, (ratio, found), key=lambda rb: rb[0])
        scaled = _slower(scaled, ratio, p.limit_fraction)
        nxt = shortest_move_kinematic(state_a, state_b, duration_s, scaled, p)
        if nxt is None:
            break
        found = nxt
    fastest, slow = _within_torque_limits(lambda lm: shortest_move_kinematic(state_a, state_b, 0.0, lm, p),
                                          lim, p.limit_fraction)
    if fastest is not None and fastest[0] <= duration_s + TIME_TOL_S and slow.jerk is not None:
        move = jerk_limited_move(state_a, state_b, slow.velocity, slow.acceleration, slow.jerk, lower=slow.lower,
                                 upper=slow.upper, minimum_duration_s=duration_s)
        if move is not None and blend_torque_ratio((move.duration_s, move), lim, p.limit_fraction) <= p.limit_fraction:
            return move.duration_s, move
    return best[1]      # the least torque of the slot's length (within the margin, or refused later)


def bridge(state_a: State, state_b: State, length0: float, lim: JointLimits, p: ComposeParams,
           label: str) -> tuple[float, np.ndarray]:
    """The shortest quintic ``(T [s], coefficients (6, n_joints))`` of length >= length0
    from A to B within the limits, or :class:`InfeasibleBlend` when none up to
    ``max_blend_s`` exists."""
    one = shortest_quintic(state_a, state_b, length0, lim, p, p.max_blend_s)
    if one is None:
        raise InfeasibleBlend(label, "no quintic respects the limits", p.max_blend_s)
    return one
