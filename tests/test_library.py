"""Gesture library: retrieval, round trips, rejections, the committed libraries, limits."""
from __future__ import annotations

import hashlib
import importlib.util
import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion import _paths
from wavesync_motion._errors import InputError
from wavesync_motion.checks.topp import ToppraFailure
from wavesync_motion.gestures.build import build_library
from wavesync_motion.gestures.canonical_json import dumps_json
from wavesync_motion.gestures.clip import Clip
from wavesync_motion.gestures.clip_build import build_clip
from wavesync_motion.gestures.errors import DemoRejected, UnknownGesture
from wavesync_motion.gestures.retrieval import retrieval_key
from wavesync_motion.gestures.sidecar import Sidecar
from wavesync_motion.gestures.store import MANIFEST, GestureLibrary
from wavesync_motion.gestures.style import EMOTION_RANGES, Style
from wavesync_motion.mocap.robot_motion import RobotMotion

ROOT = Path(__file__).resolve().parents[1]
DEMOS = _paths.data_dir("retarget") / "demos"
LIBRARY = _paths.data_dir("library")
#: Demonstrations the Talos build rejects (hand error p95 above 15 % of its arm).
@pytest.fixture(scope="module")
def g1_library(g1):
    return GestureLibrary.load(LIBRARY / "g1", g1)


@pytest.fixture(scope="module")
def talos_library(talos):
    return GestureLibrary.load(LIBRARY / "talos", talos)


# --------------------------------------------------------------------------- retrieval


@pytest.mark.parametrize("word, label, how", [
    ("beat", "beat", "label"),
    ("safety_line", "safety_line", "label"),
    ("Safety lines!", "safety_line", "label"),      # case, punctuation, plural, phrase
    ("POINTING", "point", "label"),                 # -ing
    ("point at them", "point", "label"),            # a phrase's single words, after the phrase
    ("hi", "hello", "synonym"),
    ("waving", "hello", "synonym"),                 # -ing + silent e (synonym "wave")
    ("Good Morning", "hello", "synonym"),           # multi-word synonym
    ("not", "no", "synonym"),                       # exact spelling beats attention's stemmed "note"
    ("greetings", "hello", "synonym"),
    ("baton", "beat", "tag"),
    ("sizes", "big", "tag"),                        # shared tag: first label in sorted order
    ("xyzzy", "beat", "fallback"),
    ("", "beat", "fallback"),
    (None, "beat", "fallback"),
])
def test_find_falls_through_label_synonym_tag_fallback(g1_library, word, label, how):
    clip, found = g1_library.find(word)
    assert (clip.label, found) == (label, how)


def test_fallback_is_logged_and_get_is_exact(g1_library, caplog):
    with caplog.at_level(logging.INFO, logger="wavesync_motion.gestures.store"):
        g1_library.find("quantum chromodynamics")
    assert "no gesture for 'quantum chromodynamics'" in caplog.text
    assert g1_library.get("hello").label == "hello"
    with pytest.raises(UnknownGesture) as err:
        g1_library.get("Hello")
    assert isinstance(err.value, KeyError) and "known labels: attention, beat" in str(err.value)


def test_fallback_without_a_beat_label(g1_library, g1):
    lib = GestureLibrary(g1, [g1_library.get("point"), g1_library.get("hello")])
    assert lib.find("nothing like it") == (None, "none")    # no beat: no gesture, not another type
    assert lib.default_label is None


def test_normalization():
    assert retrieval_key("Safety-Lines!") == retrieval_key("safety_line")
    assert retrieval_key("stopping") == retrieval_key("stops") == retrieval_key("stop")
    assert retrieval_key("Waved", stem=False) == "waved"


def test_vocabulary_and_labels(g1_library):
    vocab = g1_library.vocabulary()
    assert list(vocab) == list(g1_library.labels) and len(vocab) == 21
    assert vocab["hello"][:2] == ["hello", "hi"] and "greeting" in vocab["hello"]
    assert all(len(set(words)) == len(words) for words in vocab.values())


# --------------------------------------------------------------------------- files


def test_round_trip_save_load_equal(g1_library, g1, tmp_path):
    g1_library.save(tmp_path / "lib")
    for f in (LIBRARY / "g1").glob("*.json"):        # byte-identical to the committed files
        assert (tmp_path / "lib" / f.name).read_bytes() == f.read_bytes(), f.name
    again = GestureLibrary.load(tmp_path / "lib", g1)
    assert again == g1_library
    clip = again.get("beat")
    assert np.array_equal(clip.keyframes, g1_library.get("beat").keyframes)
    assert clip.dmp == g1_library.get("beat").dmp


