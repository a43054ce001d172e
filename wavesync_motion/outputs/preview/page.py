"""The offline HTML page (``preview.html``): Meshcat's viewer, the scene and the audio in
one file that plays with no network.

:func:`export_html` inlines Meshcat's viewer script, embeds the scene (:mod:`.scene`)
and its animation (:mod:`.animation`) as base64 msgpack commands, and the speech as
an ``<audio>`` element that restarts with the animation; a long dialogue stays within
:data:`PREVIEW_MAX_BYTES` (the audio linked or left out, the keyframes decimated).
Every value enters the page through :func:`embed`.
"""
from __future__ import annotations

import base64
import dataclasses
import html
import importlib.util
import json
import logging
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from ..._errors import InputError
from ..._io import write_text_atomic
from ...planning.trajectory import Trajectory, load_trajectory
from .animation import set_animation
from .commands import pack
from .meshes import DEFAULT_MAX_FACES
from .scene import DEFAULT_FPS, build_scene

if TYPE_CHECKING:  # pragma: no cover
    from ...robot_model.model import Robot

logger = logging.getLogger(__name__)

__all__ = ["AUDIO_MAX_SHARE", "DEFAULT_REPETITIONS", "PREVIEW_MAX_BYTES", "embed", "export_html"]

#: How many times the HTML animation repeats after loading (then it holds the last pose).
DEFAULT_REPETITIONS = 1000
#: Size budget of ``preview.html`` [bytes] at any dialogue length (see :func:`export_html`).
PREVIEW_MAX_BYTES = 10_000_000
#: The largest share of the budget the embedded audio (with the fixed parts: Meshcat's
#: script and the meshes) may take; longer audio is linked, not embedded.
AUDIO_MAX_SHARE = 0.75

