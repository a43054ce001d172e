"""The gesture vocabulary: which words retrieve which gesture label, and which labels are beats.

:data:`DEFAULT_VOCABULARY` and :data:`DEFAULT_TYPES` are the shipped G1 library's
(for scripting without a library); :func:`vocabulary_index` turns a label -> words
mapping into a phrase index (:class:`Vocabulary`, light stemming of single words),
:class:`LabelTypes` says which labels are beats, and :func:`gesture_hits` finds, per
word of a segment, the vocabulary entry covering it (in its depictive sense,
:func:`~wavesync_motion.scripting.senses.depicts`).
"""
from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping, Sequence

from .._errors import InputError
from .script import normalize_word, tokenize
from .senses import depicts

__all__ = ["DEFAULT_TYPES", "DEFAULT_VOCABULARY", "FALLBACK_LABEL", "GESTURE_TYPES", "LabelTypes", "Vocabulary",
           "gesture_hits", "vocabulary_index"]

#: Gesture used when no word of a salient segment retrieves a label.
FALLBACK_LABEL = "beat"

#: label -> words and phrases that retrieve it (synonyms + tags): the shipped G1
#: library's :meth:`~wavesync_motion.gestures.store.GestureLibrary.vocabulary` (a test keeps
#: them equal), for scripting without a library. Pass a library's own otherwise.
DEFAULT_VOCABULARY: Mapping[str, tuple[str, ...]] = {
    "attention": ("attention", "listen", "notice", "alert", "warning", "warn", "careful", "caution", "note",
        "heads up", "focus", "watch out", "look out", "raise"),
    "beat": ("beat", "so", "and", "also", "then", "now", "indeed", "really", "very", "actually", "absolutely",
        "definitely", "certainly", "just", "key", "point is", "baton", "emphasis", "rhythm"),
    "big": ("big", "huge", "enormous", "large", "significant", "giant", "gigantic", "massive", "immense",
        "great", "major", "tremendous", "vast", "consequences", "much", "size", "magnitude", "emphasis"),
    "bypass": ("bypass", "overlooked", "overlook", "skip", "skipped", "avoid", "around", "ignore", "ignored",
        "miss", "missed", "neglect", "neglected", "sidestep", "circumvent", "detour", "past", "path"),
    "everyone": ("everyone", "everybody", "all", "all of you", "you all", "audience", "people", "guys", "folks",
        "ladies and gentlemen", "friends", "colleagues", "group", "inclusive"),
    "hello": ("hello", "hi", "hey", "hiya", "howdy", "greetings", "greet", "good morning", "good afternoon",
        "good evening", "bye", "goodbye", "farewell", "wave", "greeting", "emblem", "social"),
    "me": ("me", "myself", "my", "mine", "i", "personally", "self", "speaker"),
    "no": ("no", "not", "never", "must not", "mustn't", "don't", "do not", "cannot", "can't", "nope",
        "forbidden", "prohibited", "refuse", "deny", "wrong", "none", "nor", "neither", "negation", "refusal",
        "prohibition", "warning"),
    "our": ("our", "ours", "we", "us", "ourselves", "together", "team", "community", "collective", "self",
        "inclusive", "group", "possession"),
    "point": ("point", "this", "issue", "here", "look", "see", "specifically", "exactly", "particular",
        "problem", "item", "thing", "reference"),
    "present": ("present", "offer", "show", "give", "introduce", "provide", "propose", "suggest", "share",
        "here is", "research", "space", "presenting", "demonstrate", "conduit"),
    "safety_line": ("safety line", "line", "boundary", "border", "limit", "edge", "threshold", "barrier",
        "step over", "cross", "perimeter", "level", "flat", "horizon", "horizontal", "warning"),
    "small": ("small", "little", "tiny", "minor", "slight", "minute", "few", "bit", "narrow", "minimal", "less",
        "smaller", "miniature", "modest", "size", "quantity"),
    "stop": ("stop", "halt", "enough", "stay", "freeze", "stand back", "step back", "back off", "no further",
        "danger", "dangerous", "quit", "prohibition", "warning"),
    "tall": ("tall", "high", "higher", "height", "reach", "up", "above", "top", "tower", "towering", "rise",
        "grow", "sky", "elevated", "lofty", "taller", "size", "vertical"),
    "that": ("that", "those", "there", "over there", "yonder", "them", "they", "the other", "elsewhere",
        "beyond", "outside", "point", "reference", "distal"),
    "think": ("think", "thinking", "consider", "wonder", "ponder", "hmm", "idea", "imagine", "suppose", "maybe",
        "perhaps", "guess", "believe", "let's see", "remember", "reflect", "figure out", "reflection",
        "uncertainty", "pondering"),
    "wait": ("wait", "moment", "a moment", "one moment", "hold on", "hang on", "pause", "patience", "patient",
        "second", "just a second", "slow", "slowly", "easy", "hold", "time"),
    "welcome": ("welcome", "welcomes", "welcomed", "invite", "invited", "invitation", "join", "come in",
        "please", "glad", "pleased", "delighted", "embrace", "open", "greeting", "hospitality"),
    "wide": ("wide", "broad", "width", "across", "spread", "expansive", "extensive", "everywhere", "whole",
        "entire", "bodies", "extremely", "panorama", "size", "horizontal", "extent"),
    "you": ("you", "your", "yours", "yourself", "yourselves", "listener", "addressee"),
}