def test_save_removes_stale_clip_files(g1_library, g1, tmp_path):
    g1_library.save(tmp_path)
    GestureLibrary(g1, [g1_library.get("beat")]).save(tmp_path)
    assert sorted(p.name for p in tmp_path.glob("*.json")) == ["beat.json", MANIFEST]
    assert GestureLibrary.load(tmp_path, g1).labels == ("beat",)


def test_load_validates_version_robot_and_hash(g1_library, g1, talos, tmp_path):
    g1_library.save(tmp_path)
    with pytest.raises(InputError, match="built for 'g1', not 'talos'"):
        GestureLibrary.load(tmp_path, talos)
    manifest = (tmp_path / MANIFEST).read_text()
    (tmp_path / MANIFEST).write_text(manifest.replace("wavesync-library/1", "wavesync-library/0"))
    with pytest.raises(InputError, match="format"):
        GestureLibrary.load(tmp_path, g1)
    (tmp_path / MANIFEST).write_text(manifest)
    beat = tmp_path / "beat.json"
    beat.write_text(beat.read_text().replace('"type": "beat"', '"type": "iconic"'))
    with pytest.raises(InputError, match="sha256"):
        GestureLibrary.load(tmp_path, g1)
    with pytest.raises(InputError, match="manifest not found"):
        GestureLibrary.load(tmp_path / "nowhere", g1)


def test_files_are_deterministic_and_machine_independent():
    for robot in ("g1", "talos"):
        for f in (LIBRARY / robot).glob("*.json"):
            text = f.read_text()
            assert "/work" not in text and "solve_fps" not in text and "ik_frames_per_s" not in text, f
            assert dumps_json(json.loads(text)) == text, f   # already rounded, sorted, canonical


# --------------------------------------------------------------------------- clips


def test_clip_contents(g1_library):
    for clip in g1_library:
        rec = clip.record
        assert clip.joint_names == g1_library.robot.joint_names
        assert clip.keyframes.shape == (rec["retarget"]["frames"], 17) and not clip.keyframes.flags.writeable
        assert clip.nominal_duration_s >= clip.demo_duration_s
        assert clip.nominal_duration_s >= 1.05 * clip.topp_min_duration_s - 1e-9
        assert 0.0 < clip.stroke_phase < 1.0 and clip.stroke_source == "sidecar"   # all demos give stroke_s
        assert rec["source"]["path"] == f"retarget/demos/{clip.label}.npz"
        sha = hashlib.sha256((DEMOS / f"{clip.label}.npz").read_bytes()).hexdigest()
        assert rec["source"]["sha256"] == sha
        assert rec["dmp_fit"]["max_relative_rms"] <= 0.01 and rec["dmp_fit"]["reproduction_ok"]


def test_every_clip_reproduces_its_demonstration_within_1_percent(g1_library, talos_library):
    """Recomputed from the stored DMP (at the nominal duration, tau maps time exactly)
    against the stored keyframes: RMS error <= 1% of each joint's range of motion
    (at least MIN_RANGE_OF_MOTION, for joints the demonstration holds still)."""
    from wavesync_motion.gestures.dmp_fit import MIN_RANGE_OF_MOTION

    for lib in (g1_library, talos_library):
        for clip in lib:
            q = clip.keyframes
            t = np.arange(len(q)) / clip.fps * (clip.nominal_duration_s / clip.demo_duration_s)
            y = clip.dmp.rollout(np.minimum(t, clip.nominal_duration_s), derivatives=False).q
            rms = np.sqrt(np.mean((y - q) ** 2, axis=0))
            rel = rms / np.maximum(np.ptp(q, axis=0), MIN_RANGE_OF_MOTION)
            assert rel.max() <= 0.01 + 1e-9, (lib.robot.name, clip.label, clip.joint_names[int(rel.argmax())], rel.max())


def test_nominal_rollout_is_feasible_and_stroke_is_at_phi(g1_library, talos_library):
    for lib in (g1_library, talos_library):
        for clip in lib:
            r = clip.rollout()
            assert r.duration_s == pytest.approx(clip.nominal_duration_s)
            assert r.feasible, (lib.robot.name, clip.label, r.velocity_ratio, r.acceleration_ratio)
            assert r.stroke_time_s == pytest.approx(clip.stroke_phase * clip.nominal_duration_s)
            assert clip.min_duration() >= 0.95 * clip.topp_min_duration()


