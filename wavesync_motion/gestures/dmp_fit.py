"""Regressions of a DMP's forcing weights on a demonstration (what :meth:`~.dmp.DMP.fit` solves).

The rollout at the demonstration's frames is affine in the weights
(``x = baseline + A W^T``, :func:`lstsq_design`), so the default fit is one Tikhonov
least-squares solve for all joints on the column-normalized design
(:func:`ridge_solve`: each basis scaled to unit norm, so the normal matrix's condition
number is at most ``1 + n_basis / ridge``; docs/determinism.md). The alternative is
Ijspeert's locally weighted regression of the forcing target (:func:`lwr_weights`).
:func:`smoothest_ridge` finds the largest ridge that still reproduces the
demonstration within a tolerance (what :meth:`~.dmp.DMP.fit_smoothest` fits with).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._errors import InputError
from .dmp_basis import Basis, baseline

__all__ = [
    "MIN_RANGE_OF_MOTION",
    "SMOOTH_FIT_LOG_TOL",
    "check_fit_args",
    "lstsq_design",
    "lwr_weights",
    "phase_and_start_velocity",
    "ridge_solve",
    "smoothest_ridge",
    "unit_columns",
]

#: Floor of the range of motion [rad] that reproduction errors are relative to: a
#: joint the demonstration holds still (TALOS's torso moves 1e-15 rad in some clips,
#: IK rounding) is judged on an absolute error of 1e-4 rad at 1 %, not on the ratio
#: of two rounding residues.
MIN_RANGE_OF_MOTION = 1e-2
#: Accuracy of :func:`smoothest_ridge`'s search in log10(ridge) (a relative 2e-9 in the ridge).
SMOOTH_FIT_LOG_TOL = 1e-9


def check_fit_args(Y: Any, dt_s: float, n_basis: int, final_z: float, overlap: float, source: str) -> np.ndarray:
    """Validate the arguments shared by :meth:`~.dmp.DMP.fit` and :meth:`~.dmp.DMP.fit_smoothest`;
    returns ``Y`` as floats."""
    Y = np.asarray(Y, dtype=float)
    if Y.ndim != 2 or Y.shape[0] < 4 or Y.shape[1] < 1:
        raise InputError(source, "Y", f"expected shape (n_steps>=4, n_dims>=1), got {Y.shape}")
    if not np.all(np.isfinite(Y)):
        raise InputError(source, "Y", "contains non-finite values")
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise InputError(source, "dt_s", f"expected > 0, got {dt_s!r}")
    if int(n_basis) != n_basis or n_basis < 2:
        raise InputError(source, "n_basis", f"expected an integer >= 2, got {n_basis!r}")
    if not 0.0 < final_z < 1.0:
        raise InputError(source, "final_z", f"expected in (0, 1), got {final_z!r}")
    if not 0.0 < overlap < 1.0:
        raise InputError(source, "overlap", f"expected in (0, 1), got {overlap!r}")
    return Y


def phase_and_start_velocity(Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phases ``s`` of the frames, shape (n_steps,), and the start velocity d/ds
    (second-order one-sided difference), shape (n_dims,), of a demonstration."""
    h = 1.0 / (Y.shape[0] - 1)
    s = np.arange(Y.shape[0]) * h
    return s, (-3.0 * Y[0] + 4.0 * Y[1] - Y[2]) / (2.0 * h)


def lstsq_design(Y: np.ndarray, basis: Basis, alpha_y: float) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares fit's design ``A`` (basis responses at the frames), shape
    (n_steps, n_basis), and target (the demonstration less the unforced response),
    shape (n_steps, n_dims): the rollout at the frames is ``baseline + A @ W.T``."""
    s, v0 = phase_and_start_velocity(Y)
    A = basis.evaluate(s, 0)[:, 0]
    return A, Y - baseline(Y[0], v0, Y[-1], alpha_y, s, 0)[0]


def unit_columns(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A`` with each column scaled to unit norm, and the norms (zero columns kept at 1)."""
    d = np.sqrt(np.einsum("ki,ki->i", A, A))
    d[d == 0.0] = 1.0
    return A / d, d


