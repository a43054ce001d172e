"""Script words onto timed words: normalized sequence alignment, number words, interpolation.

:func:`align` gives every word of a script the time of the timed word(s) it
matches after normalization (Unicode, case, punctuation, contractions, numbers
written as digits or words, hyphen parts); unmatched runs share the gap between
their matched neighbours. Times are in seconds.
"""
from __future__ import annotations

import difflib
import logging
import re
import unicodedata
from collections.abc import Sequence

import numpy as np

from .._errors import InputError
from ..scripting.script import Script, normalize_word
from .timings import Timings
from .words import Word

__all__ = ["FUZZY_MATCH_RATIO", "MIN_ALIGNED_FRACTION", "align"]

log = logging.getLogger(__name__)

#: Fewest script words that must be found in the timings by :func:`align` (fraction).
MIN_ALIGNED_FRACTION = 0.8
#: Two words whose normalized spellings are at least this similar (difflib ratio)
#: count as a match inside a substituted stretch ("colour" / "color").
FUZZY_MATCH_RATIO = 0.75

_CONTRACTIONS = {"won't": ["will", "not"], "can't": ["can", "not"], "cannot": ["can", "not"],
                 "shan't": ["shall", "not"], "let's": ["let", "us"], "ain't": ["is", "not"]}
_SUFFIXES = (("n't", "not"), ("'re", "are"), ("'ve", "have"), ("'ll", "will"), ("'d", "would"), ("'m", "am"),
             ("'s", "'s"))
_NUMBER_WORDS = {w: str(i) for i, w in enumerate(
    "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen sixteen "
    "seventeen eighteen nineteen".split())}
_NUMBER_WORDS.update({w: str(10 * (i + 2)) for i, w in enumerate(
    "twenty thirty forty fifty sixty seventy eighty ninety".split())})
_NUMBER_WORDS.update({"hundred": "100", "thousand": "1000", "million": "1000000"})
_ORDINAL_WORDS = {w: i + 1 for i, w in enumerate(
    "first second third fourth fifth sixth seventh eighth ninth tenth eleventh twelfth thirteenth fourteenth "
    "fifteenth sixteenth seventeenth eighteenth nineteenth".split())}
_ORDINAL_WORDS.update({w: 10 * (i + 2) for i, w in enumerate(
    "twentieth thirtieth fortieth fiftieth sixtieth seventieth eightieth ninetieth".split())})
_ORDINAL_RE = re.compile(r"^(\d+)(?:st|nd|rd|th)$")
_SCALES = {"hundred": 100, "thousand": 1000, "million": 1000000}


def _number_value(parts: list[str]) -> tuple[int, bool] | None:
    """(value, ordinal) of number words such as ["forty", "two"] or ["twenty", "first"],
    or None when a part is not a number word."""
    total = current = 0
    ordinal = False
    for k, part in enumerate(parts):
        if part in _ORDINAL_WORDS and k == len(parts) - 1:
            current += _ORDINAL_WORDS[part]
            ordinal = True
        elif part in _SCALES:
            current = max(current, 1) * _SCALES[part]
            if _SCALES[part] >= 1000:
                total, current = total + current, 0
        elif part in _NUMBER_WORDS:
            current += int(_NUMBER_WORDS[part])
        else:
            return None
    return total + current, ordinal


def _number_token(value: int, ordinal: bool) -> str:
    """The one normalized form of a number: "42", or "21st"-style ordinals as "21th"."""
    return f"{value}th" if ordinal else str(value)


def _subtokens(word: str) -> list[str]:
    """Normalized pieces of a word for alignment: Unicode (accents dropped), case,
    punctuation, contractions ("don't" -> do, not), numbers ("1,800" -> 1800,
    "five" -> 5), hyphenated parts."""
    w = unicodedata.normalize("NFKD", normalize_word(word))
    w = "".join(ch for ch in w if not unicodedata.combining(ch))
    parts = [x for x in re.split(r"[-\s]+", w) if x]
    number = _number_value(parts) if parts else None
    if number is not None:                      # "forty-two" -> 42, "twenty-first" -> 21th
        return [_number_token(*number)]
    m = _ORDINAL_RE.match(w)
    if m:                                       # "21st" -> 21th, "2nd" -> 2th
        return [_number_token(int(m.group(1)), True)]
    out: list[str] = []
    for part in parts:
        if re.fullmatch(r"\d+(?:,\d{3})+(?:\.\d+)?", part):
            out.append(part.replace(",", ""))
            continue
        if part in _CONTRACTIONS:
            out += _CONTRACTIONS[part]
            continue
        for suffix, full in _SUFFIXES:
            if part.endswith(suffix) and len(part) > len(suffix):
                out += [part[:-len(suffix)], full]
                break
        else:
            out.append(_NUMBER_WORDS.get(part, part))
    return out or [w]


