"""Offline scripter: text -> :class:`~wavesync_motion.script.Script`, deterministic, no model.

It stands in for the paper's LLM stage with explicit rules (``docs/speech.md``):

1. **Segments**: split at punctuation (, ; : . ! ? ... dashes), before conjunctions
   that open a clause, before a second gesture word of another label (moving the
   cut back over determiners, degree adverbs, auxiliaries and copulas), and at
   :data:`MAX_SEGMENT_WORDS`.
2. **Importance** of each word: lexical rarity from ``wordfreq`` (Zipf scale) plus
   rules for negation, intensifiers, superlatives, deixis, numbers, exclamations,
   capitals, gesture words and the phrase-final (nuclear-stress) position.
3. **Emphasis**: the highest-scoring word, widened to "must not" style negations
   and to multi-word gesture phrases ("safety line").
4. **Gesture**: the emphasized word's label, else the segment's best gesture word,
   else :data:`FALLBACK_LABEL`; none when the segment has no salient word.
5. **Emotion**: from cue words and punctuation, inherited within a sentence.
"""
from __future__ import annotations

import functools
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from . import limits
from ._errors import InputError
from .script import DEFAULT_EMOTION, Script, Segment, normalize_word, tokenize

__all__ = ["DEFAULT_VOCABULARY", "FALLBACK_LABEL", "script_from_text", "word_scores"]

#: Gesture used when no word of a salient segment retrieves a label.
FALLBACK_LABEL = "beat"

#: label -> words and phrases that retrieve it (synonyms + tags). The gesture
#: library provides its own; this default covers the shipped labels.
DEFAULT_VOCABULARY: Mapping[str, tuple[str, ...]] = {
    "hello": ("hello", "hi", "hey", "greetings", "good morning", "good afternoon", "good evening", "goodbye", "bye"),
    "welcome": ("welcome", "greet", "invite", "come in", "join us"),
    "our": ("our", "ours", "ourselves", "together"),  # not bare "we"/"us": every clause would gesture
    "point": ("point", "there", "here", "over there", "look", "direction", "indicate"),
    "small": ("small", "little", "tiny", "minor", "slight", "few", "bit"),
    "bypass": ("bypass", "overlook", "skip", "ignore", "neglect", "avoid", "circumvent", "around"),
    "big": ("big", "huge", "enormous", "giant", "massive", "large", "significant", "major", "vast", "immense"),
    "tall": ("tall", "high", "height", "up", "above", "tower", "rise", "top"),
    "wide": ("wide", "broad", "width", "across", "spread", "everywhere", "whole"),
    "attention": ("attention", "listen", "notice", "alert", "focus", "important", "heads up", "look out"),
    "no": ("no", "not", "never", "nope", "cannot", "forbidden", "refuse", "deny"),
    "safety_line": ("safety line", "boundary", "border", "edge", "limit"),
    "wait": ("wait", "hold on", "hang on", "just a moment", "one moment", "one second", "pause", "patience"),
    "beat": ("beat",),
    "present": ("present", "introduce", "show", "offer", "demonstrate", "here is"),
    "think": ("think", "consider", "wonder", "idea", "maybe", "perhaps", "hmm", "imagine", "guess"),
    "that": ("that", "this", "these", "those"),
    "stop": ("stop", "halt", "enough", "freeze", "quit"),
}

# ---- segmentation parameters ----
#: Longest segment [words]; longer phrases are cut near their middle.
MAX_SEGMENT_WORDS = 12
#: A conjunction opens a new segment only if both sides keep this many words.
MIN_CONJUNCTION_SIDE_WORDS = 2
#: A cut before a second gesture word leaves at least this many words on each side
#: (so "Hello everyone," stays one segment with one gesture: a gesture of 1.5-3 s
#: per single word would only buy pauses).
MIN_GESTURE_SPLIT_WORDS = 2

