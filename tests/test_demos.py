"""The authored human demonstrations in ``retarget/demos/`` and their compiler."""
from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from wavesync_motion._errors import InputError
from wavesync_motion.mocap.smpl import JOINT_INDEX, default_skeleton, forward_kinematics, load_amass

PROJECT_ROOT = Path(__file__).resolve().parent.parent
DEMOS_DIR = PROJECT_ROOT / "retarget" / "demos"
SOURCES_DIR = DEMOS_DIR / "sources"


def _load_tool():
    spec = importlib.util.spec_from_file_location("author_demos", PROJECT_ROOT / "tools" / "author_demos.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["author_demos"] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


author = _load_tool()

#: Every demonstration (authored or captured) and the authored ones (with a source).
ALL_LABELS = sorted(p.stem for p in DEMOS_DIR.glob("*.npz"))
LABELS = sorted(p.stem for p in SOURCES_DIR.glob("*.toml") if not p.name.startswith("_"))

#: Actions of the paper's scenarios (S1–S5) plus the everyday vocabulary the library covers.
REQUIRED_LABELS = {
    "hello", "welcome", "our", "point", "small", "bypass", "big", "tall", "wide", "attention", "no",
    "safety_line", "wait", "beat", "present", "think", "that", "stop",
}
#: Words of the scenarios' scripts that must retrieve a demonstration by synonym.
SCENARIO_WORDS = {
    "hello", "everyone", "welcome", "our", "research", "issue", "small", "overlooked", "significant",
    "enormous", "high", "large", "attention", "must not", "not", "safety line", "wait", "moment",
}
SIDECAR_KEYS = {"label", "type", "hands", "tags", "synonyms"}
#: Rest-pose tolerance of the first and last frames [deg].
REST_TOLERANCE_DEG = 3.0
#: Human-like and robot-friendly bounds on the wrist: speed [m/s], acceleration [m/s²].
MAX_WRIST_SPEED = 2.5
MAX_WRIST_ACCEL = 30.0


def _sidecar(label: str) -> dict:
    with (DEMOS_DIR / f"{label}.toml").open("rb") as fh:
        return tomllib.load(fh)


@pytest.fixture(scope="module")
def kinematics():
    """label → (body-frame positions (T, 22, 3) [m]: x left, y up, z forward, pelvis at 0; sidecar; motion)."""
    skeleton = default_skeleton()
    out = {}
    for label in LABELS:
        motion = load_amass(DEMOS_DIR / f"{label}.npz")
        positions, _ = forward_kinematics(motion.poses, motion.trans, skeleton)
        world = positions - positions[:, :1]
        # AMASS world (z up, facing -y) → body frame (x left, y up, z forward).
        body = np.stack([world[..., 0], world[..., 2], -world[..., 1]], axis=-1)
        out[label] = (body, _sidecar(label), motion)
    return out


def _joint(body: np.ndarray, name: str) -> np.ndarray:
    return body[:, JOINT_INDEX[name]]


def _stroke_frame(sidecar: dict, motion) -> int:
    return int(round(sidecar["stroke_s"] * motion.fps))


def test_the_demo_folder_is_not_empty():
    assert len(LABELS) >= 18, LABELS
    assert set(LABELS) <= set(ALL_LABELS), "compile the sources: python tools/author_demos.py"


@pytest.mark.parametrize("label", ALL_LABELS)
def test_every_demo_loads_and_has_a_sidecar(label):
    motion = load_amass(DEMOS_DIR / f"{label}.npz")
    assert motion.n_frames >= 2
    side = _sidecar(label)
    assert SIDECAR_KEYS <= set(side)
    assert side["label"] == label
    assert side["type"] in ("beat", "deictic", "iconic", "metaphoric")
    assert side["hands"] in ("left", "right", "both")
    if "stroke_s" in side:
        assert 0.0 < side["stroke_s"] < motion.duration_s


@pytest.mark.parametrize("label", LABELS)
def test_amass_layout(label):
    with np.load(DEMOS_DIR / f"{label}.npz", allow_pickle=False) as data:
        assert set(data.files) == {"poses", "trans", "betas", "gender", "mocap_framerate"}
        n = data["poses"].shape[0]
        assert data["poses"].shape == (n, 156) and data["poses"].dtype == np.float64
        assert data["trans"].shape == (n, 3)
        assert data["betas"].shape == (16,) and not data["betas"].any()
        assert str(data["gender"]) == "neutral"
        assert float(data["mocap_framerate"]) == 30.0
        assert not data["poses"][:, 66:].any(), "hand poses must be zero"
        # Root orientation: +90° about x, y-up SMPL → z-up AMASS, every frame.
        np.testing.assert_allclose(data["poses"][:, :3], np.tile([np.pi / 2, 0, 0], (n, 1)), atol=1e-6)
        # Legs stay at rest (upper-body gestures).
        for joint in ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
                      "left_foot", "right_foot"):
            i = JOINT_INDEX[joint]
            assert not data["poses"][:, 3 * i:3 * i + 3].any(), joint


