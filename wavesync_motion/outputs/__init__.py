"""What a run writes besides the numbers: the Meshcat preview, the figures and ROS 2 bags.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