#: The gesture types of the library (:class:`~wavesync_motion.gestures.sidecar.Sidecar`).
GESTURE_TYPES = ("beat", "deictic", "iconic", "metaphoric")

#: label -> gesture type of :data:`DEFAULT_VOCABULARY`'s labels. A label that a
#: ``types`` mapping does not name is depictive (not a beat), except
#: :data:`FALLBACK_LABEL`.
DEFAULT_TYPES: Mapping[str, str] = {
    "attention": "metaphoric", "beat": "beat", "big": "iconic", "bypass": "iconic", "everyone": "deictic",
    "hello": "metaphoric", "me": "deictic", "no": "metaphoric", "our": "deictic", "point": "deictic",
    "present": "metaphoric", "safety_line": "iconic", "small": "iconic", "stop": "metaphoric", "tall": "iconic",
    "that": "deictic", "think": "metaphoric", "wait": "metaphoric", "welcome": "metaphoric", "wide": "iconic",
    "you": "deictic",
}


class Vocabulary:
    """Phrase index of a label -> words mapping, with light stemming of single words."""

    def __init__(self, vocabulary: Mapping[str, Iterable[str]]):
        self.index: dict[tuple[str, ...], str] = {}
        #: single-word label names -> label ("you" -> "you", "safety_line" has none)
        self.label_names: dict[str, str] = {}
        self.max_len = 1
        for label, words in vocabulary.items():
            if not isinstance(label, str) or not label.strip():
                raise InputError("vocabulary", repr(label), "a gesture label must be a non-empty string")
            if " " not in label.replace("_", " "):
                self.label_names[normalize_word(label)] = label
            entries = [label.replace("_", " ")] + ([words] if isinstance(words, str) else list(words))
            for entry in entries:
                phrase = tuple(normalize_word(t[0]) for t in tokenize(str(entry)))
                if not phrase:
                    continue
                # a label's own name wins over another label's synonym
                if phrase not in self.index or phrase == tuple(label.replace("_", " ").split()):
                    self.index[phrase] = label
                self.max_len = max(self.max_len, len(phrase))

    @staticmethod
    def _stems(key: str) -> list[str]:
        out = [key]
        # no "-ly": "highly", "hugely", "carefully" are not "high", "huge", "careful"
        for suf, rep in (("ies", "y"), ("es", ""), ("s", ""), ("ed", ""), ("ed", "e"), ("ing", ""), ("ing", "e")):
            if key.endswith(suf) and len(key) - len(suf) >= 3:
                stem = key[:-len(suf)] + rep
                out.append(stem)
                if len(stem) >= 4 and stem[-1] == stem[-2]:  # stopped -> stopp -> stop
                    out.append(stem[:-1])
        return out

    def match(self, keys: Sequence[str], i: int) -> tuple[str, int] | None:
        """(label, n_words) of the longest entry starting at word i, or None."""
        for n in range(min(self.max_len, len(keys) - i), 1, -1):
            label = self.index.get(tuple(keys[i:i + n]))
            if label is not None:
                return label, n
        for stem in self._stems(keys[i]):
            label = self.index.get((stem,))
            if label is not None:
                return label, 1
        return None


@functools.lru_cache(maxsize=8)
def _vocab_cached(items: tuple) -> Vocabulary:
    return Vocabulary(dict(items))


def vocabulary_index(vocabulary: Mapping[str, Iterable[str]] | None) -> Vocabulary:
    """The :class:`Vocabulary` of a label -> words mapping (default :data:`DEFAULT_VOCABULARY`),
    memoized for the last few hashable mappings.

    Raises:
        InputError: ``vocabulary`` is not a mapping, or a label is not a non-empty string.
    """
    vocabulary = DEFAULT_VOCABULARY if vocabulary is None else vocabulary
    if not isinstance(vocabulary, Mapping):
        raise InputError("vocabulary", "", f"expected a mapping label -> words, got {type(vocabulary).__name__}")
    items = tuple((label, tuple([words] if isinstance(words, str) else words)) for label, words in vocabulary.items())
    try:
        return _vocab_cached(items)
    except TypeError:  # unhashable entries
        return Vocabulary(vocabulary)


class LabelTypes:
    """Which labels are beats (from a label -> gesture type mapping)."""

    def __init__(self, types: Mapping[str, str] | None):
        self.types = dict(DEFAULT_TYPES if types is None else types)

    def is_beat(self, label: str) -> bool:
        """Whether ``label`` is a beat (:data:`FALLBACK_LABEL`, or typed ``beat``)."""
        return label == FALLBACK_LABEL or self.types.get(label) == "beat"


def gesture_hits(keys: Sequence[str], vocab: Vocabulary, context: Iterable[str] | None = None,
                 senses: bool = True) -> list[tuple[str, int, int] | None]:
    """Per word: (label, phrase_start, phrase_end inclusive) of the vocabulary entry covering it.

    With ``senses`` an entry used outside its depictive sense (:func:`~.senses.depicts`) is no hit.
    """
    out: list[tuple[str, int, int] | None] = [None] * len(keys)
    ctx = None if context is None else frozenset(context)
    i = 0
    while i < len(keys):
        m = vocab.match(keys, i)
        if m is None:
            i += 1
            continue
        label, n = m
        if not senses or depicts(keys, i, n, ctx):
            for k in range(i, i + n):
                out[k] = (label, i, i + n - 1)
        i += n
    return out
