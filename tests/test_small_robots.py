"""Small robots: a T-pose the robot cannot take, size-scaled weights and thresholds,
retargeting to the reachable workspace with a per-clip similarity, and iCub."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
from test_retargeting import arm_demo, save_amass

from wavesync_motion import _paths
from wavesync_motion._errors import ProfileError
from wavesync_motion.mocap.quality import path_similarity
from wavesync_motion.mocap.reach import (
    REFERENCE_ARM_LENGTH_M,
    UNREACHABLE_HAND_ERROR_FRACTION,
    WORKSPACE_SCALES,
    arm_length,
    clamp_to_reach,
    scale_targets,
    size_scaling,
)
from wavesync_motion.mocap.retargeting import Retargeter, RetargetOptions
from wavesync_motion.mocap.targets import Targets
from wavesync_motion.robot_model.model import Robot

#: one worker runs this module, so its module-scoped fixtures are built once (--dist loadgroup)
pytestmark = pytest.mark.xdist_group("small_robots")

G1_PROFILE = _paths.data_dir("robots") / "g1.toml"
LIBRARY = _paths.data_dir("library")
DEMOS = _paths.data_dir("retarget") / "demos"
SHRINK = 0.5
#: The small robot's shoulder roll stops at 76 degrees, its elbow at 88 degrees.
ROLL_LIMIT, ELBOW_LIMIT = np.deg2rad(76.0), np.deg2rad(88.0)


def _scaled_urdf(text: str, k: float) -> str:
    """The URDF with every origin and mesh scaled by ``k`` and tighter arm limits."""
    def origin(m: re.Match) -> str:
        xyz = " ".join(f"{k * float(v):.6g}" for v in m.group(2).split())
        return f'<origin{m.group(1)}xyz="{xyz}"'

    text = re.sub(r'<origin([^>]*?)xyz="([^"]*)"', origin, text)
    text = re.sub(r'<mesh filename="([^"]*)"\s*/>', rf'<mesh filename="\1" scale="{k} {k} {k}"/>', text)

    def limit(joint: str, lower: float | None, upper: float | None) -> None:
        nonlocal text
        block = re.search(rf'<joint name="{joint}".*?</joint>', text, re.S)
        assert block is not None, joint
        new = block.group(0)
        if lower is not None:
            new = re.sub(r'lower="[^"]*"', f'lower="{lower}"', new)
        if upper is not None:
            new = re.sub(r'upper="[^"]*"', f'upper="{upper}"', new)
        text = text.replace(block.group(0), new)

    limit("left_shoulder_roll_joint", None, ROLL_LIMIT)
    limit("right_shoulder_roll_joint", -ROLL_LIMIT, None)
    limit("left_elbow_joint", None, ELBOW_LIMIT)
    limit("right_elbow_joint", None, ELBOW_LIMIT)
    return text


@pytest.fixture(scope="module")
def small_robot(tmp_path_factory):
    """A G1 at half size whose shoulder roll stops at 76° (its T-pose needs 90°), with
    the G1's profile unchanged but for the URDF (``tpose`` still asks for 90°)."""
    folder = tmp_path_factory.mktemp("small")
    g1 = Robot.load("g1")
    (folder / "small.urdf").write_text(_scaled_urdf(g1.urdf_path.read_text(), SHRINK))
    profile = G1_PROFILE.read_text()
    profile = profile.replace('name = "g1"', 'name = "g1-small"')
    profile = re.sub(r'package = "example-robot-data"\npath = "[^"]*"', 'file = "small.urdf"', profile)
    profile = profile.replace("[collisions]\n", "[collisions]\nreach_samples = 300\n")
    (folder / "small.toml").write_text(profile)
    return Robot.load(folder / "small.toml")


@pytest.fixture(scope="module")
def small_retargeter(small_robot, tmp_path_factory):
    import os

    cache = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache"))
    try:
        yield Retargeter(small_robot, RetargetOptions(self_collision=True))
    finally:
        if cache is None:
            os.environ.pop("XDG_CACHE_HOME", None)
        else:
            os.environ["XDG_CACHE_HOME"] = cache


# ------------------------------------------------------------------ scaling


def test_size_scaling_scales_weights_and_thresholds_with_the_arm():
    ref = size_scaling(REFERENCE_ARM_LENGTH_M)
    assert ref.factor == 1.0 and ref.position_weight_factor == 1.0 and not ref.small
    assert size_scaling(0.63).factor == 1.0                     # larger robots keep the profile's weights
    half = size_scaling(REFERENCE_ARM_LENGTH_M / 2)
    assert half.small and half.factor == pytest.approx(2.0) and half.position_weight_factor == pytest.approx(4.0)
    for arm in (0.15, 0.29, 0.41, 0.63):                        # the threshold is a fixed share of the arm
        assert size_scaling(arm).unreachable_hand_error_m == pytest.approx(UNREACHABLE_HAND_ERROR_FRACTION * arm)
    with pytest.raises(ValueError, match="positive"):
        size_scaling(0.0)


