"""The eSpeak NG engine, driven through ctypes (no network).

The C library and its data ship in the PyPI package ``espeakng-loader``. The engine
is initialized once per process (:func:`engine`), synchronously and with word and
phoneme events; the C library keeps global state, so every use holds
:attr:`Engine.lock`. :mod:`.synthesis` turns its audio and events into timed words.
"""
from __future__ import annotations

import ctypes
import logging
import re
import tempfile
import threading
from pathlib import Path

import espeakng_loader
import numpy as np

from .._errors import InputError, WavesyncError

__all__ = ["EV_PHONEME", "EV_WORD", "Engine", "engine"]

log = logging.getLogger(__name__)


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
_EV_LIST_TERMINATED, EV_WORD, EV_PHONEME = 0, 1, 7
_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int,
                             ctypes.POINTER(_EspeakEvent))


class Engine:
    """The process-wide eSpeak NG engine (the C library keeps global state)."""

    def __init__(self) -> None:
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
            if ev.type in (EV_WORD, EV_PHONEME):
                name = bytes(ev.id.string).rstrip(b"\0") if ev.type == EV_PHONEME else b""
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


_ENGINE: Engine | None = None
_ENGINE_LOCK = threading.Lock()


def engine() -> Engine:
    """The process-wide :class:`Engine`, initialized on first use."""
    global _ENGINE
    with _ENGINE_LOCK:
        if _ENGINE is None:
            _ENGINE = Engine()
        return _ENGINE
