"""Segmentation: the offline scripter's cut of a text into phrase segments (token indices).

The rules (``docs/semantic.md``): split at punctuation, before conjunctions that open
a clause, before a second strong gesture word of another label (moving the cut back
over determiners, degree adverbs, auxiliaries, prepositions and subject pronouns),
and at :data:`MAX_SEGMENT_WORDS`; a segment other than the last never ends on a word
of :data:`NO_END_WORDS`, and never spans two sentences. :func:`tokens` gives the
words with their text positions, :func:`segment_indices` the segments, and
:func:`sentence_contexts` each word's sentence (for the word senses).
"""
from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

from .script import normalize_word, tokenize
from .vocabulary import LabelTypes, Vocabulary, gesture_hits
from .word_classes import (
    AUXILIARIES,
    CONJUNCTIONS,
    DETERMINERS,
    INTENSIFIERS,
    NEGATIONS,
    PREPOSITIONS,
    SUBJECT_PRONOUNS,
    is_function_word,
)

__all__ = ["MAX_SEGMENT_WORDS", "NO_END_WORDS", "Token", "segment_indices", "sentence_contexts", "tokens"]

#: Longest segment [words]; longer phrases are cut near their middle.
MAX_SEGMENT_WORDS = 12
#: A conjunction opens a new segment only if both sides keep this many words.
MIN_CONJUNCTION_SIDE_WORDS = 2
#: A cut before a second gesture word leaves at least this many words after it (so
#: "Hello everyone," stays one segment with one gesture: a gesture of 1.5-3 s per
#: single word would only buy pauses); the words before it need one content word.
MIN_GESTURE_SPLIT_WORDS = 2

_SPLIT_CONJUNCTIONS = set("and but or so because although though while whereas unless if when whenever "
                          "since until yet".split())
_WALKBACK = DETERMINERS | INTENSIFIERS | AUXILIARIES | PREPOSITIONS | SUBJECT_PRONOUNS | {"not", "let's"}

#: Words a segment other than the last never ends on: articles, possessive and other
#: determiners, prepositions (particles too: "sit down, please" stays one segment),
#: conjunctions, "to", auxiliaries and modals, subject pronouns. Object pronouns
#: ("thank you,"), "here"/"there" and a negation ("must not") may end a segment: they
#: carry an accent there.
NO_END_WORDS = frozenset(
    {"a", "an", "the", "my", "your", "his", "her", "its", "our", "their", "whose", "this", "that", "these",
     "those", "every", "each", "another", "such", "some", "any", "let's", "than", "as", "like",
     # a wh-word opens the clause it belongs to ("shows how | it works")
     "how", "what", "where", "which", "why", "who", "whom", "whether"}
    | PREPOSITIONS | (CONJUNCTIONS - {"then"}) | AUXILIARIES | SUBJECT_PRONOUNS)

_STRONG_BREAK_RE = re.compile(r"[.!?;:\u2026\u2014\u2013]|--|\s-\s")
_SENTENCE_END_RE = re.compile(r"[.!?\u2026]")
_COMMA_RE = re.compile(r"[,()\"\u201c\u201d]")


@dataclass(frozen=True)
class Token:
    """A word of the text: as written, normalized (``key``), its character span and what follows it."""

    word: str
    key: str
    start: int
    end: int
    brk: str  # text between this token and the next


def tokens(text: str) -> list[Token]:
    """The words of ``text`` (:func:`~.script.tokenize`) with their keys and the text up to the next."""
    toks = tokenize(text)
    out = []
    for k, (w, s, e) in enumerate(toks):
        nxt = toks[k + 1][1] if k + 1 < len(toks) else len(text)
        out.append(Token(w, normalize_word(w), s, e, text[e:nxt]))
    return out


def _split_phrase(idx: list[int], toks: list[Token], vocab: Vocabulary, labels: LabelTypes,
                  context: frozenset[str]) -> list[list[int]]:
    """Cut one punctuation phrase (token indices) at conjunctions, gesture words, length."""
    keys = [toks[i].key for i in idx]
    cuts = set()
    for p in range(MIN_CONJUNCTION_SIDE_WORDS, len(idx) - MIN_CONJUNCTION_SIDE_WORDS + 1):
        if keys[p] in _SPLIT_CONJUNCTIONS and keys[p - 1] not in _SPLIT_CONJUNCTIONS:
            if keys[p] in INTENSIFIERS and not is_function_word(keys[p + 1]):
                continue  # "so high", "too late": a degree adverb, not a clause
            cuts.add(p)
    pieces = _cut(list(range(len(idx))), cuts)
    hits = gesture_hits(keys, vocab, context)
    out = []
    for piece in pieces:
        out += _split_by_gestures(piece, keys, hits, labels)
    return [[idx[p] for p in piece] for piece in out]


def _cut(seq: list[int], cuts: Iterable[int]) -> list[list[int]]:
    """Cut a contiguous run of positions before each position in ``cuts``."""
    out = []
    bounds = [0] + sorted(c - seq[0] for c in cuts if seq[0] < c <= seq[-1]) + [len(seq)]
    for a, b in zip(bounds, bounds[1:]):
        if b > a:
            out.append(seq[a:b])
    return out


def _strong(keys: list[str], hit: tuple[str, int, int]) -> bool:
    """A gesture word that may open a segment of its own: a content word, a negation,
    or a possessive that names its gesture before its noun ("to | our research").
    Pronouns ("you", "me", "they") and demonstratives stay with their verb or noun."""
    label, a, b = hit
    words = keys[a:b + 1]
    if any(not is_function_word(k) or k in NEGATIONS for k in words):
        return True
    names_label = tuple(words) == tuple(label.replace("_", " ").split())
    return names_label and words[-1] in _POSSESSIVES and b + 1 < len(keys) and not is_function_word(keys[b + 1])


