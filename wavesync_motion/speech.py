"""Word timings: offline TTS with word and stress events, imports, alignment, pauses.

* :func:`synthesize` speaks a text or a :class:`~wavesync_motion.script.Script` with
  eSpeak NG (the library and its data ship in the PyPI package ``espeakng-loader``;
  driven through ctypes, no network) and returns the waveform with per-word
  start/end times and the time of each word's primary-stressed vowel.
* :func:`load_timings` imports Whisper JSON (openai-whisper, whisper-timestamped,
  faster-whisper) and plain ``[{"word", "start", "end"}]`` JSON or CSV.
* :func:`align` maps script words onto timed words (normalized sequence alignment,
  interpolation of the few unmatched ones).
* :func:`insert_pauses` inserts sample-exact silences at word boundaries, shifting
  the later words (no time-stretching).

All times are in seconds from the start of the audio; audio is mono int16 with
shape ``(n_samples,)``. Design notes: ``docs/speech.md``.
"""
from __future__ import annotations

import bisect
import csv
import ctypes
import difflib
import io
import json
import logging
import math
import os
import re
import tempfile
import threading
import unicodedata
import wave
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ._errors import InputError, WavesyncError
from ._io import write_bytes_atomic
from .script import Script, normalize_word, tokenize
from .timeline import Pause, pause_samples, word_shifts
from .words import Word, WordTiming

__all__ = [
    "DEFAULT_RATE_WPM",
    "Speech",
    "Timings",
    "Word",
    "WordTiming",
    "align",
    "energy_stress",
    "insert_pauses",
    "load_timings",
    "read_wav",
    "synthesize",
    "transcribe",
    "write_wav",
]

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
#: Short-time energy envelope used to find stressed syllables in imported timings:
#: window and hop [s]. 25 ms / 5 ms is the usual speech-analysis frame.
ENERGY_WINDOW_S = 0.025
ENERGY_HOP_S = 0.005
#: Fewest script words that must be found in the timings by :func:`align` (fraction).
MIN_ALIGNED_FRACTION = 0.8
#: Two words whose normalized spellings are at least this similar (difflib ratio)
#: count as a match inside a substituted stretch ("colour" / "color").
FUZZY_MATCH_RATIO = 0.75
#: Imported word starts may go backwards by this much [s] (Whisper jitter); more is an error.
START_JITTER_S = 0.05

# stress_source values
STRESS_PHONEMES = "espeak-phonemes"
STRESS_ENERGY = "energy"
STRESS_CENTER = "center"
_STRESS_SOURCES = (STRESS_PHONEMES, STRESS_ENERGY, STRESS_CENTER, "aligned")


# --------------------------------------------------------------------------- data
@dataclass(frozen=True)
class Timings:
    """Timed words of an utterance.

    Attributes:
        words: the timed words in speaking order.
        stress_source: how ``stress_s`` was found: ``"espeak-phonemes"`` (TTS phoneme
            events), ``"energy"`` (peak of the short-time energy in the word),
            ``"center"`` (no audio: the word centre).
        sample_rate: sample rate of the matching audio [Hz], or None without audio.
    """

    words: tuple[Word, ...]
    stress_source: str = STRESS_CENTER
    sample_rate: int | None = None

    @property
    def starts(self) -> np.ndarray:
        """Word start times [s], shape (n_words,)."""
        return np.array([w.start_s for w in self.words], dtype=float)

    @property
    def ends(self) -> np.ndarray:
        """Word end times [s], shape (n_words,)."""
        return np.array([w.end_s for w in self.words], dtype=float)

    @property
    def centers(self) -> np.ndarray:
        """Word centres (start + end) / 2 [s] (Eq. 2), shape (n_words,)."""
        return 0.5 * (self.starts + self.ends)

    @property
    def stresses(self) -> np.ndarray:
        """Stressed-vowel times [s], shape (n_words,)."""
        return np.array([w.stress_or_centre_s for w in self.words], dtype=float)

    def to_json(self) -> dict:
        """``{"words": [{"word", "start", "end", "stress_s"}], "stress_source", "sample_rate"}``
        (times rounded to 1 µs)."""
        return {
            "words": [{"word": w.text, "start": round(w.start_s, 6), "end": round(w.end_s, 6),
                       "stress_s": round(w.stress_or_centre_s, 6)} for w in self.words],
            "stress_source": self.stress_source,
            "sample_rate": self.sample_rate,
        }

    @classmethod
    def from_json(cls, obj: Any, source: str = "<timings>") -> "Timings":
        """Inverse of :meth:`to_json`; also accepts any format :func:`load_timings` reads."""
        return _timings_from_obj(obj, source)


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


