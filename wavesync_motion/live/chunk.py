"""A committed chunk of a streamed dialogue: its speech, motion, words and gestures over ``[t0, t1)``.

**Timeline.** Chunk ``k`` covers ``[t0, t1)`` on one global clock; ``t0`` is the
previous chunk's ``t1`` (the first is 0). ``t1`` lies on the trajectory's sample grid
(``n / rate_hz``) and is at least the end of the group's trajectory and of its audio:
the trajectory is held at rest and the audio padded with silence up to it. Audio
sample ``i`` of the concatenated audio plays at ``i / sample_rate``; a chunk's audio is
samples ``round(t0 * sample_rate)`` to ``round(t1 * sample_rate)`` (so its start is
within half an audio sample of ``t0``).

:func:`shift_word` and :func:`shift_gesture` move a group's words and schedule
records from the group's own clock onto that timeline; :func:`frozen_array` makes the
chunk's arrays read-only copies.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..pipeline.plan import DEFAULT_RATE_HZ
from ..scripting.script import Segment
from ..speech.words import WordTiming

__all__ = ["Chunk", "frozen_array", "shift_gesture", "shift_word"]

#: Schedule fields that are times on the dialogue's clock [s] (shifted to the global
#: timeline in :attr:`Chunk.gestures`); the other ``*_s`` fields are durations.
_GESTURE_TIME_FIELDS = ("target_s", "peak_s", "start_s", "end_s", "crossover_in_s", "crossover_out_s")


@dataclass(frozen=True, eq=False)
class Chunk:
    """One committed piece of a streamed dialogue: speech and motion over ``[t0, t1)``.

    Attributes:
        index: 0, 1, 2, ... per planner.
        t0: start on the global timeline [s] (the previous chunk's ``t1``; the first is 0.0).
        t1: commit time [s]: everything before it is final.
        audio: speech samples covering ``[t0, t1)``, int16, shape (n_samples,), mono;
            silence after the group's speech.
        sample_rate: of ``audio`` [Hz].
        words: the words committed in this chunk, times on the global timeline [s].
        t: trajectory sample times [s], shape (N,), in ``[t0, t1)`` at ``rate_hz``.
        q: joint positions [rad], shape (N, n_joints).
        qd: joint velocities [rad/s], shape (N, n_joints).
        qdd: joint accelerations [rad/s^2], shape (N, n_joints).
        joint_names: the joints of ``q``'s columns, shape (n_joints,).
        gestures: the gestures planned in this chunk, as in ``schedule.json`` with
            times shifted to the global timeline, ``segment`` counted over the whole
            dialogue and ``stroke_s`` (the stroke peak, = ``peak_s``) added;
            ``played_s`` is the window the trajectory plays, global [s].
        final: True on the last chunk (from :meth:`StreamingPlanner.close`).
        text: the text this chunk speaks (its segments' texts joined by spaces).
        segments: the script segments committed in this chunk.
        dropped: gestures replaced or dropped in this chunk (``schedule.json``'s
            ``dropped`` records, ``segment`` counted over the whole dialogue).
        rate_hz: the trajectory's sample rate [Hz].
        audit_ok: the group's audit verdict (:attr:`~.dialogue_audit.Audit.ok`); True for an
            empty chunk.
        speech_end_s: end of the group's speech on the global timeline [s] (``t0``
            for an empty chunk); after it ``audio`` is silent.
        silence_s: the pauses the group's plan inserted into its speech (scheduler,
            composer, lead-in) [s].

    Every array is read-only.
    """

    index: int
    t0: float
    t1: float
    audio: np.ndarray
    sample_rate: int
    words: tuple[WordTiming, ...]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    joint_names: tuple[str, ...]
    gestures: tuple[dict, ...]
    final: bool
    text: str = ""
    segments: tuple[Segment, ...] = ()
    dropped: tuple[dict, ...] = ()
    rate_hz: float = DEFAULT_RATE_HZ
    audit_ok: bool = True
    speech_end_s: float = field(default=math.nan)
    silence_s: float = 0.0

    @property
    def duration_s(self) -> float:
        """``t1 - t0`` [s]."""
        return self.t1 - self.t0

    def to_json(self, *, arrays: bool = True) -> dict[str, Any]:
        """Everything but the audio, JSON-serializable (arrays as lists of floats);
        ``n_audio_samples`` gives the audio's length. ``arrays=False`` leaves out the
        trajectory (``t``, ``q``, ``qd``, ``qdd``), for a writer that takes the arrays
        as they are."""
        doc = {
            "index": self.index, "t0": self.t0, "t1": self.t1, "final": self.final,
            "sample_rate": self.sample_rate, "n_audio_samples": int(len(self.audio)), "rate_hz": self.rate_hz,
            "text": self.text, "speech_end_s": self.speech_end_s, "silence_s": self.silence_s,
            "audit_ok": self.audit_ok,
            "words": [{"word": w.text, "start": float(w.start_s), "end": float(w.end_s),
                       "stress_s": float(w.stress_or_centre_s)} for w in self.words],
            "joint_names": list(self.joint_names),
            "t": None, "q": None, "qd": None, "qdd": None,      # (the keys keep their place in the order)
            "gestures": [dict(g) for g in self.gestures],
            "dropped": [dict(d) for d in self.dropped],
        }
        if not arrays:
            return {k: v for k, v in doc.items() if k not in ("t", "q", "qd", "qdd")}
        doc.update(t=self.t.tolist(), q=self.q.tolist(), qd=self.qd.tolist(), qdd=self.qdd.tolist())
        return doc


def frozen_array(a: np.ndarray) -> np.ndarray:
    """A read-only copy of ``a``."""
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def shift_word(w: WordTiming, dt: float) -> WordTiming:
    """``w`` with its start, end and stress times moved by ``dt`` [s]."""
    return replace(w, start_s=float(w.start_s) + dt, end_s=float(w.end_s) + dt,
                   stress_s=None if w.stress_s is None else float(w.stress_s) + dt)


def shift_gesture(g: dict, dt: float, first_segment: int) -> dict:
    """A ``schedule.json`` gesture record on the global timeline: its times moved by ``dt``
    [s], ``segment`` counted from ``first_segment``, and ``stroke_s`` (= ``peak_s``) added."""
    out = dict(g)
    for k in _GESTURE_TIME_FIELDS:
        if out.get(k) is not None:
            out[k] = float(out[k]) + dt
    if out.get("played_s") is not None:
        out["played_s"] = [float(x) + dt for x in out["played_s"]]
    out["segment"] = int(out["segment"]) + first_segment
    out["stroke_s"] = out["peak_s"]
    return out
