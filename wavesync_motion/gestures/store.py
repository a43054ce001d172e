"""The gesture library store: the clips of one robot, their retrieval, and the library folder.

A library for one robot lives in ``library/<robot>/``: a ``manifest.json`` and one
``<label>.json`` per clip (format in ``docs/library.md``), written as canonical JSON
(:mod:`.canonical_json`). :class:`GestureLibrary` holds the clips (:class:`~.clip.Clip`),
retrieves one for a script's word (:meth:`GestureLibrary.find`: exact label, then
synonym, then tag, then the fallbacks of :mod:`.retrieval`, logged), and writes and
reads the folder (:meth:`~GestureLibrary.save`, :meth:`~GestureLibrary.load`,
:meth:`~GestureLibrary.default`, :meth:`~GestureLibrary.for_robot`). One clip is built
by :mod:`.clip_build`, a whole library by :func:`~.build.build_library`.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from .. import _paths
from .._errors import InputError, WavesyncError
from .._io import parse_json, read_json, staged_outputs, write_text_atomic
from ..mocap.smpl import is_robot_motion_file
from ..robot_model.model import Robot
from ..robot_model.profile import BUILTIN_ROBOTS, ROBOT_NAME_PATTERN, RobotProfile, profile_digest
from .canonical_json import dumps_json
from .clip import Clip
from .clip_build import build_clip, build_settings
from .errors import DemoRejected, UnknownGesture
from .location import build_command, default_folder
from .retrieval import DEFAULT_LABEL, SAME_TYPE_FALLBACK, requested_type, retrieval_key
from .sidecar import Sidecar

__all__ = ["FORMAT", "MANIFEST", "GestureLibrary"]

logger = logging.getLogger(__name__)

#: Format tag of ``manifest.json``; :meth:`GestureLibrary.load` refuses others.
FORMAT = "wavesync-library/1"
#: Name of the manifest inside a library folder.
MANIFEST = "manifest.json"


class GestureLibrary:
    """The clips of one robot, with retrieval by label, synonym and tag.

    Build one with :meth:`load` (a ``library/<robot>/`` folder), :meth:`default`
    (the shipped library) or :func:`~.build.build_library`.
    """

    def __init__(self, robot, clips: Iterable[Clip] = (), settings: Mapping[str, Any] | None = None,
                 inputs: Mapping[str, Any] | None = None):
        self.robot = robot
        self.settings: dict[str, Any] = dict(settings) if settings is not None else build_settings(robot)
        #: What a build read (see :func:`~.staleness.build_inputs`); None for a library assembled by hand.
        self.inputs: dict[str, Any] | None = dict(inputs) if inputs is not None else None
        self._clips: dict[str, Clip] = {}
        self._index: dict[tuple[str, bool], dict[str, str]] | None = None
        for clip in clips:
            self.add(clip)

    # ----------------------------------------------------------------- contents
    @property
    def labels(self) -> tuple[str, ...]:
        """Every clip label, sorted."""
        return tuple(sorted(self._clips))

    def __len__(self) -> int:
        return len(self._clips)

    def __iter__(self) -> Iterator[Clip]:
        return (self._clips[k] for k in self.labels)

    def __contains__(self, label: object) -> bool:
        return label in self._clips

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GestureLibrary):
            return NotImplemented
        return (self.robot.name == other.robot.name and self.labels == other.labels
                and all(self._clips[k] == other._clips[k] for k in self.labels))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"GestureLibrary({self.robot.name!r}, {len(self)} clips)"

    def add(self, clip: Clip) -> Clip:
        """Add a built clip; a label already present is :class:`DemoRejected` (``duplicate``)."""
        if clip.label in self._clips:
            other = self._clips[clip.label].record.get("source", {}).get("path", "?")
            raise DemoRejected(clip.record.get("source", {}).get("path", clip.label), "label",
                               f"duplicate label {clip.label!r} (already from {other})", "duplicate")
        if clip.robot.name != self.robot.name:
            raise InputError(clip.label, "robot", f"clip is for {clip.robot.name!r}, library for {self.robot.name!r}")
        self._clips[clip.label] = clip
        self._index = None
        return clip

    def add_demo(self, demo: str | os.PathLike, sidecar: Sidecar | Mapping[str, Any] | None = None,
                 retargeter=None) -> Clip:
        """Build and add a clip from a demonstration file (SMPL or robot space)."""
        if sidecar is not None and not isinstance(sidecar, Sidecar):
            sidecar = Sidecar.from_dict(sidecar, str(demo))
        self._check_new(sidecar, str(demo))
        clip, _ = build_clip(demo, self.robot, retargeter, sidecar=sidecar)
        return self.add(clip)

    def add_robot_clip(self, motion, sidecar: Sidecar | Mapping[str, Any] | str | os.PathLike) -> Clip:
        """Add a robot-space clip directly (no IK).

        Args:
            motion: a ``.npz`` path (``joint_names``, ``q`` (T, n) [rad], ``fps``
                [Hz]; validated with :func:`~.robot_motion.load_robot_motion`) or a
                :class:`~.robot_motion.RobotMotion`.
            sidecar: a :class:`Sidecar`, a sidecar mapping or a sidecar ``.toml`` path.

        Raises:
            DemoRejected: bad sidecar, duplicate label, unknown joints, frames outside
                the position limits (``limits``), infeasible motion.
        """
        if isinstance(sidecar, (str, os.PathLike)):
            sidecar = Sidecar.from_file(sidecar)
        elif not isinstance(sidecar, Sidecar):
            sidecar = Sidecar.from_dict(sidecar, "sidecar")
        if isinstance(motion, (str, os.PathLike)):
            self._check_new(sidecar, str(motion))
            try:
                robot_space = is_robot_motion_file(motion)
            except InputError as exc:
                raise DemoRejected(str(motion), exc.field or "file", exc.message, "load") from None
            if not robot_space:
                raise DemoRejected(str(motion), "q", "not a robot-space clip (needs joint_names, q, fps)", "load")
            clip, _ = build_clip(motion, self.robot, sidecar=sidecar)
        else:
            self._check_new(sidecar, getattr(motion, "source", "") or "<motion>")
            clip, _ = build_clip(None, self.robot, sidecar=sidecar, motion=motion)
        return self.add(clip)

    def _check_new(self, sidecar: Sidecar | None, src: str) -> None:
        if sidecar is not None and sidecar.label in self._clips:
            raise DemoRejected(src, "label", f"duplicate label {sidecar.label!r}", "duplicate")

    # ----------------------------------------------------------------- retrieval
    def get(self, label: str) -> Clip:
        """The clip of exactly ``label``; :class:`UnknownGesture` (a KeyError) lists the labels."""
        try:
            return self._clips[label]
        except (KeyError, TypeError):
            raise UnknownGesture(label, self.labels) from None

    def __getitem__(self, label: str) -> Clip:
        return self.get(label)

    _LEVELS = ("label", "synonym", "tag")

    def _build_index(self) -> dict[tuple[str, bool], dict[str, str]]:
        """Per (level, stemmed): normalized word -> label. Sorted labels: the first wins a shared word."""
        index: dict[tuple[str, bool], dict[str, str]] = {(h, st): {} for h in self._LEVELS for st in (False, True)}
        for label in self.labels:
            clip = self._clips[label]
            for how, words in (("label", [label]), ("synonym", clip.synonyms), ("tag", clip.tags)):
                for word in words:
                    for stem in (False, True):
                        key = retrieval_key(word, stem)
                        table = index[(how, stem)]
                        if key and table.setdefault(key, label) != label:
                            logger.debug("%s %r of %s also names %s; keeping %s", how, word, label, table[key],
                                         table[key])
        return index

    @property
    def default_label(self) -> str | None:
        """The fallback gesture: ``beat``, else the first clip of type beat, else None
        (a gesture of another type would say something the speech does not: no gesture)."""
        if not self._clips:
            raise UnknownGesture(DEFAULT_LABEL, ())
        return self.first_of_type("beat")

    def first_of_type(self, kind: str) -> str | None:
        """The label standing in for a missing gesture of type ``kind``: for beats
        :data:`~.retrieval.DEFAULT_LABEL` if present, else the first label (sorted) of that type;
        None when the library has none of that type."""
        if kind == "beat" and DEFAULT_LABEL in self._clips and self._clips[DEFAULT_LABEL].type == "beat":
            return DEFAULT_LABEL
        of_type = [c.label for c in self if c.type == kind]
        return of_type[0] if of_type else None

    def find(self, word: str | None) -> tuple[Clip | None, str]:
        """Retrieve a clip for a script's action word or phrase; never raises for a word.

        Order: exact label, synonym, tag; then, when nothing matches, a fallback that
        keeps the gesture's meaning (logged at info level; the pipeline records it in
        ``Plan.dropped`` and ``say``'s summary prints it):

        * a word naming a known gesture (:func:`~.retrieval.requested_type`: ``"point"``,
          ``"deictic"``, ``"beat"``, ``"small"``) of a type in
          :data:`~.retrieval.SAME_TYPE_FALLBACK` gets another clip of that type
          (:meth:`first_of_type`, ``how = "type"``), or no gesture if the library has
          none of that type (``(None, "none")``); a missing iconic or metaphoric
          gesture is no gesture. A missing beat is never replaced by an iconic
          gesture;
        * any other word gets the default beat (:attr:`default_label`,
          ``how = "fallback"``), or no gesture in a library without beats.

        At each level the unstemmed spelling is tried before the stemmed one, and the
        whole phrase before its single words, e.g.
        ``"Safety lines"`` → ``safety_line`` (label), ``"point at them"`` → ``point``.

        Returns:
            ``(clip, how)`` with ``how`` in :data:`~.retrieval.FIND_LEVELS`; ``clip`` is None only
            with ``how == "none"``.
        """
        if word is not None and not isinstance(word, str):
            word = str(word)
        if word is not None and word in self._clips:
            return self._clips[word], "label"
        if self._index is None:
            self._index = self._build_index()
        for how in self._LEVELS:
            for stem in (False, True):     # an exact spelling beats a stem match ("not" vs "note")
                key = retrieval_key(word or "", stem)
                tokens = key.split()
                table = self._index[(how, stem)]
                for cand in [key] + (tokens if len(tokens) > 1 else []):
                    if cand in table:
                        return self._clips[table[cand]], how
        kind = requested_type(word)
        if kind is not None:
            other = self.first_of_type(kind) if kind in SAME_TYPE_FALLBACK else None
            if other is None:
                logger.info("no gesture for %r (%s) in the library: no gesture", word, kind)
                return None, "none"
            logger.info("no gesture for %r; using %r, another %s", word, other, kind)
            return self._clips[other], "type"
        fallback = self.default_label
        if fallback is None:
            logger.info("no gesture for %r and no beat in the library: no gesture", word)
            return None, "none"
        logger.info("no gesture for %r; using the default %r", word, fallback)
        return self._clips[fallback], "fallback"

    def types(self) -> dict[str, str]:
        """``{label: gesture type}`` (``beat``, ``deictic``, ``iconic``, ``metaphoric``) for the scripter."""
        return {clip.label: clip.type for clip in self}

    def vocabulary(self) -> dict[str, list[str]]:
        """``{label: synonyms + tags}`` (order kept, duplicates dropped) for the offline scripter."""
        out = {}
        for clip in self:
            seen: dict[str, None] = {}
            for w in (*clip.synonyms, *clip.tags):
                seen.setdefault(w, None)
            out[clip.label] = list(seen)
        return out

    # ----------------------------------------------------------------- files
    def manifest(self) -> dict[str, Any]:
        """The manifest contents (clip files' sha256 included)."""
        clips = {}
        for clip in self:
            text = dumps_json(clip.to_dict())
            clips[clip.label] = {"file": f"{clip.label}.json", "sha256": hashlib.sha256(text.encode()).hexdigest(),
                                 "type": clip.type, "hands": clip.hands, "tags": list(clip.tags),
                                 "synonyms": list(clip.synonyms), "nominal_duration_s": clip.nominal_duration_s,
                                 "stroke_phase": clip.stroke_phase}
            retarget = clip.record.get("retarget") or {}
            if "similarity" in retarget:   # robots retargeted to their reach
                clips[clip.label]["similarity"] = retarget["similarity"]
                clips[clip.label]["workspace_scale"] = retarget["workspace_scale"]
        return {"format": FORMAT, "robot": self.robot.name, "profile_hash": self.robot.profile_hash,
                "joint_names": list(self.robot.joint_names), "default_label": self.default_label if clips else None,
                "settings": self.settings, "inputs": self.inputs, "clips": clips}

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``path/manifest.json`` and one ``<label>.json`` per clip, each atomically.

        Clip files go first and the manifest last, so a reader never sees a manifest
        naming a missing clip. Clip files of labels no longer in the library are removed.
        Same library → byte-identical files.

        Raises:
            InputError: the library has no clips (nothing is written: a library
                without clips is never valid).
        """
        folder = Path(path)
        if not self._clips:
            raise InputError(str(folder), "clips", f"the {self.robot.name} library has no clips; nothing written")
        manifest = self.manifest()
        # Every file is written in full before any is replaced (a failure leaves the
        # library as it was); then the clip files are renamed into place, the
        # manifest last.
        with staged_outputs(folder, replace=False) as staging:
            for clip in self:
                write_text_atomic(staging / f"{clip.label}.json", dumps_json(clip.to_dict()))
            for clip in self:
                os.replace(staging / f"{clip.label}.json", folder / f"{clip.label}.json")
        old = folder / MANIFEST
        stale: list[str] = []
        if old.is_file():
            try:
                stale = [v["file"] for k, v in json.loads(old.read_text())["clips"].items() if k not in self._clips]
            except (ValueError, KeyError, TypeError, AttributeError, RecursionError):
                stale = []
        write_text_atomic(old, dumps_json(manifest))
        for name in stale:  # clip files of labels no longer in the library
            target = folder / Path(name).name
            if target.is_file():
                target.unlink()
        return folder

    @classmethod
    def load(cls, path: str | os.PathLike, robot=None) -> GestureLibrary:
        """Load a library folder (or its ``manifest.json``).

        Validates the format version, the robot (name and joint names against
        ``robot``; when None, the manifest's built-in robot, or the profile beside a
        library in its :func:`~.location.default_folder` with the manifest's hash; a different
        profile hash is a warning: the library may be stale) and each clip file's sha256.
        """
        path = Path(path)
        folder = path.parent if path.is_file() else path
        mpath = folder / MANIFEST
        if not mpath.is_file():
            how = f"`{build_command(robot, folder)}`" if isinstance(robot, Robot) else "tools/build_library.py"
            raise InputError(str(mpath), "", f"library manifest not found (build it with {how})")
        manifest = read_json(mpath)
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            got = manifest.get("format") if isinstance(manifest, dict) else None
            raise InputError(str(mpath), "format", f"expected {FORMAT!r}, got {got!r} (rebuild the library)")
        for key, kind in (("robot", str), ("joint_names", list), ("clips", dict)):
            if key not in manifest:
                raise InputError(str(mpath), key, "missing")
            if not isinstance(manifest[key], kind):
                raise InputError(str(mpath), key, f"expected a {kind.__name__}, got {type(manifest[key]).__name__}")
        if robot is None:
            robot = _manifest_robot(folder, manifest, mpath)
        elif isinstance(robot, (str, os.PathLike)):
            robot = Robot.load(robot)
        if manifest["robot"] != robot.name:
            raise InputError(str(mpath), "robot", f"library built for {manifest['robot']!r}, not {robot.name!r}")
        if list(manifest["joint_names"]) != list(robot.joint_names):
            raise InputError(str(mpath), "joint_names", f"library joints {manifest['joint_names']} differ from "
                                                        f"{robot.name}'s {list(robot.joint_names)}")
        if manifest.get("profile_hash") != robot.profile_hash:
            logger.warning("%s: built for another version of the %s profile/URDF (hash %s..., now %s...); "
                           "rebuild with tools/build_library.py", mpath, robot.name,
                           str(manifest.get("profile_hash"))[:12], robot.profile_hash[:12])
        if not manifest["clips"]:
            raise InputError(str(mpath), "clips", "no clips (rebuild the library)")
        clips = []
        for label, entry in sorted(manifest["clips"].items()):
            if not isinstance(entry, dict) or not isinstance(entry.get("file"), str):
                raise InputError(str(mpath), f"clips.{label}.file", "missing or not a file name")
            cpath = folder / Path(entry["file"]).name
            try:
                text = cpath.read_text(encoding="utf-8")
            except FileNotFoundError:
                raise InputError(str(cpath), "", f"clip file of {label!r} named by the manifest is missing") from None
            if entry.get("sha256") and hashlib.sha256(text.encode()).hexdigest() != entry["sha256"]:
                raise InputError(str(cpath), "sha256", "does not match the manifest (edited by hand? rebuild)")
            data = parse_json(text, cpath)
            if not isinstance(data, dict):
                raise InputError(str(cpath), "", f"expected a JSON object, got {type(data).__name__}")
            clip = Clip(data, robot, source=str(cpath))
            if clip.label != label:
                raise InputError(str(cpath), "label", f"{clip.label!r} but the manifest says {label!r}")
            clips.append(clip)
        inputs = manifest.get("inputs")
        return cls(robot, clips, settings=manifest.get("settings"), inputs=inputs if isinstance(inputs, dict) else None)

    @classmethod
    def for_robot(cls, robot: Robot) -> GestureLibrary:
        """The library at ``robot``'s :func:`~.location.default_folder`.

        Raises:
            InputError: no library there, naming the folder tried, how to build it and
                ``--library`` for a library elsewhere.
        """
        folder = default_folder(robot)
        if not (folder / MANIFEST).is_file():
            raise InputError(str(folder), "", f"no gesture library for {robot.name!r} here (the default for "
                                              f"{robot.profile.path}); build it with `{build_command(robot, folder)}`"
                                              " or pass --library DIR")
        return cls.load(folder, robot)

    @classmethod
    def default(cls, robot: str = "g1") -> GestureLibrary:
        """The shipped library ``library/<robot>/`` (``robot`` is a robot name).

        Raises:
            InputError: not a valid robot name, or no library for it.
        """
        name = str(robot)
        if not ROBOT_NAME_PATTERN.fullmatch(name):
            raise InputError(name[:80], "robot", "not a valid robot name (lower-case letters, digits, '_', '-'); "
                                                 "pass --library DIR for a library elsewhere")
        return cls.load(_paths.child(_paths.data_dir("library"), name, what="robot"))


def _manifest_robot(folder: Path, manifest: Mapping[str, Any], mpath: Path) -> Robot:
    """The robot a library names, when none is given: a built-in robot, or the profile
    the library sits beside in its :func:`~.location.default_folder` (``X/library/<name>/`` of a
    profile ``X/*.toml`` named ``<name>`` whose profile + URDF hash is the manifest's;
    only that one is loaded).

    Raises:
        InputError: naming the manifest, with ``--robot`` to pass.
    """
    name, recorded = manifest["robot"], manifest.get("profile_hash")
    builtin = Robot.load(name) if name in BUILTIN_ROBOTS else None
    if builtin is not None and builtin.profile_hash == recorded:
        return builtin
    here = folder.resolve()
    if here.name == name and here.parent.name == "library" and isinstance(recorded, str):
        for candidate in sorted(here.parent.parent.glob("*.toml")):
            try:
                profile = RobotProfile.from_file(candidate)
                digest = profile_digest(profile)
            except (WavesyncError, OSError):
                continue
            if profile.name == name and digest == recorded:
                return Robot.load(candidate)
    if builtin is not None:   # a stale built-in library: load() warns about the hash
        return builtin
    raise InputError(str(mpath), "robot", f"built for {str(name)[:80]!r}, which is not a built-in robot and has no "
                                          "profile with the library's hash beside it; pass its profile "
                                          "(--robot PROFILE.toml)")
