"""Human motion in, robot motion out: SMPL skeletons and AMASS loading, keypoint targets,
size scaling and reach, PlaCo IK retargeting, its quality report and robot-space motions.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
