"""One transition between two states of the trajectory, and its kinematic length search.

A :class:`Blend` goes from state A = (q [rad], qd [rad/s], qdd [rad/s^2]) to state B
over ``duration_s`` [s]: a quintic matching both ends (:func:`quintic_blend`; rest to
rest the minimum-jerk profile) or Ruckig's time-optimal jerk-limited move
(:mod:`~wavesync_motion.planning.jerkmove`). A quintic is accepted when it stays within
:data:`~.params.BLEND_LIMIT_FRACTION` of the velocity and acceleration (and jerk) limits
on a :data:`BLEND_GRID_POINTS`-point grid and inside the position limits by what the
grid can miss; its shortest length is found by a geometric scan, then a bisection
(:func:`shortest_quintic_kinematic`). The torques are not looked at here
(:mod:`.torque` slows these searches until they fit).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..._errors import InfeasibleGesture, InputError
from ...gestures import quintic
from ..jerkmove import JerkLimitedMove, jerk_limited_move
from .params import BLEND_LIMIT_FRACTION, ComposeParams, JointLimits

__all__ = [
    "BLEND_BISECTION_STEPS",
    "BLEND_GRID_POINTS",
    "BLEND_GROWTH",
    "TIME_TOL_S",
    "Blend",
    "InfeasibleBlend",
    "State",
    "evaluate_blend",
    "quintic_blend",
    "rest_to_rest_time",
    "shortest_move_kinematic",
    "shortest_quintic_kinematic",
]

BLEND_GRID_POINTS = 129
"""Points of the uniform grid (in blend phase) on which a blend is checked."""

BLEND_GROWTH = 1.25
"""Factor by which a failing blend is lengthened before the bisection."""

BLEND_BISECTION_STEPS = 10
"""Bisection steps between the last failing and first passing blend length
(resolution (BLEND_GROWTH - 1) / 2^10 of the length, ~0.02 %)."""

TIME_TOL_S = 1e-9
"""Tolerance [s] of the composer's time comparisons (whether a blend fits its gap, a
time at a piece's end)."""


class InfeasibleBlend(InfeasibleGesture):
    """No blend up to :data:`~.params.MAX_BLEND_S` between two states respects the limits.

    Args:
        label: ``"a -> b"`` (gesture labels or ``rest``).
        reason: the failing limit of the longest blend tried.
        duration_s: the longest blend duration tried [s].
    """

    def __init__(self, label: str, reason: str, duration_s: float):
        self.duration_s = duration_s
        super().__init__(label, f"{reason} (blend lengthened up to {duration_s:.3f} s)")


State = tuple[np.ndarray, np.ndarray, np.ndarray]
"""An instant of the trajectory: (q [rad], qd [rad/s], qdd [rad/s^2]), each of shape (n_joints,)."""


