"""Gestures: DMPs, the quintic, emotion styles, the clip and its preparation for scheduling
(bounds, retiming), the library store, its retrieval, build, manifests and staleness.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
