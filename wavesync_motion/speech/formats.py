"""Reading word timings: Whisper JSON, plain JSON (this library's ``timings.json``) and CSV.

:func:`load_timings` reads a file; :meth:`Timings.to_json <.timings.Timings.to_json>`
writes the library's own format. Times are in seconds from the start of the audio.
"""
from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import limits
from .._errors import InputError
from .._io import as_float, brief, parse_json
from ..words import Word
from .energy import energy_stress
from .timings import STRESS_CENTER, STRESS_ENERGY, STRESS_SOURCES, Timings
from .wav import SAMPLE_RATE_RANGE_HZ

__all__ = ["AUDIO_END_TOLERANCE_S", "START_JITTER_S", "load_timings", "timings_from_obj"]

#: Imported word starts may go backwards by this much [s] (Whisper jitter); more is an error.
START_JITTER_S = 0.05
#: How far [s] the last word may end after the end of the audio it is loaded with
#: (rounding of exported timestamps).
AUDIO_END_TOLERANCE_S = 0.25


def load_timings(path: str | os.PathLike, audio: np.ndarray | None = None,
                 sample_rate: int | None = None) -> Timings:
    """Read word timings.

    Formats: Whisper JSON (``segments[].words[]`` with ``word`` — or ``text`` for
    whisper-timestamped — ``start``, ``end``; a bare list of such segments), plain
    JSON ``[{"word", "start", "end"}]`` or ``{"words": [...]}`` (this library's
    ``timings.json``), and CSV with columns ``word,start,end`` (header optional).

    Args:
        path: the file.
        audio: the matching waveform, shape (n_samples,); when given and the file
            has no stress times of its own (``stress_source`` word centres, e.g.
            a Whisper import), ``stress_s`` becomes the energy peak inside each word
            (``stress_source="energy"``); eSpeak's phoneme stress is kept. The words
            must lie within the audio (:data:`AUDIO_END_TOLERANCE_S`).
        sample_rate: of ``audio`` [Hz]; required with ``audio``.

    Raises:
        InputError: unreadable, truncated or malformed file, naming the entry;
            timings that run past the end of the audio.
    """
    path = Path(path)
    source = str(path)
    try:
        raw = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(source, "", f"cannot read: {exc}") from None
    if path.suffix.lower() == ".csv" or (not raw.lstrip().startswith(("{", "["))):
        timings = _timings_from_csv(raw, source)
    else:
        timings = timings_from_obj(parse_json(raw, source), source)
    if audio is not None:
        if not sample_rate:
            raise InputError(source, "sample_rate", "the audio's sample rate is required together with audio")
        duration = len(audio) / float(sample_rate)
        last = max((w.end_s for w in timings.words), default=0.0)
        if last > duration + AUDIO_END_TOLERANCE_S:
            raise InputError(source, "words", f"the last word ends at {last:.3f} s but the audio lasts "
                                              f"{duration:.3f} s: timings and audio do not belong together")
        if timings.stress_source == STRESS_CENTER:
            timings = Timings(energy_stress(timings.words, audio, sample_rate), STRESS_ENERGY, int(sample_rate),
                              source)
        else:
            timings = Timings(timings.words, timings.stress_source, int(sample_rate), source)
    return timings


