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
    importlib.import_module("wavesync_motion.pipeline.say")
    assert callable(wavesync_motion.say) and not isinstance(wavesync_motion.say, type(wavesync_motion))


def test_type_checking_imports_mirror_the_lazy_table():
    """The ``if TYPE_CHECKING:`` block imports exactly the ``_LAZY`` names, each from
    its ``_LAZY`` module, re-exported as ``X as X``."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(wavesync_motion.__file__).read_text(encoding="utf-8"))
    blocks = [node for node in tree.body if isinstance(node, ast.If)
              and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"]
    assert len(blocks) == 1
    imported: dict[str, str] = {}
    for node in blocks[0].body:
        assert isinstance(node, ast.ImportFrom) and node.level == 1, ast.dump(node)
        for alias in node.names:
            assert alias.asname == alias.name, alias.name   # explicit re-export
            assert alias.name not in imported, alias.name
            imported[alias.name] = node.module
    assert imported == wavesync_motion._LAZY


def test_lazy_names_are_not_imported_eagerly():
    """The TYPE_CHECKING block does not run: a lazy name is not in the package
    namespace until first used."""
    code = ("import wavesync_motion as ws; print('Robot' in vars(ws), 'placo' in __import__('sys').modules); "
            "ws.Robot; print('Robot' in vars(ws))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False", "True"]
