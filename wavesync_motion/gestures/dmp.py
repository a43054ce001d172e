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
  requested phases and a matrix product with the weights; ``tau`` only maps
  time to phase, so the rollout at ``tau`` *is* the nominal rollout at
  ``t / tau`` (to rounding), and velocities / accelerations scale by
  ``1 / tau`` and ``1 / tau^2``.
* :meth:`DMP.fit` solves for the weights by ridge least squares of the rollout on
  the demonstration (default; Jacobi-scaled, so the solve is well-conditioned), or
  by Ijspeert's locally weighted regression of the forcing target (``method="lwr"``,
  which needs ~3x the bases for 1 % error).
* The path is affine in the forcing weights, so style operations (amplitude,
  weight noise) are exact and the largest amplitude within position limits has a
  closed form (:func:`max_amplitude`).

Angles are in [rad] (or whatever unit the demonstration uses), times in [s].
"""
from __future__ import annotations

import functools
import hashlib
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._errors import InfeasibleGesture, InputError
from . import quintic

__all__ = [
    "DMP",
    "Modulation",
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
#: Floor of the range of motion [rad] that reproduction errors are relative to: a
#: joint the demonstration holds still (TALOS's torso moves 1e-15 rad in some clips,
#: IK rounding) is judged on an absolute error of 1e-4 rad at 1 %, not on the ratio
#: of two rounding residues.
MIN_RANGE_OF_MOTION = 1e-2
#: Bases per joint of :meth:`DMP.fit_smoothest` (the ridge, not the count, sets the
#: smoothness; 200 reproduce every committed clip within 1 %, docs/dmp.md).
SMOOTH_FIT_N_BASIS = 200
#: Ridge range searched by :meth:`DMP.fit_smoothest`: the lowest bounds the condition
#: number by 1 + 200 / 1e-6 = 2e8; above 10 the fit is the unforced spring.
SMOOTH_FIT_RIDGE_RANGE = (1e-6, 10.0)
#: Accuracy of that search in log10(ridge) (a relative 2e-9 in the ridge).
SMOOTH_FIT_LOG_TOL = 1e-9
#: Activation of a basis function at its neighbour's centre (sets the widths).
DEFAULT_OVERLAP = 0.7
#: Nodes of the fixed phase grid on which the basis responses are computed. The
#: grid is the same for every tau, which is what makes time scaling exact.
GRID_SIZE = 2049
#: Anticipation: half-width of the counter-movement bump, as a fraction of the
#: gesture duration (the bump spans [phi - 2w, phi], peaking at phi - w).
ANTICIPATION_HALF_WIDTH = 0.1
#: Spatial offset: ramp-in / ramp-out length, as a fraction of the duration. The
#: offset is fully applied on [r, 1 - r] and zero at the start and the end.
OFFSET_RAMP_FRACTION = 0.25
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

_GRID_CACHE_MIN_POINTS = 64
"""Phase grids from this length on have their basis responses kept (:meth:`_Basis.evaluate`)."""

_GRID_CACHE_ENTRIES = 6
"""Grids kept per basis, the least recently used dropped first (a grid of 2,049 phases
takes 3 MB at 200 bases, its second derivatives included 10 MB)."""


# --------------------------------------------------------------------------- basis


@dataclass(frozen=True)
class _Basis:
    """Basis functions and their cached responses on the phase grid (read-only).

    ``R[k, i]`` is the response x(s_k) of the critically damped transformation system,
    started at rest, to the forcing term of basis i with unit weight; ``Rd``, ``Rdd``
    its first and second derivatives in s. ``coef[k, m, i]`` are the quintic Hermite
    coefficients of interval k (power m of the local coordinate u; :func:`.quintic.coefficients`).
    """

    centers_z: np.ndarray  # (n_basis,) in z
    widths: np.ndarray  # (n_basis,)
    centers_s: np.ndarray  # (n_basis,) in normalized time
    alpha_z: float
    s: np.ndarray = field(default_factory=lambda: np.empty(0))  # (GRID_SIZE,)
    R: np.ndarray = field(default_factory=lambda: np.empty(0))  # (GRID_SIZE, n_basis)
    Rd: np.ndarray = field(default_factory=lambda: np.empty(0))
    Rdd: np.ndarray = field(default_factory=lambda: np.empty(0))
    coef: np.ndarray = field(default_factory=lambda: np.empty(0))  # (GRID_SIZE - 1, 6, n_basis)

    def activations(self, z: np.ndarray) -> np.ndarray:
        """Unnormalized Gaussian activations, shape (len(z), n_basis)."""
        return np.exp(-self.widths * (z[:, None] - self.centers_z) ** 2)

    def design(self, s: np.ndarray) -> np.ndarray:
        """Forcing-term design ``z * psi / sum psi``, shape (len(s), n_basis)."""
        z = np.exp(-self.alpha_z * s)
        psi = self.activations(z)
        return psi * (z / psi.sum(axis=1))[:, None]

    def evaluate(self, s: np.ndarray, order: int) -> np.ndarray:
        """Basis responses and derivatives at phases ``s`` in [0, 1].

        Responses on grids of :data:`_GRID_CACHE_MIN_POINTS` phases or more are kept
        (at most :data:`_GRID_CACHE_ENTRIES` grids per basis, read-only): every styling
        of a clip asks for them again on the same grids (the position cap's, the
        retiming's, the clearance check's), and they do not depend on the style.

        Returns:
            array, shape (len(s), order + 1, n_basis): d^r R / ds^r for r = 0..order.
        """
        s = np.asarray(s, dtype=float)
        if len(s) < _GRID_CACHE_MIN_POINTS:
            return self._evaluate(s, order)
        key = (hashlib.blake2b(np.ascontiguousarray(s).tobytes(), digest_size=16).digest(), int(order))
        cache: dict = self.__dict__.setdefault("_grid_cache", {})
        hit = cache.pop(key, None)           # (re)inserted last: the least recently used goes first
        if hit is None:
            hit = self._evaluate(s, order)
            hit.setflags(write=False)
            if len(cache) >= _GRID_CACHE_ENTRIES:
                cache.pop(next(iter(cache)))
        cache[key] = hit
        return hit

    def _evaluate(self, s: np.ndarray, order: int) -> np.ndarray:
        M = len(self.s)
        ds = 1.0 / (M - 1)
        x = s * (M - 1)
        k = np.clip(x.astype(np.intp), 0, M - 2)
        return quintic.evaluate(self.coef[k], x - k, ds, order)  # (T, order+1, n_basis)


def _readonly(a: np.ndarray) -> np.ndarray:
    # C order whatever the source's layout: a transposed (Fortran-ordered) array
    # sends the same matrix product down another BLAS path, which rounds differently.
    a = np.array(a, dtype=float, order="C")  # copy
    a.setflags(write=False)
    return a


def _check_fit_args(Y: Any, dt_s: float, n_basis: int, final_z: float, overlap: float, source: str) -> np.ndarray:
    """Validate the arguments shared by :meth:`DMP.fit` and :meth:`DMP.fit_smoothest`; returns ``Y`` as floats."""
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


def _phase_and_start_velocity(Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phases ``s`` of the frames, shape (n_steps,), and the start velocity d/ds
    (second-order one-sided difference), shape (n_dims,), of a demonstration."""
    h = 1.0 / (Y.shape[0] - 1)
    s = np.arange(Y.shape[0]) * h
    return s, (-3.0 * Y[0] + 4.0 * Y[1] - Y[2]) / (2.0 * h)


