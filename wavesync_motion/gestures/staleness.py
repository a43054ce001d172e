"""Whether a library is what building it now gives: its recorded inputs, and a numeric comparison.

A build records what it read in the manifest's ``inputs`` (:func:`build_inputs`:
:data:`BUILD_VERSION`, the profile + URDF hash, the settings' hash, one hash per
demonstration and sidecar); :func:`library_staleness` compares them with the current
files without building, and :func:`stale_message` says how to rebuild.
:func:`compare_libraries` compares two built libraries field by field within
:mod:`~wavesync_motion.numerics`' tolerance (docs/determinism.md).
"""
from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import _paths
from .._errors import InputError
from ..numerics import ATOL, ROLLOUT_ATOL_RAD, close, compare_records
from ..robot_model.model import Robot
from .canonical_json import dumps_json
from .clip_build import FEASIBILITY_RATE_HZ, build_settings
from .dmp import DMP
from .location import build_command
from .store import MANIFEST, GestureLibrary

__all__ = [
    "BUILD_VERSION",
    "build_inputs",
    "compare_libraries",
    "demo_files",
    "library_staleness",
    "stale_message",
]

#: Version of the build algorithm (retargeting, DMP fit, durations, stroke detection).
#: Recorded in the manifest's ``inputs``; bump it whenever a change to the code
#: changes what a build writes, so committed libraries are known to be stale.
BUILD_VERSION = 4


def demo_files(demos: str | os.PathLike | Sequence[str | os.PathLike] | None) -> list[Path]:
    """The ``.npz`` demonstrations a build reads, sorted."""
    if demos is None:
        demos = _paths.data_dir("retarget") / "demos"
    if isinstance(demos, (str, os.PathLike)) and Path(demos).is_dir():
        return sorted(Path(demos).glob("*.npz"))
    if isinstance(demos, (str, os.PathLike)):
        return [Path(demos)]
    return sorted(Path(p) for p in demos)


def build_inputs(robot, demos: Sequence[str | os.PathLike], settings: Mapping[str, Any]) -> dict[str, Any]:
    """What a build depends on, as hashes of its inputs (never of its float outputs).

    Returns:
        ``{"build_version", "profile_hash", "settings_sha256", "demos": {file name:
        sha256 of the .npz bytes, a zero byte and the .toml sidecar's bytes}}``.
        Two builds with equal inputs produce libraries equal within
        :mod:`~wavesync_motion.numerics`' tolerance on any CPU (byte-identical on one).
    """
    files = {}
    for f in sorted(Path(p) for p in demos):
        h = hashlib.sha256(f.read_bytes() if f.is_file() else b"")
        sidecar = f.with_suffix(".toml")
        h.update(b"\0" + (sidecar.read_bytes() if sidecar.is_file() else b""))
        files[f.name] = h.hexdigest()
    return {"build_version": BUILD_VERSION, "profile_hash": robot.profile_hash,
            "settings_sha256": hashlib.sha256(dumps_json(settings).encode()).hexdigest(), "demos": files}


