"""Offline TTS timings, stress, imports, alignment, pause insertion, the speak command."""
from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wavesync_motion import InputError
from wavesync_motion.cli import main
from wavesync_motion.scripting.script import Script
from wavesync_motion.scripting.scripter import script_from_text
from wavesync_motion.speech import (
    Timings,
    Word,
    align,
    energy_stress,
    insert_pauses,
    load_timings,
    read_wav,
    synthesize,
    write_wav,
)

SENTENCE = "It leaves significant consequences."


@pytest.fixture(scope="module")
def speech():
    return synthesize(SENTENCE)


def test_words_are_timed_in_order(speech):
    tw = speech.timings.words
    assert [w.text for w in tw] == ["It", "leaves", "significant", "consequences"]
    assert speech.sample_rate == 22050 and speech.audio.dtype == np.int16 and speech.audio.ndim == 1
    for a, b in zip(tw, tw[1:]):
        assert a.start_s <= a.end_s <= b.start_s + 1e-9
    assert tw[-1].end_s <= speech.duration_s
    assert all(w.start_s <= w.stress_s <= w.end_s for w in tw)
    assert speech.timings.stress_source == "espeak-phonemes"


def test_word_ends_at_last_loud_sample(speech):
    a = np.abs(speech.audio.astype(int))
    sr = speech.sample_rate
    last = speech.timings.words[-1]
    tail = a[int(round(last.end_s * sr)) + 1:]
    assert tail.size == 0 or tail.max() <= 0.01 * a.max() + 1  # silence after the last word
    assert a[int(round(last.end_s * sr)) - 1] > 0.01 * a.max()


def test_stress_is_on_the_accented_syllable(speech):
    sig = speech.timings.words[2]  # sig-NI-fi-cant: stress in the first half, after the start
    assert sig.start_s + 0.15 < sig.stress_s < sig.centre_s


def test_deterministic_within_2ms():
    a, b = synthesize(SENTENCE).timings, synthesize(SENTENCE).timings
    for x, y in zip(a.words, b.words):
        assert abs(x.start_s - y.start_s) <= 0.002 and abs(x.end_s - y.end_s) <= 0.002


def test_rate_and_voice():
    slow = synthesize(SENTENCE, rate_wpm=120)
    fast = synthesize(SENTENCE, rate_wpm=300)
    assert fast.duration_s < 0.7 * slow.duration_s
    assert len(synthesize(SENTENCE, voice="en-us").timings.words) == 4
    with pytest.raises(InputError, match="voice"):
        synthesize(SENTENCE, voice="klingon-xx")
    with pytest.raises(InputError, match="rate"):
        synthesize(SENTENCE, rate_wpm=5)


def test_script_words_get_one_timing_each():
    script = script_from_text("Hello everyone, welcome to our research space.")
    sp = synthesize(script)
    assert [w.text for w in sp.timings.words] == list(script.words)


def test_chunked_long_text_keeps_every_word():
    text = " ".join(f"Sentence number {i} is here." for i in range(40))
    sp = synthesize(text, max_chunk_chars=120)
    n_words = 5 * 40
    assert len(sp.timings.words) == n_words
    starts = sp.timings.starts
    assert np.all(np.diff(starts) > 0)
    assert sp.timings.words[-1].end_s <= sp.duration_s + 1e-9


def test_emoji_dropped_with_warning_and_non_latin_spoken(caplog):
    with caplog.at_level(logging.WARNING, logger="wavesync_motion.speech"):
        sp = synthesize("Hello 😀 world. Привет мир, 東京!")
    assert "unspeakable" in caplog.text
    assert [w.text for w in sp.timings.words] == ["Hello", "world", "Привет", "мир", "東京"]
    assert np.all(np.diff(sp.timings.starts) > 0)
    for bad in ["", "😀 🎉", "...", 3]:
        with pytest.raises(InputError):
            synthesize(bad)


