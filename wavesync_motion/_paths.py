"""Where the project's top-level data folders (`robots/`, `library/`, `retarget/`) live.

The folders are part of the project, not of the Python package (they are data users
edit and rebuild, not code). They are found, in order:

1. under ``$WAVESYNC_DATA`` if that environment variable is set;
2. in the project checkout that holds the package (an editable install, the
   documented way to install): the nearest ancestor of the package folder whose
   ``pyproject.toml`` names ``wavesync-motion``.

example-robot-data 6.0 has no Python module: its robots live under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots/`` and URDF
``package://`` paths resolve against ``<site-packages>/cmeel.prefix/share``.
"""
from __future__ import annotations

import functools
import os
import sysconfig
from pathlib import Path

from ._errors import InputError

PROJECT_NAME = "wavesync-motion"


def child(root: str | os.PathLike, name: str, *, what: str = "name") -> Path:
    """``root / name``, checked to stay inside ``root`` once resolved (no ``..``, no
    absolute part, no symlink out of it).

    Raises:
        InputError: naming ``what`` when the path would leave ``root``.
    """
    base = Path(root).resolve()
    path = (base / name).resolve()
    if path == base or base not in path.parents:
        raise InputError(str(name)[:200], what, f"must name a file or folder inside {base}")
    return path


@functools.cache
def project_root() -> Path | None:
    """The checkout holding this package, or None for a non-editable install."""
    here = Path(__file__).resolve().parent
    for folder in here.parents:
        pyproject = folder / "pyproject.toml"
        if pyproject.is_file() and f'name = "{PROJECT_NAME}"' in pyproject.read_text(encoding="utf-8"):
            return folder
    return None


def data_dir(name: str) -> Path:
    """The top-level data folder ``name`` (``"robots"``, ``"library"``, ``"retarget"``)."""
    env = os.environ.get("WAVESYNC_DATA")
    roots = [Path(env)] if env else []
    root = project_root()
    if root is not None:
        roots.append(root)
    for base in roots:
        if (base / name).is_dir():
            return base / name
    raise InputError(name, "", f"data folder not found (looked in {', '.join(map(str, roots)) or 'nothing'}; "
                               "install with `pip install -e .` from a checkout or set WAVESYNC_DATA)")


@functools.cache
def cmeel_share() -> Path:
    """``<site-packages>/cmeel.prefix/share``: where example-robot-data's files live."""
    candidates = [Path(sysconfig.get_paths()["purelib"]), Path(sysconfig.get_paths()["platlib"])]
    try:
        import pinocchio

        candidates += [p for p in Path(pinocchio.__file__).resolve().parents if (p / "cmeel.prefix").is_dir()]
    except Exception:  # pragma: no cover - pinocchio is a dependency
        pass
    for site in candidates:
        share = site / "cmeel.prefix" / "share"
        if (share / "example-robot-data").is_dir():
            return share
    raise InputError("example-robot-data", "", "not installed: cmeel.prefix/share/example-robot-data not found "
                                               "in site-packages (pip install example-robot-data)")
