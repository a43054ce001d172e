"""Hostile inputs and faults: injection, traversal, crashes mid-write, full disks."""
from __future__ import annotations

import errno
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion import _io, limits
from wavesync_motion._errors import InputError, LimitExceeded, OutputError, ProfileError
from wavesync_motion.cli import EXIT_IO_ERROR, main
from wavesync_motion.gestures.store import GestureLibrary
from wavesync_motion.outputs.preview.page import embed, export_html
from wavesync_motion.pipeline.say import OUTPUT_FILES
from wavesync_motion.planning.trajectory import Trajectory
from wavesync_motion.robot_model.model import Robot

ROOT = Path(__file__).resolve().parents[1]
TEXT = "Hello there, please stop."
EVIL = "</title><script>document.title='pwned'</script><title>"


def _profile(tmp_path: Path, name: str) -> Path:
    src = (ROOT / "robots" / "g1.toml").read_text()
    text = src.replace('name = "g1"', f"name = {json.dumps(name)}", 1)
    assert text != src
    p = tmp_path / "evil.toml"
    p.write_text(text)
    shutil.copytree(ROOT / "robots" / "collision_pairs", tmp_path / "collision_pairs")
    return p


# --------------------------------------------------------------------------- names and paths

@pytest.mark.parametrize("name", [EVIL, "../../../../escaped/evil", "G1", "a/b", ".hidden", "x" * 65, ""])
def test_profile_names_are_validated(tmp_path, name):
    with pytest.raises(ProfileError) as err:
        Robot.load(_profile(tmp_path, name))
    assert "name" in str(err.value) and "\n" not in str(err.value)


def test_library_and_cache_paths_stay_inside_their_roots(tmp_path):
    with pytest.raises(InputError, match="not a valid robot name"):
        GestureLibrary.default("../../etc")
    from wavesync_motion import _paths

    assert _paths.child(tmp_path, "a.json") == (tmp_path / "a.json").resolve()
    for bad in ("../a.json", "/etc/passwd", "x/../../a"):
        with pytest.raises(InputError):
            _paths.child(tmp_path, bad)


def test_a_recorded_robot_loads_only_when_it_is_what_was_recorded(tmp_path, g1):
    good = tmp_path / "mine"
    good.mkdir()
    mine = _profile(good, "mine")
    robot = Robot.load(mine)
    assert Robot.from_record("mine", str(mine), robot.profile_hash).profile_hash == robot.profile_hash
    assert Robot.from_record("g1", None, None).name == "g1"
    for rec in (("received/evil.toml", None, None), ("mine", str(mine), "0" * 64),
                ("mine", str(tmp_path / "missing.toml"), robot.profile_hash), ("g1", None, "f" * 64)):
        with pytest.raises(InputError) as err:
            Robot.from_record(*rec, source="OUT/schedule.json")
        assert "OUT/schedule.json" in str(err.value) and "--robot" in str(err.value)


