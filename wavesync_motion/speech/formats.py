"""Reading word timings: Whisper JSON, plain JSON (this library's ``timings.json``) and CSV.

:func:`load_timings` reads a file; :meth:`Timings.to_json <.timings.Timings.to_json>`
writes the library's own format. Times are in seconds from the start of the audio.
"""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .._io import parse_json
from .energy import energy_stress
from .timings import STRESS_CENTER, STRESS_ENERGY, Timings, timings_from_obj

__all__ = ["AUDIO_END_TOLERANCE_S", "load_timings"]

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