def test_rollout_duration_style_and_caches(g1_library):
    clip = g1_library.get("hello")
    r = clip.rollout("happy", rate_hz=100.0, duration_s=6.0, seed=3)
    assert r.t_s[-1] == pytest.approx(6.0) and r.q.shape == (601, 17) and r.tau == pytest.approx(6.0 / clip.nominal_duration_s, 1e-2)
    assert r.style.emotion == "happy" and r.stroke_time_s == pytest.approx(6.0 * clip.stroke_phase)
    assert np.allclose(r.q[0], clip.dmp.start, atol=1e-6)
    d1 = clip.topp_min_duration("happy", seed=3)
    assert clip.topp_min_duration("happy", seed=3) == d1       # cached
    # the build and the pipeline bound a clip with the same function (9 digits stored)
    assert clip.topp_min_duration() == pytest.approx(clip.topp_min_duration_s, rel=1e-8)
    fast = clip.rollout(duration_s=0.5 * clip.min_duration())
    assert not fast.feasible
    with pytest.raises(Exception, match="exceeds the limits"):
        clip.rollout(duration_s=0.5 * clip.min_duration(), strict=True)


def test_every_styled_rollout_stays_within_position_limits(g1_library, talos_library):
    """All clips x all emotions at the corners of their ranges (amplitude, offset,
    anticipation; perturbation at its maximum, two noise seeds)."""
    failures = []
    for lib in (g1_library, talos_library):
        lo, hi = lib.robot.lower, lib.robot.upper
        for emotion, ranges in EMOTION_RANGES.items():
            styles = [Style(emotion, a, ranges.tempo[1], an, off, ranges.perturbation[1], seed)
                      for a in ranges.amplitude for off in ranges.offset for an in ranges.anticipation
                      for seed in (0, 1)]
            for clip in lib:
                for style in styles:
                    try:
                        q = clip.rollout(style, rate_hz=50.0).q
                    except Exception as exc:   # noqa: BLE001 - collect every failure
                        failures.append(f"{lib.robot.name}/{clip.label}/{emotion}: {exc}")
                        continue
                    if np.any(q < lo) or np.any(q > hi):
                        failures.append(f"{lib.robot.name}/{clip.label}/{emotion}: leaves the limits")
    assert not failures, failures


# --------------------------------------------------------------------------- rejections


def _demo_folder(tmp_path: Path, labels=("beat",)) -> Path:
    folder = tmp_path / "demos"
    folder.mkdir()
    for label in labels:
        shutil.copy(DEMOS / f"{label}.npz", folder)
        shutil.copy(DEMOS / f"{label}.toml", folder)
    return folder


def _sidecar(folder: Path, name: str, text: str, npz_from: str = "beat") -> None:
    shutil.copy(DEMOS / f"{npz_from}.npz", folder / f"{name}.npz")
    (folder / f"{name}.toml").write_text(text)


def test_build_rejects_each_bad_demonstration_kind(tmp_path):
    folder = _demo_folder(tmp_path)
    ok = 'type = "beat"\nhands = "right"\n'
    _sidecar(folder, "a_missing", 'type = "beat"\nhands = "right"\n')
    _sidecar(folder, "b_type", 'label = "b_type"\ntype = "dance"\nhands = "right"\n')
    _sidecar(folder, "c_hands", 'label = "c_hands"\ntype = "beat"\nhands = "three"\n')
    _sidecar(folder, "d_stroke", f'label = "d_stroke"\n{ok}stroke_s = 9.0\n')
    _sidecar(folder, "e_dup", f'label = "beat"\n{ok}')
    _sidecar(folder, "f_toml", 'label = "f_toml\n')
    _sidecar(folder, "g_unknown", f'label = "g_unknown"\n{ok}synonym = ["x"]\n')
    (folder / "h_nosidecar.npz").write_bytes((DEMOS / "beat.npz").read_bytes())
    _sidecar(folder, "i_corrupt", f'label = "i_corrupt"\n{ok}')
    (folder / "i_corrupt.npz").write_bytes(b"not a zip")
    result = build_library("g1", folder, jobs=1)
    assert result.library.labels == ("beat",)
    got = {Path(r.source).stem: (r.kind, r.message) for r in result.rejections}
    expected = {"a_missing": ("sidecar", "label: missing"), "b_type": ("sidecar", "unknown type 'dance'"),
                "c_hands": ("sidecar", "unknown hands 'three'"), "d_stroke": ("sidecar", "stroke_s: 9.0 s is not inside the clip"),
                "e_dup": ("duplicate", "duplicate label 'beat'"), "f_toml": ("sidecar", "not valid TOML"),
                "g_unknown": ("sidecar", "synonym: unknown field"), "h_nosidecar": ("sidecar", "sidecar not found"),
                "i_corrupt": ("load", "not an .npz archive")}
    assert set(got) == set(expected)
    for name, (kind, text) in expected.items():
        assert got[name][0] == kind and text in got[name][1], (name, got[name])
        assert name in got[name][1] and "\n" not in got[name][1]          # one line naming the file


