"""Closed-class English words of the offline scripter, by class (lower-case keys).

The classes (determiners, pronouns, prepositions, conjunctions, auxiliaries,
intensifiers, negations, number words, subject pronouns) are shared by its rules:
segment cuts (:mod:`~wavesync_motion.scripting.segmentation`), importance scores
(:mod:`~wavesync_motion.scripting.importance`), word senses
(:mod:`~wavesync_motion.scripting.senses`) and the lexical affiliate
(:mod:`~wavesync_motion.scripting.grounding`). A word set that one rule alone uses
lives with that rule.
"""
from __future__ import annotations

__all__ = ["AUXILIARIES", "CONJUNCTIONS", "DETERMINERS", "FUNCTION_WORDS", "INTENSIFIERS", "NEGATIONS",
           "NUMBER_WORDS", "PREPOSITIONS", "SUBJECT_PRONOUNS", "is_function_word"]

DETERMINERS = set("the a an this that these those my your his her its our their some any every each "
                  "no another such what which whose".split())
_PRONOUNS = set("i me you he him she it we us they them myself yourself itself themselves one "
                "mine yours ours theirs hers who whom".split())
PREPOSITIONS = set("to of in on at by for with from over under about into onto through between after "
                   "before during without within against along among around behind beyond near off "
                   "out up down upon than like as via".split())
CONJUNCTIONS = set("and but or nor so yet because although though while whereas unless if when whenever "
                   "since until then".split())
AUXILIARIES = set("am is are was were be been being have has had having do does did will would shall "
                  "should can could may might must seem seems seemed become becomes became 's 're 've "
                  "'ll 'd 'm".split())
_OTHER_FUNCTION = {"let's", "not", "there", "here", "just", "also", "too", "very", "all", "both", "how", "why",
                   "where", "now", "then", "s"}
FUNCTION_WORDS = frozenset(DETERMINERS | _PRONOUNS | PREPOSITIONS | CONJUNCTIONS | AUXILIARIES
                           | _OTHER_FUNCTION)
INTENSIFIERS = set("very extremely absolutely really so too incredibly totally completely highly truly "
                   "utterly especially particularly remarkably terribly awfully super quite".split())
NEGATIONS = set("not no never nothing none nobody nowhere neither nor cannot n't".split())
NUMBER_WORDS = set("zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen "
                   "fifteen sixteen seventeen eighteen nineteen twenty thirty forty fifty sixty seventy "
                   "eighty ninety hundred thousand million billion half twice double triple".split())
SUBJECT_PRONOUNS = {"i", "we", "they", "he", "she", "who"}


def is_function_word(key: str) -> bool:
    """Whether the normalized word ``key`` is closed-class (:data:`FUNCTION_WORDS`, or a "-n't" form)."""
    return key in FUNCTION_WORDS or key.endswith("n't")
