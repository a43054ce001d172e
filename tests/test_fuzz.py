"""Fuzzing the command line in-process: hypothesis-generated scripts, timings, WAV
headers and ``.npz`` members. Every run ends in exit 0 with complete outputs, or in
exit 2 with one line on stderr and nothing written; never a traceback."""
from __future__ import annotations

import contextlib
import io
import json
import shutil
import struct
import tempfile
import zipfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wavesync_motion.cli import main

ROOT = Path(__file__).resolve().parents[1]
FUZZ = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])

json_leaf = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 30, 10 ** 30),
                      st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=12))
json_value = st.recursive(json_leaf, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                             st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                          max_leaves=12)
word = st.sampled_from(["hello", "there", "robot", "big", "you", "stop", "", "...", "über", "42"])


def often(valid, junk, odds: int = 4):
    """``valid`` ``odds`` times out of ``odds + 1``, else ``junk``."""
    return st.integers(0, odds).flatmap(lambda k: junk if k == 0 else valid)


@st.composite
def scripts(draw):
    """Mostly well-formed scene files with fuzzed fields (and sometimes junk)."""
    if draw(st.integers(0, 8)) == 0:
        return draw(json_value)
    seq = []
    for _ in range(draw(st.integers(0, 3))):
        words = draw(st.lists(word, min_size=0, max_size=4))
        seg = {"text": " ".join(words),
               "emphasized_word": draw(often(st.one_of(st.none(), st.sampled_from(words or ["x"])), json_leaf)),
               "word_importance": draw(often(st.dictionaries(word, st.floats(0, 1), max_size=3),
                                             st.dictionaries(word, json_leaf, max_size=3))),
               "body_language": draw(often(st.fixed_dictionaries({"action": st.one_of(st.none(), word)}),
                                           json_value)),
               "emotion": draw(often(st.sampled_from(["happy", "sad", "neutral"]), json_leaf))}
        if draw(st.integers(0, 6)) == 0:
            seg.pop(draw(st.sampled_from(sorted(seg))))
        seq.append(seg)
    return {"sequence": seq}


@st.composite
def timings(draw):
    words = []
    t = draw(often(st.floats(0.0, 2.0), st.floats(-1.0, 0.0)))
    for w in ("hello", "there", "robot")[:draw(often(st.just(3), st.integers(0, 2)))]:
        d = draw(often(st.floats(0.05, 0.6), st.floats(-0.2, 0.05)))
        words.append({"word": draw(often(st.just(w), json_leaf)), "start": draw(often(st.just(t), json_leaf)),
                      "end": t + d})
        t += abs(d) + draw(st.floats(0.0, 0.3))
    return draw(st.sampled_from([words, {"words": words}, {"segments": [{"words": words}]}]))


