"""The gesture library: retargeted demonstrations encoded as DMPs, with metadata.

A library for one robot lives in ``library/<robot>/``: a ``manifest.json`` and one
``<label>.json`` per clip (format in ``docs/library.md``). A :class:`Clip` holds the
gesture's meaning (label, type, tags, synonyms, hands), its raw retargeted joint
trajectory (:attr:`Clip.keyframes`), its DMP, the stroke phase φ, the nominal
duration and the TOPP-RA minimum duration of its nominal path.

Building a clip (:func:`build_clip`):

1. the sidecar ``<demo>.toml`` is validated (:class:`Sidecar`);
2. an SMPL demonstration is retargeted with PlaCo IK (a robot-space clip is loaded
   as is); a hand error above :data:`UNREACHABLE_HAND_ERROR_FRACTION` of the arm
   length, a joint-limit excursion or a self-collision rejects it (on a robot
   retargeted to its reach, after scaling the gesture down, and also a hand-path
   similarity below :data:`MIN_SIMILARITY`);
3. a DMP is fitted to the joint trajectory (:meth:`~.dmp.DMP.fit`);
4. φ is detected as the frame of greatest hand excursion from the first (rest)
   frame, unless the sidecar's ``stroke_s`` overrides it;
5. the nominal duration is the demonstration's, stretched if needed so that the
   nominal DMP rollout respects the velocity/acceleration limits
   (:func:`nominal_duration`).

:func:`build_library` builds a folder of demonstrations over a process pool;
rejected demonstrations come back as :class:`Rejection` with a one-line reason.

Retrieval (:meth:`GestureLibrary.find`): exact label, then synonym, then tag, then
the default beat gesture (logged); words are normalized (case, punctuation, simple
plural/-ing/-ed stemming) and multi-word phrases match labels with underscores.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import json
import logging
import math
import multiprocessing
import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import _paths
from .._errors import InfeasibleGesture, InputError, WavesyncError
from .._io import parse_json, read_json, staged_outputs, write_text_atomic
from ..checks.feasibility import DEFAULT_LIMIT_MARGIN, position_report
from ..mocap.retargeting import (
    REACH_REPORT_FIELDS,
    TORQUE_FIELDS,
    WORKSPACE_SCALES,
    Retargeter,
    RetargetOptions,
    RobotMotion,
    arm_length,
    describe_limits,
    fits_to_reach,
    load_robot_motion,
    motion_limits,
    size_scaling,
)
from ..mocap.retargeting import UNREACHABLE_HAND_ERROR_FRACTION as _UNREACHABLE_FRACTION
from ..mocap.smpl import is_robot_motion_file, load_amass
from ..numerics import ATOL, ROLLOUT_ATOL_RAD, close, compare_records
from ..planning.compose import DMPMotion, JointLimits
from ..robot_model.robot import Robot
from .dmp import DMP, SMOOTH_FIT_N_BASIS, SMOOTH_FIT_RIDGE_RANGE, Modulation
from .preparation import POSITION_MARGIN_RAD, PreparedGesture, cap_style, path_bounds, prepare, resolve_style
from .style import Style

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "CLIP_FORMAT",
    "FORMAT",
    "Clip",
    "ClipRollout",
    "DemoRejected",
    "GestureLibrary",
    "Rejection",
    "Sidecar",
    "UnknownGesture",
    "build_clip",
    "build_inputs",
    "build_library",
    "build_command",
    "compare_libraries",
    "default_folder",
    "library_staleness",
    "retrieval_key",
    "stale_message",
]

logger = logging.getLogger(__name__)

#: Version of the build algorithm (retargeting, DMP fit, durations, stroke detection).
#: Recorded in the manifest's ``inputs``; bump it whenever a change to the code
#: changes what a build writes, so committed libraries are known to be stale.
BUILD_VERSION = 4

#: Format tag of ``manifest.json``; :meth:`GestureLibrary.load` refuses others.
FORMAT = "wavesync-library/1"
#: Format tag of a clip file.
CLIP_FORMAT = "wavesync-clip/1"
#: Name of the manifest inside a library folder.
MANIFEST = "manifest.json"

GESTURE_TYPES = ("beat", "deictic", "iconic", "metaphoric")
HANDS = ("left", "right", "both")
#: Label of the fallback gesture (else the first clip of type ``beat``, else none).
DEFAULT_LABEL = "beat"

#: Gesture types whose clips may stand in for each other when the library lacks the
#: requested one: any beat marks the rhythm, any deictic points. An iconic or
#: metaphoric clip carries its own meaning (``small`` vs ``big``, ``stop`` vs
#: ``hello``): a missing one is no gesture, not another of its type.
SAME_TYPE_FALLBACK = ("beat", "deictic")

#: How :meth:`GestureLibrary.find` found a clip: the first three retrieve the word;
#: ``fallback`` is the default beat for a word naming no known gesture; ``type`` is
#: another clip of the type of a known gesture the library lacks; ``none`` means no
#: gesture (the clip is None).
FIND_LEVELS = ("label", "synonym", "tag", "fallback", "type", "none")


def requested_type(word: str | None) -> str | None:
    """The gesture type a script's action asks for, when it names a known gesture: a
    type name itself (``"deictic"``) or a label of the default vocabulary
    (:data:`~wavesync_motion.scripting.vocabulary.DEFAULT_TYPES`: ``"point"`` -> ``"deictic"``,
    ``"beat"`` -> ``"beat"``); None for any other word."""
    from ..scripting.vocabulary import DEFAULT_TYPES

    if word is None:
        return None
    key = str(word).strip().lower()
    if key in GESTURE_TYPES:
        return key
    return DEFAULT_TYPES.get(key)

SIGNIFICANT_DIGITS = 9
"""Floats are rounded to this many significant digits before they are written, so
BLAS/platform noise in the last bits does not change the files (float64 carries
~16; 9 keep sub-nanoradian angles)."""

UNREACHABLE_HAND_ERROR_FRACTION = _UNREACHABLE_FRACTION
"""A demonstration is unreachable when the 95th percentile of the IK hand position
error exceeds this fraction of the robot's arm length (shoulder to hand at the
T-pose): 61 mm on the G1 (0.41 m arm), 95 mm on Talos (0.63 m), 44 mm on iCub
(0.29 m). Above it the hand misses the gesture's shape (e.g. ``think`` on Talos ends
16 cm from the chin). On a robot retargeted to its reach the error is against the
scaled-down targets (:data:`~.retargeting.WORKSPACE_SCALES`)."""

MIN_SIMILARITY = 0.8
"""On a robot retargeted to its reach, a clip whose hand paths correlate with the
demonstration's less than this (:func:`~.retargeting.path_similarity`) is rejected as
``dissimilar``: its shape is not the gesture's any more."""

