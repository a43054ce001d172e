"""The robot: its validated profile, Pinocchio model, meshes, collision geometry and pairs,
position-limit reports, batched forward kinematics and joint torques (RNEA against the
effort limits).

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