def test_unreachable_and_infeasible_are_rejected(g1, g1_retargeter, monkeypatch):
    import wavesync_motion.gestures.clip_build as clip_build

    demo = DEMOS / "beat.npz"
    monkeypatch.setattr(clip_build, "UNREACHABLE_HAND_ERROR_FRACTION", 0.01)   # 4 mm on the G1
    with pytest.raises(DemoRejected, match="unreachable on g1: hand error p95") as err:
        build_clip(demo, g1, g1_retargeter)
    assert err.value.kind == "unreachable" and err.value.field == "motion"
    monkeypatch.undo()

    def no_topp(*args, label="gesture", **kwargs):
        raise ToppraFailure(label, "FailUncontrollable", "test")

    import wavesync_motion.gestures.preparation as gesture

    monkeypatch.setattr(gesture, "topp_min_duration", no_topp)
    with pytest.raises(DemoRejected, match="infeasible under g1's limits: TOPP-RA returned FailUncontrollable") as err:
        build_clip(demo, g1, g1_retargeter)
    assert err.value.kind == "infeasible"


def test_build_tool_exit_code(tmp_path, monkeypatch):
    folder = _demo_folder(tmp_path)
    _sidecar(folder, "bad", 'label = "bad"\ntype = "beat"\n')
    spec = importlib.util.spec_from_file_location("build_library_tool",
                                                  _paths.project_root() / "tools" / "build_library.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    args = ["--robot", "g1", "--demos", str(folder), "--out", str(tmp_path / "out"), "--jobs", "1", "--no-progress"]
    assert tool.main(args) == 1
    assert GestureLibrary.load(tmp_path / "out").labels == ("beat",)      # the rest still builds
    assert "REJECTED [sidecar]" in (tmp_path / "out" / "build.log").read_text()
    assert tool.main(args + ["--allow-rejects"]) == 0


def test_a_demonstration_that_crashes_is_rejected_not_fatal(tmp_path):
    """Anything a broken file raises becomes a rejection; the other clips still build."""
    folder = _demo_folder(tmp_path)
    _sidecar(folder, "broken", 'label = "broken"\ntype = "beat"\nhands = "right"\n')
    data = dict(np.load(folder / "beat.npz"))
    data["betas"] = np.array(["1.0"] * 16)                       # strings where numbers belong
    np.savez(folder / "broken.npz", **data)
    result = build_library("g1", folder, jobs=1)
    assert result.library.labels == ("beat",)
    (rej,) = result.rejections
    assert rej.kind == "load" and "betas" in rej.message and "broken.npz" in rej.message


def test_reserved_label_is_rejected():
    with pytest.raises(InputError, match="label.*reserved"):
        Sidecar.from_dict({"label": "manifest", "type": "beat", "hands": "right"}, "x.toml")


# --------------------------------------------------------------------------- robot-space clips


def test_add_robot_clip(g1_library, g1, tmp_path):
    beat = g1_library.get("beat")
    lib = GestureLibrary(g1)
    sidecar = {"label": "beat_copy", "type": "beat", "hands": "right", "synonyms": ["copy"]}
    clip = lib.add_robot_clip(RobotMotion(g1.joint_names, beat.keyframes, beat.fps), sidecar)
    assert clip.record["source"]["kind"] == "robot" and "hand_position_error_mm" not in clip.record["retarget"]
    assert np.allclose(clip.keyframes, beat.keyframes) and clip.stroke_source == "detected"
    assert lib.find("copies") == (clip, "synonym")
    with pytest.raises(DemoRejected, match="duplicate label"):
        lib.add_robot_clip(RobotMotion(g1.joint_names, beat.keyframes, beat.fps), sidecar)
    # a file with a subset of the joints (others neutral) and one with frames outside the limits
    right = [i for i, n in enumerate(g1.joint_names) if n.startswith("right_")]
    path = tmp_path / "wave.npz"
    np.savez(path, joint_names=np.array([g1.joint_names[i] for i in right]), q=beat.keyframes[:, right], fps=30.0)
    clip = lib.add_robot_clip(path, {"label": "wave", "type": "metaphoric", "hands": "right"})
    assert clip.record["retarget"]["missing_joints"][0] == "waist_yaw_joint"
    q = np.array(beat.keyframes)
    q[10:12, right[0]] = g1.upper[right[0]] + 0.3
    np.savez(path, joint_names=np.array(g1.joint_names), q=q, fps=30.0)
    with pytest.raises(DemoRejected, match="outside g1's position limits") as err:
        lib.add_robot_clip(path, {"label": "too_far", "type": "beat", "hands": "right"})
    assert err.value.kind == "limits"
    with pytest.raises(DemoRejected, match="not a robot-space clip"):
        lib.add_robot_clip(DEMOS / "beat.npz", {"label": "smpl", "type": "beat", "hands": "right"})
    lib.save(tmp_path / "lib")
    assert GestureLibrary.load(tmp_path / "lib", g1) == lib


def test_sidecar_validation():
    sc = Sidecar.from_dict({"label": "x", "type": "deictic", "hands": "both", "tags": ["a"], "stroke_s": 1})
    assert sc.stroke_s == 1.0 and sc.synonyms == ()
    for bad, field in (({"label": "X y", "type": "beat", "hands": "left"}, "label"),
                       ({"label": "x", "type": "beat", "hands": "left", "tags": "a"}, "tags"),
                       ({"label": "x", "type": "beat", "hands": "left", "stroke_s": -1}, "stroke_s"),
                       ({"label": "x", "type": "beat", "hands": "left", "stroke_s": True}, "stroke_s")):
        with pytest.raises(DemoRejected) as err:
            Sidecar.from_dict(bad, "s.toml")
        assert err.value.field == field and err.value.kind == "sidecar"


def test_clip_rejects_a_foreign_robot(g1_library, talos):
    with pytest.raises(InputError, match="joint_names"):
        Clip(g1_library.get("beat").to_dict(), talos)


@pytest.mark.parametrize("damage, field", [
    (lambda m, c: m.update(clips=[]), "clips"),
    (lambda m, c: m["clips"]["beat"].pop("file"), "clips.beat.file"),
    (lambda m, c: m.update(robot=["g1"]), "robot"),
])
def test_malformed_manifest_is_a_clear_error(g1_library, tmp_path, damage, field):
    folder = tmp_path / "lib"
    g1_library.save(folder)
    manifest = json.loads((folder / MANIFEST).read_text())
    damage(manifest, None)
    (folder / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(InputError, match=f"manifest.json: {field}"):
        GestureLibrary.load(folder)


def test_a_clip_whose_dmp_cuts_into_the_body_is_rejected(g1, g1_retargeter, monkeypatch):
    import wavesync_motion.checks.self_collision as self_collision

    real = self_collision.self_collision_distances
    frames = int(np.load(DEMOS / "beat.npz")["poses"].shape[0])
    # IK frames in collision: the retargeting report rejects the clip
    monkeypatch.setattr(self_collision, "self_collision_distances",
                        lambda robot, q, *a, **k: real(robot, q, *a, **k) - 1.0)
    with pytest.raises(DemoRejected) as err:
        build_clip(DEMOS / "beat.npz", g1, g1_retargeter)
    assert err.value.kind == "collision" and "frames in self-collision" in str(err.value)
    # IK frames clear but the DMP rollout (sampled at another count) cuts into the body
    monkeypatch.setattr(self_collision, "self_collision_distances",
                        lambda robot, q, *a, **k: real(robot, q, *a, **k) - (0.0 if len(q) == frames else 1.0))
    with pytest.raises(DemoRejected) as err:
        build_clip(DEMOS / "beat.npz", g1, g1_retargeter)
    assert err.value.kind == "collision" and "its DMP comes" in str(err.value)
