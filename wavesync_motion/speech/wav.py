"""16-bit PCM WAV files: mono int16 audio of shape (n_samples,).

:func:`read_wav` validates what it reads (see ``docs/speech.md``): 16-bit PCM, a
sample rate within :data:`SAMPLE_RATE_RANGE_HZ`, at least one sample, and a data
chunk of whole sample frames. A data chunk shorter than its header announces (a
file cut off on a frame boundary, or streamed without knowing its length) is read
as far as it goes, with a warning.
"""
from __future__ import annotations

import io
import logging
import os
import struct
import wave
from pathlib import Path

import numpy as np

from .._errors import InputError
from .._io import write_bytes_atomic

__all__ = ["SAMPLE_RATE_RANGE_HZ", "decode_wav", "read_wav", "write_wav"]

logger = logging.getLogger(__name__)

#: Sample rates [Hz] a WAV file (or a timings file's ``sample_rate``) may have, inclusive:
#: from well below telephone speech (8 kHz) to the highest studio rate (384 kHz).
SAMPLE_RATE_RANGE_HZ = (1_000, 384_000)

# Data-chunk size written by a streaming encoder that does not know the length.
_UNKNOWN_LENGTH = 0xFFFFFFFF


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
    several channels are averaged.

    Raises:
        InputError: an unreadable or malformed file, naming it and the bad header
            field (``sample_rate``, ``bits_per_sample``, ``data``); see :func:`decode_wav`.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise InputError(str(path), "", f"cannot read WAV: {exc.strerror or exc}") from None
    return decode_wav(data, str(path))


def decode_wav(data: bytes, source: str = "<wav>") -> tuple[np.ndarray, int]:
    """:func:`read_wav` of a WAV file's bytes; ``source`` is named in error messages.

    Raises:
        InputError: not a RIFF/WAVE PCM file; not 16-bit; a sample rate outside
            :data:`SAMPLE_RATE_RANGE_HZ`; no samples; a data chunk that ends inside a
            sample frame (a truncated or corrupt file).
    """
    try:
        with wave.open(io.BytesIO(data), "rb") as wf:
            width, ch, sr, n_frames = wf.getsampwidth(), wf.getnchannels(), wf.getframerate(), wf.getnframes()
            if width != 2:
                raise InputError(source, "bits_per_sample", f"expected 16-bit PCM, got {8 * width}-bit")
            raw = wf.readframes(n_frames)
    except (EOFError, wave.Error, struct.error, RuntimeError) as exc:
        # wave raises a bare RuntimeError for a chunk that runs past the end of the file
        reason = str(exc) or "a chunk runs past the end of the file"
        raise InputError(source, "", f"cannot read WAV: {reason}") from None
    lo, hi = SAMPLE_RATE_RANGE_HZ
    if not lo <= sr <= hi:
        raise InputError(source, "sample_rate", f"invalid sample rate {sr} Hz in the WAV header "
                                                f"(expected {lo}..{hi} Hz)")
    frame_bytes = width * ch
    if len(raw) % frame_bytes:
        raise InputError(source, "data", f"truncated or corrupt: {len(raw)} bytes of audio is not a whole number "
                                         f"of {ch}-channel 16-bit frames ({frame_bytes} bytes each)")
    if not raw:
        raise InputError(source, "data", "no audio samples")
    got = len(raw) // frame_bytes
    if got < n_frames and n_frames != _UNKNOWN_LENGTH // frame_bytes:
        logger.warning("%s: the WAV header announces %d frames but the file holds %d (truncated?); using those",
                       source, n_frames, got)
    samples = np.frombuffer(raw, dtype="<i2")
    if ch > 1:
        samples = samples.reshape(-1, ch).mean(axis=1).round().astype(np.int16)
    return samples.astype(np.int16), sr
