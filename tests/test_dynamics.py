"""Joint torques (RNEA) against effort limits: the math, the profile, the checks that use them."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from wavesync_motion._errors import InfeasibleGesture, ProfileError
from wavesync_motion.robot_model.dynamics import sampled_derivatives
from wavesync_motion.robot_model.model import Robot
from wavesync_motion.robot_model.profile import RobotProfile

#: rounding-sensitive: CI repeats these under other OpenBLAS kernels (docs/determinism.md)
pytestmark = pytest.mark.numerics

REPO = Path(__file__).resolve().parents[1]
G = 9.81
# two-link planar arm in the x-z plane: masses [kg], lengths [m], COM distances [m], inertias [kg m^2]
M1, M2, L1, LC1, LC2, I1, I2 = 2.0, 1.5, 0.4, 0.18, 0.15, 0.03, 0.02


def _two_link(tmp_path: Path, effort2: float = 0.0, extra: str = "") -> Robot:
    """A two-link planar chain (both joints about -y, so positive angles lift toward +z)."""
    def link(name, mass, com, iyy):
        return (f'<link name="{name}"><inertial><origin xyz="{com} 0 0"/><mass value="{mass}"/>'
                f'<inertia ixx="1e-4" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="1e-4"/></inertial></link>')
    urdf = f"""<?xml version="1.0"?>
<robot name="twolink">
  <link name="base_link"/>
  {link("link1", M1, LC1, I1)}
  {link("link2", M2, LC2, I2)}
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0"/><axis xyz="0 -1 0"/><limit lower="-3" upper="3" effort="100" velocity="10"/></joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="{L1} 0 0"/><axis xyz="0 -1 0"/><limit lower="-3" upper="3" effort="{effort2}" velocity="10"/></joint>
</robot>"""
    (tmp_path / "twolink.urdf").write_text(urdf)
    prof = tmp_path / "twolink.toml"
    prof.write_text(f"""name = "twolink"
keypoints = []
[urdf]
file = "twolink.urdf"
[base]
frame = "base_link"
[joints]
controlled = ["j1", "j2"]
[limits.velocity]
default = 50.0
[limits.acceleration]
default = 500.0
{extra}
""")
    return Robot(RobotProfile.from_file(prof))


def _hand_torques(q, qd, qdd):
    """Spong's closed form of the planar two-link arm, gravity along -z."""
    q1, q2 = q
    c2, s2 = math.cos(q2), math.sin(q2)
    m11 = I1 + I2 + M1 * LC1 ** 2 + M2 * (L1 ** 2 + LC2 ** 2 + 2 * L1 * LC2 * c2)
    m12 = I2 + M2 * (LC2 ** 2 + L1 * LC2 * c2)
    m22 = I2 + M2 * LC2 ** 2
    h = -M2 * L1 * LC2 * s2
    g1 = (M1 * LC1 + M2 * L1) * G * math.cos(q1) + M2 * LC2 * G * math.cos(q1 + q2)
    g2 = M2 * LC2 * G * math.cos(q1 + q2)
    t1 = m11 * qdd[0] + m12 * qdd[1] + h * qd[1] ** 2 + 2 * h * qd[0] * qd[1] + g1
    t2 = m12 * qdd[0] + m22 * qdd[1] - h * qd[0] ** 2 + g2
    return np.array([t1, t2])


def test_rnea_matches_the_hand_computation_of_a_two_link_chain(tmp_path):
    tm = _two_link(tmp_path).torque_model
    rng = np.random.default_rng(0)
    q, qd, qdd = rng.uniform(-1.5, 1.5, (3, 20, 2))
    tau = tm.torques(q, qd, qdd)
    want = np.array([_hand_torques(*x) for x in zip(q, qd, qdd)])
    np.testing.assert_allclose(tau, want, rtol=1e-10, atol=1e-10)
    # each term on its own: gravity only, then inertial + Coriolis without gravity
    np.testing.assert_allclose(tm.gravity_torques(q), [_hand_torques(x, (0, 0), (0, 0)) for x in q], atol=1e-10)
    assert np.abs(tau - tm.gravity_torques(q)).max() > 1.0     # the motion terms are not negligible here