@pytest.mark.parametrize("label", LABELS)
def test_duration_is_that_of_a_human_gesture(label):
    motion = load_amass(DEMOS_DIR / f"{label}.npz")
    assert motion.fps == 30.0
    assert 1.2 <= motion.duration_s <= 3.0, motion.duration_s


@pytest.mark.parametrize("label", LABELS)
def test_starts_and_ends_at_the_rest_pose(label):
    rest = author.load_rest_pose(SOURCES_DIR / author.REST_FILE)
    motion = load_amass(DEMOS_DIR / f"{label}.npz")
    for name, i in JOINT_INDEX.items():
        if i == 0:
            continue
        r_rest = Rotation.from_quat(author.euler_to_quat_xyzw(rest.get(name, (0.0, 0.0, 0.0))))
        for frame in (0, -1):
            delta = (Rotation.from_rotvec(np.array(motion.poses[frame, i])).inv() * r_rest).magnitude()
            assert np.degrees(delta) < REST_TOLERANCE_DEG, (name, frame, np.degrees(delta))


@pytest.mark.parametrize("label", LABELS)
def test_sidecar_fields(label):
    side = _sidecar(label)
    assert SIDECAR_KEYS <= set(side)
    assert side["label"] == label
    assert side["type"] in ("beat", "deictic", "iconic", "metaphoric")
    assert side["hands"] in ("left", "right", "both")
    for key in ("tags", "synonyms"):
        assert side[key] and all(isinstance(s, str) and s == s.strip().lower() for s in side[key])
    duration = load_amass(DEMOS_DIR / f"{label}.npz").duration_s
    assert 0.15 * duration < side["stroke_s"] < 0.75 * duration, "a stroke needs a preparation and a retraction"


def test_vocabulary_is_covered():
    assert REQUIRED_LABELS <= set(LABELS), REQUIRED_LABELS - set(LABELS)
    words = set(ALL_LABELS)
    for label in ALL_LABELS:
        words.update(_sidecar(label)["synonyms"])
    assert SCENARIO_WORDS <= words, SCENARIO_WORDS - words
    assert {"huge", "enormous", "large", "significant"} <= set(_sidecar("big")["synonyms"])


def test_labels_are_unique():
    labels = [_sidecar(label)["label"] for label in ALL_LABELS]
    assert len(labels) == len(set(labels))


def test_recompilation_is_byte_identical():
    demos = author.compile_all(SOURCES_DIR)
    assert author.differing_files(demos, DEMOS_DIR) == []
    again = author.compile_all(SOURCES_DIR)
    for a, b in zip(demos, again):
        assert a.sidecar == b.sidecar
        for key in a.arrays:
            assert a.arrays[key].tobytes() == b.arrays[key].tobytes()


def test_check_flag(tmp_path):
    assert author.main(["--check"]) == 0
    assert author.main(["--check", "--out", str(tmp_path)]) == 1  # nothing compiled there yet
    assert author.main(["--out", str(tmp_path)]) == 0
    assert author.main(["--check", "--out", str(tmp_path)]) == 0
    (tmp_path / "beat.toml").write_text("label = 'beat'\n")
    assert author.main(["--check", "--out", str(tmp_path)]) == 1


def _bad_source(tmp_path: Path, old: str, new: str) -> Path:
    src = tmp_path / "sources"
    src.mkdir()
    shutil.copy(SOURCES_DIR / author.REST_FILE, src / author.REST_FILE)
    text = (SOURCES_DIR / "beat.toml").read_text()
    assert old in text
    (src / "beat.toml").write_text(text.replace(old, new, 1))
    return src


