"""The gesture library's typed errors.

:class:`UnknownGesture` is a label the library does not hold (a ``KeyError`` listing
the labels it does); :class:`DemoRejected` is a demonstration that cannot become a
clip (an :class:`~wavesync_motion._errors.InputError` naming the file and field, with
the rejection's ``kind``).
"""
from __future__ import annotations

from collections.abc import Sequence

from .._errors import InputError, WavesyncError

__all__ = ["DemoRejected", "UnknownGesture"]


class UnknownGesture(WavesyncError, KeyError):
    """A label that is not in the library.

    Args:
        label: the label asked for.
        labels: the library's labels.
    """

    def __init__(self, label: str, labels: Sequence[str]):
        self.label = label
        self.labels = tuple(labels)
        super().__init__(f"unknown gesture {label!r}; known labels: {', '.join(self.labels) or '(none)'}")

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0])


class DemoRejected(InputError):
    """A demonstration cannot become a clip.

    Args:
        source: the demonstration (or sidecar) file.
        field: the field at fault (``"label"``, ``"stroke_s"``, ``"motion"``, ...).
        message: why.
        kind: ``"sidecar"``, ``"duplicate"``, ``"load"``, ``"unreachable"``,
            ``"dissimilar"``, ``"limits"``, ``"collision"`` or ``"infeasible"``.
    """

    def __init__(self, source: str, field: str, message: str, kind: str):
        self.kind = kind
        super().__init__(source, field, message)
