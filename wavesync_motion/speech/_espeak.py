"""The eSpeak NG engine, driven through ctypes (no network).

The C library and its data ship in the PyPI package ``espeakng-loader``. It runs
synchronously, with word and phoneme events. :mod:`.synthesis` turns its audio and
events into timed words.

**Synthesis from a fresh state.** The C library keeps state from one utterance to
the next in globals it never resets: the glottal phase, the automatic gain control,
the previous frame, among others. So the same text could come out a few samples
different depending on what was spoken before in the same process (measured: the
paper's casual scene alternated between two versions, word ends 0.6 ms apart, from
one call to the next). :func:`synthesize_pieces` therefore never synthesizes in a
long-lived engine. A small helper process (the *zygote*, started on first use)
initializes eSpeak NG once and never speaks; for each request it forks, the fork
speaks from that untouched state and exits. Synthesis is then a pure function of
the text, the voice and the rate, in any process and after any history, for about
a millisecond per request (the fork of a small process). Setting the voice (~15 ms:
it loads the voice's files) is done once too, in a helper per voice and rate that
sets it before it forks (the two most recent are kept). Where the helper cannot
run (no ``fork``), synthesis falls back to an in-process :class:`Engine` and logs
that outputs may depend on earlier calls.
"""
from __future__ import annotations

import atexit
import ctypes
import logging
import os
import pickle
import re
import struct
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import espeakng_loader
import numpy as np

from .._errors import InputError, WavesyncError

__all__ = ["EV_PHONEME", "EV_WORD", "Engine", "engine", "sample_rate", "synthesize_pieces",
           "synthesize_pieces_begin"]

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


# --------------------------------------------------------------------------- fresh-state synthesis

#: One audio piece and its events, as :meth:`Engine.synth` returns them.
Piece = tuple[np.ndarray, list[tuple[int, int, int, bytes]]]


def _send(stream: Any, obj: object) -> None:
    stream.write(_framed(obj))
    stream.flush()


def _receive(stream: Any) -> Any:
    head = stream.read(8)
    if len(head) < 8:
        raise EOFError("the eSpeak NG helper process closed its pipe")
    (n,) = struct.unpack("<Q", head)
    data = stream.read(n)
    if len(data) < n:
        raise EOFError("the eSpeak NG helper process closed its pipe")
    return pickle.loads(data)


def _error_reply(exc: BaseException) -> tuple:
    if isinstance(exc, InputError):
        return ("input", exc.source, exc.field, exc.message)
    return ("error", f"{type(exc).__name__}: {exc}")


def _read_exact(fd: int, n: int) -> bytes:
    parts, left = [], n
    while left:
        part = os.read(fd, left)
        if not part:
            raise EOFError("end of requests")
        parts.append(part)
        left -= len(part)
    return b"".join(parts)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


#: Exit status of a zygote's fork that found no request (the client closed the pipe).
_NO_REQUEST = 3


def _zygote_main(voice: str | None = None, rate_wpm: int | None = None) -> None:
    """The helper process: one initialized engine that never speaks; a fork per request.

    Protocol on stdin/stdout: length-prefixed pickles. The zygote first sends
    ``("ready", sample_rate)``. Requests: ``("voices",)`` and
    ``("synth", voice, rate_wpm, pieces)``; replies ``("ok", value)``, or
    ``("input", source, field, message)`` / ``("error", text)``. End of stdin ends it.

    The fork is made *before* the request is read, so every fork starts from the
    same memory, whatever was asked before: eSpeak NG's output was seen to depend
    on what its heap held, not only on its globals, and the zygote does nothing
    between two forks but wait.
    """
    reply_fd = os.dup(1)
    os.dup2(2, 1)                 # anything the C library prints goes to stderr, not into the replies
    eng = Engine()
    # one folder for the voice files the forks write (a fork's own would outlive it)
    eng._voice_dir = tempfile.TemporaryDirectory(prefix="wavesync-voices-")
    preset = None
    if voice is not None and rate_wpm is not None:
        try:
            eng.set_voice(voice, rate_wpm)
            preset = (voice, int(rate_wpm))
        except Exception as exc:   # noqa: BLE001 - reported instead of the ready message
            _write_all(reply_fd, _framed(_error_reply(exc)))
            return
    _write_all(reply_fd, _framed(("ready", eng.sample_rate)))
    while True:
        pid = os.fork()
        if pid == 0:
            os._exit(_zygote_fork(eng, reply_fd, preset))
        _, status = os.waitpid(pid, 0)
        code = os.waitstatus_to_exitcode(status)
        if code == _NO_REQUEST:
            return
        if code != 0:              # the fork died before it could reply
            _write_all(reply_fd, _framed(("error", f"the synthesis process ended with status {code}")))


