"""Offline scripter: text -> :class:`~wavesync_motion.scripting.script.Script`, deterministic, no model.

It stands in for the paper's LLM stage with explicit rules (``docs/speech.md``,
``docs/semantic.md``):

1. **Segments** follow phrases: split at punctuation (, ; : . ! ? ... dashes),
   before conjunctions that open a clause, before a second strong gesture word of
   another label (moving the cut back over determiners, degree adverbs, auxiliaries,
   prepositions and subject pronouns), and at :data:`MAX_SEGMENT_WORDS`. A segment
   other than the last never ends on a word of :data:`NO_END_WORDS` (an article, a
   possessive, a preposition, a conjunction, "to", an auxiliary, a subject pronoun):
   its cut moves back, or the segment joins the next.
2. **Importance** of each word: lexical rarity from ``wordfreq`` (Zipf scale) plus
   rules for negation, intensifiers, superlatives, deixis, numbers, exclamations,
   capitals, gesture words and the phrase-final (nuclear-stress) position.
3. **Prosodic emphasis**: the highest-scoring word, widened to "must not" style
   negations and to multi-word gesture phrases ("safety line").
4. **Gesture**: the segment's best depictable gesture word (a word that retrieves a
   non-beat gesture in its depictive sense, :func:`depicts`) chooses the gesture if it
   scores at least :data:`AFFILIATE_MIN_SHARE` of the prosodic peak; else a beat
   (:data:`FALLBACK_LABEL`) on the peak; none when the segment has no salient word.
5. **Lexical affiliate** (:func:`ground_segment`, shared with the LLM path): the
   stroke of a gesture chosen because of a word targets that word; the script
   records the affiliate and, when the stroke moved, the prosodic emphasis.
6. **Emotion**: from cue words and punctuation, inherited within a sentence.
"""
from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from .. import limits
from .._errors import InputError
from .script import DEFAULT_EMOTION, Script, Segment, normalize_word, tokenize

__all__ = ["DEFAULT_TYPES", "DEFAULT_VOCABULARY", "FALLBACK_LABEL", "GESTURE_TYPES", "NO_END_WORDS", "depicts",
           "ground_script", "ground_segment", "grounding_notes", "script_from_text", "word_scores"]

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

# ---- segmentation parameters ----
#: Longest segment [words]; longer phrases are cut near their middle.
MAX_SEGMENT_WORDS = 12
#: A conjunction opens a new segment only if both sides keep this many words.
MIN_CONJUNCTION_SIDE_WORDS = 2
#: A cut before a second gesture word leaves at least this many words after it (so
#: "Hello everyone," stays one segment with one gesture: a gesture of 1.5-3 s per
#: single word would only buy pauses); the words before it need one content word.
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
#: A segment gets a gesture only if a word retrieves a label or some word's lexical
#: score (without the positional boost) reaches this.
MIN_GESTURE_SCORE = 0.35
#: A depictable gesture word chooses the segment's gesture (and takes its stroke) only
#: if its score is at least this share of the segment's prosodic peak; a weaker one
#: leaves a beat on the peak. A subject pronoun ("I", "we", "they": unaccented in
#: English) must be the peak itself.
AFFILIATE_MIN_SHARE = 0.5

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
_SUBJECT_PRONOUNS = {"i", "we", "they", "he", "she", "who"}
_WALKBACK = _DETERMINERS | _INTENSIFIERS | _AUXILIARIES | _PREPOSITIONS | _SUBJECT_PRONOUNS | {"not", "let's"}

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
    | _PREPOSITIONS | (_CONJUNCTIONS - {"then"}) | _AUXILIARIES | _SUBJECT_PRONOUNS)

# ---- word senses: a library word retrieves its gesture only where it depicts it ----
#: Words some gesture libraries list as synonyms or tags whose everyday sense does not
#: depict the gesture ("great" is "very good" far more often than "large"; "much" in
#: "thank you very much"; "extremely" is a degree adverb; "time", "space", "research",
#: "bodies", "consequences" are things, not shapes). They never choose a gesture, and
#: a beat marks their emphasis instead (docs/semantic.md).
NON_DEPICTIVE = frozenset({"great", "much", "extremely", "time", "space", "research", "bodies", "consequences",
                           "easy", "hold", "key", "past", "minutes", "stayed", "stays", "staying"})
#: Words of a greeting or an invitation; "please", "glad", "open", ... retrieve a
#: greeting gesture only in a sentence with one of them (or with "see you").
GREETING_CUES = frozenset({"hello", "hi", "hey", "hiya", "howdy", "welcome", "welcomes", "welcomed", "greetings",
                           "morning", "afternoon", "evening", "meet", "bye", "goodbye", "farewell", "join", "come",
                           "thank", "thanks", "invite", "invited", "aboard"})