# ---------------------------------------------------------------- imports
def test_whisper_json_and_plain_formats(tmp_path):
    whisper = {"text": " Hello everyone.", "segments": [
        {"id": 0, "start": 0.0, "end": 1.2, "text": " Hello everyone.",
         "words": [{"word": " Hello", "start": 0.1, "end": 0.5, "probability": 0.9},
                   {"word": " everyone.", "start": 0.55, "end": 1.1, "probability": 0.8}]}]}
    p = tmp_path / "w.json"
    p.write_text(json.dumps(whisper))
    t = load_timings(p)
    assert [w.text for w in t.words] == ["Hello", "everyone"]
    assert t.words[1].start_s == 0.55 and t.stress_source == "center" and t.words[0].stress_s == pytest.approx(0.3)
    # whisper-timestamped uses "text"
    wt = {"segments": [{"words": [{"text": "Hi", "start": 0.0, "end": 0.3, "confidence": 0.9}]}]}
    p.write_text(json.dumps(wt))
    assert load_timings(p).words[0].text == "Hi"
    p.write_text(json.dumps([{"word": "a", "start": 0, "end": 0.2}, {"word": "b", "start": 0.2, "end": 0.4}]))
    assert len(load_timings(p).words) == 2
    c = tmp_path / "t.csv"
    c.write_text("word,start,end\nhello,0.0,0.4\nthere,0.45,0.9\n")
    assert load_timings(c).words[1] == Word(0.45, 0.9, stress_s=0.675, text="there")


@pytest.mark.parametrize("content, field", [
    ('{"segments": [{"words": [{"word": "a", "start": 0.5, "end": 0.2}]}]}', "segments[0].words[0].end"),
    ('{"segments": [{"words": [{"word": "a", "start": "x", "end": 0.2}]}]}', "segments[0].words[0].start"),
    ('{"segments": [{"text": "no words"}]}', "segments[0].words"),
    ('[{"word": 3, "start": 0, "end": 1}]', "[0].word"),
    ('{"segments": [{"words": [{"word": "a", "start": 0', ""),
    ('[]', ""),
])
def test_bad_timing_files(tmp_path, content, field):
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(InputError) as err:
        load_timings(p)
    assert err.value.field == field


def test_timings_json_round_trip(tmp_path, speech):
    p = tmp_path / "timings.json"
    p.write_text(json.dumps(speech.timings.to_json()))
    back = load_timings(p)
    assert back.stress_source == "espeak-phonemes" and back.sample_rate == 22050
    for a, b in zip(back.words, speech.timings.words):
        assert a.text == b.text and abs(a.start_s - b.start_s) < 1e-6 and abs(a.stress_s - b.stress_s) < 1e-6


def test_energy_stress_finds_the_loud_part():
    sr = 16000
    audio = np.zeros(sr, dtype=np.int16)
    audio[12000:12800] = (8000 * np.sin(np.arange(800) * 0.3)).astype(np.int16)
    words = [Word(0.5, 0.95, stress_s=0.7, text="x")]
    (w,) = energy_stress(words, audio, sr)
    assert 0.75 <= w.stress_s <= 0.8


def test_wav_round_trip(tmp_path, speech):
    write_wav(tmp_path / "s.wav", speech.audio, speech.sample_rate)
    audio, sr = read_wav(tmp_path / "s.wav")
    assert sr == speech.sample_rate and np.array_equal(audio, speech.audio)


# ---------------------------------------------------------------- alignment
def _timed(words, dur=0.3, gap=0.05):
    return Timings(tuple(Word(i * (dur + gap), i * (dur + gap) + dur, stress_s=i * (dur + gap) + dur / 2, text=w)
                         for i, w in enumerate(words)))


def test_align_normalizes_and_interpolates():
    script = ["Hello", "everyone", "we", "don't", "have", "1,800", "CAFÉS", "today"]
    timed = _timed(["hello", "Everyone,", "we", "do", "not", "have", "1800", "cafés", "today."])
    out = align(script, timed)
    assert [w.text for w in out.words] == script
    d = out.words[3]  # don't <- "do" + "not"
    assert d.start_s == pytest.approx(timed.words[3].start_s) and d.end_s == pytest.approx(timed.words[4].end_s)
    # an unmatched word in the middle is interpolated between its neighbours
    out = align(["one", "two", "zzz", "four", "five", "six"], _timed(["one", "two", "three", "four", "five", "six"]))
    assert out.words[1].end_s <= out.words[2].start_s <= out.words[2].end_s <= out.words[3].start_s


