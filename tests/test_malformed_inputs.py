"""Small malformed inputs: every one is a single line on stderr naming the file and the
field, exit code 2, and no output file; never a traceback.

The CLI runs in-process (``wavesync_motion.cli.main``); the URDF/mesh cases use
``capfd`` because urdfdom and coal print to file descriptor 2 directly.
"""
from __future__ import annotations

import importlib.util
import io
import json
import logging
import shutil
import struct
import wave
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion import _paths
from wavesync_motion._errors import InputError, ProfileError
from wavesync_motion._io import parse_json, write_npz_atomic
from wavesync_motion.cli import main
from wavesync_motion.mocap.smpl import FRAME_RATE_RANGE_HZ
from wavesync_motion.robot_model.collision import build_collision_model
from wavesync_motion.robot_model.model import Robot
from wavesync_motion.speech import SAMPLE_RATE_RANGE_HZ, read_wav

SCENE = _paths.data_dir("scenarios") / "s1_greeting.json"
DEMOS = _paths.data_dir("retarget") / "demos"
HUGE = "1" + "0" * 399          # a 400-digit integer literal
SR = 16000


# --------------------------------------------------------------------------- helpers

def _script(tmp_path: Path) -> Path:
    path = tmp_path / "script.json"
    shutil.copy(SCENE, path)
    return path


def _timings(tmp_path: Path, name: str = "timings.json") -> Path:
    scene = json.loads(SCENE.read_text(encoding="utf-8"))
    words = [w for seg in scene["sequence"] for w in seg["text"].split()]
    path = tmp_path / name
    path.write_text(json.dumps([{"word": w, "start": 0.4 * i, "end": 0.4 * i + 0.3} for i, w in enumerate(words)]))
    return path


def _wav_bytes(n_frames: int = SR, channels: int = 1, rate: int = SR) -> bytes:
    """A silent 16-bit WAV file (44-byte header)."""
    buf = io.BytesIO()
    with wave.open(buf, "wb") as wf:
        wf.setnchannels(channels)
        wf.setsampwidth(2)
        wf.setframerate(rate)
        wf.writeframes(np.zeros(n_frames * channels, dtype="<i2").tobytes())
    return buf.getvalue()


def _one_line_error(code: int, err: str, *names: str) -> str:
    """The single stderr line of a user error; it must contain every one of ``names``."""
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for name in names:
        assert name in lines[0], (name, lines[0])
    return lines[0]


def _schedule(tmp_path: Path, capsys, script: Path, timings: Path, audio: Path | None = None) -> tuple[int, str]:
    argv = ["schedule", str(script), "--timings", str(timings), "--out", str(tmp_path / "out")]
    if audio is not None:
        argv += ["--audio", str(audio)]
    code = main(argv)
    return code, capsys.readouterr().err


# --------------------------------------------------------------------------- JSON: huge numbers, deep nesting

def test_huge_integer_word_weight(tmp_path, capsys):
    script = _script(tmp_path)
    script.write_text(SCENE.read_text(encoding="utf-8").replace('"hello": 1.0', f'"hello": {HUGE}', 1))
    code, err = _schedule(tmp_path, capsys, script, _timings(tmp_path))
    line = _one_line_error(code, err, "script.json", 'sequence[0].word_importance["hello"]')
    assert "400 digits" in line and HUGE not in line
    assert not (tmp_path / "out").exists()


def test_huge_integer_timing(tmp_path, capsys):
    timings = _timings(tmp_path)
    timings.write_text(timings.read_text().replace('"start": 0.0', f'"start": {HUGE}', 1))
    code, err = _schedule(tmp_path, capsys, _script(tmp_path), timings)
    _one_line_error(code, err, "timings.json", "[0].start", "400 digits")
    assert not (tmp_path / "out").exists()


def test_integer_beyond_the_parser_digit_limit(tmp_path, capsys):
    script = _script(tmp_path)
    script.write_text(SCENE.read_text(encoding="utf-8").replace('"hello": 1.0', '"hello": ' + "9" * 5000, 1))
    code, err = _schedule(tmp_path, capsys, script, _timings(tmp_path))
    _one_line_error(code, err, "script.json", "invalid JSON")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("which", ["script", "timings"])
def test_deeply_nested_json(tmp_path, capsys, which):
    script, timings = _script(tmp_path), _timings(tmp_path)
    deep = tmp_path / f"deep_{which}.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    code, err = _schedule(tmp_path, capsys, deep if which == "script" else script,
                          deep if which == "timings" else timings)
    line = _one_line_error(code, err, deep.name, "line 1, column", "nested too deeply")
    assert len(line) < 300
    assert not (tmp_path / "out").exists()


def test_deep_nesting_names_where_it_gets_too_deep():
    text = '{"a": "[[[[", "b":\n  ' + "[" * 50_000 + "]" * 50_000 + "}"
    with pytest.raises(InputError, match=r"x.json: invalid JSON \(line 2, column 50002\)"):
        parse_json(text, "x.json")


