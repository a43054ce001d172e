"""The main job: ``wavesync say`` and :func:`wavesync_motion.pipeline.say.say`."""
from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest

from wavesync_motion.cli import main
from wavesync_motion.pipeline.say import OUTPUT_FILES, say, slug

TEXT = "Hello everyone, welcome to our research space."


@pytest.fixture(scope="module")
def hello(tmp_path_factory):
    out = tmp_path_factory.mktemp("say") / "hello"
    assert main(["say", TEXT, "--out", str(out), "-q"]) == 0
    return out


def test_say_writes_every_output(hello, capsys):
    assert sorted(p.name for p in hello.iterdir()) == sorted(OUTPUT_FILES)
    schedule = json.loads((hello / "schedule.json").read_text())
    audit = json.loads((hello / "audit.json").read_text())
    assert audit["ok"] is True and audit["crossover_violations"] == 0 and audit["compression_violations"] == 0
    labels = [g["label"] for g in schedule["gestures"]]
    # "Hello" gets its wave, or the beat standing in for it when the wave's slower start
    # (within the shoulders' effort limits) would cost more silence than the budget
    assert labels[0] in ("hello", "beat") and "welcome" in labels
    if labels[0] == "beat":
        assert [(d["label"], d["action"]) for d in schedule["dropped"]] == [("hello", "replaced")]
    lag = schedule["max_stroke_lag_s"]      # fluent: a stroke may land a little after its target
    assert schedule["mode"] == "fluent" and 0 < lag <= 0.08
    for g in schedule["gestures"]:
        assert g["target_s"] - 1e-6 <= g["peak_s"] <= g["target_s"] + lag + 1e-6
    traj = np.load(hello / "trajectory.npz")
    assert traj["q"].shape[1] == 17 and float(traj["rate"]) == 100.0
    timings = json.loads((hello / "timings.json").read_text())
    assert [w["word"] for w in timings["words"]][:2] == ["Hello", "everyone"]
    # the gesture and the speech share one clock: the stroke of "hello" is inside the word "Hello"
    hello_word = timings["words"][0]
    assert hello_word["start"] <= schedule["gestures"][0]["peak_s"] <= hello_word["end"]
    assert (hello / "preview.html").stat().st_size < 10_000_000
    assert not any(p.name.startswith(".") for p in hello.iterdir())  # no staging left


def test_say_is_deterministic(hello, tmp_path):
    again = tmp_path / "again"
    assert main(["say", TEXT, "--out", str(again), "-q", "--no-preview"]) == 0
    for name in ("schedule.json", "timings.json", "trajectory.csv", "audit.json", "script.json"):
        assert (again / name).read_bytes() == (hello / name).read_bytes(), name
    assert not (again / "preview.html").exists()


def test_say_summary_names_gestures_and_words(tmp_path, capsys):
    assert main(["say", "Wait a moment.", "--out", str(tmp_path / "w"), "--no-preview"]) == 0
    captured = capsys.readouterr()
    assert "audit ok" in captured.out and "wrote" in captured.out
    assert "speaking with eSpeak NG" in captured.err  # progress through the stages


def test_say_api_without_output():
    result = say("This issue may seem small.", out_dir=None)
    assert result.out_dir is None and result.files == ()
    assert result.ok and result.dialogue.trajectory.q.shape[1] == 17
    assert set(result.stage_s) >= {"load", "script", "speech", "schedule"}


def test_slug():
    assert slug(TEXT) == "hello-everyone-welcome-to-our-research"
    assert slug("!!!") == "dialogue"


@pytest.mark.parametrize("case", ["robot", "empty", "script", "both"])
def test_say_bad_input(tmp_path, capsys, case):
    out = tmp_path / "out"
    args = ["say", TEXT, "--out", str(out)]
    if case == "robot":
        args += ["--robot", "asimo"]
    elif case == "empty":
        args[1] = "   "
    elif case == "script":
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps({"sequence": [{"text": "Hello there", "emphasized_word": "bye",
                                                 "word_importance": {"hello": 1.5}}]}))
        args = ["say", "--script", str(bad), "--out", str(out)]
    elif case == "both":
        args += ["--script", str(tmp_path / "x.json")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("wavesync say: error:") and "Traceback" not in "\n".join(err)
    assert not out.exists()  # nothing (half-)written, not even the folder


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores directory permissions")
def test_say_unwritable_output(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        assert main(["say", TEXT, "--out", str(locked / "out")]) == 2
        assert "exists and is not a folder" in capsys.readouterr().err
    finally:
        locked.chmod(stat.S_IRWXU)


def test_say_output_path_is_a_file(tmp_path, capsys):
    """An output 'folder' that is a file is unwritable for root too."""
    target = tmp_path / "file"
    target.write_text("x")
    assert main(["say", TEXT, "--out", str(target)]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
    assert target.read_text() == "x"


@pytest.mark.parametrize("command", ["speak", "schedule", "preview", "retarget"])
def test_every_command_reports_an_unwritable_output_in_one_line(hello, tmp_path, capsys, command):
    """A file where an output folder should be: one line, exit 2, for every command."""
    from pathlib import Path

    blocker = tmp_path / "file"
    blocker.write_text("x")
    demo = Path(__file__).resolve().parents[1] / "retarget" / "demos" / "beat.npz"
    args = {
        "speak": ["speak", "Hello there.", "--out", str(blocker)],
        "schedule": ["schedule", str(hello / "script.json"), "--timings", str(hello / "timings.json"),
                     "--out", str(blocker)],
        "preview": ["preview", str(hello), "--html", str(blocker / "p.html")],
        "retarget": ["retarget", str(demo), "--out", str(blocker / "beat_g1.npz"), "--no-self-collision"],
    }[command]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ("cannot write here" in err[0] or "exists and is not a folder" in err[0])
    assert "Traceback" not in err[0] and str(blocker) in err[0]
    assert blocker.read_text() == "x"


def test_say_exits_1_when_the_audit_fails(tmp_path, capsys):
    """The no_wavefront ablation leaves crossovers unresolved: files written, audit not ok."""
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scenarios" / "s2_casual.json"
    out = tmp_path / "s2"
    assert main(["say", "--script", str(script), "--mode", "no_wavefront", "--out", str(out), "-q",
                 "--no-preview"]) == 1
    audit = json.loads((out / "audit.json").read_text())
    assert audit["ok"] is False and audit["crossover_violations"] > 0
    assert "audit NOT ok" in capsys.readouterr().out


def test_say_reports_strokes_moved_onto_their_affiliate(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["say", "We built a small robot with big ideas.", "--out", str(out), "--no-preview", "-q"]) == 0
    printed = capsys.readouterr().out
    assert "small stroke moved from 'robot' to its affiliate 'small'" in printed
    doc = json.loads((out / "script.json").read_text())
    small = next(e for e in doc["sequence"] if e["body_language"]["action"] == "small")
    assert small["affiliate"] == "small" and small["prosodic_emphasis"] == "robot"
