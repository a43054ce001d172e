"""The composed motion as ordered pieces, evaluated analytically at any time.

A :class:`Timeline` is the blends (:class:`~.blends.Blend`) and the played windows
(:class:`GesturePiece`: a gesture's motion over its window) in time order; outside
every piece the rest pose is held with zero velocity and acceleration. Evaluating it at
times [s] of shape (K,) gives q [rad], qd [rad/s], qdd [rad/s^2], each (K, n_joints):
what the composer samples at the control rate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .blends import TIME_TOL_S, Blend, State
from .motions import GestureMotion

__all__ = [
    "GesturePiece",
    "Timeline",
]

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
            sel = np.flatnonzero((idx == k) & (ts <= piece.t1_s + TIME_TOL_S))
            if sel.size:
                q[sel], qd[sel], qdd[sel] = piece.evaluate(ts[sel])
        return q, qd, qdd
