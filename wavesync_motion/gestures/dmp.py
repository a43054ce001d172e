"""Vectorized discrete Dynamic Movement Primitives (the paper's Eq. 5).

One Ijspeert-style discrete DMP per joint, all joints at once::

    tau^2 * xdd = alpha_y * (beta_y * (g - x) - tau * xd) + f(z)
    z(s) = exp(-alpha_z * s),   f(z) = z * sum_i psi_i(z) w_i / sum_i psi_i(z)

Conventions (see ``docs/dmp.md`` for the reasons):

* **Phase** in this API means *normalized time* ``s = t / D`` in ``[0, 1]``, where
  ``D`` is the rollout duration in [s]; ``z`` is the canonical variable.
  ``D = tau * duration_s``: ``tau`` is a dimensionless time scale (``tau = 1``
  replays at the demonstrated speed, ``tau = 2`` takes twice as long). In Eq. 5
  terms the DMP's own ``tau`` is ``D``.
* The transformation system is critically damped, ``beta_y = alpha_y / 4``, so it
  has the closed-form impulse response ``s * exp(-alpha_y s / 2)``. The response
  of the system to each basis function is computed once per hyper-parameter set,
  on a fixed grid in ``s`` (a convolution, no loop over time steps), and cached.
  A rollout is then a quintic Hermite interpolation of those responses at the
  requested phases and a matrix product with the weights (:mod:`.dmp_basis`);
  ``tau`` only maps time to phase, so the rollout at ``tau`` *is* the nominal rollout at
  ``t / tau`` (to rounding), and velocities / accelerations scale by
  ``1 / tau`` and ``1 / tau^2``.
* :meth:`DMP.fit` solves for the weights by ridge least squares of the rollout on
  the demonstration (default; Jacobi-scaled, so the solve is well-conditioned), or
  by Ijspeert's locally weighted regression of the forcing target (``method="lwr"``,
  which needs ~3x the bases for 1 % error); the regressions are :mod:`.dmp_fit`.
* The path is affine in the forcing weights, so style operations
  (:class:`~.modulation.Modulation`: amplitude, weight noise) are exact and the
  largest amplitude within position limits has a closed form (:func:`max_amplitude`).

Angles are in [rad] (or whatever unit the demonstration uses), times in [s].
"""
from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._errors import InfeasibleGesture, InputError
from .dmp_basis import baseline, phase_basis, readonly
from .dmp_fit import (
    MIN_RANGE_OF_MOTION,
    check_fit_args,
    lstsq_design,
    lwr_weights,
    phase_and_start_velocity,
    ridge_solve,
    smoothest_ridge,
)
from .modulation import ANTICIPATION_HALF_WIDTH, Modulation, anticipation_bump, offset_ramp

__all__ = [
    "DMP",
    "ReproductionReport",
    "Rollout",
    "max_amplitude",
]

logger = logging.getLogger(__name__)

#: Gain of the transformation system (Ijspeert et al. 2013; movement_primitives' default).
DEFAULT_ALPHA_Y = 25.0
#: Canonical variable reached at the end of the nominal duration; alpha_z = -ln(this).
DEFAULT_FINAL_Z = 0.01
#: Number of Gaussian basis functions per joint; phase-normalized, so independent of
#: the clip duration. 40 reproduces 1.2-3 s gestures within 1 % of each joint's range
#: (see docs/dmp.md and tests/test_dmp.py).
DEFAULT_N_BASIS = 40
#: Tikhonov factor of the least-squares fit, on the column-normalized design (each
#: basis response scaled to unit norm over the demonstration frames). It bounds the
#: condition number of the normal matrix by ``1 + n_basis / ridge`` (1.6e7 at 160
#: bases), so rounding differences between BLAS kernels (~1e-16) move the rollout by
#: ~1e-12 rad instead of the ~1e-8 of an unscaled 1e-8 ridge (docs/determinism.md).
DEFAULT_RIDGE = 1e-5
#: Bases per joint of :meth:`DMP.fit_smoothest` (the ridge, not the count, sets the
#: smoothness; 200 reproduce every committed clip within 1 %, docs/dmp.md).
SMOOTH_FIT_N_BASIS = 200
#: Ridge range searched by :meth:`DMP.fit_smoothest`: the lowest bounds the condition
#: number by 1 + 200 / 1e-6 = 2e8; above 10 the fit is the unforced spring.
SMOOTH_FIT_RIDGE_RANGE = (1e-6, 10.0)
#: Activation of a basis function at its neighbour's centre (sets the widths).
DEFAULT_OVERLAP = 0.7
#: Margin [rad] kept from the position limits by :func:`max_amplitude`; covers the
#: (sub-micro-radian) difference between grid nodes and rollout samples.
LIMIT_MARGIN = 1e-6
#: Tolerance of the phase range check: times up to this fraction of D past the end
#: are clipped onto it (floating-point slack of ``np.arange``-style grids).
PHASE_SLACK = 1e-9
#: Default sample rate [Hz] of :meth:`DMP.rollout` (the composer's control rate).
DEFAULT_RATE_HZ = 100.0
#: Serialization format tag of :meth:`DMP.to_dict`.
FORMAT = "wavesync-dmp/1"

