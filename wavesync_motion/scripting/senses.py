"""Word senses: a library word retrieves its gesture only where it depicts it.

A gesture library lists synonyms and tags per label; many of them have an everyday
sense the gesture does not show ("great" as "very good", "that" as a conjunction,
"look" not towards anything). :func:`depicts` tells the depictive use from the
others with the rules of ``docs/semantic.md``; both the offline scripter's gesture
choice and the lexical-affiliate check (with ``senses``) use it.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

from .word_classes import DETERMINERS, INTENSIFIERS, NUMBER_WORDS, SUBJECT_PRONOUNS, is_function_word

__all__ = ["GREETING_CUES", "NON_DEPICTIVE", "depicts"]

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
        if nxt in SUBJECT_PRONOUNS | {"you", "it", "the", "a", "an", "this", "my", "your", "our", "their"}:
            return False
        if prev in _CLAUSE_INTRODUCERS:
            return False
        return not (prev and not is_function_word(prev) and nxt in _BE_FORMS)  # "the box that is red"
    if k == "there":
        return nxt not in _BE_FORMS and nxt not in {"'s", "is", "are"} or prev in {"over", "up", "down", "out", "in"}
    if k == "see":
        return nxt not in {"you", "ya"}
    if k in ("look", "looks", "looking"):
        return nxt in _LOOK_TARGETS or nxt == ""
    if k == "up":
        after = keys[i + 2] if i + 2 < len(keys) else ""
        return prev not in _PARTICLE_VERBS and not (nxt == "to" and (after[:1].isdigit() or after in NUMBER_WORDS
                                                                        or after in _PRONOUN_OBJECTS | {"now"}))
    if k == "minute":
        return prev in INTENSIFIERS
    if k == "around":
        return not (nxt[:1].isdigit() or nxt in NUMBER_WORDS or nxt in {"noon", "midnight"})
    if k == "all":
        return prev in {"you", "y'all", "hi", "hello", "hey", "thanks", "everyone"} or nxt == "of" or nxt == "you"
    if k in _VERB_GESTURES:  # "point at" is a gesture, "the point", "the show", "at present" are things
        return prev not in DETERMINERS and prev != "at"
    if k in ("miss", "missed", "misses"):
        return nxt not in _PRONOUN_OBJECTS
    return True
