"""ROS 2 output: a bag (MCAP storage) and a ``JointTrajectory`` YAML from an output folder.

:func:`write_bag` turns an output folder (``trajectory.npz``, and ``schedule.json``
and ``speech.wav`` when present) into a ROS 2 bag that ``ros2 bag play`` reads: a
folder with ``metadata.yaml`` (rosbag2 version 9) and one ``.mcap`` file, plus a copy
of ``speech.wav``. It is written with ``rosbags`` (pure Python, no ROS install; the
``ros2`` extra). :func:`joint_trajectory_yaml` writes the same ``JointTrajectory`` as a
YAML document that ``ros2 topic pub`` accepts, without any extra package.

Topics (docs/ros2.md has the layout of every message):

* ``/joint_trajectory`` (``trajectory_msgs/msg/JointTrajectory``): one message, the
  whole plan: the controlled joints, one point per sample with positions [rad],
  velocities [rad/s] and accelerations [rad/s^2]; ``time_from_start`` of sample ``k``
  is ``k / rate`` rounded to the nanosecond in integer arithmetic (no float drift);
  ``header.stamp`` is zero ("start on receipt" for a ``joint_trajectory_controller``).
* ``/joint_states`` (``sensor_msgs/msg/JointState``): one message per sample, every
  one-degree-of-freedom joint of the robot's model (the non-controlled ones at the
  neutral pose, velocity 0), stamped ``start + k / rate``.
* ``/wavesync/audio`` (``audio_common_msgs/msg/AudioDataStamped``) chunks of
  :data:`AUDIO_CHUNK_S` of the raw PCM samples of ``speech.wav`` (the bytes of its data
  chunk, in order), each stamped with the time of its first sample, and one
  ``/wavesync/audio_info`` (``audio_common_msgs/msg/AudioInfo``).
* ``/wavesync/schedule`` (``std_msgs/msg/String``): the text of ``schedule.json``.

Velocities and accelerations are the composer's analytic ones, stored in
``trajectory.npz`` (``qd``, ``qdd``); a file without them (older, or written by other
tools) gets the second-order central differences of its positions
(:func:`derivatives`). Everything comes from the folder's files, so the bag of
``wavesync export`` equals the one ``wavesync say --ros2-bag`` writes.

Every stamp (message header and bag log time) is ``start_ns`` plus an integer offset;
``start_ns`` defaults to :data:`DEFAULT_START_NS` (the epoch), so the same folder
always gives the same bag, byte for byte.
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import decimal
import functools
import io
import json
import os
import shutil
import tempfile
import wave
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .._errors import InputError, OutputError
from .._io import read_json, write_text_atomic
from ..planning.trajectory import TRAJECTORY_FILE, Trajectory, load_trajectory

__all__ = ["AUDIO_CHUNK_S", "DEFAULT_START_NS", "BagSummary", "PlanFiles", "check_bag_target", "derivatives",
           "full_state", "joint_trajectory_yaml", "parse_start_time", "read_output", "sample_offsets_ns", "write_bag",
           "write_yaml"]

DEFAULT_START_NS = 0
"""Default start time of the bag's clock [ns since the Unix epoch]: the epoch itself,
so that the same inputs give the same bag (``--ros2-start-time`` sets another)."""

AUDIO_CHUNK_S = 0.1
"""Length of one ``/wavesync/audio`` chunk [s] (the last one may be shorter)."""

TIME_TOLERANCE_S = 1e-6
"""How far ``t[k]`` of ``trajectory.npz`` may be from ``k / rate`` [s]."""

TOPIC_TRAJECTORY = "/joint_trajectory"
TOPIC_JOINT_STATES = "/joint_states"
TOPIC_SCHEDULE = "/wavesync/schedule"
TOPIC_AUDIO = "/wavesync/audio"
TOPIC_AUDIO_INFO = "/wavesync/audio_info"

BAG_VERSION: Literal[9] = 9
"""rosbag2 metadata version written (``metadata.yaml``)."""

SCHEDULE_FILE = "schedule.json"
SPEECH_FILE = "speech.wav"

#: ``audio_common_msgs`` (ROS 2), registered from their .msg text: no ROS install needed.
AUDIO_MSGS = {
    "audio_common_msgs/msg/AudioData": "uint8[] data\n",
    "audio_common_msgs/msg/AudioDataStamped": "std_msgs/Header header\naudio_common_msgs/AudioData audio\n",
    "audio_common_msgs/msg/AudioInfo": "uint8 channels\nuint32 sample_rate\nstring sample_format\n"
                                       "uint32 bitrate\nstring coding_format\n",
}

_NS = 10**9
_EXTRA_HINT = "pip install 'wavesync-motion[ros2]'"


# --------------------------------------------------------------------------- reading the folder

@dataclasses.dataclass(frozen=True, eq=False)
class PlanFiles:
    """What the ROS 2 outputs are made of, read from an output folder.

    Attributes:
        folder: the output folder.
        trajectory: ``trajectory.npz`` (t (T,) [s], q (T, n) [rad]).
        offsets_ns: (T,) int64, ``k / rate`` of every sample [ns], exact.
        qd: (T, n) velocities [rad/s]: the file's, else :func:`derivatives`.
        qdd: (T, n) accelerations [rad/s^2]: the file's, else :func:`derivatives`.
        derivatives: ``"analytic"`` (from the file) or ``"finite_differences"``.
        schedule_text: the text of ``schedule.json``, or None when there is none.
        wav_bytes: the bytes of ``speech.wav``, or None.
        pcm: the PCM bytes of its data chunk (interleaved little-endian int16), or b"".
        sample_rate: its sample rate [Hz] (0 without audio).
        channels: its channel count (0 without audio).
    """

    folder: Path
    trajectory: Trajectory
    offsets_ns: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    derivatives: str
    schedule_text: str | None
    wav_bytes: bytes | None
    pcm: bytes
    sample_rate: int
    channels: int


def sample_offsets_ns(n: int, rate_hz: float) -> np.ndarray:
    """``round(k * 1e9 / rate_hz)`` for k = 0 .. n-1 [ns], int64 (n,), in exact rational
    arithmetic (``rate_hz`` taken as the exact binary value of the float)."""
    rate = Fraction(rate_hz)
    step = Fraction(_NS) / rate
    if step.denominator == 1:          # the usual case (100 Hz -> 10 ms): one multiplication
        return np.arange(n, dtype=np.int64) * np.int64(step.numerator)
    return np.array([round(k * step) for k in range(n)], dtype=np.int64)


def derivatives(q: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocities [rad/s] and accelerations [rad/s^2] of positions ``q`` (T, n) [rad]
    sampled at ``rate_hz`` [Hz]: second-order central differences (one-sided at the
    ends, ``numpy.gradient``); zeros for T = 1, first order for T = 2. Each (T, n)."""
    q = np.asarray(q, dtype=float)
    if len(q) < 2:
        return np.zeros_like(q), np.zeros_like(q)
    h = 1.0 / rate_hz
    if len(q) >= 3:
        qd = np.gradient(q, h, axis=0, edge_order=2)
        return qd, np.gradient(qd, h, axis=0, edge_order=2)
    qd = np.gradient(q, h, axis=0, edge_order=1)
    qdd = np.gradient(qd, h, axis=0, edge_order=1)
    return qd, qdd


