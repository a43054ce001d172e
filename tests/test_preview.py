"""Meshcat preview: HTML export (size, offline, cache, determinism, bad input), a headless
Chromium render of the page, and the live viewer started and stopped in a subprocess."""
from __future__ import annotations

import os
import re
import selectors
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
import wave
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion import InputError
from wavesync_motion.cli import main
from wavesync_motion.outputs.preview.animation import _quat_xyzw
from wavesync_motion.outputs.preview.meshes import DEFAULT_MAX_FACES, _read_stl
from wavesync_motion.outputs.preview.page import export_html
from wavesync_motion.outputs.preview.visuals import preview_visuals
from wavesync_motion.planning.trajectory import Trajectory, load_trajectory

#: one worker runs this module, so its module-scoped fixtures are built once (--dist loadgroup)
pytestmark = pytest.mark.xdist_group("preview")

RATE_HZ = 100.0
WAVE_S = 2.0
#: Pixels that differ from the white background by more than this (0-255, any channel).
PIXEL_THRESHOLD = 40
#: The robot must cover more than this fraction of the screenshot.
MIN_ROBOT_FRACTION = 0.02
#: Rows at the top left out of the pixel count (Meshcat's "Open Controls" bar, the sound button).
HEADER_ROWS = 60
CHROMIUM_TIMEOUT_S = 60
SERVE_TIMEOUT_S = 60


def wave_trajectory(robot, duration_s: float = WAVE_S) -> dict:
    """An arm wave from the neutral pose: right arm up and the forearm swinging."""
    t = np.arange(int(round(duration_s * RATE_HZ)) + 1) / RATE_HZ
    q = np.tile(robot.neutral, (len(t), 1))
    lift = np.sin(np.pi * t / duration_s) ** 2
    for name, offset in (("right_shoulder_pitch_joint", -1.3 * lift), ("right_shoulder_roll_joint", -0.5 * lift),
                         ("right_elbow_joint", -0.6 * lift * (1 + 0.5 * np.sin(4 * np.pi * t / duration_s)))):
        j = robot.joint_names.index(name)
        q[:, j] = np.clip(q[:, j] + offset, robot.lower[j], robot.upper[j])
    return {"t": t, "q": q, "joint_names": np.array(robot.joint_names), "rate": np.float64(RATE_HZ)}


def write_out_dir(folder: Path, arrays: dict, audio_s: float | None = WAVE_S) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / "trajectory.npz", **arrays)
    if audio_s is not None:
        sr = 22050
        n = int(audio_s * sr)
        tone = (3000 * np.sin(2 * np.pi * 220 * np.arange(n) / sr)).astype("<i2")
        with wave.open(str(folder / "speech.wav"), "wb") as w:
            w.setnchannels(1)
            w.setsampwidth(2)
            w.setframerate(sr)
            w.writeframes(tone.tobytes())
    return folder


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("preview-cache")


@pytest.fixture(autouse=True)
def _isolated_cache(cache_dir, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache_dir))


@pytest.fixture(scope="module")
def out_dir(g1, tmp_path_factory):
    return write_out_dir(tmp_path_factory.mktemp("out"), wave_trajectory(g1))


