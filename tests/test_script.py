"""Script schema: round trip with the scene files, validation naming the field."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wavesync_motion import InputError
from wavesync_motion.scripting.script import DEFAULT_WEIGHT, Script, Segment, normalize_word, tokenize

#: Two of the paper authors' scene files (S4, S5), verbatim; the shared folder's
#: five are tested too when present.
INLINE_SCENES = {
    "s4": '''{"scenario": "S4", "function": "Warning", "sequence": [
 {"text": "Attention!", "emphasized_word": "Attention", "word_importance": {"attention": 1.0}, "body_language": {"action": "attention"}, "emotion": "serious"},
 {"text": "You absolutely must not step over", "emphasized_word": "must not", "word_importance": {"you": 0.4, "absolutely": 0.8, "must": 0.9, "not": 1.0, "step": 0.6, "over": 0.4}, "body_language": {"action": "no"}, "emotion": "serious"},
 {"text": "this safety line.", "emphasized_word": "safety line", "word_importance": {"this": 0.6, "safety": 1.0, "line": 0.9}, "body_language": {"action": "safety_line"}, "emotion": "serious"}
]}''',
    "s5": '''{"scenario": "S5", "function": "Thinking", "sequence": [
 {"text": "Wait a moment...", "emphasized_word": "Wait", "word_importance": {"wait": 1.0, "a": 0.1, "moment": 0.5}, "body_language": {"action": "wait"}, "emotion": "thinking"},
 {"text": "Let's see what we can do.", "emphasized_word": null, "word_importance": {"let's": 0.3, "see": 0.5, "what": 0.3, "we": 0.2, "can": 0.2, "do": 0.4}, "body_language": {"action": null}, "emotion": "thinking"}
]}''',
}
SHARED = Path(os.environ.get("WAVESYNC_SCENARIOS", Path(__file__).resolve().parents[1] / "scenarios"))
SCENARIOS = sorted(SHARED.glob("s*.json")) if SHARED.is_dir() else []


@pytest.fixture(params=sorted(INLINE_SCENES))
def scene_file(request, tmp_path):
    p = tmp_path / f"{request.param}.json"
    p.write_text(INLINE_SCENES[request.param])
    return p


def seg(**kw):
    base = {"text": "Hello everyone,", "emphasized_word": "Hello", "word_importance": {"hello": 1.0, "everyone": 0.4},
            "body_language": {"action": "hello"}, "emotion": "friendly"}
    base.update(kw)
    return {"sequence": [base]}


def test_inline_scene_files_round_trip(scene_file):
    test_scene_files_round_trip(scene_file)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_scene_files_round_trip(path):
    obj = json.loads(path.read_text())
    script = Script.from_json(path)
    assert script.to_json() == obj
    assert Script.from_json(script.to_json()) == script
    assert len(script.words) == len(script.weights) == len(script.segment_of_word)


def test_phrase_emphasis_and_null_action():
    s4 = Script.from_json({"sequence": [
        {"text": "You absolutely must not step over", "emphasized_word": "must not",
         "word_importance": {"must": 0.9, "not": 1.0}, "body_language": {"action": "no"}, "emotion": "serious"},
        {"text": "Let's see.", "emphasized_word": None, "word_importance": {"let's": 0.3},
         "body_language": {"action": None}, "emotion": "thinking"}]})
    assert s4.segments[0].emphasis == (2, 3)
    assert s4.segments[1].emphasis is None and s4.segments[1].action is None
    assert s4.emphasis_spans == ((2, 3), None)
    assert s4.segment_of_word == (0,) * 6 + (1, 1)
    assert s4.segments[0].weights[0] == DEFAULT_WEIGHT  # "You" not listed


def test_case_and_punctuation_insensitive_matching():
    s = Script.from_json(seg(text="HELLO, Everyone!", emphasized_word="hello!", word_importance={"Hello,": 0.9}))
    assert s.segments[0].emphasis == (0, 0)
    assert s.segments[0].weights == (0.9, DEFAULT_WEIGHT)
    assert s.segments[0].words == ("HELLO", "Everyone")


def test_repeated_words_by_position(tmp_path):
    p = tmp_path / "dup.json"
    p.write_text('{"sequence": [{"text": "this and this", "emphasized_word": "this", '
                 '"word_importance": {"this": 0.2, "and": 0.1, "this": 0.9}, '
                 '"body_language": {"action": "that"}, "emotion": "neutral"}]}')
    s = Script.from_json(p)
    assert s.segments[0].weights == (0.2, 0.1, 0.9)
    assert s.segments[0].emphasis == (2, 2)  # the heavier occurrence, not the first
    back = s.to_json()
    assert isinstance(back["sequence"][0]["word_importance"], list)  # positional pairs form
    assert back["sequence"][0]["emphasized_index"] == 2
    assert Script.from_json(back) == s
    # a key given once applies to every occurrence
    s2 = Script.from_json(seg(text="no no no", emphasized_word="no", word_importance={"no": 0.7}))
    assert s2.segments[0].weights == (0.7, 0.7, 0.7)


@pytest.mark.parametrize("obj, field", [
    (seg(word_importance={"hello": 1.5}), 'sequence[0].word_importance["hello"]'),
    (seg(word_importance={"hello": -0.1}), 'sequence[0].word_importance["hello"]'),
    (seg(word_importance={"hello": "high"}), 'sequence[0].word_importance["hello"]'),
    (seg(word_importance={"hello": True}), 'sequence[0].word_importance["hello"]'),
    (seg(word_importance={"foo": 0.5}), 'sequence[0].word_importance["foo"]'),
    (seg(emphasized_word="goodbye"), "sequence[0].emphasized_word"),
    (seg(emphasized_word=3), "sequence[0].emphasized_word"),
    (seg(text=""), "sequence[0].text"),
    (seg(text="!!! ..."), "sequence[0].text"),
    (seg(text=42), "sequence[0].text"),
    (seg(body_language="hello"), "sequence[0].body_language"),
    (seg(body_language={"action": 1}), "sequence[0].body_language.action"),
    (seg(emotion=[]), "sequence[0].emotion"),
    (seg(word_importance=[1, 2]), "sequence[0].word_importance[0]"),
    ({"sequence": []}, "sequence"),
    ({"sequence": "hello"}, "sequence"),
    ({"sequence": [3]}, "sequence[0]"),
])
def test_validation_names_the_field(obj, field):
    with pytest.raises(InputError) as err:
        Script.from_json(obj, source="x.json")
    assert err.value.field == field
    assert str(err.value).startswith(f"x.json: {field}: ")
    assert "\n" not in str(err.value)


def test_second_segment_index_in_error():
    obj = seg()
    obj["sequence"].append(dict(obj["sequence"][0], word_importance={"foo": 0.3}))
    with pytest.raises(InputError, match=r'sequence\[1\]\.word_importance\["foo"\]'):
        Script.from_json(obj)


def test_truncated_and_missing_files(tmp_path):
    p = tmp_path / "t.json"
    p.write_text('{"sequence": [{"text": "Hel')
    with pytest.raises(InputError, match="invalid JSON"):
        Script.from_json(p)
    with pytest.raises(InputError, match="cannot read"):
        Script.from_json(tmp_path / "missing.json")
    with pytest.raises(InputError, match="expected an object"):
        Script.from_json([1, 2])


def test_tokenize_and_normalize():
    assert [t[0] for t in tokenize("Let’s see: 1,800 well-known cats… 😀 ok")] == \
        ["Let’s", "see", "1,800", "well-known", "cats", "ok"]
    text = "Hi, there!"
    assert all(text[s:e] == w for w, s, e in tokenize(text))
    assert normalize_word("Everyone,") == "everyone"
    assert normalize_word("LET’S") == "let's"


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["alpha", "beta", "gamma", "delta"]),
                          st.floats(0, 1, allow_nan=False)), min_size=1, max_size=8))
def test_round_trip_random_segments(words_weights):
    words = tuple(w for w, _ in words_weights)
    weights = tuple(a for _, a in words_weights)
    segment = Segment(text=" ".join(words) + ".", words=words, weights=weights, emphasis=(len(words) - 1,) * 2,
                      action="beat", emotion="neutral")
    script = Script((segment,))
    again = Script.from_json(json.loads(json.dumps(script.to_json())))
    assert again == script


@pytest.mark.parametrize("kwargs, field", [
    (dict(words=()), "words"),
    (dict(weights=(0.5,)), "weights"),
    (dict(weights=(0.5, 1.5)), "weights[1]"),
    (dict(emphasis=(1, 2)), "emphasis"),
])
def test_segment_constructor_raises_input_error(kwargs, field):
    """Built in Python, a bad segment names itself and the field; still a ValueError."""
    args = {**dict(text="Hello there", words=("Hello", "there"), weights=(0.5, 0.5)), **kwargs}
    with pytest.raises(InputError) as err:
        Segment(**args)
    assert err.value.field == field and err.value.source == "segment 'Hello there'"
    assert isinstance(err.value, ValueError)


def test_empty_script_raises_input_error():
    with pytest.raises(InputError, match="script: segments: "):
        Script(segments=())
