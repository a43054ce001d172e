"""Semantic Importance Wave (paper Eq. 2-3).

s(t) = sum_k alpha_k exp(-(t - t_c,k)^2 / (2 sigma^2)), with t_c,k = (start_k + end_k) / 2,
normalized to [0, 1] by its maximum over all t. Each gesture j aligns with its own
segment's contribution s_j(t) (the same sum over the words of segment j only, with
the same normalization, so sum_j s_j = s and 0 <= s_j <= s <= 1).

The maximum and the peaks are found on the continuous function, not on a sampled
grid: Gaussian mean-shift from every word centre climbs to the local maxima
(modes), so normalization does not depend on how ``t`` is sampled.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .._errors import InputError

__all__ = ["DEFAULT_SIGMA_S", "Peak", "SIW", "peaks", "raw_sum", "segment_contribution", "siw", "wave_scale",
           "word_centers"]

#: Default Gaussian width sigma [s]. Two equal Gaussians a distance d apart form two
#: separate peaks only if d > 2 sigma; English at 150-200 words/min has word centres
#: ~0.3-0.4 s apart (>= 0.2 s even when fast), so sigma = 0.1 s keeps each word its
#: own peak, while the full width at half maximum (2.355 sigma = 0.24 s, about a
#: stressed syllable) keeps the wave smooth enough for the overlap integral (Eq. 6).
DEFAULT_SIGMA_S = 0.1
#: Kernels are evaluated within this many sigma of their centre; beyond it a kernel
#: is below exp(-18) = 1.5e-8 of its weight and is skipped (exactness vs. speed).
KERNEL_SUPPORT_SIGMAS = 6.0
_MEANSHIFT_ITERS = 200
_MEANSHIFT_TOL_S = 1e-7
_MODE_MERGE_S = 1e-4
_BLOCK = 4096


@dataclass(frozen=True)
class Peak:
    """A local maximum of a wave.

    Attributes:
        time_s: where [s].
        value: the wave's value there (normalized like the wave).
        word_index: index of the word centre nearest to the peak.
    """

    time_s: float
    value: float
    word_index: int


def _arrays(centers, weights, sigma) -> tuple[np.ndarray, np.ndarray, float]:
    c = np.asarray(centers, dtype=float).ravel()
    w = np.asarray(weights, dtype=float).ravel()
    if c.shape != w.shape:
        raise InputError("siw", "weights", f"expected shape {c.shape} like the centres, got {w.shape}")
    if not np.all(np.isfinite(c)) or not np.all(np.isfinite(w)):
        raise InputError("siw", "centers", "centres and weights must be finite")
    if np.any(w < 0):
        raise InputError("siw", "weights", f"weights must be >= 0, got min {w.min()}")
    if not (np.isfinite(sigma) and sigma > 0):
        raise InputError("siw", "sigma", f"sigma must be > 0 s, got {sigma!r}")
    order = np.argsort(c, kind="stable")
    return c[order], w[order], float(sigma)


def raw_sum(t: np.ndarray, c: np.ndarray, w: np.ndarray, sigma: float) -> np.ndarray:
    """Unnormalized sum at times ``t`` (any shape); ``c`` sorted. Kernels truncated
    at :data:`KERNEL_SUPPORT_SIGMAS`."""
    t = np.asarray(t, dtype=float)
    flat = t.ravel()
    out = np.zeros(flat.shape)
    if len(c) == 0:
        return out.reshape(t.shape)
    reach = KERNEL_SUPPORT_SIGMAS * sigma
    order = np.argsort(flat, kind="stable")
    ts = flat[order]
    res = np.zeros_like(ts)
    for b in range(0, len(ts), _BLOCK):
        blk = ts[b:b + _BLOCK]
        lo, hi = np.searchsorted(c, [blk[0] - reach, blk[-1] + reach])
        if hi > lo:
            d = (blk[:, None] - c[None, lo:hi]) / sigma
            res[b:b + _BLOCK] = np.exp(-0.5 * d * d) @ w[lo:hi]
    out[order] = res
    return out.reshape(t.shape)


def _modes(c: np.ndarray, w: np.ndarray, sigma: float) -> np.ndarray:
    """Local maxima of the Gaussian sum by mean-shift from every centre; sorted, merged."""
    keep = w > 0
    c, w = c[keep], w[keep]
    if len(c) == 0:
        return np.zeros(0)
    x = c.copy()
    reach = KERNEL_SUPPORT_SIGMAS * sigma
    active = np.ones(len(x), dtype=bool)
    for _ in range(_MEANSHIFT_ITERS):
        xa = x[active]
        lo = np.searchsorted(c, xa - reach)
        hi = np.searchsorted(c, xa + reach)
        width = int((hi - lo).max())
        idx = lo[:, None] + np.arange(width)[None, :]
        valid = idx < hi[:, None]
        idx = np.minimum(idx, len(c) - 1)
        d = (xa[:, None] - c[idx]) / sigma
        k = np.where(valid, w[idx] * np.exp(-0.5 * d * d), 0.0)
        new = (k * c[idx]).sum(axis=1) / k.sum(axis=1)
        moved = np.abs(new - xa)
        x[active] = new
        still = moved > _MEANSHIFT_TOL_S
        active[np.flatnonzero(active)[~still]] = False
        if not active.any():
            break
    x = np.sort(x)
    merged = [x[0]]
    for v in x[1:]:
        if v - merged[-1] > _MODE_MERGE_S:
            merged.append(v)
    return np.array(merged)


def word_centers(starts_s: npt.ArrayLike, ends_s: npt.ArrayLike) -> np.ndarray:
    """Temporal centres t_c = (start + end) / 2 (Eq. 2) [s], shape (n_words,)."""
    s, e = np.asarray(starts_s, dtype=float), np.asarray(ends_s, dtype=float)
    if s.shape != e.shape:
        raise InputError("siw", "ends", f"expected shape {s.shape} like the starts, got {e.shape}")
    return 0.5 * (s + e)


def wave_scale(centers: npt.ArrayLike, weights: npt.ArrayLike, sigma: float = DEFAULT_SIGMA_S) -> float:
    """Maximum over all t of the unnormalized sum (the normalization constant); 0 if all weights are 0."""
    c, w, sigma = _arrays(centers, weights, sigma)
    m = _modes(c, w, sigma)
    return float(raw_sum(m, c, w, sigma).max()) if len(m) else 0.0


def siw(t: np.ndarray, centers: npt.ArrayLike, weights: npt.ArrayLike, sigma: float = DEFAULT_SIGMA_S,
        scale: float | None = None) -> np.ndarray:
    """The normalized Semantic Importance Wave (Eq. 3).

    Args:
        t: times [s], any shape.
        centers: word centres t_c [s], shape (n_words,).
        weights: importance alpha >= 0, shape (n_words,).
        sigma: Gaussian width [s].
        scale: normalization constant; default :func:`wave_scale` (max over all t).

    Returns:
        s(t) in [0, 1], same shape as ``t`` (all zeros if every weight is 0).
    """
    c, w, sigma = _arrays(centers, weights, sigma)
    scale = wave_scale(c, w, sigma) if scale is None else float(scale)
    raw = raw_sum(np.asarray(t, dtype=float), c, w, sigma)
    return raw / scale if scale > 0 else raw


def segment_contribution(t: np.ndarray, centers: npt.ArrayLike, weights: npt.ArrayLike,
                         segment_of_word: npt.ArrayLike, segment: int, sigma: float = DEFAULT_SIGMA_S,
                         scale: float | None = None) -> np.ndarray:
    """s_j(t): the words of segment ``segment`` only, normalized like the full wave
    (so sum_j s_j(t) = s(t)); what gesture j aligns to.

    Args:
        t: times [s], any shape.
        centers, weights: of all words, shape (n_words,).
        segment_of_word: segment index of every word, shape (n_words,).
        segment: j.
        sigma: [s].
        scale: default the full wave's :func:`wave_scale`.
    """
    c = np.asarray(centers, dtype=float).ravel()
    seg = np.asarray(segment_of_word).ravel()
    if seg.shape != c.shape:
        raise InputError("siw", "segment_of_word", f"expected shape {c.shape}, got {seg.shape}")
    if scale is None:
        scale = wave_scale(c, weights, sigma)
    mask = seg == segment
    return siw(t, c[mask], np.asarray(weights, dtype=float).ravel()[mask], sigma, scale=scale)


def peaks(centers: npt.ArrayLike, weights: npt.ArrayLike, sigma: float = DEFAULT_SIGMA_S,
          scale: float | None = None) -> tuple[Peak, ...]:
    """All local maxima of the wave, in time order, values normalized by ``scale``
    (default the wave's own maximum, so the highest peak has value 1)."""
    c0 = np.asarray(centers, dtype=float).ravel()
    c, w, sigma = _arrays(centers, weights, sigma)
    m = _modes(c, w, sigma)
    if len(m) == 0:
        return ()
    vals = raw_sum(m, c, w, sigma)
    if scale is None:
        scale = float(vals.max())
    vals = vals / scale if scale > 0 else vals
    nearest = [int(np.argmin(np.abs(c0 - x))) for x in m]
    return tuple(Peak(float(x), float(v), k) for x, v, k in zip(m, vals, nearest))


@dataclass(frozen=True)
class SIW:
    """The wave of one utterance, ready to evaluate.

    Attributes:
        centers_s: word centres [s], shape (n_words,).
        weights: alpha, shape (n_words,).
        segment_of_word: segment of every word, shape (n_words,).
        sigma_s: Gaussian width [s].
        scale: normalization constant (max of the raw sum).
    """

    centers_s: np.ndarray
    weights: np.ndarray
    segment_of_word: np.ndarray
    sigma_s: float
    scale: float

    @classmethod
    def build(cls, centers_s, weights, segment_of_word=None, sigma_s: float = DEFAULT_SIGMA_S) -> SIW:
        """Validate, copy (read-only) and compute the normalization."""
        c = np.array(centers_s, dtype=float).ravel()
        w = np.array(weights, dtype=float).ravel()
        seg = np.zeros(len(c), dtype=int) if segment_of_word is None else np.array(segment_of_word, dtype=int).ravel()
        if seg.shape != c.shape:
            raise InputError("siw", "segment_of_word", f"expected shape {c.shape}, got {seg.shape}")
        scale = wave_scale(c, w, sigma_s)
        for a in (c, w, seg):
            a.flags.writeable = False
        return cls(c, w, seg, float(sigma_s), scale)

    @classmethod
    def from_script(cls, script, timings, sigma_s: float = DEFAULT_SIGMA_S) -> SIW:
        """From a :class:`~wavesync_motion.scripting.script.Script` and timings with one entry per script word."""
        if len(timings.words) != len(script.words):
            raise InputError("timings", "words", f"expected {len(script.words)} timed words (one per script word), "
                                                 f"got {len(timings.words)}; align() them first")
        return cls.build(timings.centers, script.weights, script.segment_of_word, sigma_s)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """s(t) in [0, 1], same shape as ``t`` [s]."""
        return siw(t, self.centers_s, self.weights, self.sigma_s, scale=self.scale)

    def segment(self, j: int, t: np.ndarray) -> np.ndarray:
        """s_j(t), same shape as ``t``."""
        return segment_contribution(t, self.centers_s, self.weights, self.segment_of_word, j, self.sigma_s,
                                    scale=self.scale)

    def peaks(self) -> tuple[Peak, ...]:
        """Local maxima of s(t)."""
        return peaks(self.centers_s, self.weights, self.sigma_s, scale=self.scale)

    def segment_peak(self, j: int) -> Peak | None:
        """Highest local maximum of s_j(t) (``word_index`` global), or None if segment j has no weight."""
        mask = self.segment_of_word == j
        idx = np.flatnonzero(mask)
        ps = peaks(self.centers_s[mask], self.weights[mask], self.sigma_s, scale=self.scale)
        if not ps:
            return None
        best = max(ps, key=lambda p: p.value)
        return Peak(best.time_s, best.value, int(idx[best.word_index]))
