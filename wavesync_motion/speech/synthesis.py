"""Offline text-to-speech with word and stress times (eSpeak NG).

:func:`synthesize` speaks a text or a :class:`~wavesync_motion.scripting.script.Script` and
times every word: it starts at its first WORD event, ends at its last sample louder
than :data:`SILENCE_REL_AMPLITUDE` of the peak before the next word starts, and its
``stress_s`` is the onset of its primary-stressed phoneme (else secondary, else its
first vowel, else its centre). Timings are sample-exact and identical run to run.

Audio is mono int16 of shape (n_samples,); times are in seconds.
"""
from __future__ import annotations

import bisect
import logging
import re
import unicodedata
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import limits
from .._errors import InputError
from ..scripting.script import Script, tokenize
from ._espeak import EV_WORD, sample_rate, synthesize_pieces_begin
from .alignment import align
from .timings import STRESS_PHONEMES, Timings
from .words import Word

__all__ = ["DEFAULT_RATE_WPM", "MAX_CHUNK_CHARS", "RATE_RANGE_WPM", "SILENCE_REL_AMPLITUDE", "Speech",
           "clean_for_speech", "synthesize", "synthesize_begin"]

log = logging.getLogger(__name__)

#: eSpeak NG's own default speaking rate [words per minute].
DEFAULT_RATE_WPM = 175
#: Speaking rates eSpeak NG accepts [words per minute].
RATE_RANGE_WPM = (80, 450)
#: Longest piece of text given to one ``espeak_Synth`` call [characters]; longer
#: texts are cut at sentence ends (else at spaces) and synthesized chunk by chunk.
MAX_CHUNK_CHARS = 2000
#: A sample is "silent" below this fraction of the chunk's peak amplitude (-40 dB);
#: a word ends at its last non-silent sample before the next word starts.
SILENCE_REL_AMPLITUDE = 0.01


@dataclass(frozen=True)
class Speech:
    """Synthesized speech.

    Attributes:
        audio: mono waveform, int16, shape (n_samples,).
        sample_rate: [Hz].
        timings: one entry per word of the text (or of the script), in order.
        text: the text actually spoken (unspeakable symbols removed).
    """

    audio: np.ndarray
    sample_rate: int
    timings: Timings
    text: str

    @property
    def duration_s(self) -> float:
        """Length of the audio [s]."""
        return len(self.audio) / self.sample_rate


_DROP_CATEGORIES = {"So", "Sk", "Cs", "Co", "Cn", "Cf", "Cc"}


def clean_for_speech(text: str) -> tuple[str, list[str]]:
    """Replace characters no voice can speak (emoji, pictographs, private-use and
    control characters) by spaces.

    Returns:
        ``(cleaned, dropped)``: the cleaned text (same words as ``text``) and the
        distinct dropped characters, in order of appearance.
    """
    out, dropped = [], []
    for ch in unicodedata.normalize("NFC", text):
        if ch in "\n\t\r":
            out.append(" ")
        elif unicodedata.category(ch) in _DROP_CATEGORIES and not ch.isalnum():
            out.append(" ")
            if ch not in dropped:
                dropped.append(ch)
        else:
            out.append(ch)
    return "".join(out), dropped


def _chunks(text: str, max_chars: int) -> list[tuple[int, str]]:
    """Cut ``text`` into ``(offset, piece)`` of at most ``max_chars`` characters, at
    sentence ends when possible, else at spaces (else anywhere)."""
    out, start, n = [], 0, len(text)
    while start < n:
        if n - start <= max_chars:
            out.append((start, text[start:]))
            break
        window = text[start:start + max_chars]
        cut = max((m.end() for m in re.finditer(r"[.!?\u2026;:]\s+", window)), default=0)
        if cut == 0:
            cut = window.rfind(" ") + 1
        if cut <= 0:
            cut = max_chars
        out.append((start, text[start:start + cut]))
        start += cut
    return [(o, p) for o, p in out if p.strip()]


def _is_vowel(phoneme: str) -> bool:
    p = phoneme.lstrip("',%=")
    return bool(p) and p[0] in "aeiouAEIOUV@03&"


def synthesize(text_or_script: str | Script, voice: str = "en", rate_wpm: int = DEFAULT_RATE_WPM, *,
               max_chunk_chars: int = MAX_CHUNK_CHARS) -> Speech:
    """Speak a text or a script with eSpeak NG and time every word.

    (:func:`synthesize_begin` starts it and returns the function that finishes it.)

    Args:
        text_or_script: the text, or a :class:`Script` (then the timings have one
            entry per ``script.words``, in order).
        voice: eSpeak NG voice name, e.g. ``"en"``, ``"en-us"``.
        rate_wpm: speaking rate [words per minute], within :data:`RATE_RANGE_WPM`.
        max_chunk_chars: longest text given to one synthesis call [characters].

    Returns:
        :class:`Speech` with int16 audio (n_samples,), its sample rate (22050 Hz) and
        timings whose ``stress_s`` come from eSpeak's phoneme events.

    Raises:
        InputError: nothing speakable, unknown voice, rate out of range.
    """
    return synthesize_begin(text_or_script, voice, rate_wpm, max_chunk_chars=max_chunk_chars)()