_POSSESSIVES = frozenset({"our", "my", "your", "their", "his", "her"})


def _split_by_gestures(piece: list[int], keys: list[str], hits: list[tuple[str, int, int] | None],
                       labels: LabelTypes) -> list[list[int]]:
    """One gesture per segment: cut before the phrase of a strong gesture word whose
    label differs from the previous one, if the left keeps a content word and the
    right :data:`MIN_GESTURE_SPLIT_WORDS` words with a content word."""
    cuts: list[int] = []
    prev_label = None
    prev_end = piece[0] - 1          # last word of the previous gesture phrase
    p = piece[0]
    while p <= piece[-1]:
        h = hits[p]
        if h is None or labels.is_beat(h[0]) or not _strong(keys, h):
            p += 1
            continue
        label, a, b = h
        # adjacent gesture words of two labels form one phrase ("a few people", "big
        # ideas"), except after a negation ("must not | step over")
        adjacent = a == prev_end + 1 and keys[prev_end] not in NEGATIONS and keys[a] not in _POSSESSIVES
        if prev_label is not None and label != prev_label and not adjacent:
            lo = cuts[-1] if cuts else piece[0]
            c = a
            while c - 1 > max(lo, prev_end) and keys[c - 1] in _WALKBACK:
                c -= 1
            left = keys[lo:c]
            right = keys[c:piece[-1] + 1]
            if c > lo and len(right) >= MIN_GESTURE_SPLIT_WORDS \
                    and any(not is_function_word(k) for k in left) and any(not is_function_word(k) for k in right):
                cuts.append(c)
        prev_label = label
        prev_end = b
        p = b + 1
    return _cut(piece, cuts)


def _no_end(key: str) -> bool:
    return key in NO_END_WORDS


def _split_long(piece: list[int], keys: list[str]) -> list[list[int]]:
    """Halve a segment longer than :data:`MAX_SEGMENT_WORDS`, preferring a cut before a
    conjunction or preposition near the middle, never after a :data:`NO_END_WORDS` word."""
    if len(piece) <= MAX_SEGMENT_WORDS:
        return [piece]
    mid = len(piece) // 2
    allowed = [p for p in range(1, len(piece)) if not _no_end(keys[piece[p - 1]])]
    if not allowed:
        allowed = list(range(1, len(piece)))
    preferred = [p for p in allowed if 2 <= p < len(piece) - 1 and keys[piece[p]] in CONJUNCTIONS | PREPOSITIONS
                 and abs(p - mid) <= len(piece) // 4]
    c = min(preferred or allowed, key=lambda p: (abs(p - mid), p))
    return _split_long(piece[:c], keys) + _split_long(piece[c:], keys)


def _fix_ends(segments: list[list[int]], keys: list[str], forced: set[int], sentence_ends: set[int]
              ) -> list[list[int]]:
    """No segment but the last ends on a :data:`NO_END_WORDS` word: a cut the rules
    chose moves back before those words (if a word is left and none of them is a
    preposition); a segment cut by punctuation (its last token in ``forced``), ending
    on a stranded preposition, or of such words only, joins the next.
    A sentence's last segment (its last token in ``sentence_ends``) stays: a segment
    never spans two sentences ("Come in. Sit down.")."""
    out = [list(s) for s in segments]
    j = 0
    while j < len(out) - 1:
        seg = out[j]
        if not _no_end(keys[seg[-1]]) or seg[-1] in sentence_ends:
            j += 1
            continue
        k = len(seg)
        while k > 0 and _no_end(keys[seg[k - 1]]):
            k -= 1
        # a stranded preposition is a particle ending its phrase ("sit down | and"):
        # the segment joins the next rather than losing it
        particle = any(keys[i] in PREPOSITIONS for i in seg[k:])
        if seg[-1] not in forced and k > 0 and not particle:
            out[j + 1] = seg[k:] + out[j + 1]
            out[j] = seg[:k]
            j += 1
        else:
            out[j] = seg + out.pop(j + 1)
    return out


def segment_indices(toks: list[Token], vocab: Vocabulary, labels: LabelTypes) -> list[list[int]]:
    """The segments of a text (module doc), each as the indices of its tokens in ``toks``, in order."""
    phrases, cur = [], []
    forced, sentence_ends = set(), set()
    for i, t in enumerate(toks):
        cur.append(i)
        if _STRONG_BREAK_RE.search(t.brk) or _COMMA_RE.search(t.brk):
            phrases.append(cur)
            forced.add(i)
            cur = []
        if _SENTENCE_END_RE.search(t.brk):
            sentence_ends.add(i)
    if cur:
        phrases.append(cur)
    contexts = sentence_contexts(toks)
    out = []
    for ph in phrases:
        out += _split_phrase(ph, toks, vocab, labels, contexts[ph[0]])
    keys = [t.key for t in toks]
    out = _fix_ends(out, keys, forced, sentence_ends)
    final = []
    for seg in out:
        final += _split_long(seg, keys)
    return final


def sentence_contexts(toks: list[Token]) -> list[frozenset[str]]:
    """Per token: the words and bigrams ("see you") of its sentence (for :func:`~.senses.depicts`)."""
    out: list[frozenset[str]] = []
    sentence: list[int] = []

    def close() -> None:
        keys = [toks[i].key for i in sentence]
        ctx = frozenset(keys) | frozenset(f"{a} {b}" for a, b in zip(keys, keys[1:]))
        out.extend(ctx for _ in sentence)

    for i, t in enumerate(toks):
        sentence.append(i)
        if re.search(r"[.!?\u2026]", t.brk):
            close()
            sentence = []
    if sentence:
        close()
    return out