def test_effort_limits_urdf_intersected_with_profile(tmp_path):
    r = _two_link(tmp_path)                       # j2 has effort 0 in the URDF: no limit
    assert r.effort_limit[0] == 100.0 and math.isinf(r.effort_limit[1]) and r.torque_limited
    r = _two_link(tmp_path, 20.0, "[limits.effort]\ndefault = 50.0\n[limits.effort.joint]\nj1 = 300.0\n")
    np.testing.assert_array_equal(r.effort_limit, [100.0, 20.0])   # the smaller of the two, per joint
    assert r.torque_limited
    assert _two_link(tmp_path, extra="[limits.effort]\n").torque_limited   # empty: the URDF's
    with pytest.raises(ProfileError, match=r"limits\.effort\.joint\.j1.*positive"):
        _two_link(tmp_path, extra="[limits.effort.joint]\nj1 = -1.0\n")
    with pytest.raises(ProfileError, match=r"limits\.effort\.joint.*unknown joint 'nope'"):
        _two_link(tmp_path, extra="[limits.effort.joint]\nnope = 1.0\n")


def test_g1_gravity_torques_match_pinocchio(g1):
    import pinocchio as pin

    tm = g1.torque_model
    np.testing.assert_array_equal(tm.gravity, [0.0, 0.0, -9.81])
    rng = np.random.default_rng(1)
    qs = np.vstack([g1.neutral, rng.uniform(g1.lower, g1.upper, (10, g1.n_joints))])
    data = g1.model.createData()
    want = np.array([pin.computeGeneralizedGravity(g1.model, data, g1.full_configuration(q))[g1.v_index]
                     for q in qs])
    np.testing.assert_allclose(tm.gravity_torques(qs), want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["g1", "talos", "icub", "baxter"])
def test_reduced_model_gives_the_full_models_torques(name):
    """RNEA runs on the model reduced to the controlled joints (the locked ones merged
    into their parents); moving and held still, its torques are the full model's."""
    from wavesync_motion.robot_model.dynamics import TorqueModel

    robot = Robot.load(name)
    model = TorqueModel(robot)
    assert model._reduced is not None and model._reduced[0].nv == robot.n_joints < robot.model.nv
    rng = np.random.default_rng(3)
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    q = lo + rng.random((60, robot.n_joints)) * (hi - lo)
    qd, qdd = rng.normal(size=q.shape), 5.0 * rng.normal(size=q.shape)
    reduced = model.torques(q, qd, qdd), model.torques(q)
    model._reduced = None                      # the full model, locked joints at neutral
    full = model.torques(q, qd, qdd), model.torques(q)
    for a, b in zip(reduced, full):
        assert np.max(np.abs(a - b)) <= 1e-9 * max(1.0, float(np.max(np.abs(b))))


def test_report_names_the_joint_and_time_of_the_peak(tmp_path):
    r = _two_link(tmp_path, 5.0)
    t = np.linspace(0.0, 1.0, 101)
    q = np.column_stack([0.3 * np.sin(2 * np.pi * t), 0.5 * np.sin(2 * np.pi * t)])
    rep = r.torque_model.report(t, q)
    tau = r.torque_model.torques(q, *sampled_derivatives(t, q))
    k, j = np.unravel_index(np.argmax(np.abs(tau) / r.effort_limit), tau.shape)
    assert rep.joint == ("j1", "j2")[j] and rep.time_s == t[k]
    assert rep.max_torque_ratio == pytest.approx(np.abs(tau[k, j]) / r.effort_limit[j], rel=1e-12)


def test_topp_ra_slows_a_path_until_its_torques_fit(tmp_path):
    from wavesync_motion.checks.topp import topp_min_duration

    s = np.linspace(0.0, 1.0, 60)[:, None]
    path = np.hstack([-1.2 + 2.4 * s, 0.8 * np.sin(np.pi * s)])           # a sweep of both joints
    loose = _two_link(tmp_path, 1e6, "[limits.effort]\n")
    v, a = np.full(2, 6.0), np.full(2, 100.0)        # [rad/s], [rad/s^2]
    free = topp_min_duration(path, v, a)
    assert topp_min_duration(path, v, a, torque=loose.torque_model) == free      # not binding: identical
    tight = _two_link(tmp_path, 1e6, "[limits.effort]\ndefault = 14.0\n").torque_model   # gravity: 11.6 N·m
    slow = topp_min_duration(path, v, a, torque=tight)
    assert slow > 1.2 * free
    # TOPP-RA's time-optimal profile under the torque constraint keeps the limits between its grid points too
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    from wavesync_motion.checks.topp import _torque_constraint, hold_free_parameter

    qk, ss = hold_free_parameter(path)
    inst = algo.TOPPRA([constraint.JointVelocityConstraint(np.column_stack([-0.8 * v, 0.8 * v])),
                        constraint.JointAccelerationConstraint(np.column_stack([-0.8 * a, 0.8 * a])),
                        _torque_constraint(tight, qk, 0.2)], toppra.SplineInterpolator(ss, qk),
                       parametrizer="ParametrizeConstAccel")
    traj = inst.compute_trajectory(0.0, 0.0)
    assert traj.duration == pytest.approx(slow, rel=1e-9)
    ts = np.linspace(0.0, traj.duration, 400)
    ratio = tight.ratios(tight.torques(traj(ts), traj(ts, 1), traj(ts, 2)))
    assert ratio.max() <= 1.0


