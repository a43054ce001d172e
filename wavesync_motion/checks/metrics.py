"""Evaluation metrics of the paper (Sec. 4.2): PAM, HbS (Eq. 11-13) and jerk (Eq. 14).

* :func:`consensus` -- the trimmed-mean consensus timestamp T*_i of several
  annotators' press times for one gesture event.
* :func:`pam` -- Phase Alignment Metric, |T^_i - T*_i| per event (Eq. 11).
* :func:`hbs` -- event-level Human-based Sync, 1 - min(PAM_i, tau)/tau (Eq. 12),
  clamped per event *before* any averaging; the overall HbS (Eq. 13) is the mean
  of the event scores.
* :func:`scenario_scores`, :func:`scenario_average`, :func:`event_weighted` --
  the rows of the paper's Table 2: per scenario (events, mean and median PAM,
  HbS), the unweighted average over scenarios (the table's last row), and the
  event-weighted (pooled) scores over all events.
* :func:`jerk` -- J(t) = ||d^3 q / dt^3||_2 of a sampled joint trajectory (Eq. 14).
* :func:`energy_prominence` -- the acoustic prominence of a word: the time of the
  short-time energy peak inside it (a proxy reference without annotations).
* :func:`to_final_timeline` -- map times of the original speech onto the final
  timeline after inserted pauses (annotations are made on the spoken audio).

All times are in [s]; the scores are dimensionless.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .._errors import InputError
from ..speech import energy_envelope

__all__ = [
    "DEFAULT_TRIM",
    "HBS_TOLERANCE_S",
    "JERK_STENCIL",
    "JerkSummary",
    "ScenarioScores",
    "consensus",
    "energy_prominence",
    "event_weighted",
    "hbs",
    "jerk",
    "jerk_summary",
    "pam",
    "scenario_average",
    "scenario_scores",
    "to_final_timeline",
]

HBS_TOLERANCE_S = 1.0
"""HbS tolerance tau in [s] (paper Eq. 12, after Giorgolo & Verstraten 2008)."""

DEFAULT_TRIM = 0.1
"""Fraction of the press times cut from *each* end before averaging (10 annotators:
the earliest and the latest press are dropped)."""

JERK_STENCIL = 5
"""Samples per finite-difference stencil of :func:`jerk` (exact for quartics)."""

_SRC = "metrics"


# --------------------------------------------------------------------------- references

def consensus(times: Sequence[float], trim: float = DEFAULT_TRIM) -> float:
    """Trimmed-mean consensus timestamp T*_i in [s] of one event's press times.

    ``k = floor(trim * n)`` times are removed from each end of the sorted list and
    the rest averaged (the convention of ``scipy.stats.trim_mean``).

    Args:
        times: the annotators' press times in [s], shape (n_annotators,), n >= 1.
        trim: fraction cut from each end, in [0, 0.5).

    Raises:
        InputError: empty or non-finite times, or a trim outside [0, 0.5).
    """
    t = np.sort(np.asarray(times, dtype=float).ravel())
    if t.size == 0:
        raise InputError(_SRC, "times", "expected at least one press time, got none")
    if not np.all(np.isfinite(t)):
        raise InputError(_SRC, "times", f"expected finite times, got {t.tolist()}")
    if not (isinstance(trim, (int, float)) and 0.0 <= trim < 0.5):
        raise InputError(_SRC, "trim", f"expected a fraction in [0, 0.5), got {trim!r}")
    k = int(math.floor(trim * t.size))
    return float(np.mean(t[k:t.size - k]))


def to_final_timeline(t_s: np.ndarray | float, original_starts_s: Sequence[float],
                      final_starts_s: Sequence[float]) -> np.ndarray | float:
    """Map times of the original speech onto the final timeline (after pauses).

    A pause inserted before a word shifts that word and everything after it; a
    time t therefore moves by the shift of the last word whose original start is
    <= t (times before the first word do not move).

    Args:
        t_s: times in [s] on the original audio, scalar or any shape.
        original_starts_s: word start times in [s] before the pauses, shape (n_words,),
            non-decreasing.
        final_starts_s: the same words' start times in [s] after the pauses, shape (n_words,).
    """
    o = np.asarray(original_starts_s, dtype=float).ravel()
    f = np.asarray(final_starts_s, dtype=float).ravel()
    if o.shape != f.shape:
        raise InputError(_SRC, "final_starts_s", f"expected shape {o.shape}, got {f.shape}")
    if np.any(np.diff(o) < 0):
        raise InputError(_SRC, "original_starts_s", "word starts must be non-decreasing")
    t = np.asarray(t_s, dtype=float)
    if o.size == 0:
        return t if t.ndim else float(t)
    idx = np.searchsorted(o, t, side="right") - 1
    shift = np.where(idx >= 0, (f - o)[np.clip(idx, 0, None)], 0.0)
    out = t + shift
    return out if out.ndim else float(out)


# --------------------------------------------------------------------------- PAM / HbS

def pam(predicted_s: np.ndarray | float, reference_s: np.ndarray | float) -> np.ndarray:
    """Phase Alignment Metric (Eq. 11): |T^_i - T*_i| in [s], elementwise.

    Args:
        predicted_s: predicted gesture-peak times in [s], shape (n_events,).
        reference_s: reference (consensus) times in [s], same shape.
    """
    p = np.asarray(predicted_s, dtype=float)
    r = np.asarray(reference_s, dtype=float)
    if p.shape != r.shape:
        raise InputError(_SRC, "reference_s", f"expected shape {p.shape}, got {r.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(r))):
        raise InputError(_SRC, "predicted_s", "times must be finite")
    return np.abs(p - r)


def hbs(pam_s: np.ndarray | float, tau_s: float = HBS_TOLERANCE_S) -> np.ndarray:
    """Event-level HbS (Eq. 12): ``1 - min(PAM_i, tau) / tau``, in [0, 1].

    Clamping happens here, per event; average the result for Eq. 13. Hence the
    mean HbS differs from ``1 - mean(PAM)/tau`` whenever an event exceeds tau.

    Args:
        pam_s: PAM values in [s], any shape, >= 0.
        tau_s: tolerance tau in [s], > 0.
    """
    d = np.asarray(pam_s, dtype=float)
    if not (isinstance(tau_s, (int, float)) and math.isfinite(tau_s) and tau_s > 0):
        raise InputError(_SRC, "tau_s", f"expected a positive number of seconds, got {tau_s!r}")
    if np.any(~np.isfinite(d)) or np.any(d < 0):
        raise InputError(_SRC, "pam_s", "expected finite values >= 0")
    return 1.0 - np.minimum(d, tau_s) / tau_s


@dataclass(frozen=True, eq=False)
class ScenarioScores:
    """PAM/HbS of one scenario (one row of Table 2).

    Attributes:
        name: scenario id (e.g. ``"S1"``).
        pam_s: per-event PAM in [s], shape (n_events,).
        hbs_events: per-event HbS, shape (n_events,).
        tau_s: the tolerance used [s].
    """

    name: str
    pam_s: np.ndarray
    hbs_events: np.ndarray
    tau_s: float = HBS_TOLERANCE_S

    @property
    def n_events(self) -> int:
        """Number of gesture events scored."""
        return int(self.pam_s.size)

    @property
    def mean_pam_s(self) -> float:
        """Mean PAM [s] over the events (NaN without events)."""
        return float(np.mean(self.pam_s)) if self.n_events else math.nan

    @property
    def median_pam_s(self) -> float:
        """Median PAM [s] over the events (NaN without events)."""
        return float(np.median(self.pam_s)) if self.n_events else math.nan

    @property
    def hbs(self) -> float:
        """Eq. 13: mean of the event-level (already clamped) HbS."""
        return float(np.mean(self.hbs_events)) if self.n_events else math.nan

    def to_json(self) -> dict:
        """The scores as a JSON-ready dict (PAM in [ms])."""
        return {"scenario": self.name, "events": self.n_events, "mean_pam_ms": 1e3 * self.mean_pam_s,
                "median_pam_ms": 1e3 * self.median_pam_s, "hbs": self.hbs,
                "pam_ms": [1e3 * float(x) for x in self.pam_s]}


def scenario_scores(name: str, predicted_s: npt.ArrayLike, reference_s: npt.ArrayLike,
                    tau_s: float = HBS_TOLERANCE_S) -> ScenarioScores:
    """PAM and HbS of every event of one scenario.

    Args:
        name: scenario id.
        predicted_s: predicted gesture-peak times in [s], shape (n_events,).
        reference_s: reference times in [s] (consensus or a proxy), shape (n_events,).
        tau_s: HbS tolerance in [s].
    """
    d = pam(np.asarray(predicted_s, dtype=float).ravel(), np.asarray(reference_s, dtype=float).ravel())
    return ScenarioScores(name, d, hbs(d, tau_s), float(tau_s))


def scenario_average(scores: Iterable[ScenarioScores]) -> dict:
    """Unweighted average over scenarios (the last row of Table 2).

    Mean PAM, median PAM and HbS are the plain means of the per-scenario values,
    so a one-event scenario counts as much as a four-event one. ``events`` is the
    total number of events. Times in [ms].
    """
    s = [x for x in scores if x.n_events]
    if not s:
        return {"events": 0, "mean_pam_ms": math.nan, "median_pam_ms": math.nan, "hbs": math.nan}
    return {"events": sum(x.n_events for x in s),
            "mean_pam_ms": 1e3 * float(np.mean([x.mean_pam_s for x in s])),
            "median_pam_ms": 1e3 * float(np.mean([x.median_pam_s for x in s])),
            "hbs": float(np.mean([x.hbs for x in s]))}


def event_weighted(scores: Iterable[ScenarioScores]) -> dict:
    """Scores pooled over every event of every scenario (each event counts once).

    The paper's "event-weighted HbS over all 14 gesture events" (0.289 against
    the scenario average 0.307). Mean and median PAM are over the pooled events.
    Times in [ms].
    """
    s = list(scores)
    d = np.concatenate([x.pam_s for x in s]) if s else np.zeros(0)
    h = np.concatenate([x.hbs_events for x in s]) if s else np.zeros(0)
    if d.size == 0:
        return {"events": 0, "mean_pam_ms": math.nan, "median_pam_ms": math.nan, "hbs": math.nan}
    return {"events": int(d.size), "mean_pam_ms": 1e3 * float(d.mean()),
            "median_pam_ms": 1e3 * float(np.median(d)), "hbs": float(h.mean())}


# --------------------------------------------------------------------------- jerk

def _third_derivative_weights(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample i: the indices of its stencil, shape (T, 5), and the weights w
    such that ``sum_k w[i, k] * q[idx[i, k]]`` is d^3q/dt^3 at t[i].

    The stencil is the 5 samples centred on i (shifted inwards at both ends); the
    weights solve the Taylor (Vandermonde) conditions on the actual spacing, so
    the result is exact for polynomials of degree <= 4 on any spacing, and for a
    uniform grid in the interior it is the central difference
    ``(q[i+2] - 2 q[i+1] + 2 q[i-1] - q[i-2]) / (2 h^3)`` (error h^2/4 * q^(5)).
    """
    n = t.size
    m = JERK_STENCIL
    first = np.clip(np.arange(n) - m // 2, 0, n - m)
    idx = first[:, None] + np.arange(m)[None, :]                       # (T, 5)
    h = float(np.median(np.diff(t)))                                   # scale for conditioning
    u = (t[idx] - t[:, None]) / h                                      # (T, 5) offsets in steps
    V = u[:, None, :] ** np.arange(m)[None, :, None]                   # (T, 5 powers, 5 nodes)
    rhs = np.zeros((n, m))
    rhs[:, 3] = math.factorial(3)                                      # d^3/du^3 of u^3 at 0
    w = np.linalg.solve(V, rhs[..., None])[..., 0] / h ** 3            # (T, 5)
    return idx, w


def jerk(t_s: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Joint jerk magnitude J(t) = ||d^3 q(t)/dt^3||_2 (Eq. 14) at every sample.

    The third derivative is a 5-point finite difference on the actual sample
    times (see ``_third_derivative_weights``): consistent with the sample rate,
    exact for polynomials up to degree 4, second-order accurate otherwise; one
    value per sample, the first and last two from one-sided stencils.

    Args:
        t_s: sample times in [s], shape (T,), strictly increasing, T >= 5.
        q: commanded joint angles in [rad], shape (T, n_joints) (or (T,)).

    Returns:
        J in [rad/s^3], shape (T,).
    """
    t = np.asarray(t_s, dtype=float).ravel()
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[:, None]
    if q.ndim != 2 or q.shape[0] != t.size:
        raise InputError(_SRC, "q", f"expected shape ({t.size}, n_joints), got {q.shape}")
    if t.size < JERK_STENCIL:
        raise InputError(_SRC, "t_s", f"need at least {JERK_STENCIL} samples, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise InputError(_SRC, "q", "contains non-finite values")
    if np.any(np.diff(t) <= 0):
        raise InputError(_SRC, "t_s", "sample times must be strictly increasing")
    idx, w = _third_derivative_weights(t)
    d3 = np.einsum("tk,tkj->tj", w, q[idx])                            # (T, n_joints)
    return np.linalg.norm(d3, axis=1)


@dataclass(frozen=True)
class JerkSummary:
    """RMS (time-weighted, trapezoid) and peak of J(t) in [rad/s^3]."""

    rms: float
    peak: float
    peak_time_s: float


def jerk_summary(t_s: np.ndarray, q: np.ndarray) -> JerkSummary:
    """RMS and peak of :func:`jerk` over the whole trajectory."""
    t = np.asarray(t_s, dtype=float).ravel()
    J = jerk(t, q)
    j2 = J * J
    rms = math.sqrt(float(np.sum(0.5 * (j2[1:] + j2[:-1]) * np.diff(t))) / float(t[-1] - t[0]))
    i = int(np.argmax(J))
    return JerkSummary(rms=rms, peak=float(J[i]), peak_time_s=float(t[i]))


# --------------------------------------------------------------------------- acoustics

def energy_prominence(audio: np.ndarray, sample_rate: int, start_s: float, end_s: float) -> float:
    """Acoustic prominence of a word: the time in [s] of the short-time energy
    peak inside ``[start_s, end_s]``.

    Uses the speech module's RMS envelope (25 ms windows every 5 ms,
    :func:`~.energy.energy_envelope`); falls back to the span's centre when no
    frame lies inside (a span shorter than the hop).

    Args:
        audio: waveform, shape (n_samples,), any numeric dtype.
        sample_rate: [Hz].
        start_s, end_s: the word (or phrase) span in [s], ``start_s <= end_s``.
    """
    if not (math.isfinite(start_s) and math.isfinite(end_s) and start_s <= end_s):
        raise InputError(_SRC, "start_s/end_s", f"expected start <= end, got [{start_s}, {end_s}]")
    if not (isinstance(sample_rate, (int, np.integer)) and sample_rate > 0):
        raise InputError(_SRC, "sample_rate", f"expected a positive integer, got {sample_rate!r}")
    t, rms = energy_envelope(audio, int(sample_rate))
    lo, hi = np.searchsorted(t, [start_s, end_s], side="left")
    if hi <= lo:
        return 0.5 * (start_s + end_s)
    return float(t[lo + int(np.argmax(rms[lo:hi]))])