NOMINAL_DURATION_MARGIN = 0.05
"""Relative margin on the feasibility bounds when a clip is too fast for the robot
and its nominal duration is stretched (:func:`nominal_duration`)."""

FEASIBILITY_RATE_HZ = 200.0
"""Rate [Hz] at which a clip's nominal rollout is checked against the position
limits and two builds' rollouts are compared (twice the control rate)."""

STROKE_PHASE_BOUNDS = (0.05, 0.95)
"""A detected stroke phase is clipped into this range (a DMP's stroke must lie
strictly inside the clip); a sidecar's ``stroke_s`` must lie strictly inside the clip."""

#: A stroke detected from the demonstration starts at the first frame whose hand
#: excursion is within this distance [m] of the greatest (0.1 mm: far above the
#: micrometre differences between CPUs, far below any visible stroke).
STROKE_HOLD_TOLERANCE_M = 1e-4
_LABEL_RE = re.compile(r"^[a-z0-9][a-z0-9_]*$")
#: Rate [Hz] (over the nominal duration) at which a clip's DMP rollout is checked
#: for self-collision at build time.
CLEARANCE_RATE_HZ = 50.0

#: Labels whose clip file name is taken by the library itself.
RESERVED_LABELS = frozenset({"manifest"})
_SIDECAR_FIELDS = ("label", "type", "hands", "stroke_s", "tags", "synonyms", "description")


# --------------------------------------------------------------------------- errors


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


@dataclasses.dataclass(frozen=True)
class Rejection:
    """A demonstration the build rejected: its file, the reason kind and the message."""

    source: str
    kind: str
    message: str


# --------------------------------------------------------------------------- helpers


def _round(obj: Any, digits: int = SIGNIFICANT_DIGITS) -> Any:
    """``obj`` with every float rounded to ``digits`` significant digits (JSON-able)."""
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if not math.isfinite(x):
            raise ValueError(f"non-finite value {x!r} cannot be written")
        x = float(f"{x:.{digits}g}")
        return 0.0 if x == 0 else x
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _round(obj.tolist(), digits)
    if isinstance(obj, Mapping):
        return {str(k): _round(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_round(v, digits) for v in obj]
    return obj


def _dumps(obj: Any, indent: int = 0) -> str:
    """Deterministic JSON: sorted keys, one key per line, lists of numbers on one line.

    (``json.dumps(indent=2)`` puts every number of a joint trajectory on its own line.)
    """
    pad = "  " * (indent + 1)
    if isinstance(obj, Mapping):
        if not obj:
            return "{}"
        items = [f"{pad}{json.dumps(k)}: {_dumps(obj[k], indent + 1)}" for k in sorted(obj)]
        return "{\n" + ",\n".join(items) + "\n" + "  " * indent + "}"
    if isinstance(obj, list):
        if all(not isinstance(v, (Mapping, list)) for v in obj):
            return json.dumps(obj, allow_nan=False)
        return "[\n" + ",\n".join(pad + _dumps(v, indent + 1) for v in obj) + "\n" + "  " * indent + "]"
    return json.dumps(obj, allow_nan=False)


def dumps_json(obj: Any) -> str:
    """The bytes a library file holds for ``obj``: rounded floats, sorted keys, newline at end."""
    return _dumps(_round(obj)) + "\n"


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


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


def _relative_source(path: str | os.PathLike) -> str:
    """What a clip file records as its source: project-relative, else the file name only
    (never an absolute path: the files must not depend on the machine)."""
    return _project_relative(path) or Path(path).name


def _display_path(path: str | os.PathLike) -> str:
    """``path`` for messages: project-relative when inside the project, else as given."""
    return _project_relative(path) or str(path)


_WORD_RE = re.compile(r"[a-z0-9]+")


def _stem(token: str) -> str:
    """Crude English stemming shared by the index and the queries (consistency over accuracy).

    Strips one of ``-ies`` (→ y), ``-ing``, ``-ed``, ``-es`` (after s/sh/ch/x/z), ``-s``;
    undoubles a final consonant (``stopping`` → ``stop``); drops a final silent ``e``
    (``wave``, ``waves``, ``waving``, ``waved`` → ``wav``).
    """
    t = token
    if len(t) > 4 and t.endswith("ies"):
        return t[:-3] + "y"
    if len(t) > 5 and t.endswith("ing"):
        t = t[:-3]
    elif len(t) > 4 and t.endswith("ed") and not t.endswith("eed"):
        t = t[:-2]
    elif len(t) > 4 and re.search(r"(ss|sh|ch|x|z)es$", t):
        t = t[:-2]
    elif len(t) > 3 and t.endswith("s") and not t.endswith(("ss", "us", "is")):
        t = t[:-1]
    if len(t) > 3 and t[-1] == t[-2] and t[-1] not in "aeiouls":   # stopp -> stop
        t = t[:-1]
    if len(t) > 3 and t.endswith("e") and not t.endswith("ee"):
        t = t[:-1]
    return t


def retrieval_key(text: str, stem: bool = True) -> str:
    """Retrieval key of a word or phrase: lower case, punctuation and ``_`` as spaces,
    each word stemmed unless ``stem`` is False (``"Safety-Lines!"`` and ``"safety_line"``
    → ``"safety lin"``)."""
    words = _WORD_RE.findall(str(text).lower().replace("_", " "))
    return " ".join(_stem(t) for t in words) if stem else " ".join(words)


# --------------------------------------------------------------------------- sidecar


@dataclasses.dataclass(frozen=True)
class Sidecar:
    """What a demonstration means (its ``.toml`` sidecar, see retarget/demos/README.md).

    Attributes:
        label: unique clip label, ``[a-z0-9_]`` (what a script's action names).
        type: ``beat``, ``deictic``, ``iconic`` or ``metaphoric``.
        hands: ``left``, ``right`` or ``both``: the hand(s) that carry the gesture.
        tags: semantic tags.
        synonyms: words and phrases that retrieve the clip.
        stroke_s: stroke instant [s] from the clip start, or None (detected).
    """

    label: str
    type: str
    hands: str
    tags: tuple[str, ...] = ()
    synonyms: tuple[str, ...] = ()
    stroke_s: float | None = None

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> Sidecar:
        """Read and validate a sidecar ``.toml``; a bad one is :class:`DemoRejected` (``sidecar``)."""
        path = Path(path)
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DemoRejected(_display_path(path), "", "sidecar not found (every demonstration needs a .toml "
                                                        "beside it)", "sidecar") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise DemoRejected(_display_path(path), "", f"not valid TOML ({exc})", "sidecar") from None
        return cls.from_dict(raw, _display_path(path))

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], source: str = "sidecar") -> Sidecar:
        """Validate a sidecar mapping; errors are :class:`DemoRejected` (kind ``sidecar``)."""
        def bad(field: str, msg: str) -> DemoRejected:
            return DemoRejected(source, field, msg, "sidecar")

        if not isinstance(raw, Mapping):
            raise bad("", f"expected a table, got {type(raw).__name__}")
        unknown = sorted(set(raw) - set(_SIDECAR_FIELDS))
        if unknown:
            raise bad(unknown[0], f"unknown field (known: {', '.join(_SIDECAR_FIELDS)})")
        for field in ("label", "type", "hands"):
            if field not in raw:
                raise bad(field, "missing")
            if not isinstance(raw[field], str):
                raise bad(field, f"expected a string, got {type(raw[field]).__name__} {raw[field]!r}")
        label = raw["label"]
        if not _LABEL_RE.match(label):
            raise bad("label", f"expected lower-case letters, digits and '_', got {label!r}")
        if label in RESERVED_LABELS:
            raise bad("label", f"{label!r} is reserved (its clip file would be the library's {label}.json)")
        if raw["type"] not in GESTURE_TYPES:
            raise bad("type", f"unknown type {raw['type']!r}; expected one of {', '.join(GESTURE_TYPES)}")
        if raw["hands"] not in HANDS:
            raise bad("hands", f"unknown hands {raw['hands']!r}; expected one of {', '.join(HANDS)}")
        words = {}
        for field in ("tags", "synonyms"):
            value = raw.get(field, [])
            if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
                raise bad(field, f"expected a list of non-empty strings, got {value!r}")
            words[field] = tuple(value)
        if not isinstance(raw.get("description", ""), str):
            raise bad("description", f"expected a string, got {raw['description']!r}")
        stroke = raw.get("stroke_s")
        if stroke is not None:
            if isinstance(stroke, bool) or not isinstance(stroke, (int, float)) or not math.isfinite(stroke) \
                    or stroke <= 0:
                raise bad("stroke_s", f"expected a positive number of seconds, got {stroke!r}")
            stroke = float(stroke)
        return cls(label=label, type=raw["type"], hands=raw["hands"], tags=words["tags"],
                   synonyms=words["synonyms"], stroke_s=stroke)

    def to_dict(self) -> dict[str, Any]:
        """The sidecar's fields as written into a clip file (``stroke_s`` only when given)."""
        d: dict[str, Any] = {"label": self.label, "type": self.type, "hands": self.hands, "tags": list(self.tags),
             "synonyms": list(self.synonyms)}
        if self.stroke_s is not None:
            d["stroke_s"] = self.stroke_s
        return d