def test_gravity_beyond_the_limit_is_refused_with_the_joint(tmp_path):
    from wavesync_motion.checks.topp import topp_min_duration

    r = _two_link(tmp_path, 4.0, "[limits.effort]\ndefault = 2.0\n")    # the arm cannot hold itself out
    path = np.column_stack([np.linspace(-0.2, 0.2, 30), np.zeros(30)])
    with pytest.raises(InfeasibleGesture, match=r"gravity alone needs .* effort limit of j1"):
        topp_min_duration(path, r.velocity_limit, r.acceleration_limit, torque=r.torque_model)


# ------------------------------------------------------------- planted over-torque on the G1

def _tiny_effort_g1(tmp_path: Path, effort: float) -> Robot:
    text = (REPO / "robots" / "g1.toml").read_text()
    text = text.replace("[limits.position]", f"[limits.effort.joint]\nright_shoulder_pitch_joint = {effort}\n\n"
                                             "[limits.position]")
    path = tmp_path / "g1_weak.toml"
    path.write_text(text)
    return Robot.load(path)


def _raise_motion(robot, n: int = 61) -> np.ndarray:
    env = np.sin(np.pi * np.linspace(0.0, 1.0, n)) ** 2
    q = np.tile(np.asarray(robot.neutral), (n, 1))
    q[:, robot.joint_names.index("right_shoulder_pitch_joint")] += -0.6 * env
    return q


def test_planted_over_torque_clip_fails_the_audit(tmp_path, g1, capsys):
    from wavesync_motion.checks import audit
    from wavesync_motion.cli import audit as audit_cli

    weak = _tiny_effort_g1(tmp_path, 1.0)          # above the neutral pose's 0.44 N·m, below a raised arm's
    clip = tmp_path / "raise.npz"
    np.savez(clip, joint_names=np.array(g1.joint_names), q=_raise_motion(g1), fps=np.float64(30.0))
    assert audit_cli.main([str(clip), "--robot", "g1", "--no-collisions"]) == 0
    capsys.readouterr()
    assert audit_cli.main([str(clip), "--robot", str(weak.profile.path), "--no-collisions"]) == 1
    out = capsys.readouterr().out
    assert "torque_ratio" in out and "1 violation(s)" in out
    res = audit.audit(clip, str(weak.profile.path), collisions=False)
    (f,) = [f for f in res["findings"] if f.check == "torque_ratio"]
    assert f.violated and f.value > 1.0 and "right_shoulder_pitch_joint" in f.where


