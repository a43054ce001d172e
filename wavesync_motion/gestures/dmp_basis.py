"""A DMP's basis and the transformation system's responses (the kernel of every rollout).

The critically damped transformation system ``x'' + alpha_y x' + (alpha_y / 2)^2 x = f``
(in normalized time ``s``) is linear, so a DMP's path is its unforced response
(:func:`baseline`, closed form) plus the forcing weights times the responses to
each Gaussian basis function. Those responses are computed once per hyper-parameter
set (``n_basis, alpha_y, alpha_z, overlap``; :func:`phase_basis`, cached) on a fixed
grid of :data:`GRID_SIZE` phases (FFT convolutions with the impulse response
``s * exp(-alpha_y s / 2)``, Richardson-extrapolated), and a rollout interpolates them
at its phases with quintic Hermite polynomials (:meth:`Basis.evaluate`). The grid
is the same for every ``tau``, which is what makes time scaling exact (``docs/dmp.md``).
"""
from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

from . import quintic

__all__ = ["GRID_SIZE", "Basis", "baseline", "phase_basis", "readonly"]

#: Nodes of the fixed phase grid on which the basis responses are computed. The
#: grid is the same for every tau, which is what makes time scaling exact.
GRID_SIZE = 2049

_GRID_CACHE_MIN_POINTS = 64
"""Phase grids from this length on have their basis responses kept (:meth:`Basis.evaluate`)."""

_GRID_CACHE_ENTRIES = 6
"""Grids kept per basis, the least recently used dropped first (a grid of 2,049 phases
takes 3 MB at 200 bases, its second derivatives included 10 MB)."""


@dataclass(frozen=True)
class Basis:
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


def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only, C-ordered float copy of ``a`` (the DMP's and its basis's arrays)."""
    # C order whatever the source's layout: a transposed (Fortran-ordered) array
    # sends the same matrix product down another BLAS path, which rounds differently.
    a = np.array(a, dtype=float, order="C")  # copy
    a.setflags(write=False)
    return a


def _responses(basis: Basis, alpha_y: float, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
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
def phase_basis(n_basis: int, alpha_y: float, alpha_z: float, overlap: float) -> Basis:
    """Compute (once per hyper-parameter set) the basis responses on the phase grid.

    Trapezoidal convolutions on the grid and on a twice finer one, combined by
    Richardson extrapolation (error O(ds^4)); FFT, no loop over time steps.
    """
    centers_s = np.linspace(0.0, 1.0, n_basis)
    centers_z = np.exp(-alpha_z * centers_s)
    widths = np.empty(n_basis)
    widths[:-1] = -math.log(overlap) / np.diff(centers_z) ** 2
    widths[-1] = widths[-2]
    basis = Basis(centers_z, widths, centers_s, alpha_z)
    M = GRID_SIZE
    s = np.linspace(0.0, 1.0, M)
    R1, Rd1 = _responses(basis, alpha_y, M)
    R2, Rd2 = _responses(basis, alpha_y, 2 * M - 1)
    R = (4.0 * R2[::2] - R1) / 3.0
    Rd = (4.0 * Rd2[::2] - Rd1) / 3.0
    Rdd = basis.design(s) - alpha_y * Rd - (alpha_y / 2.0) ** 2 * R
    coef = quintic.coefficients(R[:-1], Rd[:-1], Rdd[:-1], R[1:], Rd[1:], Rdd[1:], s[1] - s[0])  # (M-1, 6, N)
    return Basis(readonly(centers_z), readonly(widths), readonly(centers_s), alpha_z,
                  readonly(s), readonly(R), readonly(Rd), readonly(Rdd), readonly(coef))


def baseline(x0: np.ndarray, v0: np.ndarray, g: np.ndarray, alpha_y: float, s: np.ndarray,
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