# ------------------------------------------------------------------------ eSpeak NG
class _EspeakId(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]


class _EspeakEvent(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint),
                ("text_position", ctypes.c_int), ("length", ctypes.c_int),
                ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", _EspeakId)]


class _EspeakVoice(ctypes.Structure):
    _fields_ = [("name", ctypes.c_char_p), ("languages", ctypes.c_char_p),
                ("identifier", ctypes.c_char_p), ("gender", ctypes.c_ubyte), ("age", ctypes.c_ubyte),
                ("variant", ctypes.c_ubyte), ("xx1", ctypes.c_ubyte), ("score", ctypes.c_int),
                ("spare", ctypes.c_void_p)]


_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INIT_PHONEME_EVENTS_DONT_EXIT = 0x8001  # espeakINITIALIZE_PHONEME_EVENTS | espeakINITIALIZE_DONT_EXIT
_POS_CHARACTER = 1
_CHARS_AUTO = 0
_PARAM_RATE = 1
_EV_LIST_TERMINATED, _EV_WORD, _EV_PHONEME = 0, 1, 7
_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int,
                             ctypes.POINTER(_EspeakEvent))


class _Espeak:
    """The process-wide eSpeak NG engine (the C library keeps global state)."""

    def __init__(self) -> None:
        try:
            import espeakng_loader
        except ImportError as exc:  # pragma: no cover - a hard dependency
            raise WavesyncError("offline TTS needs the package espeakng-loader (pip install espeakng-loader)") from exc
        lib = ctypes.CDLL(espeakng_loader.get_library_path())
        lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
        lib.espeak_Initialize.restype = ctypes.c_int
        lib.espeak_SetSynthCallback.argtypes = [_CALLBACK]
        lib.espeak_SetSynthCallback.restype = None
        lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
        lib.espeak_SetVoiceByName.restype = ctypes.c_int
        lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
        lib.espeak_SetParameter.restype = ctypes.c_int
        lib.espeak_Synth.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int, ctypes.c_uint,
                                     ctypes.c_uint, ctypes.POINTER(ctypes.c_uint), ctypes.c_void_p]
        lib.espeak_Synth.restype = ctypes.c_int
        lib.espeak_Synchronize.restype = ctypes.c_int
        lib.espeak_ListVoices.argtypes = [ctypes.c_void_p]
        lib.espeak_ListVoices.restype = ctypes.POINTER(ctypes.POINTER(_EspeakVoice))
        lib.espeak_GetCurrentVoice.restype = ctypes.POINTER(_EspeakVoice)
        lib.espeak_SetVoiceByFile.argtypes = [ctypes.c_char_p]
        lib.espeak_SetVoiceByFile.restype = ctypes.c_int
        sr = lib.espeak_Initialize(_AUDIO_OUTPUT_SYNCHRONOUS, 0, espeakng_loader.get_data_path().encode(),
                                   _INIT_PHONEME_EVENTS_DONT_EXIT)
        if sr <= 0:
            raise WavesyncError(f"eSpeak NG failed to initialize (returned {sr})")
        self.lib = lib
        self.sample_rate = int(sr)
        self.lock = threading.Lock()
        self._flutterless: dict[str, Path | None] = {}
        self._voice_dir: tempfile.TemporaryDirectory | None = None
        self._chunks: list[np.ndarray] = []
        self._events: list[tuple[int, int, int, bytes]] = []
        self._callback = _CALLBACK(self._on_synth)  # keep a reference: C holds the pointer
        lib.espeak_SetSynthCallback(self._callback)

    def _on_synth(self, wav, n_samples, events) -> int:
        if n_samples > 0:
            self._chunks.append(np.ctypeslib.as_array(wav, (n_samples,)).copy())
        i = 0
        while events[i].type != _EV_LIST_TERMINATED:
            ev = events[i]
            if ev.type in (_EV_WORD, _EV_PHONEME):
                name = bytes(ev.id.string).rstrip(b"\0") if ev.type == _EV_PHONEME else b""
                self._events.append((ev.type, ev.text_position, ev.sample, name))
            i += 1
        return 0

    def voices(self) -> list[str]:
        """Identifiers of the installed voices (e.g. ``"en-us"``)."""
        arr = self.lib.espeak_ListVoices(None)
        out, i = [], 0
        while arr[i]:
            langs = arr[i].contents.languages
            if langs:
                out.append(langs[1:].split(b"\0")[0].decode("ascii", "replace"))
            i += 1
        return sorted(set(out))

    def set_voice(self, voice: str, rate_wpm: int) -> None:
        """Select ``voice`` without pitch flutter, and the speaking rate.

        eSpeak NG's wavegen adds "flutter" (a pitch wobble) from a table whose index
        is a function-static that keeps running across utterances and is never
        reset, so the same text gives a few samples more or less on each call in a
        process. Loading the voice's own file plus ``flutter 0`` (a copy in a
        temporary folder) makes synthesis a pure function of text, voice and rate.
        """
        if self.lib.espeak_SetVoiceByName(voice.encode("utf-8")) != 0:
            some = ", ".join(v for v in self.voices() if v.startswith("en"))
            raise InputError("voice", "", f"unknown eSpeak NG voice {voice!r} (English ones: {some})")
        path = self._flutterless.get(voice)
        if path is None:
            path = self._write_flutterless(voice)
            self._flutterless[voice] = path
        if path is not None and self.lib.espeak_SetVoiceByFile(str(path).encode()) != 0:
            log.debug("eSpeak NG could not load %s; keeping the voice with flutter", path)
        self.lib.espeak_SetParameter(_PARAM_RATE, int(rate_wpm), 0)

    def _write_flutterless(self, voice: str) -> Path | None:
        import espeakng_loader

        current = self.lib.espeak_GetCurrentVoice()
        ident = current.contents.identifier if current else None
        data = Path(espeakng_loader.get_data_path())
        source = next((d / ident.decode() for d in (data / "lang", data / "voices") if ident
                       and (d / ident.decode()).is_file()), None)
        if source is None:
            log.debug("no voice file for %r; keeping the voice with flutter", voice)
            return None
        if self._voice_dir is None:
            self._voice_dir = tempfile.TemporaryDirectory(prefix="wavesync-voices-")
        target = Path(self._voice_dir.name) / re.sub(r"[^A-Za-z0-9_.-]", "_", voice)
        target.write_text(source.read_text(encoding="utf-8") + "\nflutter 0\n", encoding="utf-8")
        return target

    def synth(self, text: str) -> tuple[np.ndarray, list[tuple[int, int, int, bytes]]]:
        """Speak one chunk. Returns (audio int16 (n,), events ``(type, text_position 1-based, sample, phoneme)``)."""
        self._chunks, self._events = [], []
        data = text.encode("utf-8")
        uid = ctypes.c_uint(0)
        rc = self.lib.espeak_Synth(data, len(data) + 1, 0, _POS_CHARACTER, 0, _CHARS_AUTO, ctypes.byref(uid), None)
        self.lib.espeak_Synchronize()
        if rc != 0:
            raise WavesyncError(f"eSpeak NG synthesis failed (error {rc})")
        audio = np.concatenate(self._chunks) if self._chunks else np.zeros(0, np.int16)
        return audio.astype(np.int16, copy=False), self._events


