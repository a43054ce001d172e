"""Quintic Hermite polynomials: position, velocity and acceleration matched at both ends.

On an interval of length ``T`` with phase ``u = (t - t0) / T`` in [0, 1], the quintic
``x(u) = sum_m c_m u^m`` is the unique one with ``x = p0, x' = v0, x'' = a0`` at
``u = 0`` and ``x = p1, x' = v1, x'' = a1`` at ``u = 1`` (derivatives in time).  In
phase units the boundary data ("nodes") are ``[p0, T v0, T^2 a0, p1 - p0, T v1, T^2 a1]``
and the coefficients are :data:`HERMITE5` times the nodes.  The nodes hold the
difference ``p1 - p0``, not ``p1``: large positions stay out of the higher
coefficients, so the second derivative (divided by ``T^2``) loses no digits to
cancellation.  Rest to rest the quintic is the minimum-jerk profile
``p0 + (p1 - p0)(10u^3 - 15u^4 + 6u^5)``.

Used by the composer's blends (:mod:`~.composition.blends`) and the DMP's interpolation of its
basis responses on the phase grid (:mod:`.dmp`).  All functions are vectorized: any
number of intervals and of columns (joints, bases) at once.
"""
from __future__ import annotations

import numpy as np

__all__ = ["HERMITE5", "coefficients", "evaluate", "power_basis"]

HERMITE5 = np.array([
    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.5, 0.0, 0.0, 0.0],
    [0.0, -6.0, -1.5, 10.0, -4.0, 0.5],
    [0.0, 8.0, 1.5, -15.0, 7.0, -1.0],
    [0.0, -3.0, -0.5, 6.0, -3.0, 0.5],
])
"""Quintic Hermite in the power basis of u in [0, 1], shape (6, 6): row m holds the
coefficient of u^m for the nodes ``[p0, T v0, T^2 a0, p1 - p0, T v1, T^2 a1]``."""
HERMITE5.setflags(write=False)

_POWERS = np.arange(6.0)


def coefficients(p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray, v1: np.ndarray,
                 a1: np.ndarray, duration: float | np.ndarray) -> np.ndarray:
    """Coefficients of the quintics matching (p, v, a) at both ends of each interval.

    Args:
        p0, v0, a0: position, velocity [unit/s] and acceleration [unit/s^2] at the
            start, each of shape (..., n) (broadcast against each other).
        p1, v1, a1: the same at the end.
        duration: interval length T in [s], a scalar or an array of shape (K,).

    Returns:
        ``c`` with ``x(u) = sum_m c[..., m, :] u^m``: shape (6, n) for a scalar
        duration and start/end data of shape (n,); (K, 6, n) for K durations (one
        quintic per duration, same end states); in general the broadcast shape of
        the data and ``duration[:, None]`` with the power axis inserted before the last.
    """
    T = np.asarray(duration, dtype=float)[..., None]
    TT = T * T
    nodes = np.stack(np.broadcast_arrays(p0, v0 * T, a0 * TT, p1 - p0, v1 * T, a1 * TT), axis=-2)
    return np.einsum("mj,...jn->...mn", HERMITE5, nodes)


def power_basis(u: np.ndarray, order: int, duration: float) -> np.ndarray:
    """The powers ``u^m`` (m = 0..5) and their time derivatives at phases ``u``.

    Args:
        u: phases in [0, 1] (values outside extrapolate), shape (K,).
        order: highest derivative, 0, 1, 2 or 3.
        duration: interval length T in [s] (``du/dt = 1 / T``); 1 gives derivatives
            in phase.

    Returns:
        ``U`` of shape (K, order + 1, 6), ``U[k, r, m] = d^r (u^m) / dt^r`` at ``u[k]``,
        so that ``U @ c`` (``c`` of shape (6, n)) holds x, x', x'' (and x''') in [unit],
        [unit/s], [unit/s^2] (and [unit/s^3]).
    """
    u = np.asarray(u, dtype=float)
    pw = u[:, None] ** _POWERS  # (K, 6)
    U = np.zeros((len(u), order + 1, 6))
    U[:, 0] = pw
    if order >= 1:
        U[:, 1, 1:] = pw[:, :5] * (_POWERS[1:] / duration)
    if order >= 2:
        U[:, 2, 2:] = pw[:, :4] * (_POWERS[2:] * _POWERS[1:5] / (duration * duration))
    if order >= 3:
        U[:, 3, 3:] = pw[:, :3] * (_POWERS[3:] * _POWERS[2:5] * _POWERS[1:4] / duration ** 3)
    return U


def evaluate(c: np.ndarray, u: np.ndarray, duration: float, order: int = 2) -> np.ndarray:
    """Values and time derivatives of quintics at phases ``u``.

    Args:
        c: coefficients, shape (6, n) (one quintic for every phase) or (K, 6, n)
            (the quintic of each phase, e.g. of its grid interval).
        u: phases, shape (K,).
        duration: interval length T in [s].
        order: highest derivative, 0 to 3.

    Returns:
        shape (K, order + 1, n): ``[..., r, :]`` is the r-th time derivative
        (positions [unit], velocities [unit/s], accelerations [unit/s^2]).
    """
    U = power_basis(u, order, duration)
    if c.ndim == 2:  # one matrix product for all phases
        return (U.reshape(-1, 6) @ c).reshape(len(U), order + 1, c.shape[1])
    return U @ c