# --------------------------------------------------------------------------- clip


@dataclasses.dataclass(frozen=True)
class ClipRollout:
    """A styled DMP rollout of a clip.

    Attributes:
        t_s: sample times [s] from the gesture start, shape (n_steps,).
        q: positions [rad], shape (n_steps, n_joints).
        qd: velocities [rad/s], shape (n_steps, n_joints).
        qdd: accelerations [rad/s²], shape (n_steps, n_joints).
        duration_s: rollout duration D [s].
        tau: DMP time scale ``D / clip.nominal_duration_s``.
        stroke_time_s: stroke instant φ·D [s] from the start.
        style: the style applied (after :meth:`Clip.capped_style`).
        velocity_ratio: max |qd| / velocity limit over joints and samples.
        acceleration_ratio: max |qdd| / acceleration limit.
    """

    t_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    duration_s: float
    tau: float
    stroke_time_s: float
    style: Style
    velocity_ratio: float
    acceleration_ratio: float

    @property
    def feasible(self) -> bool:
        """Within the velocity and acceleration limits (positions always are)."""
        return self.velocity_ratio <= 1.0 and self.acceleration_ratio <= 1.0


class Clip:
    """One gesture of a library (immutable; arrays read-only).

    Attributes:
        label, type, hands, tags, synonyms: the sidecar's meaning.
        robot: the :class:`~.robot.Robot` whose limits its rollouts honour.
        joint_names: joint order of every array, = ``robot.joint_names``.
        fps: frame rate of :attr:`keyframes` [Hz].
        keyframes: the raw retargeted trajectory, shape (n_frames, n_joints) [rad]
            (for the ``no_dmp`` ablation and audits).
        dmp: the DMP, with ``dmp.duration_s == nominal_duration_s``.
        demo_duration_s: duration of the demonstration [s].
        nominal_duration_s: nominal DMP duration [s] (see :func:`nominal_duration`).
        stroke_phase: φ in (0, 1), the stroke instant as a fraction of the duration.
        stroke_source: ``"sidecar"`` (``stroke_s``) or ``"detected"``.
        topp_min_duration_s: TOPP-RA minimum duration [s] of the nominal path.
        record: everything else the clip file holds (reports, source hash), as a mapping.
    """

    def __init__(self, data: Mapping[str, Any], robot, source: str = "clip"):
        d = dict(data)
        if d.get("format") != CLIP_FORMAT:
            raise InputError(source, "format", f"expected {CLIP_FORMAT!r}, got {d.get('format')!r}")
        try:
            meaning = Sidecar.from_dict({k: d[k] for k in ("label", "type", "hands", "tags", "synonyms")}, source)
            self.label, self.type, self.hands = meaning.label, meaning.type, meaning.hands
            self.tags, self.synonyms = meaning.tags, meaning.synonyms
            self.joint_names = tuple(d["joint_names"])
            self.fps = float(d["fps"])
            kf = np.array(d["keyframes"], dtype=float)
            self.dmp = DMP.from_dict(d["dmp"], source=source)
            self.demo_duration_s = float(d["demo_duration_s"])
            self.nominal_duration_s = float(d["nominal_duration_s"])
            self.topp_min_duration_s = float(d["topp_min_duration_s"])
            self.stroke_phase = float(d["stroke"]["phase"])
            self.stroke_source = str(d["stroke"]["source"])
        except KeyError as exc:
            raise InputError(source, str(exc.args[0]), "missing") from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(source, "", f"malformed clip ({exc})") from None
        if self.joint_names != tuple(robot.joint_names):
            raise InputError(source, "joint_names", f"clip joints {list(self.joint_names)} differ from "
                                                    f"{robot.name}'s {list(robot.joint_names)}")
        if kf.ndim != 2 or kf.shape[1] != len(self.joint_names) or kf.shape[0] < 4:
            raise InputError(source, "keyframes", f"expected shape (n_frames >= 4, {len(self.joint_names)}), "
                                                  f"got {kf.shape}")
        if not 0.0 < self.stroke_phase < 1.0:
            raise InputError(source, "stroke.phase", f"expected in (0, 1), got {self.stroke_phase}")
        if abs(self.dmp.duration_s - self.nominal_duration_s) > 1e-6 * self.nominal_duration_s:
            raise InputError(source, "dmp.duration_s", f"{self.dmp.duration_s} != nominal_duration_s "
                                                       f"{self.nominal_duration_s}")
        kf.setflags(write=False)
        self.keyframes = kf
        self.robot = robot
        self.record: Mapping[str, Any] = d
        self._caps: dict[tuple[str, Style, bool], Style] = {}

    # ----------------------------------------------------------------- basics
    def to_dict(self) -> dict[str, Any]:
        """The clip file's contents (JSON-able; rounded when written)."""
        return dict(self.record)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Clip):
            return NotImplemented
        return _round(self.to_dict()) == _round(other.to_dict())

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (f"Clip({self.label!r}, {self.type}, {self.hands} hand(s), nominal {self.nominal_duration_s:.2f} s, "
                f"stroke phase {self.stroke_phase:.2f})")

    @property
    def keyframe_times_s(self) -> np.ndarray:
        """Times [s] of :attr:`keyframes` at the demonstration's speed, shape (n_frames,)."""
        return np.arange(self.keyframes.shape[0]) / self.fps

    def stroke_time(self, duration_s: float | None = None) -> float:
        """Stroke instant [s] from the start of a rollout of ``duration_s`` (default nominal)."""
        return self.stroke_phase * (self.nominal_duration_s if duration_s is None else float(duration_s))

    # ----------------------------------------------------------------- style
    def prepared(self, style: Style | str | None = None, seed: int = 0) -> PreparedGesture:
        """The clip prepared for scheduling with ``style`` (:func:`~.gesture.prepare`,
        cached on the clip): capped style, nominal duration and lower bounds, exactly
        what the pipeline schedules."""
        return prepare(self, style, self.robot, seed=seed)

    def capped_style(self, style: Style | str | None = None, seed: int = 0, *, collisions: bool = False) -> Style:
        """``style`` reduced to stay within the robot's position limits (closed form)
        and, with ``collisions``, clear of the body (:func:`~.gesture.cap_style`; what
        the pipeline plays is ``prepared(style).style``, with collisions). Cached."""
        resolved = resolve_style(style, seed, self.label)
        key = ("cap", resolved, collisions)
        if key not in self._caps:
            self._caps[key] = cap_style(self, resolved, self.robot, collisions=collisions)
        return self._caps[key]

    def nominal_styled_duration(self, style: Style | str | None = None, seed: int = 0) -> float:
        """Styled nominal duration D0 [s]: ``nominal_duration_s / tempo``, slowed only
        where the robot's limits demand."""
        return self.prepared(style, seed).nominal_duration_s

    def topp_min_duration(self, style: Style | str | None = None, seed: int = 0) -> float:
        """TOPP-RA minimum duration [s] of the styled path (D_TOPP of the scheduler's
        lower bound). Raises :class:`~.feasibility.ToppraFailure` when TOPP-RA fails."""
        return self.prepared(style, seed).topp_min_duration_s

    def min_duration(self, style: Style | str | None = None, seed: int = 0) -> float:
        """Shortest duration [s] at which the styled rollout, time-scaled uniformly (what
        ``duration_s`` does), stays within the velocity and acceleration limits."""
        return self.prepared(style, seed).uniform_min_duration_s

    # ----------------------------------------------------------------- rollouts
    def rollout(self, style: Style | str | None = None, rate_hz: float = 100.0, duration_s: float | None = None,
                *, seed: int = 0, t_s: np.ndarray | None = None, strict: bool = False) -> ClipRollout:
        """The styled DMP rollout, within the robot's position limits.

        Args:
            style: a :class:`~.style.Style`, an emotion name (drawn with ``seed``) or
                None (the identity style). It is capped first (:meth:`capped_style`),
                which holds for every duration.
            rate_hz: sample rate [Hz] when ``t_s`` is None.
            duration_s: rollout duration D [s]; default the styled nominal duration.
            seed: seed of the style draw when ``style`` is an emotion name.
            t_s: explicit sample times [s] in [0, D], shape (n_steps,).
            strict: raise :class:`~._errors.InfeasibleGesture` when the rollout
                exceeds the velocity or acceleration limits (else a warning is logged;
                see :meth:`min_duration` for the shortest feasible D).
        """
        capped = self.capped_style(style, seed)
        D = capped.nominal_duration(self.dmp) if duration_s is None else float(duration_s)
        if not (math.isfinite(D) and D > 0):
            raise InputError(self.label, "duration_s", f"expected > 0, got {duration_s!r}")
        tau = D / self.dmp.duration_s
        mod = capped.modulation(self.dmp, self.robot.posture_direction, self.stroke_phase)
        r = self.dmp.rollout(t_s, tau=tau, rate_hz=rate_hz, modulation=mod, derivatives=True)
        if r.qd is None or r.qdd is None:  # derivatives=True always fills them
            raise RuntimeError("DMP.rollout(derivatives=True) returned no derivatives")
        vr = float(np.max(np.abs(r.qd) / self.robot.velocity_limit, initial=0.0))
        ar = float(np.max(np.abs(r.qdd) / self.robot.acceleration_limit, initial=0.0))
        out = ClipRollout(r.t_s, r.q, r.qd, r.qdd, D, tau, self.stroke_phase * D, capped, vr, ar)
        if not out.feasible:
            msg = (f"rollout of {D:.3f} s exceeds the limits (velocity ratio {vr:.2f}, acceleration ratio "
                   f"{ar:.2f}); shortest feasible duration {D * max(vr, math.sqrt(ar)):.3f} s")
            if strict:
                raise InfeasibleGesture(self.label, msg)
            logger.warning("%s: %s", self.label, msg)
        return out