def read_output(out_dir: str | os.PathLike) -> PlanFiles:
    """Read and validate what the ROS 2 outputs need from an output folder.

    Raises:
        InputError: ``out_dir`` is not a folder, ``trajectory.npz`` is missing or
            malformed, its ``t`` is not ``k / rate``, ``schedule.json`` or
            ``speech.wav`` is malformed (naming the file and the field).
    """
    folder = Path(out_dir)
    if not folder.is_dir():
        raise InputError(folder, "", "no such output folder")
    npz = folder / TRAJECTORY_FILE
    if not npz.is_file():
        raise InputError(folder, TRAJECTORY_FILE, "missing (not a complete output folder)")
    tr = load_trajectory(npz)
    rate = float(tr.rate_hz or 0.0)          # always set after validation
    offsets = sample_offsets_ns(len(tr.t), rate)
    expected = tr.t[0] + offsets / _NS
    err = np.abs(np.asarray(tr.t) - expected)
    if err.size and float(err.max()) > TIME_TOLERANCE_S:
        k = int(np.argmax(err))
        raise InputError(npz, "t", f"not sampled at the rate {rate:g} Hz (sample {k} at {tr.t[k]:.9g} s, "
                                   f"expected {expected[k]:.9g} s)")
    if tr.qd is not None and tr.qdd is not None:
        qd, qdd, how = np.asarray(tr.qd), np.asarray(tr.qdd), "analytic"
    else:
        (qd, qdd), how = derivatives(tr.q, rate), "finite_differences"
    schedule_text = None
    sched = folder / SCHEDULE_FILE
    if sched.is_file():
        read_json(sched)          # a malformed schedule.json is named, not copied into the bag
        schedule_text = sched.read_text(encoding="utf-8")
    wav_bytes, pcm, sr, ch = None, b"", 0, 0
    wav_path = folder / SPEECH_FILE
    if wav_path.is_file():
        from ..speech.wav import decode_wav

        wav_bytes = wav_path.read_bytes()
        decode_wav(wav_bytes, str(wav_path))     # the checks of every WAV input (16-bit PCM, rate, ...)
        with wave.open(io.BytesIO(wav_bytes), "rb") as wf:
            sr, ch = wf.getframerate(), wf.getnchannels()
            pcm = wf.readframes(wf.getnframes())
    return PlanFiles(folder, tr, offsets, qd, qdd, how, schedule_text, wav_bytes, pcm, sr, ch)