def _framed(obj: object) -> bytes:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return struct.pack("<Q", len(data)) + data


def _zygote_fork(eng: Engine, reply_fd: int, preset: tuple[str, int] | None = None) -> int:
    """One request, in a fork of the zygote; returns the exit status. ``preset``: the
    voice and rate the zygote already set (a request for them does not set them again)."""
    try:
        (n,) = struct.unpack("<Q", _read_exact(0, 8))
        request = pickle.loads(_read_exact(0, n))
    except EOFError:
        return _NO_REQUEST
    try:
        if request[0] == "voices":
            reply: tuple = ("ok", eng.voices())
        else:
            _, voice, rate_wpm, pieces = request
            if (voice, int(rate_wpm)) != preset:
                eng.set_voice(voice, rate_wpm)
            reply = ("ok", [eng.synth(piece) for piece in pieces])
    except Exception as exc:   # noqa: BLE001 - every failure goes back to the caller
        reply = _error_reply(exc)
    try:
        _write_all(reply_fd, _framed(reply))
    except BaseException:      # noqa: BLE001
        return 1
    return 0


def _raise(reply: tuple) -> None:
    if reply[0] == "input":
        raise InputError(reply[1], reply[2], reply[3])
    raise WavesyncError(f"eSpeak NG synthesis failed ({reply[1]})")