def library_staleness(folder: str | os.PathLike, robot=None,
                      demos: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
                      options=None) -> list[str]:
    """Why the library in ``folder`` is not what building ``demos`` for ``robot`` gives.

    Compares the manifest's recorded :func:`build_inputs` with the current ones: the
    build version, the profile + URDF hash, the settings and every demonstration and
    sidecar (added, removed or changed). No build is run.

    Args:
        folder: a ``library/<robot>/`` folder.
        robot: a :class:`~.model.Robot`, a name or a profile path (default: the manifest's).
        demos: the demonstrations (default ``retarget/demos``).
        options: the :class:`~.retargeting.RetargetOptions` of the build.

    Returns:
        one line per reason; empty when the library is current.
    """
    folder = Path(folder)
    try:
        manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return [f"{folder / MANIFEST}: missing or not valid JSON"]
    if not isinstance(manifest, dict):
        return [f"{folder / MANIFEST}: not a JSON object"]
    if robot is None:
        robot = Robot.load(manifest.get("robot", "g1"))
    elif isinstance(robot, (str, os.PathLike)):
        robot = Robot.load(robot)
    recorded = manifest.get("inputs")
    if not isinstance(recorded, dict):
        return [f"{folder / MANIFEST}: no recorded build inputs (built by an older version)"]
    current = build_inputs(robot, demo_files(demos), build_settings(robot, options))
    reasons = []
    if recorded.get("build_version") != current["build_version"]:
        reasons.append(f"build version {recorded.get('build_version')} -> {current['build_version']}")
    if recorded.get("profile_hash") != current["profile_hash"]:
        reasons.append(f"the {robot.name} profile or URDF changed")
    if recorded.get("settings_sha256") != current["settings_sha256"]:
        reasons.append("the build settings changed")
    old, new = recorded.get("demos") or {}, current["demos"]
    for name in sorted(set(old) | set(new)):
        if name not in new:
            reasons.append(f"demonstration {name} was removed")
        elif name not in old:
            reasons.append(f"demonstration {name} was added")
        elif old[name] != new[name]:
            reasons.append(f"demonstration {name} (or its sidecar) changed")
    return reasons


def stale_message(folder: str | os.PathLike, robot: str | Robot, reasons: Sequence[str]) -> str:
    """The one-line message of a stale library: where, why (the first reasons), how to
    rebuild (``robot``: a :class:`Robot` gives the exact :func:`~.location.build_command`)."""
    shown = "; ".join(reasons[:5]) + (f"; and {len(reasons) - 5} more" if len(reasons) > 5 else "")
    command = build_command(robot, folder) if isinstance(robot, Robot) else \
        f"python tools/build_library.py --robot {robot}"
    return f"{folder} is stale ({shown}): rerun {command}"


def _compare_dmps(a: Mapping[str, Any], b: Mapping[str, Any], path: str) -> list[str]:
    """Two stored DMPs are equal when their rollouts are (weights of a well-conditioned
    fit still differ in digits that do not move the rollout; docs/determinism.md)."""
    try:
        da, db = DMP.from_dict(a, path), DMP.from_dict(b, path)
    except InputError as exc:
        return [f"{path}: {exc}"]
    if da.weights.shape != db.weights.shape:
        return [f"{path}.weights: shape {da.weights.shape} vs {db.weights.shape}"]
    if not close(da.duration_s, db.duration_s, ATOL, 0.0):
        return [f"{path}.duration_s: {da.duration_s!r} vs {db.duration_s!r}"]
    t = np.linspace(0.0, min(da.duration_s, db.duration_s), int(np.ceil(da.duration_s * FEASIBILITY_RATE_HZ)) + 1)
    qa, qb = da.rollout(t, derivatives=False).q, db.rollout(t, derivatives=False).q
    worst = float(np.max(np.abs(qa - qb), initial=0.0))
    return [] if worst <= ROLLOUT_ATOL_RAD else [f"{path}: rollouts differ by {worst:.3g} rad"]


def compare_libraries(a: GestureLibrary, b: GestureLibrary) -> list[str]:
    """Differences between two libraries beyond :mod:`~wavesync_motion.numerics`' tolerance.

    Every field of every clip and of the manifest is compared (numbers within the
    tolerance, everything else exactly); DMPs are compared by their rollouts at
    :data:`~.clip_build.FEASIBILITY_RATE_HZ`. The manifest's per-file ``sha256`` entries are
    integrity checks of the float text and are not compared.

    Returns:
        one line per difference (``"<label>.json: keyframes[3][2]: ..."``); empty when equal.
    """
    out = []
    ignore = frozenset(f"clips.{label}.sha256" for label in set(a.labels) | set(b.labels))
    out += [f"{MANIFEST}: {d}" for d in compare_records(a.manifest(), b.manifest(), ignore=ignore)]
    for label in sorted(set(a.labels) & set(b.labels)):
        out += [f"{label}.json: {d}" for d in compare_records(a.get(label).to_dict(), b.get(label).to_dict(),
                                                              special={"dmp": _compare_dmps})]
    return out
