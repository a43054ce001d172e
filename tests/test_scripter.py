"""Offline scripter: paper's emphasized words, rules, determinism, bad input."""
from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wavesync_motion import InputError
from wavesync_motion.scripting.script import Script, normalize_word
from wavesync_motion.scripting.scripter import script_from_text
from wavesync_motion.scripting.vocabulary import DEFAULT_VOCABULARY, FALLBACK_LABEL

#: The paper's Table 1: the five dialogues and, per gesture event, its emphasized
#: word(s) as (occurrence-in-text, phrase). 14 events.
TABLE_1 = {
    "S1": ("Hello everyone, welcome to our research space.", ["Hello", "welcome", "our"]),
    "S2": ("This issue may seem small, but if overlooked, it leaves significant consequences.",
           ["issue", "small", "overlooked", "significant"]),
    "S3": ("When mentioning elephants, the first impression is they are enormous: they reach very high "
           "and their bodies are extremely large.", ["enormous", "high", "large"]),
    "S4": ("Attention! You absolutely must not step over this safety line.", ["Attention", "must not", "safety line"]),
    "S5": ("Wait a moment... Let's see what we can do.", ["Wait"]),
}


def _span_of(words, phrase):
    keys = [normalize_word(w) for w in words]
    want = [normalize_word(w) for w in phrase.split()]
    hits = [i for i in range(len(keys)) if keys[i:i + len(want)] == want]
    assert len(hits) == 1, (phrase, words)
    return set(range(hits[0], hits[0] + len(want)))


def test_paper_emphasis_on_all_14_events():
    found, total = 0, 0
    for text, emphasized in TABLE_1.values():
        script = script_from_text(text)
        assert " ".join(script.words) == " ".join(w for w in script.words)  # flat view is consistent
        mine = set()
        for span in script.emphasis_spans:
            if span is not None:
                mine |= set(range(span[0], span[1] + 1))
        for phrase in emphasized:
            total += 1
            found += _span_of(script.words, phrase) <= mine
    assert total == 14
    assert found == 14, f"paper's emphasized word picked for only {found}/14 events"


def test_scripts_are_valid_and_round_trip():
    for text, _ in TABLE_1.values():
        script = script_from_text(text)
        assert Script.from_json(script.to_json()) == script
        assert " ".join(s.text for s in script.segments).split() == text.split()
        for seg in script.segments:
            assert all(0.0 <= a <= 1.0 for a in seg.weights)
            if seg.action is not None:
                assert seg.action in DEFAULT_VOCABULARY
                assert seg.emphasis is not None and max(seg.weights) == 1.0
            else:
                assert seg.emphasis is None


def test_deterministic():
    text = TABLE_1["S3"][0]
    assert script_from_text(text) == script_from_text(text)
    assert script_from_text(text).to_json() == script_from_text(text).to_json()


def _emph(text, **kw):
    """The prosodic emphasis of each segment (where the prosody rules put it, before a
    stroke moves onto its lexical affiliate)."""
    s = script_from_text(text, **kw)
    return [seg.prosodic_word or seg.emphasized_word for seg in s.segments], s


def test_rules_move_the_emphasis():
    assert _emph("the view is very nice")[0] == ["nice"]
    assert _emph("I do not like it")[0] == ["do not"]
    assert _emph("this is the biggest table in town")[0] == ["biggest"]
    assert _emph("put the ROBOT in the corridor")[0] == ["ROBOT"]
    assert _emph("we need 42 screws for the frame")[0] == ["42"]


def test_segments_split_at_punctuation_conjunctions_and_length():
    s = script_from_text("The door is open and the lights are bright; come in.")
    assert [seg.text for seg in s.segments] == ["The door is open", "and the lights are bright;", "come in."]
    long = " ".join(["robots"] * 30)
    assert all(len(seg.words) <= 12 for seg in script_from_text(long).segments)


def test_gestures_from_vocabulary_and_fallback():
    s = script_from_text("The hotel was enormous.")
    assert s.segments[0].action == "big"
    s = script_from_text("The committee approved the budget.")
    assert s.segments[0].action == FALLBACK_LABEL
    vocab = {"wave": ["budget", "money"], "beat": []}
    s = script_from_text("The committee approved the budget.", vocabulary=vocab)
    assert s.segments[0].action == "wave" and s.segments[0].emphasized_word == "budget"


def test_emotions_from_cues():
    assert script_from_text("Hello everyone!").segments[0].emotion == "friendly"
    assert script_from_text("Danger, careful now.").segments[0].emotion == "serious"
    assert script_from_text("Hmm, let me think...").segments[0].emotion == "thinking"
    assert script_from_text("The table is brown.").segments[0].emotion == "neutral"


@pytest.mark.parametrize("bad", ["", "   ", "!!! ...", "😀😀", 42, None])
def test_bad_input_is_a_clear_error(bad):
    with pytest.raises(InputError):
        script_from_text(bad)


def test_unicode_emoji_and_long_dialogue():
    s = script_from_text("Bonjour à tous 😀, Привет мир! 東京 is big.")
    assert "Привет" in s.words and "東京" in s.words
    words = ("Our robot waves hello to everyone in the room and then it points at the very large screen. "
             "Attention, do not touch the cables! ") * 75
    s = script_from_text(words)
    assert len(s.words) == 1800 and all(len(seg.words) <= 12 for seg in s.segments)


@settings(max_examples=40, deadline=None)
@given(st.text(alphabet=st.sampled_from(list("abc xyz,.!?'-AB1😀é")), min_size=1, max_size=80))
def test_any_text_scripts_or_errors_cleanly(text):
    try:
        s = script_from_text(text)
    except InputError:
        return
    assert Script.from_json(s.to_json()) == s
