"""Any robot: the collision-pair curation reports what it drops (tiny URDFs made here)."""
from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion.robot_model.collision_pairs import (
    DROP_NEUTRAL_CLEARANCE,
    PAIRS_FILE_FORMAT,
    SHIPPED_PAIRS_FOLDER,
    CollisionCuration,
    curate_collision_pairs,
    mirror_link,
)
from wavesync_motion.robot_model.model import Robot

#: Shoulder-roll angles of the neutral pose [rad]: the forearms hang by the thighs,
#: the left one ~4.6 mm from its thigh, the right one ~5.6 mm (clearance: 5 mm).
LEFT_ROLL, RIGHT_ROLL = 0.0132, -0.0160


def _box(name: str, size: tuple[float, float, float], xyz: tuple[float, float, float]) -> str:
    s, p = " ".join(map(str, size)), " ".join(map(str, xyz))
    return (f'<link name="{name}"><collision><origin xyz="{p}"/><geometry><box size="{s}"/></geometry>'
            f'</collision><visual><origin xyz="{p}"/><geometry><box size="{s}"/></geometry></visual></link>')


def _urdf() -> str:
    """A torso, two thighs fixed to it and two arms (shoulder roll about x, elbow pitch
    about y) hanging straight down at zero, each forearm touching its thigh's outer face."""
    parts = [_box("torso", (0.2, 0.3, 0.4), (0.0, 0.0, 0.4))]
    for side, sign in (("left", 1), ("right", -1)):
        parts += [
            _box(f"{side}_thigh", (0.1, 0.06, 0.3), (0.0, sign * 0.15, 0.0)),
            f'<joint name="{side}_hip_fixed" type="fixed"><parent link="torso"/><child link="{side}_thigh"/>'
            '</joint>',
            _box(f"{side}_upper_arm", (0.04, 0.04, 0.2), (0.0, 0.0, -0.125)),
            f'<joint name="{side}_shoulder_roll_joint" type="revolute"><parent link="torso"/>'
            f'<child link="{side}_upper_arm"/><origin xyz="0 {sign * 0.2} 0.5"/><axis xyz="1 0 0"/>'
            '<limit lower="-1.0" upper="1.0" velocity="5" effort="10"/></joint>',
            _box(f"{side}_forearm", (0.04, 0.04, 0.25), (0.0, 0.0, -0.125)),
            f'<joint name="{side}_elbow_joint" type="revolute"><parent link="{side}_upper_arm"/>'
            f'<child link="{side}_forearm"/><origin xyz="0 0 -0.25"/><axis xyz="0 1 0"/>'
            '<limit lower="-0.5" upper="1.5" velocity="5" effort="10"/></joint>',
        ]
    return '<?xml version="1.0"?>\n<robot name="twin">' + "".join(parts) + "</robot>\n"


def _profile(folder: Path, extra_collisions: str = "") -> Path:
    (folder / "twin.urdf").write_text(_urdf())
    path = folder / "twin.toml"
    path.write_text(f"""
name = "twin"
[urdf]
file = "twin.urdf"
[base]
frame = "torso"
[joints]
controlled = ["left_shoulder_roll_joint", "left_elbow_joint", "right_shoulder_roll_joint", "right_elbow_joint"]
[neutral]
left_shoulder_roll_joint = {LEFT_ROLL}
right_shoulder_roll_joint = {RIGHT_ROLL}
[limits.velocity]
default = 4.0
[limits.acceleration]
default = 50.0
[[keypoints]]
human = "left_wrist"
robot = "left_forearm"
position_weight = 1.0
[collisions]
adjacent_depth = 1
neutral_clearance_m = 0.005
reach_samples = 50
{extra_collisions}
""")
    return path