# ---- importance parameters (a score is later scaled so a segment's best word is 1) ----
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
NUMBER_BOOST = 0.3
#: Added to the first content word of an exclamation ("Attention!", "Stop it!").
EXCLAMATION_BOOST = 0.15
#: An ALL-CAPS word (shouted) / a capitalized word inside a sentence (a name).
ALL_CAPS_BOOST = 0.4
PROPER_NOUN_BOOST = 0.1
#: A word that retrieves a gesture label (not the fallback).
GESTURE_WORD_BOOST = 0.3
#: The last content word of a segment carries the nuclear accent in English.
FINAL_POSITION_BOOST = 0.15
#: A segment gets a gesture only if a word retrieves a label or some word's lexical
#: score (without the positional boost) reaches this.
MIN_GESTURE_SCORE = 0.35

_DETERMINERS = set("the a an this that these those my your his her its our their some any every each "
                   "no another such what which whose".split())
_DEMONSTRATIVES = {"this", "that", "these", "those"}
_PRONOUNS = set("i me you he him she it we us they them myself yourself itself themselves one "
                "mine yours ours theirs hers who whom".split())
_PREPOSITIONS = set("to of in on at by for with from over under about into onto through between after "
                    "before during without within against along among around behind beyond near off "
                    "out up down upon than like as via".split())
_CONJUNCTIONS = set("and but or nor so yet because although though while whereas unless if when whenever "
                    "since until then".split())
_AUXILIARIES = set("am is are was were be been being have has had having do does did will would shall "
                   "should can could may might must seem seems seemed become becomes became 's 're 've "
                   "'ll 'd 'm".split())
_OTHER_FUNCTION = {"let's", "not", "there", "here", "just", "also", "too", "very", "all", "both", "how", "why",
                   "where", "now", "then", "s"}
FUNCTION_WORDS = frozenset(_DETERMINERS | _PRONOUNS | _PREPOSITIONS | _CONJUNCTIONS | _AUXILIARIES
                           | _OTHER_FUNCTION)
_SPLIT_CONJUNCTIONS = set("and but or so because although though while whereas unless if when whenever "
                          "since until yet".split())
_INTENSIFIERS = set("very extremely absolutely really so too incredibly totally completely highly truly "
                    "utterly especially particularly remarkably terribly awfully super quite".split())
_NEGATIONS = set("not no never nothing none nobody nowhere neither nor cannot n't".split())
_DEIXIS = set("here there this that these those now today tomorrow yesterday our ours my mine your yours".split())
_NUMBER_WORDS = set("zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen "
                    "fifteen sixteen seventeen eighteen nineteen twenty thirty forty fifty sixty seventy "
                    "eighty ninety hundred thousand million billion half twice double triple".split())
_SUPERLATIVES = {"best", "worst", "most", "least", "last", "first", "greatest", "biggest"}
_NOT_SUPERLATIVE = set("interest honest forest request test rest guest west nest chest suggest protest "
                       "contest harvest modest invest digest arrest manifest latest est".split())
_INTERJECTIONS = set("oh wow hey ah hmm um uh ouch oops yes yeah okay ok".split())
_WALKBACK = _DETERMINERS | _INTENSIFIERS | _AUXILIARIES | {"not"}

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

_STRONG_BREAK_RE = re.compile(r"[.!?;:\u2026\u2014\u2013]|--|\s-\s")
_COMMA_RE = re.compile(r"[,()\"\u201c\u201d]")


@dataclass(frozen=True)
class _Tok:
    word: str
    key: str
    start: int
    end: int
    brk: str  # text between this token and the next


@functools.lru_cache(maxsize=65536)
def _zipf(key: str) -> float:
    from wordfreq import zipf_frequency  # imported here: loading its tables takes ~0.2 s once

    return zipf_frequency(key, "en")


def _rarity(key: str) -> float:
    return min(1.0, max(0.0, (ZIPF_COMMON - _zipf(key)) / (ZIPF_COMMON - ZIPF_RARE)))


class _Vocabulary:
    """Phrase index of a label -> words mapping, with light stemming of single words."""

    def __init__(self, vocabulary: Mapping[str, Iterable[str]]):
        self.index: dict[tuple[str, ...], str] = {}
        self.max_len = 1
        for label, words in vocabulary.items():
            if not isinstance(label, str) or not label.strip():
                raise InputError("vocabulary", repr(label), "a gesture label must be a non-empty string")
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
        for suf, rep in (("ies", "y"), ("es", ""), ("s", ""), ("ed", ""), ("ed", "e"), ("ing", ""), ("ing", "e"),
                         ("ly", "")):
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