@pytest.mark.parametrize("old, new, field", [
    ('t = 1.5\nphase = "rest"', 't = 3.5\nphase = "rest"', "keyframe"),
    ("right_elbow = [18, 83, 0]", "right_elbw = [18, 83, 0]", "right_elbw"),
    ('type = "beat"', 'type = "emblem"', "type"),
    ("right_elbow = [18, 83, 0]", "right_elbow = [18, 83]", "right_elbow"),
])
def test_bad_sources_are_reported_with_the_field(tmp_path, old, new, field):
    src = _bad_source(tmp_path, old, new)
    with pytest.raises(InputError) as info:
        author.compile_all(src)
    assert field in str(info.value) and "beat.toml" in str(info.value)


def test_interpolation_passes_through_the_keyframes():
    rest, sources = author.load_sources(SOURCES_DIR)
    source = next(s for s in sources if s.label == "no")
    rotvec = author.sample_local_rotations(source, rest)
    for key in source.keyframes:
        if key.phase == "rest":
            continue
        frame = int(round(key.t_s * author.FPS))
        if abs(frame / author.FPS - key.t_s) > 1e-9:
            continue
        for name, euler in key.euler_deg.items():
            want = Rotation.from_quat(author.euler_to_quat_xyzw(euler))
            got = Rotation.from_rotvec(rotvec[frame, JOINT_INDEX[name]])
            assert np.degrees((want.inv() * got).magnitude()) < 1e-6


# ------------------------------------------------------------------ kinematic checks


@pytest.mark.parametrize("label", LABELS)
def test_hands_field_matches_the_moving_wrist(kinematics, label):
    body, side, _ = kinematics[label]
    disp = {hand: np.linalg.norm(_joint(body, f"{hand}_wrist") - _joint(body, f"{hand}_wrist")[0], axis=1).max()
            for hand in ("left", "right")}
    if side["hands"] == "both":
        assert min(disp.values()) > 0.25, disp
        assert 0.67 < disp["left"] / disp["right"] < 1.5, disp
    else:
        other = "left" if side["hands"] == "right" else "right"
        assert disp[side["hands"]] > 0.3, disp
        assert disp[other] < 0.1, disp


@pytest.mark.parametrize("label", LABELS)
def test_wrist_speed_and_acceleration_are_human(kinematics, label):
    body, _, motion = kinematics[label]
    for hand in ("left_wrist", "right_wrist"):
        p = _joint(body, hand)
        v = np.gradient(p, 1.0 / motion.fps, axis=0)
        a = np.gradient(v, 1.0 / motion.fps, axis=0)
        assert np.linalg.norm(v, axis=1).max() <= MAX_WRIST_SPEED, (hand, np.linalg.norm(v, axis=1).max())
        assert np.linalg.norm(a, axis=1).max() <= MAX_WRIST_ACCEL, (hand, np.linalg.norm(a, axis=1).max())
        # at rest at both ends: the first and last steps move less than 5 mm
        assert np.linalg.norm(p[1] - p[0]) < 0.005 and np.linalg.norm(p[-1] - p[-2]) < 0.005


def _at_stroke(kinematics, label, joint):
    body, side, motion = kinematics[label]
    return _joint(body, joint)[_stroke_frame(side, motion)]


def test_hello_raises_the_right_hand_above_the_shoulder(kinematics):
    body, _, _ = kinematics["hello"]
    above = _joint(body, "right_wrist")[:, 1] - _joint(body, "right_shoulder")[:, 1]
    assert above.max() > 0.15


def test_hello_waves_side_to_side(kinematics):
    body, side, motion = kinematics["hello"]
    x = _joint(body, "right_wrist")[:, 0]
    start = _stroke_frame(side, motion) - 3
    reversals = np.sum(np.diff(np.sign(np.diff(x[start:start + 30]))) != 0)
    assert reversals >= 2


