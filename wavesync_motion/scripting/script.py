"""The semantic script: prosodic segments with per-word importance, emphasis, gesture and emotion.

The on-disk format is the paper authors' scene-file format::

    {"sequence": [{"text": "Hello everyone,",
                   "emphasized_word": "Hello",            # a word, a phrase of consecutive words, or null
                   "word_importance": {"hello": 1.0, "everyone": 0.4},   # alpha in [0, 1]
                   "body_language": {"action": "hello"},  # gesture label, or null for no gesture
                   "emotion": "friendly"}]}

Conventions (see ``docs/speech.md``):

* Words are tokenized by :func:`tokenize`: runs of letters/digits with inner
  apostrophes or hyphens (``let's``, ``well-known``) and numbers with inner
  separators (``1,800``, ``3.5``); punctuation and symbols are not words.
* ``word_importance`` keys match words case-, punctuation- and Unicode-insensitively
  (:func:`normalize_word`). A word missing from it gets :data:`DEFAULT_WEIGHT`.
  A key given several times (duplicate JSON keys, or the list-of-pairs form
  ``[["this", 0.6], ["this", 0.2]]``) is assigned to the word's occurrences by
  position; a key given once applies to every occurrence.
* ``emphasized_word`` may be a phrase; a phrase that occurs several times in the
  segment resolves to the occurrence with the largest total weight (ties: the
  first), unless the optional ``emphasized_index`` (word index in the segment)
  says which. It is the word the gesture's stroke targets.
* Two optional keys record the semantic grounding (``docs/semantic.md``); a file
  without them reads as before and older readers ignore them:

  - ``"affiliate"``: the lexical affiliate, the word or phrase of the segment that
    retrieves the segment's gesture from the library (its label, a synonym or a
    tag), or null when no word does (a beat, or an action no word names);
  - ``"prosodic_emphasis"``: where the prosody alone put the emphasis, written only
    when the stroke was moved from there onto the affiliate.

  Each takes an optional ``affiliate_index`` / ``prosodic_index`` like
  ``emphasized_index``.
"""
from __future__ import annotations

import json
import math
import os
import re
import unicodedata
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import limits
from .._errors import InputError
from .._io import as_float, brief, read_json

__all__ = [
    "DEFAULT_EMOTION",
    "DEFAULT_WEIGHT",
    "Script",
    "Segment",
    "normalize_word",
    "tokenize",
]

#: Weight of a word that ``word_importance`` does not list. The reference scene
#: files give function words ("the", "is", "a") 0.1; an LLM that leaves a word out
#: means it is not salient, so it gets the same small weight.
DEFAULT_WEIGHT = 0.1

#: Emotion of a segment that does not name one.
DEFAULT_EMOTION = "neutral"

# A number with inner separators (1,800 / 3.5), or a word with inner apostrophes
# or hyphens (let's, don't, well-known, COVID-19).
_TOKEN_RE = re.compile(r"\d+(?:[.,]\d+)+|[^\W_]+(?:['\u2019\u2018\-][^\W_]+)*")
_EDGE_PUNCT_RE = re.compile(r"^[\W_]+|[\W_]+$")
_APOSTROPHES = str.maketrans({"\u2019": "'", "\u2018": "'", "\u02bc": "'"})


def tokenize(text: str) -> list[tuple[str, int, int]]:
    """Split ``text`` into words.

    Returns:
        ``[(word, start, end), ...]`` where ``text[start:end] == word`` (character
        offsets, end exclusive). Punctuation, symbols and emoji are not words.
    """
    return [(m.group(0), m.start(), m.end()) for m in _TOKEN_RE.finditer(text)]


def normalize_word(word: str) -> str:
    """Matching key of a word: NFKC, case-folded, curly apostrophes made straight,
    leading/trailing punctuation removed (``"Everyone,"`` -> ``"everyone"``)."""
    w = unicodedata.normalize("NFKC", word).translate(_APOSTROPHES).casefold()
    return _EDGE_PUNCT_RE.sub("", w)


def _key(word: str) -> str:
    """Looser key for word_importance lookups: apostrophes ignored ("lets" == "let's")."""
    return normalize_word(word).replace("'", "")


