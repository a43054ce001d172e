"""Each segment's gesture: the library clip of its action, its style seed and its
preparation, and ``fluent``'s fallback beat.

The library is anything with ``find(label) -> (clip, how)``; a clip provides
``label``, ``dmp`` (:class:`~.dmp.DMP`), ``stroke_phase`` and, for ``no_dmp``,
raw ``keyframes`` (n_frames, n_joints) at ``fps`` (see :class:`ClipLike`).

A segment's gesture depends on the script alone (its action, emotion and index, and
the dialogue's seed), not on the speech: :func:`pick_gestures` finds the clips and
records the actions the library lacks, :func:`prepare_picked` prepares them (style
capped to the limits and to self-collision clearance, nominal duration, lower
bounds; cached on the clip), and :func:`prepare_gestures` / :func:`gesture_jobs`
prepare or list the same work ahead of :func:`~.plan.plan_dialogue` (the streaming
planner does it while the speech is synthesized).
"""
from __future__ import annotations

import os
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .._errors import InputError
from ..gestures.dmp import DMP
from ..gestures.preparation import PreparedGesture, prepare_many
from ..gestures.store import GestureLibrary
from ..planning.composition.motions import GestureMotion
from ..planning.wavefront import DroppedGesture
from ..robot_model.model import Robot
from ..scripting.script import Script

__all__ = [
    "FALLBACK_LABEL",
    "FALLBACK_SEED_SEGMENT",
    "ClipLike",
    "SegmentGesture",
    "fallback_clip",
    "gesture_jobs",
    "load_library",
    "pick_gestures",
    "prepare_gestures",
    "prepare_picked",
]

FALLBACK_LABEL = "beat"
"""``fluent``: the library clip tried in place of a gesture that does not fit the pause
budget, before it is dropped (a beat is short and needs little preparation)."""

FALLBACK_SEED_SEGMENT = 2 ** 32 - 1
"""The segment index whose style seed the fallback beats use (no real segment has it)."""

_SEED_STREAM = 7
"""SeedSequence key of the per-segment style seeds (independent of other streams)."""


# --------------------------------------------------------------------------- library protocol

class ClipLike(Protocol):
    """What the pipeline needs from a library clip."""

    label: str
    dmp: DMP
    stroke_phase: float
    keyframes: np.ndarray  # raw keyframes [rad], shape (n_frames, n_joints) (``no_dmp``)
    fps: float         # keyframe rate [Hz]


def load_library(robot, path: str | os.PathLike | None = None):
    """The gesture library at ``path``, or at ``robot``'s default folder
    (:func:`~.location.default_folder`: ``library/<name>/`` of the project for a
    profile in ``robots/``, else next to the profile).

    Raises:
        InputError: no library there, naming the folder and how to build it.
    """
    if path is None:
        return GestureLibrary.for_robot(robot)
    return GestureLibrary.load(path, robot)


# --------------------------------------------------------------------------- gestures

@dataclass(frozen=True, eq=False)
class SegmentGesture:
    """One segment's gesture: where it came from and its :class:`~.preparation.PreparedGesture`.

    Attributes:
        segment: segment index.
        requested: the script's action (may differ from the clip's label after retrieval).
        how: how the library found it (``library.find``'s second value).
        seed: the style seed of this segment.
        prepared: the styled, bounded gesture (shared with every other use of the
            same clip and style: it is cached on the clip).
    """

    segment: int
    requested: str
    how: str
    seed: int
    prepared: PreparedGesture

    @property
    def label(self) -> str:
        """The clip's label."""
        return self.prepared.label

    @property
    def emotion(self) -> str | None:
        """The style's emotion (None for raw keyframes)."""
        return self.prepared.emotion

    @property
    def motion(self) -> GestureMotion:
        """What the composer plays."""
        return self.prepared.motion

    @property
    def nominal_duration_s(self) -> float:
        """D0 [s]."""
        return self.prepared.nominal_duration_s

    @property
    def stroke_phase(self) -> float:
        """φ in (0, 1)."""
        return self.prepared.stroke_phase

    @property
    def topp_min_duration_s(self) -> float:
        """TOPP-RA minimum time of the styled path [s]."""
        return self.prepared.topp_min_duration_s

    @property
    def uniform_min_duration_s(self) -> float:
        """Uniform time-scaling minimum [s]."""
        return self.prepared.uniform_min_duration_s

    @property
    def lower_bound_s(self) -> float:
        """The bound passed to the scheduler [s]: max(D_TOPP, D_uniform), or the retimed
        path's minimum in ``fluent`` (:attr:`~.preparation.PreparedGesture.lower_bound_s`)."""
        return self.prepared.lower_bound_s