# --------------------------------------------------------------------------- building


def nominal_duration(demo_duration_s: float, topp_min_s: float, uniform_min_s: float,
                     margin: float = NOMINAL_DURATION_MARGIN) -> float:
    """The nominal DMP duration [s]: the demonstration's, unless that is too fast.

    ``max(demo, (1 + margin) * topp_min, (1 + margin) * uniform_min)`` where
    ``topp_min`` is the TOPP-RA minimum of the nominal path (at 80 % of the limits)
    and ``uniform_min`` the shortest duration at which the uniformly scaled DMP
    rollout respects the velocity and acceleration limits, so the nominal rollout is
    always feasible.
    """
    return float(max(demo_duration_s, (1.0 + margin) * topp_min_s, (1.0 + margin) * uniform_min_s))


def hand_frames(robot, hands: str) -> list[str]:
    """Robot frames of the sidecar's ``hands`` (the keypoints mapped from SMPL wrists)."""
    sides = ("left", "right") if hands == "both" else (hands,)
    by_human = {kp.human: kp.robot for kp in robot.profile.keypoints}
    frames = [by_human[f"{side}_wrist"] for side in sides if f"{side}_wrist" in by_human]
    if not frames:
        raise InputError(robot.profile.path, "keypoints", f"no wrist keypoint for hands={hands!r}")
    return frames


