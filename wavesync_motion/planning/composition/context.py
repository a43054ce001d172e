"""What every composer step reads and what it updates.

:class:`Context` carries the schedule's gestures, their motions, the limits, the
parameters, the clearance function, the rest state and the memo, and answers the
steps' questions through the memo: a gesture's state at a time, the shortest blend over
a :class:`Gap`, the exact blend of a length, a blend's clearance (sampled at
:data:`BLEND_COLLISION_RATE_HZ`), the bridge to or from rest. :class:`Windows` (the
played windows' edges [s] and how far they may move) and :class:`Delays` (the
composer's delays [s], accumulated left to right) are updated in place by the steps;
a delay is rounded up to whole audio samples (:func:`round_up`) when the parameters
give an audio rate.
"""
from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ..schedule_types import ScheduledGesture
from .blends import InfeasibleBlend, State, evaluate_blend, quintic_blend, rest_to_rest_time
from .cache import Bounded, ComposeMemo
from .motions import GestureMotion
from .params import ComposeParams, JointLimits
from .torque import bridge, exact_move, shortest_move, shortest_quintic

__all__ = [
    "BLEND_COLLISION_RATE_HZ",
    "Context",
    "Delays",
    "Gap",
    "Windows",
    "round_up",
]

BLEND_COLLISION_RATE_HZ = 50.0
"""Rate [Hz] at which candidate blends are sampled for the ``clearance`` check."""


def round_up(x: float, rate: int | None) -> float:
    """``x`` [s] rounded up to whole samples of ``rate`` [Hz] (unchanged without a rate or when <= 0)."""
    if rate is None or x <= 0:
        return x
    return math.ceil(x * rate - 1e-9) / rate


@dataclass(frozen=True, eq=False)
class Context:
    """What every composer step reads: the schedule, the motions, the limits, the parameters.

    Attributes:
        gestures: ``plan.gestures`` (schedule timeline, before the composer's delays).
        motions: one per gesture (None: not played).
        limits: joint limits and rest pose.
        params: composer parameters.
        clearance: ``clearance(q (K, n_joints)) -> float`` [m], or None.
        rest: the rest pose as a state (zero velocity and acceleration).
        memo: answers of earlier compositions (:class:`~.cache.ComposeMemo`).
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

    def gap(self, a: int, b: int, end_a: float, start_b: float, delays: Delays) -> Gap:
        """From gesture ``a`` at its window end ``end_a`` to ``b`` at its window start ``start_b``
        (schedule times [s]), on the timeline with the delays so far."""
        ta, tb = end_a + delays.shift[a], start_b + delays.total
        return Gap(ta, tb, self.state(a, ta, delays.shift[a]), self.state(b, tb, delays.total))

    def clear(self, blend: tuple[float, Any]) -> bool:
        """Whether the blend ``(T [s], coefficients (6, n_joints))`` keeps the clearance
        >= 0 at :data:`BLEND_COLLISION_RATE_HZ` (always True without a clearance)."""
        if self.clearance is None:
            return True
        T, c = blend
        u = np.linspace(0.0, 1.0, max(3, int(math.ceil(T * BLEND_COLLISION_RATE_HZ)) + 1))
        q = np.ascontiguousarray(evaluate_blend(c, u * T, T, order=0)[:, 0])
        key = hashlib.blake2b(q.tobytes(), digest_size=16).digest()
        answers = self.memo.clearances.setdefault(self.clearance, Bounded())
        if key not in answers:       # a recomposition asks again about the blends it did not change
            answers[key] = self.clearance(q)
        return answers[key] >= 0.0

    def shortest(self, gap: Gap) -> tuple[float, Any] | None:
        """The shortest blend over at least ``gap`` within the limits (see :func:`~.torque.shortest_quintic`
        and :func:`~.torque.shortest_move`)."""
        key = (b"".join(a.tobytes() for a in (*gap.state0, *gap.state1)), gap.length_s, self.params)
        if key in self.memo.blends:
            return self.memo.blends[key]
        found: tuple[float, Any] | None
        if self.params.transitions == "jerk_limited":
            found = shortest_move(gap.state0, gap.state1, gap.length_s, self.limits, self.params)
        else:
            found = shortest_quintic(gap.state0, gap.state1, gap.length_s, self.limits, self.params,
                                     self.params.max_blend_s)
        self.memo.blends[key] = _read_only(found)
        return found

    def exactly(self, state_a: State, state_b: State, duration_s: float) -> Any:
        """The blend from A to B lasting exactly ``duration_s`` [s] (longer than the shortest)."""
        if self.params.transitions == "jerk_limited":
            found = exact_move(state_a, state_b, duration_s, self.limits, self.params)
            if found is None:
                raise InfeasibleBlend("blend", "no jerk-limited move", duration_s)
            return found[1]
        return quintic_blend(*state_a, *state_b, duration_s)

    def move(self, state_a: State, state_b: State, length0: float) -> tuple[float, Any] | None:
        """:func:`~.torque.shortest_move` from A to B of at least ``length0`` [s], memoized by its exact inputs."""
        key = (b"".join(a.tobytes() for a in (*state_a, *state_b)), float(length0), self.params)
        if key not in self.memo.moves:
            self.memo.moves[key] = _read_only(shortest_move(state_a, state_b, length0, self.limits, self.params))
        return self.memo.moves[key]

    def quintic(self, state_a: State, state_b: State, length0: float) -> tuple[float, Any] | None:
        """:func:`~.torque.shortest_quintic` from A to B of at least ``length0`` [s] (up to
        ``max_blend_s``), memoized by its exact inputs."""
        key = (b"".join(a.tobytes() for a in (*state_a, *state_b)), float(length0), self.params)
        if key not in self.memo.quintics:
            self.memo.quintics[key] = _read_only(shortest_quintic(state_a, state_b, length0, self.limits,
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
        return bridge(state_a, state_b, length0, self.limits, p, label)


def _read_only(found: tuple[float, Any] | None) -> tuple[float, Any] | None:
    """A memoized blend, its quintic coefficients read-only (memos share them)."""
    if found is not None and isinstance(found[1], np.ndarray):
        found[1].setflags(write=False)
    return found


class Gap(NamedTuple):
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
class Windows:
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
class Delays:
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
    def none(cls, n_gestures: int) -> Delays:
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
