"""Offline scripter: text -> :class:`~wavesync_motion.scripting.script.Script`, deterministic, no model.

It stands in for the paper's LLM stage with explicit rules (``docs/speech.md``,
``docs/semantic.md``). This module chooses each segment's emphasis, gesture and
weights (steps 3 and 4) and runs the steps in order; the other rules have a module
each:

1. **Segments** follow phrases (:mod:`~wavesync_motion.scripting.segmentation`):
   split at punctuation (, ; : . ! ? ... dashes), before conjunctions that open a
   clause, before a second strong gesture word of another label (moving the cut back
   over determiners, degree adverbs, auxiliaries, prepositions and subject pronouns),
   and at :data:`~.segmentation.MAX_SEGMENT_WORDS`. A segment other than the last
   never ends on a word of :data:`~.segmentation.NO_END_WORDS` (an article, a
   possessive, a preposition, a conjunction, "to", an auxiliary, a subject pronoun):
   its cut moves back, or the segment joins the next.
2. **Importance** of each word (:mod:`~wavesync_motion.scripting.importance`):
   lexical rarity from ``wordfreq`` (Zipf scale) plus rules for negation,
   intensifiers, superlatives, deixis, numbers, exclamations, capitals, gesture words
   and the phrase-final (nuclear-stress) position.
3. **Prosodic emphasis**: the highest-scoring word, widened to "must not" style
   negations and to multi-word gesture phrases ("safety line").
4. **Gesture**: the segment's best depictable gesture word (a word that retrieves a
   non-beat gesture of the :mod:`~wavesync_motion.scripting.vocabulary` in its
   depictive sense, :func:`~.senses.depicts`) chooses the gesture if it scores at
   least :data:`AFFILIATE_MIN_SHARE` of the prosodic peak; else a beat
   (:data:`~.vocabulary.FALLBACK_LABEL`) on the peak; none when the segment has no
   salient word.
5. **Lexical affiliate** (:func:`~.grounding.ground_segment`, shared with the LLM
   path): the stroke of a gesture chosen because of a word targets that word; the
   script records the affiliate and, when the stroke moved, the prosodic emphasis.
6. **Emotion** (:mod:`~wavesync_motion.scripting.emotion_cues`): from cue words and
   punctuation, inherited within a sentence.
"""
from __future__ import annotations

import re
from collections.abc import Iterable, Mapping

from .. import limits
from .._errors import InputError
from .emotion_cues import cue_emotion
from .grounding import ground_segment
from .importance import word_scores
from .script import DEFAULT_EMOTION, Script, Segment
from .segmentation import segment_indices, sentence_contexts, tokens
from .vocabulary import FALLBACK_LABEL, LabelTypes, gesture_hits, vocabulary_index
from .word_classes import AUXILIARIES, NEGATIONS, SUBJECT_PRONOUNS

__all__ = ["AFFILIATE_MIN_SHARE", "MIN_GESTURE_SCORE", "script_from_text"]

#: A segment gets a gesture only if a word retrieves a label or some word's lexical
#: score (without the positional boost) reaches this.
MIN_GESTURE_SCORE = 0.35
#: A depictable gesture word chooses the segment's gesture (and takes its stroke) only
#: if its score is at least this share of the segment's prosodic peak; a weaker one
#: leaves a beat on the peak. A subject pronoun ("I", "we", "they": unaccented in
#: English) must be the peak itself.
AFFILIATE_MIN_SHARE = 0.5