def detect_stroke_phase(robot, q: np.ndarray, hands: str) -> float:
    """φ of the first frame that reaches the greatest hand excursion from the first
    (rest) frame, within :data:`STROKE_HOLD_TOLERANCE_M`.

    The excursion of a frame is the sum over the gesture's hands of the distance [m]
    of the hand frame (FK in the base frame) from its position at frame 0; φ is that
    frame's index over ``n_frames - 1``, clipped into :data:`STROKE_PHASE_BOUNDS`.
    The tolerance makes a held stroke start at the hold's onset, and keeps a plateau
    of near-equal frames from picking a different frame on another CPU.
    """
    pos, _ = robot.frame_placements(np.asarray(q), hand_frames(robot, hands))   # (T, h, 3)
    excursion = np.linalg.norm(pos - pos[:1], axis=2).sum(axis=1)                 # (T,)
    first = int(np.argmax(excursion >= excursion.max() - STROKE_HOLD_TOLERANCE_M))
    phase = first / (len(q) - 1)
    return float(np.clip(phase, *STROKE_PHASE_BOUNDS))


def _arm_length(robot) -> float:
    """Shoulder-to-hand distance [m] at the T-pose (:func:`~.retargeting.arm_length`)."""
    return arm_length(robot)


#: Required reproduction: RMS error / range of motion, per joint.
REPRODUCTION_TOLERANCE = 0.01
#: The fit aims at this fraction of :data:`REPRODUCTION_TOLERANCE` (0.9 % RMS), so the
#: 9-digit rounding of the files and another CPU's last bits cannot push a clip over.
FIT_TARGET_FRACTION = 0.9


def fit_clip_dmp(q: np.ndarray, fps: float, source: str) -> tuple[DMP, Any, float]:
    """The smoothest DMP of a clip that reproduces it within
    ``FIT_TARGET_FRACTION * REPRODUCTION_TOLERANCE`` (:meth:`~.dmp.DMP.fit_smoothest`).

    Args:
        q: the joint trajectory, shape (n_frames, n_joints) [rad].
        fps: its frame rate [Hz].

    Returns:
        ``(dmp, reproduction_report, ridge)``; a clip that even the lowest ridge does
        not reproduce within the tolerance is recorded as ``reproduction_ok: false``.
    """
    dmp, ridge = DMP.fit_smoothest(q, 1.0 / fps, FIT_TARGET_FRACTION * REPRODUCTION_TOLERANCE, source=source)
    return dmp, dmp.reproduction_error(q, 1.0 / fps), ridge


def build_settings(robot, retarget_options=None) -> dict[str, Any]:
    """The settings a build depends on (recorded in the manifest)."""
    opts = retarget_options or RetargetOptions()
    arm = _arm_length(robot)
    return {
        "dmp_n_basis": SMOOTH_FIT_N_BASIS,
        "dmp_ridge_range": list(SMOOTH_FIT_RIDGE_RANGE),
        "reproduction_tolerance": REPRODUCTION_TOLERANCE,
        "fit_target_fraction": FIT_TARGET_FRACTION,
        "nominal_duration_margin": NOMINAL_DURATION_MARGIN,
        "topp_limit_margin": DEFAULT_LIMIT_MARGIN,
        "position_margin_rad": POSITION_MARGIN_RAD,
        "unreachable_hand_error_fraction": UNREACHABLE_HAND_ERROR_FRACTION,
        "unreachable_hand_error_p95_mm": UNREACHABLE_HAND_ERROR_FRACTION * arm * 1000.0,
        "arm_length_m": arm,
        "significant_digits": SIGNIFICANT_DIGITS,
        "retarget_options": dataclasses.asdict(opts),
        **_reach_settings(robot, arm),
    }


def _reach_settings(robot, arm: float) -> dict[str, Any]:
    """The settings of retargeting to the robot's reach, for robots retargeted so
    (empty for the others, so their libraries' recorded settings do not change)."""
    if not fits_to_reach(robot):
        return {}
    scaling = size_scaling(arm)
    return {"fit_to_reach": {"reference_arm_length_m": arm * scaling.factor if scaling.small else None,
                             "size_factor": scaling.factor,
                             "position_weight_factor": scaling.position_weight_factor,
                             "workspace_scales": list(WORKSPACE_SCALES), "min_similarity": MIN_SIMILARITY,
                             "calibration": robot.calibration.to_json()}}


def _motion_report(robot, q: np.ndarray, fps: float) -> dict[str, Any]:
    ratios = motion_limits(q, fps, robot)
    return {"frames": int(q.shape[0]), "joint_limit_violations": ratios.position_violations,
            "max_velocity_ratio": ratios.max_velocity_ratio,
            "max_acceleration_ratio": ratios.max_acceleration_ratio}