# --------------------------------------------------------------------------- WAV files

def _broken_wavs(tmp_path: Path) -> dict[str, tuple[Path, str, str]]:
    """name -> (file, field, text in the message)."""
    odd = tmp_path / "odd.wav"
    odd.write_bytes(_wav_bytes()[:44 + 1001])                      # 1001 bytes of 16-bit mono audio
    stereo = tmp_path / "stereo.wav"
    stereo.write_bytes(_wav_bytes(channels=2)[:-2])                # cut inside the last frame
    rate0 = tmp_path / "rate0.wav"
    data = bytearray(_wav_bytes())
    data[24:28] = struct.pack("<I", 0)                            # fmt chunk: sample rate
    rate0.write_bytes(bytes(data))
    empty = tmp_path / "empty.wav"
    empty.write_bytes(_wav_bytes(n_frames=0))
    return {"odd": (odd, "data", "not a whole number"), "stereo": (stereo, "data", "not a whole number"),
            "rate0": (rate0, "sample_rate", "invalid sample rate 0 Hz"), "empty": (empty, "data", "no audio")}


@pytest.mark.parametrize("name", ["odd", "stereo", "rate0", "empty"])
def test_broken_wav_in_schedule(tmp_path, capsys, name):
    path, field, text = _broken_wavs(tmp_path)[name]
    code, err = _schedule(tmp_path, capsys, _script(tmp_path), _timings(tmp_path), audio=path)
    _one_line_error(code, err, path.name, f": {field}: ", text)
    assert not (tmp_path / "out").exists()


def test_wav_cut_on_a_frame_boundary_is_read_with_a_warning(tmp_path, caplog):
    path = tmp_path / "short.wav"
    path.write_bytes(_wav_bytes(n_frames=1000, channels=2)[:-400])   # 100 whole frames missing
    with caplog.at_level(logging.WARNING):
        audio, sr = read_wav(path)
    assert audio.shape == (900,) and sr == SR
    assert "announces 1000 frames but the file holds 900" in caplog.text


def test_timings_sample_rate_must_be_valid(tmp_path, capsys):
    timings = _timings(tmp_path)
    words = json.loads(timings.read_text())
    timings.write_text(json.dumps({"words": words, "stress_source": "center", "sample_rate": int(HUGE)}))
    code, err = _schedule(tmp_path, capsys, _script(tmp_path), timings)
    lo, hi = SAMPLE_RATE_RANGE_HZ
    _one_line_error(code, err, "timings.json", "sample_rate", f"[{lo}, {hi}] Hz")


# --------------------------------------------------------------------------- timings that do not fit the script

def test_mismatched_timings_name_the_file(tmp_path, capsys):
    timings = tmp_path / "other_words.json"
    timings.write_text(json.dumps([{"word": w, "start": i, "end": i + 0.5}
                                   for i, w in enumerate("nothing here matches at all".split())]))
    code, err = _schedule(tmp_path, capsys, _script(tmp_path), timings)
    _one_line_error(code, err, "other_words.json: words:", "only 0 of 7 script words")
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- demonstrations: frame rate

@pytest.mark.parametrize("fps", [1e300, 1e-300, 0.5, 2000.0])
def test_demonstration_frame_rate_out_of_range(tmp_path, capsys, fps):
    demo = tmp_path / "demo.npz"
    write_npz_atomic(demo, poses=np.zeros((10, 72)), trans=np.zeros((10, 3)), betas=np.zeros(16),
                     gender=np.array("neutral"), mocap_framerate=np.float64(fps))
    out = tmp_path / "motion.npz"
    code = main(["retarget", str(demo), "--robot", "g1", "--out", str(out)])
    lo, hi = FRAME_RATE_RANGE_HZ
    _one_line_error(code, capsys.readouterr().err, "demo.npz", "mocap_framerate", f"[{lo:g}, {hi:g}] Hz")
    assert not out.exists() and not out.with_suffix(".report.json").exists()


# --------------------------------------------------------------------------- preview: corrupt speech.wav

def test_preview_rejects_a_corrupt_speech_wav(tmp_path, capsys, g1):
    folder = tmp_path / "out"
    folder.mkdir()
    t = np.arange(31) / 30.0
    np.savez(folder / "trajectory.npz", t=t, q=np.tile(g1.neutral, (len(t), 1)),
             joint_names=np.array(g1.joint_names), rate=np.float64(30.0))
    (folder / "speech.wav").write_bytes(_wav_bytes()[:44 + 1001])
    code = main(["preview", str(folder)])
    _one_line_error(code, capsys.readouterr().err, "speech.wav", ": data: ")
    assert not (folder / "preview.html").exists()


# --------------------------------------------------------------------------- library build: no clip left