def test_preview_refuses_a_profile_named_by_an_output_folder(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    t = np.linspace(0.0, 1.0, 11)
    np.savez(out / "trajectory.npz", t=t, q=np.zeros((11, 1)), joint_names=np.array(["left_elbow_joint"]),
             rate=np.float64(10.0))
    (out / "schedule.json").write_text(json.dumps({"robot": "received/evil.toml"}))
    assert main(["preview", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "schedule.json" in err[0] and "--robot" in err[0]
    assert not (out / "preview.html").exists()


# --------------------------------------------------------------------------- escaping

def test_embed_escapes_for_html_and_script():
    assert "<" not in embed(EVIL, "html") and "&lt;/title&gt;" in embed(EVIL, "html")
    js = embed("</script><!-- \u2028 & x", "js")
    assert "<" not in js and ">" not in js and "&" not in js and "\u2028" not in js
    assert json.loads(js) == "</script><!-- \u2028 & x"
    with pytest.raises(ValueError):
        embed(float("nan"), "js")


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(_chromium() is None, reason="headless Chromium not installed (Debian: apt-get install chromium)")
def test_no_injected_element_in_chromium(tmp_path, g1, monkeypatch):
    """Even a name that got past validation (here patched in) is text, not markup."""
    monkeypatch.setattr(g1, "name", EVIL)
    tr = Trajectory(t=np.zeros(1), q=np.array([[0.3]]), joint_names=("right_elbow_joint",), rate_hz=100.0)
    page = export_html(tr, g1, tmp_path / "p.html")
    dom = subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                          "--disable-background-networking", f"--user-data-dir={tmp_path / 'profile'}",
                          "--dump-dom", page.resolve().as_uri()], capture_output=True, text=True, timeout=120).stdout
    assert "<title>" in dom and "pwned" in dom
    assert "document.title='pwned'</script>" not in dom                 # the payload never became a script
    assert "<title>wavesync preview: &lt;/title&gt;&lt;script&gt;" in dom   # it is the title's text


# --------------------------------------------------------------------------- output folders

def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def test_an_existing_output_folder_is_replaced_as_a_whole(tmp_path):
    out = tmp_path / "out"
    assert main(["say", TEXT, "--out", str(out), "-q"]) == 0
    assert (out / "preview.html").is_file()
    assert main(["say", "Stop right there.", "--out", str(out), "-q", "--no-preview"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(set(OUTPUT_FILES) - {"preview.html"})
    assert not list(tmp_path.glob(".out.*"))                            # nothing left beside it


def test_a_foreign_folder_is_never_replaced(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("keep me")
    assert main(["say", TEXT, "--out", str(mine), "-q", "--no-preview"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a wavesync output folder" in err[0]
    assert _files(mine) == {"thesis.tex": b"keep me"}


def test_stale_staging_is_cleaned_and_an_interrupted_swap_restored(tmp_path):
    out = tmp_path / "out"
    dead = 2 ** 22 + 12345                                              # above any pid_max here
    assert not _io._alive(dead)
    stale = tmp_path / f".out{_io.STAGING_TAG}{dead}-abc"
    stale.mkdir()
    (stale / "schedule.json").write_text("{}")
    old = tmp_path / f".out{_io.OLD_TAG}{dead}-def"
    old.mkdir()
    (old / "schedule.json").write_text('{"old": true}')
    _io.clean_stale(out)
    assert not stale.exists() and not old.exists()
    assert json.loads((out / "schedule.json").read_text()) == {"old": True}   # the old outputs are back


# --------------------------------------------------------------------------- I/O errors

def test_a_full_disk_is_one_line_with_its_own_exit_code(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    real = Path.write_bytes

    def full(self, data):
        if self.name.endswith(".npz"):
            raise OSError(errno.ENOSPC, "No space left on device", str(self))
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", full)
    assert main(["say", TEXT, "--out", str(out), "-q", "--no-preview"]) == EXIT_IO_ERROR == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and "Traceback" not in err[0]
    assert not out.exists() and not list(tmp_path.iterdir())           # nothing written, nothing left
    assert issubclass(OutputError, OSError)


# --------------------------------------------------------------------------- declared limits

def _one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    err = [e for e in err if not e.startswith("  [")]                  # progress lines of say
    assert len(err) == 1 and "Traceback" not in err[0], err
    for n in needles:
        assert n in err[0], (n, err[0])
    return err[0]


def test_a_huge_script_is_rejected_before_it_is_read(tmp_path, capsys):
    big = tmp_path / "big.json"
    seg = {"text": "word " * 50, "emphasized_word": None, "word_importance": {}, "body_language": {"action": None}}
    big.write_text(json.dumps({"sequence": [seg] * 40_000}))            # about 10 MB
    assert big.stat().st_size > 5e6
    assert main(["say", "--script", str(big), "--out", str(tmp_path / "o"), "-q"]) == 2
    _one_line_error(capsys, "big.json", "SCRIPT_BYTES", "WAVESYNC_MAX_SCRIPT_BYTES")
    assert not (tmp_path / "o").exists()


def test_a_huge_text_is_rejected(tmp_path, capsys):
    assert main(["say", "hello " * 20_000, "--out", str(tmp_path / "o"), "-q"]) == 2
    _one_line_error(capsys, "TEXT_CHARS")


#: 16,666 words in 99,996 characters, no sentence punctuation: within TEXT_CHARS, over WORDS
MANY_WORDS = "abcde " * 16_666


def test_a_text_over_the_word_limit_fails_at_once(tmp_path, capsys):
    import time

    assert len(MANY_WORDS) <= limits.limit("TEXT_CHARS") < 1e6
    t0 = time.perf_counter()
    assert main(["say", MANY_WORDS, "--out", str(tmp_path / "o"), "-q"]) == 2
    elapsed = time.perf_counter() - t0
    line = _one_line_error(capsys, "WORDS", "16,666 words", "WAVESYNC_MAX_WORDS")
    assert elapsed < 1.0, (elapsed, line)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("entry", ["say", "script_from_text", "synthesize", "streaming"])
def test_every_text_entry_point_checks_the_word_limit_first(entry, tmp_path):
    import time

    import wavesync_motion as ws

    planner = ws.StreamingPlanner("g1") if entry == "streaming" else None   # loading is not the check
    call = {"say": lambda: ws.say(MANY_WORDS, out_dir=tmp_path / "o"),
            "script_from_text": lambda: ws.script_from_text(MANY_WORDS),
            "synthesize": lambda: ws.synthesize(MANY_WORDS),
            "streaming": lambda: planner.feed(MANY_WORDS)}[entry]
    t0 = time.perf_counter()
    with pytest.raises(LimitExceeded, match="exceeds the limit WORDS = 10,000"):
        call()
    assert time.perf_counter() - t0 < 1.0
    assert not (tmp_path / "o").exists()


def test_text_chars_follows_a_raised_word_limit(monkeypatch):
    assert limits.limit("TEXT_CHARS") == limits.CHARS_PER_WORD * limits.limit("WORDS") == 100_000
    monkeypatch.setenv("WAVESYNC_MAX_WORDS", "20000")
    assert limits.limit("TEXT_CHARS") == 200_000
    limits.check_text(MANY_WORDS, "text")                   # within both limits now
    monkeypatch.setenv("WAVESYNC_MAX_TEXT_CHARS", "50000")   # set on its own: its own value
    assert limits.limit("TEXT_CHARS") == 50_000
    with pytest.raises(LimitExceeded, match="TEXT_CHARS"):
        limits.check_text(MANY_WORDS, "text")


def test_timings_beyond_the_timeline_limit_and_too_many_words(tmp_path, capsys):
    script = tmp_path / "s.json"
    script.write_text(json.dumps({"sequence": [{"text": "hello there", "emphasized_word": "hello",
                                                "word_importance": {"hello": 1.0, "there": 0.5},
                                                "body_language": {"action": "hello"}}]}))
    far = tmp_path / "far.json"
    far.write_text(json.dumps([{"word": "hello", "start": 1e6, "end": 1e6 + 0.3},
                               {"word": "there", "start": 1e6 + 0.3, "end": 1e6 + 0.6}]))
    assert main(["schedule", str(script), "--timings", str(far), "--out", str(tmp_path / "o")]) == 2
    _one_line_error(capsys, "far.json", "TIMELINE_S")
    many = tmp_path / "many.json"
    many.write_text(json.dumps([{"word": "w", "start": 0.1 * i, "end": 0.1 * i + 0.05} for i in range(10_001)]))
    assert main(["schedule", str(script), "--timings", str(many), "--out", str(tmp_path / "o")]) == 2
    _one_line_error(capsys, "many.json", "WORDS")


def test_the_control_rate_is_bounded(tmp_path, capsys):
    out = tmp_path / "hello"
    assert main(["say", TEXT, "--out", str(out), "-q", "--no-preview"]) == 0
    capsys.readouterr()
    args = ["schedule", str(out / "script.json"), "--timings", str(out / "timings.json"), "--out", str(tmp_path / "o")]
    assert main(args + ["--rate-hz", "1e6"]) == 2
    _one_line_error(capsys, "rate_hz", "RATE_HZ")
    assert main(args + ["--rate-hz", "0.01"]) == 2
    _one_line_error(capsys, "rate_hz")


def _npy_member(header_shape: tuple[int, ...], data: bytes) -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": header_shape})
    return buf.getvalue() + data


def test_npz_headers_are_checked_before_loading(tmp_path, capsys, monkeypatch):
    import zipfile

    liar = tmp_path / "liar.npz"
    with zipfile.ZipFile(liar, "w") as zf:
        zf.writestr("poses.npy", _npy_member((10 ** 7, 22, 3), np.zeros(66).tobytes()))   # claims 5 GB
        zf.writestr("trans.npy", _npy_member((1, 3), np.zeros(3).tobytes()))
    assert main(["retarget", str(liar), "--out", str(tmp_path / "o.npz")]) == 2
    _one_line_error(capsys, "liar.npz", "poses")
    demo = ROOT / "retarget" / "demos" / "beat.npz"
    monkeypatch.setenv("WAVESYNC_MAX_NPZ_MEMBER_BYTES", "1000")      # a member bigger than the limit
    assert main(["retarget", str(demo), "--out", str(tmp_path / "o.npz")]) == 2
    _one_line_error(capsys, "beat.npz", "NPZ_MEMBER_BYTES")
    monkeypatch.setenv("WAVESYNC_MAX_NPZ_MEMBER_BYTES", "lots")
    assert main(["retarget", str(demo), "--out", str(tmp_path / "o.npz")]) == 2
    _one_line_error(capsys, "WAVESYNC_MAX_NPZ_MEMBER_BYTES")
    assert not (tmp_path / "o.npz").exists()


def test_the_preview_stays_within_its_budget_and_says_how(tmp_path):
    out = tmp_path / "hello"
    assert main(["say", TEXT, "--out", str(out), "-q", "--no-preview"]) == 0
    robot = Robot.load("g1")
    full = export_html(out, robot, out / "full.html", audio=out / "speech.wav")
    assert "data:audio/wav;base64," in full.read_text() and "<div id=\"wavesync-note\">" not in full.read_text()
    wav_b64 = 4 * ((out / "speech.wav").stat().st_size + 2) // 3
    budget = full.stat().st_size - wav_b64 // 2           # too small for everything: the audio must give
    small = export_html(out, robot, out / "small.html", audio=out / "speech.wav", max_bytes=budget)
    html = small.read_text()
    assert small.stat().st_size <= budget
    assert 'src="speech.wav"' in html and "data:audio/wav" not in html      # linked, next to the page
    assert "<div id=\"wavesync-note\">" in html and "linked" in html
    tiny = export_html(out, robot, out / "tiny.html", audio=out / "speech.wav",
                       max_bytes=small.stat().st_size - 2000)
    assert tiny.stat().st_size <= small.stat().st_size - 2000 and "decimated" in tiny.read_text()


def test_too_many_frames_are_refused(tmp_path, capsys, monkeypatch):
    demo = ROOT / "retarget" / "demos" / "beat.npz"                   # 46 frames
    monkeypatch.setenv("WAVESYNC_MAX_FRAMES", "40")
    assert main(["retarget", str(demo), "--out", str(tmp_path / "o.npz"), "--no-self-collision"]) == 2
    _one_line_error(capsys, "beat.npz", "FRAMES", "WAVESYNC_MAX_FRAMES")
    assert not (tmp_path / "o.npz").exists()