def ridge_solve(A: np.ndarray, Y: np.ndarray, ridge: float) -> np.ndarray:
    """Tikhonov least squares ``argmin_W |A W - Y|^2 + ridge |D W|^2`` on unit columns.

    ``D = diag(|A_i|)`` scales each basis to unit norm, so ``ridge`` has the same
    meaning for every basis (late bases, damped by the canonical variable, are not
    penalized harder) and the normal matrix ``An^T An + ridge I`` has eigenvalues in
    ``[ridge, n_basis + ridge]``: a direct solve of it is backward stable.

    Args:
        A: design, shape (n_steps, n_basis).
        Y: targets, shape (n_steps, n_dims).
        ridge: dimensionless Tikhonov factor (> 0).

    Returns:
        weights, shape (n_basis, n_dims).
    """
    An, d = unit_columns(A)
    G = An.T @ An
    G[np.diag_indices_from(G)] += ridge
    # symmetric positive definite with eigenvalues in [ridge, n_basis + ridge]: LU with
    # partial pivoting is backward stable here and, at 40-200 bases, faster than
    # scipy's Cholesky wrappers
    W = np.linalg.solve(G, An.T @ Y)
    return W / d[:, None]


def lwr_weights(Y: np.ndarray, basis: Basis, alpha_y: float, alpha_z: float) -> np.ndarray:
    """Ijspeert's locally weighted regression of the forcing target
    ``f = x'' - alpha (beta (g - x) - x')`` (one weighted mean per basis, unnormalized
    Gaussian weights; numerical derivatives in ``s``), goal ``g = Y[-1]``.

    Returns:
        weights, shape (n_dims, n_basis).
    """
    s, _ = phase_and_start_velocity(Y)
    g = Y[-1]
    Yd = np.gradient(Y, s, axis=0, edge_order=2)
    Ydd = np.gradient(Yd, s, axis=0, edge_order=2)
    F = Ydd - alpha_y * (alpha_y / 4.0 * (g - Y) - Yd)  # (n_steps, n_dims)
    z = np.exp(-alpha_z * s)
    psi = basis.activations(z)  # (n_steps, n_basis)
    num = (psi * z[:, None]).T @ F  # (n_basis, n_dims)
    den = (psi * (z * z)[:, None]).sum(axis=0)  # (n_basis,)
    return (num / den[:, None]).T


def smoothest_ridge(Y: np.ndarray, basis: Basis, alpha_y: float, max_relative_rms: float, lo: float,
                    hi: float) -> float:
    """The largest ridge in ``[lo, hi]`` whose least-squares fit (:func:`lstsq_design`,
    :func:`ridge_solve`) reproduces ``Y`` with every joint's RMS error at most
    ``max_relative_rms`` of its range of motion (floored at :data:`MIN_RANGE_OF_MOTION`).

    Each joint's residual grows monotonically with the ridge, so the worst one does
    too and the ridge is the root of one monotone function: Brent's method in log10
    ridge to :data:`SMOOTH_FIT_LOG_TOL`, on an eigendecomposition of the scaled normal
    matrix, then stepped to the bracket's feasible side. ``hi`` when even it meets the
    tolerance, ``lo`` when even it misses it.
    """
    import scipy.optimize

    A, target = lstsq_design(Y, basis, alpha_y)  # the design and target DMP.fit solves
    An, _ = unit_columns(A)
    eig, V = np.linalg.eigh(An.T @ An)
    b = V.T @ (An.T @ target)  # (n_basis, n_dims)
    scale = np.maximum(Y.max(axis=0) - Y.min(axis=0), MIN_RANGE_OF_MOTION)

    def excess(log_ridge: float) -> float:
        W = V @ (b / (eig + 10.0 ** log_ridge)[:, None])
        rms = np.sqrt(np.mean((An @ W - target) ** 2, axis=0))
        return float(np.max(rms / scale)) - max_relative_rms

    a, c = math.log10(lo), math.log10(hi)
    if excess(c) <= 0:
        ridge = hi
    elif excess(a) >= 0:
        ridge = lo
    else:
        ridge = 10.0 ** scipy.optimize.brentq(excess, a, c, xtol=SMOOTH_FIT_LOG_TOL, rtol=4 * np.finfo(float).eps)
        while excess(math.log10(ridge)) > 0:  # the bracket's feasible side, never the infeasible one
            ridge /= 10.0 ** SMOOTH_FIT_LOG_TOL
    return ridge
