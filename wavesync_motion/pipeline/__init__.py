"""The whole job: script + timings (+ audio) + robot + library -> plan, trajectory, audit; ``say``.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
