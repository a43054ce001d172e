"""Word importance: the offline scripter's score of each word of a segment.

Lexical rarity from ``wordfreq`` (Zipf scale), function words capped, plus rule
boosts for negation, intensifiers, superlatives, deixis, numbers, exclamations,
capitals, gesture words and greetings, and the phrase-final (nuclear-stress)
position. :func:`word_scores` returns the scores before the scripter scales them so a
segment's best word is 1 (the weights alpha of Eq. 3).
"""
from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping, Sequence

from .script import normalize_word
from .senses import GREETING_CUES
from .vocabulary import LabelTypes, gesture_hits, vocabulary_index
from .word_classes import INTENSIFIERS, NEGATIONS, NUMBER_WORDS, is_function_word

__all__ = ["word_scores"]

# (a score is later scaled so a segment's best word is 1)
#: Zipf frequencies (log10 per billion words) mapped to rarity 0 and 1: "the" is 7.7,
#: a rare content word ~2.5. rarity = (ZIPF_COMMON - zipf) / (ZIPF_COMMON - ZIPF_RARE), clipped.
ZIPF_COMMON = 7.5
ZIPF_RARE = 2.5
#: Function words (closed class) never score more than this before rule boosts.
FUNCTION_WORD_CAP = 0.2
NEGATION_BOOST = 0.5
#: Added to the word after an intensifier ("very HIGH").
INTENSIFIER_NEXT_BOOST = 0.25
SUPERLATIVE_BOOST = 0.3
DEIXIS_BOOST = 0.2
NUMBER_BOOST = 0.45
#: Added to the first content word of an exclamation ("Attention!", "Stop it!").
EXCLAMATION_BOOST = 0.15
#: An ALL-CAPS word (shouted) / a capitalized word inside a sentence (a name).
ALL_CAPS_BOOST = 0.4
PROPER_NOUN_BOOST = 0.1
#: A word that retrieves a gesture label (not the fallback).
GESTURE_WORD_BOOST = 0.3
#: Added to a greeting word that retrieves a gesture ("Hi everyone": the greeting
#: carries the accent and the wave).
GREETING_BOOST = 0.2
#: The last content word of a segment carries the nuclear accent in English.
FINAL_POSITION_BOOST = 0.15

_DEMONSTRATIVES = {"this", "that", "these", "those"}
_DEIXIS = set("here there this that these those now today tomorrow yesterday our ours my mine your yours".split())
_SUPERLATIVES = {"best", "worst", "most", "least", "last", "first", "greatest", "biggest"}
_NOT_SUPERLATIVE = set("interest honest forest request test rest guest west nest chest suggest protest "
                       "contest harvest modest invest digest arrest manifest latest est".split())
_INTERJECTIONS = set("oh wow hey ah hmm um uh ouch oops yes yeah okay ok".split())


@functools.lru_cache(maxsize=65536)
def _zipf(key: str) -> float:
    from wordfreq import zipf_frequency  # imported here: loading its tables takes ~0.2 s once

    return zipf_frequency(key, "en")


def _rarity(key: str) -> float:
    return min(1.0, max(0.0, (ZIPF_COMMON - _zipf(key)) / (ZIPF_COMMON - ZIPF_RARE)))


def word_scores(words: Sequence[str], sentence_initial: Sequence[bool] | None = None,
                exclamation: bool = False, vocabulary: Mapping[str, Iterable[str]] | None = None,
                types: Mapping[str, str] | None = None, context: Iterable[str] | None = None
                ) -> tuple[list[float], list[float]]:
    """Importance scores of one segment's words (before scaling to alpha).

    Args:
        words: the segment's words, shape (n,).
        sentence_initial: whether each word starts a sentence (for the capitals rule).
        exclamation: the segment ends with "!".
        vocabulary: label -> words; default :data:`~.vocabulary.DEFAULT_VOCABULARY`.
        types: label -> gesture type (:data:`~.vocabulary.GESTURE_TYPES`); default
            :data:`~.vocabulary.DEFAULT_TYPES`.
        context: words and bigrams of the sentence, for the word senses (:func:`~.senses.depicts`).

    Returns:
        ``(scores, lexical)``: full scores and the scores without the phrase-final
        boost, both shape (n,), >= 0.
    """
    vocab = vocabulary_index(vocabulary)
    keys = [normalize_word(w) for w in words]
    n = len(words)
    initial = list(sentence_initial) if sentence_initial is not None else [i == 0 for i in range(n)]
    hits = gesture_hits(keys, vocab, context)
    labels = LabelTypes(types)
    lex = []
    for i, (w, k) in enumerate(zip(words, keys)):
        func = is_function_word(k)
        s = _rarity(k)
        if func:
            s = min(s, FUNCTION_WORD_CAP)
        demonstrative_det = k in _DEMONSTRATIVES and i + 1 < n and not is_function_word(keys[i + 1])
        if k in NEGATIONS or k.endswith("n't"):
            s += NEGATION_BOOST
        if i > 0 and keys[i - 1] in INTENSIFIERS:
            s += INTENSIFIER_NEXT_BOOST
        if _is_superlative(k):
            s += SUPERLATIVE_BOOST
        if k in _DEIXIS and not demonstrative_det:
            s += DEIXIS_BOOST
        if k in NUMBER_WORDS or any(ch.isdigit() for ch in k):
            s += NUMBER_BOOST
        if len(w) >= 2 and w.isupper() and any(ch.isalpha() for ch in w):
            s += ALL_CAPS_BOOST
        elif w[:1].isupper() and not initial[i] and k != "i":
            s += PROPER_NOUN_BOOST
        hit = hits[i]
        if hit is not None and not labels.is_beat(hit[0]) and not demonstrative_det:
            s += GESTURE_WORD_BOOST
            if k in GREETING_CUES and k not in ("come", "join", "thank", "thanks"):
                s += GREETING_BOOST
        lex.append(s)
    if exclamation:
        first = next((i for i, k in enumerate(keys) if not is_function_word(k) or k in _INTERJECTIONS), None)
        if first is not None:
            lex[first] += EXCLAMATION_BOOST
    full = list(lex)
    last_content = next((i for i in range(n - 1, -1, -1) if not is_function_word(keys[i])), None)
    if last_content is not None:
        full[last_content] += FINAL_POSITION_BOOST
    return full, lex


def _is_superlative(k: str) -> bool:
    if k in _SUPERLATIVES:
        return True
    if not k.endswith("est") or len(k) < 6 or k in _NOT_SUPERLATIVE:
        return False
    stem = k[:-3]
    candidates = [stem, stem + "e", stem[:-1] if len(stem) > 2 and stem[-1] == stem[-2] else stem,
                  stem[:-1] + "y" if stem.endswith("i") else stem]
    return any(_zipf(c) >= 3.0 for c in candidates if c and c != k)
