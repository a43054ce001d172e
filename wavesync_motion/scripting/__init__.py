"""The script: its schema, the offline scripter and the LLM client.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
