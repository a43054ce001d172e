"""Planning on the speech timeline: the Semantic Importance Wave, the Wavefront scheduler (its
types, input arrays, closed forms and ``fluent`` pass; pure numbers in, plan out), pauses and
shifts, composition into one trajectory (:mod:`.composition`), jerk-limited moves.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