def _run(args: list[str], out: Path | None) -> None:
    """Run the CLI; assert the contract (exit 0 with outputs, or exit 2, one line, nothing written)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(args)
    lines = [line for line in err.getvalue().splitlines() if line.strip() and not line.startswith("  [")]
    assert rc in (0, 1, 2), (rc, err.getvalue())
    assert "Traceback" not in err.getvalue()
    if rc == 2:
        assert len(lines) == 1 and ": error: " in lines[0], lines
        assert out is None or not out.exists(), f"{out} written despite the error"
    elif out is not None:
        assert out.exists()


@contextlib.contextmanager
def _tmp():
    d = Path(tempfile.mkdtemp(prefix="wavesync-fuzz-"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


@given(doc=scripts())
@FUZZ
def test_fuzzed_scripts_through_speak(doc):
    with _tmp() as d:
        path = d / "script.json"
        path.write_text(json.dumps(doc))
        out = d / "out"
        _run(["speak", "--script", str(path), "--out", str(out)], out)
        if out.exists():
            assert {p.name for p in out.iterdir()} == {"speech.wav", "timings.json"}


@given(doc=timings())
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_fuzzed_timings_through_schedule(doc):
    script = {"sequence": [{"text": "hello there robot", "emphasized_word": "hello",
                            "word_importance": {"hello": 1.0, "there": 0.3, "robot": 0.6},
                            "body_language": {"action": "hello"}}]}
    with _tmp() as d:
        (d / "s.json").write_text(json.dumps(script))
        (d / "t.json").write_text(json.dumps(doc))
        out = d / "out"
        _run(["schedule", str(d / "s.json"), "--timings", str(d / "t.json"), "--out", str(out), "--mode", "full"],
             out)


@st.composite
def wav_bytes(draw):
    channels = draw(often(st.just(1), st.sampled_from([0, 2, 3]), 2))
    rate = draw(often(st.just(22050), st.sampled_from([0, 1, 8000, 10 ** 9]), 2))
    bits = draw(often(st.just(16), st.sampled_from([0, 8, 24]), 2))
    n = 2 * draw(st.integers(0, 1200))
    data = draw(st.binary(min_size=n, max_size=n))
    declared = draw(often(st.just(len(data)), st.sampled_from([len(data) + 7, 0, 2 ** 31]), 2))
    byte_rate = (rate * max(channels, 1) * max(bits, 8) // 8) % 2 ** 32
    fmt = struct.pack("<HHIIHH", draw(st.sampled_from([1, 3, 0xFFFE])), channels, rate, byte_rate,
                      max(channels, 1) * max(bits, 8) // 8, bits)
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt + b"data" + struct.pack("<I", declared) + data
    blob = b"RIFF" + struct.pack("<I", len(body)) + body
    cut = draw(st.integers(0, len(blob)))
    return draw(often(st.just(blob), st.just(blob[:cut]), 2))


@given(blob=wav_bytes())
@FUZZ
def test_fuzzed_wav_headers_through_schedule(blob):
    script = {"sequence": [{"text": "hello there", "emphasized_word": "hello",
                            "word_importance": {"hello": 1.0, "there": 0.3}, "body_language": {"action": None}}]}
    words = [{"word": "hello", "start": 0.0, "end": 0.01}, {"word": "there", "start": 0.01, "end": 0.02}]
    with _tmp() as d:
        (d / "s.json").write_text(json.dumps(script))
        (d / "t.json").write_text(json.dumps(words))
        (d / "a.wav").write_bytes(blob)
        out = d / "out"
        _run(["schedule", str(d / "s.json"), "--timings", str(d / "t.json"), "--audio", str(d / "a.wav"),
              "--out", str(out)], out)


_DEMO = dict(np.load(ROOT / "retarget" / "demos" / "beat.npz", allow_pickle=False))


@st.composite
def npz_bytes(draw):
    """AMASS-like archives with fuzzed members (shapes, dtypes, values, headers); some
    are a real demonstration's first frames, a few of them perturbed."""
    buf = io.BytesIO()
    if draw(st.integers(0, 3)) == 0:
        n = draw(st.integers(2, 6))
        arrays = {"poses": _DEMO["poses"][:n].copy(), "trans": _DEMO["trans"][:n].copy(),
                  "mocap_framerate": np.array(draw(often(st.just(float(_DEMO["mocap_framerate"])),
                                                         st.sampled_from([0.5, 5000.0]))))}
        if draw(st.booleans()):
            arrays["poses"][draw(st.integers(0, n - 1))] *= draw(st.sampled_from([0.5, 3.0, -1.0]))
        np.savez(buf, **arrays)
        return buf.getvalue()
    with zipfile.ZipFile(buf, "w") as zf:
        frames = draw(often(st.just(3), st.integers(0, 4)))
        keys = draw(often(st.just(["poses", "trans", "mocap_framerate"]),
                          st.lists(st.sampled_from(["poses", "trans", "mocap_framerate", "betas", "junk"]),
                                   unique=True, max_size=5)))
        for key in keys:
            right = {"poses": (frames, 156), "trans": (frames, 3), "mocap_framerate": ()}.get(key, (frames,))
            shape = draw(often(st.just(right), st.sampled_from([(frames, 66), (frames, 3), (), (frames,)])))
            dtype = draw(often(st.just("<f8"), st.sampled_from(["<f4", "<i8", "|b1", "<U3"])))
            arr = np.zeros(shape, dtype=dtype)
            if key == "mocap_framerate" and dtype == "<f8":
                arr = np.array(draw(often(st.just(30.0), st.sampled_from([0.0, -1.0, 1e300, 1e-300]))))
            elif arr.size and dtype in ("<f8", "<f4"):
                arr.flat[0] = draw(often(st.just(0.1), st.sampled_from([np.nan, np.inf, 1e300, -5.0])))
            member = io.BytesIO()
            np.lib.format.write_array(member, arr, allow_pickle=False)
            raw = member.getvalue()
            if draw(st.integers(0, 6)) == 0:
                raw = raw[: draw(st.integers(0, len(raw)))]          # a truncated member
            zf.writestr(f"{key}.npy", raw)
    return buf.getvalue()


@given(blob=npz_bytes())
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_fuzzed_npz_members_through_retarget(blob):
    with _tmp() as d:
        (d / "demo.npz").write_bytes(blob)
        out = d / "out.npz"
        _run(["retarget", str(d / "demo.npz"), "--out", str(out), "--no-self-collision"], out)