def _segment_seed(seed: int, segment: int) -> int:
    return int(np.random.SeedSequence([int(seed), _SEED_STREAM, int(segment)]).generate_state(1)[0])


# --------------------------------------------------------------------------- picking and preparing

_Picked = tuple[int, Any, Any, str, int]
"""(segment index, segment, clip, how the library found it, style seed)."""


def pick_gestures(script: Script, robot: Robot, library, seed: int, first_segment: int
                  ) -> tuple[list[_Picked], list[DroppedGesture]]:
    """The clip of each segment with an action, and the records of the actions the
    library lacks (replaced within type, or none)."""
    picked: list[_Picked] = []
    missing: list[DroppedGesture] = []
    for j, seg in enumerate(script.segments):
        if seg.action is None:
            continue
        found = library.find(seg.action)
        clip, how = found if isinstance(found, tuple) else (found, "label")
        if clip is None and how == "none":
            missing.append(_missing_gesture(j, seg.action, None, robot.name))
            continue
        if clip is None:
            raise InputError("library", seg.action, f"no clip for the action of segment {j}")
        if how == "type":
            missing.append(_missing_gesture(j, seg.action, clip, robot.name))
        picked.append((j, seg, clip, str(how), _segment_seed(seed, int(first_segment) + j)))
    return picked, missing


def _picked_jobs(picked: list[_Picked], beat: Any, seed: int
                 ) -> tuple[list[tuple[Any, str | None, int]], list[bool], list[tuple[Any, str | None, int]], int]:
    """What the picked gestures need prepared: their ``(clip, emotion, style seed)``,
    whether each needs a fallback beat, the beats' jobs (one per gesture that needs
    one, in order) and the beats' style seed."""
    # one beat per emotion (its style drawn from the dialogue's seed), prepared once and
    # shared by every segment: a fallback is small, and most are never played
    fb_seed = _segment_seed(seed, FALLBACK_SEED_SEGMENT)
    jobs = [(clip, seg.emotion, seg_seed) for _, seg, clip, _, seg_seed in picked]
    needs_fb = [beat is not None and str(beat.label) != str(clip.label) for _, _, clip, _, _ in picked]
    fallbacks = [(beat, seg.emotion, fb_seed) for (_, seg, *_), need in zip(picked, needs_fb) if need]
    return jobs, needs_fb, fallbacks, fb_seed


def prepare_picked(picked: list[_Picked], beat: Any, robot: Robot, mode: str, seed: int
                   ) -> tuple[list[PreparedGesture], list[bool], list[PreparedGesture], int]:
    """The picked gestures prepared, whether each needs a fallback beat, the beats
    (one per gesture that needs one, in order) and the beats' style seed."""
    jobs, needs_fb, fallback_jobs, fb_seed = _picked_jobs(picked, beat, seed)
    styled = prepare_many(jobs, robot, raw=mode == "no_dmp", retime=mode == "fluent")   # in parallel on long dialogues
    fallbacks = prepare_many(fallback_jobs, robot, retime=True)
    return styled, needs_fb, fallbacks, fb_seed


