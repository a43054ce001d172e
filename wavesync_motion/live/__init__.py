"""Live dialogue: the streaming planner, its look-ahead helper process and the local service.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