_ENGINE: _Espeak | None = None
_ENGINE_LOCK = threading.Lock()


def _engine() -> _Espeak:
    global _ENGINE
    with _ENGINE_LOCK:
        if _ENGINE is None:
            _ENGINE = _Espeak()
        return _ENGINE


# ------------------------------------------------------------------------ synthesis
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
    script = text_or_script if isinstance(text_or_script, Script) else None
    text = script.text if script is not None else text_or_script
    if not isinstance(text, str):
        raise InputError("text", "", f"expected a string or a Script, got {type(text).__name__}")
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

    engine = _engine()
    sr = engine.sample_rate
    starts_chr = [t[1] for t in tokens]
    n_tok = len(tokens)
    start_smp = np.full(n_tok, -1, dtype=np.int64)
    stress_smp = np.full(n_tok, -1, dtype=np.int64)
    stress_rank = np.full(n_tok, 9, dtype=np.int8)  # 0 primary, 1 secondary, 2 any vowel
    chunk_end_smp = np.zeros(n_tok, dtype=np.int64)  # audio end of the token's chunk
    pieces, offset_smp = [], 0
    with engine.lock:
        engine.set_voice(voice, int(round(rate_wpm)))
        for offset_chr, piece in _chunks(cleaned, max_chunk_chars):
            audio, events = engine.synth(piece)
            chunk_first = bisect.bisect_left(starts_chr, offset_chr)
            chunk_last = bisect.bisect_left(starts_chr, offset_chr + len(piece))
            for etype, pos, smp, name in events:
                k = bisect.bisect_right(starts_chr, offset_chr + pos - 1) - 1
                k = min(max(k, chunk_first), chunk_last - 1)
                if k < 0:
                    continue
                s = offset_smp + smp
                if etype == _EV_WORD:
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