def align(script: Script | Sequence[str], timings: Timings) -> Timings:
    """Give every script word a time from ``timings``.

    Both word lists are normalized (:func:`_subtokens`) and aligned as sequences
    (longest matching blocks, then one-to-one fuzzy matches inside substituted
    stretches). A script word takes the span of the timed (sub)words it matched;
    runs of unmatched words share the gap between their matched neighbours in
    proportion to their length.

    Args:
        script: a :class:`Script` or a list of words.
        timings: timed words (e.g. from :func:`load_timings`).

    Returns:
        Timings with one entry per script word, in order, same ``stress_source``
        and ``sample_rate``.

    Raises:
        InputError: fewer than :data:`MIN_ALIGNED_FRACTION` of the script words
            matched; the message names the timings' file (:attr:`Timings.source`)
            and lists the unmatched words.
    """
    words = list(script.words if isinstance(script, Script) else script)
    if not words:
        raise InputError("script", "", "no words to align")
    source = timings.source or "timings"
    if not timings.words:
        raise InputError(source, "", "no timed words")
    a_sub, a_owner = [], []
    for i, w in enumerate(words):
        for sub in _subtokens(w):
            a_sub.append(sub)
            a_owner.append(i)
    b_sub, b_span = [], []
    for tw in timings.words:
        subs = _subtokens(tw.text)
        d = (tw.end_s - tw.start_s) / len(subs)
        for r, sub in enumerate(subs):
            b_sub.append(sub)
            b_span.append((tw.start_s + r * d, tw.start_s + (r + 1) * d, tw.stress_or_centre_s))
    pairs: list[tuple[int, int]] = []
    sm = difflib.SequenceMatcher(None, a_sub, b_sub, autojunk=False)
    for op, i1, i2, j1, j2 in sm.get_opcodes():
        if op == "equal":
            pairs += list(zip(range(i1, i2), range(j1, j2)))
        elif op == "replace" and i2 - i1 == j2 - j1:
            pairs += [(i, j) for i, j in zip(range(i1, i2), range(j1, j2))
                      if difflib.SequenceMatcher(None, a_sub[i], b_sub[j]).ratio() >= FUZZY_MATCH_RATIO]
    n = len(words)
    start = np.full(n, np.nan)
    end = np.full(n, np.nan)
    stress = np.full(n, np.nan)
    for ia, jb in pairs:
        i = a_owner[ia]
        s, e, tw_stress = b_span[jb]
        start[i] = s if np.isnan(start[i]) else min(start[i], s)
        end[i] = e if np.isnan(end[i]) else max(end[i], e)
        if s <= tw_stress <= e or np.isnan(stress[i]):
            stress[i] = tw_stress
    matched = ~np.isnan(start)
    n_matched = int(matched.sum())
    if n_matched < MIN_ALIGNED_FRACTION * n:
        missing = [words[i] for i in np.flatnonzero(~matched)]
        shown = ", ".join(repr(w) for w in missing[:20]) + (f", … ({len(missing)} in all)" if len(missing) > 20 else "")
        raise InputError(source, "words", f"only {n_matched} of {n} script words "
                                             f"({100 * n_matched / n:.0f}%, need {100 * MIN_ALIGNED_FRACTION:.0f}%) "
                                             f"were found in the timings; unmatched: {shown}")
    _interpolate_unmatched(words, start, end, matched)
    out = []
    for i in range(n):
        s, e = float(start[i]), float(max(end[i], start[i]))
        st = float(stress[i]) if matched[i] and s <= stress[i] <= e else 0.5 * (s + e)
        out.append(Word(s, e, stress_s=st, text=words[i]))
    if n_matched < n:
        log.info("align: %d of %d words interpolated", n - n_matched, n)
    return Timings(tuple(out), timings.stress_source, timings.sample_rate, timings.source)


def _interpolate_unmatched(words: list[str], start: np.ndarray, end: np.ndarray, matched: np.ndarray) -> None:
    """Fill NaN start/end of unmatched runs in place (see :func:`align`)."""
    n = len(words)
    # make matched spans monotone (alignment is monotone, spans may touch)
    idx = np.flatnonzero(matched)
    avg = float(np.mean(end[idx] - start[idx])) if len(idx) else 0.3
    i = 0
    while i < n:
        if matched[i]:
            i += 1
            continue
        k = i
        while k < n and not matched[k]:
            k += 1
        lens = np.array([max(len(w), 1) for w in words[i:k]], dtype=float)
        if i > 0 and k < n:
            lo, hi = end[i - 1], max(start[k], end[i - 1])
        elif k < n:  # leading run
            hi = start[k]
            lo = max(0.0, hi - avg * (k - i))
        else:  # trailing run
            lo = end[i - 1]
            hi = lo + avg * (k - i)
        edges = lo + (hi - lo) * np.concatenate([[0.0], np.cumsum(lens) / lens.sum()])
        start[i:k], end[i:k] = edges[:-1], edges[1:]
        i = k
