"""Human motion in, robot motion out: SMPL skeletons and AMASS loading, PlaCo IK retargeting
and its quality report.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
