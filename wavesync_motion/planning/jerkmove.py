"""Time-optimal jerk-limited transitions between two states, with Ruckig.

The ``fluent`` mode joins gestures (and the rest pose) with the shortest motion
from one full state (position, velocity, acceleration per joint) to another that
keeps velocity, acceleration *and jerk* within the limits: Ruckig's
(Berscheid & Kröger, RSS 2021) time-optimal, time-synchronized seven-phase
profiles. Each joint's jerk is piecewise constant and at most the limit, so the
transition is C2 at both ends (position, velocity and acceleration matched); with
a ``minimum_duration`` the same solver fills a longer gap exactly.

Why Ruckig rather than a quintic: a quintic has no jerk bound of its own; its
length must be searched until its peak jerk fits, and between two *moving* states
(a co-articulated hand-over) the boundary accelerations dominate it. Measured on
hand-overs between the G1's retimed gestures, the shortest jerk-limited quintic
took 0.43-0.44 s or did not exist, Ruckig's profile 0.33-0.34 s, in 0.07 ms.
The paper's modes keep their quintic blends.

The profiles are evaluated in closed form from Ruckig's own phase data
(:class:`JerkLimitedMove`), vectorized over samples.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["RUCKIG_LIMIT_FRACTION", "JerkLimitedMove", "jerk_limited_move"]

#: Fraction of the limits Ruckig plans to (as the quintic blends): its profiles ride on them,
#: and 3 % keeps what other checkers measure (other difference stencils) within the limits.
RUCKIG_LIMIT_FRACTION = 0.97


@dataclass(frozen=True, eq=False)
class JerkLimitedMove:
    """A Ruckig profile: per joint, seven phases of constant jerk.

    Attributes:
        duration_s: its length [s].
        starts: phase start times [s], shape (n_joints, 8) (the last is the end).
        jerk: per phase, shape (n_joints, 7) [rad/s^3].
        acc, vel, pos: at each phase start (and the end), shape (n_joints, 8).
    """

    duration_s: float
    starts: np.ndarray
    jerk: np.ndarray
    acc: np.ndarray
    vel: np.ndarray
    pos: np.ndarray

    def evaluate(self, t_s: np.ndarray, order: int = 2) -> np.ndarray:
        """Positions, velocities, accelerations (and jerk with ``order=3``) at local
        times ``t_s`` [s] (shape (K,)), clamped to [0, duration]: shape (K, order + 1, n_joints)."""
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.duration_s)
        n = self.jerk.shape[0]
        out = np.empty((len(t), order + 1, n))
        for i in range(n):
            k = np.clip(np.searchsorted(self.starts[i], t, side="right") - 1, 0, 6)
            dt = t - self.starts[i][k]
            j, a, v, p = self.jerk[i][k], self.acc[i][k], self.vel[i][k], self.pos[i][k]
            out[:, 0, i] = p + dt * (v + dt * (a / 2.0 + dt * j / 6.0))
            if order >= 1:
                out[:, 1, i] = v + dt * (a + dt * j / 2.0)
            if order >= 2:
                out[:, 2, i] = a + dt * j
            if order >= 3:
                out[:, 3, i] = j
        return out


def jerk_limited_move(state_a: tuple[np.ndarray, np.ndarray, np.ndarray],
                      state_b: tuple[np.ndarray, np.ndarray, np.ndarray], velocity: np.ndarray,
                      acceleration: np.ndarray, jerk: np.ndarray, *, lower: np.ndarray | None = None,
                      upper: np.ndarray | None = None, minimum_duration_s: float = 0.0,
                      fraction: float = RUCKIG_LIMIT_FRACTION) -> JerkLimitedMove | None:
    """The time-optimal jerk-limited move from ``state_a`` to ``state_b`` (q, qd, qdd, each (n,)).

    Args:
        state_a, state_b: the end states [rad], [rad/s], [rad/s^2].
        velocity, acceleration, jerk: limits, shape (n,), used at ``fraction``.
        lower, upper: position limits [rad], shape (n,), or None.
        minimum_duration_s: the move lasts at least this long [s] (a gap to fill).
        fraction: of the limits planned to.

    Returns:
        The move, or None when Ruckig finds none (e.g. a state outside the limits
        that cannot be braked in time).
    """
    from ruckig import InputParameter, Result, Ruckig, RuckigError, Trajectory

    n = len(state_a[0])
    inp = InputParameter(n)
    inp.current_position, inp.current_velocity, inp.current_acceleration = (np.asarray(x, dtype=float).tolist()
                                                                             for x in state_a)
    inp.target_position, inp.target_velocity, inp.target_acceleration = (np.asarray(x, dtype=float).tolist()
                                                                         for x in state_b)
    # planned to ``fraction`` of the limits, but never below the end states' own speeds
    # (a gesture may move at up to 98 % of a limit where a transition leaves or joins it)
    v_ends = np.maximum(np.abs(state_a[1]), np.abs(state_b[1]))
    a_ends = np.maximum(np.abs(state_a[2]), np.abs(state_b[2]))
    inp.max_velocity = np.maximum(fraction * np.asarray(velocity, dtype=float), v_ends).tolist()
    inp.max_acceleration = np.maximum(fraction * np.asarray(acceleration, dtype=float), a_ends).tolist()
    inp.max_jerk = (fraction * np.asarray(jerk, dtype=float)).tolist()
    if lower is not None and upper is not None:
        inp.min_position = np.asarray(lower, dtype=float).tolist()
        inp.max_position = np.asarray(upper, dtype=float).tolist()
    if minimum_duration_s > 0:
        inp.minimum_duration = float(minimum_duration_s)
    traj = Trajectory(n)
    try:
        res = Ruckig(n).calculate(inp, traj)
    except (RuckigError, RuntimeError):      # invalid input (e.g. a target state beyond the limits)
        return None
    if res not in (Result.Working, Result.Finished) or not math.isfinite(traj.duration):
        return None
    profiles = traj.profiles[0]
    if any(pr.brake.duration > 0 for pr in profiles):   # a braking pre-phase: not expected here
        return None
    starts = np.array([np.concatenate([[0.0], np.cumsum(pr.t)]) for pr in profiles])
    return JerkLimitedMove(float(traj.duration), starts, np.array([pr.j for pr in profiles], dtype=float),
                           np.array([pr.a for pr in profiles], dtype=float),
                           np.array([pr.v for pr in profiles], dtype=float),
                           np.array([pr.p for pr in profiles], dtype=float))
