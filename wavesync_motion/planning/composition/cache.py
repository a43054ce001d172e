"""What the composer keeps of its answers: a :class:`ComposeMemo` for the compositions
of one dialogue, a :class:`ComposeCache` across dialogues (``fluent`` streaming).

The cache keeps only answers keyed by their exact inputs (a fresh computation gives
them bit for bit), each kind bounded to its newest :data:`CACHE_MAX_ENTRIES`
(:class:`Bounded`); the memo also answers hand-overs and window checks by times relative
to their gestures, rounded to :data:`HANDOVER_KEY_S`. One cache serves one set of
limits, recognised by :func:`limits_fingerprint`.
"""
from __future__ import annotations

import hashlib
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..._errors import InputError
from .blends import State
from .params import JointLimits

__all__ = [
    "CACHE_MAX_ENTRIES",
    "HANDOVER_KEY_S",
    "Bounded",
    "ComposeCache",
    "ComposeMemo",
    "limits_fingerprint",
]

CACHE_MAX_ENTRIES = 4096
"""Entries a :class:`ComposeCache` keeps per kind of answer (the oldest go first): the
answers of a few dialogues (a 10-word sentence leaves ~100 states and ~60 blends), a
few tens of MB at most."""

HANDOVER_KEY_S = 1e-9
"""Resolution [s] of the times a memoized hand-over is looked up by (relative to its
first gesture's start). A pause earlier in the speech moves a pair by a float sum, which
changes its relative times by rounding (~1e-15 s); the memo answers it with the
hand-over computed before, whose inputs differed by at most this much."""


class Bounded(dict):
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
        """``dict.setdefault``, forgetting the oldest entry first when full."""
        with self._lock:
            if key not in self:
                if len(self) >= self.max_entries:
                    del self[next(iter(self))]
                super().__setitem__(key, default)
            return self[key]


def limits_fingerprint(limits: JointLimits) -> bytes:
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

    states: dict[tuple, State] = field(default_factory=Bounded)
    blends: dict[tuple, tuple[float, Any] | None] = field(default_factory=Bounded)
    moves: dict[tuple, tuple[float, Any] | None] = field(default_factory=Bounded)
    quintics: dict[tuple, tuple[float, Any] | None] = field(default_factory=Bounded)
    clearances: dict[Callable[[np.ndarray], float], dict[bytes, float]] = field(default_factory=Bounded)
    windows: dict[tuple, None] = field(default_factory=Bounded)
    distances: dict[tuple, Any] = field(default_factory=Bounded)
    transitions: dict[tuple, float] = field(default_factory=Bounded)
    fingerprint: bytes | None = None

    def memo(self, limits: JointLimits) -> ComposeMemo:
        """A fresh :class:`ComposeMemo` (for the compositions of one dialogue under
        ``limits``) that reads and fills this cache.

        Raises:
            InputError: the cache has served other limits.
        """
        fp = limits_fingerprint(limits)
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
    :func:`~.composer.compose` of one set of motions and limits; it holds them alive.

    Attributes:
        states: ``(motion, t_local [s], duration [s]) -> State``.
        blends: ``(state bytes, gap [s], params) -> (T [s], blend) | None``.
        moves, quintics: ``(state bytes, length [s], params) -> (T [s], blend) | None``:
            the shortest jerk-limited move (:func:`~.torque.shortest_move`) and quintic
            (:func:`~.torque.shortest_quintic`) between two states.
        clearances: per clearance function, the digest of a blend's sampled
            configurations -> its clearance [m].
        handovers: a hand-over's inputs -> its blends, trimmed windows and delay.
        windows: the played windows found within the limits (motion, edges, duration).
        limits: the limits it serves (set by the first :func:`~.composer.compose`).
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