class _Zygote:
    """The client end of the helper process (one per process that uses it)."""

    def __init__(self, voice: str | None = None, rate_wpm: int | None = None) -> None:
        env = dict(os.environ)
        # the helper imports this very package, wherever it was imported from
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        args = "" if voice is None else f"{voice!r}, {int(rate_wpm or 0)}"
        self.proc = subprocess.Popen(
            [sys.executable, "-c", f"from wavesync_motion.speech._espeak import _zygote_main; _zygote_main({args})"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, close_fds=True)
        self.pid = os.getpid()
        self.lock = threading.Lock()
        self.owner: int | None = None     # the thread whose request is waiting for its reply
        try:
            ready = self._reply()
        except EOFError:
            self.close()
            raise
        if ready[0] != "ready":
            self.close()
            raise WavesyncError(f"eSpeak NG helper process did not start ({ready!r})")
        self.sample_rate = int(ready[1])

    def _reply(self) -> tuple:
        return _receive(self.proc.stdout)

    def ask(self, request: tuple) -> Any:
        return self.ask_begin(request)()

    def ask_begin(self, request: tuple) -> Callable[[], Any]:
        """Send ``request`` and return the function that waits for its reply (and returns
        it, or raises its error). Until that function is called, the helper serves no
        other request: call it exactly once (in a ``finally``). Another request from the
        same thread before that raises ``RuntimeError`` (it would wait for itself)."""
        if self.owner == threading.get_ident():
            raise RuntimeError("a synthesis begun in this thread is not finished")
        self.lock.acquire()
        self.owner = threading.get_ident()
        try:
            _send(self.proc.stdin, request)
        except BaseException:
            self.owner = None
            self.lock.release()
            raise
        done = False

        def finish() -> Any:
            nonlocal done
            if done:
                raise RuntimeError("the reply of this request was already read")
            done = True
            try:
                reply = self._reply()
            finally:
                self.owner = None
                self.lock.release()
            if reply[0] == "ok":
                return reply[1]
            _raise(reply)

        return finish

    def close(self) -> None:
        if self.proc.poll() is None:
            if self.proc.stdin:
                self.proc.stdin.close()
            try:
                self.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        if self.proc.stdout:
            self.proc.stdout.close()


_ZYGOTE: _Zygote | None = None
_ZYGOTE_FAILED = False
_ZYGOTE_LOCK = threading.Lock()


def _zygote() -> _Zygote | None:
    """This process's helper, started on first use; None where it cannot run."""
    global _ZYGOTE, _ZYGOTE_FAILED
    with _ZYGOTE_LOCK:
        if _ZYGOTE is not None and (_ZYGOTE.pid != os.getpid() or _ZYGOTE.proc.poll() is not None):
            _ZYGOTE = None         # a forked worker, or a helper that died: start another
        if _ZYGOTE is None and not _ZYGOTE_FAILED:
            if not hasattr(os, "fork"):
                _ZYGOTE_FAILED = True
            else:
                try:
                    _ZYGOTE = _Zygote()
                except (OSError, EOFError, WavesyncError) as exc:
                    _ZYGOTE_FAILED = True
                    log.warning("eSpeak NG helper process unavailable (%s): synthesis runs in this process, and "
                                "the same text may come out a few samples different after other speech", exc)
        return _ZYGOTE


#: Voiced helpers kept per process (the most recent voices and rates); each is a ~60 MB process.
MAX_VOICED_ZYGOTES = 2

_VOICED: dict[tuple[str, int], _Zygote | None] = {}


def _voiced_zygote(voice: str, rate_wpm: int) -> _Zygote | None:
    """A helper whose engine has ``voice`` and ``rate_wpm`` set before it forks, started on
    first use; None where it cannot run (no ``fork``, or the voice does not load: the
    plain helper then reports why).

    Setting a voice loads its files (~15 ms); done once in the helper, every fork
    starts with it set, in the same state the plain helper's fork reaches after
    setting it (``tests/test_speech.py`` compares the two, sample for sample).
    """
    key = (voice, int(rate_wpm))
    with _ZYGOTE_LOCK:
        for k, z in list(_VOICED.items()):
            if z is not None and (z.pid != os.getpid() or z.proc.poll() is not None):
                del _VOICED[k]     # a forked worker's copy, or a helper that died: start another
        if key in _VOICED:
            return _VOICED[key]
        if _ZYGOTE_FAILED or not hasattr(os, "fork"):
            return None
        while len(_VOICED) >= MAX_VOICED_ZYGOTES:
            old = _VOICED.pop(next(iter(_VOICED)))
            if old is not None:
                old.close()
        try:
            _VOICED[key] = _Zygote(voice, int(rate_wpm))
        except (OSError, EOFError, WavesyncError) as exc:
            log.debug("no voiced eSpeak NG helper for %r at %d words/min (%s)", voice, rate_wpm, exc)
            _VOICED[key] = None
        return _VOICED[key]


@atexit.register
def _close_zygote() -> None:
    if _ZYGOTE is not None and _ZYGOTE.pid == os.getpid():
        _ZYGOTE.close()
    for z in _VOICED.values():
        if z is not None and z.pid == os.getpid():
            z.close()


def sample_rate() -> int:
    """The output sample rate of eSpeak NG [Hz]."""
    z = _zygote()
    return z.sample_rate if z is not None else engine().sample_rate


def synthesize_pieces_begin(voice: str, rate_wpm: int, pieces: Sequence[str]) -> Callable[[], list[Piece]]:
    """Start :func:`synthesize_pieces` and return the function that finishes it: the
    helper process speaks while the caller does other work. Call the returned function
    exactly once (it blocks until the speech is ready); until then the helper serves no
    other request. Without the helper, the speech is made here, before this returns."""
    z = _voiced_zygote(voice, int(rate_wpm)) or _zygote()
    if z is not None:
        return z.ask_begin(("synth", voice, int(rate_wpm), list(pieces)))
    eng = engine()
    with eng.lock:
        eng.set_voice(voice, int(rate_wpm))
        spoken = [eng.synth(piece) for piece in pieces]
    return lambda: spoken


def synthesize_pieces(voice: str, rate_wpm: int, pieces: Sequence[str]) -> list[Piece]:
    """Speak each of ``pieces`` with ``voice`` at ``rate_wpm``, from eSpeak NG's fresh state.

    Returns one ``(audio int16 (n,), events)`` per piece (see :meth:`Engine.synth`),
    spoken one after the other as in one session, but every call starts from the
    engine's state right after initialization (and the voice's setting: in a helper
    that set it once, :func:`_voiced_zygote`), so the result depends on the
    arguments alone.

    Raises:
        InputError: unknown voice.
        WavesyncError: the engine failed.
    """
    return synthesize_pieces_begin(voice, rate_wpm, pieces)()
