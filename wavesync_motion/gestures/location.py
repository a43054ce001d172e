"""Where a robot's gesture library lives by default, and the command that (re)builds it there.

A profile in the project's ``robots/`` folder has its library in the project's
``library/<name>/``; any other profile has it in ``library/<name>/`` beside the
profile file (:func:`default_folder`). :func:`build_command` is the
``tools/build_library.py`` command line that error and stale-library messages print.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from .. import _paths
from .._errors import InputError

if TYPE_CHECKING:
    from ..robot_model.model import Robot

__all__ = ["build_command", "default_folder"]


def default_folder(robot: Robot) -> Path:
    """Where ``robot``'s gesture library is by default (``build_library.py --out``'s and
    ``say``/``schedule --library``'s default).

    A profile in the project's ``robots/`` folder (a built-in robot, or one added
    there) has its library in the project's ``library/<name>/``; a profile anywhere
    else has it in ``library/<name>/`` next to the profile file, so a robot kept
    outside the checkout (its profile, URDF, curated pairs and library in one folder)
    never writes into the checkout, and two robots in one folder do not collide.
    """
    profile_dir = robot.profile.path.resolve().parent
    try:
        in_project = profile_dir == _paths.data_dir("robots").resolve()
    except InputError:  # no checkout and no $WAVESYNC_DATA: every profile is "elsewhere"
        in_project = False
    if in_project:
        return _paths.child(_paths.data_dir("library"), robot.name, what="robot")
    return profile_dir / "library" / robot.name


def build_command(robot: Robot, folder: str | os.PathLike | None = None) -> str:
    """The ``tools/build_library.py`` command line that (re)builds ``robot``'s library
    into ``folder`` (default :func:`default_folder`): a profile ``robots/<name>.toml``
    is named (``--robot g1``), any other is given by its path with an explicit ``--out``."""
    by_name = _is_project_profile(robot)
    command = f"python tools/build_library.py --robot {robot.name if by_name else robot.profile.path}"
    folder = default_folder(robot) if folder is None else Path(folder)
    if not by_name or folder.resolve() != default_folder(robot).resolve():
        command += f" --out {folder}"
    return command


def _is_project_profile(robot: Robot) -> bool:
    """Whether ``--robot <name>`` loads ``robot``'s profile (it is ``robots/<name>.toml``)."""
    try:
        return robot.profile.path.resolve() == (_paths.data_dir("robots") / f"{robot.name}.toml").resolve()
    except InputError:
        return False