def _tokens(text: str) -> list[_Tok]:
    toks = tokenize(text)
    out = []
    for k, (w, s, e) in enumerate(toks):
        nxt = toks[k + 1][1] if k + 1 < len(toks) else len(text)
        out.append(_Tok(w, normalize_word(w), s, e, text[e:nxt]))
    return out


def _is_function(key: str) -> bool:
    return key in FUNCTION_WORDS or key.endswith("n't")


def _split_phrase(idx: list[int], toks: list[_Tok], vocab: _Vocabulary) -> list[list[int]]:
    """Cut one punctuation phrase (token indices) at conjunctions, gesture words, length."""
    keys = [toks[i].key for i in idx]
    cuts = set()
    for p in range(MIN_CONJUNCTION_SIDE_WORDS, len(idx) - MIN_CONJUNCTION_SIDE_WORDS + 1):
        if keys[p] in _SPLIT_CONJUNCTIONS and keys[p - 1] not in _SPLIT_CONJUNCTIONS:
            cuts.add(p)
    pieces = _cut(list(range(len(idx))), cuts)
    out = []
    for piece in pieces:
        out += _split_by_gestures(piece, keys, vocab)
    final = []
    for piece in out:
        final += _split_long(piece, keys)
    return [[idx[p] for p in piece] for piece in final]


def _cut(seq: list[int], cuts: Iterable[int]) -> list[list[int]]:
    """Cut a contiguous run of positions before each position in ``cuts``."""
    out = []
    bounds = [0] + sorted(c - seq[0] for c in cuts if seq[0] < c <= seq[-1]) + [len(seq)]
    for a, b in zip(bounds, bounds[1:]):
        if b > a:
            out.append(seq[a:b])
    return out


def _split_by_gestures(piece: list[int], keys: list[str], vocab: _Vocabulary) -> list[list[int]]:
    """One gesture per segment: cut before the phrase of a gesture word whose label
    differs from the previous one, if both sides keep a content word."""
    cuts: list[int] = []
    prev_label = None
    p = piece[0]
    while p <= piece[-1]:
        m = vocab.match(keys[:piece[-1] + 1], p)
        if m is None or m[0] == FALLBACK_LABEL:
            p += 1
            continue
        label, n = m
        if prev_label is not None and label != prev_label:
            c = p
            while c - 1 > (cuts[-1] if cuts else piece[0]) and keys[c - 1] in _WALKBACK:
                c -= 1
            lo = cuts[-1] if cuts else piece[0]
            left = keys[lo:c]
            right = keys[c:piece[-1] + 1]
            if c > lo and min(len(left), len(right)) >= MIN_GESTURE_SPLIT_WORDS \
                    and any(not _is_function(k) for k in left) and any(not _is_function(k) for k in right):
                cuts.append(c)
        prev_label = label
        p += n
    return _cut(piece, cuts)


def _split_long(piece: list[int], keys: list[str]) -> list[list[int]]:
    if len(piece) <= MAX_SEGMENT_WORDS:
        return [piece]
    mid = len(piece) // 2
    # prefer a cut before a conjunction or preposition near the middle
    candidates = [p for p in range(2, len(piece) - 1) if keys[piece[p]] in _CONJUNCTIONS | _PREPOSITIONS]
    c = min(candidates, key=lambda p: (abs(p - mid), p)) if candidates else mid
    if abs(c - mid) > len(piece) // 4:
        c = mid
    return _split_long(piece[:c], keys) + _split_long(piece[c:], keys)


def _segment_indices(toks: list[_Tok], vocab: _Vocabulary) -> list[list[int]]:
    phrases, cur = [], []
    for i, t in enumerate(toks):
        cur.append(i)
        if _STRONG_BREAK_RE.search(t.brk) or _COMMA_RE.search(t.brk):
            phrases.append(cur)
            cur = []
    if cur:
        phrases.append(cur)
    out = []
    for ph in phrases:
        out += _split_phrase(ph, toks, vocab)
    return out