def test_g1_and_talos_are_not_scaled(g1, talos):
    from wavesync_motion.gestures.clip_build import build_settings

    for robot in (g1, talos):
        assert size_scaling(arm_length(robot)).factor == 1.0
        assert "fit_to_reach" not in build_settings(robot)       # their libraries' settings are unchanged


def test_path_similarity_sees_shape_not_size_or_place():
    t = np.linspace(0, 2 * np.pi, 50)
    path = {"h": np.c_[np.cos(t), np.sin(2 * t), 0.1 * t]}
    assert path_similarity(path, {"h": 0.3 * path["h"] + [1.0, -2.0, 0.5]}) == pytest.approx(1.0)
    assert path_similarity(path, {"h": -path["h"]}) == pytest.approx(-1.0)
    assert path_similarity(path, {"h": path["h"][::-1]}) < 0.5
    still = {"h": np.ones((50, 3))}
    assert path_similarity(still, still) == 1.0


def test_workspace_targets_shrink_toward_rest_and_stay_in_reach():
    p = np.c_[np.linspace(0.0, 0.4, 5), np.zeros(5), np.zeros(5)]
    targets = Targets({"hand": p, "shoulder": np.zeros((5, 3))}, {}, None)
    half = scale_targets(targets, 0.5)
    np.testing.assert_allclose(half.positions["hand"][:, 0], np.linspace(0.0, 0.2, 5))
    clamped = clamp_to_reach(targets, {"hand": ("shoulder", 0.1, 0.3)}, margin=0.0)
    np.testing.assert_allclose(clamped.positions["hand"][1:, 0], [0.1, 0.2, 0.3, 0.3])


# ------------------------------------------------------------------ a small robot


def test_an_unreachable_t_pose_calibrates_and_says_so(small_robot):
    cal = small_robot.calibration
    assert cal.virtual
    t, reach = cal.joints["left_shoulder_roll_joint"]
    assert t == pytest.approx(1.5708) and reach == pytest.approx(ROLL_LIMIT - 0.02)   # limit minus the margin
    # the G1's T-pose also bends the elbows 90°, past this robot's 88°
    assert set(cal.joints) == {"left_shoulder_roll_joint", "right_shoulder_roll_joint", "left_elbow_joint",
                               "right_elbow_joint"}
    assert "virtual pose" in cal.summary() and "left_shoulder_roll_joint" in cal.summary()
    assert cal.to_json()["tpose"] == "virtual"
    assert not Robot.load("g1").calibration.virtual


def test_a_t_pose_in_degrees_is_a_clear_error(tmp_path):
    profile = tmp_path / "deg.toml"
    text = G1_PROFILE.read_text().replace("[tpose]\nleft_shoulder_roll_joint = 1.5708",
                                          "[tpose]\nleft_shoulder_roll_joint = 90.0")
    profile.write_text(text)
    with pytest.raises(ProfileError, match=r"deg\.toml: tpose\.left_shoulder_roll_joint: 90.0 is not an angle in "
                                           r"radians.*write 1\.5708"):
        Robot.load(profile)


def test_a_small_robot_retargets_to_its_reach_with_a_similarity(small_robot, small_retargeter):
    rt = small_retargeter
    assert rt.fit_to_reach and rt.scaling.small
    assert rt.scaling.factor == pytest.approx(REFERENCE_ARM_LENGTH_M / arm_length(small_robot))
    assert arm_length(small_robot) == pytest.approx(SHRINK * arm_length(Robot.load("g1")), rel=1e-6)
    motion, report = rt.retarget(arm_demo(raise_deg=110.0, elbow_deg=100.0))
    assert report.joint_limit_violations == 0 and report.self_collision_frames == 0
    assert report.workspace_scale in WORKSPACE_SCALES
    assert report.hand_position_error_mm["p95"] <= rt.scaling.unreachable_hand_error_m * 1000
    assert report.similarity > 0.9 and 0.3 < report.amplitude_ratio <= 1.2
    assert report.calibration["tpose"] == "virtual"
    roll = small_robot.joint_names.index("right_shoulder_roll_joint")
    assert motion.q[:, roll].min() >= small_robot.lower[roll] - 1e-9     # the 110° raise stops at the limit
    assert "right_shoulder_roll_joint" in report.limiting_joints
    data = report.to_json()
    assert {"similarity", "amplitude_ratio", "workspace_scale", "limiting_joints", "calibration"} <= set(data)
    json.dumps(data)


def test_a_small_robot_clip_records_its_similarity(small_robot, small_retargeter, tmp_path):
    from wavesync_motion.gestures.clip_build import build_clip
    from wavesync_motion.gestures.sidecar import Sidecar
    from wavesync_motion.gestures.store import GestureLibrary


    demo = save_amass(tmp_path / "raise.npz", arm_demo(raise_deg=110.0, elbow_deg=100.0))
    sidecar = Sidecar.from_dict({"label": "raise", "type": "iconic", "hands": "right"}, str(demo))
    clip, _ = build_clip(demo, small_robot, small_retargeter, sidecar=sidecar)
    rep = clip.record["retarget"]
    assert rep["similarity"] > 0.9 and "workspace_scale" in rep and "calibration" not in rep
    library = GestureLibrary(small_robot, [clip])
    assert library.settings["fit_to_reach"]["calibration"]["tpose"] == "virtual"
    assert library.manifest()["clips"]["raise"]["similarity"] == rep["similarity"]