def script_from_text(text: str, vocabulary: Mapping[str, Iterable[str]] | None = None,
                     types: Mapping[str, str] | None = None) -> Script:
    """Script a text offline (deterministic: same text and vocabulary -> same script).

    Args:
        text: what the robot will say.
        vocabulary: gesture label -> words/phrases that retrieve it (synonyms and
            tags, e.g. from the gesture library); default
            :data:`~.vocabulary.DEFAULT_VOCABULARY`. A word retrieving no label gets
            :data:`~.vocabulary.FALLBACK_LABEL` when salient.
        types: gesture label -> type (``beat``, ``deictic``, ``iconic``,
            ``metaphoric``); beats never take an affiliate. Default
            :data:`~.vocabulary.DEFAULT_TYPES`; a label it does not name is not a beat.

    Returns:
        A :class:`Script`: weights alpha in [0, 1] (the stroke word of a gesture
        segment has 1), emphasis span (the stroke target: the lexical affiliate of a
        depictive gesture, else the prosodic peak), affiliate, prosodic emphasis when
        the stroke moved, action label, emotion.

    Raises:
        InputError: ``text`` is not a string or has no words.
    """
    if not isinstance(text, str):
        raise InputError("text", "", f"expected a string, got {type(text).__name__}")
    limits.check_text(text, "text")
    toks = tokens(text)
    if not toks:
        raise InputError("text", "", f"no words in {text[:60]!r}")
    vocab = vocabulary_index(vocabulary)
    labels = LabelTypes(types)
    contexts = sentence_contexts(toks)
    segments = []
    sentence_emotion: str | None = None
    for seg_idx in segment_indices(toks, vocab, labels):
        first, last = toks[seg_idx[0]], toks[seg_idx[-1]]
        seg_text = text[first.start:last.end] + last.brk.rstrip()
        prev_brk = toks[seg_idx[0] - 1].brk if seg_idx[0] > 0 else "."
        new_sentence = bool(re.search(r"[.!?\u2026]", prev_brk))
        if new_sentence:
            sentence_emotion = None
        context = frozenset().union(*(contexts[i] for i in seg_idx))
        words = [toks[i].word for i in seg_idx]
        keys = [toks[i].key for i in seg_idx]
        initial = [j == 0 and new_sentence for j in range(len(seg_idx))]
        exclamation = "!" in last.brk
        full, lex = word_scores(words, initial, exclamation, vocabulary, types, context)
        hits = gesture_hits(keys, vocab, context)
        cands = [i for i, h in enumerate(hits) if h is not None and not labels.is_beat(h[0])]
        best = max(range(len(words)), key=lambda i: (full[i], i))  # the prosodic peak; ties: the later word
        action: str | None = None
        emphasis: tuple[int, int] | None = None
        if cands or max(lex) >= MIN_GESTURE_SCORE:
            emphasis = _widen(best, keys, hits)
            # an unaccented subject pronoun ("we BUILT") is an affiliate only as the peak itself
            cands = [i for i in cands if keys[i] not in SUBJECT_PRONOUNS or i == best]
            chosen = max(cands, key=lambda i: (full[i], i)) if cands else None
            if chosen is not None and full[chosen] >= AFFILIATE_MIN_SHARE * full[best]:
                hit = hits[chosen]
                assert hit is not None
                action = hit[0]
            else:
                action = FALLBACK_LABEL
            top = full[best]
            weights = tuple(round(min(1.0, max(0.0, s / top)), 2) if top > 0 else 0.0 for s in full)
            weights = tuple(1.0 if i == best else w for i, w in enumerate(weights))
        else:
            weights = tuple(round(min(1.0, max(0.0, s)), 2) for s in full)
        emotion = cue_emotion(keys, seg_text) or sentence_emotion or DEFAULT_EMOTION
        sentence_emotion = emotion if emotion != DEFAULT_EMOTION else sentence_emotion
        seg = Segment(text=seg_text, words=tuple(words), weights=weights, emphasis=emphasis, action=action,
                      emotion=emotion)
        segments.append(ground_segment(seg, vocabulary, types, senses=True, context=context,
                                       keep_emphasis=False))
    return Script(segments=tuple(segments))


def _widen(best: int, keys: list[str], hits: list[tuple[str, int, int] | None]) -> tuple[int, int]:
    """Emphasis span around the best word: a multi-word gesture phrase ("safety line"),
    a negation with its auxiliary ("must not")."""
    a = b = best
    h = hits[best]
    if h is not None and h[0] != FALLBACK_LABEL and h[2] > h[1]:
        a, b = h[1], h[2]
    if keys[best] in NEGATIONS and best > 0 and keys[best - 1] in AUXILIARIES:
        a = min(a, best - 1)
    return a, b