# --------------------------------------------------------------------------- start time

def parse_start_time(text: str) -> int:
    """The bag's start time [ns since the Unix epoch] from ``--ros2-start-time``.

    Accepts epoch seconds (``1700000000``, ``1700000000.25``; exact to the
    nanosecond) or an ISO-8601 date-time (``2026-01-02T03:04:05.5+01:00``; without
    an offset it is UTC).

    Raises:
        InputError: neither, or before the epoch.
    """
    s = text.strip()
    ns: int | None = None
    try:
        d = decimal.Decimal(s)
        if d.is_finite():
            ns = int((d * _NS).to_integral_value(rounding=decimal.ROUND_HALF_EVEN))
    except decimal.InvalidOperation:
        try:
            when = _dt.datetime.fromisoformat(s.replace("Z", "+00:00") if s.endswith("Z") else s)
        except ValueError:
            raise InputError("--ros2-start-time", "", f"expected epoch seconds or an ISO-8601 date-time, "
                                                      f"got {text[:60]!r}") from None
        if when.tzinfo is None:
            when = when.replace(tzinfo=_dt.timezone.utc)
        delta = when - _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)
        ns = (delta.days * 86400 + delta.seconds) * _NS + delta.microseconds * 1000
    if ns is None or ns < 0 or ns >= 2**63 - 10**15:
        raise InputError("--ros2-start-time", "", f"expected a time from the Unix epoch on, got {text[:60]!r}")
    return ns


# --------------------------------------------------------------------------- YAML

def _num(x: float) -> str:
    """A float that YAML 1.1 (PyYAML, ``ros2 topic pub``) reads back as the same float."""
    s = repr(float(x))
    if "e" in s and "." not in s.split("e")[0]:
        m, e = s.split("e")
        s = f"{m}.0e{e}"
    return s


def _row(values: np.ndarray) -> str:
    return "[" + ", ".join(_num(v) for v in values.tolist()) + "]"


def joint_trajectory_yaml(plan: PlanFiles) -> str:
    """The ``/joint_trajectory`` message as a YAML document for
    ``ros2 topic pub --once TOPIC trajectory_msgs/msg/JointTrajectory "$(cat FILE)"``:
    the same joints, points and ``time_from_start`` as the bag's, floats written
    with the shortest repr that reads back exactly; deterministic text."""
    tr = plan.trajectory
    lines = ["header:", "  stamp: {sec: 0, nanosec: 0}", "  frame_id: ''",
             # double-quoted (JSON strings are YAML): a name such as "on" or "a: b" stays a string
             "joint_names: [" + ", ".join(json.dumps(n) for n in tr.joint_names) + "]", "points:"]
    for k, off in enumerate(plan.offsets_ns.tolist()):
        lines += [f"- positions: {_row(tr.q[k])}",
                  f"  velocities: {_row(plan.qd[k])}",
                  f"  accelerations: {_row(plan.qdd[k])}",
                  "  effort: []",
                  f"  time_from_start: {{sec: {off // _NS}, nanosec: {off % _NS}}}"]
    return "\n".join(lines) + "\n"


def write_yaml(out_dir: str | os.PathLike | PlanFiles, path: str | os.PathLike) -> Path:
    """Write :func:`joint_trajectory_yaml` of an output folder to ``path`` (atomically)."""
    plan = out_dir if isinstance(out_dir, PlanFiles) else read_output(out_dir)
    write_text_atomic(path, joint_trajectory_yaml(plan))
    return Path(path)


# --------------------------------------------------------------------------- the bag

@dataclasses.dataclass(frozen=True)
class BagSummary:
    """A written bag.

    Attributes:
        path: the bag folder.
        counts: messages per topic.
        start_ns: the start time [ns since the epoch].
        duration_ns: last stamp minus the first [ns].
    """

    path: Path
    counts: dict[str, int]
    start_ns: int
    duration_ns: int