def word_scores(words: Sequence[str], sentence_initial: Sequence[bool] | None = None,
                exclamation: bool = False, vocabulary: Mapping[str, Iterable[str]] | None = None
                ) -> tuple[list[float], list[float]]:
    """Importance scores of one segment's words (before scaling to alpha).

    Args:
        words: the segment's words, shape (n,).
        sentence_initial: whether each word starts a sentence (for the capitals rule).
        exclamation: the segment ends with "!".
        vocabulary: label -> words; default :data:`DEFAULT_VOCABULARY`.

    Returns:
        ``(scores, lexical)``: full scores and the scores without the phrase-final
        boost, both shape (n,), >= 0.
    """
    vocab = _vocab(vocabulary)
    keys = [normalize_word(w) for w in words]
    n = len(words)
    initial = list(sentence_initial) if sentence_initial is not None else [i == 0 for i in range(n)]
    hits = _gesture_hits(keys, vocab)
    lex = []
    for i, (w, k) in enumerate(zip(words, keys)):
        func = _is_function(k)
        s = _rarity(k)
        if func:
            s = min(s, FUNCTION_WORD_CAP)
        demonstrative_det = k in _DEMONSTRATIVES and i + 1 < n and not _is_function(keys[i + 1])
        if k in _NEGATIONS or k.endswith("n't"):
            s += NEGATION_BOOST
        if i > 0 and keys[i - 1] in _INTENSIFIERS:
            s += INTENSIFIER_NEXT_BOOST
        if _is_superlative(k):
            s += SUPERLATIVE_BOOST
        if k in _DEIXIS and not demonstrative_det:
            s += DEIXIS_BOOST
        if k in _NUMBER_WORDS or any(ch.isdigit() for ch in k):
            s += NUMBER_BOOST
        if len(w) >= 2 and w.isupper() and any(ch.isalpha() for ch in w):
            s += ALL_CAPS_BOOST
        elif w[:1].isupper() and not initial[i] and k != "i":
            s += PROPER_NOUN_BOOST
        hit = hits[i]
        if hit is not None and hit[0] != FALLBACK_LABEL and not demonstrative_det:
            s += GESTURE_WORD_BOOST
        lex.append(s)
    if exclamation:
        first = next((i for i, k in enumerate(keys) if not _is_function(k) or k in _INTERJECTIONS), None)
        if first is not None:
            lex[first] += EXCLAMATION_BOOST
    full = list(lex)
    last_content = next((i for i in range(n - 1, -1, -1) if not _is_function(keys[i])), None)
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


def _gesture_hits(keys: list[str], vocab: _Vocabulary) -> list[tuple[str, int, int] | None]:
    """Per word: (label, phrase_start, phrase_end inclusive) of the vocabulary entry covering it."""
    out: list[tuple[str, int, int] | None] = [None] * len(keys)
    i = 0
    while i < len(keys):
        m = vocab.match(keys, i)
        if m is None:
            i += 1
            continue
        label, n = m
        for k in range(i, i + n):
            out[k] = (label, i, i + n - 1)
        i += n
    return out


@functools.lru_cache(maxsize=8)
def _vocab_cached(items: tuple) -> _Vocabulary:
    return _Vocabulary(dict(items))


def _vocab(vocabulary: Mapping[str, Iterable[str]] | None) -> _Vocabulary:
    vocabulary = DEFAULT_VOCABULARY if vocabulary is None else vocabulary
    if not isinstance(vocabulary, Mapping):
        raise InputError("vocabulary", "", f"expected a mapping label -> words, got {type(vocabulary).__name__}")
    items = tuple((label, tuple([words] if isinstance(words, str) else words)) for label, words in vocabulary.items())
    try:
        return _vocab_cached(items)
    except TypeError:  # unhashable entries
        return _Vocabulary(vocabulary)


def _emotion(keys: list[str], text: str) -> str | None:
    counts = {}
    joined = " " + " ".join(keys) + " "
    for emotion, cues in EMOTION_CUES.items():
        c = sum(joined.count(f" {normalize_word(cue)} ") for cue in cues)
        if c:
            counts[emotion] = c
    if "..." in text or "\u2026" in text:
        counts["thinking"] = counts.get("thinking", 0) + 1
    if not counts:
        return None
    order = list(EMOTION_CUES)
    return max(counts, key=lambda e: (counts[e], -order.index(e)))


