"""Emotion cues: a segment's emotion from its cue words and punctuation (the offline scripter).

The emotion with most cue words (:data:`EMOTION_CUES`) wins, ties by the table's
order; an ellipsis counts as one "thinking" cue. The scripter inherits an emotion
within a sentence and falls back to the script's default.
"""
from __future__ import annotations

from collections.abc import Mapping

from .script import normalize_word

__all__ = ["EMOTION_CUES", "cue_emotion"]

#: emotion -> cue words/phrases; the emotion with most cues wins, ties by this order.
EMOTION_CUES: Mapping[str, tuple[str, ...]] = {
    "serious": ("attention", "warning", "careful", "danger", "dangerous", "must", "never", "caution", "risk",
                "consequences", "forbidden", "serious", "seriously"),
    "thinking": ("wait", "hmm", "um", "let's see", "let me think", "think", "maybe", "perhaps", "wonder",
                 "moment"),
    "surprised": ("wow", "enormous", "incredible", "amazing", "huge", "unbelievable", "extremely", "giant"),
    "sad": ("sorry", "sad", "unfortunately", "sadly", "regret"),
    "angry": ("angry", "furious", "unacceptable", "outrageous"),
    "happy": ("welcome", "great", "glad", "happy", "wonderful", "love", "delighted", "excellent",
              "congratulations", "fantastic"),
    "friendly": ("hello", "hi", "hey", "everyone", "thanks", "thank", "please", "friends"),
    "confident": ("sure", "definitely", "certainly", "clearly", "proud"),
}
_CUE_KEYS: Mapping[str, tuple[str, ...]] = {
    emotion: tuple(f" {normalize_word(cue)} " for cue in cues) for emotion, cues in EMOTION_CUES.items()}
""":data:`EMOTION_CUES` as the ``" key "`` strings :func:`cue_emotion` counts (normalized once)."""


def cue_emotion(keys: list[str], text: str) -> str | None:
    """The emotion of a segment's normalized words ``keys`` and its ``text``, or None without a cue."""
    counts = {}
    joined = " " + " ".join(keys) + " "
    for emotion in EMOTION_CUES:
        c = sum(joined.count(cue) for cue in _CUE_KEYS[emotion])
        if c:
            counts[emotion] = c
    if "..." in text or "\u2026" in text:
        counts["thinking"] = counts.get("thinking", 0) + 1
    if not counts:
        return None
    order = list(EMOTION_CUES)
    return max(counts, key=lambda e: (counts[e], -order.index(e)))