def test_planted_over_torque_is_refused_by_the_library_and_the_composer(tmp_path, g1):
    from wavesync_motion.gestures.errors import DemoRejected
    from wavesync_motion.gestures.preparation import prepare
    from wavesync_motion.gestures.store import GestureLibrary
    from wavesync_motion.mocap.robot_motion import RobotMotion
    from wavesync_motion.planning.composition.composer import InfeasibleTrajectory, compose
    from wavesync_motion.planning.composition.params import JointLimits
    from wavesync_motion.planning.schedule_types import GestureRequest
    from wavesync_motion.planning.wavefront import schedule
    from wavesync_motion.speech.words import Word

    weak = _tiny_effort_g1(tmp_path, 1.0)
    motion = RobotMotion(g1.joint_names, _raise_motion(g1), 30.0)
    meta = {"label": "raise", "type": "beat", "hands": "right"}
    with pytest.raises(DemoRejected, match=r"gravity alone needs \d\.\d+ x the effort limit of right_shoulder_pitch_joint"):
        GestureLibrary(weak).add_robot_clip(motion, meta)
    clip = GestureLibrary(g1).add_robot_clip(motion, meta)          # built on the real G1
    with pytest.raises(InfeasibleGesture, match="gravity alone"):
        prepare(clip, None, weak, collisions=False)
    # the composer: the same plan under the weak robot's limits is never written
    g = prepare(clip, None, g1, collisions=False)
    words = [Word(0.2, 0.5, 1.0, 0), Word(0.5, 0.8, 0.3, 0)]
    plan = schedule(words, [GestureRequest(0, g.nominal_duration_s, g.stroke_phase, g.lower_bound_s, (0, 0),
                                           clip.label)])
    strong = compose(plan, [g.motion], JointLimits.from_robot(g1))
    assert strong.report.torque is not None and strong.report.torque.max_torque_ratio <= 1.0
    with pytest.raises(InfeasibleTrajectory, match=r"torque ratio \d\.\d+ at right_shoulder"):
        compose(plan, [g.motion], JointLimits.from_robot(weak))


# --------------------------------------------------------------------------- blends within the torques

@pytest.mark.parametrize("jerk", [False, True])
def test_blends_are_slowed_until_their_torques_fit(tmp_path, jerk):
    """A fast move of the two-link arm needs several times the 25 N·m given to its
    shoulder: the composer's blend search slows it until it fits, and leaves it alone
    unenforced."""
    from dataclasses import replace

    from wavesync_motion.planning.composition.blends import shortest_move_kinematic, shortest_quintic_kinematic
    from wavesync_motion.planning.composition.params import BLEND_LIMIT_FRACTION, ComposeParams, JointLimits
    from wavesync_motion.planning.composition.torque import blend_torque_ratio, shortest_move, shortest_quintic

    robot = _two_link(tmp_path, 20.0, "[limits.effort.joint]\nj1 = 25.0\n")
    assert robot.torque_limited                    # enforced by default
    lim = JointLimits.from_robot(robot, jerk=jerk)
    p = ComposeParams(transitions="jerk_limited" if jerk else "quintic")
    zero = np.zeros(2)
    a, b = (np.array([-1.5, 0.0]), zero, zero), (np.array([0.0, 0.3]), zero, zero)
    if jerk:
        fast, slow = shortest_move_kinematic(a, b, 0.0, lim, p), shortest_move(a, b, 0.0, lim, p)
    else:
        fast, slow = shortest_quintic_kinematic(a, b, 0.0, lim, p, 10.0), shortest_quintic(a, b, 0.0, lim, p, 10.0)
    assert fast is not None and slow is not None
    assert blend_torque_ratio(fast, lim) > 2.0
    assert blend_torque_ratio(slow, lim) <= BLEND_LIMIT_FRACTION and slow[0] > fast[0]
    # without the torque model (a profile with enforce = false) the blend is the kinematic one
    free = replace(lim, torque=None)
    again = shortest_move(a, b, 0.0, free, p) if jerk else shortest_quintic(a, b, 0.0, free, p, 10.0)
    assert again is not None and again[0] == fast[0]


def test_enforcement_can_be_turned_off_in_the_profile(tmp_path):
    robot = _two_link(tmp_path, 20.0, "[limits.effort]\nenforce = false\n")
    assert not robot.torque_limited and robot.effort_limit[1] == 20.0      # still reported
    with pytest.raises(ProfileError, match=r"limits\.effort\.enforce"):
        _two_link(tmp_path, extra='[limits.effort]\nenforce = "no"\n')


def test_fluent_g1_scene_stays_within_the_effort_limits(g1):
    """The lead-in of the casual scene accelerated the shoulder past its 25 N·m; the
    composer now slows that blend."""
    from wavesync_motion import Script, plan_dialogue
    from wavesync_motion.pipeline.segment_gestures import load_library
    from wavesync_motion.speech import synthesize

    g1_library = load_library(g1)
    script = Script.from_json(Path(__file__).resolve().parents[1] / "scenarios" / "s2_casual.json")
    sp = synthesize(script)
    res = plan_dialogue(script, sp.timings, g1, g1_library, audio=sp.audio, sample_rate=sp.sample_rate)
    audit = res.audit.to_json()
    assert audit["torque_limited"] and audit["max_torque_ratio"] <= 1.0 and audit["ok"]