# --------------------------------------------------------------------- energy stress
def energy_envelope(audio: np.ndarray, sample_rate: int) -> tuple[np.ndarray, np.ndarray]:
    """Short-time RMS envelope.

    Args:
        audio: waveform, shape (n_samples,), any numeric dtype.
        sample_rate: [Hz].

    Returns:
        ``(t, rms)``: frame centres [s] and RMS amplitude, both shape (n_frames,),
        frames of :data:`ENERGY_WINDOW_S` every :data:`ENERGY_HOP_S`.
    """
    x = np.asarray(audio, dtype=float).ravel()
    win = max(1, int(round(ENERGY_WINDOW_S * sample_rate)))
    hop = max(1, int(round(ENERGY_HOP_S * sample_rate)))
    csum = np.concatenate([[0.0], np.cumsum(x * x)])
    centers = np.arange(0, len(x), hop)
    lo = np.clip(centers - win // 2, 0, len(x))
    hi = np.clip(centers + win - win // 2, 0, len(x))
    rms = np.sqrt((csum[hi] - csum[lo]) / np.maximum(hi - lo, 1))
    return centers / sample_rate, rms


def energy_stress(words: Sequence[Word], audio: np.ndarray, sample_rate: int) -> tuple[Word, ...]:
    """Set each word's ``stress_s`` to the peak of the short-time energy inside it
    (the word centre when no frame falls inside)."""
    t, rms = energy_envelope(audio, sample_rate)
    out = []
    for w in words:
        lo, hi = np.searchsorted(t, [w.start_s, w.end_s], side="left")
        stress = float(t[lo + int(np.argmax(rms[lo:hi]))]) if hi > lo else w.centre_s
        out.append(replace(w, stress_s=min(max(stress, w.start_s), w.end_s)))
    return tuple(out)


# -------------------------------------------------------------------------- imports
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
        try:
            obj = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise InputError(source, "", f"invalid JSON (line {exc.lineno}, column {exc.colno}): {exc.msg}") from None
        timings = _timings_from_obj(obj, source)
    if audio is not None:
        if not sample_rate:
            raise InputError("sample_rate", "", "required together with audio")
        duration = len(audio) / float(sample_rate)
        last = max((w.end_s for w in timings.words), default=0.0)
        if last > duration + AUDIO_END_TOLERANCE_S:
            raise InputError(source, "words", f"the last word ends at {last:.3f} s but the audio lasts "
                                              f"{duration:.3f} s: timings and audio do not belong together")
        if timings.stress_source == STRESS_CENTER:
            timings = Timings(energy_stress(timings.words, audio, sample_rate), STRESS_ENERGY, int(sample_rate))
        else:
            timings = Timings(timings.words, timings.stress_source, int(sample_rate))
    return timings


#: How far [s] the last word may end after the end of the audio it is loaded with
#: (rounding of exported timestamps).
AUDIO_END_TOLERANCE_S = 0.25


def _timings_from_obj(obj: Any, source: str) -> Timings:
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
    if stress_source not in _STRESS_SOURCES:
        raise InputError(source, "stress_source", f"expected one of {_STRESS_SOURCES}, got {stress_source!r}")
    sr = obj.get("sample_rate") if isinstance(obj, Mapping) else None
    if sr is not None and (isinstance(sr, bool) or not isinstance(sr, int) or sr <= 0):
        raise InputError(source, "sample_rate", f"expected a positive integer or null, got {sr!r}")
    return Timings(tuple(words), stress_source, sr)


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
    entries = []
    for i, r in enumerate(rows):
        if len(r) <= max(cols.values()):
            raise InputError(source, f"row {i + 1}", f"expected columns word,start,end, got {r!r}")
        entries.append({k: r[c] for k, c in cols.items()})
        for k in ("start", "end"):
            try:
                entries[-1][k] = float(entries[-1][k])
            except ValueError:
                raise InputError(source, f"row {i + 1}.{k}", f"expected seconds, got {r[cols[k]]!r}") from None
    return _timings_from_obj(entries, source)


def _seconds(v: Any, source: str, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(source, where, f"expected a time in seconds, got {v!r}")
    if not math.isfinite(v) or v < 0:
        raise InputError(source, where, f"expected a finite time >= 0 s, got {v!r}")
    return float(v)


_EDGE_RE = re.compile(r"^[\W_]+|[\W_]+$")


def _strip_word(word: str) -> str:
    return _EDGE_RE.sub("", word.strip())


# ------------------------------------------------------------------------ alignment
_CONTRACTIONS = {"won't": ["will", "not"], "can't": ["can", "not"], "cannot": ["can", "not"],
                 "shan't": ["shall", "not"], "let's": ["let", "us"], "ain't": ["is", "not"]}
_SUFFIXES = (("n't", "not"), ("'re", "are"), ("'ve", "have"), ("'ll", "will"), ("'d", "would"), ("'m", "am"),
             ("'s", "'s"))
_NUMBER_WORDS = {w: str(i) for i, w in enumerate(
    "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen sixteen "
    "seventeen eighteen nineteen".split())}
_NUMBER_WORDS.update({w: str(10 * (i + 2)) for i, w in enumerate(
    "twenty thirty forty fifty sixty seventy eighty ninety".split())})
_NUMBER_WORDS.update({"hundred": "100", "thousand": "1000", "million": "1000000"})
_ORDINAL_WORDS = {w: i + 1 for i, w in enumerate(
    "first second third fourth fifth sixth seventh eighth ninth tenth eleventh twelfth thirteenth fourteenth "
    "fifteenth sixteenth seventeenth eighteenth nineteenth".split())}
_ORDINAL_WORDS.update({w: 10 * (i + 2) for i, w in enumerate(
    "twentieth thirtieth fortieth fiftieth sixtieth seventieth eightieth ninetieth".split())})
_ORDINAL_RE = re.compile(r"^(\d+)(?:st|nd|rd|th)$")
_SCALES = {"hundred": 100, "thousand": 1000, "million": 1000000}


def _number_value(parts: list[str]) -> tuple[int, bool] | None:
    """(value, ordinal) of number words such as ["forty", "two"] or ["twenty", "first"],
    or None when a part is not a number word."""
    total = current = 0
    ordinal = False
    for k, part in enumerate(parts):
        if part in _ORDINAL_WORDS and k == len(parts) - 1:
            current += _ORDINAL_WORDS[part]
            ordinal = True
        elif part in _SCALES:
            current = max(current, 1) * _SCALES[part]
            if _SCALES[part] >= 1000:
                total, current = total + current, 0
        elif part in _NUMBER_WORDS:
            current += int(_NUMBER_WORDS[part])
        else:
            return None
    return total + current, ordinal


def _number_token(value: int, ordinal: bool) -> str:
    """The one normalized form of a number: "42", or "21st"-style ordinals as "21th"."""
    return f"{value}th" if ordinal else str(value)


def _subtokens(word: str) -> list[str]:
    """Normalized pieces of a word for alignment: Unicode (accents dropped), case,
    punctuation, contractions ("don't" -> do, not), numbers ("1,800" -> 1800,
    "five" -> 5), hyphenated parts."""
    w = unicodedata.normalize("NFKD", normalize_word(word))
    w = "".join(ch for ch in w if not unicodedata.combining(ch))
    parts = [x for x in re.split(r"[-\s]+", w) if x]
    number = _number_value(parts) if parts else None
    if number is not None:                      # "forty-two" -> 42, "twenty-first" -> 21th
        return [_number_token(*number)]
    m = _ORDINAL_RE.match(w)
    if m:                                       # "21st" -> 21th, "2nd" -> 2th
        return [_number_token(int(m.group(1)), True)]
    out: list[str] = []
    for part in parts:
        if re.fullmatch(r"\d+(?:,\d{3})+(?:\.\d+)?", part):
            out.append(part.replace(",", ""))
            continue
        if part in _CONTRACTIONS:
            out += _CONTRACTIONS[part]
            continue
        for suffix, full in _SUFFIXES:
            if part.endswith(suffix) and len(part) > len(suffix):
                out += [part[:-len(suffix)], full]
                break
        else:
            out.append(_NUMBER_WORDS.get(part, part))
    return out or [w]


def align(script: Script | Sequence[str], timings: Timings) -> Timings:
    """Give every script word a time from ``timings``.

    Both word lists are normalized (:func:`_subtokens`) and aligned as sequences
    (longest matching blocks, then one-to-one fuzzy matches inside substituted
    stretches). A script word takes the span of the timed (sub)words it matched;
    runs of unmatched words share the gap between their matched neighbours in
    proportion to their length.

    Args:
        script: a :class:`Script` or a list of words.
        timings: timed words (e.g. from :func:`load_timings`).

    Returns:
        Timings with one entry per script word, in order, same ``stress_source``
        and ``sample_rate``.

    Raises:
        InputError: fewer than :data:`MIN_ALIGNED_FRACTION` of the script words
            matched; the message lists the unmatched words.
    """
    words = list(script.words if isinstance(script, Script) else script)
    if not words:
        raise InputError("script", "", "no words to align")
    if not timings.words:
        raise InputError("timings", "", "no timed words")
    a_sub, a_owner = [], []
    for i, w in enumerate(words):
        for s in _subtokens(w):
            a_sub.append(s)
            a_owner.append(i)
    b_sub, b_span = [], []
    for tw in timings.words:
        subs = _subtokens(tw.text)
        d = (tw.end_s - tw.start_s) / len(subs)
        for r, s in enumerate(subs):
            b_sub.append(s)
            b_span.append((tw.start_s + r * d, tw.start_s + (r + 1) * d, tw.stress_or_centre_s))
    pairs: list[tuple[int, int]] = []
    sm = difflib.SequenceMatcher(None, a_sub, b_sub, autojunk=False)
    for op, i1, i2, j1, j2 in sm.get_opcodes():
        if op == "equal":
            pairs += list(zip(range(i1, i2), range(j1, j2)))
        elif op == "replace" and i2 - i1 == j2 - j1:
            pairs += [(i, j) for i, j in zip(range(i1, i2), range(j1, j2))
                      if difflib.SequenceMatcher(None, a_sub[i], b_sub[j]).ratio() >= FUZZY_MATCH_RATIO]
    n = len(words)
    start = np.full(n, np.nan)
    end = np.full(n, np.nan)
    stress = np.full(n, np.nan)
    for ia, jb in pairs:
        i = a_owner[ia]
        s, e, tw_stress = b_span[jb]
        start[i] = s if np.isnan(start[i]) else min(start[i], s)
        end[i] = e if np.isnan(end[i]) else max(end[i], e)
        if s <= tw_stress <= e or np.isnan(stress[i]):
            stress[i] = tw_stress
    matched = ~np.isnan(start)
    n_matched = int(matched.sum())
    if n_matched < MIN_ALIGNED_FRACTION * n:
        missing = [words[i] for i in np.flatnonzero(~matched)]
        shown = ", ".join(repr(w) for w in missing[:20]) + (f", … ({len(missing)} in all)" if len(missing) > 20 else "")
        raise InputError("timings", "words", f"only {n_matched} of {n} script words "
                                             f"({100 * n_matched / n:.0f}%, need {100 * MIN_ALIGNED_FRACTION:.0f}%) "
                                             f"were found in the timings; unmatched: {shown}")
    _interpolate_unmatched(words, start, end, matched)
    out = []
    for i in range(n):
        s, e = float(start[i]), float(max(end[i], start[i]))
        st = float(stress[i]) if matched[i] and s <= stress[i] <= e else 0.5 * (s + e)
        out.append(Word(s, e, stress_s=st, text=words[i]))
    if n_matched < n:
        log.info("align: %d of %d words interpolated", n - n_matched, n)
    return Timings(tuple(out), timings.stress_source, timings.sample_rate)


def _interpolate_unmatched(words: list[str], start: np.ndarray, end: np.ndarray, matched: np.ndarray) -> None:
    """Fill NaN start/end of unmatched runs in place (see :func:`align`)."""
    n = len(words)
    # make matched spans monotone (alignment is monotone, spans may touch)
    idx = np.flatnonzero(matched)
    avg = float(np.mean(end[idx] - start[idx])) if len(idx) else 0.3
    i = 0
    while i < n:
        if matched[i]:
            i += 1
            continue
        k = i
        while k < n and not matched[k]:
            k += 1
        lens = np.array([max(len(w), 1) for w in words[i:k]], dtype=float)
        if i > 0 and k < n:
            lo, hi = end[i - 1], max(start[k], end[i - 1])
        elif k < n:  # leading run
            hi = start[k]
            lo = max(0.0, hi - avg * (k - i))
        else:  # trailing run
            lo = end[i - 1]
            hi = lo + avg * (k - i)
        edges = lo + (hi - lo) * np.concatenate([[0.0], np.cumsum(lens) / lens.sum()])
        start[i:k], end[i:k] = edges[:-1], edges[1:]
        i = k


# ------------------------------------------------------------------------- pauses
def insert_pauses(timings: Timings, audio: np.ndarray | None, sample_rate: int | None,
                  boundary_delays: Sequence[tuple[int, float]] | Mapping[int, float]
                  ) -> tuple[Timings, np.ndarray | None]:
    """Insert silences before given words (no time-stretching).

    Args:
        timings: the words, n_words entries.
        audio: the matching waveform, shape (n_samples,), or None (timings only).
        sample_rate: of ``audio`` [Hz]; with a rate, every delay is rounded to a whole
            number of samples and the timings shift by exactly that much.
        boundary_delays: ``(word_index, delay_s)`` pairs (or a mapping): insert
            ``delay_s`` seconds of silence just before word ``word_index``, so every word
            with index >= ``word_index`` is shifted by ``delay_s``; shifts accumulate
            (pairs with the same index add up). ``word_index`` in ``0..n_words-1``,
            ``delay_s >= 0``. This is the scheduler's forward-propagation output.

    Returns:
        ``(timings, audio)``: shifted timings and the audio with zeros inserted in the
        middle of the gap before each delayed word (at its start when words touch);
        ``audio`` is None when None was given.

    Raises:
        InputError: bad index or delay.
    """
    items = list(boundary_delays.items()) if isinstance(boundary_delays, Mapping) else list(boundary_delays)
    n = len(timings.words)
    pauses = []
    for pos, item in enumerate(items):
        try:
            k, d = item
        except (TypeError, ValueError):
            raise InputError("boundary_delays", f"[{pos}]", f"expected (word_index, delay_s), got {item!r}") from None
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < n:
            raise InputError("boundary_delays", f"[{pos}]", f"word index must be an integer in 0..{n - 1}, got {k!r}")
        if isinstance(d, bool) or not isinstance(d, (int, float, np.floating)) or not math.isfinite(d) or d < 0:
            raise InputError("boundary_delays", f"[{pos}]", f"delay must be a finite number of seconds >= 0, got {d!r}")
        pauses.append(Pause(int(k), float(d)))
    if audio is not None and not sample_rate:
        raise InputError("sample_rate", "", "required together with audio")
    shift = word_shifts(n, pauses, sample_rate)
    new_words = tuple(replace(w, start_s=w.start_s + s, end_s=w.end_s + s,
                              stress_s=None if w.stress_s is None else w.stress_s + s)
                      for w, s in zip(timings.words, shift))
    new_timings = Timings(new_words, timings.stress_source,
                          timings.sample_rate if timings.sample_rate is not None else sample_rate)
    if audio is None:
        return new_timings, None
    audio = np.asarray(audio)
    if audio.ndim != 1:
        raise InputError("audio", "", f"expected shape (n_samples,), got {audio.shape}")
    positions = pause_positions(timings, len(audio), sample_rate)
    n_ins = pause_samples(n, pauses, sample_rate)
    pieces, prev = [], 0
    for k in np.flatnonzero(n_ins):
        p = int(positions[k])
        pieces += [audio[prev:p], np.zeros(int(n_ins[k]), dtype=audio.dtype)]
        prev = p
    pieces.append(audio[prev:])
    return new_timings, np.concatenate(pieces)


def pause_positions(timings: Timings, n_samples: int, sample_rate: int) -> np.ndarray:
    """Sample index, for every word k, where a pause before word k is inserted: the
    middle of the gap between word k-1's end and word k's start (from 0 for k = 0),
    never before word k-1's end unless the words overlap; non-decreasing.
    Shape (n_words,)."""
    starts, ends = timings.starts, timings.ends
    prev_end = np.concatenate([[0.0], ends[:-1]])
    mid = np.where(starts > prev_end, 0.5 * (prev_end + starts), starts)
    pos = np.clip(np.round(mid * sample_rate).astype(np.int64), 0, n_samples)
    return np.maximum.accumulate(pos)


# ------------------------------------------------------------------------ WAV I/O
def write_wav(path: str | os.PathLike, audio: np.ndarray, sample_rate: int) -> None:
    """Write mono int16 ``audio`` (n_samples,) to a 16-bit PCM WAV file, atomically."""
    audio = np.asarray(audio)
    if audio.ndim != 1:
        raise InputError(str(path), "", f"expected mono audio of shape (n_samples,), got {audio.shape}")
    buf = io.BytesIO()
    with wave.open(buf, "wb") as wf:
        wf.setnchannels(1)
        wf.setsampwidth(2)
        wf.setframerate(int(sample_rate))
        wf.writeframes(audio.astype("<i2").tobytes())
    write_bytes_atomic(path, buf.getvalue())


def read_wav(path: str | os.PathLike) -> tuple[np.ndarray, int]:
    """Read a 16-bit PCM WAV file. Returns (int16 mono audio (n_samples,), sample rate [Hz]);
    several channels are averaged."""
    try:
        with wave.open(str(path), "rb") as wf:
            if wf.getsampwidth() != 2:
                raise InputError(str(path), "", f"expected 16-bit PCM, got {8 * wf.getsampwidth()}-bit")
            ch, sr = wf.getnchannels(), wf.getframerate()
            data = np.frombuffer(wf.readframes(wf.getnframes()), dtype="<i2")
    except (OSError, EOFError, wave.Error) as exc:
        raise InputError(str(path), "", f"cannot read WAV: {exc}") from None
    if ch > 1:
        data = data.reshape(-1, ch).mean(axis=1).round().astype(np.int16)
    return data.astype(np.int16), sr


# ---------------------------------------------------------------- local Whisper
def transcribe(audio_path: str | os.PathLike, model: str = "base", language: str | None = None) -> Timings:
    """Transcribe with a locally installed Whisper (extra ``[whisper]``), word timestamps on.

    Uses ``faster-whisper`` (``local_files_only=True``) or ``openai-whisper`` (the
    model file must already be in its cache or be a path); nothing is downloaded.
    ``stress_s`` is the energy peak of each word in the audio.

    Raises:
        WavesyncError: no Whisper package, or the model is not installed.
    """
    audio_path = str(audio_path)
    try:
        from faster_whisper import WhisperModel  # type: ignore[import-not-found]
    except ImportError:
        WhisperModel = None
    if WhisperModel is not None:
        try:
            fw = WhisperModel(model, device="cpu", compute_type="int8", local_files_only=True)
        except Exception as exc:  # noqa: BLE001 - report, never download
            raise WavesyncError(f"faster-whisper model {model!r} is not installed locally ({exc}); "
                                "nothing is downloaded at run time") from None
        segments, _ = fw.transcribe(audio_path, language=language, word_timestamps=True)
        obj = {"segments": [{"words": [{"word": w.word, "start": w.start, "end": w.end} for w in s.words or []]}
                            for s in segments]}
    else:
        try:
            import whisper  # type: ignore[import-not-found]
        except ImportError:
            raise WavesyncError("local transcription needs a Whisper package: "
                                "pip install 'wavesync-motion[whisper]'") from None
        model_path = Path(model)
        if not model_path.is_file():
            cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "whisper"
            model_path = cache / f"{model}.pt"
        if not model_path.is_file():
            raise WavesyncError(f"Whisper model {model!r} is not installed (looked for {model_path}); "
                                "nothing is downloaded at run time")
        m = whisper.load_model(str(model_path), device="cpu")
        obj = m.transcribe(audio_path, language=language, word_timestamps=True)
    timings = _timings_from_obj(obj, audio_path)
    audio, sr = read_wav(audio_path)
    return Timings(energy_stress(timings.words, audio, sr), STRESS_ENERGY, sr)
