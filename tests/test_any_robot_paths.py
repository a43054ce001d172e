"""A robot anywhere: relative and package:// meshes, a profile outside the checkout
through retarget, build_library.py, say, schedule, preview and the audit, and outputs
that remember the profile (with a hash that must still match)."""
from __future__ import annotations

import importlib.util
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion import _paths
from wavesync_motion._errors import InputError, ProfileError
from wavesync_motion.cli import main
from wavesync_motion.gestures.location import build_command, default_folder
from wavesync_motion.robot_model.collision import build_collision_model
from wavesync_motion.robot_model.meshes import resolve_mesh, urdf_meshes, urdf_with_resolved_meshes
from wavesync_motion.robot_model.model import Robot

ROOT = Path(__file__).resolve().parents[1]
DEMOS = ROOT / "retarget" / "demos"
G1_DESCRIPTION = "package://example-robot-data/robots/g1_description/"
G1_URDF = "robots/g1_description/urdf/g1_29dof_rev_1_0.urdf"
TEXT = "Hello everyone, please stop."


def _g1_share() -> Path:
    return _paths.cmeel_share() / "example-robot-data"


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(f"{name}_tool", ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _one_line(code: int, err: str, *needles: str) -> str:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def _profile(folder: Path, name: str, urdf: str | None = None, extra: str = "") -> Path:
    """A copy of robots/g1.toml named ``name`` in ``folder``; ``urdf`` (relative to the
    profile) replaces the example-robot-data URDF."""
    text = (ROOT / "robots" / "g1.toml").read_text()
    text = text.replace('name = "g1"', f'name = "{name}"', 1)
    if urdf is not None:
        text, n = re.subn(r'package = "example-robot-data"\npath = "[^"]*"', f'file = "{urdf}"', text)
        assert n == 1
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    path.write_text(text + extra)
    return path


def _g1_urdf_with(folder: Path, prefix: str, name: str = "g1.urdf") -> Path:
    """The G1 URDF written to ``folder`` with its mesh folder spelled ``prefix``."""
    text = (_g1_share() / G1_URDF).read_text()
    assert G1_DESCRIPTION + "meshes/" in text
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text.replace(G1_DESCRIPTION + "meshes/", prefix))
    return path


def _tiny_urdf(path: Path, filename: str, link: str = "hand") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"""<?xml version="1.0"?>
<robot name="tiny">
  <link name="base"/>
  <link name="{link}">
    <visual><geometry><mesh filename="{filename}"/></geometry></visual>
    <collision><geometry><mesh filename="{filename}"/></geometry></collision>
  </link>
  <joint name="j" type="revolute"><parent link="base"/><child link="{link}"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
""")
    return path


