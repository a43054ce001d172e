"""Compile the authored gesture demonstrations: keyframe sources → AMASS ``.npz`` + sidecar.

usage: python tools/author_demos.py [--check] [--sources DIR] [--out DIR]

Each ``retarget/demos/sources/<label>.toml`` describes one gesture as a few
keyframes (joint rotations at phase times); ``sources/_rest.toml`` holds the rest
pose they all start and end in. This script turns every source into

* ``retarget/demos/<label>.npz`` — AMASS layout: ``poses`` (T, 156) axis-angle [rad]
  (root orientation, 21 body joints, 90 zero hand values), ``trans`` (T, 3) [m],
  ``betas`` (16,), ``gender`` ``"neutral"``, ``mocap_framerate`` 30.0;
* ``retarget/demos/<label>.toml`` — the sidecar (label, type, hands, stroke_s, tags,
  synonyms).

Output is deterministic: the same sources give byte-identical files. ``--check``
recompiles into a temporary folder and exits 1 if a committed file differs.

Source conventions
------------------
* A joint value is ``[x, y, z]``: Euler angles [deg] about SMPL's rest-frame axes
  (+x body-left, +y up, +z forward), composed as ``R = Ry(y) @ Rz(z) @ Rx(x)``
  (intrinsic Y, then Z, then X). For an arm this reads as: swing in the horizontal
  plane (y), raise/lower (z), twist about the arm (x). It is the joint's local
  rotation relative to its parent, as in SMPL.
* Keyframe ``phase`` names where the gesture is when it reaches that key: ``rest``
  (the rest pose), ``prep`` (end of the preparation), ``stroke`` (a stroke apex),
  ``hold`` (end of a hold), ``retract`` (a via point of the retraction).
* A ``rest`` key is the rest pose (joints listed in it override it); any other key
  keeps every joint it does not list at the previous key's value.
* The motion comes to rest at every key (minimum-jerk between keys), except at keys
  marked ``via = true``, which it passes through with a Catmull-Rom velocity.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from wavesync_motion._errors import InputError
from wavesync_motion._io import write_npz_atomic, write_text_atomic
from wavesync_motion.mocap.smpl import JOINT_INDEX, JOINT_NAMES, N_JOINTS

#: Project root (this file lives in ``<root>/tools/``).
PROJECT_ROOT = Path(__file__).resolve().parent.parent
#: Default folder of the keyframe sources.
SOURCES_DIR = PROJECT_ROOT / "retarget" / "demos" / "sources"
#: Default output folder of the compiled demonstrations.
DEMOS_DIR = PROJECT_ROOT / "retarget" / "demos"
#: Name of the shared rest-pose source inside the sources folder.
REST_FILE = "_rest.toml"

#: Frame rate of the compiled clips [Hz] (AMASS ``mocap_framerate``).
FPS = 30.0
#: Accepted clip durations [s]: human co-speech gestures last about 1.2–3 s.
MIN_DURATION_S = 1.2
MAX_DURATION_S = 3.0
#: Pelvis height of the standing subject [m]: 0.530 H for the default 1.70 m body
#: (the hip-joint height of ``wavesync_motion.mocap.smpl``'s anthropometric table).
PELVIS_HEIGHT_M = 0.530 * 1.70
#: Root orientation: +90° about x maps SMPL's y-up rest frame to AMASS's z-up world
#: (y → z, z → −y): the subject stands upright and faces −y.
ROOT_ORIENT_AXIS_ANGLE = (math.pi / 2, 0.0, 0.0)
#: Width of AMASS SMPL+H ``poses``: 3 root + 21×3 body + 90 hand values.
POSE_WIDTH = 156
#: Number of shape coefficients written (zeros: the neutral body).
N_BETAS = 16
#: Decimals kept in ``poses`` [rad]: 1e-6 rad, far below any visible difference,
#: makes the bytes robust to last-ulp differences of libm between machines.
POSE_DECIMALS = 6

GESTURE_TYPES = ("beat", "deictic", "iconic", "metaphoric")
HANDS = ("left", "right", "both")
#: Phases in the order a gesture goes through them (stroke and hold may alternate).
PHASE_RANK: Mapping[str, int] = {"rest": 0, "prep": 1, "stroke": 2, "hold": 2, "retract": 3}
#: Joints a source may animate (every body joint except the root).
ANIMATABLE = JOINT_NAMES[1:]


@dataclasses.dataclass(frozen=True)
class Keyframe:
    """One keyframe of a source.

    Attributes:
        t_s: time [s] from the clip start.
        phase: one of :data:`PHASE_RANK`.
        via: pass through with non-zero velocity instead of stopping.
        euler_deg: joint name → ``(x, y, z)`` Euler angles [deg] (see module doc).
    """

    t_s: float
    phase: str
    via: bool
    euler_deg: Mapping[str, tuple[float, float, float]]


@dataclasses.dataclass(frozen=True)
class GestureSource:
    """A parsed keyframe source (one gesture)."""

    label: str
    type: str
    hands: str
    description: str
    tags: tuple[str, ...]
    synonyms: tuple[str, ...]
    keyframes: tuple[Keyframe, ...]
    stroke_s: float
    path: str

    @property
    def duration_s(self) -> float:
        """Duration of the keyframed demonstration [s] (its last key's time)."""
        return self.keyframes[-1].t_s


@dataclasses.dataclass(frozen=True)
class CompiledDemo:
    """A compiled demonstration: the ``.npz`` arrays and the sidecar text."""

    label: str
    arrays: Mapping[str, np.ndarray]
    sidecar: str


# --------------------------------------------------------------------------- parsing


def _load_toml(path: Path) -> dict:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(path, "", "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, "", f"not valid TOML ({exc})") from None


def _euler(path: Path, field: str, value) -> tuple[float, float, float]:
    if not (isinstance(value, list) and len(value) == 3 and all(isinstance(v, (int, float)) for v in value)):
        raise InputError(path, field, f"expected [x, y, z] in degrees, got {value!r}")
    out = tuple(float(v) for v in value)
    if not all(math.isfinite(v) and abs(v) <= 360.0 for v in out):
        raise InputError(path, field, f"expected finite angles within ±360°, got {value!r}")
    return out  # type: ignore[return-value]


def _joint_table(path: Path, field: str, table: Mapping) -> dict[str, tuple[float, float, float]]:
    out = {}
    for name, value in table.items():
        if name not in ANIMATABLE:
            raise InputError(path, f"{field}.{name}", f"unknown joint; expected one of {', '.join(ANIMATABLE)}")
        out[name] = _euler(path, f"{field}.{name}", value)
    return out


def load_rest_pose(path: Path) -> dict[str, tuple[float, float, float]]:
    """The shared rest pose: joint name → Euler angles [deg]; unlisted joints are zero."""
    data = _load_toml(path)
    if not isinstance(data.get("pose"), dict):
        raise InputError(path, "pose", "missing [pose] table")
    return _joint_table(path, "pose", data["pose"])


def _string_list(path: Path, data: Mapping, key: str) -> tuple[str, ...]:
    value = data.get(key)
    if not (isinstance(value, list) and value and all(isinstance(v, str) and v.strip() for v in value)):
        raise InputError(path, key, f"expected a non-empty list of strings, got {value!r}")
    lowered = [v.strip().lower() for v in value]
    if len(set(lowered)) != len(lowered):
        dup = sorted({v for v in lowered if lowered.count(v) > 1})
        raise InputError(path, key, f"duplicate entries {dup}")
    return tuple(lowered)


def load_source(path: Path) -> GestureSource:
    """Parse and validate one gesture source."""
    data = _load_toml(path)
    label = data.get("label")
    if label != path.stem:
        raise InputError(path, "label", f"expected {path.stem!r} (the file name), got {label!r}")
    gtype = data.get("type")
    if gtype not in GESTURE_TYPES:
        raise InputError(path, "type", f"expected one of {GESTURE_TYPES}, got {gtype!r}")
    hands = data.get("hands")
    if hands not in HANDS:
        raise InputError(path, "hands", f"expected one of {HANDS}, got {hands!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise InputError(path, "description", f"expected a string, got {description!r}")
    tags = _string_list(path, data, "tags")
    synonyms = _string_list(path, data, "synonyms")
    raw_keys = data.get("keyframe")
    if not (isinstance(raw_keys, list) and len(raw_keys) >= 3):
        raise InputError(path, "keyframe", "expected at least 3 [[keyframe]] tables (rest, stroke, rest)")
    keys = []
    for i, raw in enumerate(raw_keys):
        field = f"keyframe[{i}]"
        raw = dict(raw)
        t_s = raw.pop("t", None)
        if not isinstance(t_s, (int, float)) or not math.isfinite(t_s):
            raise InputError(path, f"{field}.t", f"expected a time in seconds, got {t_s!r}")
        phase = raw.pop("phase", None)
        if phase not in PHASE_RANK:
            raise InputError(path, f"{field}.phase", f"expected one of {tuple(PHASE_RANK)}, got {phase!r}")
        via = raw.pop("via", False)
        if not isinstance(via, bool):
            raise InputError(path, f"{field}.via", f"expected true or false, got {via!r}")
        keys.append(Keyframe(float(t_s), phase, via, _joint_table(path, field, raw)))
    _check_timeline(path, keys)
    stroke_s = data.get("stroke_s")
    if stroke_s is None:
        stroke_s = next(k.t_s for k in keys if k.phase == "stroke")
    elif not (isinstance(stroke_s, (int, float)) and 0.0 < stroke_s < keys[-1].t_s):
        raise InputError(path, "stroke_s", f"expected a time inside (0, {keys[-1].t_s}) s, got {stroke_s!r}")
    return GestureSource(str(label), str(gtype), str(hands), description.strip(), tags, synonyms,
                         tuple(keys), float(stroke_s), str(path))


def _check_timeline(path: Path, keys: Sequence[Keyframe]) -> None:
    if keys[0].t_s != 0.0 or keys[0].phase != "rest" or keys[0].euler_deg:
        raise InputError(path, "keyframe[0]", "the first keyframe must be the plain rest pose at t = 0")
    if keys[-1].phase != "rest" or keys[-1].euler_deg or keys[-1].via:
        raise InputError(path, f"keyframe[{len(keys) - 1}]", "the last keyframe must be the plain rest pose")
    for i in range(1, len(keys)):
        if keys[i].t_s <= keys[i - 1].t_s:
            raise InputError(path, f"keyframe[{i}].t", f"times must increase, got {keys[i - 1].t_s} then {keys[i].t_s}")
    inner = [k.phase for k in keys[1:-1]]
    if "rest" in inner:
        raise InputError(path, "keyframe", "only the first and last keyframes may be 'rest'")
    ranks = [PHASE_RANK[p] for p in inner]
    if ranks != sorted(ranks) or "prep" not in inner or "stroke" not in inner:
        raise InputError(path, "keyframe", f"phases must run prep → stroke/hold → retract, got {inner}")
    duration = keys[-1].t_s
    if not MIN_DURATION_S <= duration <= MAX_DURATION_S:
        raise InputError(path, "keyframe", f"duration {duration} s outside [{MIN_DURATION_S}, {MAX_DURATION_S}] s")
    n = duration * FPS
    if abs(n - round(n)) > 1e-9:
        raise InputError(path, "keyframe", f"the last keyframe ({duration} s) must fall on the {FPS:g} fps grid")


def load_sources(sources_dir: Path = SOURCES_DIR) -> tuple[dict[str, tuple[float, float, float]], list[GestureSource]]:
    """The rest pose and every gesture source of ``sources_dir``, sorted by label."""
    rest = load_rest_pose(sources_dir / REST_FILE)
    sources = [load_source(p) for p in sorted(sources_dir.glob("*.toml")) if not p.name.startswith("_")]
    return rest, sources


# ----------------------------------------------------------------------- compilation


def euler_to_quat_xyzw(euler_deg: Sequence[float]) -> np.ndarray:
    """``[x, y, z]`` [deg] → quaternion (x, y, z, w) of ``Ry(y) @ Rz(z) @ Rx(x)``."""
    x, y, z = euler_deg
    return Rotation.from_euler("YZX", [y, z, x], degrees=True).as_quat()


def _key_quaternions(source: GestureSource, rest: Mapping[str, Sequence[float]]) -> np.ndarray:
    """Quaternions (x, y, z, w) at every key, shape (n_keys, 22, 4), hemisphere-continuous."""
    rest_full = {name: tuple(rest.get(name, (0.0, 0.0, 0.0))) for name in ANIMATABLE}
    quats = np.zeros((len(source.keyframes), N_JOINTS, 4))
    current = dict(rest_full)
    for k, key in enumerate(source.keyframes):
        if key.phase == "rest":
            current = dict(rest_full)
        current.update(key.euler_deg)
        quats[k, 0] = (0.0, 0.0, 0.0, 1.0)  # the root is set separately
        for name in ANIMATABLE:
            quats[k, JOINT_INDEX[name]] = euler_to_quat_xyzw(current[name])
        if k > 0:
            flip = np.sum(quats[k] * quats[k - 1], axis=-1) < 0.0
            quats[k, flip] *= -1.0
    return quats


def _key_velocities(times: np.ndarray, values: np.ndarray, via: Sequence[bool]) -> np.ndarray:
    """Velocity at every key: zero at stops, non-uniform Catmull-Rom at via keys."""
    vel = np.zeros_like(values)
    for k in range(1, len(times) - 1):
        if via[k]:
            dt0, dt1 = times[k] - times[k - 1], times[k + 1] - times[k]
            s0 = (values[k] - values[k - 1]) / dt0
            s1 = (values[k + 1] - values[k]) / dt1
            vel[k] = (dt1 * s0 + dt0 * s1) / (dt0 + dt1)
    return vel


def _quintic_hermite(times: np.ndarray, values: np.ndarray, vel: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Piecewise quintic Hermite with zero acceleration at the keys (C2).

    Args:
        times: key times, shape (n_keys,) [s].
        values: key values, shape (n_keys, ...).
        vel: key velocities, shape (n_keys, ...) [1/s].
        t: sample times, shape (n,) [s], within ``[times[0], times[-1]]``.

    Returns:
        samples, shape (n, ...).
    """
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    dt = times[seg + 1] - times[seg]
    u = (t - times[seg]) / dt
    u2, u3 = u * u, u * u * u
    u4, u5 = u3 * u, u3 * u2
    h00 = 1 - 10 * u3 + 15 * u4 - 6 * u5
    h10 = u - 6 * u3 + 8 * u4 - 3 * u5
    h11 = -4 * u3 + 7 * u4 - 3 * u5
    h01 = 10 * u3 - 15 * u4 + 6 * u5
    shape = (-1,) + (1,) * (values.ndim - 1)
    return (h00.reshape(shape) * values[seg] + (h10 * dt).reshape(shape) * vel[seg]
            + (h11 * dt).reshape(shape) * vel[seg + 1] + h01.reshape(shape) * values[seg + 1])


def sample_local_rotations(source: GestureSource, rest: Mapping[str, Sequence[float]]) -> np.ndarray:
    """Local joint rotations at 30 fps as axis-angle, shape (n_frames, 22, 3) [rad]; root = identity."""
    times = np.array([k.t_s for k in source.keyframes])
    quats = _key_quaternions(source, rest)
    vel = _key_velocities(times, quats, [k.via for k in source.keyframes])
    n_frames = int(round(source.duration_s * FPS)) + 1
    t = np.arange(n_frames) / FPS
    q = _quintic_hermite(times, quats, vel, t)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return Rotation.from_quat(q.reshape(-1, 4)).as_rotvec().reshape(n_frames, N_JOINTS, 3)


def compile_source(source: GestureSource, rest: Mapping[str, Sequence[float]]) -> CompiledDemo:
    """One source → AMASS arrays and sidecar text (nothing is written)."""
    body = sample_local_rotations(source, rest)
    n = body.shape[0]
    poses = np.zeros((n, POSE_WIDTH))
    poses[:, :3] = ROOT_ORIENT_AXIS_ANGLE
    poses[:, 3:3 * N_JOINTS] = body[:, 1:].reshape(n, -1)
    poses = np.round(poses, POSE_DECIMALS) + 0.0  # + 0.0 turns -0.0 into 0.0
    trans = np.tile([0.0, 0.0, PELVIS_HEIGHT_M], (n, 1))
    arrays = {
        "poses": poses,
        "trans": trans,
        "betas": np.zeros(N_BETAS),
        "gender": np.array("neutral"),
        "mocap_framerate": np.array(FPS),
    }
    return CompiledDemo(source.label, arrays, sidecar_text(source))


def _toml_str(s: str) -> str:
    out = ['"']
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_list(items: Sequence[str]) -> str:
    return "[\n" + "".join(f"    {_toml_str(i)},\n" for i in items) + "]"


def sidecar_text(source: GestureSource) -> str:
    """The sidecar TOML of a source, in a fixed key order (deterministic bytes)."""
    lines = [
        f"# Generated by tools/author_demos.py from sources/{source.label}.toml; do not edit.",
        "# Authored keyframe demonstration (not motion capture).",
    ]
    if source.description:
        lines += [f"# {line}".rstrip() for line in source.description.splitlines()]
    lines += [
        f"label = {_toml_str(source.label)}",
        f"type = {_toml_str(source.type)}",
        f"hands = {_toml_str(source.hands)}",
        f"stroke_s = {round(source.stroke_s, 4)!r}",
        f"tags = {_toml_list(source.tags)}",
        f"synonyms = {_toml_list(source.synonyms)}",
    ]
    return "\n".join(lines) + "\n"


def compile_all(sources_dir: Path = SOURCES_DIR) -> list[CompiledDemo]:
    """Compile every source of ``sources_dir`` (sorted by label)."""
    rest, sources = load_sources(sources_dir)
    labels = [s.label for s in sources]
    if len(set(labels)) != len(labels):
        raise InputError(sources_dir, "label", f"duplicate labels in {labels}")
    return [compile_source(s, rest) for s in sources]


def write_demos(demos: Sequence[CompiledDemo], out_dir: Path) -> list[Path]:
    """Write each demo's ``.npz`` and sidecar into ``out_dir``; returns the paths written."""
    written = []
    for demo in demos:
        npz, toml = out_dir / f"{demo.label}.npz", out_dir / f"{demo.label}.toml"
        write_npz_atomic(npz, **demo.arrays)
        write_text_atomic(toml, demo.sidecar)
        written += [npz, toml]
    return written


def differing_files(demos: Sequence[CompiledDemo], out_dir: Path) -> list[str]:
    """Names of the files in ``out_dir`` that differ from (or lack) a fresh compilation."""
    with tempfile.TemporaryDirectory() as tmp:
        fresh = write_demos(demos, Path(tmp))
        bad = []
        for path in fresh:
            committed = out_dir / path.name
            if not committed.is_file() or committed.read_bytes() != path.read_bytes():
                bad.append(path.name)
    return bad


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="recompile and fail if committed files differ")
    parser.add_argument("--sources", type=Path, default=SOURCES_DIR, help="folder of keyframe sources")
    parser.add_argument("--out", type=Path, default=DEMOS_DIR, help="output folder of the demonstrations")
    args = parser.parse_args(argv)
    try:
        demos = compile_all(args.sources)
    except InputError as exc:
        print(f"author_demos: {exc}", file=sys.stderr)
        return 2
    if args.check:
        bad = differing_files(demos, args.out)
        if bad:
            print(f"author_demos: out of date: {', '.join(bad)} (run tools/author_demos.py)", file=sys.stderr)
            return 1
        print(f"author_demos: {len(demos)} demonstrations up to date")
        return 0
    write_demos(demos, args.out)
    print(f"author_demos: wrote {len(demos)} demonstrations to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
