"""Word timings: offline TTS with word and stress events, imports, alignment, pauses.

* :func:`synthesize` speaks a text or a :class:`~wavesync_motion.scripting.script.Script` with
  eSpeak NG (the library and its data ship in the PyPI package ``espeakng-loader``;
  driven through ctypes, no network) and returns the waveform with per-word
  start/end times and the time of each word's primary-stressed vowel.
* :func:`load_timings` imports Whisper JSON (openai-whisper, whisper-timestamped,
  faster-whisper) and plain ``[{"word", "start", "end"}]`` JSON or CSV.
* :func:`align` maps script words onto timed words (normalized sequence alignment,
  interpolation of the few unmatched ones).
* :func:`insert_pauses` inserts sample-exact silences at word boundaries, shifting
  the later words (no time-stretching).

Modules: :mod:`.timings` (:class:`Timings`), :mod:`._espeak` (the eSpeak NG
binding), :mod:`.synthesis` (:func:`synthesize`), :mod:`.energy` (stress from the
audio's energy), :mod:`.formats` (:func:`load_timings`), :mod:`.alignment`
(:func:`align`), :mod:`.pauses` (:func:`insert_pauses`), :mod:`.wav` (WAV files),
:mod:`.transcription` (:func:`transcribe`, local Whisper). Timed words are
:class:`~wavesync_motion.speech.words.Word`.

All times are in seconds from the start of the audio; audio is mono int16 with
shape ``(n_samples,)``. Design notes: ``docs/speech.md``.
"""
from __future__ import annotations

from .alignment import FUZZY_MATCH_RATIO, MIN_ALIGNED_FRACTION, align
from .energy import ENERGY_HOP_S, ENERGY_WINDOW_S, energy_envelope, energy_stress
from .formats import AUDIO_END_TOLERANCE_S, load_timings
from .pauses import insert_pauses, pause_positions
from .synthesis import (
    DEFAULT_RATE_WPM,
    MAX_CHUNK_CHARS,
    RATE_RANGE_WPM,
    SILENCE_REL_AMPLITUDE,
    Speech,
    clean_for_speech,
    synthesize,
)
from .timings import START_JITTER_S, STRESS_CENTER, STRESS_ENERGY, STRESS_PHONEMES, Timings
from .transcription import transcribe
from .wav import SAMPLE_RATE_RANGE_HZ, read_wav, write_wav
from .words import Word, WordTiming

__all__ = [
    "AUDIO_END_TOLERANCE_S",
    "DEFAULT_RATE_WPM",
    "ENERGY_HOP_S",
    "ENERGY_WINDOW_S",
    "FUZZY_MATCH_RATIO",
    "MAX_CHUNK_CHARS",
    "MIN_ALIGNED_FRACTION",
    "RATE_RANGE_WPM",
    "SAMPLE_RATE_RANGE_HZ",
    "SILENCE_REL_AMPLITUDE",
    "START_JITTER_S",
    "STRESS_CENTER",
    "STRESS_ENERGY",
    "STRESS_PHONEMES",
    "Speech",
    "Timings",
    "Word",
    "WordTiming",
    "align",
    "clean_for_speech",
    "energy_envelope",
    "energy_stress",
    "insert_pauses",
    "load_timings",
    "pause_positions",
    "read_wav",
    "synthesize",
    "transcribe",
    "write_wav",
]