_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; background: #ffffff; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#wavesync-note {{ position: fixed; left: 12px; bottom: 12px; z-index: 10; font: 12px sans-serif; color: #555; }}
#wavesync-sound {{ position: fixed; left: 12px; top: 12px; z-index: 10; font: 14px sans-serif;
  padding: 6px 10px; border: 1px solid #999; border-radius: 4px; background: #f4f4f4; cursor: pointer; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{meshcat_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var commands = [{commands}];
  for (var i = 0; i < commands.length; i++) {{
    var raw = atob(commands[i]);
    var bytes = new Uint8Array(raw.length);
    for (var j = 0; j < raw.length; j++) bytes[j] = raw.charCodeAt(j);
    viewer.handle_command_bytearray(bytes);
  }}
}})();
</script>
{audio}
<script>
// preview.html#t=1.5 shows the pose at 1.5 s, paused (for stills and tests).
(function () {{
  var m = /[#&]t=([0-9.]+)/.exec(location.hash);
  if (!m) return;
  var audio = document.getElementById("wavesync-audio");
  if (audio) audio.pause();
  viewer.animator.pause();
  viewer.animator.seek(parseFloat(m[1]));
}})();
</script>
</body>
</html>
"""

_AUDIO = """<audio id="wavesync-audio" preload="auto" src="{src}"></audio>
<button id="wavesync-sound" type="button">&#9654; play with sound</button>
<script>
(function () {{
  var audio = document.getElementById("wavesync-audio");
  function restart() {{
    viewer.animator.reset();
    viewer.animator.play();
    audio.currentTime = {t0};
    return audio.play();
  }}
  document.getElementById("wavesync-sound").onclick = function () {{ restart(); }};
  // Browsers block sound before a user gesture; try once, keep the button either way.
  if (!/[#&]t=/.test(location.hash)) restart().catch(function () {{ viewer.animator.play(); }});
}})();
</script>"""


#: What ``embed(value, "js")`` escapes beyond JSON: a ``</script>`` or ``<!--`` inside a
#: string literal would end the script element; U+2028/2029 end a JS line.
_JS_UNSAFE = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028", "\u2029": "\\u2029"}


def embed(value: Any, context: Literal["html", "js"]) -> str:
    """The one way a value enters the page.

    ``"html"``: text or an attribute value (``html.escape`` with quotes), for the title
    and attributes. ``"js"``: a JavaScript (JSON) literal that is safe inside a
    ``<script>`` element, for every string or number the scripts read: ``json.dumps``
    with ``<``, ``>``, ``&``, U+2028 and U+2029 as unicode escapes.
    """
    if context == "html":
        return html.escape(str(value), quote=True)
    if context == "js":
        text = json.dumps(value, ensure_ascii=False, allow_nan=False)
        for ch, esc in _JS_UNSAFE.items():
            text = text.replace(ch, esc)
        return text
    raise ValueError(f"unknown context {context!r}")


def _meshcat_js() -> str:
    """Meshcat's viewer bundle, found without importing ``meshcat`` (which loads zmq and tornado)."""
    spec = importlib.util.find_spec("meshcat")
    folders = list(spec.submodule_search_locations or []) if spec is not None else []
    for folder in folders:
        path = Path(folder) / "viewer" / "dist" / "main.min.js"
        if path.is_file():
            return path.read_text(encoding="utf-8")
    raise InputError("meshcat", "viewer/dist/main.min.js", "Meshcat's viewer script is missing "
                                                           "(pip install meshcat)")


def _wav_bytes(audio: str | os.PathLike | bytes) -> bytes:
    from ...speech.wav import decode_wav

    if isinstance(audio, (bytes, bytearray)):
        data, source = bytes(audio), "<audio bytes>"
    else:
        source = str(audio)
        try:
            data = Path(audio).read_bytes()
        except OSError as exc:
            raise InputError(source, "", f"cannot read the audio ({exc})") from None
    if len(data) < 12 or data[:4] != b"RIFF" or data[8:12] != b"WAVE":
        raise InputError(source, "", "not a RIFF/WAVE file")
    decode_wav(data, source)  # a corrupt file is an error, never embedded
    return data


def export_html(trajectory: str | os.PathLike | Mapping[str, Any] | Trajectory, robot: Robot,
                path: str | os.PathLike, audio: str | os.PathLike | bytes | None = None, *,
                fps: float = DEFAULT_FPS, max_faces: int = DEFAULT_MAX_FACES,
                repetitions: int = DEFAULT_REPETITIONS, cache_dir: str | os.PathLike | None = None,
                max_bytes: float = PREVIEW_MAX_BYTES) -> Path:
    """Write a self-contained HTML page that plays ``trajectory`` on ``robot``.

    The page needs no network: Meshcat's viewer script, the preview meshes, the
    keyframes and the audio are all inlined. It starts playing on load (muted unless
    the browser allows autoplay with sound; a button restarts it with sound).

    Args:
        trajectory: a ``trajectory.npz`` path, an output folder, arrays
            (``t`` (T,) [s], ``q`` (T, n) [rad], ``joint_names`` (n,)) or a
            :class:`Trajectory`; its joints must be controlled joints of ``robot``
            (the others stay at the neutral pose).
        robot: the robot to draw.
        path: the HTML file to write (atomically).
        audio: a WAV file (or its bytes) to embed, e.g. the output folder's
            ``speech.wav``; its time 0 is the trajectory's ``t = 0``. It is
            validated like :func:`~.wav.read_wav` reads it (16-bit PCM, a valid
            sample rate, whole frames); a corrupt file is an error.
        fps: keyframe rate [Hz] (subsampled from the trajectory; never upsampled).
        max_faces: triangle budget of each preview mesh.
        repetitions: how many times the animation loops.
        cache_dir: the preview mesh cache (default ``$XDG_CACHE_HOME/wavesync-motion/preview``).
        max_bytes: the page's size budget. A long dialogue stays within it: the audio
            is embedded while it takes at most :data:`AUDIO_MAX_SHARE` of it, else
            linked by name when it is a file next to the page (an output folder's
            ``speech.wav``), else left out; then the keyframes are decimated (every
            k-th kept). The page says which, in a note in its corner, and it is logged.

    Returns:
        ``path`` as a :class:`Path`.

    Raises:
        InputError: a missing or malformed trajectory or audio, or joint names the
            robot does not control (naming the file and the field).
    """
    if not fps > 0:
        raise InputError("fps", "", f"expected a positive keyframe rate [Hz], got {fps!r}")
    traj = load_trajectory(trajectory)
    wav = _wav_bytes(audio) if audio is not None else None
    scene = build_scene(traj, robot, fps, max_faces, cache_dir)
    out = Path(path)

    def encode(cmds: Sequence[Mapping[str, Any]]) -> str:
        return ",\n".join(embed(base64.b64encode(pack(c)).decode("ascii"), "js") for c in cmds)

    setup = encode(scene.setup)
    js = _meshcat_js()
    fixed = len(_PAGE) + len(_AUDIO) + len(js) + len(setup) + 2000
    notes = []
    src = None
    if wav is not None:           # embedded while it fits its share of the budget, else linked
        data_url = "data:audio/wav;base64," + base64.b64encode(wav).decode("ascii")
        if fixed + len(data_url) <= AUDIO_MAX_SHARE * max_bytes:
            src = data_url
        elif isinstance(audio, (str, os.PathLike)) and Path(audio).resolve().parent == out.resolve().parent:
            src = Path(audio).name
            notes.append(f"the audio is linked ({Path(audio).name}, next to this page), not embedded")
        else:
            notes.append("the audio is left out (too long to embed)")
    audio_html = "" if src is None else _AUDIO.format(src=embed(src, "html"),
                                                      t0=embed(round(max(0.0, scene.t0_s), 6), "js"))
    animation = encode([set_animation(scene, repetitions=repetitions, play=True)])
    budget = max_bytes - fixed - len(audio_html)
    step = 1
    while len(animation) > budget and len(scene.times) // step > 2:
        step = max(step + 1, math.ceil(step * len(animation) / max(budget, 1)))
        thinned = dataclasses.replace(scene, times=scene.times[::step], T_moving=scene.T_moving[::step])
        animation = encode([set_animation(thinned, repetitions=repetitions, play=True)])
    if step > 1:
        rate = fps / step
        notes.insert(0, f"keyframes decimated from {fps:g} to {rate:.3g} per second to stay under "
                        f"{max_bytes / 1e6:g} MB")
        logger.warning("%s: %s", out, "; ".join(notes))
    elif notes:
        logger.warning("%s: %s", out, "; ".join(notes))
    note_html = "" if not notes else f'<div id="wavesync-note">{embed("; ".join(notes), "html")}</div>'
    page = _PAGE.format(title=embed(f"wavesync preview: {robot.name}", "html"), meshcat_js=js,
                        commands=setup + ",\n" + animation, audio=audio_html + note_html)
    write_text_atomic(out, page)
    logger.info("wrote %s (%.1f MB, %d keyframes, %d moving links)", out, len(page) / 1e6,
                len(scene.times) // step, len(scene.moving))
    return out
