"""The live viewer: the scene played in Meshcat's own server, in real time.

:func:`serve` starts Meshcat's local server (or connects to a running one), sends the
scene's setup (:mod:`.scene`), then the moving nodes' transforms at wall-clock speed,
until interrupted; it stops the server it started without lingering.
"""
from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from ..._errors import InputError
from ...planning.trajectory import Trajectory, load_trajectory
from .commands import set_transform
from .meshes import DEFAULT_MAX_FACES
from .scene import DEFAULT_FPS, build_scene

if TYPE_CHECKING:  # pragma: no cover
    from ...robot_model.model import Robot

__all__ = ["SERVER_STOP_TIMEOUT_S", "serve"]


class _Lowered:
    """Adapter: Meshcat's ViewerWindow.send wants an object with ``lower()``."""

    __slots__ = ("cmd",)

    def __init__(self, cmd: dict[str, Any]):
        self.cmd = cmd

    def lower(self) -> dict[str, Any]:
        return self.cmd


#: How long [s] the Meshcat server gets to stop after SIGTERM before it is killed.
SERVER_STOP_TIMEOUT_S = 5.0


def serve(trajectory: str | os.PathLike | Mapping[str, Any] | Trajectory, robot: Robot, *,
          loop: bool = True, fps: float = DEFAULT_FPS, max_faces: int = DEFAULT_MAX_FACES,
          zmq_url: str | None = None, on_url: Callable[[str], None] | None = None,
          cache_dir: str | os.PathLike | None = None, stop: threading.Event | None = None) -> str:
    """Play ``trajectory`` on ``robot`` in a live Meshcat viewer, in real time.

    Starts Meshcat's local server (or connects to ``zmq_url``), reports the viewer's
    URL through ``on_url`` (default: print it), then plays the clip at wall-clock
    speed, in a loop until interrupted (Ctrl-C, SIGTERM, or ``stop`` set) unless
    ``loop`` is False. The server stops with the process.

    Args:
        trajectory, robot, fps, max_faces, cache_dir: as for :func:`export_html`
            (``fps`` is the rate of transform updates [Hz]).
        loop: replay until interrupted; False plays once.
        zmq_url: an already running Meshcat server (``tcp://127.0.0.1:6000``).
        on_url: called with the viewer's URL once the scene is loaded.
        stop: an event that ends playback when set.

    Returns:
        The viewer's URL.
    """
    import meshcat

    if not fps > 0:
        raise InputError("fps", "", f"expected a positive update rate [Hz], got {fps!r}")
    traj = load_trajectory(trajectory)
    scene = build_scene(traj, robot, fps, max_faces, cache_dir)
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its own banner
        vis = meshcat.Visualizer(zmq_url=zmq_url)
    window = vis.window
    for cmd in scene.setup:
        window.send(_Lowered(cmd))
    url = vis.url()
    (on_url or (lambda u: print(u, flush=True)))(url)
    stop = stop or threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():
        def _terminate(signum, frame):  # SIGTERM → the same clean exit as Ctrl-C
            raise KeyboardInterrupt
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        while not stop.is_set():
            start = time.monotonic()
            for k, t in enumerate(scene.times):
                delay = start + t - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
                for i, path in enumerate(scene.moving):
                    window.send(_Lowered(set_transform(path, scene.T_moving[k, i])))
            if not loop:
                break
            if scene.times[-1] == 0 and stop.wait(1.0 / fps):
                break
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        _close_window(window)
    return url


def _close_window(window) -> None:
    """Close Meshcat's socket without lingering and stop the server we started.

    Interrupted in the middle of a request, the REQ socket keeps an unsent message,
    and zmq's default linger made the interpreter's exit wait for it forever.
    """
    socket = getattr(window, "zmq_socket", None)
    if socket is not None:
        socket.close(linger=0)
    proc = getattr(window, "server_proc", None)
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=SERVER_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