@dataclass(frozen=True)
class Segment:
    """One prosodic segment: at most one gesture.

    Attributes:
        text: the segment's text as spoken (punctuation kept).
        words: its words, ``tokenize(text)``, punctuation stripped, case kept.
        weights: importance alpha in [0, 1] of each word, by position; same length as ``words``.
        emphasis: inclusive word-index span ``(first, last)`` of the emphasized word or
            phrase within the segment, or ``None``.
        action: gesture label, or ``None`` for speech without a gesture.
        emotion: emotion name (free text; :mod:`style` maps known names to motion style).
        affiliate: inclusive word-index span of the lexical affiliate (the words that
            retrieve ``action`` from the gesture library), or ``None`` (no gesture, a
            beat, or no word of the segment names the action).
        prosodic_emphasis: inclusive word-index span where the prosody alone put the
            emphasis, when the stroke (``emphasis``) was moved from there onto the
            affiliate; ``None`` when it was not moved.
    """

    text: str
    words: tuple[str, ...]
    weights: tuple[float, ...]
    emphasis: tuple[int, int] | None = None
    action: str | None = None
    emotion: str = DEFAULT_EMOTION
    affiliate: tuple[int, int] | None = None
    prosodic_emphasis: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        source = f"segment {self.text!r}"
        if len(self.words) == 0:
            raise InputError(source, "words", "no words")
        if len(self.weights) != len(self.words):
            raise InputError(source, "weights", f"expected {len(self.words)} weights (one per word), "
                                                f"got {len(self.weights)}")
        for i, w in enumerate(self.weights):
            if not (0.0 <= w <= 1.0):
                raise InputError(source, f"weights[{i}]", f"weight {w} is outside [0, 1]")
        for name in ("emphasis", "affiliate", "prosodic_emphasis"):
            span = getattr(self, name)
            if span is None:
                continue
            a, b = span
            if not (0 <= a <= b < len(self.words)):
                raise InputError(source, name, f"word span {span} is outside 0..{len(self.words) - 1}")

    @property
    def emphasized_word(self) -> str | None:
        """The emphasized word or phrase as written in ``words`` (space-joined), or None."""
        if self.emphasis is None:
            return None
        a, b = self.emphasis
        return " ".join(self.words[a:b + 1])

    @property
    def affiliate_word(self) -> str | None:
        """The lexical affiliate as written in ``words`` (space-joined), or None."""
        return None if self.affiliate is None else " ".join(self.words[self.affiliate[0]:self.affiliate[1] + 1])

    @property
    def prosodic_word(self) -> str | None:
        """Where the prosody put the emphasis before the stroke moved (space-joined), or None."""
        if self.prosodic_emphasis is None:
            return None
        a, b = self.prosodic_emphasis
        return " ".join(self.words[a:b + 1])

    @classmethod
    def from_json(cls, obj: Any, source: str = "<script>", where: str = "sequence[0]") -> Segment:
        """Validate one scene-file entry; errors name ``source`` and ``where.field``."""
        if not isinstance(obj, Mapping):
            raise InputError(source, where, f"expected an object, got {type(obj).__name__}")
        text = obj.get("text")
        if not isinstance(text, str):
            raise InputError(source, f"{where}.text", f"expected a string, got {type(text).__name__}")
        tokens = tokenize(text)
        if not tokens:
            raise InputError(source, f"{where}.text", f"no words in {text!r}")
        words = tuple(t[0] for t in tokens)
        weights = _weights_from_json(obj.get("word_importance"), words, source, f"{where}.word_importance")
        emphasis = _emphasis_from_json(obj, words, weights, source, where)
        affiliate = _emphasis_from_json(obj, words, weights, source, where, "affiliate", "affiliate_index")
        prosodic = _emphasis_from_json(obj, words, weights, source, where, "prosodic_emphasis", "prosodic_index")
        action = _action_from_json(obj.get("body_language"), source, f"{where}.body_language")
        emotion = obj.get("emotion", DEFAULT_EMOTION)
        if emotion is None:
            emotion = DEFAULT_EMOTION
        if not isinstance(emotion, str) or not emotion.strip():
            raise InputError(source, f"{where}.emotion", f"expected a non-empty string, got {brief(emotion)}")
        return cls(text=text, words=words, weights=weights, emphasis=emphasis, action=action,
                   emotion=emotion.strip(), affiliate=affiliate, prosodic_emphasis=prosodic)

    def to_json(self) -> dict:
        """This segment as a scene-file entry (``word_importance`` keys are lower-case words)."""
        keys = [normalize_word(w) for w in self.words]
        by_key: dict[str, set[float]] = {}
        for k, a in zip(keys, self.weights):
            by_key.setdefault(k, set()).add(a)
        if all(len(v) == 1 for v in by_key.values()):
            importance: Any = {k: a for k, a in zip(keys, self.weights)}
        else:  # a repeated word with different weights: the positional list-of-pairs form
            importance = [[k, a] for k, a in zip(keys, self.weights)]
        out: dict[str, Any] = {
            "text": self.text,
            "emphasized_word": self.emphasized_word,
            "word_importance": importance,
            "body_language": {"action": self.action},
            "emotion": self.emotion,
        }
        if self.emphasis is not None:
            phrase = [normalize_word(w) for w in self.words[self.emphasis[0]:self.emphasis[1] + 1]]
            if len(_find_phrase(keys, phrase)) > 1:
                out["emphasized_index"] = self.emphasis[0]
        for name, index_name, span in (("affiliate", "affiliate_index", self.affiliate),
                                       ("prosodic_emphasis", "prosodic_index", self.prosodic_emphasis)):
            if span is None:   # written only when known: files stay as they were otherwise
                continue
            out[name] = " ".join(self.words[span[0]:span[1] + 1])
            phrase = [normalize_word(w) for w in self.words[span[0]:span[1] + 1]]
            if len(_find_phrase(keys, phrase)) > 1:
                out[index_name] = span[0]
        return out


