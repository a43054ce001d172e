"""Joint trajectories: the composer's output, the ``trajectory.npz`` file, the preview's input.

A :class:`Trajectory` holds joint positions sampled over time (and, when they are
known, their analytic derivatives).  ``trajectory.npz`` stores ``t`` (T,) [s], ``q``
(T, n_joints) [rad], ``joint_names`` (n_joints,) and ``rate`` [Hz], and, when the
composer wrote it, ``qd`` (T, n_joints) [rad/s] and ``qdd`` (T, n_joints) [rad/s^2];
:func:`load_trajectory` reads it (or an output folder holding it, or a mapping of the
same arrays) and validates every field.  This module depends on numpy only.
"""
from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .._io import open_npz

__all__ = ["TRAJECTORY_FILE", "Trajectory", "load_trajectory"]

TRAJECTORY_FILE = "trajectory.npz"
"""Name of the trajectory file in an output folder."""

SINGLE_SAMPLE_RATE_HZ = 30.0
"""Rate [Hz] a one-sample trajectory without a given rate is assumed to have (any
positive value would do: nothing is played between samples)."""

_ARRAYS = "<arrays>"


@dataclasses.dataclass(frozen=True, eq=False, kw_only=True)
class Trajectory:
    """A joint trajectory sampled at strictly increasing times (read-only arrays).

    Attributes:
        t: sample times in [s], shape (T,), T >= 1, strictly increasing (the
            composer's are ``k / rate_hz`` from 0).
        q: joint positions in [rad], shape (T, n_joints).
        joint_names: the joints of ``q``'s columns, n_joints distinct names.
        rate_hz: nominal sample rate in [Hz] (> 0); when not given, one over the
            median time step (:data:`SINGLE_SAMPLE_RATE_HZ` for one sample).
        qd: velocities in [rad/s], shape (T, n_joints), or None when not known (a
            file without them).  The composer's are analytic.
        qdd: accelerations in [rad/s^2], shape (T, n_joints), or None.
        source: where it came from (a file path, or ``"<arrays>"``), named in errors.

    Raises:
        InputError: a field is malformed (naming ``source`` and the field).
    """

    t: np.ndarray
    q: np.ndarray
    joint_names: tuple[str, ...]
    rate_hz: float | None = None
    qd: np.ndarray | None = None
    qdd: np.ndarray | None = None
    source: str = _ARRAYS

    def __post_init__(self) -> None:
        source = self.source
        try:
            t = np.array(self.t, dtype=float)
            q = np.array(self.q, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(source, "t/q", f"not numeric ({exc})") from None
        names = np.asarray(self.joint_names)
        if t.ndim != 1 or len(t) < 1:
            raise InputError(source, "t", f"expected shape (n_frames,) with n_frames >= 1, got {t.shape}")
        if q.ndim != 2 or q.shape[0] != len(t):
            raise InputError(source, "q", f"expected shape ({len(t)}, n_joints), got {q.shape}")
        if names.ndim != 1 or names.shape[0] != q.shape[1] or (names.size and names.dtype.kind not in "UO"):
            raise InputError(source, "joint_names", f"expected {q.shape[1]} names (one per column of q), "
                                                    f"got {names.dtype} array of shape {names.shape}")
        joint_names = tuple(str(n) for n in names)
        if len(set(joint_names)) != len(joint_names):
            raise InputError(source, "joint_names", "duplicate joint names")
        if not np.all(np.isfinite(t)):
            raise InputError(source, "t", "non-finite values")
        if not np.all(np.isfinite(q)):
            frame = int(np.argwhere(~np.isfinite(q))[0, 0])
            raise InputError(source, "q", f"non-finite values (first at frame {frame})")
        if len(t) > 1 and np.any(np.diff(t) <= 0):
            raise InputError(source, "t", "not strictly increasing")
        if self.rate_hz is None:
            rate = float(1.0 / np.median(np.diff(t))) if len(t) > 1 else SINGLE_SAMPLE_RATE_HZ
        else:
            rate = _positive_rate(self.rate_hz, source, "rate_hz")
        derivatives = {}
        for name in ("qd", "qdd"):
            a = getattr(self, name)
            if a is not None:
                a = np.array(a, dtype=float)
                if a.shape != q.shape:
                    raise InputError(source, name, f"expected shape {q.shape} (that of q), got {a.shape}")
                if not np.all(np.isfinite(a)):
                    frame = int(np.argwhere(~np.isfinite(a))[0, 0])
                    raise InputError(source, name, f"non-finite values (first at frame {frame})")
                a.setflags(write=False)
            derivatives[name] = a
        t.setflags(write=False)
        q.setflags(write=False)
        for name, value in (("t", t), ("q", q), ("joint_names", joint_names), ("rate_hz", rate), *derivatives.items()):
            object.__setattr__(self, name, value)

    @property
    def duration_s(self) -> float:
        """``t[-1] - t[0]`` in [s] (0 for one sample)."""
        return float(self.t[-1] - self.t[0])


def load_trajectory(source: str | os.PathLike | Mapping[str, Any] | Trajectory) -> Trajectory:
    """Read and validate a trajectory.

    Args:
        source: a ``trajectory.npz`` path, an output folder holding one, a mapping
            with ``t`` (T,) [s], ``q`` (T, n) [rad], ``joint_names`` (n,) and optionally
            ``rate`` [Hz], ``qd`` (T, n) [rad/s] and ``qdd`` (T, n) [rad/s^2], or a
            :class:`Trajectory` (returned as is). A robot-space clip (what
            ``wavesync retarget`` writes: ``fps`` [Hz] instead of ``t``) reads as
            frames at ``k / fps``.

    Returns:
        the :class:`Trajectory` (``qd``/``qdd`` None when the file has none;
        ``source`` the file's path or ``"<arrays>"``).

    Raises:
        InputError: naming the file and the field that is missing or malformed.
    """
    if isinstance(source, Trajectory):
        return source
    if isinstance(source, Mapping):
        return _from_arrays(source, _ARRAYS)
    path = Path(source)
    if path.is_dir():
        path = path / TRAJECTORY_FILE
    if not path.is_file():
        raise InputError(str(path), "", f"trajectory file not found (expected an output folder holding "
                                        f"{TRAJECTORY_FILE}, or the .npz itself)")
    try:
        with open_npz(path) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError) as exc:
        raise InputError(str(path), "", f"not a readable .npz ({exc})") from None
    return _from_arrays(arrays, str(path))