def timings_from_obj(obj: Any, source: str) -> Timings:
    """Timings from a parsed JSON document in any format :func:`load_timings` reads.

    Args:
        obj: the parsed JSON.
        source: the file (or other origin) named in error messages.

    Raises:
        InputError: a malformed document, naming the entry.
    """
    entries: list[tuple[str, Any]] = []  # (field path, entry)
    own = isinstance(obj, Mapping) and "stress_source" in obj
    if isinstance(obj, Mapping) and isinstance(obj.get("segments"), list):
        segs, prefix = obj["segments"], "segments"
    elif isinstance(obj, list) and obj and isinstance(obj[0], Mapping) and "words" in obj[0]:
        segs, prefix = obj, ""
    else:
        segs, prefix = None, ""
    if segs is not None:
        for i, seg in enumerate(segs):
            where = f"{prefix}[{i}]"
            if not isinstance(seg, Mapping):
                raise InputError(source, where, f"expected a segment object, got {type(seg).__name__}")
            ws = seg.get("words")
            if not isinstance(ws, list):
                raise InputError(source, f"{where}.words", "no word timestamps (run Whisper with word timestamps on)")
            entries += [(f"{where}.words[{k}]", w) for k, w in enumerate(ws)]
    elif isinstance(obj, Mapping) and isinstance(obj.get("words"), list):
        entries = [(f"words[{k}]", w) for k, w in enumerate(obj["words"])]
    elif isinstance(obj, list):
        entries = [(f"[{k}]", w) for k, w in enumerate(obj)]
    else:
        raise InputError(source, "", "expected Whisper JSON (segments[].words[]) or a list of "
                                     "{word, start, end}")
    limits.check("WORDS", len(entries), source, "words", f"{len(entries):,} words")
    horizon = limits.limit("TIMELINE_S")
    words: list[Word] = []
    for where, e in entries:
        if not isinstance(e, Mapping):
            raise InputError(source, where, f"expected an object, got {type(e).__name__}")
        word = e.get("word", e.get("text"))
        if not isinstance(word, str):
            raise InputError(source, f"{where}.word", f"expected a string, got {type(word).__name__}")
        start = _seconds(e.get("start"), source, f"{where}.start")
        end = _seconds(e.get("end"), source, f"{where}.end")
        if end < start:
            raise InputError(source, f"{where}.end", f"{end} s is before the start {start} s")
        if end > horizon:
            limits.check("TIMELINE_S", end, source, f"{where}.end", f"{end:g} s")
        word = _strip_word(word)
        if not word:  # punctuation-only token ("...")
            continue
        if words and start < words[-1].start_s:
            if words[-1].start_s - start > START_JITTER_S:
                raise InputError(source, f"{where}.start",
                                 f"{start} s is before the previous word's start {words[-1].start_s} s")
            start = words[-1].start_s
            end = max(end, start)
        stress = e.get("stress_s") if own else None
        stress = _seconds(stress, source, f"{where}.stress_s") if stress is not None else 0.5 * (start + end)
        words.append(Word(start, end, stress_s=min(max(stress, start), end), text=word))
    if not words:
        raise InputError(source, "", "no timed words")
    stress_source = obj.get("stress_source", STRESS_CENTER) if own else STRESS_CENTER
    if stress_source not in STRESS_SOURCES:
        raise InputError(source, "stress_source", f"expected one of {STRESS_SOURCES}, got {brief(stress_source)}")
    sr = obj.get("sample_rate") if isinstance(obj, Mapping) else None
    lo, hi = SAMPLE_RATE_RANGE_HZ
    if sr is not None and (isinstance(sr, bool) or not isinstance(sr, int) or not lo <= sr <= hi):
        raise InputError(source, "sample_rate", f"expected an integer in [{lo}, {hi}] Hz or null, got {brief(sr)}")
    return Timings(tuple(words), stress_source, sr, source)


def _timings_from_csv(raw: str, source: str) -> Timings:
    rows = [r for r in csv.reader(io.StringIO(raw)) if r and any(c.strip() for c in r)]
    if not rows:
        raise InputError(source, "", "no timed words")
    header = [c.strip().lower() for c in rows[0]]
    if {"word", "start", "end"} <= set(header):
        cols = {name: header.index(name) for name in ("word", "start", "end")}
        rows = rows[1:]
    else:
        cols = {"word": 0, "start": 1, "end": 2}
    entries: list[dict[str, Any]] = []
    for i, r in enumerate(rows):
        if len(r) <= max(cols.values()):
            raise InputError(source, f"row {i + 1}", f"expected columns word,start,end, got {r!r}")
        entries.append({k: r[c] for k, c in cols.items()})
        for k in ("start", "end"):
            try:
                entries[-1][k] = float(entries[-1][k])
            except ValueError:
                raise InputError(source, f"row {i + 1}.{k}", f"expected seconds, got {r[cols[k]]!r}") from None
    return timings_from_obj(entries, source)


def _seconds(v: Any, source: str, where: str) -> float:
    t = as_float(v)
    if t is None:
        raise InputError(source, where, f"expected a time in seconds, got {brief(v)}")
    if not math.isfinite(t) or t < 0:
        raise InputError(source, where, f"expected a finite time >= 0 s, got {brief(v)}")
    return t


_EDGE_RE = re.compile(r"^[\W_]+|[\W_]+$")


def _strip_word(word: str) -> str:
    return _EDGE_RE.sub("", word.strip())
