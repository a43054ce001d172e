"""Preview a joint trajectory in Meshcat: a self-contained HTML page or a live viewer.

:func:`~.page.export_html` writes one HTML file that plays the animation in a browser
with no network: Meshcat's viewer script is inlined, the scene (light preview meshes,
per-link keyframes) is embedded as base64 msgpack commands, and ``speech.wav`` may be
embedded as an ``<audio>`` element that restarts with the animation.
:func:`~.viewer.serve` starts Meshcat's local server and plays the trajectory in real
time.

Preview meshes are the URDF's ``<visual>`` geometry, placed on the Pinocchio model's
joints as ``pin.buildGeomFromUrdf(..., VISUAL)`` places them (:mod:`.visuals`),
decimated with ``fast_simplification`` to about
:data:`~.meshes.DEFAULT_MAX_FACES` triangles each and cached (:mod:`.meshes`). The
scene (:mod:`.scene`) places them at every keyframe and frames the camera; its
objects and transforms are encoded as Meshcat commands (:mod:`.commands`) and its
keyframes as one Meshcat animation (:mod:`.animation`).

Conventions: transforms are 4×4 homogeneous matrices ``T_world_geom`` in the world
frame of the fixed-base Pinocchio model; quaternions sent to three.js are ``xyzw``.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