@pytest.fixture(scope="module")
def page(g1, out_dir, cache_dir):
    """The exported page (module scope: the cold export, which fills the cache, runs once)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(cache_dir))
        return export_html(out_dir, g1, out_dir / "preview.html", audio=out_dir / "speech.wav")


# --------------------------------------------------------------------------- export

def test_page_is_self_contained_and_small(page):
    html = page.read_text(encoding="utf-8")
    assert page.stat().st_size <= 10e6
    urls = set(re.findall(r"https?://[^\s\"'<>)\\]+", html))
    assert urls <= {"http://www.w3.org/1999/xhtml"}, urls  # an XML namespace, never fetched
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)=\"(?!data:)", html)
    assert "viewer.handle_command_bytearray" in html and "data:audio/wav;base64," in html


def test_ten_second_page_stays_under_budget(g1, tmp_path):
    arrays = wave_trajectory(g1, duration_s=10.0)
    out = export_html(arrays, g1, tmp_path / "p.html", audio=write_out_dir(tmp_path, arrays, 10.0) / "speech.wav")
    assert out.stat().st_size <= 10e6


def test_warm_export_is_fast_and_deterministic(page, g1, out_dir, tmp_path):
    start = time.perf_counter()
    again = export_html(out_dir, g1, tmp_path / "again.html", audio=out_dir / "speech.wav")
    assert time.perf_counter() - start < 1.0
    assert again.read_bytes() == page.read_bytes()


def test_preview_meshes_are_decimated_and_cached(g1, page, cache_dir):
    visuals = preview_visuals(g1)
    meshes = [v for v in visuals if v.kind == "mesh"]
    assert len(meshes) == len(visuals) >= 30
    # fast_simplification stops early on a few non-manifold meshes (the torso): allow slack
    assert all(v.n_faces <= 2 * DEFAULT_MAX_FACES for v in meshes)
    assert sum(v.n_faces for v in meshes) <= 1.2 * DEFAULT_MAX_FACES * len(meshes)
    cached = list((cache_dir / "wavesync-motion" / "preview" / "meshes").glob("*.npz"))
    assert len(cached) >= len(meshes) - 2  # one per mesh file (pelvis_contour is drawn twice)
    coarser = preview_visuals(g1, max_faces=500)  # other settings, other cache entries
    assert sum(v.n_faces for v in coarser) < sum(v.n_faces for v in meshes)
    assert len(list((cache_dir / "wavesync-motion" / "preview" / "meshes").glob("*.npz"))) > len(cached)


@pytest.mark.parametrize("name", ["g1", "talos"])
def test_visuals_are_placed_as_pinocchio_places_them(name):
    """Our URDF reading against pin.buildGeomFromUrdf (which loads the full meshes)."""
    import pinocchio as pin

    from wavesync_motion.robot_model.meshes import resolved_package_dirs
    from wavesync_motion.robot_model.model import Robot

    robot = Robot.load(name)
    geom = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL,
                                 package_dirs=resolved_package_dirs())
    ref = {o.name: o for o in geom.geometryObjects}
    mine = preview_visuals(robot)
    assert sorted(ref) == sorted(v.name for v in mine)
    for v in mine:
        o = ref[v.name]
        assert robot.model.names[o.parentJoint] == v.joint
        np.testing.assert_allclose(v.T_joint_geom, o.placement.homogeneous, atol=1e-12)
        np.testing.assert_allclose(v.rgba, o.meshColor, atol=1e-6)
        if v.kind == "mesh":  # decimation keeps the extent within a centimetre or so
            full = o.geometry.vertices()
            np.testing.assert_allclose(v.vertices.min(axis=0), full.min(axis=0), atol=0.015)
            np.testing.assert_allclose(v.vertices.max(axis=0), full.max(axis=0), atol=0.015)


def test_stl_reader_binary_and_ascii_agree(tmp_path):
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 0], [0, 1, 0], [0, 0, 1]],
                    [[0, 0, 0], [0, 0, 1], [1, 0, 0]], [[1, 0, 0], [0, 0, 1], [0, 1, 0]]], dtype=np.float32)
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tri
    binary = b"\0" * 80 + np.uint32(len(tri)).tobytes() + rec.tobytes()
    ascii_ = "solid t\n" + "".join(
        "facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {x} {y} {z}\n" for x, y, z in f) + "endloop\nendfacet\n"
        for f in tri) + "endsolid t\n"
    for data in (binary, ascii_.encode()):
        v, f = _read_stl(data, tmp_path / "t.stl")
        assert v.shape == (4, 3) and f.shape == (4, 3)
        np.testing.assert_array_equal(v[f], tri)
    with pytest.raises(InputError, match="not a valid STL"):
        _read_stl(b"garbage" * 20, tmp_path / "t.stl")


def test_quaternions_match_pinocchio():
    import pinocchio as pin

    rng_state = np.random.get_state()
    np.random.seed(0)
    R = np.stack([pin.SE3.Random().rotation for _ in range(500)]
                 + [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])
    np.random.set_state(rng_state)
    q = _quat_xyzw(R)
    ref = np.array([pin.Quaternion(r).coeffs() for r in R])  # x, y, z, w
    err = np.minimum(np.abs(q - ref).max(axis=1), np.abs(q + ref).max(axis=1))
    assert err.max() < 1e-12


# --------------------------------------------------------------------------- bad input

def test_missing_or_incomplete_out_dir(tmp_path, capsys):
    assert main(["preview", str(tmp_path / "nope")]) == 2
    assert "no such output folder" in capsys.readouterr().err
    assert main(["preview", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "trajectory.npz" in err and "missing" in err


def test_bad_trajectory_fields_are_named(g1, tmp_path):
    good = wave_trajectory(g1)
    np.savez(tmp_path / "no_q.npz", t=good["t"], joint_names=good["joint_names"])
    with pytest.raises(InputError) as exc:
        load_trajectory(tmp_path / "no_q.npz")
    assert exc.value.field == "q" and exc.value.source.endswith("no_q.npz")
    names = good["joint_names"].copy()
    names[3] = "tail_joint"
    np.savez(tmp_path / "bad_names.npz", **{**good, "joint_names": names})
    target = tmp_path / "keep.html"
    target.write_text("old")
    with pytest.raises(InputError) as exc:
        export_html(tmp_path / "bad_names.npz", g1, target)
    assert exc.value.field == "joint_names" and "tail_joint" in str(exc.value)
    assert target.read_text() == "old"  # nothing half-written
    with pytest.raises(InputError, match="q: expected shape"):
        load_trajectory({**good, "q": good["q"][:-1]})
    with pytest.raises(InputError, match="not a RIFF/WAVE"):
        export_html(good, g1, target, audio=b"ID3 not a wav")


def test_cli_writes_preview_next_to_trajectory(out_dir, tmp_path, capsys):
    dest = tmp_path / "copy"
    shutil.copytree(out_dir, dest)
    (dest / "preview.html").unlink(missing_ok=True)
    assert main(["preview", str(dest)]) == 0
    assert (dest / "preview.html").is_file()
    assert "with audio" in capsys.readouterr().out


def test_subset_of_joints_and_single_frame(g1, tmp_path):
    one = Trajectory(t=np.zeros(1), q=np.array([[0.3]]), joint_names=("right_elbow_joint",), rate_hz=RATE_HZ)
    assert export_html(one, g1, tmp_path / "one.html").stat().st_size > 0


# --------------------------------------------------------------------------- browser

def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _screenshot(html: Path, png: Path, fragment: str, tmp_path: Path) -> np.ndarray:
    from PIL import Image

    cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'chromium-profile'}", f"--screenshot={png}", "--window-size=800,600",
           html.resolve().as_uri() + fragment]
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=CHROMIUM_TIMEOUT_S,
                   check=False)
    assert png.is_file(), "chromium wrote no screenshot"
    return np.asarray(Image.open(png).convert("RGB")).astype(int)


@pytest.mark.skipif(_chromium() is None, reason="headless Chromium not installed (Debian: apt-get install chromium)")
def test_robot_is_visible_in_headless_chromium(page, tmp_path):
    start = _screenshot(page, tmp_path / "t0.png", "#t=0", tmp_path)
    mid = _screenshot(page, tmp_path / "t1.png", f"#t={WAVE_S / 2}", tmp_path)
    for img in (start, mid):
        body = img[HEADER_ROWS:]
        robot = np.any(np.abs(body - 255) > PIXEL_THRESHOLD, axis=-1)
        assert robot.mean() > MIN_ROBOT_FRACTION, f"only {robot.mean():.1%} non-background pixels"
    moved = np.any(np.abs(start - mid) > PIXEL_THRESHOLD, axis=-1)[HEADER_ROWS:]
    assert moved.mean() > 0.002, "the arm did not move between t=0 and mid-wave"


# --------------------------------------------------------------------------- live viewer

def test_serve_prints_url_and_stops(out_dir, cache_dir):
    env = {**os.environ, "XDG_CACHE_HOME": str(cache_dir)}
    proc = subprocess.Popen([sys.executable, "-m", "wavesync_motion.cli", "preview", str(out_dir), "--serve"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + SERVE_TIMEOUT_S
        url = None
        while url is None and time.monotonic() < deadline and proc.poll() is None:
            if sel.select(timeout=max(0.0, deadline - time.monotonic())):
                line = proc.stdout.readline()
                match = re.search(r"(http://\S+)", line)
                url = match.group(1) if match else None
        assert url, f"no URL printed (exit {proc.poll()}, stderr: {proc.stderr.read() if proc.poll() else ''})"
        with urllib.request.urlopen(url, timeout=10) as resp:
            assert resp.status == 200 and b"MeshCat" in resp.read()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 130
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