def build_clip(demo: str | os.PathLike | None, robot, retargeter=None, *, sidecar: Sidecar | None = None,
               motion=None) -> tuple[Clip, dict[str, float]]:
    """Build one clip from a demonstration file (SMPL or robot space) or a robot motion.

    Args:
        demo: the ``.npz`` demonstration; its sidecar is ``demo`` with ``.toml``
            unless ``sidecar`` is given. May be None when ``motion`` is given.
        robot: the :class:`~.robot.Robot`.
        retargeter: a :class:`~.retargeting.Retargeter` for ``robot`` (built if
            needed; reuse one per process, it takes ~1.5 s).
        sidecar: the clip's meaning (overrides the file).
        motion: a :class:`~.retargeting.RobotMotion` to add directly (skips IK).

    Returns:
        ``(clip, timings)``; timings (``ik_frames_per_s``, ``build_s``) are for the
        build table and log only, never written to the library.

    Raises:
        DemoRejected: with ``kind`` and a one-line reason naming the file and field.
    """
    t0 = time.perf_counter()
    src = _display_path(demo) if demo is not None else (getattr(motion, "source", "") or "<motion>")
    if sidecar is None:
        if demo is None:
            raise DemoRejected(src, "sidecar", "a robot motion needs a sidecar", "sidecar")
        sidecar = Sidecar.from_file(Path(demo).with_suffix(".toml"))
    label = sidecar.label
    timings: dict[str, float] = {}
    source: dict[str, Any] = {}
    if demo is not None:
        demo = Path(demo)
        source = {"path": _relative_source(demo), "sha256": _sha256_file(demo) if demo.is_file() else ""}
    try:
        if motion is None and demo is not None and not is_robot_motion_file(demo):
            human = load_amass(demo)
            retargeter = retargeter or Retargeter(robot)
            result, report = retargeter.retarget(human)
            q, fps = np.asarray(result.q), float(result.fps)
            rep = report.to_json()
            timings["ik_frames_per_s"] = float(rep.pop("solve_fps"))
            rep.pop("source", None)
            for key in TORQUE_FIELDS:   # not part of the clip format (checked below and by the audit)
                rep.pop(key, None)
            if not retargeter.fit_to_reach:   # recorded for robots retargeted to their reach only
                for key in REACH_REPORT_FIELDS:
                    rep.pop(key, None)
            else:
                rep.pop("calibration", None)   # one per robot: in the manifest's settings
            source["kind"] = "smpl"
        else:
            if motion is None:
                if demo is None:
                    raise DemoRejected(src, "demo", "a demonstration file or a robot motion is needed", "load")
                motion, info = load_robot_motion(demo, robot)
            else:
                info = {"missing_joints": [n for n in robot.joint_names if n not in motion.joint_names]}
                motion = _complete_motion(motion, robot, src)
            q, fps = np.asarray(motion.q), float(motion.fps)
            rep = {**_motion_report(robot, q, fps), "missing_joints": info["missing_joints"], "robot": robot.name}
            source.setdefault("path", src if demo is None else source["path"])
            source["kind"] = "robot"
    except DemoRejected:
        raise
    except InputError as exc:
        raise DemoRejected(exc.source if demo is None else src, exc.field or "file",
                           exc.message, "load") from None
    n = q.shape[0]
    if n < 4:
        raise DemoRejected(src, "frames", f"need at least 4 frames, got {n}", "load")
    limits = robot.limit_report(q)
    if limits.violations:
        raise DemoRejected(src, "q", f"{limits.violations} joint values outside {robot.name}'s position limits "
                                     f"(frames {list(limits.frames[:5])}..., joints {', '.join(limits.joints)})",
                           "limits")
    hand = rep.get("hand_position_error_mm")
    if hand is not None:
        threshold = UNREACHABLE_HAND_ERROR_FRACTION * _arm_length(robot) * 1000.0
        if hand["p95"] > threshold:
            if "workspace_scale" in rep:
                raise DemoRejected(src, "motion", f"unreachable on {robot.name}: hand error p95 {hand['p95']:.0f} mm "
                                                  f"> {threshold:.0f} mm ({UNREACHABLE_HAND_ERROR_FRACTION:.0%} of "
                                                  f"the arm) at every workspace scale down to "
                                                  f"{min(WORKSPACE_SCALES):.0%} (best at "
                                                  f"{rep['workspace_scale']:.0%}); {_reach_reason(robot, rep)}",
                                   "unreachable")
            raise DemoRejected(src, "motion", f"unreachable on {robot.name}: hand error p95 {hand['p95']:.0f} mm > "
                                              f"{threshold:.0f} mm ({UNREACHABLE_HAND_ERROR_FRACTION:.0%} of the arm)",
                               "unreachable")
    if "similarity" in rep and rep["similarity"] < MIN_SIMILARITY:
        raise DemoRejected(src, "motion", f"the gesture's shape is lost on {robot.name}: hand-path similarity "
                                          f"{rep['similarity']:.2f} < {MIN_SIMILARITY} (scaled to "
                                          f"{rep['workspace_scale']:.0%}); {_reach_reason(robot, rep)}",
                           "dissimilar")
    if rep.get("self_collision_frames"):
        raise DemoRejected(src, "motion", f"{rep['self_collision_frames']} frames in self-collision on {robot.name} "
                                          f"(min distance {rep['min_self_distance_m'] * 1000:.1f} mm)", "collision")
    demo_duration = (n - 1) / fps
    if sidecar.stroke_s is not None:
        lo, hi = (b * demo_duration for b in STROKE_PHASE_BOUNDS)
        if not lo <= sidecar.stroke_s <= hi:
            raise DemoRejected(src, "stroke_s", f"{sidecar.stroke_s} s is not inside the clip: expected "
                                                f"[{lo:.3f}, {hi:.3f}] s ({STROKE_PHASE_BOUNDS[0]:.0%}–"
                                                f"{STROKE_PHASE_BOUNDS[1]:.0%} of {demo_duration:.3f} s; a stroke "
                                                "needs a preparation and a retraction)", "sidecar")
        phase, stroke_source = sidecar.stroke_s / demo_duration, "sidecar"
    detected = detect_stroke_phase(robot, q, sidecar.hands)
    if sidecar.stroke_s is None:
        phase, stroke_source = detected, "detected"
    dmp_demo, fit, ridge = fit_clip_dmp(q, fps, src)
    demo_motion = DMPMotion(dmp_demo, Modulation(stroke_phase=phase), demo_duration, phase, label)
    try:
        topp, uniform = path_bounds(demo_motion, demo_duration, JointLimits.from_robot(robot), label=label)
    except InfeasibleGesture as exc:
        raise DemoRejected(src, "motion", f"infeasible under {robot.name}'s limits: {exc.reason}",
                           "infeasible") from None
    nominal = nominal_duration(demo_duration, topp, uniform)
    dmp = DMP(dmp_demo.weights, dmp_demo.start, dmp_demo.goal, nominal,
              dmp_demo.start_velocity * (demo_duration / nominal),
              alpha_y=dmp_demo.alpha_y, alpha_z=dmp_demo.alpha_z, overlap=dmp_demo.overlap)
    dmp_limits = position_report(dmp.rollout(rate_hz=FEASIBILITY_RATE_HZ, derivatives=False).q,
                                 robot.lower, robot.upper, source=src)
    # The encoded motion must be clear of the body too: the IK kept its frames apart by
    # the profile's margin, but the DMP reproduces them only to ~1% and can cut a
    # corner into the torso; every style is reduced towards this motion, so it must be
    # clear itself.
    from ..checks.feasibility import self_collision_distances  # looked up per call (tests patch it)

    if robot.torque_limited:   # the nominal rollout within the effort limits (TOPP-RA bounds the path's fastest)
        t_nom = np.linspace(0.0, nominal, max(8, int(np.ceil(nominal * FEASIBILITY_RATE_HZ)) + 1))
        roll = dmp.rollout(t_nom)
        torque = robot.torque_model.report(t_nom, roll.q, roll.qd, roll.qdd)
        if not torque.ok:
            raise DemoRejected(src, "motion", f"over {robot.name}'s effort limits at its nominal duration "
                                              f"{nominal:.3f} s: {torque.describe()}", "torque")
    clearance = float(np.min(self_collision_distances(
        robot, dmp.rollout(np.linspace(0.0, nominal, max(8, int(np.ceil(nominal * CLEARANCE_RATE_HZ)) + 1)),
                           derivatives=False).q)))
    if clearance < 0.0:
        raise DemoRejected(src, "motion", f"its DMP comes {-clearance * 1000:.1f} mm into the body on {robot.name} "
                                          "(self-collision; the IK frames were clear)", "collision")
    record = {
        "format": CLIP_FORMAT,
        **sidecar.to_dict(),
        "robot": robot.name,
        "joint_names": list(robot.joint_names),
        "fps": fps,
        "keyframes": q,
        "dmp": dmp.to_dict(),
        "dmp_fit": {"rms_rad": fit.rms, "relative_rms": fit.relative, "max_relative_rms": fit.max_relative,
                    "reproduction_ok": bool(fit.max_relative <= REPRODUCTION_TOLERANCE),
                    "n_basis": dmp.n_basis, "ridge": ridge, "position_limit_ok": bool(dmp_limits.ok),
                    "position_limit_excess_rad": dmp_limits.excess_rad},
        "demo_duration_s": demo_duration,
        "nominal_duration_s": nominal,
        "topp_min_duration_s": topp,
        "uniform_min_duration_s": uniform,
        "stretched": bool(nominal > demo_duration),
        "stroke": {"phase": phase, "source": stroke_source, "detected_phase": detected,
                   "time_s": phase * nominal, "demo_time_s": phase * demo_duration},
        "retarget": rep,
        "source": source,
    }
    clip = Clip(_round(record), robot, source=src)
    timings["build_s"] = time.perf_counter() - t0
    return clip, timings


