"""ROS 2 output: the bag written by ``rosbags``, read back with another reader (``mcap`` +
``mcap_ros2``), and the ``JointTrajectory`` YAML."""
from __future__ import annotations

import io
import json
import wave
from fractions import Fraction

import numpy as np
import pytest

pytest.importorskip("rosbags")
mcap_reader = pytest.importorskip("mcap.reader")
mcap_decoder = pytest.importorskip("mcap_ros2.decoder")

from ruamel.yaml import YAML  # noqa: E402  (a dependency of rosbags)

from wavesync_motion.cli import main  # noqa: E402
from wavesync_motion.outputs import ros2  # noqa: E402

TEXT = "Hello everyone, welcome to our research space."   # the quick-start sentence: two gestures
NS = 10**9


@pytest.fixture(scope="module")
def said(tmp_path_factory):
    root = tmp_path_factory.mktemp("ros2")
    out, bag, yml = root / "out", root / "bag", root / "traj.yaml"
    assert main(["say", TEXT, "--out", str(out), "-q", "--no-preview", "--ros2-bag", str(bag),
                 "--ros2-yaml", str(yml)]) == 0
    return out, bag, yml


def read_bag(bag):
    """{topic: [(log_time, schema name, decoded message)]} through the mcap reader."""
    files = sorted(bag.glob("*.mcap"))
    assert len(files) == 1
    topics: dict[str, list] = {}
    with open(files[0], "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[mcap_decoder.DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert channel.message_encoding == "cdr"
            topics.setdefault(channel.topic, []).append((message.log_time, schema.name, decoded))
    return topics


def stamp_ns(t) -> int:
    return t.sec * NS + t.nanosec


def pcm_of(wav_bytes: bytes) -> bytes:
    with wave.open(io.BytesIO(wav_bytes), "rb") as wf:
        return wf.readframes(wf.getnframes())


def test_bag_contents_match_the_output_folder(said, g1):
    out, bag, _ = said
    npz = np.load(out / "trajectory.npz")
    t, q, names, rate = npz["t"], npz["q"], [str(n) for n in npz["joint_names"]], float(npz["rate"])
    T = len(t)
    assert np.ptp(q) > 0.1                          # the plan gestures
    topics = read_bag(bag)
    types = {topic: {m[1] for m in msgs} for topic, msgs in topics.items()}
    assert types == {"/joint_trajectory": {"trajectory_msgs/msg/JointTrajectory"},
                     "/joint_states": {"sensor_msgs/msg/JointState"},
                     "/wavesync/schedule": {"std_msgs/msg/String"},
                     "/wavesync/audio": {"audio_common_msgs/msg/AudioDataStamped"},
                     "/wavesync/audio_info": {"audio_common_msgs/msg/AudioInfo"}}
    counts = {topic: len(msgs) for topic, msgs in topics.items()}
    pcm = pcm_of((out / "speech.wav").read_bytes())
    with wave.open(str(out / "speech.wav"), "rb") as wf:
        sr, ch = wf.getframerate(), wf.getnchannels()
    chunk = round(ros2.AUDIO_CHUNK_S * sr)
    n_chunks = -(-(len(pcm) // (2 * ch)) // chunk)
    assert counts == {"/joint_trajectory": 1, "/joint_states": T, "/wavesync/schedule": 1,
                      "/wavesync/audio": n_chunks, "/wavesync/audio_info": 1}

    # the trajectory: the plan's joints, every sample, exact times
    (log, _, traj), = topics["/joint_trajectory"]
    assert log == 0 and stamp_ns(traj.header.stamp) == 0
    assert list(traj.joint_names) == names
    assert len(traj.points) == T
    for k in (0, 1, T // 2, T - 1):
        p = traj.points[k]
        np.testing.assert_array_equal(p.positions, q[k])
        assert len(p.velocities) == len(p.accelerations) == len(names) and len(p.effort) == 0
        assert stamp_ns(p.time_from_start) == round(Fraction(k) * NS / Fraction(rate))
    assert stamp_ns(traj.points[-1].time_from_start) == round((T - 1) * NS / rate)
    assert abs(stamp_ns(traj.points[-1].time_from_start) / NS - t[-1]) < 1e-9
    # the composer's analytic derivatives, as trajectory.npz stores them
    np.testing.assert_array_equal(np.array([p.velocities for p in traj.points]), npz["qd"])
    np.testing.assert_array_equal(np.array([p.accelerations for p in traj.points]), npz["qdd"])
    assert np.max(np.abs(npz["qd"]) / g1.velocity_limit) <= 1.0

    # the joint states: every 1-DoF joint of the model, non-controlled ones at neutral
    states = topics["/joint_states"]
    model_joints = [str(n) for j, n in enumerate(g1.model.names) if j > 0 and g1.model.joints[j].nq == 1]
    neutral = {n: float(g1.neutral_full[g1.model.joints[g1.model.getJointId(n)].idx_q]) for n in model_joints}
    first, last = states[0][2], states[-1][2]
    assert list(first.name) == model_joints and len(model_joints) > len(names)
    for k, msg in ((0, first), (T - 1, last)):
        pos = dict(zip(msg.name, msg.position))
        assert [pos[n] for n in names] == q[k].tolist()
        assert all(pos[n] == neutral[n] for n in model_joints if n not in names)
        assert len(msg.velocity) == len(model_joints) and len(msg.effort) == 0
    logs = [m[0] for m in states]
    assert logs == [stamp_ns(m[2].header.stamp) for m in states]
    assert all(b > a for a, b in zip(logs, logs[1:]))               # strictly monotone
    assert logs[0] == 0 and logs[-1] == round((T - 1) * NS / rate)

    # the schedule, and the speech (bytes of the WAV's data chunk, and the WAV beside the bag)
    assert topics["/wavesync/schedule"][0][2].data == (out / "schedule.json").read_text()
    json.loads(topics["/wavesync/schedule"][0][2].data)
    audio = topics["/wavesync/audio"]
    assert b"".join(bytes(m[2].audio.data) for m in audio) == pcm
    a_logs = [m[0] for m in audio]
    assert a_logs == [stamp_ns(m[2].header.stamp) for m in audio]
    assert all(b > a for a, b in zip(a_logs, a_logs[1:])) and a_logs[0] == 0
    info = topics["/wavesync/audio_info"][0][2]
    assert (info.sample_rate, info.channels, info.sample_format) == (sr, ch, "S16LE")
    assert (bag / "speech.wav").read_bytes() == (out / "speech.wav").read_bytes()


def test_metadata_yaml_is_what_ros2_bag_play_reads(said):
    _, bag, _ = said
    meta = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["version"] == ros2.BAG_VERSION
    mcap = sorted(p.name for p in bag.glob("*.mcap"))
    assert meta["relative_file_paths"] == mcap == [f"{bag.name}.mcap"]
    counts = {x["topic_metadata"]["name"]: x["message_count"] for x in meta["topics_with_message_count"]}
    assert counts == {k: len(v) for k, v in read_bag(bag).items()}
    assert meta["message_count"] == sum(counts.values())
    assert meta["starting_time"]["nanoseconds_since_epoch"] == ros2.DEFAULT_START_NS
    assert meta["custom_data"] == {"wavesync.derivatives": "analytic", "wavesync.rate_hz": "100.0"}
    assert sorted(p.name for p in bag.iterdir()) == sorted(["metadata.yaml", "speech.wav", *mcap])


def test_yaml_is_the_bag_trajectory(said):
    out, bag, yml = said
    doc = YAML(typ="safe").load(yml.read_text())
    (_, _, traj), = read_bag(bag)["/joint_trajectory"]
    assert doc["joint_names"] == list(traj.joint_names)
    assert doc["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}
    assert len(doc["points"]) == len(traj.points)
    for p, m in zip(doc["points"], traj.points):
        assert p["positions"] == list(m.positions) and p["velocities"] == list(m.velocities)
        assert p["accelerations"] == list(m.accelerations) and p["effort"] == []
        assert p["time_from_start"] == {"sec": m.time_from_start.sec, "nanosec": m.time_from_start.nanosec}
    # PyYAML (what ros2 topic pub uses) reads every number as a float, exponents included
    yaml = pytest.importorskip("yaml")
    assert yaml.safe_load(yml.read_text()) == doc


def test_export_gives_the_same_bag_and_shifts_the_clock(said, tmp_path, capsys):
    out, bag, yml = said
    again = tmp_path / bag.name                  # same name: the .mcap is named after the folder
    assert main(["export", str(out), "--ros2-bag", str(again), "--yaml", str(tmp_path / "t.yaml")]) == 0
    assert "wrote ROS 2 bag" in capsys.readouterr().out
    for name in ("metadata.yaml", f"{bag.name}.mcap", "speech.wav"):
        assert (again / name).read_bytes() == (bag / name).read_bytes(), name
    assert (tmp_path / "t.yaml").read_bytes() == yml.read_bytes()
    # an existing bag is replaced; the start time shifts every stamp by the same amount
    start = 1_767_323_045_500_000_000          # 2026-01-02T03:04:05.5Z
    assert main(["export", str(out), "--ros2-bag", str(again), "--ros2-start-time", "2026-01-02T03:04:05.5Z"]) == 0
    assert main(["export", str(out), "--ros2-bag", str(tmp_path / "e"), "--ros2-start-time", "1767323045.5"]) == 0
    shifted, base = read_bag(again), read_bag(bag)
    for topic, msgs in base.items():
        assert [m[0] + start for m in msgs] == [m[0] for m in shifted[topic]], topic
    assert stamp_ns(shifted["/joint_states"][0][2].header.stamp) == start
    assert stamp_ns(shifted["/joint_trajectory"][0][2].header.stamp) == 0      # start on receipt
    epoch = read_bag(tmp_path / "e")              # the same start time given as epoch seconds
    assert {k: [m[0] for m in v] for k, v in epoch.items()} == {k: [m[0] for m in v] for k, v in shifted.items()}
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_schedule_writes_a_bag(said, tmp_path):
    out, _, _ = said
    sched, bag = tmp_path / "sched", tmp_path / "sbag"
    assert main(["schedule", str(out / "script.json"), "--timings", str(out / "timings.json"), "--audio",
                 str(out / "speech.wav"), "--out", str(sched), "--ros2-bag", str(bag)]) == 0
    topics = read_bag(bag)
    npz = np.load(sched / "trajectory.npz")
    (_, _, traj), = topics["/joint_trajectory"]
    np.testing.assert_array_equal(traj.points[-1].positions, npz["q"][-1])
    assert len(topics["/joint_states"]) == len(npz["t"])
    assert topics["/wavesync/schedule"][0][2].data == (sched / "schedule.json").read_text()


def test_no_ros2_outputs_when_the_audit_fails(said, tmp_path, capsys):
    out, _, _ = said
    sched, bag, yml = tmp_path / "nw", tmp_path / "nwb", tmp_path / "nw.yaml"
    assert main(["schedule", str(out / "script.json"), "--timings", str(out / "timings.json"), "--out", str(sched),
                 "--mode", "no_wavefront", "--ros2-bag", str(bag), "--ros2-yaml", str(yml)]) == 1
    assert "no ROS 2 outputs: the audit is not ok" in capsys.readouterr().err
    assert not bag.exists() and not yml.exists() and (sched / "trajectory.npz").is_file()
    assert main(["export", str(sched), "--ros2-bag", str(bag)]) == 0        # on request, with a warning
    assert "warning" in capsys.readouterr().err and (bag / "metadata.yaml").is_file()


def test_rosbags_missing_is_one_line(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "rosbags.typesys", None)
    with pytest.raises(ros2.InputError, match=r"needs the rosbags package: pip install 'wavesync-motion\[ros2\]'"):
        ros2._typestore.__wrapped__()


def test_a_bag_without_speech_or_schedule(said, tmp_path):
    out, _, _ = said
    bare = tmp_path / "bare"
    bare.mkdir()
    npz = np.load(out / "trajectory.npz")        # positions only: derivatives by finite differences
    np.savez(bare / "trajectory.npz", **{k: npz[k] for k in ("t", "q", "joint_names", "rate")})
    assert main(["export", str(bare), "--ros2-bag", str(tmp_path / "b"), "--robot", "g1"]) == 0
    topics = read_bag(tmp_path / "b")
    assert set(topics) == {"/joint_trajectory", "/joint_states"}
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["b.mcap", "metadata.yaml"]
    (_, _, traj), = topics["/joint_trajectory"]
    qd, qdd = ros2.derivatives(npz["q"], float(npz["rate"]))
    np.testing.assert_array_equal(np.array([p.velocities for p in traj.points]), qd)
    np.testing.assert_array_equal(np.array([p.accelerations for p in traj.points]), qdd)
    # close to the composer's analytic ones (they differ most where the jerk is high)
    assert 0 < np.max(np.abs(qd - npz["qd"])) < 0.05 * np.max(np.abs(npz["qd"]))
    meta = YAML(typ="safe").load((tmp_path / "b" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["wavesync.derivatives"] == "finite_differences"


@pytest.mark.parametrize("case", ["no_folder", "no_npz", "bad_npz", "foreign_target", "file_target", "same_as_out",
                                  "bad_start", "nothing", "start_without_bag", "wrong_robot", "irregular_t"])
def test_export_bad_input(said, tmp_path, capsys, case):
    out, _, _ = said
    src, bag = out, tmp_path / "bag"
    args: list[str] = []
    expect = ""
    if case == "no_folder":
        src, expect = tmp_path / "nope", "no such output folder"
    elif case in ("no_npz", "bad_npz", "irregular_t"):
        src = tmp_path / "folder"
        src.mkdir()
        (src / "schedule.json").write_text((out / "schedule.json").read_text())
        if case == "bad_npz":
            (src / "trajectory.npz").write_bytes(b"not a zip")
            expect = "trajectory.npz: not a readable .npz"
        elif case == "irregular_t":
            npz = dict(np.load(out / "trajectory.npz"))
            npz["t"] = npz["t"] ** 1.01
            np.savez(src / "trajectory.npz", **npz)
            expect = "trajectory.npz: t: not sampled at the rate 100 Hz"
        else:
            expect = "trajectory.npz: missing"
    elif case == "foreign_target":
        bag.mkdir()
        (bag / "notes.txt").write_text("mine")
        expect = "is not a ROS 2 bag"
    elif case == "file_target":
        bag.write_text("x")
        expect = "exists and is not a folder"
    elif case == "same_as_out":
        bag, expect = out, "cannot be the output folder"
    elif case == "bad_start":
        args, expect = ["--ros2-start-time", "noon"], "--ros2-start-time: expected epoch seconds or an ISO-8601"
    elif case == "start_without_bag":
        args, expect = ["--yaml", str(tmp_path / "t.yaml"), "--ros2-start-time", "0"], "only applies with --ros2-bag"
    elif case == "wrong_robot":
        args, expect = ["--robot", "talos"], "joint_names: 'waist_yaw_joint' is not a one-degree-of-freedom joint"
    argv = ["export", str(src)] + ([] if case in ("nothing", "start_without_bag") else ["--ros2-bag", str(bag)])
    if case == "nothing":
        expect = "nothing to write"
    assert main(argv + args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("wavesync export: error: ") and "\n" not in err and expect in err, err
    if case == "foreign_target":
        assert sorted(p.name for p in bag.iterdir()) == ["notes.txt"]
    if case != "same_as_out":
        assert not (tmp_path / "t.yaml").exists()
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_say_checks_the_bag_folder_before_the_work(tmp_path, capsys):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "x").write_text("x")
    assert main(["say", TEXT, "--out", str(tmp_path / "o"), "-q", "--ros2-bag", str(foreign)]) == 2
    assert "is not a ROS 2 bag" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_failed_write_leaves_the_old_bag(said, tmp_path, monkeypatch, capsys):
    out, bag, _ = said
    target = tmp_path / bag.name
    assert main(["export", str(out), "--ros2-bag", str(target)]) == 0
    before = {p.name: p.read_bytes() for p in target.iterdir()}
    from rosbags.rosbag2 import Writer

    def full(self, *a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Writer, "write", full)
    assert main(["export", str(out), "--ros2-bag", str(target), "--ros2-start-time", "5"]) == 3
    assert "cannot write" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in target.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [bag.name]


def test_sample_offsets_are_exact():
    assert ros2.sample_offsets_ns(4, 100.0).tolist() == [0, 10_000_000, 20_000_000, 30_000_000]
    off = ros2.sample_offsets_ns(100_001, 30.0)
    assert off[3] == 100_000_000 and off[30] == NS and off[100_000] == 3_333_333_333_333
    assert off.dtype == np.int64


def test_derivatives_of_a_cubic_are_exact_inside():
    rate = 50.0
    t = np.arange(20) / rate
    q = np.stack([t**2, 1 - 3 * t], axis=1)
    qd, qdd = ros2.derivatives(q, rate)
    np.testing.assert_allclose(qd, np.stack([2 * t, -3 + 0 * t], axis=1), atol=1e-12)
    np.testing.assert_allclose(qdd, np.stack([2 + 0 * t, 0 * t], axis=1), atol=1e-9)
    one = ros2.derivatives(q[:1], rate)
    assert one[0].shape == (1, 2) and not one[0].any() and not one[1].any()


@pytest.mark.parametrize(("text", "ns"), [("0", 0), ("1.5", 1_500_000_000), ("1700000000.000000001", 1_700_000_000_000_000_001),
                                          ("1970-01-01T00:00:01", NS), ("1970-01-01T01:00:00+01:00", 0),
                                          ("2026-01-02T03:04:05.5Z", 1_767_323_045_500_000_000)])
def test_parse_start_time(text, ns):
    assert ros2.parse_start_time(text) == ns


@pytest.mark.parametrize("text", ["-1", "nan", "inf", "tomorrow", "1969-12-31T23:59:59Z", "1e30"])
def test_parse_start_time_rejects(text):
    with pytest.raises(ros2.InputError, match="--ros2-start-time"):
        ros2.parse_start_time(text)