def test_align_refuses_below_80_percent():
    with pytest.raises(InputError, match="unmatched: 'x', 'y'"):
        align(["a", "b", "c", "x", "y"], _timed(["a", "b", "c", "d", "e"]))


def test_align_tts_to_whisper_like_timings():
    script = Script.from_json({"sequence": [{"text": "Hello everyone, welcome to our research space.",
                                             "emphasized_word": None, "word_importance": {}}]})
    tts = synthesize(script).timings
    jittered = Timings(tuple(Word(w.start_s + 0.01, w.end_s + 0.01, stress_s=w.centre_s + 0.01,
                                  text=w.text.lower() + ",") for w in tts.words))
    out = align(script, jittered)
    np.testing.assert_allclose(out.starts, tts.starts + 0.01, atol=1e-9)


# ---------------------------------------------------------------- pauses
@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.floats(0, 0.5)), max_size=4))
def test_pause_insertion_round_trip(speech, delays):
    t, audio, sr = speech.timings, speech.audio, speech.sample_rate
    new_t, new_audio = insert_pauses(t, audio, sr, delays)
    per_word_s = np.zeros(len(t.words))
    for k, d in delays:
        per_word_s[k] += d  # same index: delays add up, then round to samples
    per_word = np.round(per_word_s * sr).astype(np.int64)
    shift = np.cumsum(per_word)
    assert len(new_audio) == len(audio) + per_word.sum()
    # timings shift by whole samples, exactly
    np.testing.assert_allclose(new_t.starts - t.starts, shift / sr, atol=1e-12)
    np.testing.assert_allclose(new_t.stresses - t.stresses, shift / sr, atol=1e-12)
    # removing the inserted zeros gives the original audio back, sample for sample
    from wavesync_motion.speech import pause_positions

    pos = pause_positions(t, len(audio), sr)
    keep = np.ones(len(new_audio), dtype=bool)
    offset = 0
    for k in range(len(t.words)):
        if per_word[k]:
            p = pos[k] + offset
            assert not new_audio[p:p + per_word[k]].any()
            keep[p:p + per_word[k]] = False
            offset += per_word[k]
    assert np.array_equal(new_audio[keep], audio)
    # every word's own samples moved with it
    for w0, w1 in zip(t.words, new_t.words):
        a0, a1 = round(w0.start_s * sr), round(w1.start_s * sr)
        n = round((w0.end_s - w0.start_s) * sr)
        assert np.array_equal(audio[a0:a0 + n], new_audio[a1:a1 + n])


def test_pause_input_validation(speech):
    t = speech.timings
    for bad in [[(9, 0.1)], [(-1, 0.1)], [(1, -0.1)], [(1, float("nan"))], [(1,)], [("a", 0.1)]]:
        with pytest.raises(InputError):
            insert_pauses(t, speech.audio, speech.sample_rate, bad)
    new_t, none = insert_pauses(t, None, None, {2: 0.25})
    assert none is None and new_t.words[2].start_s == pytest.approx(t.words[2].start_s + 0.25)
    assert new_t.words[1] == t.words[1]


# ---------------------------------------------------------------- command
def test_speak_command(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["speak", "Hello everyone, welcome.", "--out", str(out)]) == 0
    doc = json.loads((out / "timings.json").read_text())
    assert [w["word"] for w in doc["words"]] == ["Hello", "everyone", "welcome"]
    assert doc["sample_rate"] == 22050 and doc["stress_source"] == "espeak-phonemes"
    audio, sr = read_wav(out / "speech.wav")
    assert len(audio) / sr == pytest.approx(doc["audio_duration_s"], abs=1e-4)
    script = tmp_path / "s.json"
    script.write_text(json.dumps(script_from_text("Attention! Do not step over this line.").to_json()))
    assert main(["speak", "--script", str(script), "--out", str(out)]) == 0
    script.write_text('{"sequence": [{"text": "oops", "word_importance": {"oops": 7}}]}')
    assert main(["speak", "--script", str(script), "--out", str(out)]) == 2
    assert 'word_importance["oops"]' in capsys.readouterr().err
    assert main(["speak", "--out", str(out)]) == 2