@dataclass(frozen=True, eq=False)
class Blend:
    """A transition from state A at ``t0_s`` to state B at ``t0_s + duration_s``.

    Attributes:
        t0_s: start time in [s] (final timeline).
        duration_s: length T in [s] (> 0).
        coeffs: a quintic's coefficients of x(u) = sum_k c_k u^k in the blend phase
            u = (t - t0)/T, shape (6, n_joints) (:func:`.quintic.coefficients`), or a
            :class:`~.jerkmove.JerkLimitedMove` (``transitions="jerk_limited"``).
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
    coeffs: np.ndarray | JerkLimitedMove
    kind: str
    before: int | None
    after: int | None
    delay_s: float = 0.0

    @property
    def t1_s(self) -> float:
        """End time in [s]."""
        return self.t0_s + self.duration_s

    def evaluate(self, t_s: np.ndarray) -> State:
        """Q [rad], qd [rad/s], qdd [rad/s^2] at absolute times ``t_s`` [s] (shape (K,)), each (K, n_joints)."""
        x = evaluate_blend(self.coeffs, np.asarray(t_s, dtype=float) - self.t0_s, self.duration_s)
        return x[:, 0], x[:, 1], x[:, 2]


def evaluate_blend(c: np.ndarray | JerkLimitedMove, t_local_s: np.ndarray, duration_s: float,
                   order: int = 2) -> np.ndarray:
    """A blend (quintic coefficients or a jerk-limited move) at local times [s]: shape (K, order + 1, n)."""
    if isinstance(c, JerkLimitedMove):
        return c.evaluate(t_local_s, order)
    return quintic.evaluate(c, np.asarray(t_local_s) / duration_s, duration_s, order=order)


def quintic_blend(q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, q1: np.ndarray, v1: np.ndarray,
                  a1: np.ndarray, duration_s: float) -> np.ndarray:
    """Coefficients (6, n) of the quintic matching (q, v, a) at both ends of ``duration_s``.

    Positions [rad], velocities [rad/s] and accelerations [rad/s^2] of shape (n,);
    :func:`.quintic.coefficients` for one duration [s]. Rest to rest it is the
    minimum-jerk profile ``q0 + (q1 - q0)(10u^3 - 15u^4 + 6u^5)``.
    """
    return quintic.coefficients(q0, v0, a0, q1, v1, a1, float(duration_s))


def rest_to_rest_time(h: np.ndarray, lim: JointLimits, frac: float = BLEND_LIMIT_FRACTION) -> float:
    """Shortest minimum-jerk rest-to-rest time for the displacement ``h`` [s]:
    max |v| = 1.875 |h| / T, max |a| = 5.7735 |h| / T^2 and max |j| = 60 |h| / T^3."""
    ah = np.abs(h)
    T = max(np.max(1.875 * ah / (frac * lim.velocity)), np.sqrt(np.max(5.7735 * ah / (frac * lim.acceleration))))
    if lim.jerk is not None:
        T = max(T, np.cbrt(np.max(60.0 * ah / (frac * lim.jerk))))
    return float(T)


_GRID_BASIS = quintic.power_basis(np.linspace(0.0, 1.0, BLEND_GRID_POINTS), 3, 1.0)
"""Powers of the blend phase and their phase derivatives on the check grid, shape (G, 4, 6)."""


def _feasible_mask(c: np.ndarray, Ts: np.ndarray, lim: JointLimits, frac: float) -> np.ndarray:
    """Which of K quintics pass the grid check, shape (K,).

    Args:
        c: coefficients, shape (K, 6, n_joints).
        Ts: their durations [s], shape (K,).
        lim: the limits (velocity and acceleration at ``frac`` of them).
        frac: fraction of the velocity and acceleration limits allowed.
    """
    basis = _GRID_BASIS if lim.jerk is not None else _GRID_BASIS[:, :3]
    x = np.einsum("grm,kmn->rkgn", basis, c)                            # (3 or 4, K, G, n), phase derivatives
    q = x[0]
    qd = x[1] / Ts[:, None, None]
    qdd = x[2] / (Ts * Ts)[:, None, None]
    ok = (np.abs(qd) <= frac * lim.velocity).all(axis=(1, 2))
    ok &= (np.abs(qdd) <= frac * lim.acceleration).all(axis=(1, 2))
    if lim.jerk is not None:       # a quintic's jerk is quadratic in u: the grid sees its peak
        ok &= (np.abs(x[3] / (Ts ** 3)[:, None, None]) <= frac * lim.jerk).all(axis=(1, 2))
    # between grid points a position can exceed its grid maximum by at most
    # h^2/8 * max|qdd| (h = grid step in [s]); keep that much from the limits
    slack = ((Ts / (BLEND_GRID_POINTS - 1)) ** 2 / 8.0)[:, None, None] * lim.acceleration
    ok &= ((q >= lim.lower + slack) & (q <= lim.upper - slack)).all(axis=(1, 2))
    return ok


def shortest_quintic_kinematic(state_a: State, state_b: State, length0: float, lim: JointLimits,
                               p: ComposeParams, t_max: float) -> tuple[float, np.ndarray] | None:
    """Shortest single quintic of length >= length0 (<= t_max) [s] passing the check, or None.

    Returns ``(T [s], coefficients (6, n_joints))``.  Feasibility is not monotone in
    the length (long blends let the boundary accelerations build up velocity: their
    terms scale with a*T), so the lengths are scanned on a geometric grid, then
    bisected below the first feasible one."""
    def coeffs(Ts: np.ndarray) -> np.ndarray:
        return quintic.coefficients(*state_a, *state_b, Ts)

    T0 = max(length0, TIME_TOL_S)
    c0 = coeffs(np.array([T0]))
    if _feasible_mask(c0, np.array([T0]), lim, p.limit_fraction)[0]:
        return T0, c0[0]
    start = max(T0, p.min_blend_s)
    k = max(1, int(math.ceil(math.log(max(t_max, start * BLEND_GROWTH) / start) / math.log(BLEND_GROWTH))))
    Ts = start * BLEND_GROWTH ** np.arange(0, k + 1)
    Ts = Ts[(Ts > T0) & (Ts <= t_max * (1 + 1e-12))]
    if Ts.size == 0:
        return None
    ok = _feasible_mask(coeffs(Ts), Ts, lim, p.limit_fraction)
    if not ok.any():
        return None
    i = int(np.argmax(ok))
    lo, hi = (Ts[i - 1] if i > 0 else T0), Ts[i]
    for _ in range(BLEND_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        if _feasible_mask(coeffs(np.array([mid])), np.array([mid]), lim, p.limit_fraction)[0]:
            hi = mid
        else:
            lo = mid
    return hi, coeffs(np.array([hi]))[0]


def shortest_move_kinematic(state_a: State, state_b: State, length0: float, lim: JointLimits,
                            p: ComposeParams) -> tuple[float, JerkLimitedMove | np.ndarray] | None:
    """Ruckig's time-optimal jerk-limited move from A to B, lasting at least ``length0`` [s]
    (and at most ``max_blend_s``), as ``(T [s], move)``; None when there is none."""
    if lim.jerk is None:
        raise InputError("compose parameters", "transitions", "jerk-limited transitions need jerk limits")
    fastest = jerk_limited_move(state_a, state_b, lim.velocity, lim.acceleration, lim.jerk, lower=lim.lower,
                                upper=lim.upper)
    if fastest is None or fastest.duration_s > p.max_blend_s:
        return None
    T = max(length0, fastest.duration_s, TIME_TOL_S)
    # the smoothest transition of that length is the quintic (minimum jerk for its end
    # states); Ruckig's profile rides on the jerk limit, so it is used only where no
    # quintic of the length fits the limits
    c = quintic.coefficients(*state_a, *state_b, np.array([T]))
    if _feasible_mask(c, np.array([T]), lim, p.limit_fraction)[0]:
        return T, c[0]
    if T > fastest.duration_s + TIME_TOL_S:
        move = jerk_limited_move(state_a, state_b, lim.velocity, lim.acceleration, lim.jerk, lower=lim.lower,
                                 upper=lim.upper, minimum_duration_s=T)
        if move is None:
            return None
        return move.duration_s, move
    return fastest.duration_s, fastest
