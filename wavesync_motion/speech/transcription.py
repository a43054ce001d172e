"""Word timings by a locally installed Whisper (extra ``[whisper]``); nothing is downloaded.

The Whisper packages are heavy and optional, so they are imported inside
:func:`transcribe`.
"""
from __future__ import annotations

import os
from pathlib import Path

from .._errors import WavesyncError
from .energy import energy_stress
from .timings import STRESS_ENERGY, Timings, timings_from_obj
from .wav import read_wav

__all__ = ["transcribe"]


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
        from faster_whisper import WhisperModel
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
            import whisper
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
    timings = timings_from_obj(obj, audio_path)
    audio, sr = read_wav(audio_path)
    return Timings(energy_stress(timings.words, audio, sr), STRESS_ENERGY, sr)