def synthesize_begin(text_or_script: str | Script, voice: str = "en", rate_wpm: int = DEFAULT_RATE_WPM, *,
                     max_chunk_chars: int = MAX_CHUNK_CHARS) -> Callable[[], Speech]:
    """:func:`synthesize`, started: the text is checked and sent to eSpeak NG's helper
    process, which speaks it while the caller does other work; the returned function
    waits for the speech and returns the :class:`Speech`. Call it exactly once (in a
    ``finally``): until then the helper serves no other request.

    Raises:
        InputError: nothing speakable, rate out of range (here); unknown voice (from
            the returned function).
    """
    script = text_or_script if isinstance(text_or_script, Script) else None
    text = script.text if script is not None else text_or_script
    if not isinstance(text, str):
        raise InputError("text", "", f"expected a string or a Script, got {type(text).__name__}")
    if script is None:
        limits.check_text(text, "text")   # a script was checked when it was read
    if isinstance(rate_wpm, bool) or not isinstance(rate_wpm, (int, float)) or \
            not RATE_RANGE_WPM[0] <= rate_wpm <= RATE_RANGE_WPM[1]:
        raise InputError("rate", "", f"speaking rate must be within {RATE_RANGE_WPM} words per minute, "
                                     f"got {rate_wpm!r}")
    cleaned, dropped = clean_for_speech(text)
    if dropped:
        log.warning("dropped %d unspeakable symbol(s): %s", len(dropped), " ".join(dropped))
    tokens = tokenize(cleaned)
    if not tokens:
        raise InputError("text", "", f"nothing to speak in {text[:60]!r}")
    if max_chunk_chars < 1:
        raise InputError("max_chunk_chars", "", f"must be >= 1, got {max_chunk_chars}")

    sr = sample_rate()
    chunks = list(_chunks(cleaned, max_chunk_chars))
    finish = synthesize_pieces_begin(voice, int(round(rate_wpm)), [piece for _, piece in chunks])
    return lambda: _timed(finish(), chunks, tokens, sr, script, cleaned)


def _timed(spoken: list, chunks: list[tuple[int, str]], tokens: list, sr: int, script: Script | None,
           cleaned: str) -> Speech:
    """The :class:`Speech` of the spoken chunks: audio joined, every word timed."""
    starts_chr = [t[1] for t in tokens]
    n_tok = len(tokens)
    start_smp = np.full(n_tok, -1, dtype=np.int64)
    stress_smp = np.full(n_tok, -1, dtype=np.int64)
    stress_rank = np.full(n_tok, 9, dtype=np.int8)  # 0 primary, 1 secondary, 2 any vowel
    chunk_end_smp = np.zeros(n_tok, dtype=np.int64)  # audio end of the token's chunk
    pieces, offset_smp = [], 0
    for (offset_chr, piece), (audio, events) in zip(chunks, spoken):
        chunk_first = bisect.bisect_left(starts_chr, offset_chr)
        chunk_last = bisect.bisect_left(starts_chr, offset_chr + len(piece))
        for etype, pos, smp, name in events:
            k = bisect.bisect_right(starts_chr, offset_chr + pos - 1) - 1
            k = min(max(k, chunk_first), chunk_last - 1)
            if k < 0:
                continue
            s = offset_smp + smp
            if etype == EV_WORD:
                if start_smp[k] < 0:
                    start_smp[k] = s
            else:
                ph = name.decode("ascii", "replace")
                rank = 0 if "'" in ph else 1 if "," in ph else 2 if _is_vowel(ph) else 9
                if rank < stress_rank[k]:
                    stress_rank[k], stress_smp[k] = rank, s
        offset_smp += len(audio)
        chunk_end_smp[chunk_first:chunk_last] = offset_smp
        pieces.append(audio)
    audio = np.concatenate(pieces) if pieces else np.zeros(0, np.int16)
    words = _word_timings([t[0] for t in tokens], audio, sr, start_smp, stress_smp, chunk_end_smp)
    timings = Timings(words=words, stress_source=STRESS_PHONEMES, sample_rate=sr)
    if script is not None and [t[0] for t in tokens] != list(script.words):  # pragma: no cover - defensive
        timings = align(script, timings)
    return Speech(audio=audio, sample_rate=sr, timings=timings, text=cleaned)


def _word_timings(words: list[str], audio: np.ndarray, sr: int, start_smp: np.ndarray, stress_smp: np.ndarray,
                  chunk_end_smp: np.ndarray) -> tuple[Word, ...]:
    """Turn per-token event samples into timed words (ends from the audio's silences)."""
    n = len(words)
    known = np.flatnonzero(start_smp >= 0)
    starts = start_smp.astype(float)
    if len(known) == 0:  # no word event at all: spread the words over the audio
        starts = np.linspace(0, len(audio), n, endpoint=False)
    elif len(known) < n:
        starts = np.interp(np.arange(n), known, start_smp[known].astype(float))
    starts = np.maximum.accumulate(np.round(starts).astype(np.int64))
    nxt = np.minimum(np.append(starts[1:], len(audio)), chunk_end_smp.clip(min=starts))
    nxt = np.maximum(nxt, starts)
    a = np.abs(audio.astype(np.int32))
    thr = max(1, int(SILENCE_REL_AMPLITUDE * a.max())) if len(a) else 1
    loud = np.flatnonzero(a > thr)
    j = np.searchsorted(loud, nxt, side="left") - 1
    last = np.where(j >= 0, loud[j.clip(min=0)] if len(loud) else 0, -1)
    ends = np.where(last >= starts, last + 1, starts)
    out = []
    for i in range(n):
        s, e = starts[i] / sr, ends[i] / sr
        st = stress_smp[i] / sr if stress_smp[i] >= 0 else 0.5 * (s + e)
        out.append(Word(float(s), float(e), stress_s=float(min(max(st, s), e)), text=words[i]))
    return tuple(out)
