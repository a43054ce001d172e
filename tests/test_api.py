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


def test_exported_functions_are_not_shadowed_by_submodules():
    """``import wavesync_motion.<module>`` sets a package attribute of that name: no
    exported function may share its name with a submodule."""
    import importlib
    import pkgutil

    modules = {m.name for m in pkgutil.iter_modules(wavesync_motion.__path__)}
    assert not modules & set(wavesync_motion.__all__)
    importlib.import_module("wavesync_motion.dialogue")
    assert callable(wavesync_motion.say) and not isinstance(wavesync_motion.say, type(wavesync_motion))