_GREETING_ONLY = frozenset({"please", "glad", "pleased", "delighted", "open", "embrace"})
_PARTICLE_VERBS = frozenset({"set", "pick", "give", "end", "make", "show", "wake", "hurry", "sign", "shut", "back",
                             "catch", "keep", "sum", "clean", "fill", "pay", "speak", "hang", "mix", "break",
                             "picked", "gave", "ended", "made", "showed", "woke", "signed", "kept", "filled",
                             "paid", "sets", "picks", "gives", "ends", "makes", "shows", "wakes"})
_LOOK_TARGETS = frozenset({"at", "here", "there", "over", "up", "down", "around", "out", "this", "that", "these",
                           "those"})
_CLAUSE_INTRODUCERS = frozenset({"so", "such", "now", "think", "thought", "know", "knew", "say", "said", "says",
                                 "believe", "hope", "sure", "mean", "meant", "means", "seems", "tell", "told",
                                 "shows", "show", "realize", "see", "saw", "feel", "felt", "wish", "guess"})
_BE_FORMS = frozenset({"is", "are", "was", "were", "be", "'s", "isn't", "aren't", "wasn't", "weren't", "will",
                       "would", "must", "might", "may", "can", "could", "should", "seems", "seem", "has", "have",
                       "had"})
_VERB_GESTURES = frozenset({"point", "present", "show", "offer", "share", "stop", "wave", "cross"})
_PRONOUN_OBJECTS = frozenset({"you", "me", "him", "her", "them", "us", "it"})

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
""":data:`EMOTION_CUES` as the ``" key "`` strings :func:`_emotion` counts (normalized once)."""

_STRONG_BREAK_RE = re.compile(r"[.!?;:\u2026\u2014\u2013]|--|\s-\s")
_SENTENCE_END_RE = re.compile(r"[.!?\u2026]")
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


def depicts(keys: Sequence[str], i: int, n: int = 1, context: Iterable[str] | None = None) -> bool:
    """Whether the library word or phrase ``keys[i:i + n]`` is used in its depictive sense.

    The rules (``docs/semantic.md``): :data:`NON_DEPICTIVE` words never depict;
    "please", "glad", "open", ... only in a greeting (a word of :data:`GREETING_CUES`
    or "see you" in ``context``); "that" not as a conjunction or relative pronoun
    (before a subject or a determiner, after "so", "think", "said", ... or a noun
    followed by a verb form); "there" not in "there is/are"; "see" not in "see you";
    "look" only towards something ("look at", "look up", "look!"); "up" not as a verb
    particle ("set up", "pick up") nor in "up to five", "up to you"; "minute" only
    after an intensifier, "minutes" never; "around" not before a number; "all" only
    next to "you"/"of us"; "point", "present", "show", "offer", "share", "stop",
    "wave", "cross" not as nouns (after a determiner, "at present"); "miss" not before
    a person ("I missed you").
    Phrases (n > 1) always depict.

    Args:
        keys: normalized words of the phrase or sentence, shape (n_words,).
        i: index of the word; n: words of the vocabulary entry starting there.
        context: normalized words (and bigrams "a b") of the whole sentence; default ``keys``.
    """
    if n > 1:
        return True
    k = keys[i]
    prev = keys[i - 1] if i > 0 else ""
    nxt = keys[i + 1] if i + 1 < len(keys) else ""
    if k in NON_DEPICTIVE:
        return False
    if k in _GREETING_ONLY:
        ctx = set(keys) if context is None else set(context)
        bigrams = {f"{a} {b}" for a, b in zip(keys, keys[1:])}
        return bool(ctx & GREETING_CUES) or "see you" in ctx or "see you" in bigrams
    if k == "that":
        if nxt in _SUBJECT_PRONOUNS | {"you", "it", "the", "a", "an", "this", "my", "your", "our", "their"}:
            return False
        if prev in _CLAUSE_INTRODUCERS:
            return False
        return not (prev and not _is_function(prev) and nxt in _BE_FORMS)  # "the box that is red"
    if k == "there":
        return nxt not in _BE_FORMS and nxt not in {"'s", "is", "are"} or prev in {"over", "up", "down", "out", "in"}
    if k == "see":
        return nxt not in {"you", "ya"}
    if k in ("look", "looks", "looking"):
        return nxt in _LOOK_TARGETS or nxt == ""
    if k == "up":
        after = keys[i + 2] if i + 2 < len(keys) else ""
        return prev not in _PARTICLE_VERBS and not (nxt == "to" and (after[:1].isdigit() or after in _NUMBER_WORDS
                                                                        or after in _PRONOUN_OBJECTS | {"now"}))
    if k == "minute":
        return prev in _INTENSIFIERS
    if k == "around":
        return not (nxt[:1].isdigit() or nxt in _NUMBER_WORDS or nxt in {"noon", "midnight"})
    if k == "all":
        return prev in {"you", "y'all", "hi", "hello", "hey", "thanks", "everyone"} or nxt == "of" or nxt == "you"
    if k in _VERB_GESTURES:  # "point at" is a gesture, "the point", "the show", "at present" are things
        return prev not in _DETERMINERS and prev != "at"
    if k in ("miss", "missed", "misses"):
        return nxt not in _PRONOUN_OBJECTS
    return True