def _lstsq_design(Y: np.ndarray, basis: _Basis, alpha_y: float) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares fit's design ``A`` (basis responses at the frames), shape
    (n_steps, n_basis), and target (the demonstration less the unforced response),
    shape (n_steps, n_dims): the rollout at the frames is ``baseline + A @ W.T``."""
    s, v0 = _phase_and_start_velocity(Y)
    A = basis.evaluate(s, 0)[:, 0]
    return A, Y - _baseline(Y[0], v0, Y[-1], alpha_y, s, 0)[0]


def _unit_columns(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A`` with each column scaled to unit norm, and the norms (zero columns kept at 1)."""
    d = np.sqrt(np.einsum("ki,ki->i", A, A))
    d[d == 0.0] = 1.0
    return A / d, d


def _ridge_solve(A: np.ndarray, Y: np.ndarray, ridge: float) -> np.ndarray:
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
    An, d = _unit_columns(A)
    G = An.T @ An
    G[np.diag_indices_from(G)] += ridge
    # symmetric positive definite with eigenvalues in [ridge, n_basis + ridge]: LU with
    # partial pivoting is backward stable here and, at 40-200 bases, faster than
    # scipy's Cholesky wrappers
    W = np.linalg.solve(G, An.T @ Y)
    return W / d[:, None]


