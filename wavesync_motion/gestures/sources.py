"""How a library names a demonstration's file: relative to the project, never absolute.

A clip file records its source relative to ``$WAVESYNC_DATA`` or the project
checkout, else by its file name only (:func:`relative_source`), so the files do not
depend on the machine that built them; messages name a file inside the project the
same way, any other as given (:func:`display_path`).
"""
from __future__ import annotations

import os
from pathlib import Path

from .. import _paths

__all__ = ["display_path", "relative_source"]


def _project_relative(path: str | os.PathLike) -> str | None:
    """``path`` relative to ``$WAVESYNC_DATA`` or the project checkout (POSIX), or None."""
    resolved = Path(path).resolve()
    roots = [Path(os.environ["WAVESYNC_DATA"])] if os.environ.get("WAVESYNC_DATA") else []
    project = _paths.project_root()
    if project is not None:
        roots.append(project)
    for root in roots:
        try:
            return resolved.relative_to(root.resolve()).as_posix()
        except ValueError:
            continue
    return None


def relative_source(path: str | os.PathLike) -> str:
    """What a clip file records as its source: project-relative, else the file name only
    (never an absolute path: the files must not depend on the machine)."""
    return _project_relative(path) or Path(path).name


def display_path(path: str | os.PathLike) -> str:
    """``path`` for messages: project-relative when inside the project, else as given."""
    return _project_relative(path) or str(path)