@pytest.mark.parametrize("label, min_forward", [
    ("point", 0.35), ("stop", 0.35), ("you", 0.3), ("present", 0.2), ("wait", 0.2), ("attention", 0.15),
])
def test_forward_reach(kinematics, label, min_forward):
    body, _, _ = kinematics[label]
    forward = _joint(body, "right_wrist")[:, 2] - _joint(body, "spine3")[:, 2]
    assert forward.max() > min_forward, forward.max()


def test_big_spreads_wide_and_up(kinematics):
    left, right = _at_stroke(kinematics, "big", "left_wrist"), _at_stroke(kinematics, "big", "right_wrist")
    assert np.linalg.norm(left - right) > 1.2
    assert min(left[1], right[1]) > _at_stroke(kinematics, "big", "left_shoulder")[1]


def test_wide_spreads_horizontally(kinematics):
    left, right = _at_stroke(kinematics, "wide", "left_wrist"), _at_stroke(kinematics, "wide", "right_wrist")
    assert abs(left[0] - right[0]) > 1.0
    assert max(left[1], right[1]) < _at_stroke(kinematics, "wide", "left_shoulder")[1]


def test_small_brings_the_hands_close(kinematics):
    left, right = _at_stroke(kinematics, "small", "left_wrist"), _at_stroke(kinematics, "small", "right_wrist")
    assert np.linalg.norm(left - right) < 0.15
    assert min(left[2], right[2]) > 0.25  # in front of the body


@pytest.mark.parametrize("label", ["tall", "attention"])
def test_hand_raised_above_the_head(kinematics, label):
    assert _at_stroke(kinematics, label, "right_wrist")[1] > _at_stroke(kinematics, label, "head")[1]


@pytest.mark.parametrize("label, hands", [("our", ("left", "right")), ("me", ("right",))])
def test_hands_to_the_chest(kinematics, label, hands):
    chest = _at_stroke(kinematics, label, "spine3")
    for hand in hands:
        wrist = _at_stroke(kinematics, label, f"{hand}_wrist")
        assert abs(wrist[0]) < 0.12 and 0.0 < wrist[2] - chest[2] < 0.25 and wrist[1] > chest[1]


def test_think_brings_the_hand_to_the_chin(kinematics):
    wrist, head = _at_stroke(kinematics, "think", "right_wrist"), _at_stroke(kinematics, "think", "head")
    assert np.linalg.norm(wrist - head) < 0.25 and wrist[1] < head[1]


def test_that_points_to_the_side(kinematics):
    wrist = _at_stroke(kinematics, "that", "right_wrist")
    assert wrist[0] < -0.45 and wrist[2] > 0.2


@pytest.mark.parametrize("label", ["bypass", "safety_line", "everyone"])
def test_sweeps_cover_a_lateral_extent(kinematics, label):
    body, _, _ = kinematics[label]
    x = _joint(body, "right_wrist")[:, 0]
    assert x.max() - x.min() > 0.3


def test_safety_line_is_horizontal(kinematics):
    body, side, motion = kinematics["safety_line"]
    rest, sources = author.load_sources(SOURCES_DIR)
    keys = next(s for s in sources if s.label == "safety_line").keyframes
    prep = next(k.t_s for k in keys if k.phase == "prep")
    end = next(k.t_s for k in keys if k.phase == "hold")
    sweep = _joint(body, "right_wrist")[int(prep * motion.fps):int(end * motion.fps) + 1]
    assert np.ptp(sweep[:, 0]) > 0.4 and np.ptp(sweep[:, 1]) < 0.1


def test_no_wags_side_to_side(kinematics):
    body, _, _ = kinematics["no"]
    x = _joint(body, "right_wrist")[:, 0]
    moving = np.abs(np.diff(x)) > 1e-3
    signs = np.sign(np.diff(x))[moving]
    assert np.sum(signs[1:] != signs[:-1]) >= 3


def test_beat_strikes_downward(kinematics):
    body, side, motion = kinematics["beat"]
    y = _joint(body, "right_wrist")[:, 1]
    stroke = _stroke_frame(side, motion)
    assert y[:stroke].max() - y[stroke] > 0.08


def test_welcome_opens_the_arms(kinematics):
    left, right = _at_stroke(kinematics, "welcome", "left_wrist"), _at_stroke(kinematics, "welcome", "right_wrist")
    assert abs(left[0] - right[0]) > 0.9 and min(left[2], right[2]) > 0.15