def _tokens(text: str) -> list[_Tok]:
    toks = tokenize(text)
    out = []
    for k, (w, s, e) in enumerate(toks):
        nxt = toks[k + 1][1] if k + 1 < len(toks) else len(text)
        out.append(_Tok(w, normalize_word(w), s, e, text[e:nxt]))
    return out


def _is_function(key: str) -> bool:
    return key in FUNCTION_WORDS or key.endswith("n't")


def _split_phrase(idx: list[int], toks: list[_Tok], vocab: _Vocabulary, labels: _Labels,
                  context: frozenset[str]) -> list[list[int]]:
    """Cut one punctuation phrase (token indices) at conjunctions, gesture words, length."""
    keys = [toks[i].key for i in idx]
    cuts = set()
    for p in range(MIN_CONJUNCTION_SIDE_WORDS, len(idx) - MIN_CONJUNCTION_SIDE_WORDS + 1):
        if keys[p] in _SPLIT_CONJUNCTIONS and keys[p - 1] not in _SPLIT_CONJUNCTIONS:
            if keys[p] in _INTENSIFIERS and not _is_function(keys[p + 1]):
                continue  # "so high", "too late": a degree adverb, not a clause
            cuts.add(p)
    pieces = _cut(list(range(len(idx))), cuts)
    hits = _gesture_hits(keys, vocab, context)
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
    if any(not _is_function(k) or k in _NEGATIONS for k in words):
        return True
    names_label = tuple(words) == tuple(label.replace("_", " ").split())
    return names_label and words[-1] in _POSSESSIVES and b + 1 < len(keys) and not _is_function(keys[b + 1])


_POSSESSIVES = frozenset({"our", "my", "your", "their", "his", "her"})