_SOURCE = "dmp"


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class Rollout:
    """A sampled DMP trajectory.

    Attributes:
        t_s: sample times in [s] from the gesture start, shape (n_steps,).
        q: positions, shape (n_steps, n_dims).
        qd: velocities in [unit/s], shape (n_steps, n_dims), or None if not requested.
        qdd: accelerations in [unit/s^2], shape (n_steps, n_dims), or None.
        tau: time scale used (dimensionless); ``duration_s = tau * dmp.duration_s``.
        duration_s: rollout duration D in [s].
    """

    t_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray | None
    qdd: np.ndarray | None
    tau: float
    duration_s: float


@dataclass(frozen=True, eq=False)
class ReproductionReport:
    """How well a DMP reproduces its demonstration (RMS over frames, per joint).

    Attributes:
        rms: RMS position error per joint, shape (n_dims,), in the demo's unit.
        range_of_motion: max - min of the demonstration per joint, shape (n_dims,).
        relative: ``rms / max(range_of_motion, MIN_RANGE_OF_MOTION)``,
            shape (n_dims,).
        max_relative: the worst joint's relative error.
    """

    rms: np.ndarray
    range_of_motion: np.ndarray
    relative: np.ndarray
    max_relative: float


def _limits(lower: Any, upper: Any, n_dims: int) -> tuple[np.ndarray, np.ndarray]:
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    for name, a in (("lower", lower), ("upper", upper)):
        if a.shape != (n_dims,):
            raise InputError(_SOURCE, name, f"expected shape ({n_dims},), got {a.shape}")
    if np.any(lower > upper):
        raise InputError(_SOURCE, "lower", f"lower > upper for joints {np.nonzero(lower > upper)[0].tolist()}")
    return lower, upper


# --------------------------------------------------------------------------- DMP