def _is_bag(folder: Path) -> bool:
    meta = folder / "metadata.yaml"
    try:
        return meta.is_file() and "rosbag2_bagfile_information" in meta.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return False


def check_bag_target(bag_dir: str | os.PathLike) -> None:
    """Whether a bag may be written to ``bag_dir``: absent, an empty folder, or a ROS 2
    bag (a folder with a rosbag2 ``metadata.yaml``, then replaced as a whole).

    Raises:
        InputError: naming the folder (a file; a non-empty folder that is not a bag;
            an unwritable parent).
    """
    bag = Path(bag_dir)
    if bag.exists():
        if not bag.is_dir():
            raise InputError(bag, "", "exists and is not a folder")
        if any(bag.iterdir()) and not _is_bag(bag):
            raise InputError(bag, "", "exists and is not a ROS 2 bag (no rosbag2 metadata.yaml): "
                                      "choose a new or empty folder")
    probe = bag.absolute().parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(bag.absolute().parent, "", "cannot create the bag folder here (not a writable folder)")


@functools.lru_cache(maxsize=1)
def _typestore() -> Any:
    """The ROS 2 (Jazzy) type store with ``audio_common_msgs`` registered; built once
    (its compiled serializers are reused by every bag of the process)."""
    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    except ImportError:
        raise InputError("--ros2-bag", "", f"writing a ROS 2 bag needs the rosbags package: {_EXTRA_HINT}") from None
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for name, text in AUDIO_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


