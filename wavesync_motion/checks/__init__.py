"""Checks of what was planned: kinematic feasibility (TOPP-RA, limits, self-collision), the audit,
the paper's metrics, the evaluation and the semantic-grounding measure.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
