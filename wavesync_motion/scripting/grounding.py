"""Lexical affiliate: a depictive gesture's stroke on the word that retrieves it (both scripting paths).

:func:`ground_segment` puts the stroke of a deictic, iconic or metaphoric gesture on
its lexical affiliate, the segment's word or phrase that retrieves the gesture from
the vocabulary (``docs/semantic.md``); the offline scripter calls it on every segment
it makes, the LLM client on every answer (:func:`ground_script`).
:func:`grounding_notes` says which strokes moved, and which gestures no word names.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence

from .script import Script, Segment, normalize_word
from .vocabulary import LabelTypes, gesture_hits, vocabulary_index
from .word_classes import AUXILIARIES, NEGATIONS

__all__ = ["ground_script", "ground_segment", "grounding_notes"]


def _affiliate(keys: list[str], hits: list[tuple[str, int, int] | None], action: str,
               weights: Sequence[float], label_names: Mapping[str, str] | None = None,
               hits_alone: Sequence[str | None] | None = None) -> tuple[int, int] | None:
    """Span of the words retrieving ``action``: the one naming the label itself first
    ("Wait a moment": "Wait"), then the heaviest (ties: the later), widened to a
    negation's auxiliary ("must not")."""
    spans = sorted({(h[1], h[2]) for h in hits if h is not None and h[0] == action})
    if not spans:
        return None
    name = tuple(action.replace("_", " ").split())

    def rank(span: tuple[int, int]) -> tuple[bool, float, int]:
        return tuple(keys[span[0]:span[1] + 1]) == name, max(weights[span[0]:span[1] + 1]), span[0]

    a, b = max(spans, key=rank)
    if b > a and label_names is not None and any(k in label_names and label_names[k] != action
                                                 for k in keys[a:b + 1]):
        # a library tries a phrase's words as labels first ("you all" -> "you"): keep
        # the words that name the action alone ("all")
        alone = [i for i in range(a, b + 1) if hits_alone is not None and hits_alone[i] == action]
        if alone:
            a, b = alone[0], alone[-1]
    if a == b and keys[a] in NEGATIONS and a > 0 and keys[a - 1] in AUXILIARIES:
        a -= 1
    return a, b


def ground_segment(segment: Segment, vocabulary: Mapping[str, Iterable[str]] | None = None,
                   types: Mapping[str, str] | None = None, *, senses: bool = False,
                   context: Iterable[str] | None = None, keep_emphasis: bool = True) -> Segment:
    """Put a depictive gesture's stroke on its lexical affiliate (both scripting paths).

    The affiliate of a non-beat ``action`` is the word or phrase of the segment that
    retrieves it from ``vocabulary`` (its label, a synonym or a tag). The rule
    (``docs/semantic.md``):

    * the emphasized word retrieves the action: it is the affiliate, nothing moves
      (with ``keep_emphasis=False``, as the offline scripter does, the affiliate is the
      segment's best word for the action wherever the emphasis is: the word naming
      the label first, "Wait a moment" -> "Wait", then the heaviest);
    * else a word of the segment retrieves it: the stroke (``emphasis``) moves onto it,
      the old emphasis is kept as ``prosodic_emphasis`` and the affiliate's weight is
      raised to the segment's highest, so the stroke word is the segment's peak;
    * else no word names the action: it is kept as it is, with no affiliate
      (:func:`grounding_notes` flags it).

    Beats, and segments without a gesture, are returned unchanged (no affiliate).

    Args:
        segment: a segment of an offline or an LLM script.
        vocabulary: label -> words; default :data:`~.vocabulary.DEFAULT_VOCABULARY`.
        types: label -> gesture type; default :data:`~.vocabulary.DEFAULT_TYPES`.
        senses: only words used in their depictive sense count (:func:`~.senses.depicts`); the
            offline scripter chose its gesture that way, an LLM chose its own sense.
        context: words and bigrams of the sentence, for ``senses``.
        keep_emphasis: an emphasized word that retrieves the action stays the stroke.
    """
    if segment.action is None or LabelTypes(types).is_beat(segment.action):
        return segment
    vocab = vocabulary_index(vocabulary)
    keys = [normalize_word(w) for w in segment.words]
    hits = gesture_hits(keys, vocab, context, senses=senses)
    emphasis = segment.emphasis
    if emphasis is not None and keep_emphasis:
        inner = _hits_in(hits, emphasis)
        if any(h is not None and h[0] == segment.action for h in inner):
            span = _affiliate(keys[emphasis[0]:emphasis[1] + 1], inner, segment.action,
                              segment.weights[emphasis[0]:emphasis[1] + 1])
            within = emphasis if span is None else (emphasis[0] + span[0], emphasis[0] + span[1])
            return dataclasses.replace(segment, affiliate=within)
    alone = [None if m is None else m[0] for m in (vocab.match([k], 0) for k in keys)]
    aff = _affiliate(keys, hits, segment.action, segment.weights, vocab.label_names, alone)
    if aff is None:
        return dataclasses.replace(segment, affiliate=None)
    if aff == emphasis:
        return dataclasses.replace(segment, affiliate=aff)
    top = max(segment.weights)
    weights = tuple(top if aff[0] <= i <= aff[1] and keys[i] not in AUXILIARIES else w
                    for i, w in enumerate(segment.weights))
    return dataclasses.replace(segment, emphasis=aff, affiliate=aff, prosodic_emphasis=emphasis, weights=weights)


def _hits_in(hits: list[tuple[str, int, int] | None], span: tuple[int, int]) -> list[tuple[str, int, int] | None]:
    """The hits of the words of ``span``, re-indexed from its first word (phrases clipped to it)."""
    a, b = span
    out: list[tuple[str, int, int] | None] = []
    for h in hits[a:b + 1]:
        out.append(None if h is None else (h[0], max(h[1], a) - a, min(h[2], b) - a))
    return out


def ground_script(script: Script, vocabulary: Mapping[str, Iterable[str]] | None = None,
                  types: Mapping[str, str] | None = None) -> Script:
    """:func:`ground_segment` on every segment (the check of an LLM's script)."""
    return dataclasses.replace(script, segments=tuple(ground_segment(s, vocabulary, types) for s in script.segments))


def grounding_notes(script: Script, types: Mapping[str, str] | None = None) -> list[str]:
    """One line per segment whose stroke moved onto its affiliate, or whose depictive
    gesture no word of the segment names (kept, flagged); for ``say``'s summary."""
    labels = LabelTypes(types)
    out = []
    for j, seg in enumerate(script.segments):
        if seg.action is None or labels.is_beat(seg.action):
            continue
        if seg.prosodic_emphasis is not None:
            out.append(f"segment {j}: {seg.action} stroke moved from {seg.prosodic_word!r} to its affiliate "
                       f"{seg.affiliate_word!r}")
        elif seg.prosodic_emphasis is None and seg.affiliate is not None and seg.emphasis is None:
            out.append(f"segment {j}: {seg.action} stroke put on its affiliate {seg.affiliate_word!r}")
        elif seg.affiliate is None:
            out.append(f"segment {j}: {seg.action} kept, but no word of {seg.text!r} retrieves it "
                       f"(stroke on {seg.emphasized_word!r})" if seg.emphasized_word else
                       f"segment {j}: {seg.action} kept, but no word of {seg.text!r} retrieves it")
    return out