@contextlib.contextmanager
def _staged_bag(bag: Path) -> Iterator[Path]:
    """Yield a path to write the bag to (same name, in a hidden folder beside ``bag``);
    on success it replaces ``bag`` by renames, on failure nothing changes."""
    try:
        bag.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{bag.name}.ros2-", dir=bag.parent))
    except OSError as exc:
        raise InputError(bag.parent, "", f"cannot write here ({exc.strerror or exc})") from None
    try:
        try:
            inner = staging / bag.name
            yield inner
            os.chmod(inner, 0o755)
            if bag.exists():                      # an empty folder or an older bag (check_bag_target)
                old = staging / ".old"
                os.rename(bag, old)
                try:
                    os.rename(inner, bag)
                except OSError:
                    os.rename(old, bag)
                    raise
            else:
                os.rename(inner, bag)
        except OSError as exc:
            raise OutputError(getattr(exc, "filename", None) or bag, exc) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _time(store: Any, ns: int) -> Any:
    return store.types["builtin_interfaces/msg/Time"](sec=int(ns // _NS), nanosec=int(ns % _NS))


def _duration(store: Any, ns: int) -> Any:
    return store.types["builtin_interfaces/msg/Duration"](sec=int(ns // _NS), nanosec=int(ns % _NS))


def full_state(plan: PlanFiles, robot: Any) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Every one-degree-of-freedom joint of ``robot``'s model, in model order: names,
    positions (T, N) [rad] (non-controlled joints at ``robot.neutral_full``) and
    velocities (T, N) [rad/s] (0 for them).

    Raises:
        InputError: a joint of ``trajectory.npz`` is not a 1-DoF joint of the robot.
    """
    model = robot.model
    names, idx_q = [], []
    for j in range(1, model.njoints):
        if model.joints[j].nq == 1 and model.joints[j].nv == 1:
            names.append(str(model.names[j]))
            idx_q.append(int(model.joints[j].idx_q))
    tr = plan.trajectory
    column = {n: i for i, n in enumerate(names)}
    missing = [n for n in tr.joint_names if n not in column]
    if missing:
        raise InputError(tr.source, "joint_names", f"{missing[0]!r} is not a one-degree-of-freedom joint of "
                                                   f"{robot.name} ({len(missing)} such); pass --robot")
    T = len(tr.t)
    pos = np.tile(np.asarray(robot.neutral_full, dtype=float)[idx_q], (T, 1))
    vel = np.zeros_like(pos)
    cols = [column[n] for n in tr.joint_names]
    pos[:, cols] = tr.q
    vel[:, cols] = plan.qd
    return names, pos, vel


def write_bag(out_dir: str | os.PathLike | PlanFiles, bag_dir: str | os.PathLike, robot: Any, *,
              start_ns: int = DEFAULT_START_NS) -> BagSummary:
    """Write the ROS 2 bag of an output folder (see the module docstring), atomically.

    Args:
        out_dir: the output folder (or what :func:`read_output` read from it).
        bag_dir: the bag folder to create (or replace, when it is a bag or empty).
        robot: the :class:`~.model.Robot` of the plan (all its joints go to ``/joint_states``).
        start_ns: the bag's start time [ns since the Unix epoch].

    Returns:
        the :class:`BagSummary`.

    Raises:
        InputError: bad inputs (:func:`read_output`, :func:`check_bag_target`), or
            ``rosbags`` is not installed.
        OutputError: an I/O error while writing.
    """
    bag = Path(bag_dir)
    check_bag_target(bag)
    plan = out_dir if isinstance(out_dir, PlanFiles) else read_output(out_dir)
    store = _typestore()
    from rosbags.rosbag2 import StoragePlugin, Writer

    tr = plan.trajectory
    names, pos, vel = full_state(plan, robot)
    T = store.types
    header = T["std_msgs/msg/Header"]
    zero = _time(store, 0)
    point = T["trajectory_msgs/msg/JointTrajectoryPoint"]
    empty = np.zeros(0, dtype=float)
    points = [point(positions=tr.q[k], velocities=plan.qd[k], accelerations=plan.qdd[k], effort=empty,
                    time_from_start=_duration(store, off)) for k, off in enumerate(plan.offsets_ns.tolist())]
    traj_msg = T["trajectory_msgs/msg/JointTrajectory"](header=header(stamp=zero, frame_id=""),
                                                         joint_names=list(tr.joint_names), points=points)
    counts: dict[str, int] = {}
    last = start_ns + int(plan.offsets_ns[-1])
    with _staged_bag(bag) as path:
        with Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as w:
            w.set_custom_data("wavesync.derivatives", plan.derivatives)
            w.set_custom_data("wavesync.rate_hz", repr(float(tr.rate_hz or 0.0)))
            def conn(topic: str, msgtype: str) -> Any:
                counts[topic] = 0
                return w.add_connection(topic, msgtype, typestore=store)

            def put(c: Any, topic: str, ns: int, msg: Any) -> None:
                w.write(c, ns, store.serialize_cdr(msg, msg.__msgtype__))
                counts[topic] += 1

            if plan.schedule_text is not None:
                put(conn(TOPIC_SCHEDULE, "std_msgs/msg/String"), TOPIC_SCHEDULE, start_ns,
                    T["std_msgs/msg/String"](data=plan.schedule_text))
            put(conn(TOPIC_TRAJECTORY, "trajectory_msgs/msg/JointTrajectory"), TOPIC_TRAJECTORY, start_ns, traj_msg)
            js = conn(TOPIC_JOINT_STATES, "sensor_msgs/msg/JointState")
            state = T["sensor_msgs/msg/JointState"]
            for k, off in enumerate(plan.offsets_ns.tolist()):
                ns = start_ns + off
                put(js, TOPIC_JOINT_STATES, ns, state(header=header(stamp=_time(store, ns), frame_id=""),
                                                      name=names, position=pos[k], velocity=vel[k], effort=empty))
            if plan.pcm:
                frame = 2 * plan.channels
                info = T["audio_common_msgs/msg/AudioInfo"](
                    channels=plan.channels, sample_rate=plan.sample_rate, sample_format="S16LE",
                    bitrate=16 * plan.channels * plan.sample_rate, coding_format="wave")
                put(conn(TOPIC_AUDIO_INFO, "audio_common_msgs/msg/AudioInfo"), TOPIC_AUDIO_INFO, start_ns, info)
                audio = conn(TOPIC_AUDIO, "audio_common_msgs/msg/AudioDataStamped")
                stamped, data = T["audio_common_msgs/msg/AudioDataStamped"], T["audio_common_msgs/msg/AudioData"]
                chunk = max(1, round(AUDIO_CHUNK_S * plan.sample_rate))
                n_frames = len(plan.pcm) // frame
                for f0 in range(0, n_frames, chunk):
                    ns = start_ns + (f0 * _NS) // plan.sample_rate
                    last = max(last, ns)
                    raw = np.frombuffer(plan.pcm, dtype=np.uint8, count=min(chunk, n_frames - f0) * frame,
                                        offset=f0 * frame)
                    put(audio, TOPIC_AUDIO, ns, stamped(header=header(stamp=_time(store, ns), frame_id=""),
                                                        audio=data(data=raw)))
        if plan.wav_bytes is not None:
            (path / SPEECH_FILE).write_bytes(plan.wav_bytes)
    return BagSummary(bag, counts, start_ns, last - start_ns)