def test_1800_word_dialogue_end_to_end():
    from wavesync_motion.planning.siw import SIW

    text = ("Our robot waves hello to everyone in the room and then it points at the very large screen. "
            "Attention, do not touch the cables! ") * 75
    script = script_from_text(text)
    sp = synthesize(script)
    assert len(sp.timings.words) == len(script.words) == 1800
    assert np.all(np.diff(sp.timings.starts) >= 0)
    wave = SIW.from_script(script, sp.timings)
    assert wave.segment_peak(len(script.segments) - 1) is not None


def test_transcribe_without_whisper_is_a_clear_error(tmp_path):
    import importlib.util

    from wavesync_motion import WavesyncError
    from wavesync_motion.speech import transcribe

    if importlib.util.find_spec("faster_whisper") or importlib.util.find_spec("whisper"):
        pytest.skip("a Whisper package is installed")
    with pytest.raises(WavesyncError, match="whisper"):
        transcribe(tmp_path / "x.wav")


def test_synthesis_is_a_pure_function_of_its_inputs():
    """eSpeak NG's pitch flutter state runs on across calls; without it the same text
    gives the same samples every time in one process, whatever was spoken before."""
    from wavesync_motion.speech import synthesize

    text = "Hello everyone, welcome to our research space."
    first = synthesize(text)
    synthesize("Something else entirely, to move any state along.")
    again = synthesize(text)
    assert np.array_equal(first.audio, again.audio)
    assert first.timings == again.timings


