"""Semantic grounding: strokes on the lexical affiliate, phrase segments, word senses,
the LLM path's check, and the labeled sentences as a regression (docs/semantic.md)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from wavesync_motion import _paths
from wavesync_motion.checks.semantic import grounding_stats, labeled_stats, library_lexicon, paper_emphases
from wavesync_motion.gestures.store import GestureLibrary
from wavesync_motion.scripting.grounding import ground_script, ground_segment, grounding_notes
from wavesync_motion.scripting.script import Script, Segment, normalize_word
from wavesync_motion.scripting.scripter import script_from_text
from wavesync_motion.scripting.segmentation import NO_END_WORDS
from wavesync_motion.scripting.senses import depicts
from wavesync_motion.scripting.vocabulary import DEFAULT_TYPES, DEFAULT_VOCABULARY

LABELED = Path(__file__).parent / "data" / "semantic_sentences.json"

#: Regression thresholds on the labeled set (docs/semantic.md has the measured values).
MIN_AFFILIATE_RATE = 0.95
MIN_SEGMENTATION_ACCURACY = 0.85
MIN_GESTURE_ACCURACY = 0.80


@pytest.fixture(scope="module")
def library():
    return GestureLibrary.default("g1")


@pytest.fixture(scope="module")
def lexicon(library):
    return library_lexicon(library)


def _segments(text, lexicon=None):
    s = script_from_text(text, *(lexicon or ()))
    return [(seg.text, seg.emphasized_word, seg.action) for seg in s.segments], s


def test_default_vocabulary_is_the_shipped_library(library, lexicon):
    vocabulary, types = lexicon
    assert {k: list(v) for k, v in DEFAULT_VOCABULARY.items()} == vocabulary
    assert dict(DEFAULT_TYPES) == types


def test_iconic_stroke_on_the_word_that_chose_it():
    segs, s = _segments("We built a small robot with big ideas.")
    small = next(seg for seg in s.segments if seg.action == "small")
    assert small.emphasized_word == "small" and small.affiliate_word == "small"
    # the prosody alone peaked elsewhere ("robot", phrase-final): recorded, not used
    assert small.prosodic_word is not None and small.prosodic_word != "small"
    assert small.weights[small.words.index("small")] == 1.0


def test_deictic_on_the_pronoun_and_phrase_affiliates_narrowed_to_the_retrieving_word(library):
    segs, s = _segments("Good morning, and thank you all for coming today.")
    assert segs[0] == ("Good morning,", "Good morning", "hello")
    assert segs[1][2] == "everyone"
    # "you all" would be retrieved as "you" (labels first): the stroke is on "all"
    assert library.find(segs[1][1])[0].label == "everyone"


def test_beat_rather_than_a_wrong_gesture():
    segs, _ = _segments("First, open the lid; then, slowly pour the water in.")
    lid = next(x for x in segs if "lid" in x[0])
    assert lid[2] == "beat"                      # "open" a lid is no welcome
    segs, _ = _segments("Please sit down.")
    assert segs[0][2] == "beat"                  # "please" outside a greeting
    segs, _ = _segments("Please come in, you are welcome here.")
    assert any(a == "welcome" for _, _, a in segs)
    segs, _ = _segments("It is really great to see you again.")
    assert all(a != "big" for _, _, a in segs)   # "great" is "very good"


@pytest.mark.parametrize("text, index, expect", [
    ("I think that we should go", 2, False),      # complementizer
    ("look at that", 2, True),
    ("there is a cat", 0, False),                 # existential
    ("put it over there", 3, True),
    ("see you tomorrow", 0, False),
    ("look at the tower", 0, True),
    ("it looks good", 1, False),
    ("set up the table", 1, False),
    ("lift it up to the shelf", 2, True),
    ("up to five people", 0, False),
    ("around 5 pm", 0, False),
    ("walk around the table", 1, True),
    ("all the time", 0, False),
    ("thank you all", 2, True),
    ("at this point", 2, False),
    ("point at the door", 0, True),
    ("i missed you", 1, False),
    ("five minutes", 1, False),
])
def test_word_senses(text, index, expect):
    keys = [normalize_word(w) for w in text.split()]
    assert depicts(keys, index) is expect


def test_greeting_words_need_a_greeting():
    assert not depicts(["please", "sit", "down"], 0)
    assert depicts(["please", "come", "in"], 0)
    assert depicts(["glad", "to", "see", "you"], 0)


def test_subject_pronouns_do_not_take_the_stroke_from_the_peak():
    segs, _ = _segments("We sold three hundred tickets.")
    assert segs[0][2] == "beat" and segs[0][1] != "We"


@pytest.mark.parametrize("text", [
    "We built a small robot with big ideas.",
    "It is really great to see you again.",
    "Look at the tall tower over there, and then wave to them.",
    "Could you hand me that red box, the one next to you?",
    "Sit down and relax, because the show starts in a minute.",
    "Walk past the big door and around the small table to the very end of the corridor.",
    "My friend and I went to the market, and we bought apples, pears and a melon for the kids.",
])
def test_segments_never_end_on_a_function_word(text):
    s = script_from_text(text)
    for seg in s.segments[:-1]:
        assert normalize_word(seg.words[-1]) not in NO_END_WORDS, [x.text for x in s.segments]


def test_long_phrases_are_cut_where_no_function_word_ends_them():
    text = ("the robot with the long arm went along the corridor of the old building towards the door of the "
            "laboratory at the end of the hall")
    s = script_from_text(text)
    assert len(s.segments) > 1 and all(len(seg.words) <= 12 for seg in s.segments)
    assert all(normalize_word(seg.words[-1]) not in NO_END_WORDS for seg in s.segments[:-1])


def test_a_sentence_end_is_never_merged_over():
    s = script_from_text("Come in. Sit down.")
    assert [seg.text for seg in s.segments] == ["Come in.", "Sit down."]


def test_script_json_records_affiliate_and_prosodic_emphasis_and_round_trips():
    s = script_from_text("We built a small robot with big ideas.")
    doc = s.to_json()
    small = next(e for e in doc["sequence"] if e["body_language"]["action"] == "small")
    assert small["affiliate"] == "small" and small["emphasized_word"] == "small"
    assert "prosodic_emphasis" in small
    assert Script.from_json(json.loads(json.dumps(doc))) == s
    # an older file without the new keys reads as before
    for e in doc["sequence"]:
        e.pop("affiliate", None)
        e.pop("prosodic_emphasis", None)
    old = Script.from_json(doc)
    assert all(seg.affiliate is None and seg.prosodic_emphasis is None for seg in old.segments)


def _seg(text, emphasized, action, weights=None):
    words = tuple(text.rstrip(".,!?").split())
    weights = weights or tuple(0.5 for _ in words)
    i = words.index(emphasized)
    return Segment(text=text, words=words, weights=weights, emphasis=(i, i), action=action)


def test_llm_action_off_its_word_moves_to_the_affiliate():
    seg = _seg("a small robot with ideas.", "robot", "small", (0.1, 0.6, 1.0, 0.1, 0.7))
    out = ground_segment(seg)
    assert out.emphasized_word == "small" and out.affiliate_word == "small" and out.prosodic_word == "robot"
    assert out.weights[1] == 1.0
    notes = grounding_notes(Script(segments=(out,)))
    assert len(notes) == 1 and "moved from 'robot'" in notes[0] and "'small'" in notes[0]


def test_llm_action_that_no_word_names_is_kept_and_flagged():
    seg = _seg("the committee approved the budget.", "budget", "big")
    out = ground_segment(seg)
    assert out.emphasis == seg.emphasis and out.action == "big" and out.affiliate is None
    notes = grounding_notes(Script(segments=(out,)))
    assert len(notes) == 1 and "kept" in notes[0]


def test_llm_action_on_its_word_and_beats_are_left_alone():
    seg = _seg("it is huge.", "huge", "big")
    out = ground_segment(seg)
    assert out.emphasis == seg.emphasis and out.affiliate_word == "huge" and out.prosodic_emphasis is None
    beat = _seg("the committee approved the budget.", "budget", "beat")
    assert ground_segment(beat) == beat
    script = Script(segments=(out, beat))
    assert ground_script(script) == script and grounding_notes(script) == []


def test_labeled_sentences_regression(library, lexicon):
    doc = json.loads(LABELED.read_text(encoding="utf-8"))
    sentences = doc["sentences"]
    assert len(sentences) >= 80
    cats = {s["category"] for s in sentences}
    assert {"deictic", "iconic", "metaphoric", "beat", "greeting", "negation", "list", "question", "number",
            "command"} <= cats
    ls, scripts = labeled_stats(doc, *lexicon)
    gs = grounding_stats(scripts, library)
    assert gs.affiliate_rate >= MIN_AFFILIATE_RATE, gs.misses
    assert gs.no_end_violations == 0
    assert ls.segmentation_accuracy >= MIN_SEGMENTATION_ACCURACY, ls.errors
    assert ls.gesture_accuracy >= MIN_GESTURE_ACCURACY, ls.errors


def test_paper_scenes_separately(library, lexicon):
    scenes = sorted(_paths.data_dir("scenarios").glob("s*.json"))
    for lex in (lexicon, (None, None)):
        found, total, scripts = paper_emphases(scenes, *lex)
        assert (found, total) == (14, 14)
        gs = grounding_stats(scripts, library)
        assert gs.affiliate_rate >= MIN_AFFILIATE_RATE and gs.no_end_violations == 0


def test_report_command_runs(capsys):
    from wavesync_motion.checks.semantic import main

    assert main([]) == 0
    out = capsys.readouterr().out
    assert "labeled set (" in out and "paper's scenes S1-S5: emphases 14/14" in out


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