def prepare_gestures(script: Script, robot: Robot, library, *, mode: str = "fluent", seed: int = 0,
                     first_segment: int = 0, segments: Collection[int] | None = None) -> None:
    """Prepare the gestures :func:`~.plan.plan_dialogue` of the same arguments will prepare
    (each segment's clip and style, ``fluent``'s fallback beats), ahead of it: they are
    cached on their clips, where :func:`~.plan.plan_dialogue` then finds them. They depend on
    the script alone, not on the speech, so the streaming planner prepares them while
    the speech is being synthesized, and those of a sentence's first segments while the
    rest of the sentence is still arriving.

    Args:
        segments: indices into ``script.segments`` of the segments whose gestures to
            prepare (None: all). A gesture depends on its segment's action, emotion
            and index alone, so a script of the first segments of a text prepares
            those segments' gestures of the whole text.

    Raises:
        InputError, InfeasibleGesture: as :func:`~.plan.plan_dialogue` would.
    """
    jobs = gesture_jobs(script, robot, library, mode=mode, seed=seed, first_segment=first_segment,
                        segments=segments)
    for raw, retime in dict.fromkeys((raw, retime) for *_, raw, retime in jobs):     # in parallel on long scripts
        prepare_many([(clip, style, style_seed) for clip, style, style_seed, r, t in jobs if (r, t) == (raw, retime)],
                     robot, raw=raw, retime=retime)


def gesture_jobs(script: Script, robot: Robot, library, *, mode: str = "fluent", seed: int = 0,
                 first_segment: int = 0, segments: Collection[int] | None = None
                 ) -> list[tuple[Any, str | None, int, bool, bool]]:
    """What :func:`prepare_gestures` of the same arguments prepares, as
    ``(clip, emotion, style seed, raw, retime)`` arguments of :func:`~.preparation.prepare`:
    the segments' gestures, then ``fluent``'s fallback beats (one per emotion, for the
    gestures that are not the beat itself, as :func:`~.plan.plan_dialogue` prepares them).

    Raises:
        InputError: as :func:`~.plan.plan_dialogue` would.
    """
    picked, _ = pick_gestures(script, robot, library, seed, first_segment)
    if segments is not None:
        wanted = set(segments)
        picked = [p for p in picked if p[0] in wanted]
    jobs, _, fallbacks, _ = _picked_jobs(picked, fallback_clip(library) if mode == "fluent" else None, seed)
    raw, retime = mode == "no_dmp", mode == "fluent"
    return [(*job, raw, retime) for job in jobs] + [(*job, False, True) for job in fallbacks]


# --------------------------------------------------------------------------- missing gestures, the fallback beat

def _missing_gesture(segment: int, action: str, clip: Any, robot_name: str) -> DroppedGesture:
    """The record of a gesture the library lacks: replaced by ``clip``, another of its
    type (``library.find``'s ``"type"``), or dropped when ``clip`` is None."""
    from ..gestures.retrieval import SAME_TYPE_FALLBACK, requested_type

    kind = requested_type(action)
    if clip is None:
        if kind is None:
            why = f"no gesture for {action!r} and no beat to fall back on"
        elif kind in SAME_TYPE_FALLBACK:
            why = f"no {action!r} gesture and no other {kind}"
        else:
            why = f"no {action!r} gesture (a missing {kind} gesture has no stand-in)"
        return DroppedGesture(segment, action, "dropped", None, f"the {robot_name} library has {why}")
    return DroppedGesture(segment, action, "replaced", str(clip.label),
                          f"the {robot_name} library has no {action!r} gesture; {clip.label!r} is another {kind}")


def fallback_clip(library) -> Any:
    """The clip the ``fluent`` mode falls back on: the library's :data:`FALLBACK_LABEL`
    clip, else another clip of type beat; None when the library has no beat (the
    gesture is then dropped rather than replaced by a gesture of another type)."""
    try:
        found = library.find(FALLBACK_LABEL)
    except InputError:
        return None
    clip, how = found if isinstance(found, tuple) else (found, "label")
    if clip is None:
        return None
    is_beat = str(getattr(clip, "label", "")) == FALLBACK_LABEL or getattr(clip, "type", None) == "beat"
    return clip if is_beat else None