@pytest.fixture
def twin(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return Robot.load(_profile(tmp_path))


def _near(curation: CollisionCuration):
    return {d.links: d for d in curation.dropped if d.reason == DROP_NEUTRAL_CLEARANCE}


def test_the_dropped_pair_is_reported_with_its_distance_and_the_asymmetry_warned(twin, caplog):
    with caplog.at_level(logging.INFO, logger="wavesync_motion.robot_model.collision_pairs"):
        curation = curate_collision_pairs(twin)
    near = _near(curation)
    assert set(near) == {("left_forearm", "left_thigh")}
    d = near[("left_forearm", "left_thigh")]
    assert 0.004 < d.distance_m < 0.005 and d.neutral_distance_m == d.distance_m
    assert ("right_forearm", "right_thigh") in curation.pairs
    [asym] = [a for a in curation.asymmetric if a.dropped.reason == DROP_NEUTRAL_CLEARANCE]
    assert asym.mirror == ("right_forearm", "right_thigh") and 0.005 < asym.mirror_distance_m < 0.006
    info = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert any("left_forearm-left_thigh 4." in m and "mm apart at the neutral pose" in m for m in info)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    [warning] = [m for m in warnings if "right_forearm-right_thigh" in m]
    assert "asymmetric" in warning and "neutral_clearance_m below 0.004" in warning
    assert "collisions.exclude" in warning


def test_the_curated_file_records_the_dropped_pairs_and_old_files_stay_readable(twin, tmp_path):
    pairs = twin.collision_pairs                      # curates and caches
    cached = tmp_path / "cache" / "wavesync-motion" / twin.collision_pairs_file_name
    raw = json.loads(cached.read_text())
    assert raw["format"] == PAIRS_FILE_FORMAT and [tuple(p) for p in raw["pairs"]] == list(pairs)
    [rec] = [d for d in raw["dropped"] if d["reason"] == DROP_NEUTRAL_CLEARANCE]
    assert rec["links"] == ["left_forearm", "left_thigh"] and 0.004 < rec["distance_m"] < 0.005
    assert any(a["dropped"] == ["left_forearm", "left_thigh"] and a["mirror"] == ["right_forearm", "right_thigh"]
               for a in raw["asymmetric"])
    again = CollisionCuration.from_json(raw)
    assert again == twin.collision_curation
    # a format-1 file (a bare list of pairs) is still read, with nothing dropped recorded
    old = CollisionCuration.from_json([list(p) for p in pairs])
    assert old.pairs == pairs and old.dropped == ()
    shipped = tmp_path / SHIPPED_PAIRS_FOLDER
    shipped.mkdir()
    (shipped / twin.collision_pairs_file_name).write_text(json.dumps([["left_forearm", "right_forearm"]]))
    cached.unlink()
    fresh = Robot(twin.profile)                       # not the loader's cache: reads the files again
    assert fresh.collision_pairs == (("left_forearm", "right_forearm"),)
    with pytest.raises(ValueError):
        CollisionCuration.from_json({"format": 99, "pairs": []})


def test_the_curation_tool_prints_and_records_the_dropped_pair(tmp_path, monkeypatch, capsys):
    import importlib.util

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("curate_tool", root / "tools" / "curate_collision_pairs.py")
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    profile = _profile(tmp_path)
    assert tool.main(["--robot", str(profile)]) == 0
    out = capsys.readouterr().out
    assert "1 dropped at the neutral pose" in out
    assert "dropped: left_forearm-left_thigh 4.6 mm apart at the neutral pose" in out
    assert "warning: asymmetric collision pairs" in out
    [written] = (tmp_path / SHIPPED_PAIRS_FOLDER).glob("collision_pairs_twin_*.json")
    assert [d["links"] for d in json.loads(written.read_text())["dropped"]
            if d["reason"] == DROP_NEUTRAL_CLEARANCE] == [["left_forearm", "left_thigh"]]


def test_an_exclude_of_the_mirror_makes_the_sides_agree(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    robot = Robot.load(_profile(tmp_path, 'exclude = [["right_forearm", "right_thigh"]]'))
    curation = curate_collision_pairs(robot)
    assert ("right_forearm", "right_thigh") not in curation.pairs
    assert ("right_forearm", "right_thigh") in curation.excluded
    assert not [a for a in curation.asymmetric if a.dropped.reason == DROP_NEUTRAL_CLEARANCE]


def test_a_lower_clearance_keeps_both(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    text = _profile(tmp_path).read_text().replace("neutral_clearance_m = 0.005", "neutral_clearance_m = 0.004")
    (tmp_path / "twin.toml").write_text(text)
    curation = curate_collision_pairs(Robot.load(tmp_path / "twin.toml"))
    assert {("left_forearm", "left_thigh"), ("right_forearm", "right_thigh")} <= set(curation.pairs)
    assert not _near(curation)


@pytest.mark.parametrize(("name", "mirror"), [
    ("left_elbow_link", "right_elbow_link"),        # G1
    ("arm_right_4_link", "arm_left_4_link"),        # TALOS
    ("l_forearm", "r_forearm"),                     # iCub
    ("wrist_L", "wrist_R"),
    ("LElbow", "RElbow"),                           # NAO
    ("LeftHand", "RightHand"),
    ("torso_link", None),                           # central: no mirror
    ("cleft_link", None),                           # no link 'cright_link'
])
def test_mirror_link_finds_the_naming_convention(name, mirror):
    links = {"left_elbow_link", "right_elbow_link", "arm_left_4_link", "arm_right_4_link", "l_forearm",
             "r_forearm", "wrist_L", "wrist_R", "LElbow", "RElbow", "LeftHand", "RightHand", "torso_link",
             "cleft_link"}
    assert mirror_link(name, links) == mirror


# ----------------------------------------------------------------- audit counts

FPS = 30.0


def _clip_with_failures(tmp_path, g1, monkeypatch):
    """A robot-space clip 3 frames above a position limit, with a one-frame 0.4 rad
    jump on 12 joints (velocity spikes) and 96 penetrating frames in 24 runs of 4
    (self-collision distances planted)."""
    from wavesync_motion.checks import findings

    n = 200
    q = np.tile(np.asarray(g1.neutral), (n, 1))
    j = g1.joint_names.index("left_elbow_joint")
    q[20:23, j] = g1.upper[j] + 0.05
    for k in range(12):
        i = 3 + k
        step = 0.4 if g1.upper[i] - q[0, i] > 0.45 else -0.4
        q[60 + 5 * k, i] += step
    pen = np.zeros(n, bool)
    for r in range(24):
        pen[2 + 8 * r: 2 + 8 * r + 4] = True
    distances = np.where(pen, -0.01, 0.02)
    monkeypatch.setattr(findings, "self_collision_distances", lambda robot, q, stride=1: distances[::stride])
    path = tmp_path / "bad.npz"
    np.savez(path, joint_names=np.array(g1.joint_names), q=q, fps=np.float64(FPS))
    return path


def test_audit_counts_failed_checks_with_the_frames_they_affect(tmp_path, g1, monkeypatch, capsys):
    from wavesync_motion.checks import audit, audit_report
    from wavesync_motion.cli import audit as audit_cli

    path = _clip_with_failures(tmp_path, g1, monkeypatch)
    res = audit.audit(path, "g1")
    failed = {f.check: f for f in res["findings"] if f.violated}
    assert res["violations"] == len(failed)                   # one count: failed checks, not frames
    assert {"position_margin_rad", "velocity_ratio", "self_distance_m"} <= set(failed)
    assert failed["position_margin_rad"].frames == 3
    assert failed["self_distance_m"].frames == 96
    assert failed["velocity_ratio"].frames >= 12
    pen = [e for e in res["excursions"] if e.kind == "penetration"]
    assert len(pen) == 24 and all(e.last_frame - e.first_frame == 3 for e in pen)   # runs, not frames

    assert audit_cli.main([str(path), "--robot", "g1"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert len(out) <= audit_report.SCREEN_LINES
    last = out[-1]
    assert last.startswith(f"{len(failed)} violation(s) (failed checks): ")
    assert "position_margin_rad (3 frame(s))" in last and "self_distance_m (96 frame(s))" in last
    assert any("more run(s)" in line and "--all" in line for line in out)

    assert audit_cli.main([str(path), "--robot", "g1", "--all"]) == 1
    full = capsys.readouterr().out.splitlines()
    assert len(full) > len(out) and not any("more run(s)" in line for line in full)
    assert sum("penetration" in line for line in full) == 24


def test_audit_table_keeps_one_screen_worst_first():
    from wavesync_motion.checks import audit_report
    from wavesync_motion.checks.findings import BINDING, OK, VIOLATION, Finding

    findings = [Finding(f"clip{i}", "identity", f"check{k}", 0.5, 1.0, OK)
                for i in range(30) for k in range(14)]
    findings[200] = Finding("clip14", "sad:low", "check4", 1.7, 1.0, VIOLATION, "x @ frame 3", 5)
    findings[300] = Finding("clip21", "identity", "check6", 1.2, 1.0, BINDING, "")
    short = audit_report.table(findings, per_subject_worst=True, max_rows=audit_report.TABLE_ROWS).splitlines()
    assert len(short) == 2 + audit_report.TABLE_ROWS + 1
    assert "VIOLATION" in short[2] and " 5 " in short[2] and "binding" in short[3]
    assert short[-1].startswith(f"... {len(findings) - audit_report.TABLE_ROWS} more row(s)")
    assert len(audit_report.table(findings, per_subject_worst=True).splitlines()) == 2 + len(findings)
    res = {"findings": findings, "violations": 1}
    assert audit_report.summary(res) == "1 violation(s) (failed checks): check4 (5 frame(s)); 1 binding, 418 ok of 420 check(s)"


# ----------------------------------------------------------------- fallbacks within type

@pytest.fixture(scope="module")
def g1_without_beat_and_our(g1):
    """The shipped G1 library minus ``beat`` (its only beat) and ``our`` (a deictic)."""
    from wavesync_motion.gestures.store import GestureLibrary

    shipped = GestureLibrary.default("g1")
    return GestureLibrary(g1, [c for c in shipped if c.label not in ("beat", "our")])


def test_find_falls_back_within_type_or_to_no_gesture(g1_without_beat_and_our):
    from wavesync_motion.gestures.store import GestureLibrary

    lib = g1_without_beat_and_our
    assert lib.default_label is None                       # no beat: no default, not an iconic
    assert lib.find("beat") == (None, "none")
    clip, how = lib.find("our")                            # a deictic the library lacks
    assert how == "type" and clip is not None and clip.type == "deictic" and clip.label == "everyone"
    assert lib.find("deictic")[0].type == "deictic"
    assert lib.find("banana") == (None, "none")            # unknown word, no beat to fall back on
    assert lib.find("small")[1] == "label"
    without_small = GestureLibrary(lib.robot, [c for c in lib if c.label != "small"])
    assert without_small.find("small") == (None, "none")   # an iconic has no stand-in
    # the shipped library is unchanged: an unknown word gets its beat
    shipped = GestureLibrary.default("g1")
    assert shipped.default_label == "beat" and shipped.find("banana")[0].label == "beat"
    assert shipped.find("banana")[1] == "fallback"


def test_say_summary_reports_the_fallbacks(g1_without_beat_and_our, tmp_path, capsys):
    from wavesync_motion.cli import main

    folder = tmp_path / "lib"
    g1_without_beat_and_our.save(folder)
    script = tmp_path / "script.json"
    script.write_text(json.dumps({"sequence": [
        {"text": "Our idea", "emphasized_word": "idea", "body_language": {"action": "our"}},
        {"text": "is really quite", "emphasized_word": "really", "body_language": {"action": "beat"}},
        {"text": "small.", "emphasized_word": "small", "body_language": {"action": "small"}},
    ]}))
    out = tmp_path / "out"
    assert main(["say", "--script", str(script), "--library", str(folder), "--out", str(out), "--no-preview",
                 "-q"]) == 0
    printed = capsys.readouterr().out
    assert "our          (segment 0) replaced by everyone: the g1 library has no 'our' gesture; " \
           "'everyone' is another deictic" in printed
    assert "beat         (segment 1) dropped: the g1 library has no 'beat' gesture and no other beat" in printed
    schedule = json.loads((out / "schedule.json").read_text())
    labels = [g["label"] for g in schedule["gestures"]]
    assert "small" in labels and "beat" not in labels and "attention" not in labels
    assert {(d["segment"], d["action"]) for d in schedule["dropped"]} >= {(0, "replaced"), (1, "dropped")}
