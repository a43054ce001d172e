"""The scheduler's closed forms (paper Eq. 4, 6, 8): the pulses, their crossovers, the
overlap objective and the SIW's maxima.

Every pulse has unit height (Eq. 4); a gesture of duration ``D`` and stroke phase
``phi`` rises over ``wL = phi*D`` seconds and falls over ``wR = (1-phi)*D`` seconds, as
two half-parabolas meeting at the peak. Two pulses cross between their peaks at
:func:`crossover_time`, at :func:`crossover_height`; the crossover rule (Eq. 8) in
closed form is :func:`min_peak_gap` and :func:`fitting_duration`. The overlap objective
of Eq. 6 (a pulse against its segment's SIW contribution) is integrated exactly
(:func:`overlap_objective`) and maximized on a grid (:func:`overlap_peak`); a segment's
own SIW maximum is found by a vectorized Newton / mean-shift ascent
(:func:`siw_argmax`). Derivations: ``docs/scheduler.md``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..speech.words import Word
from .siw import DEFAULT_SIGMA_S, raw_sum

__all__ = [
    "OVERLAP_COARSE_STEP_S",
    "OVERLAP_FINE_STEP_S",
    "crossover_height",
    "crossover_time",
    "fitting_duration",
    "gauss_sum",
    "min_peak_gap",
    "overlap_objective",
    "overlap_peak",
    "pulse",
    "segment_siw",
    "siw_argmax",
]

OVERLAP_COARSE_STEP_S = 5e-3
"""Grid step in [s] of the first pass of the Eq. 6 search (the objective is smooth
on the scale of sigma, so a 5 ms grid brackets the global maximum)."""

OVERLAP_FINE_STEP_S = 5e-5
"""Grid step in [s] of the refinement pass around the best coarse point; a
parabolic vertex on the three best fine points then gives well below 1 ms."""

_ARGMAX_MAX_ITER = 100

_ARGMAX_TOL_S = 1e-8


def min_peak_gap(fall_a_s: Any, rise_b_s: Any, rho_C: float) -> Any:
    """Smallest p_b - p_a in [s] for a valid crossover (Eq. 8 in closed form).

    ``sqrt(1 - rho_C) * (wR_a + wL_b)``; works on floats or arrays.
    """
    return math.sqrt(1.0 - rho_C) * (fall_a_s + rise_b_s)


def crossover_time(peak_a_s: float, fall_a_s: float, peak_b_s: float, rise_b_s: float) -> float:
    """Time in [s] where the falling half of pulse a meets the rising half of pulse b.

    ``(p_a*wL_b + p_b*wR_a) / (wR_a + wL_b)``, a convex combination of the peaks.
    """
    return (peak_a_s * rise_b_s + peak_b_s * fall_a_s) / (fall_a_s + rise_b_s)


def crossover_height(peak_a_s: float, fall_a_s: float, peak_b_s: float, rise_b_s: float) -> float:
    """Height of both pulses at :func:`crossover_time` (unit-height pulses).

    ``1 - ((p_b - p_a)/(wR_a + wL_b))**2``; ``<= 0`` when the pulses do not overlap
    (the crossover is then trivially valid) and ``inf`` when ``p_b < p_a`` (no
    crossover between the peaks exists: invalid for any rho_C).
    """
    gap = peak_b_s - peak_a_s
    if gap < 0:
        return math.inf
    return 1.0 - (gap / (fall_a_s + rise_b_s)) ** 2


def fitting_duration(gap_s: float, prev_fall_s: float, phi: float, k: float) -> float:
    """The largest D [s] with ``k * (wR_prev + phi * D) <= gap`` (Eq. 8 in closed form,
    ``k = sqrt(1 - rho_C)``); +-inf for k = 0 (rho_C = 1: any non-negative gap)."""
    if k > 0.0:
        return (gap_s / k - prev_fall_s) / phi
    return math.inf if gap_s >= 0.0 else -math.inf


def pulse(t_s: np.ndarray, peak_s: float, duration_s: float, stroke_phase: float = 0.5) -> np.ndarray:
    """Unit-height asymmetric pulse P(t) (Eq. 4) at times ``t_s`` (any shape); 0 outside."""
    t_s = np.asarray(t_s, dtype=float)
    wl, wr = stroke_phase * duration_s, (1.0 - stroke_phase) * duration_s
    u = t_s - peak_s
    w = np.where(u < 0, wl, wr)
    return np.clip(1.0 - (u / w) ** 2, 0.0, None)


def gauss_sum(t_s: np.ndarray, centres_s: np.ndarray, alphas: np.ndarray, sigma_s: float) -> np.ndarray:
    """sum_k alpha_k exp(-(t - c_k)^2 / 2 sigma^2), shape of ``t_s``.

    The SIW module's blocked sum (kernels truncated at ``siw.KERNEL_SUPPORT_SIGMAS``):
    memory O(len(t) + n_words), whatever the dialogue's length."""
    c = np.asarray(centres_s, dtype=float)
    order = np.argsort(c, kind="stable")
    return raw_sum(np.asarray(t_s, dtype=float), c[order], np.asarray(alphas, dtype=float)[order], float(sigma_s))


def segment_siw(t_s: np.ndarray, words: Sequence[Word], segment: int, sigma_s: float = DEFAULT_SIGMA_S) -> np.ndarray:
    """The segment's own (unnormalized) SIW contribution s_j(t) at ``t_s``."""
    ws = [w for w in words if w.segment == segment]
    return gauss_sum(t_s, np.array([w.centre_s for w in ws]), np.array([w.alpha for w in ws]), sigma_s)


