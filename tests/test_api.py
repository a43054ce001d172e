"""The public API: every exported name resolves, and ``__all__`` is sorted."""
from __future__ import annotations

import subprocess
import sys

import wavesync_motion


def test_every_exported_name_resolves():
    for name in wavesync_motion.__all__:
        assert getattr(wavesync_motion, name) is not None, name


def test_all_is_sorted_and_unique():
    assert list(wavesync_motion.__all__) == sorted(set(wavesync_motion.__all__))


def test_import_is_light():
    """``import wavesync_motion`` alone loads neither Pinocchio nor matplotlib."""
    code = "import sys, wavesync_motion; print('pinocchio' in sys.modules, 'matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