# ------------------------------------------------------------------ iCub


def test_icub_profile_loads():
    icub = Robot.load("icub")
    assert icub.n_joints == 17 and icub.profile.forward == (-1.0, 0.0, 0.0)
    assert set(icub.calibration.joints) == {"l_elbow", "r_elbow"}   # its elbows never straighten
    assert 0.25 < arm_length(icub) < 0.33
    assert size_scaling(arm_length(icub)).small


def test_icub_ships_a_current_library_of_at_least_18_clips():
    from wavesync_motion.gestures.clip_build import MIN_SIMILARITY
    from wavesync_motion.gestures.staleness import library_staleness
    from wavesync_motion.gestures.store import GestureLibrary

    folder = LIBRARY / "icub"
    assert not library_staleness(folder, "icub", DEMOS)
    library = GestureLibrary.load(folder)
    assert len(library) >= 18
    manifest = json.loads((folder / "manifest.json").read_text())
    similarities = [entry["similarity"] for entry in manifest["clips"].values()]
    assert len(similarities) == len(library) and min(similarities) >= MIN_SIMILARITY


def test_icub_ships_its_curated_collision_pairs(tmp_path, monkeypatch):
    from wavesync_motion.robot_model.collision_pairs import SHIPPED_PAIRS_FOLDER, curate_collision_pairs

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))     # nothing cached: the shipped file is read
    icub = Robot(Robot.load("icub").profile)
    shipped = icub.profile.path.parent / SHIPPED_PAIRS_FOLDER / icub.collision_pairs_file_name
    assert shipped.is_file(), "run tools/curate_collision_pairs.py --robot icub"
    assert list(icub.collision_pairs) == list(curate_collision_pairs(icub).pairs)
    assert not list(tmp_path.iterdir())                      # read, not curated again


@pytest.mark.parametrize("robot", ["icub", "baxter"])
def test_a_new_robot_says_a_sentence_within_its_limits(tmp_path, capsys, robot):
    from wavesync_motion.cli import main

    out = tmp_path / "say"
    assert main(["say", "Hello everyone, welcome to our research space. Think about it, this is big.",
                 "--robot", robot, "--out", str(out), "--no-preview"]) == 0
    audit = json.loads((out / "audit.json").read_text())
    assert audit["ok"], audit


# ------------------------------------------------------------------ Baxter (arms, no legs, no waist)


def test_baxter_profile_loads_and_follows_the_path_faster_than_its_limits():
    baxter = Robot.load("baxter")
    assert baxter.n_joints == 14 and baxter.profile.torso is None and not baxter.calibration.virtual
    assert baxter.profile.velocity_stretch == 5.0 and baxter.profile.fit_to_reach is True
    rt = Retargeter(baxter, RetargetOptions(self_collision=False))
    assert rt.fit_to_reach and not rt.scaling.small          # a large robot, retargeted to its reach by its profile
    motion, report = rt.retarget(arm_demo(n=30))
    v = np.abs(np.diff(motion.q, axis=0)) * 30.0
    assert np.all(v <= 5.0 * baxter.velocity_limit * (1 + 1e-6))
    assert report.similarity > 0.9


def test_baxter_ships_a_current_library_of_at_least_15_clips():
    """18 of 21 are kinematically feasible; three (big, tall, wide) need more than the
    URDF's 50 N·m at a shoulder (s1) to hold the arm against gravity, and are rejected."""
    from wavesync_motion.gestures.staleness import library_staleness
    from wavesync_motion.gestures.store import GestureLibrary

    folder = LIBRARY / "baxter"
    assert not library_staleness(folder, "baxter", DEMOS)
    library = GestureLibrary.load(folder)
    assert len(library) >= 15
    manifest = json.loads((folder / "manifest.json").read_text())
    assert not {"big", "tall", "wide"} & set(manifest["clips"])
    for clip in library:   # slowed to Baxter's 1.5 rad/s: longer than the demonstrations
        assert clip.nominal_duration_s >= clip.demo_duration_s


@pytest.mark.parametrize("table, field", [('fit_to_reach = "yes"', "retarget.fit_to_reach"),
                                          ("velocity_stretch = 0.5", "retarget.velocity_stretch")])
def test_bad_retarget_settings_are_one_line_errors(tmp_path, table, field):
    from wavesync_motion.robot_model.profile import RobotProfile

    profile = tmp_path / "bad.toml"
    profile.write_text(G1_PROFILE.read_text() + f"\n[retarget]\n{table}\n")
    with pytest.raises(ProfileError, match=rf"bad\.toml: {re.escape(field)}: expected") as info:
        RobotProfile.from_file(profile)
    assert "\n" not in str(info.value)