class DMP:
    """A fitted discrete DMP over ``n_dims`` joints (immutable; arrays read-only).

    Build one with :meth:`fit` (from a demonstration) or :meth:`from_dict`.

    Attributes:
        weights: forcing weights, shape (n_dims, n_basis).
        start: start position x0, shape (n_dims,).
        start_velocity: start velocity in [unit/s] at the nominal speed, shape (n_dims,).
        goal: goal g, shape (n_dims,).
        duration_s: nominal duration T in [s] (the demonstration's).
        alpha_y: transformation-system gain (beta_y = alpha_y / 4).
        alpha_z: canonical-system gain, in normalized time.
        overlap: basis overlap at neighbouring centres.
    """

    def __init__(self, weights: np.ndarray, start: np.ndarray, goal: np.ndarray, duration_s: float,
                 start_velocity: np.ndarray | None = None, *, alpha_y: float = DEFAULT_ALPHA_Y,
                 alpha_z: float = -math.log(DEFAULT_FINAL_Z), overlap: float = DEFAULT_OVERLAP):
        weights = np.asarray(weights, dtype=float)
        if weights.ndim != 2 or weights.shape[1] < 2:
            raise InputError(_SOURCE, "weights", f"expected shape (n_dims, n_basis>=2), got {weights.shape}")
        n = weights.shape[0]
        start = np.asarray(start, dtype=float)
        goal = np.asarray(goal, dtype=float)
        sv = np.zeros(n) if start_velocity is None else np.asarray(start_velocity, dtype=float)
        for name, a in (("start", start), ("goal", goal), ("start_velocity", sv)):
            if a.shape != (n,):
                raise InputError(_SOURCE, name, f"expected shape ({n},), got {a.shape}")
        for name, a in (("weights", weights), ("start", start), ("goal", goal), ("start_velocity", sv)):
            if not np.all(np.isfinite(a)):
                raise InputError(_SOURCE, name, "contains non-finite values")
        if not (np.isfinite(duration_s) and duration_s > 0):
            raise InputError(_SOURCE, "duration_s", f"expected > 0, got {duration_s!r}")
        for name, v in (("alpha_y", alpha_y), ("alpha_z", alpha_z)):
            if not (np.isfinite(v) and v > 0):
                raise InputError(_SOURCE, name, f"expected > 0, got {v!r}")
        if not 0.0 < overlap < 1.0:
            raise InputError(_SOURCE, "overlap", f"expected in (0, 1), got {overlap!r}")
        self.weights = readonly(weights)
        self.start = readonly(start)
        self.goal = readonly(goal)
        self.start_velocity = readonly(sv)
        self.duration_s = float(duration_s)
        self.alpha_y = float(alpha_y)
        self.alpha_z = float(alpha_z)
        self.overlap = float(overlap)
        self._basis = phase_basis(weights.shape[1], self.alpha_y, self.alpha_z, self.overlap)

    # ----------------------------------------------------------------- properties

    @property
    def n_dims(self) -> int:
        """Number of joints."""
        return self.weights.shape[0]

    @property
    def n_basis(self) -> int:
        """Number of basis functions per joint."""
        return self.weights.shape[1]

    @property
    def beta_y(self) -> float:
        """Spring gain, alpha_y / 4 (critical damping)."""
        return self.alpha_y / 4.0

    def __repr__(self) -> str:
        return (f"DMP(n_dims={self.n_dims}, n_basis={self.n_basis}, duration_s={self.duration_s:.4g}, "
                f"alpha_y={self.alpha_y:.4g}, alpha_z={self.alpha_z:.4g})")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DMP):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    # ----------------------------------------------------------------- fitting

    @classmethod
    def fit(cls, Y: np.ndarray, dt_s: float, *, n_basis: int = DEFAULT_N_BASIS,
            method: str = "lstsq", alpha_y: float = DEFAULT_ALPHA_Y, final_z: float = DEFAULT_FINAL_Z,
            overlap: float = DEFAULT_OVERLAP, ridge: float = DEFAULT_RIDGE, source: str = _SOURCE) -> DMP:
        """Fit a DMP to a demonstration; vectorized over frames, joints and bases.

        Start ``x0 = Y[0]``, goal ``g = Y[-1]``, start velocity from a second-order
        finite difference. The forcing weights come from one of two regressions:

        * ``"lstsq"`` (default): ridge least squares of the *rollout* on the demo
          positions. The rollout is affine in the weights (``x = x_b + R W^T``), so this
          is one linear solve for all joints; no numerical second derivatives.
        * ``"lwr"``: Ijspeert's locally weighted regression of the forcing target
          ``f = x'' - alpha (beta (g - x) - x')`` (one weighted mean per basis,
          unnormalized Gaussian weights); needs about 3x more bases for the same
          reproduction error (docs/dmp.md).

        Args:
            Y: demonstrated positions, shape (n_steps, n_dims), n_steps >= 4,
                sampled uniformly every ``dt_s``.
            dt_s: sample period in [s].
            n_basis: Gaussian basis functions per joint (>= 2).
            method: ``"lstsq"`` or ``"lwr"``.
            alpha_y: transformation-system gain (beta_y = alpha_y / 4).
            final_z: canonical variable at the end of the demonstration, in (0, 1).
            overlap: basis activation at the neighbouring centre, in (0, 1).
            ridge: ``"lstsq"`` Tikhonov factor on the column-normalized design
                (dimensionless, > 0; it keeps the solve well-conditioned).
            source: name used in error messages (e.g. the clip's file).
        """
        Y = check_fit_args(Y, dt_s, n_basis, final_z, overlap, source)
        if not (np.isfinite(ridge) and ridge > 0):
            raise InputError(source, "ridge", f"expected > 0, got {ridge!r}")
        if method not in ("lstsq", "lwr"):
            raise InputError(source, "method", f"expected 'lstsq' or 'lwr', got {method!r}")
        n_steps = Y.shape[0]
        T = (n_steps - 1) * dt_s
        alpha_z = -math.log(final_z)
        x0, g = Y[0], Y[-1]
        _, v0 = phase_and_start_velocity(Y)
        basis = phase_basis(int(n_basis), float(alpha_y), alpha_z, float(overlap))
        if method == "lstsq":
            A, target = lstsq_design(Y, basis, alpha_y)
            W = ridge_solve(A, target, ridge).T
        else:
            W = lwr_weights(Y, basis, alpha_y, alpha_z)
        return cls(W, x0, g, T, v0 / T, alpha_y=alpha_y, alpha_z=alpha_z, overlap=overlap)

    @classmethod
    def fit_smoothest(cls, Y: np.ndarray, dt_s: float, max_relative_rms: float, *,
                      n_basis: int = SMOOTH_FIT_N_BASIS, ridge_range: tuple[float, float] = SMOOTH_FIT_RIDGE_RANGE,
                      alpha_y: float = DEFAULT_ALPHA_Y, final_z: float = DEFAULT_FINAL_Z,
                      overlap: float = DEFAULT_OVERLAP, source: str = _SOURCE) -> tuple[DMP, float]:
        """The smoothest least-squares DMP that reproduces ``Y`` within a tolerance.

        Fits with ``n_basis`` bases and the *largest* ridge in ``ridge_range`` whose
        worst joint RMS error is at most ``max_relative_rms`` of that joint's range
        of motion. Each joint's residual grows monotonically with the ridge, so the
        worst one does too and the ridge is the root of one monotone function
        (Brent's method in log ridge, on an eigendecomposition of the scaled normal
        matrix). The result depends continuously on ``Y``: unlike picking a basis
        count from a ladder by a threshold test, a rounding difference cannot flip it
        to another discrete choice (docs/determinism.md). The ridge also sets the
        smoothness: the rollout is as smooth as the tolerance allows.

        Args:
            Y: demonstrated positions, shape (n_steps, n_dims), n_steps >= 4.
            dt_s: sample period in [s].
            max_relative_rms: tolerance on RMS error / range of motion (dimensionless, > 0).
            n_basis: bases per joint.
            ridge_range: ``(lowest, highest)`` ridge tried (dimensionless, > 0). The
                lowest bounds the condition number (``1 + n_basis / lowest``); when
                even it misses the tolerance, it is used and the caller sees the error.

        Returns:
            ``(dmp, ridge)``.
        """
        if not (np.isfinite(max_relative_rms) and max_relative_rms > 0):
            raise InputError(source, "max_relative_rms", f"expected > 0, got {max_relative_rms!r}")
        lo, hi = (float(r) for r in ridge_range)
        if not (0 < lo < hi and np.isfinite(hi)):
            raise InputError(source, "ridge_range", f"expected 0 < lowest < highest, got {ridge_range!r}")
        Y = check_fit_args(Y, dt_s, n_basis, final_z, overlap, source)
        basis = phase_basis(int(n_basis), float(alpha_y), -math.log(final_z), float(overlap))
        ridge = smoothest_ridge(Y, basis, alpha_y, max_relative_rms, lo, hi)
        return cls.fit(Y, dt_s, n_basis=n_basis, alpha_y=alpha_y, final_z=final_z, overlap=overlap, ridge=ridge,
                       source=source), ridge

    def reproduction_error(self, Y: np.ndarray, dt_s: float) -> ReproductionReport:
        """RMS error of the nominal rollout against a demonstration.

        Args:
            Y: positions, shape (n_steps, n_dims), sampled every ``dt_s`` [s] from t = 0.
            dt_s: sample period in [s].
        """
        Y = np.asarray(Y, dtype=float)
        if Y.ndim != 2 or Y.shape[1] != self.n_dims:
            raise InputError(_SOURCE, "Y", f"expected shape (n_steps, {self.n_dims}), got {Y.shape}")
        t = np.arange(Y.shape[0]) * dt_s
        q = self.rollout(t, derivatives=False).q
        rms = np.sqrt(np.mean((q - Y) ** 2, axis=0))
        rom = Y.max(axis=0) - Y.min(axis=0)
        rel = rms / np.maximum(rom, MIN_RANGE_OF_MOTION)
        return ReproductionReport(rms, rom, rel, float(rel.max()))

    # ----------------------------------------------------------------- phase / time

    def rollout_duration(self, tau: float = 1.0) -> float:
        """Duration D = tau * duration_s in [s]."""
        return float(tau) * self.duration_s

    def tau_for_duration(self, duration_s: float) -> float:
        """Time scale that makes the rollout last ``duration_s`` [s]: ``duration_s / T``."""
        if not (np.isfinite(duration_s) and duration_s > 0):
            raise InputError(_SOURCE, "duration_s", f"expected > 0, got {duration_s!r}")
        return float(duration_s) / self.duration_s

    def time_of_phase(self, phase: float | np.ndarray, tau: float = 1.0) -> float | np.ndarray:
        """Time in [s] from the gesture start at normalized phase ``phase`` (s in [0, 1]).

        Use it to find the stroke instant of a rollout: ``time_of_phase(phi, tau)``.
        """
        out = np.asarray(phase, dtype=float) * self.rollout_duration(tau)
        return float(out) if out.ndim == 0 else out

    def phase_of_time(self, t_s: float | np.ndarray, tau: float = 1.0) -> float | np.ndarray:
        """Normalized phase s = t / D of time ``t_s`` [s] (not clipped)."""
        out = np.asarray(t_s, dtype=float) / self.rollout_duration(tau)
        return float(out) if out.ndim == 0 else out

    def canonical(self, phase: float | np.ndarray) -> float | np.ndarray:
        """Canonical variable z = exp(-alpha_z * phase)."""
        return np.exp(-self.alpha_z * np.asarray(phase, dtype=float))

    # ----------------------------------------------------------------- style helpers

    def weight_noise(self, perturbation: float, rng: np.random.Generator) -> np.ndarray:
        """Seeded Gaussian perturbation of the forcing weights.

        ``noise[j, i] = perturbation * rms_i(weights[j]) * N(0, 1) * sin^2(pi c_i)``:
        the standard deviation is relative to each joint's RMS weight (joints that do
        not move stay still) and tapered to zero for the first and last basis (c_i =
        basis centre in normalized time), so the start is untouched and the end barely.

        Args:
            perturbation: relative standard deviation (dimensionless, >= 0).
            rng: the caller's seeded generator (drawn from once, shape (n_dims, n_basis)).

        Returns:
            array, shape (n_dims, n_basis), to pass as ``Modulation.weight_noise``.
        """
        if not (np.isfinite(perturbation) and perturbation >= 0):
            raise InputError(_SOURCE, "perturbation", f"expected >= 0, got {perturbation!r}")
        eps = rng.standard_normal((self.n_dims, self.n_basis))
        scale = perturbation * np.sqrt(np.mean(self.weights ** 2, axis=1, keepdims=True))
        taper = np.sin(np.pi * self._basis.centers_s) ** 2
        return eps * scale * taper

    # ----------------------------------------------------------------- evaluation

    def _check_modulation(self, mod: Modulation) -> None:
        if mod.direction is not None and mod.direction.shape != (self.n_dims,):
            raise InputError(_SOURCE, "direction", f"expected shape ({self.n_dims},), got {mod.direction.shape}")
        if mod.weight_noise is not None and mod.weight_noise.shape != self.weights.shape:
            raise InputError(_SOURCE, "weight_noise",
                             f"expected shape {self.weights.shape}, got {mod.weight_noise.shape}")

    def _baseline(self, s: np.ndarray, order: int = 2) -> list[np.ndarray | None]:
        """Unforced response (x0, v0 -> g): [x, x', x''] (d/ds), shapes (len(s), n_dims)."""
        return baseline(self.start, self.start_velocity * self.duration_s, self.goal, self.alpha_y, s, order)

    def _forcing(self, s: np.ndarray, W: np.ndarray, derivatives: bool) -> list[np.ndarray | None]:
        """Forcing response [x, x', x''] (d/ds) for weights W, shapes (len(s), n_dims)."""
        order = 2 if derivatives else 0
        B = self._basis.evaluate(s, order) @ W.T  # (T, order+1, n_dims)
        return [B[:, r] for r in range(order + 1)] + [None] * (2 - order)

    def _parts(self, s: np.ndarray, mod: Modulation, derivatives: bool):
        """The path as P + a * Q (affine in the amplitude a), each with derivatives.

        Returns ``(P, Q)`` where each is a list [value, d/ds, d2/ds2] (None entries when
        derivatives are not requested), shapes (len(s), n_dims).
        """
        W = self.weights if mod.weight_noise is None else self.weights + mod.weight_noise
        P = self._baseline(s, 2 if derivatives else 0)
        Q = list(self._forcing(s, W, derivatives))
        if mod.anticipation > 0.0:
            phi = mod.stroke_phase
            w = min(ANTICIPATION_HALF_WIDTH, phi / 2.0)
            ends = np.array([phi - w, phi])
            Pb = self._baseline(ends, 0)[0]
            Qb = self._forcing(ends, W, False)[0]
            if Pb is None or Qb is None:  # order 0 always returns the value itself
                raise RuntimeError("the DMP baseline or forcing response has no value term")
            dP = -mod.anticipation * (Pb[1] - Pb[0])
            dQ = -mod.anticipation * (Qb[1] - Qb[0])
            bump = anticipation_bump(s, phi - w, w)
            for k in range(3):
                if P[k] is not None and Q[k] is not None:
                    P[k] = P[k] + bump[k][:, None] * dP
                    Q[k] = Q[k] + bump[k][:, None] * dQ
        if mod.offset != 0.0:
            direction = mod.direction
            if direction is None:  # Modulation already enforces this
                raise InputError(_SOURCE, "direction", "a spatial offset needs a posture direction")
            ramp = offset_ramp(s)
            for k in range(3):
                if P[k] is not None and Q[k] is not None:
                    P[k] = P[k] + (mod.offset * ramp[k])[:, None] * direction
        return P, Q

    def rollout(self, t_s: np.ndarray | None = None, *, tau: float = 1.0, rate_hz: float | None = None,
                modulation: Modulation | None = None, derivatives: bool = True) -> Rollout:
        """Evaluate the (styled) DMP at times ``t_s`` or at ``rate_hz``.

        Args:
            t_s: sample times in [s] from the gesture start, shape (n_steps,), within
                ``[0, D]`` with ``D = tau * duration_s``. Default: ``k / rate_hz`` for
                ``k = 0 .. floor(D * rate_hz)`` plus ``D`` itself if not on the grid.
            tau: time scale (dimensionless, > 0); changes only the time -> phase map.
            rate_hz: sample rate in [Hz] when ``t_s`` is None (default
                ``DEFAULT_RATE_HZ``, the control rate).
            modulation: style operations; identity when None.
            derivatives: also return velocities [unit/s] and accelerations [unit/s^2].
        """
        if not (np.isfinite(tau) and tau > 0):
            raise InputError(_SOURCE, "tau", f"expected > 0, got {tau!r}")
        D = tau * self.duration_s
        if t_s is None:
            rate = DEFAULT_RATE_HZ if rate_hz is None else float(rate_hz)
            if not (np.isfinite(rate) and rate > 0):
                raise InputError(_SOURCE, "rate_hz", f"expected > 0, got {rate_hz!r}")
            n = int(math.floor(D * rate * (1 + PHASE_SLACK))) + 1
            t = np.arange(n) / rate
            if D - t[-1] > PHASE_SLACK * D:
                t = np.append(t, D)
        else:
            t = np.array(t_s, dtype=float).ravel()
        s = t / D
        if s.size and (np.any(~np.isfinite(s)) or s.min() < -PHASE_SLACK or s.max() > 1 + PHASE_SLACK):
            raise InputError(_SOURCE, "t_s", f"times must lie in [0, {D:.6g}] s, got [{t.min():.6g}, {t.max():.6g}]")
        s = np.clip(s, 0.0, 1.0)
        mod = modulation or Modulation()
        self._check_modulation(mod)
        P, Q = self._parts(s, mod, derivatives)
        a = mod.amplitude
        q = P[0] + a * Q[0]
        if not derivatives:
            return Rollout(t, q, None, None, float(tau), D)
        return Rollout(t, q, (P[1] + a * Q[1]) / D, (P[2] + a * Q[2]) / (D * D), float(tau), D)

    # ----------------------------------------------------------------- serialization

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-able, deterministic parameters (floats as Python floats)."""
        return {
            "format": FORMAT,
            "alpha_y": self.alpha_y,
            "alpha_z": self.alpha_z,
            "overlap": self.overlap,
            "duration_s": self.duration_s,
            "start": self.start.tolist(),
            "start_velocity": self.start_velocity.tolist(),
            "goal": self.goal.tolist(),
            "weights": self.weights.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = _SOURCE) -> DMP:
        """Inverse of :meth:`to_dict`; raises :class:`InputError` naming the bad field."""
        if not isinstance(d, Mapping):
            raise InputError(source, "", f"expected a mapping, got {type(d).__name__}")
        if d.get("format") != FORMAT:
            raise InputError(source, "format", f"expected {FORMAT!r}, got {d.get('format')!r}")
        missing = [k for k in ("alpha_y", "alpha_z", "overlap", "duration_s", "start", "goal", "weights")
                   if k not in d]
        if missing:
            raise InputError(source, missing[0], "missing")
        try:
            return cls(np.asarray(d["weights"], dtype=float), np.asarray(d["start"], dtype=float),
                       np.asarray(d["goal"], dtype=float), float(d["duration_s"]),
                       None if d.get("start_velocity") is None else np.asarray(d["start_velocity"], dtype=float),
                       alpha_y=float(d["alpha_y"]), alpha_z=float(d["alpha_z"]), overlap=float(d["overlap"]))
        except InputError as e:
            raise InputError(source, e.field, e.message) from None
        except (TypeError, ValueError) as e:
            raise InputError(source, "", f"malformed DMP parameters: {e}") from None


# --------------------------------------------------------------------------- limits


def max_amplitude(dmp: DMP, lower: np.ndarray, upper: np.ndarray, modulation: Modulation | None = None,
                  *, margin: float = LIMIT_MARGIN, label: str = "gesture") -> float:
    """Largest amplitude in ``[0, modulation.amplitude]`` whose rollout stays within limits.

    Positions do not depend on ``tau``, and the path is affine in the amplitude
    (``P(s) + a Q(s)``), so this is a closed form over the phase grid.

    Args:
        dmp: the DMP.
        lower: lower position limits, shape (n_dims,).
        upper: upper position limits, shape (n_dims,).
        modulation: the other style operations (offset, anticipation, noise are kept).
        margin: distance in the joints' unit kept from the limits.
        label: gesture name for the error.

    Raises:
        InfeasibleGesture: when even amplitude 0 (the baseline plus offset) leaves
            the limits.
    """
    mod = modulation or Modulation()
    dmp._check_modulation(mod)
    lower, upper = _limits(lower, upper, dmp.n_dims)
    lo, hi = lower + margin, upper - margin
    s = dmp._basis.s
    P, Q = dmp._parts(s, mod, derivatives=False)
    P0, Q0 = P[0], Q[0]
    bad = (P0 < lo - margin) | (P0 > hi + margin)
    if bad.any():
        j = int(np.nonzero(bad.any(axis=0))[0][0])
        raise InfeasibleGesture(label, f"joint {j} leaves its limits even at amplitude 0 "
                                       f"(rest pose, offset or anticipation)")
    with np.errstate(divide="ignore", invalid="ignore"):
        cap_hi = np.where(Q0 > 0, (hi - P0) / Q0, np.inf)
        cap_lo = np.where(Q0 < 0, (lo - P0) / Q0, np.inf)
    a = float(min(mod.amplitude, cap_hi.min(), cap_lo.min()))
    return max(a, 0.0)