@dataclass(frozen=True)
class Script:
    """A dialogue: its prosodic segments in speaking order.

    Attributes:
        segments: the segments (at least one).
        extras: other top-level keys of the scene file (e.g. ``scenario``), kept for
            the round trip, as ``(key, value)`` pairs.
    """

    segments: tuple[Segment, ...]
    extras: tuple[tuple[str, Any], ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        if not self.segments:
            raise InputError("script", "segments", "a script needs at least one segment")

    # ---- flattened views (word index = position in ``words``) ----
    @property
    def words(self) -> tuple[str, ...]:
        """All words of all segments, in order; shape (n_words,)."""
        return tuple(w for s in self.segments for w in s.words)

    @property
    def weights(self) -> tuple[float, ...]:
        """Alpha of every word of :attr:`words`; shape (n_words,)."""
        return tuple(a for s in self.segments for a in s.weights)

    @property
    def segment_of_word(self) -> tuple[int, ...]:
        """For every word of :attr:`words`, the index of its segment; shape (n_words,)."""
        return tuple(j for j, s in enumerate(self.segments) for _ in s.words)

    @property
    def segment_starts(self) -> tuple[int, ...]:
        """Index in :attr:`words` of each segment's first word; shape (n_segments,)."""
        out, k = [], 0
        for s in self.segments:
            out.append(k)
            k += len(s.words)
        return tuple(out)

    @property
    def emphasis_spans(self) -> tuple[tuple[int, int] | None, ...]:
        """Each segment's emphasis span in global word indices (inclusive), or None."""
        return tuple(None if s.emphasis is None else (k + s.emphasis[0], k + s.emphasis[1])
                     for s, k in zip(self.segments, self.segment_starts))

    @property
    def text(self) -> str:
        """The whole text to speak: segment texts joined by single spaces."""
        return " ".join(s.text.strip() for s in self.segments)

    # ---- I/O ----
    @classmethod
    def from_json(cls, obj_or_path: Any, source: str | None = None) -> Script:
        """Load and validate a script.

        Args:
            obj_or_path: a path (``str`` or path-like) to a scene file, or the parsed object.
            source: name used in error messages (defaults to the path or ``"<script>"``).

        Raises:
            InputError: unreadable or invalid file, naming the field, e.g.
                ``sequence[2].word_importance["foo"]``.
        """
        if isinstance(obj_or_path, (str, os.PathLike)):
            path = Path(obj_or_path)
            source = source or str(path)
            obj = read_json(path, source, object_pairs_hook=_PairsDict, max_bytes="script")
        else:
            obj = obj_or_path
            source = source or "<script>"
        if not isinstance(obj, Mapping):
            raise InputError(source, "", f"expected an object with a 'sequence', got {type(obj).__name__}")
        seq = obj.get("sequence")
        if not isinstance(seq, list):
            raise InputError(source, "sequence", f"expected a list of segments, got {type(seq).__name__}")
        if not seq:
            raise InputError(source, "sequence", "empty script: no segments")
        limits.check("WORDS", len(seq), source, "sequence", f"{len(seq):,} segments")
        segments = tuple(Segment.from_json(e, source, f"sequence[{i}]") for i, e in enumerate(seq))
        n_words = sum(len(s.words) for s in segments)
        limits.check("WORDS", n_words, source, "sequence", f"{n_words:,} words")
        extras = tuple((k, v) for k, v in obj.items() if k != "sequence")
        return cls(segments=segments, extras=extras)

    def to_json(self) -> dict:
        """The script as a scene-file object (``Script.from_json(s.to_json()) == s``)."""
        out: dict[str, Any] = dict(self.extras)
        out["sequence"] = [s.to_json() for s in self.segments]
        return out


class _PairsDict(dict):
    """A JSON object that remembers every (key, value) pair, duplicates included."""

    def __init__(self, pairs: Sequence[tuple[str, Any]]):
        super().__init__(pairs)
        self.pairs = list(pairs)


def _weights_from_json(wi: Any, words: tuple[str, ...], source: str, where: str) -> tuple[float, ...]:
    if wi is None:
        return tuple(DEFAULT_WEIGHT for _ in words)
    if isinstance(wi, Mapping):
        pairs = list(getattr(wi, "pairs", None) or wi.items())
    elif isinstance(wi, list):  # positional list-of-pairs form
        pairs = []
        for i, p in enumerate(wi):
            if not (isinstance(p, (list, tuple)) and len(p) == 2):
                raise InputError(source, f"{where}[{i}]", f"expected a [word, weight] pair, got {brief(p)}")
            pairs.append((p[0], p[1]))
    else:
        raise InputError(source, where, f"expected an object word -> weight, got {type(wi).__name__}")
    keys = [_key(w) for w in words]
    given: dict[str, list[float]] = {}
    for word, alpha in pairs:
        field_name = f"{where}[{json.dumps(word, ensure_ascii=False)}]"
        if not isinstance(word, str):
            raise InputError(source, field_name, f"expected a word string as key, got {type(word).__name__}")
        value = as_float(alpha)
        if value is None:
            raise InputError(source, field_name, f"expected a number in [0, 1], got {brief(alpha)}")
        if not math.isfinite(value) or not 0.0 <= value <= 1.0:
            raise InputError(source, field_name, f"the weight is outside [0, 1], got {brief(alpha)}")
        k = _key(word)
        if k not in keys:
            raise InputError(source, field_name, f"{word!r} is not a word of the text {' '.join(words)!r}")
        given.setdefault(k, []).append(value)
    for k, values in given.items():
        n_occ = keys.count(k)
        if len(values) > n_occ:
            raise InputError(source, f"{where}[{json.dumps(k, ensure_ascii=False)}]",
                             f"given {len(values)} times but the text has it {n_occ} time(s)")
    seen: dict[str, int] = {}
    out = []
    for k in keys:
        occurrences = given.get(k)
        if not occurrences:
            out.append(DEFAULT_WEIGHT)
            continue
        i = seen.get(k, 0)
        seen[k] = i + 1
        out.append(occurrences[min(i, len(occurrences) - 1)])
    return tuple(out)


def _find_phrase(keys: Sequence[str], phrase: Sequence[str]) -> list[int]:
    """Start indices where ``phrase`` occurs as consecutive items of ``keys``."""
    n = len(phrase)
    return [i for i in range(len(keys) - n + 1) if list(keys[i:i + n]) == list(phrase)]


def _emphasis_from_json(obj: Mapping, words: tuple[str, ...], weights: tuple[float, ...],
                        source: str, where: str, name: str = "emphasized_word",
                        index_name: str = "emphasized_index") -> tuple[int, int] | None:
    """Word span of the phrase under key ``name`` (``emphasized_word``, ``affiliate``, ...)."""
    ew = obj.get(name)
    if ew is None or (isinstance(ew, str) and not ew.strip()):
        return None
    if not isinstance(ew, str):
        raise InputError(source, f"{where}.{name}", f"expected a string or null, got {type(ew).__name__}")
    phrase = [_key(t[0]) for t in tokenize(ew)]
    if not phrase:
        raise InputError(source, f"{where}.{name}", f"no word in {ew!r}")
    keys = [_key(w) for w in words]
    starts = _find_phrase(keys, phrase)
    if not starts:
        raise InputError(source, f"{where}.{name}", f"{ew!r} is not in the text {' '.join(words)!r}")
    n = len(phrase)
    idx = obj.get(index_name)
    if idx is not None:
        if isinstance(idx, bool) or not isinstance(idx, int) or idx not in starts:
            raise InputError(source, f"{where}.{index_name}",
                             f"expected one of {starts} (where {ew!r} starts), got {brief(idx)}")
        return (idx, idx + n - 1)
    best = max(starts, key=lambda s: (sum(weights[s:s + n]), -s))
    return (best, best + n - 1)


def _action_from_json(bl: Any, source: str, where: str) -> str | None:
    if bl is None:
        return None
    if not isinstance(bl, Mapping):
        raise InputError(source, where, f"expected an object with 'action', got {type(bl).__name__}")
    action = bl.get("action")
    if action is None:
        return None
    if not isinstance(action, str):
        raise InputError(source, f"{where}.action", f"expected a gesture label or null, got {type(action).__name__}")
    action = action.strip()
    return action or None