def test_loading_with_audio_keeps_phoneme_stress_and_checks_the_fit(tmp_path):
    from wavesync_motion import InputError
    from wavesync_motion._io import write_json_atomic
    from wavesync_motion.speech import load_timings, synthesize

    sp = synthesize("This is significant.")
    path = tmp_path / "timings.json"
    write_json_atomic(path, sp.timings.to_json())
    again = load_timings(path, sp.audio, sp.sample_rate)
    assert again.stress_source == "espeak-phonemes"
    assert [w.stress_s for w in again.words] == pytest.approx([w.stress_s for w in sp.timings.words], abs=1e-6)
    # a Whisper-like import (no stress) takes the energy peak from the audio
    plain = tmp_path / "plain.json"
    plain.write_text(json.dumps([{"word": w.text, "start": w.start_s, "end": w.end_s} for w in sp.timings.words]))
    assert load_timings(plain, sp.audio, sp.sample_rate).stress_source == "energy"
    # timings that run past the audio do not belong to it
    with pytest.raises(InputError, match="timings.json: words: the last word ends"):
        load_timings(path, sp.audio[: sp.sample_rate // 4], sp.sample_rate)


def test_alignment_matches_numbers_written_either_way():
    from wavesync_motion.speech import Timings, Word, align

    timed = Timings(tuple(Word(0.5 * i, 0.5 * i + 0.4, stress_s=0.5 * i + 0.1, text=w) for i, w in
                          enumerate(["it", "took", "forty-two", "days", "the", "second", "time"])))
    out = align(["It", "took", "42", "days", "the", "2nd", "time"], timed)
    assert [w.start_s for w in out.words] == [w.start_s for w in timed.words]   # all matched, none interpolated


def test_one_word_type_without_the_removed_aliases():
    import wavesync_motion as ws
    from wavesync_motion.planning import wavefront
    from wavesync_motion.speech import words

    assert ws.Word is ws.WordTiming is words.Word is wavefront.Word
    w = Word(0.2, 0.6, stress_s=0.3, text="hello")
    assert (w.text, w.start_s, w.end_s) == ("hello", 0.2, 0.6) and w.centre_s == pytest.approx(0.4)
    for removed in ("word", "start", "end", "center"):      # the short names are gone
        assert not hasattr(w, removed), removed
    assert Word(0.2, 0.6).stress_or_centre_s == w.centre_s
    assert Timings((Word(0.2, 0.6, text="a"),)).to_json()["words"][0]["stress_s"] == 0.4


def test_no_exported_name_is_shadowed_by_a_submodule():
    """``import wavesync_motion.speech.<module>`` sets a package attribute of that name."""
    import pkgutil

    import wavesync_motion.speech as speech_pkg

    modules = {m.name for m in pkgutil.iter_modules(speech_pkg.__path__)}
    assert modules and not modules & set(speech_pkg.__all__)


# --------------------------------------------------------------------------- synthesis from a fresh state

#: Texts that, in one long-lived eSpeak NG engine, came out differently depending on
#: what was spoken before (the casual scene alternated between two versions).
HISTORY_TEXTS = ("This issue may seem small, but if overlooked, it leaves significant consequences.",
                 "On your left, this is the science hall, and that tall building is the library.")


def test_synthesis_does_not_depend_on_what_was_spoken_before():
    first = [synthesize(t) for t in HISTORY_TEXTS]
    for before in ("Hello.", HISTORY_TEXTS[1], "A" * 300, HISTORY_TEXTS[0]):
        synthesize(before)
        for text, ref in zip(HISTORY_TEXTS, first):
            again = synthesize(text)
            assert np.array_equal(again.audio, ref.audio), (text, before)
            assert again.timings.words == ref.timings.words


def test_synthesis_in_a_forked_worker_equals_the_parent():
    from wavesync_motion._parallel import fork_map

    texts = list(HISTORY_TEXTS) * 2
    here = [synthesize(t).audio for t in texts]
    there = fork_map(lambda i: synthesize(texts[i]).audio, len(texts), n_workers=2, min_items_per_worker=1)
    assert all(np.array_equal(a, b) for a, b in zip(here, there))


def test_synthesis_falls_back_to_this_process_without_the_helper(monkeypatch):
    from wavesync_motion.speech import _espeak

    ref = synthesize(SENTENCE)
    monkeypatch.setattr(_espeak, "_zygote", lambda: None)
    inprocess = synthesize(SENTENCE)
    assert inprocess.sample_rate == ref.sample_rate
    assert [w.text for w in inprocess.timings.words] == [w.text for w in ref.timings.words]
    assert abs(len(inprocess.audio) - len(ref.audio)) < 0.01 * len(ref.audio)


def test_unknown_voice_is_reported_through_the_helper():
    with pytest.raises(InputError, match="voice"):
        synthesize(SENTENCE, voice="klingon-xx")
    assert len(synthesize(SENTENCE).timings.words) == 4     # the helper still serves


def test_a_helper_with_the_voice_set_speaks_as_the_plain_helper():
    """The voice is set once in a helper per voice and rate, before it forks: every text
    comes out as from the helper whose forks set the voice themselves, sample for sample."""
    from wavesync_motion.speech import _espeak

    texts = [*HISTORY_TEXTS, SENTENCE, "Wait a moment...", "It is 3.5 metres, isn't it?"]
    for voice, rate in (("en", 175), ("en-us", 150)):
        voiced = _espeak._voiced_zygote(voice, rate)
        plain = _espeak._zygote()
        assert voiced is not None and plain is not None and voiced is not plain
        for text in texts:
            (a, ev), = voiced.ask(("synth", voice, rate, [text]))
            (b, ew), = plain.ask(("synth", voice, rate, [text]))
            assert np.array_equal(a, b) and ev == ew, (voice, rate, text)
    assert _espeak._voiced_zygote("klingon-xx", 175) is None     # a voice that does not load: the plain helper


def test_synthesis_begun_and_finished_later_is_the_synthesis():
    """synthesize_begin sends the text to the helper and returns; the speech it finishes
    is synthesize's. A second request from the same thread before that is an error, not
    a wait for itself."""
    from wavesync_motion.speech.synthesis import synthesize_begin

    finish = synthesize_begin(SENTENCE)
    with pytest.raises(RuntimeError, match="not finished"):
        synthesize(HISTORY_TEXTS[0])
    speech = finish()
    with pytest.raises(RuntimeError, match="already read"):
        finish()
    ref = synthesize(SENTENCE)
    assert np.array_equal(speech.audio, ref.audio) and speech.timings.words == ref.timings.words
    with pytest.raises(InputError, match="voice"):
        synthesize_begin(SENTENCE, voice="klingon-xx")()
    assert synthesize(SENTENCE).timings.words == ref.timings.words      # the helper still serves
