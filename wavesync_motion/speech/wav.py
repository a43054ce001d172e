"""16-bit PCM WAV files: mono int16 audio of shape (n_samples,)."""
from __future__ import annotations

import io
import os
import wave

import numpy as np

from .._errors import InputError
from .._io import write_bytes_atomic

__all__ = ["read_wav", "write_wav"]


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
