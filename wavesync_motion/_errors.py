"""Typed errors of wavesync-motion.

Every error a user can cause derives from :class:`WavesyncError`; the CLI turns
those into a one-line message and exit code 2, never a traceback.
"""
from __future__ import annotations

import os


class WavesyncError(Exception):
    """Base class of every user-facing error (bad input, bad profile, ...)."""


class InputError(WavesyncError, ValueError):
    """A file or value given by the user is invalid.

    Args:
        source: the file (or argument) that is wrong, e.g. ``"demo.npz"``.
        field: the field inside it, e.g. ``"poses"``; may be empty.
        message: what is wrong, with what was received.
    """

    def __init__(self, source: str | os.PathLike[str], field: str, message: str):
        self.source = str(source)
        self.field = field
        self.message = message
        where = f"{self.source}: {field}" if field else self.source
        super().__init__(f"{where}: {message}")


class LimitExceeded(InputError):
    """An input is larger than a declared limit (:mod:`.limits`): too many bytes,
    characters, words or seconds. The service answers it with HTTP 413."""


class OutputError(WavesyncError, OSError):
    """An output could not be written: the disk is full, the filesystem read-only, a
    permission is missing (the CLI's exit code 3).

    Args:
        path: the file or folder being written.
        exc: the operating system's error.
    """

    def __init__(self, path: str | os.PathLike[str], exc: OSError):
        self.path = str(path)
        self.errno_ = exc.errno
        WavesyncError.__init__(self, f"{self.path}: cannot write ({exc.strerror or exc})")


class ProfileError(InputError):
    """A robot profile is broken (unknown joint or frame, bad limits, ...)."""


class InfeasibleGesture(WavesyncError):
    """A gesture cannot be executed within the robot's limits.

    Args:
        label: the gesture's label.
        reason: why, e.g. the TOPP-RA return code.
    """

    def __init__(self, label: str, reason: str):
        self.label = label
        self.reason = reason
        super().__init__(f"gesture {label!r} is infeasible: {reason}")