def _split_by_gestures(piece: list[int], keys: list[str], hits: list[tuple[str, int, int] | None],
                       labels: _Labels) -> list[list[int]]:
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
        adjacent = a == prev_end + 1 and keys[prev_end] not in _NEGATIONS and keys[a] not in _POSSESSIVES
        if prev_label is not None and label != prev_label and not adjacent:
            lo = cuts[-1] if cuts else piece[0]
            c = a
            while c - 1 > max(lo, prev_end) and keys[c - 1] in _WALKBACK:
                c -= 1
            left = keys[lo:c]
            right = keys[c:piece[-1] + 1]
            if c > lo and len(right) >= MIN_GESTURE_SPLIT_WORDS \
                    and any(not _is_function(k) for k in left) and any(not _is_function(k) for k in right):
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
    preferred = [p for p in allowed if 2 <= p < len(piece) - 1 and keys[piece[p]] in _CONJUNCTIONS | _PREPOSITIONS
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
        particle = any(keys[i] in _PREPOSITIONS for i in seg[k:])
        if seg[-1] not in forced and k > 0 and not particle:
            out[j + 1] = seg[k:] + out[j + 1]
            out[j] = seg[:k]
            j += 1
        else:
            out[j] = seg + out.pop(j + 1)
    return out


def _segment_indices(toks: list[_Tok], vocab: _Vocabulary, labels: _Labels) -> list[list[int]]:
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
    contexts = _sentence_contexts(toks)
    out = []
    for ph in phrases:
        out += _split_phrase(ph, toks, vocab, labels, contexts[ph[0]])
    keys = [t.key for t in toks]
    out = _fix_ends(out, keys, forced, sentence_ends)
    final = []
    for seg in out:
        final += _split_long(seg, keys)
    return final


def _sentence_contexts(toks: list[_Tok]) -> list[frozenset[str]]:
    """Per token: the words and bigrams ("see you") of its sentence (for :func:`depicts`)."""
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


class _Labels:
    """Which labels are beats (from a label -> gesture type mapping)."""

    def __init__(self, types: Mapping[str, str] | None):
        self.types = dict(DEFAULT_TYPES if types is None else types)

    def is_beat(self, label: str) -> bool:
        return label == FALLBACK_LABEL or self.types.get(label) == "beat"


def word_scores(words: Sequence[str], sentence_initial: Sequence[bool] | None = None,
                exclamation: bool = False, vocabulary: Mapping[str, Iterable[str]] | None = None,
                types: Mapping[str, str] | None = None, context: Iterable[str] | None = None
                ) -> tuple[list[float], list[float]]:
    """Importance scores of one segment's words (before scaling to alpha).

    Args:
        words: the segment's words, shape (n,).
        sentence_initial: whether each word starts a sentence (for the capitals rule).
        exclamation: the segment ends with "!".
        vocabulary: label -> words; default :data:`DEFAULT_VOCABULARY`.
        types: label -> gesture type (:data:`GESTURE_TYPES`); default :data:`DEFAULT_TYPES`.
        context: words and bigrams of the sentence, for the word senses (:func:`depicts`).

    Returns:
        ``(scores, lexical)``: full scores and the scores without the phrase-final
        boost, both shape (n,), >= 0.
    """
    vocab = _vocab(vocabulary)
    keys = [normalize_word(w) for w in words]
    n = len(words)
    initial = list(sentence_initial) if sentence_initial is not None else [i == 0 for i in range(n)]
    hits = _gesture_hits(keys, vocab, context)
    labels = _Labels(types)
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
        if hit is not None and not labels.is_beat(hit[0]) and not demonstrative_det:
            s += GESTURE_WORD_BOOST
            if k in GREETING_CUES and k not in ("come", "join", "thank", "thanks"):
                s += GREETING_BOOST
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


def _gesture_hits(keys: Sequence[str], vocab: _Vocabulary, context: Iterable[str] | None = None,
                  senses: bool = True) -> list[tuple[str, int, int] | None]:
    """Per word: (label, phrase_start, phrase_end inclusive) of the vocabulary entry covering it.

    With ``senses`` an entry used outside its depictive sense (:func:`depicts`) is no hit.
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


def script_from_text(text: str, vocabulary: Mapping[str, Iterable[str]] | None = None,
                     types: Mapping[str, str] | None = None) -> Script:
    """Script a text offline (deterministic: same text and vocabulary -> same script).

    Args:
        text: what the robot will say.
        vocabulary: gesture label -> words/phrases that retrieve it (synonyms and
            tags, e.g. from the gesture library); default :data:`DEFAULT_VOCABULARY`.
            A word retrieving no label gets :data:`FALLBACK_LABEL` when salient.
        types: gesture label -> type (``beat``, ``deictic``, ``iconic``,
            ``metaphoric``); beats never take an affiliate. Default
            :data:`DEFAULT_TYPES`; a label it does not name is not a beat.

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
    toks = _tokens(text)
    if not toks:
        raise InputError("text", "", f"no words in {text[:60]!r}")
    vocab = _vocab(vocabulary)
    labels = _Labels(types)
    contexts = _sentence_contexts(toks)
    segments = []
    sentence_emotion: str | None = None
    for seg_idx in _segment_indices(toks, vocab, labels):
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
        hits = _gesture_hits(keys, vocab, context)
        cands = [i for i, h in enumerate(hits) if h is not None and not labels.is_beat(h[0])]
        best = max(range(len(words)), key=lambda i: (full[i], i))  # the prosodic peak; ties: the later word
        action: str | None = None
        emphasis: tuple[int, int] | None = None
        if cands or max(lex) >= MIN_GESTURE_SCORE:
            emphasis = _widen(best, keys, hits)
            # an unaccented subject pronoun ("we BUILT") is an affiliate only as the peak itself
            cands = [i for i in cands if keys[i] not in _SUBJECT_PRONOUNS or i == best]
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
        emotion = _emotion(keys, seg_text) or sentence_emotion or DEFAULT_EMOTION
        sentence_emotion = emotion if emotion != DEFAULT_EMOTION else sentence_emotion
        seg = Segment(text=seg_text, words=tuple(words), weights=weights, emphasis=emphasis, action=action,
                      emotion=emotion)
        segments.append(ground_segment(seg, vocabulary, types, senses=True, context=context,
                                       keep_emphasis=False))
    return Script(segments=tuple(segments))


# --------------------------------------------------------------------------- lexical affiliate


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
    if a == b and keys[a] in _NEGATIONS and a > 0 and keys[a - 1] in _AUXILIARIES:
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
        vocabulary: label -> words; default :data:`DEFAULT_VOCABULARY`.
        types: label -> gesture type; default :data:`DEFAULT_TYPES`.
        senses: only words used in their depictive sense count (:func:`depicts`); the
            offline scripter chose its gesture that way, an LLM chose its own sense.
        context: words and bigrams of the sentence, for ``senses``.
        keep_emphasis: an emphasized word that retrieves the action stays the stroke.
    """
    if segment.action is None or _Labels(types).is_beat(segment.action):
        return segment
    vocab = _vocab(vocabulary)
    keys = [normalize_word(w) for w in segment.words]
    hits = _gesture_hits(keys, vocab, context, senses=senses)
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
    weights = tuple(top if aff[0] <= i <= aff[1] and keys[i] not in _AUXILIARIES else w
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
    labels = _Labels(types)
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