def script_from_text(text: str, vocabulary: Mapping[str, Iterable[str]] | None = None) -> Script:
    """Script a text offline (deterministic: same text and vocabulary -> same script).

    Args:
        text: what the robot will say.
        vocabulary: gesture label -> words/phrases that retrieve it (synonyms and
            tags, e.g. from the gesture library); default :data:`DEFAULT_VOCABULARY`.
            A word retrieving no label gets :data:`FALLBACK_LABEL` when salient.

    Returns:
        A :class:`Script`: weights alpha in [0, 1] (the emphasized word of a
        gesture segment has 1), emphasis span, action label, emotion.

    Raises:
        InputError: ``text`` is not a string or has no words.
    """
    if not isinstance(text, str):
        raise InputError("text", "", f"expected a string, got {type(text).__name__}")
    limits.check("TEXT_CHARS", len(text), "text", "", f"{len(text):,} characters")
    toks = _tokens(text)
    if not toks:
        raise InputError("text", "", f"no words in {text[:60]!r}")
    vocab = _vocab(vocabulary)
    segments = []
    sentence_emotion: str | None = None
    for seg_idx in _segment_indices(toks, vocab):
        first, last = toks[seg_idx[0]], toks[seg_idx[-1]]
        seg_text = text[first.start:last.end] + last.brk.rstrip()
        prev_brk = toks[seg_idx[0] - 1].brk if seg_idx[0] > 0 else "."
        new_sentence = bool(re.search(r"[.!?\u2026]", prev_brk))
        if new_sentence:
            sentence_emotion = None
        words = [toks[i].word for i in seg_idx]
        keys = [toks[i].key for i in seg_idx]
        initial = [j == 0 and new_sentence for j in range(len(seg_idx))]
        exclamation = "!" in last.brk
        full, lex = word_scores(words, initial, exclamation, vocabulary)
        hits = _gesture_hits(keys, vocab)
        has_gesture_word = any(h is not None and h[0] != FALLBACK_LABEL for h in hits)
        best = max(range(len(words)), key=lambda i: (full[i], i))  # ties: the later word
        action: str | None = None
        emphasis: tuple[int, int] | None = None
        if has_gesture_word or max(lex) >= MIN_GESTURE_SCORE:
            emphasis = _widen(best, keys, hits)
            best_hit = hits[best]
            label_of_emphasis = best_hit[0] if best_hit is not None else None
            if label_of_emphasis is not None and label_of_emphasis != FALLBACK_LABEL:
                action = label_of_emphasis
            elif has_gesture_word:
                cand = [(i, h[0]) for i, h in enumerate(hits) if h is not None and h[0] != FALLBACK_LABEL]
                action = max(cand, key=lambda c: (full[c[0]], c[0]))[1]
            else:
                action = FALLBACK_LABEL
            top = full[best]
            weights = tuple(round(min(1.0, max(0.0, s / top)), 2) if top > 0 else 0.0 for s in full)
            weights = tuple(1.0 if emphasis[0] <= i <= emphasis[1] and i == best else w
                            for i, w in enumerate(weights))
        else:
            weights = tuple(round(min(1.0, max(0.0, s)), 2) for s in full)
        emotion = _emotion(keys, seg_text) or sentence_emotion or DEFAULT_EMOTION
        sentence_emotion = emotion if emotion != DEFAULT_EMOTION else sentence_emotion
        segments.append(Segment(text=seg_text, words=tuple(words), weights=weights, emphasis=emphasis,
                                action=action, emotion=emotion))
    return Script(segments=tuple(segments))


def _widen(best: int, keys: list[str], hits: list[tuple[str, int, int] | None]) -> tuple[int, int]:
    """Emphasis span around the best word: a multi-word gesture phrase ("safety line"),
    a negation with its auxiliary ("must not")."""
    a = b = best
    h = hits[best]
    if h is not None and h[0] != FALLBACK_LABEL and h[2] > h[1]:
        a, b = h[1], h[2]
    if keys[best] in _NEGATIONS and best > 0 and keys[best - 1] in _AUXILIARIES:
        a = min(a, best - 1)
    return a, b
