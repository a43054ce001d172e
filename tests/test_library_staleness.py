"""The committed libraries: current (staleness by build inputs) and equal to a fresh
build; builds are byte-identical on one machine. Split from test_library.py so that
the slow fresh builds run beside the rest of the suite (one module per worker).
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion import _paths
from wavesync_motion.gestures.build import build_library
from wavesync_motion.gestures.clip import Clip
from wavesync_motion.gestures.clip_build import build_clip
from wavesync_motion.gestures.staleness import compare_libraries, library_staleness, stale_message
from wavesync_motion.gestures.store import MANIFEST, GestureLibrary

ROOT = Path(__file__).resolve().parents[1]
DEMOS = _paths.data_dir("retarget") / "demos"
LIBRARY = _paths.data_dir("library")
#: Demonstrations the Talos build rejects (hand error p95 above 15 % of its arm).
TALOS_REJECTED = {"attention", "big", "our", "stop", "tall", "that", "think", "wide"}


@pytest.fixture(scope="module")
def g1_library(g1):
    return GestureLibrary.load(LIBRARY / "g1", g1)


# --------------------------------------------------------------------------- committed libraries


#: The demonstrations each shipped library rejects (docs/robots.md says why).
REJECTED = {"g1": set(), "talos": TALOS_REJECTED, "icub": {"our"},
            "baxter": {"big", "present", "tall", "think", "welcome", "wide"}}


@pytest.mark.numerics
@pytest.mark.parametrize("robot", sorted(REJECTED))
def test_committed_library_is_current_and_matches_a_fresh_build(robot, tmp_path):
    """Staleness is decided by the build's inputs (hashes of demonstrations, sidecars,
    profile, settings, build version), and a fresh build, under whatever BLAS kernel
    this process runs, equals the committed files within the cross-CPU tolerance.

    The build runs as the command a user runs, in its own process, so that it checks
    the command line itself; the build's result does not depend on what the process
    queried before (tests/test_collision_history.py). It builds in that process
    (``--jobs 1``): that forked workers give the same bytes is
    :func:`test_two_builds_on_one_machine_are_byte_identical`'s, and the pool's start-up
    (a robot, a retargeter and a collision model per worker) would double the cost."""
    import os
    import subprocess
    import sys

    folder = LIBRARY / robot
    reasons = library_staleness(folder, robot, DEMOS)
    assert not reasons, stale_message(folder, robot, reasons)
    out = tmp_path / robot
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "build_library.py"), "--robot", robot, "--out",
                           str(out), "--allow-rejects", "--no-progress", "--jobs", "1"], capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert done.returncode == 0, done.stderr
    fresh = GestureLibrary.load(out)
    assert {c.label for c in fresh} == {p.stem for p in DEMOS.glob("*.npz")} - REJECTED[robot]
    differences = compare_libraries(GestureLibrary.load(folder), fresh)
    assert not differences, stale_message(folder, robot, differences)


def test_a_changed_demonstration_makes_the_library_stale(tmp_path, g1, g1_retargeter):
    demos = tmp_path / "demos"
    shutil.copytree(DEMOS, demos)
    assert library_staleness(LIBRARY / "g1", g1, demos) == []
    with np.load(demos / "beat.npz") as z:
        data = {k: z[k] for k in z.files}
    data["poses"] = data["poses"].copy()
    from wavesync_motion.mocap.smpl import JOINT_INDEX

    elbow = 3 * JOINT_INDEX["right_elbow"]
    data["poses"][10:20, elbow:elbow + 3] += 0.2     # the right elbow's keyframes move
    np.savez(demos / "beat.npz", **data)
    reasons = library_staleness(LIBRARY / "g1", g1, demos)
    assert reasons == ["demonstration beat.npz (or its sidecar) changed"]
    message = stale_message(LIBRARY / "g1", "g1", reasons)
    assert "beat.npz" in message and "rerun python tools/build_library.py --robot g1" in message
    # the numbers tell the same: the clip rebuilt from the changed demonstration differs
    changed, _ = build_clip(demos / "beat.npz", g1, g1_retargeter)
    committed = GestureLibrary.load(LIBRARY / "g1", g1)
    fresh = GestureLibrary(g1, [changed if c.label == "beat" else c for c in committed],
                           settings=committed.settings, inputs=committed.inputs)
    differences = compare_libraries(committed, fresh)
    assert any(d.startswith("beat.json: keyframes") for d in differences)
    assert any(d.startswith("beat.json: dmp") for d in differences)
    assert all(d.startswith(("beat.json", "manifest.json: clips.beat")) for d in differences)
    # a sidecar edit, a profile change and a new build version are inputs too
    (demos / "beat.toml").write_text((demos / "beat.toml").read_text() + "\n")
    np.savez(demos / "beat.npz", **{k: v for k, v in np.load(DEMOS / "beat.npz").items()})
    assert library_staleness(LIBRARY / "g1", g1, demos) == ["demonstration beat.npz (or its sidecar) changed"]
    (demos / "beat.toml").unlink()
    (demos / "beat.npz").unlink()
    assert library_staleness(LIBRARY / "g1", g1, demos) == ["demonstration beat.npz was removed"]


def test_staleness_sees_the_build_version_and_the_settings(tmp_path, g1, monkeypatch):
    import wavesync_motion.gestures.clip_build as clip_build
    import wavesync_motion.gestures.staleness as staleness

    folder = tmp_path / "lib"
    shutil.copytree(LIBRARY / "g1", folder)
    monkeypatch.setattr(staleness, "BUILD_VERSION", staleness.BUILD_VERSION + 1)
    assert library_staleness(folder, g1, DEMOS) == [f"build version {staleness.BUILD_VERSION - 1} -> "
                                                    f"{staleness.BUILD_VERSION}"]
    monkeypatch.undo()
    monkeypatch.setattr(clip_build, "NOMINAL_DURATION_MARGIN", 0.1)
    assert library_staleness(folder, g1, DEMOS) == ["the build settings changed"]
    monkeypatch.undo()
    manifest = json.loads((folder / MANIFEST).read_text())
    del manifest["inputs"]
    (folder / MANIFEST).write_text(json.dumps(manifest))
    assert "no recorded build inputs" in library_staleness(folder, g1, DEMOS)[0]


@pytest.mark.numerics
def test_two_builds_on_one_machine_are_byte_identical(tmp_path):
    """In one process and in worker processes, the same inputs give the same bytes."""
    demos = [DEMOS / f"{label}.npz" for label in ("beat", "point", "small")]
    a = build_library("g1", demos, jobs=1).library.save(tmp_path / "a")
    b = build_library("g1", demos, jobs=2).library.save(tmp_path / "b")
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir()) and len(names) == 4
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_compare_libraries_tolerates_float_noise_only(g1_library):
    """Last-digit noise in every number is equal; a change of 1e-4 rad is not."""
    from wavesync_motion.numerics import ATOL

    clip = g1_library.get("beat")

    def perturbed(scale: float):
        data = clip.to_dict()
        data["keyframes"] = (np.asarray(data["keyframes"]) + scale).tolist()
        data["nominal_duration_s"] += scale
        d = data["dmp"]
        d["duration_s"] = data["nominal_duration_s"]
        d["weights"] = (np.asarray(d["weights"]) * (1 + 1e-9)).tolist()
        return GestureLibrary(g1_library.robot, [Clip(data, g1_library.robot) if c.label == "beat" else c
                                                 for c in g1_library], settings=g1_library.settings,
                              inputs=g1_library.inputs)

    assert compare_libraries(g1_library, perturbed(0.1 * ATOL)) == []
    differences = compare_libraries(g1_library, perturbed(10 * ATOL))
    assert any(d.startswith("beat.json: keyframes") for d in differences)
    assert any(d.startswith("beat.json: nominal_duration_s") for d in differences)
