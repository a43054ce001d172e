"""wavesync-motion: co-speech gestures for humanoid robots (the WaveSync paper)."""
from __future__ import annotations

import logging

from ._errors import InfeasibleGesture, InputError, ProfileError, WavesyncError

logging.getLogger(__name__).addHandler(logging.NullHandler())

__version__ = "0.1.0"

__all__ = [
    "InfeasibleGesture",
    "InputError",
    "ProfileError",
    "WavesyncError",
    "__version__",
]