def _stl(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(_g1_share() / "robots/g1_description/meshes/left_rubber_hand.STL", path)
    return path


# --------------------------------------------------------------------------- the resolver

def test_relative_meshes_resolve_against_the_urdf_folder(tmp_path):
    mesh = _stl(tmp_path / "robot" / "meshes" / "hand.STL")
    for spelling in ("./meshes/hand.STL", "meshes/hand.STL", "file://" + str(mesh), str(mesh)):
        urdf = _tiny_urdf(tmp_path / "robot" / "r.urdf", spelling)
        assert resolve_mesh(spelling, urdf)[0] == mesh.resolve()
        assert urdf_meshes(urdf) == {spelling: mesh.resolve()}
    # the URDF one folder down: "../meshes"
    urdf = _tiny_urdf(tmp_path / "robot" / "urdf" / "r.urdf", "../meshes/hand.STL")
    text = urdf_with_resolved_meshes(urdf)
    assert f'filename="{mesh.resolve()}"' in text and "../meshes" not in text
    # the working directory plays no part
    assert resolve_mesh("./meshes/hand.STL", tmp_path / "elsewhere" / "r.urdf")[0] is None


def test_package_uris_are_found_in_the_urdf_ancestors(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    mesh = _stl(tmp_path / "mypkg" / "meshes" / "hand.STL")
    uri = "package://mypkg/meshes/hand.STL"
    # inside the package (the ROS layout) ...
    assert resolve_mesh(uri, _tiny_urdf(tmp_path / "mypkg" / "urdf" / "r.urdf", uri))[0] == mesh.resolve()
    # ... or beside it (a package next to an ancestor of the URDF)
    assert resolve_mesh(uri, _tiny_urdf(tmp_path / "desc" / "urdf" / "r.urdf", uri))[0] == mesh.resolve()
    assert resolve_mesh("model://mypkg/meshes/hand.STL", tmp_path / "mypkg" / "r.urdf")[0] == mesh.resolve()
    # example-robot-data is a package like any other
    g1_mesh = G1_DESCRIPTION + "meshes/left_rubber_hand.STL"
    assert resolve_mesh(g1_mesh, tmp_path / "r.urdf")[0] == \
        (_g1_share() / "robots/g1_description/meshes/left_rubber_hand.STL").resolve()


def test_an_extra_slash_after_package_is_read_like_pinocchio_does(tmp_path):
    uri = "package:///example-robot-data/robots/g1_description/meshes/left_rubber_hand.STL"
    assert resolve_mesh(uri, tmp_path / "r.urdf")[0] == \
        (_g1_share() / "robots/g1_description/meshes/left_rubber_hand.STL").resolve()


def test_the_collision_model_needs_only_the_collision_meshes(tmp_path):
    mesh = _stl(tmp_path / "robot" / "meshes" / "hand.STL")
    urdf = _tiny_urdf(tmp_path / "robot" / "r.urdf", "meshes/hand.STL")
    urdf.write_text(urdf.read_text().replace('<visual><geometry><mesh filename="meshes/hand.STL"/>',
                                             '<visual><geometry><mesh filename="meshes/gone.STL"/>'))
    assert urdf_meshes(urdf, ("collision",)) == {"meshes/hand.STL": mesh.resolve()}
    assert "meshes/gone.STL" in urdf_with_resolved_meshes(urdf, ("collision",))
    with pytest.raises(ProfileError, match=r"link hand: visual\[0\]: mesh 'meshes/gone.STL' not found"):
        urdf_meshes(urdf)


def test_package_uris_are_found_in_ros_package_path(tmp_path, monkeypatch):
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    mesh = _stl(tmp_path / "ws" / "src" / "mypkg" / "meshes" / "hand.STL")
    uri = "package://mypkg/meshes/hand.STL"
    urdf = _tiny_urdf(tmp_path / "elsewhere" / "r.urdf", uri)
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    assert resolve_mesh(uri, urdf)[0] is None
    with pytest.raises(ProfileError) as err:
        urdf_meshes(urdf)
    assert "link hand" in str(err.value) and uri in str(err.value) and "\n" not in str(err.value)
    # an entry holding the package, or the package folder itself
    for entry in (tmp_path / "ws" / "src", tmp_path / "ws" / "src" / "mypkg"):
        monkeypatch.setenv("ROS_PACKAGE_PATH", f"{tmp_path / 'nothing'}:{entry}")
        assert resolve_mesh(uri, urdf)[0] == mesh.resolve()
        assert urdf_meshes(urdf) == {uri: mesh.resolve()}
    # ROS 2: <prefix>/share/<package>
    monkeypatch.delenv("ROS_PACKAGE_PATH")
    mesh2 = _stl(tmp_path / "install" / "share" / "mypkg" / "meshes" / "hand.STL")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    assert resolve_mesh(uri, urdf)[0] == mesh2.resolve()


def test_a_ros_package_layout_profile_urdf_and_meshes(tmp_path, monkeypatch):
    """[urdf] package = "mypkg" finds the URDF like package:// meshes (here: the
    profile's ancestors), and the URDF's package://mypkg meshes resolve too."""
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    pkg = tmp_path / "mypkg"
    (pkg).mkdir()
    (pkg / "meshes").symlink_to(_g1_share() / "robots/g1_description/meshes")
    _g1_urdf_with(pkg / "urdf", "package://mypkg/meshes/")
    profile = _profile(pkg / "config", "rospkg")
    profile.write_text(profile.read_text().replace('package = "example-robot-data"\npath = "' + G1_URDF,
                                                   'package = "mypkg"\npath = "urdf/g1.urdf'))
    robot = Robot.load(profile)
    assert robot.urdf_path == (pkg / "urdf" / "g1.urdf").resolve()
    assert len(build_collision_model(robot).geometryObjects) == \
        len(build_collision_model(Robot.load("g1")).geometryObjects)
    profile.write_text(profile.read_text().replace('package = "mypkg"', 'package = "otherpkg"'))
    with pytest.raises(ProfileError) as err:
        Robot.load(profile)
    assert "urdf.package" in str(err.value) and "otherpkg" in str(err.value) and "\n" not in str(err.value)


def test_a_missing_mesh_is_one_line_naming_the_urdf_link_and_path(tmp_path, capfd):
    urdf = _g1_urdf_with(tmp_path / "robot", "./meshes/")   # no meshes folder copied
    profile = _profile(tmp_path / "robot", "nomesh", urdf="g1.urdf")
    robot = Robot.load(profile)    # the kinematic model needs no mesh
    for call in (lambda: urdf_meshes(urdf), lambda: build_collision_model(robot)):
        with pytest.raises(ProfileError) as err:
            call()
        msg = str(err.value)
        assert msg.startswith(f"{urdf}: link ") and "./meshes/" in msg and "not found" in msg and "\n" not in msg
    from wavesync_motion.outputs.preview.visuals import preview_visuals

    with pytest.raises(ProfileError) as err:
        preview_visuals(robot, cache_dir=tmp_path / "cache")
    assert str(err.value).startswith(f"{urdf}: link ") and "./meshes/" in str(err.value)
    # through the CLI, before PlaCo or Pinocchio print anything
    capfd.readouterr()
    out = tmp_path / "x.npz"
    code = main(["retarget", str(DEMOS / "beat.npz"), "--robot", str(profile), "--out", str(out)])
    _one_line(code, capfd.readouterr().err, str(urdf), "link ", "./meshes/", "not found")
    assert not out.exists()


def test_relative_meshes_through_retarget_and_preview(tmp_path, capfd):
    folder = tmp_path / "robot"
    shutil.copytree(_g1_share() / "robots/g1_description/meshes", folder / "meshes")
    urdf = _g1_urdf_with(folder, "./meshes/")
    profile = _profile(folder, "relmesh", urdf="g1.urdf")
    robot = Robot.load(profile)
    assert all(p.parent == (folder / "meshes").resolve() for p in urdf_meshes(urdf).values())
    assert len(build_collision_model(robot).geometryObjects) == \
        len(build_collision_model(Robot.load("g1")).geometryObjects)
    out = tmp_path / "x.npz"
    assert main(["retarget", str(DEMOS / "beat.npz"), "--robot", str(profile), "--out", str(out)]) == 0, \
        capfd.readouterr().err
    assert out.is_file()
    from wavesync_motion.outputs.preview.visuals import preview_visuals

    visuals = preview_visuals(robot)
    assert len([v for v in visuals if v.kind == "mesh"]) == len(preview_visuals(Robot.load("g1")))
    # the clip records its profile: preview and audit need no --robot
    with np.load(out) as npz:
        assert str(npz["robot"]) == "relmesh" and str(npz["robot_profile"]) == str(profile.resolve())
    capfd.readouterr()
    assert main(["preview", str(out), "--html", str(tmp_path / "x.html")]) == 0, capfd.readouterr().err
    assert "on relmesh" in capfd.readouterr().out
    assert main(["audit", str(out), "--no-collisions"]) in (0, 1)
    assert "relmesh" in capfd.readouterr().out


# --------------------------------------------------------------------------- a profile outside the checkout

def test_default_library_folder(tmp_path, g1):
    assert default_folder(g1) == (ROOT / "library" / "g1").resolve()
    assert build_command(g1) == "python tools/build_library.py --robot g1"
    mine = Robot.load(_profile(tmp_path / "bot", "mybot"))
    assert default_folder(mine) == (tmp_path / "bot" / "library" / "mybot").resolve()
    assert build_command(mine) == (f"python tools/build_library.py --robot {mine.profile.path} "
                                   f"--out {default_folder(mine)}")


def test_a_missing_library_names_the_folder_and_the_ways_out(tmp_path, capfd):
    profile = _profile(tmp_path / "bot", "nolib")
    out = tmp_path / "out"
    code = main(["say", TEXT, "--robot", str(profile), "--out", str(out), "-q", "--no-preview"])
    line = _one_line(code, capfd.readouterr().err, str(tmp_path / "bot" / "library" / "nolib"), "--library",
                     f"build_library.py --robot {profile}")
    assert "--out" in line and not out.exists()
    code = main(["say", TEXT, "--robot", str(profile), "--library", str(tmp_path / "none"), "--out", str(out),
                 "-q", "--no-preview"])
    _one_line(code, capfd.readouterr().err, str(tmp_path / "none"), "manifest not found", f"--robot {profile}")


def test_a_profile_outside_the_checkout_end_to_end(tmp_path, capfd):
    """build_library.py --robot PATH --out DIR, say --robot PATH --library DIR,
    schedule with the default library, then preview and the audit with no --robot,
    and a changed profile refused by both."""
    bot = tmp_path / "bot"
    profile = _profile(bot, "mybot")
    demos = tmp_path / "demos"
    demos.mkdir()
    for label in ("beat", "hello", "stop"):
        for suffix in (".npz", ".toml"):
            shutil.copy(DEMOS / f"{label}{suffix}", demos / f"{label}{suffix}")
    build = _tool("build_library")
    capfd.readouterr()
    # no --out: library/<name>/ next to the profile, never the checkout's library/
    assert build.main(["--robot", str(profile), "--demos", str(demos), "--jobs", "1", "--no-progress"]) == 0, \
        capfd.readouterr().err
    default = bot / "library" / "mybot"
    assert f"-> {default.resolve()}" in capfd.readouterr().out
    assert json.loads((default / "manifest.json").read_text())["robot"] == "mybot"
    assert (default / "build.log").is_file() and not (ROOT / "library" / "mybot").exists()
    # --out DIR: a library anywhere (a copy here: one build is enough for the test)
    lib = tmp_path / "libs" / "mybot"
    shutil.copytree(default, lib)
    assert build.main(["--robot", str(profile), "--demos", str(demos), "--out", str(lib), "--check"]) == 0
    assert build.main(["--robot", str(profile), "--demos", str(demos), "--check"]) == 0

    out = tmp_path / "out"
    code = main(["say", TEXT, "--robot", str(profile), "--library", str(lib), "--out", str(out), "-q",
                 "--no-preview"])
    assert code == 0, capfd.readouterr().err
    schedule = json.loads((out / "schedule.json").read_text())
    assert schedule["robot"] == "mybot" and schedule["robot_profile"] == str(profile.resolve())

    # the default library of a profile outside the checkout: library/<name>/ next to it
    out2 = tmp_path / "out2"
    assert main(["schedule", str(out / "script.json"), "--timings", str(out / "timings.json"), "--robot",
                 str(profile), "--out", str(out2)]) == 0, capfd.readouterr().err

    # a library in its default folder finds its profile (same hash); elsewhere it needs --robot
    assert main(["audit", str(bot / "library" / "mybot"), "--no-collisions", "--no-emotions"]) == 0, \
        capfd.readouterr().err
    capfd.readouterr()
    _one_line(main(["audit", str(lib), "--no-collisions", "--no-emotions"]), capfd.readouterr().err,
              str(lib / "manifest.json"), "'mybot'", "--robot")

    # the outputs remember the profile: no --robot needed
    capfd.readouterr()
    assert main(["preview", str(out)]) == 0, capfd.readouterr().err
    assert "on mybot" in capfd.readouterr().out and (out / "preview.html").is_file()
    assert main(["audit", str(out2), "--no-collisions"]) == 0, capfd.readouterr().err
    assert _tool("audit_feasibility").main([str(out), "--no-collisions"]) == 0, capfd.readouterr().err

    # a profile changed since: one line naming the record and both hashes
    profile.write_text(profile.read_text() + "\n# edited\n")
    capfd.readouterr()
    for argv in (["preview", str(out)], ["audit", str(out)]):
        line = _one_line(main(argv), capfd.readouterr().err, "schedule.json: profile_hash:", str(profile.resolve()),
                         "changed since", "--robot")
        assert re.search(r"recorded hash [0-9a-f]{12}, now [0-9a-f]{12}", line)


def test_a_recorded_copy_of_a_builtin_profile_is_not_taken_for_the_builtin(tmp_path, g1):
    """A profile outside the checkout keeping the name "g1" (a copy being edited) loads
    from its recorded path, not as the built-in G1."""
    copy = _profile(tmp_path / "bot", "g1", extra="\n# my copy\n")
    mine = Robot.load(copy)
    assert mine.profile_hash != g1.profile_hash
    assert Robot.from_record("g1", str(copy.resolve()), mine.profile_hash).profile.path == copy.resolve()
    assert Robot.from_record("g1", str(g1.profile.path), g1.profile_hash) is g1
    with pytest.raises(InputError, match="changed since"):
        Robot.from_record("g1", str(copy.resolve()), "0" * 64, source="OUT/schedule.json")


# --------------------------------------------------------------------------- a mesh file that is not a mesh

def _not_a_mesh(kind: str) -> bytes:
    """Bytes that a mesh reader takes in but that hold no usable triangle."""
    import struct

    if kind == "empty_binary":                       # a binary STL header declaring 0 triangles
        return b"\0" * 80 + struct.pack("<I", 0)
    if kind == "empty_ascii":
        return b"solid garbage\nendsolid garbage\n"
    if kind == "nan_binary":                         # 2 triangles whose coordinates are NaN
        tri = struct.pack("<12fH", *([float("nan")] * 12), 0)
        return b"\0" * 80 + struct.pack("<I", 2) + tri * 2
    return b"\x13\x37 garbage bytes " * 50           # neither binary nor ASCII STL


@pytest.mark.parametrize("kind", ["empty_binary", "empty_ascii", "nan_binary", "garbage"])
def test_preview_of_a_profile_whose_mesh_is_not_a_mesh_is_one_line(tmp_path, capfd, kind):
    folder = tmp_path / "robot"
    shutil.copytree(_g1_share() / "robots/g1_description/meshes", folder / "meshes")
    bad = folder / "meshes" / "left_rubber_hand.STL"
    bad.write_bytes(_not_a_mesh(kind))
    _g1_urdf_with(folder, "./meshes/")
    profile = _profile(folder, "badmesh", urdf="g1.urdf")
    g1 = Robot.load("g1")
    out = tmp_path / "out"
    out.mkdir()
    t = np.arange(3) / 100.0
    np.savez(out / "trajectory.npz", t=t, q=np.tile(g1.neutral, (3, 1)), joint_names=np.array(g1.joint_names),
             rate=np.float64(100.0))
    html = tmp_path / "x.html"
    capfd.readouterr()
    code = main(["preview", str(out), "--robot", str(profile), "--html", str(html), "--no-audio"])
    _one_line(code, capfd.readouterr().err, str(bad.resolve()), "not a mesh" if kind != "garbage" else "not a valid STL")
    assert not html.exists()