def _reach_reason(robot, rep: Mapping[str, Any]) -> str:
    """What keeps a robot's hands off a clip's targets, from its retarget report: the
    body (self-collision avoidance holding the hands off it) and the joints at their limits."""
    parts = []
    d = rep.get("min_self_distance_m")
    if d is not None and d < 2.0 * robot.profile.collisions.margin_m:
        touching = f", {rep['self_collision_frames']} frames in contact" if rep.get("self_collision_frames") else ""
        parts.append(f"the body is in the way (the targets lie in or against it: the hands come within "
                     f"{d * 1000:.1f} mm of it{touching})")
    parts.append(describe_limits(rep.get("limiting_joints") or {}))
    return "; ".join(parts)


def _complete_motion(motion, robot, src: str):
    """A RobotMotion in the robot's joint order (missing joints at neutral), validated."""
    if not (math.isfinite(motion.fps) and motion.fps > 0):
        raise InputError(src, "fps", f"expected a positive frame rate, got {motion.fps}")
    full = robot.complete(motion.joint_names, motion.q, source=src)
    return RobotMotion(robot.joint_names, full, motion.fps, source=src, profile_hash=robot.profile_hash)


# --------------------------------------------------------------------------- library


class GestureLibrary:
    """The clips of one robot, with retrieval by label, synonym and tag.

    Build one with :meth:`load` (a ``library/<robot>/`` folder), :meth:`default`
    (the shipped library) or :func:`build_library`.
    """

    def __init__(self, robot, clips: Iterable[Clip] = (), settings: Mapping[str, Any] | None = None,
                 inputs: Mapping[str, Any] | None = None):
        self.robot = robot
        self.settings: dict[str, Any] = dict(settings) if settings is not None else build_settings(robot)
        #: What a build read (see :func:`build_inputs`); None for a library assembled by hand.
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
                [Hz]; validated with :func:`~.retargeting.load_robot_motion`) or a
                :class:`~.retargeting.RobotMotion`.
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
        :data:`DEFAULT_LABEL` if present, else the first label (sorted) of that type;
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

        * a word naming a known gesture (:func:`requested_type`: ``"point"``,
          ``"deictic"``, ``"beat"``, ``"small"``) of a type in
          :data:`SAME_TYPE_FALLBACK` gets another clip of that type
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
            ``(clip, how)`` with ``how`` in :data:`FIND_LEVELS`; ``clip`` is None only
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
        library in its :func:`default_folder` with the manifest's hash; a different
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
        """The library at ``robot``'s :func:`default_folder`.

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
        from ..robot_model.robot import ROBOT_NAME_PATTERN

        name = str(robot)
        if not ROBOT_NAME_PATTERN.fullmatch(name):
            raise InputError(name[:80], "robot", "not a valid robot name (lower-case letters, digits, '_', '-'); "
                                                 "pass --library DIR for a library elsewhere")
        return cls.load(_paths.child(_paths.data_dir("library"), name, what="robot"))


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


def _manifest_robot(folder: Path, manifest: Mapping[str, Any], mpath: Path) -> Robot:
    """The robot a library names, when none is given: a built-in robot, or the profile
    the library sits beside in its :func:`default_folder` (``X/library/<name>/`` of a
    profile ``X/*.toml`` named ``<name>`` whose profile + URDF hash is the manifest's;
    only that one is loaded).

    Raises:
        InputError: naming the manifest, with ``--robot`` to pass.
    """
    from ..robot_model.robot import BUILTIN_ROBOTS, RobotProfile, profile_digest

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


# --------------------------------------------------------------------------- parallel build

_WORKER: dict[str, Any] = {}


def _init_worker(robot_spec: str, options) -> None:
    logging.getLogger("wavesync_motion").setLevel(logging.ERROR)
    robot = Robot.load(robot_spec)
    _WORKER["robot"] = robot
    _WORKER["retargeter"] = Retargeter(robot, options)


def _build_job(demo: str, sidecar: Sidecar) -> tuple[str, dict[str, Any] | None, Rejection | None, dict]:
    try:
        clip, timings = build_clip(demo, _WORKER["robot"], _WORKER["retargeter"], sidecar=sidecar)
    except DemoRejected as exc:
        return demo, None, Rejection(_display_path(demo), exc.kind, str(exc)), {}
    except WavesyncError as exc:
        return demo, None, Rejection(_display_path(demo), "load", f"{_display_path(demo)}: {exc}"), {}
    except Exception as exc:  # noqa: BLE001 - one broken demonstration must not stop the build
        logger.debug("unexpected failure on %s", demo, exc_info=True)
        return demo, None, Rejection(_display_path(demo), "load",
                                     f"{_display_path(demo)}: {type(exc).__name__}: {exc}"), {}
    return demo, clip.to_dict(), None, timings


@dataclasses.dataclass
class BuildResult:
    """What :func:`build_library` produced.

    Attributes:
        library: the built clips.
        rejections: rejected demonstrations, sorted by file.
        timings: per label: ``ik_frames_per_s``, ``build_s`` (not written to the library).
        elapsed_s: wall time of the build [s].
    """

    library: GestureLibrary
    rejections: list[Rejection]
    timings: dict[str, dict[str, float]]
    elapsed_s: float


def build_library(robot: str | os.PathLike, demos: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
                  *, jobs: int | None = None, options=None,
                  progress: Callable[[str], None] | None = None) -> BuildResult:
    """Build a library from demonstrations over a process pool.

    Sidecars are validated and duplicate labels rejected (the first file in sorted
    order keeps the label) before any IK; each worker builds its own Retargeter once;
    clips are assembled in sorted label order, so the result does not depend on the
    completion order or the number of jobs.

    Args:
        robot: robot name or profile path.
        demos: a folder of ``*.npz`` + ``*.toml`` (default ``retarget/demos``), or files.
        jobs: worker processes (default ``os.cpu_count()``; 1 builds in-process).
        options: :class:`~.retargeting.RetargetOptions`.
        progress: called with each finished demonstration's file name.
    """
    t0 = time.perf_counter()
    options = options or RetargetOptions()
    robot_obj = Robot.load(robot)
    files = _demo_files(demos)
    rejections: list[Rejection] = []
    todo: list[tuple[str, Sidecar]] = []
    owner: dict[str, str] = {}
    for f in files:
        try:
            sc = Sidecar.from_file(f.with_suffix(".toml"))
        except DemoRejected as exc:
            rejections.append(Rejection(_display_path(f), exc.kind, str(exc)))
            if progress:
                progress(f.name)
            continue
        if sc.label in owner:
            rejections.append(Rejection(_display_path(f), "duplicate", f"{_display_path(f.with_suffix('.toml'))}: "
                                                                      f"label: duplicate label "
                                                             f"{sc.label!r} (already used by {owner[sc.label]})"))
            if progress:
                progress(f.name)
            continue
        owner[sc.label] = f.name
        todo.append((str(f), sc))
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo) or 1))
    results: dict[str, tuple[dict | None, Rejection | None, dict]] = {}
    if jobs == 1:
        _WORKER.update(robot=robot_obj, retargeter=Retargeter(robot_obj, options))
        for demo, sc in todo:
            _, data, rej, tim = _build_job(demo, sc)
            results[demo] = (data, rej, tim)
            if progress:
                progress(Path(demo).name)
    else:
        ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
        with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker,
                                                    initargs=(str(robot_obj.profile.path), options)) as pool:
            futures = [pool.submit(_build_job, demo, sc) for demo, sc in todo]
            for fut in concurrent.futures.as_completed(futures):
                demo, data, rej, tim = fut.result()
                results[demo] = (data, rej, tim)
                if progress:
                    progress(Path(demo).name)
    settings = build_settings(robot_obj, options)
    library = GestureLibrary(robot_obj, settings=settings, inputs=build_inputs(robot_obj, files, settings))
    timings = {}
    built = []
    for demo in sorted(results):
        data, rej, tim = results[demo]
        if rej is not None:
            rejections.append(rej)
        elif data is not None:  # a job returns either its clip data or a rejection
            built.append((data["label"], data, tim, demo))
    for label, data, tim, demo in sorted(built):
        library.add(Clip(data, robot_obj, source=demo))
        timings[label] = tim
    rejections.sort(key=lambda r: r.source)
    return BuildResult(library, rejections, timings, time.perf_counter() - t0)


# --------------------------------------------------------------------------- staleness


def _demo_files(demos: str | os.PathLike | Sequence[str | os.PathLike] | None) -> list[Path]:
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
        robot: a :class:`~.robot.Robot`, a name or a profile path (default: the manifest's).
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
    current = build_inputs(robot, _demo_files(demos), build_settings(robot, options))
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
    rebuild (``robot``: a :class:`Robot` gives the exact :func:`build_command`)."""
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
    :data:`FEASIBILITY_RATE_HZ`. The manifest's per-file ``sha256`` entries are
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