def _clip_times(raw: Mapping[str, Any], source: str) -> np.ndarray:
    """Sample times [s], (T,), of a robot-space clip: frame k at ``k / fps``."""
    fps = np.asarray(raw["fps"])
    if fps.shape != () or fps.dtype.kind not in "fiu" or not np.isfinite(fps) or float(fps) <= 0:
        raise InputError(source, "fps", f"expected a positive frame rate [Hz], got {fps!r}")
    n = np.shape(raw["q"])[0] if np.ndim(raw["q"]) >= 1 else 0
    return np.arange(n) / float(fps)


def _from_arrays(raw: Mapping[str, Any], source: str) -> Trajectory:
    """A :class:`Trajectory` from the arrays of the file format (``rate`` checked last)."""
    if "t" not in raw and "fps" in raw and "q" in raw:     # a robot-space clip (wavesync retarget)
        raw = {**raw, "t": _clip_times(raw, source)}
    for key in ("t", "q", "joint_names"):
        if key not in raw:
            raise InputError(source, key, f"missing (has: {', '.join(sorted(raw)) or 'nothing'})")
    derivatives = {k: raw[k] for k in ("qd", "qdd") if k in raw}
    traj = Trajectory(t=raw["t"], q=raw["q"], joint_names=raw["joint_names"], source=source, **derivatives)
    if "rate" in raw:
        traj = dataclasses.replace(traj, rate_hz=_positive_rate(raw["rate"], source, "rate"))
    return traj


def _positive_rate(value: Any, source: str, field: str) -> float:
    """``value`` as a positive finite number of [Hz], or :class:`InputError` on ``field``."""
    rate = np.asarray(value)
    if rate.shape != () or rate.dtype.kind not in "iuf" or not np.isfinite(rate) or float(rate) <= 0:
        raise InputError(source, field, f"expected a positive number [Hz], got {value!r}")
    return float(rate)
