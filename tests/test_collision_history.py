"""The IK and the self-distances do not depend on what the process queried before.

coal's ``Box`` support function keeps a function-local static (its negative side is
scaled by 1 + 1e-10 or by 1, whichever the process's first box query's direction
chose), so the library's collision models hold no ``Box``: boxes become the
``Convex`` of their corners (``robot.box_as_convex``). These tests run the history
that used to change Baxter's joint angles (a self-distance query at the neutral pose,
and a bare coal box query, before a ``Retargeter``) and compare with fresh processes.
"""
from __future__ import annotations

import itertools
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from wavesync_motion import Robot, load_amass
from wavesync_motion._paths import project_root
from wavesync_motion.mocap.retargeting import Retargeter
from wavesync_motion.robot_model.collision import box_as_convex, build_collision_model

ROBOT = "baxter"                      # ten boxes (its grippers) among its collision geometry
CLIP = "retarget/demos/our.npz"       # its hands work near the body: the IK sees the boxes

#: Python that retargets CLIP onto ROBOT, optionally after the queries that set coal's
#: Box static (``history``), and prints the joint angles' bytes as hex.
_RETARGET = textwrap.dedent("""
    import sys
    import numpy as np
    from wavesync_motion import Robot, load_amass
    from wavesync_motion.mocap.retargeting import Retargeter
    robot = Robot.load({robot!r})
    if {history!r}:
        from wavesync_motion.checks.self_collision import self_collision_distances
        self_collision_distances(robot, robot.neutral[None])
    q = Retargeter(robot).retarget(load_amass({clip!r}))[0].q
    sys.stdout.write(np.ascontiguousarray(q).tobytes().hex())
""")


def _box_query_along_an_axis() -> None:
    """A bare coal distance whose first box support direction has zero components."""
    import coal

    far = coal.Transform3s()
    far.setTranslation(np.array([1.0, 0.0, 0.0]))
    coal.distance(coal.Box(0.1, 0.2, 0.3), coal.Transform3s(), coal.Cylinder(0.05, 0.2), far,
                  coal.DistanceRequest(), coal.DistanceResult())


def _fresh_process(history: bool) -> np.ndarray:
    code = _RETARGET.format(robot=ROBOT, clip=CLIP, history=history)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=project_root(), timeout=600).stdout
    return np.frombuffer(bytes.fromhex(out), dtype=float)


@pytest.fixture(scope="module")
def baxter():
    return Robot.load(ROBOT)


def test_query_then_retarget_equals_a_fresh_process(baxter):
    """Self-distance query, box query, then a new Retargeter: the fresh processes' bytes."""
    from wavesync_motion.checks.self_collision import self_collision_distances

    self_collision_distances(baxter, baxter.neutral[None])
    _box_query_along_an_axis()
    q_here = Retargeter(baxter).retarget(load_amass(project_root() / CLIP))[0].q
    q_fresh = _fresh_process(history=False)
    q_fresh_after_query = _fresh_process(history=True)
    assert np.array_equal(q_fresh, q_fresh_after_query), \
        f"max |dq| {np.max(np.abs(q_fresh - q_fresh_after_query)):.3g} rad between two fresh processes"
    assert np.array_equal(q_here.ravel(), q_fresh), \
        f"max |dq| {np.max(np.abs(q_here.ravel() - q_fresh)):.3g} rad after the queries in this process"


def test_collision_models_hold_no_coal_box(baxter):
    """Neither the feasibility model nor PlaCo's (the IK's) keeps a coal Box."""
    import coal

    ours = build_collision_model(baxter)
    placo_model = Retargeter(baxter).wrapper.collision_model
    for geom in (ours, placo_model):
        kinds = [type(o.geometry).__name__ for o in geom.geometryObjects]
        assert not any(isinstance(o.geometry, coal.Box) for o in geom.geometryObjects), kinds
        assert "ConvexBase" in kinds


def test_box_as_convex_is_the_same_solid():
    """Corners, swept radius and distances of the hull equal the box's."""
    import coal

    box = coal.Box(0.04, 0.1, 0.3)
    box.setSweptSphereRadius(0.002)
    hull = box_as_convex(box)
    half = np.array([0.02, 0.05, 0.15])
    corners = {tuple(half * s) for s in itertools.product((-1.0, 1.0), repeat=3)}
    assert {tuple(p) for p in np.asarray(hull.points()).reshape(-1, 3)} == corners
    assert hull.getSweptSphereRadius() == box.getSweptSphereRadius()
    rng = np.random.default_rng(0)
    probe = coal.Sphere(0.01)
    for _ in range(50):
        placement = coal.Transform3s()
        placement.setTranslation(rng.uniform(-0.5, 0.5, 3))
        d = [coal.distance(shape, coal.Transform3s(), probe, placement, coal.DistanceRequest(),
                           coal.DistanceResult()) for shape in (box, hull)]
        assert abs(d[0] - d[1]) <= 1e-8, d  # GJK's tolerance, far below a collision margin


def test_hulls_are_the_same_points_whether_computed_or_remembered(g1):
    """A mesh's hull points are remembered per process (PlaCo's collision model and the
    distance queries' hull the same meshes): a remembered hull is the computed one,
    vertex for vertex, and a model built after the memo was cleared equals one built
    from it."""
    from wavesync_motion.robot_model import collision

    collision._HULL_POINTS.clear()
    fresh = build_collision_model(g1)
    assert collision._HULL_POINTS                      # the meshes' hulls were remembered
    remembered = build_collision_model(g1)
    assert len(fresh.geometryObjects) == len(remembered.geometryObjects)
    hulls = 0
    for a, b in zip(fresh.geometryObjects, remembered.geometryObjects):
        ga, gb = a.geometry, b.geometry
        assert type(ga) is type(gb), a.name
        if not hasattr(ga, "num_points"):              # a primitive (sphere, cylinder): not hulled
            continue
        assert ga.num_points == gb.num_points > 0, a.name
        va = np.array([ga.point(i) for i in range(ga.num_points)])
        vb = np.array([gb.point(i) for i in range(gb.num_points)])
        assert np.array_equal(va, vb), a.name
        hulls += 1
    assert hulls > 10