def _responses(basis: _Basis, alpha_y: float, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Trapezoidal convolution of the impulse response with the forcing design.

    The critically damped system ``x'' + alpha x' + (alpha/2)^2 x = phi(s)`` from rest
    has ``x(s) = int_0^s h(s - u) phi(u) du`` with ``h(u) = u exp(-alpha u / 2)``.
    Returns x and x' on ``n_nodes`` uniform nodes of [0, 1].
    """
    s = np.linspace(0.0, 1.0, n_nodes)
    ds = s[1] - s[0]
    phi = basis.design(s)
    lam = alpha_y / 2.0
    h = s * np.exp(-lam * s)
    hd = (1.0 - lam * s) * np.exp(-lam * s)
    n_fft = 1 << int(2 * n_nodes - 1).bit_length()  # linear (not circular) convolution
    Phi = np.fft.rfft(phi, n_fft, axis=0)  # (n_fft//2+1, N)
    Hk = np.fft.rfft(np.stack([h, hd], axis=1), n_fft, axis=0)  # (n_fft//2+1, 2)
    conv = np.fft.irfft(Hk[:, :, None] * Phi[:, None, :], n_fft, axis=0)[:n_nodes]  # (M, 2, N)
    R = ds * (conv[:, 0] - 0.5 * h[:, None] * phi[0])
    Rd = ds * (conv[:, 1] - 0.5 * hd[:, None] * phi[0] - 0.5 * phi)
    R[0] = 0.0
    Rd[0] = 0.0
    return R, Rd


@functools.lru_cache(maxsize=32)
def _basis(n_basis: int, alpha_y: float, alpha_z: float, overlap: float) -> _Basis:
    """Compute (once per hyper-parameter set) the basis responses on the phase grid.

    Trapezoidal convolutions on the grid and on a twice finer one, combined by
    Richardson extrapolation (error O(ds^4)); FFT, no loop over time steps.
    """
    centers_s = np.linspace(0.0, 1.0, n_basis)
    centers_z = np.exp(-alpha_z * centers_s)
    widths = np.empty(n_basis)
    widths[:-1] = -math.log(overlap) / np.diff(centers_z) ** 2
    widths[-1] = widths[-2]
    basis = _Basis(centers_z, widths, centers_s, alpha_z)
    M = GRID_SIZE
    s = np.linspace(0.0, 1.0, M)
    R1, Rd1 = _responses(basis, alpha_y, M)
    R2, Rd2 = _responses(basis, alpha_y, 2 * M - 1)
    R = (4.0 * R2[::2] - R1) / 3.0
    Rd = (4.0 * Rd2[::2] - Rd1) / 3.0
    Rdd = basis.design(s) - alpha_y * Rd - (alpha_y / 2.0) ** 2 * R
    coef = quintic.coefficients(R[:-1], Rd[:-1], Rdd[:-1], R[1:], Rd[1:], Rdd[1:], s[1] - s[0])  # (M-1, 6, N)
    return _Basis(_readonly(centers_z), _readonly(widths), _readonly(centers_s), alpha_z,
                  _readonly(s), _readonly(R), _readonly(Rd), _readonly(Rdd), _readonly(coef))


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


# --------------------------------------------------------------------------- modulation


@dataclass(frozen=True, eq=False)
class Modulation:
    """Style operations applied to a DMP rollout (all optional, identity by default).

    Attributes:
        amplitude: gain on the forcing term (dimensionless, >= 0): scales the
            excursion from the spring baseline (for a gesture that starts and ends
            at rest: the excursion from rest). 1 = as demonstrated.
        anticipation: counter-movement size as a fraction (dimensionless, >= 0) of
            the displacement over the window leading into the stroke; applied as a
            C3 bump ``(1 - u^2)^4`` on ``[phi - 2w, phi]`` (w = ``ANTICIPATION_HALF_WIDTH``), so the
            pose and velocity at the stroke are unchanged.
        stroke_phase: stroke instant phi as a fraction of the duration, in (0, 1).
        offset: spatial offset along ``direction`` in [rad] (joint-space norm);
            ramped in and out with C3 (septic) smoothsteps over ``OFFSET_RAMP_FRACTION``
            of the duration, so start and end still meet the rest pose.
        direction: unit posture direction, shape (n_dims,) (normalized on the way
            in); required when ``offset != 0``.
        weight_noise: additive forcing-weight perturbation, shape (n_dims, n_basis)
            (see :meth:`DMP.weight_noise`), or None.
    """

    amplitude: float = 1.0
    anticipation: float = 0.0
    stroke_phase: float = 0.5
    offset: float = 0.0
    direction: np.ndarray | None = None
    weight_noise: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        for name in ("amplitude", "anticipation", "stroke_phase", "offset"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise InputError(_SOURCE, name, f"expected a finite number, got {v!r}")
        if self.amplitude < 0:
            raise InputError(_SOURCE, "amplitude", f"expected >= 0, got {self.amplitude}")
        if self.anticipation < 0:
            raise InputError(_SOURCE, "anticipation", f"expected >= 0, got {self.anticipation}")
        if not 0.0 < self.stroke_phase < 1.0:
            raise InputError(_SOURCE, "stroke_phase", f"expected in (0, 1), got {self.stroke_phase}")
        if self.direction is not None:
            d = np.array(self.direction, dtype=float).ravel()
            n = float(np.linalg.norm(d))
            if not np.isfinite(n) or n == 0.0:
                raise InputError(_SOURCE, "direction", "expected a non-zero finite vector")
            object.__setattr__(self, "direction", _readonly(d / n))
        elif self.offset != 0.0:
            raise InputError(_SOURCE, "direction", "a spatial offset needs a posture direction")
        if self.weight_noise is not None:
            object.__setattr__(self, "weight_noise", _readonly(self.weight_noise))


def _smoothstep(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Septic smoothstep on [0, 1] (clipped; C3: zero vel, acc and jerk at both ends).

    Returns S(u), dS/du, d2S/du2.
    """
    u = np.clip(u, 0.0, 1.0)
    v = 1.0 - u
    return (u ** 4 * (35.0 - 84.0 * u + 70.0 * u * u - 20.0 * u ** 3), 140.0 * (u * v) ** 3,
            420.0 * (u * v) ** 2 * (v - u))


def _offset_ramp(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offset profile r(s): 0 at both ends, 1 on [r, 1 - r]; C3. d/ds and d2/ds2."""
    r = OFFSET_RAMP_FRACTION
    a, ad, add = _smoothstep(s / r)
    b, bd, bdd = _smoothstep((1.0 - s) / r)
    return a * b, (ad * b - a * bd) / r, (add * b - 2 * ad * bd + a * bdd) / (r * r)


def _bump(s: np.ndarray, center: float, half_width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """C3 compact bump (1 - u^2)^4, u = (s - center)/half_width, and d/ds, d2/ds2."""
    u = (s - center) / half_width
    w = np.where(np.abs(u) < 1.0, 1.0 - u * u, 0.0)
    w2 = w * w
    return w2 * w2, -8.0 * u * w2 * w / half_width, (-8.0 * w2 * w + 48.0 * u * u * w2) / half_width ** 2


def _baseline(x0: np.ndarray, v0: np.ndarray, g: np.ndarray, alpha_y: float, s: np.ndarray,
              order: int) -> list[np.ndarray | None]:
    """Closed-form unforced response of the critically damped system, lam = alpha_y / 2.

    ``x(s) = g + (e + c s) exp(-lam s)`` with ``e = x0 - g``, ``c = v0 + lam e``
    (v0 = dx/ds at 0). Returns [x, x', x''] up to ``order`` (None beyond).
    """
    lam = alpha_y / 2.0
    e = x0 - g
    c = v0 + lam * e
    ex = np.exp(-lam * s)[:, None]
    sc = s[:, None]
    out: list[np.ndarray | None] = [g + (e + c * sc) * ex, None, None]
    if order >= 1:
        out[1] = (v0 - lam * c * sc) * ex
    if order >= 2:
        out[2] = (-lam * (2 * v0 + lam * e) + lam * lam * c * sc) * ex
    return out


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
        self.weights = _readonly(weights)
        self.start = _readonly(start)
        self.goal = _readonly(goal)
        self.start_velocity = _readonly(sv)
        self.duration_s = float(duration_s)
        self.alpha_y = float(alpha_y)
        self.alpha_z = float(alpha_z)
        self.overlap = float(overlap)
        self._basis = _basis(weights.shape[1], self.alpha_y, self.alpha_z, self.overlap)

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
        Y = _check_fit_args(Y, dt_s, n_basis, final_z, overlap, source)
        if not (np.isfinite(ridge) and ridge > 0):
            raise InputError(source, "ridge", f"expected > 0, got {ridge!r}")
        if method not in ("lstsq", "lwr"):
            raise InputError(source, "method", f"expected 'lstsq' or 'lwr', got {method!r}")
        n_steps = Y.shape[0]
        T = (n_steps - 1) * dt_s
        alpha_z = -math.log(final_z)
        x0, g = Y[0], Y[-1]
        s, v0 = _phase_and_start_velocity(Y)
        basis = _basis(int(n_basis), float(alpha_y), alpha_z, float(overlap))
        if method == "lstsq":
            A, target = _lstsq_design(Y, basis, alpha_y)
            W = _ridge_solve(A, target, ridge).T
        else:
            Yd = np.gradient(Y, s, axis=0, edge_order=2)
            Ydd = np.gradient(Yd, s, axis=0, edge_order=2)
            F = Ydd - alpha_y * (alpha_y / 4.0 * (g - Y) - Yd)  # (n_steps, n_dims)
            z = np.exp(-alpha_z * s)
            psi = basis.activations(z)  # (n_steps, n_basis)
            num = (psi * z[:, None]).T @ F  # (n_basis, n_dims)
            den = (psi * (z * z)[:, None]).sum(axis=0)  # (n_basis,)
            W = (num / den[:, None]).T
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
        import scipy.optimize

        if not (np.isfinite(max_relative_rms) and max_relative_rms > 0):
            raise InputError(source, "max_relative_rms", f"expected > 0, got {max_relative_rms!r}")
        lo, hi = (float(r) for r in ridge_range)
        if not (0 < lo < hi and np.isfinite(hi)):
            raise InputError(source, "ridge_range", f"expected 0 < lowest < highest, got {ridge_range!r}")
        Y = _check_fit_args(Y, dt_s, n_basis, final_z, overlap, source)
        basis = _basis(int(n_basis), float(alpha_y), -math.log(final_z), float(overlap))
        A, target = _lstsq_design(Y, basis, alpha_y)  # the design and target DMP.fit solves
        An, _ = _unit_columns(A)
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
        return _baseline(self.start, self.start_velocity * self.duration_s, self.goal, self.alpha_y, s, order)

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
            bump = _bump(s, phi - w, w)
            for k in range(3):
                if P[k] is not None and Q[k] is not None:
                    P[k] = P[k] + bump[k][:, None] * dP
                    Q[k] = Q[k] + bump[k][:, None] * dQ
        if mod.offset != 0.0:
            direction = mod.direction
            if direction is None:  # Modulation already enforces this
                raise InputError(_SOURCE, "direction", "a spatial offset needs a posture direction")
            ramp = _offset_ramp(s)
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