def _half_parabola_gauss(a: np.ndarray, b: np.ndarray, d: np.ndarray, w: np.ndarray, sigma: float) -> np.ndarray:
    """int_a^b (1 - (u - d)^2 / w^2) exp(-u^2 / 2 sigma^2) du, elementwise.

    Uses the truncated Gaussian moments M0, M1, M2 (u measured from the word centre).
    """
    from scipy.special import erf

    s2 = sigma * sigma
    ea = np.exp(-0.5 * a * a / s2)
    eb = np.exp(-0.5 * b * b / s2)
    m0 = sigma * math.sqrt(math.pi / 2.0) * (erf(b / (sigma * math.sqrt(2.0))) - erf(a / (sigma * math.sqrt(2.0))))
    m1 = s2 * (ea - eb)
    m2 = s2 * m0 + s2 * (a * ea - b * eb)
    iw2 = 1.0 / (w * w)
    return (1.0 - d * d * iw2) * m0 + 2.0 * d * iw2 * m1 - iw2 * m2


def overlap_objective(peak_s: np.ndarray, duration_s: float, stroke_phase: float,
                      centres_s: np.ndarray, alphas: np.ndarray, sigma_s: float) -> np.ndarray:
    """Eq. 6 objective int P(t) s_j(t) dt in closed form, for candidate peaks.

    Args:
        peak_s: candidate peak times in [s], shape (G,).
        duration_s: pulse duration D in [s].
        stroke_phase: phi in (0, 1).
        centres_s: word centres t_c of the segment in [s], shape (m,).
        alphas: their weights, shape (m,).
        sigma_s: SIW sigma in [s].

    Returns:
        The objective, shape (G,).
    """
    p = np.asarray(peak_s, dtype=float).reshape(-1, 1)
    c = np.asarray(centres_s, dtype=float).reshape(1, -1)
    wl, wr = stroke_phase * duration_s, (1.0 - stroke_phase) * duration_s
    d = p - c
    left = _half_parabola_gauss(d - wl, d, d, np.full_like(d, wl), sigma_s)
    right = _half_parabola_gauss(d, d + wr, d, np.full_like(d, wr), sigma_s)
    return (left + right) @ np.asarray(alphas, dtype=float)


def overlap_peak(duration_s: float, stroke_phase: float, centres_s: np.ndarray, alphas: np.ndarray,
                 sigma_s: float) -> float:
    """Argmax over the peak of :func:`overlap_objective` (Eq. 6), to well below 1 ms."""
    lo = float(centres_s.min()) - duration_s
    hi = float(centres_s.max()) + duration_s
    grid = np.arange(lo, hi + OVERLAP_COARSE_STEP_S, OVERLAP_COARSE_STEP_S)
    f = overlap_objective(grid, duration_s, stroke_phase, centres_s, alphas, sigma_s)
    best = float(grid[int(np.argmax(f))])
    fine = best + np.arange(-OVERLAP_COARSE_STEP_S, OVERLAP_COARSE_STEP_S + OVERLAP_FINE_STEP_S / 2,
                            OVERLAP_FINE_STEP_S)
    ff = overlap_objective(fine, duration_s, stroke_phase, centres_s, alphas, sigma_s)
    i = int(np.argmax(ff))
    if 0 < i < len(fine) - 1:
        y0, y1, y2 = ff[i - 1], ff[i], ff[i + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0:
            return float(fine[i] + 0.5 * OVERLAP_FINE_STEP_S * (y0 - y2) / den)
    return float(fine[i])


def siw_argmax(centres: np.ndarray, alphas: np.ndarray, sigma: float) -> np.ndarray:
    """Global maximizer of each row's Gaussian sum, vectorized over rows.

    Args:
        centres: word centres in [s], shape (n, m) (padding repeats a real centre).
        alphas: weights, shape (n, m) (0 for padding).
        sigma: Gaussian width in [s].

    Returns:
        shape (n,). Runs a safeguarded Newton / mean-shift ascent from every
        centre at once (in 1-D an equal-width Gaussian mixture has at most m
        modes and every mode is reached from some centre) and keeps the best.
    """
    x = centres.copy()                                  # (n, m) starting points
    s2 = sigma * sigma
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(_ARGMAX_MAX_ITER):
            dd = centres[:, None, :] - x[:, :, None]    # (n, m_start, m_word)
            e = alphas[:, None, :] * np.exp(-0.5 * dd * dd / s2)
            g0 = e.sum(-1)
            g1 = (e * dd).sum(-1)
            g2 = (e * (dd * dd - s2)).sum(-1)
            shift = np.where(g0 > 0, g1 / g0, 0.0)      # mean-shift: monotone ascent
            newton = np.where(g2 < 0, -s2 * g1 / g2, np.inf)
            step = np.where(np.abs(newton) <= 0.5 * sigma, newton, shift)
            x = x + step
            if float(np.abs(step).max(initial=0.0)) < _ARGMAX_TOL_S:
                break
    dd = centres[:, None, :] - x[:, :, None]
    val = (alphas[:, None, :] * np.exp(-0.5 * dd * dd / s2)).sum(-1)
    return x[np.arange(x.shape[0]), np.argmax(val, axis=1)]