def _build_tool():
    spec = importlib.util.spec_from_file_location("build_library_tool",
                                                  _paths.project_root() / "tools" / "build_library.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


@pytest.mark.parametrize("allow", [False, True])
def test_build_with_every_demonstration_rejected_writes_nothing(tmp_path, capsys, allow):
    demos = tmp_path / "demos"
    demos.mkdir()
    for name in ("one", "two"):
        shutil.copy(DEMOS / "beat.npz", demos / f"{name}.npz")
        (demos / f"{name}.toml").write_text(f'label = "{name}"\ntype = "beat"\n')      # no hands: rejected
    out = tmp_path / "library"
    args = ["--robot", "g1", "--demos", str(demos), "--out", str(out), "--jobs", "1", "--no-progress"]
    code = _build_tool().main(args + (["--allow-rejects"] if allow else []))
    line = _one_line_error(code, capsys.readouterr().err, str(demos), "one.toml: hands: missing", "(and 1 more)")
    assert "no library written" in line
    assert not out.exists()


def test_build_without_demonstrations_writes_nothing(tmp_path, capsys):
    demos = tmp_path / "empty"
    demos.mkdir()
    out = tmp_path / "library"
    code = _build_tool().main(["--robot", "g1", "--demos", str(demos), "--out", str(out), "--jobs", "1",
                               "--no-progress", "--allow-rejects"])
    _one_line_error(code, capsys.readouterr().err, str(demos), "no demonstrations")
    assert not out.exists()


def test_an_empty_library_is_never_saved_or_loaded(tmp_path, g1):
    from wavesync_motion.gestures.store import MANIFEST, GestureLibrary

    with pytest.raises(InputError, match="clips: the g1 library has no clips; nothing written"):
        GestureLibrary(g1).save(tmp_path / "lib")
    assert not (tmp_path / "lib").exists()
    folder = tmp_path / "hand_made"
    folder.mkdir()
    manifest = GestureLibrary.default("g1").manifest()
    manifest["clips"] = {}
    (folder / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(InputError, match="manifest.json: clips: no clips"):
        GestureLibrary.load(folder, g1)


# --------------------------------------------------------------------------- URDF and meshes: native stderr

def _profile(tmp_path: Path, urdf_name: str) -> Path:
    text = (_paths.data_dir("robots") / "g1.toml").read_text()
    edited = text.replace('package = "example-robot-data"\npath = "robots/g1_description/urdf/g1_29dof_rev_1_0.urdf"',
                          f'file = "{urdf_name}"')
    assert edited != text
    path = tmp_path / "robot.toml"
    path.write_text(edited)
    return path


@pytest.mark.parametrize("urdf, detail", [
    ('<robot name="x"><link name="a"/><joint name="j" type="revolute"><parent link="a"/></joint></robot>',
     "does not specify limits"),
    ("this is not XML <<<", "XML_ERROR_PARSING"),
])
def test_unparsable_urdf_is_one_line(tmp_path, capfd, urdf, detail):
    (tmp_path / "bad.urdf").write_text(urdf)
    profile = _profile(tmp_path, "bad.urdf")
    demo = DEMOS / "beat.npz"
    out = tmp_path / "motion.npz"
    code = main(["retarget", str(demo), "--robot", str(profile), "--out", str(out)])
    captured = capfd.readouterr()
    _one_line_error(code, captured.err, "robot.toml: urdf: cannot parse", "bad.urdf", detail)
    assert "urdf_parser" not in captured.err and not out.exists()


def _urdf_with_bad_mesh(tmp_path: Path, g1) -> Path:
    mesh = "package://example-robot-data/robots/g1_description/meshes/pelvis_contour_link.STL"
    text = g1.urdf_path.read_text()
    assert mesh in text
    (tmp_path / "bad.stl").write_bytes(b"\x01\x02 this is no mesh " * 20)
    (tmp_path / "meshy.urdf").write_text(text.replace(mesh, str(tmp_path / "bad.stl")))
    return _profile(tmp_path, "meshy.urdf")


def test_bad_mesh_is_one_line(tmp_path, capfd, g1):
    robot = Robot.load(_urdf_with_bad_mesh(tmp_path, g1))   # the kinematic model needs no mesh
    with pytest.raises(ProfileError) as exc:
        build_collision_model(robot)
    msg = str(exc.value)
    assert "robot.toml: urdf: cannot load the collision meshes" in msg and "bad.stl" in msg and "\n" not in msg
    assert "From file" not in msg and "in function" not in msg
    assert capfd.readouterr().err == ""
    # the same through the CLI: PlaCo loads the meshes when the retargeter is built
    out = tmp_path / "motion.npz"
    code = main(["retarget", str(DEMOS / "beat.npz"), "--robot", str(robot.profile.path), "--out", str(out)])
    _one_line_error(code, capfd.readouterr().err, "robot.toml: urdf:", "bad.stl")
    assert not out.exists()
