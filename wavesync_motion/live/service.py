"""The local service behind ``wavesync serve``: HTTP ``POST /say`` and a WebSocket ``/stream``.

One process holds the robot and its gesture library, loaded once at start-up, and
answers:

* ``POST /say`` -- a text or a script in, the schedule and the output files out
  (:func:`wavesync_motion.pipeline.say.say`, the same outputs as ``wavesync say``);
* ``GET /outputs/<id>/<file>`` -- one file of a ``/say`` output folder;
* ``WS /stream`` -- text fragments in, committed chunks of speech and motion out
  (:class:`wavesync_motion.live.streaming.StreamingPlanner`);
* ``GET /health`` and ``GET /robots``.

The wire protocol, the error codes and the security model are in docs/serve.md.
Planning is CPU-bound and not made for concurrent threads (the pipeline's memos and
:func:`~wavesync_motion._parallel.fork_map`'s forked workers share process state),
so every planning job runs on one worker thread, :class:`~.lane.PlanLane`, off the
event loop: ``/health`` answers while a ``/say`` runs, and stream fragments go ahead
of queued ``/say`` jobs. Each stream is a :class:`~.stream_session.StreamSession`;
where the service may listen is :mod:`~.binding`'s rule.
"""
from __future__ import annotations

import asyncio
import base64
import collections
import contextlib
import dataclasses
import hmac
import itertools
import logging
import os
import re
import secrets
import shutil
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import __version__, limits
from .._errors import InputError, LimitExceeded, OutputError, WavesyncError
from .binding import DEFAULT_HOST, DEFAULT_PORT
from .lane import SAY_PRIORITY, PlanLane
from .stream_session import StreamSession
from .wire import dumps

if TYPE_CHECKING:   # aiohttp is imported where used: ``wavesync --help`` should not pay for it
    from aiohttp import web

logger = logging.getLogger(__name__)

__all__ = ["KEEP_OUTPUTS", "MAX_PENDING", "Service", "run"]

KEEP_OUTPUTS = 32
"""``/say`` output folders kept in the server's temporary folder; the oldest is removed
beyond this count (about 3.5 MB each with the preview)."""
MAX_PENDING = 16
"""``/say`` jobs admitted (running or queued) at once; more are answered 503: a queue
this long already waits ~8 s (0.5 s per short sentence) and a client should back off."""
MAX_STREAMS = 8
"""WebSocket streams open at once; more are answered 503 (each holds a planner)."""
MAX_SEED = 2**63 - 1
"""The largest ``seed`` a request may give (an int64, what every RNG here accepts)."""
SAY_FIELDS = ("text", "script", "mode", "seed", "inline", "preview")
"""The fields of a ``POST /say`` body; any other is a 400 (a misspelt field is not ignored)."""
INLINE_FILES = ("speech.wav", "trajectory.npz", "preview.html")
"""The files ``"inline": true`` returns as base64 in the ``/say`` answer."""
CONTENT_TYPES = {".json": "application/json", ".wav": "audio/wav", ".npz": "application/octet-stream",
                 ".csv": "text/csv", ".png": "image/png", ".html": "text/html"}
"""Content types of the output files served by ``GET /outputs/<id>/<file>``."""
WARM_TEXT = "Hello everyone, welcome."
"""Planned once at start-up (:meth:`Service.warm`): a cold first plan takes ~2 s (imports,
eSpeak NG, collision models), a warm one ~0.2 s."""
_ID = re.compile(r"^[0-9]{6}-[0-9a-f]{8}$")


# --------------------------------------------------------------------------- the service


def _error(status: int, message: str, **headers: str) -> web.Response:
    from aiohttp import web

    return web.json_response({"error": message}, status=status, headers=headers or None)


def _status_of(exc: WavesyncError) -> int:
    """The HTTP status of a user error: 413 for a limit, 400 for other bad input,
    422 for a well-formed request that cannot be planned (an infeasible gesture)."""
    if isinstance(exc, LimitExceeded):
        return 413
    if isinstance(exc, InputError):
        return 400
    if isinstance(exc, OutputError):
        return 500
    return 422


@dataclasses.dataclass(frozen=True)
class _Say:
    """A validated ``POST /say`` body."""

    text: str | None
    script: Any
    mode: str
    seed: int
    inline: bool
    preview: bool


class Service:
    """The state of one ``wavesync serve`` process and its aiohttp application.

    Args:
        robot: the loaded :class:`~.model.Robot`.
        library: its :class:`~.store.GestureLibrary`.
        token: the bearer token every request must carry, or None (loopback only).
        keep_outputs: ``/say`` output folders kept (oldest removed beyond).
        work_dir: where the output folders go (default: a new temporary folder,
            removed when the service stops).
        max_pending: ``/say`` jobs admitted at once (running or queued); more are 503.
    """

    def __init__(self, robot, library, *, token: str | None = None, keep_outputs: int = KEEP_OUTPUTS,
                 work_dir: str | os.PathLike | None = None, max_pending: int = MAX_PENDING):
        if keep_outputs < 1:
            raise InputError("--keep", "", f"expected at least 1 output folder, got {keep_outputs}")
        if max_pending < 1:
            raise InputError("--max-pending", "", f"expected at least 1 job, got {max_pending}")
        self.max_pending = int(max_pending)
        self.robot = robot
        self.library = library
        self.token = token
        self.keep_outputs = int(keep_outputs)
        self._own_dir = work_dir is None
        self.work_dir = Path(tempfile.mkdtemp(prefix="wavesync-serve-")) if work_dir is None else Path(work_dir)
        self.work_dir.mkdir(parents=True, exist_ok=True)
        self.outputs: collections.OrderedDict[str, Path] = collections.OrderedDict()
        from . import lookahead as _lookahead

        _lookahead.start(self.robot, self.library)     # forked now, before this process has threads
        self.lane = PlanLane()
        self.pending = 0
        self.streams = 0
        self.served = 0
        self.started = time.monotonic()
        self._ids = itertools.count(1)
        self._closed = False
        self._sockets: set = set()          # the open streams' WebSockets, closed on shutdown

    def warm(self) -> float:
        """Stream :data:`WARM_TEXT` once and throw it away, so the first real request
        finds the imports, the speech engine and the planner's caches ready; [s] taken.

        A failure is logged, not raised: the service works cold too.
        """
        from .streaming import StreamingPlanner

        t0 = time.perf_counter()
        try:
            planner = StreamingPlanner(self.robot, self.library)
            planner.feed(WARM_TEXT)
            planner.close()
        except WavesyncError as exc:
            logger.warning("warm-up failed (the first request will be slower): %s", exc)
        return time.perf_counter() - t0

    # ---- the application

    def app(self) -> web.Application:
        """The aiohttp application (routes, token check, JSON errors, size limit)."""
        from aiohttp import web

        @web.middleware
        async def middleware(request: web.Request, handler) -> web.StreamResponse:
            return await self._middleware(request, handler)

        app = web.Application(middlewares=[middleware],
                              client_max_size=int(limits.limit("REQUEST_BYTES")))
        app.router.add_get("/health", self.health)
        app.router.add_get("/robots", self.robots)
        app.router.add_post("/say", self.say)
        app.router.add_get("/outputs/{id}/{name}", self.output_file)
        app.router.add_get("/stream", self.stream)
        app.on_shutdown.append(self._close_streams)
        return app

    async def _close_streams(self, app: web.Application) -> None:
        """On shutdown, close every open stream with 1001 (going away): their handlers
        end instead of waiting for the clients."""
        from aiohttp import WSCloseCode

        for ws in list(self._sockets):
            with contextlib.suppress(ConnectionError, RuntimeError):
                await ws.close(code=WSCloseCode.GOING_AWAY, message=b"server shutdown")

    def close(self) -> None:
        """Stop the planning lane; remove the temporary folder if the service made it (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.lane.close()
        if self._own_dir:
            shutil.rmtree(self.work_dir, ignore_errors=True)

    async def _middleware(self, request: web.Request, handler) -> web.StreamResponse:
        from aiohttp import web

        if self.token is not None and not self._authorized(request):
            return _error(401, "request: authorization: missing or wrong token (send the header "
                               "'Authorization: Bearer TOKEN'; a WebSocket may pass ?token=TOKEN)",
                          **{"WWW-Authenticate": "Bearer"})
        try:
            return await handler(request)
        except web.HTTPRequestEntityTooLarge:
            size = f"{request.content_length:,} bytes" if request.content_length is not None else "the body"
            return _error(413, f"request: body: {size} exceeds the limit REQUEST_BYTES = "
                               f"{limits.limit('REQUEST_BYTES'):,.0f} (raise it with WAVESYNC_MAX_REQUEST_BYTES=N)")
        except web.HTTPException as exc:              # 404, 405, ...: the same JSON shape
            if exc.status < 400:
                raise
            return _error(exc.status, f"{request.method} {request.path}: {exc.reason}")

    def _authorized(self, request: web.Request) -> bool:
        assert self.token is not None
        given = None
        header = request.headers.get("Authorization", "")
        if header[:7].lower() == "bearer ":
            given = header[7:].strip()
        elif request.path == "/stream":       # a browser WebSocket cannot set headers
            given = request.query.get("token")
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    # ---- small endpoints

    async def health(self, request: web.Request) -> web.Response:
        """``GET /health``: the service is up (and how busy it is)."""
        from aiohttp import web

        return web.json_response({"status": "ok", "version": __version__, "robot": self.robot.name,
                                  "uptime_s": round(time.monotonic() - self.started, 3),
                                  "pending_say": self.pending, "open_streams": self.streams,
                                  "served_say": self.served})

    async def robots(self, request: web.Request) -> web.Response:
        """``GET /robots``: the robot this service drives, and the built-in robots."""
        from aiohttp import web

        from ..robot_model.profile import BUILTIN_ROBOTS

        r = self.robot
        return web.json_response({
            "loaded": {"name": r.name, "n_joints": int(r.n_joints), "joint_names": list(r.joint_names),
                       "gestures": sorted(self.library.vocabulary())},
            "builtin": list(BUILTIN_ROBOTS)})

    # ---- POST /say

    def parse_say(self, body: bytes) -> _Say:
        """Validate a ``POST /say`` body (module doc); one-line :class:`InputError` s.

        Raises:
            InputError: not UTF-8 JSON, not an object, an unknown field, both or neither
                of ``text`` and ``script``, an unknown ``mode``, a bad ``seed``.
            LimitExceeded: a text longer than ``TEXT_CHARS``.
        """
        from .._io import brief, parse_json
        from ..planning.schedule_types import MODES
        from ..scripting.script import _PairsDict

        try:
            text = body.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InputError("request", "", f"not UTF-8 text (byte {exc.start})") from None
        obj = parse_json(text, "request", object_pairs_hook=_PairsDict)
        if not isinstance(obj, Mapping):
            raise InputError("request", "", f"expected a JSON object, got {type(obj).__name__}")
        unknown = sorted(set(obj) - set(SAY_FIELDS))
        if unknown:
            raise InputError("request", unknown[0], f"unknown field; expected some of {', '.join(SAY_FIELDS)}")
        if ("text" in obj) == ("script" in obj):
            raise InputError("request", "text", "give exactly one of 'text' and 'script'")
        say_text = obj.get("text")
        if "text" in obj:
            if not isinstance(say_text, str):
                raise InputError("request", "text", f"expected a string, got {brief(say_text)}")
            if not say_text.strip():
                raise InputError("request", "text", "nothing to say: the text is empty")
            limits.check_text(say_text, "request", "text")
        script = obj.get("script")
        if "script" in obj and not isinstance(script, Mapping):
            raise InputError("request", "script", f"expected a script object (with a 'sequence'), got "
                                                  f"{type(script).__name__}")
        mode = obj.get("mode", "fluent")
        if mode not in MODES:
            raise InputError("request", "mode", f"expected one of {', '.join(MODES)}, got {brief(mode)}")
        seed = obj.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
            raise InputError("request", "seed", f"expected an integer in [0, 2**63), got {brief(seed)}")
        flags = {}
        for name, default in (("inline", False), ("preview", True)):
            value = obj.get(name, default)
            if not isinstance(value, bool):
                raise InputError("request", name, f"expected true or false, got {brief(value)}")
            flags[name] = value
        return _Say(say_text, script, mode, seed, **flags)

    async def say(self, request: web.Request) -> web.Response:
        """``POST /say``: plan a text or a script, answer the schedule and the files."""
        from aiohttp import web

        try:
            req = self.parse_say(await request.read())
        except WavesyncError as exc:
            return _error(_status_of(exc), str(exc))
        if self.pending >= self.max_pending:
            return _error(503, f"request: busy: {self.pending} /say jobs are queued (at most {self.max_pending}); "
                               "retry later", **{"Retry-After": "1"})
        out_id = f"{next(self._ids):06d}-{secrets.token_hex(4)}"
        self.pending += 1
        try:
            answer = await self.lane.run(SAY_PRIORITY, lambda: self._plan_say(req, out_id))
        except Exception as exc:
            # say() leaves no folder when it fails; a failure after it (reading the files back) might
            shutil.rmtree(self.work_dir / out_id, ignore_errors=True)
            if isinstance(exc, WavesyncError):
                return _error(_status_of(exc), str(exc))
            logger.exception("POST /say failed")
            return _error(500, "request: internal error while planning (see the server log)")
        finally:
            self.pending -= 1
        self._register(out_id, self.work_dir / out_id)     # here, on the loop: the registry has one thread
        self.served += 1
        return web.json_response(answer, dumps=dumps)

    def _plan_say(self, req: _Say, out_id: str) -> dict[str, Any]:
        """Run :func:`~.say.say` into a new output folder (on the lane's thread)."""
        from ..pipeline.say import say
        from ..scripting.script import Script

        script = Script.from_json(req.script, source="request.script") if req.script is not None else None
        out = self.work_dir / out_id
        result = say(req.text, script=script, robot=self.robot, library=self.library, out_dir=out,
                     mode=req.mode, seed=req.seed, preview=req.preview)
        d = result.dialogue
        answer: dict[str, Any] = {
            "id": out_id, "ok": result.ok, "robot": d.robot_name, "mode": req.mode, "seed": req.seed,
            "duration_s": float(d.trajectory.duration_s),
            "audit": d.audit.to_json(), "schedule": d.schedule_json(),
            "files": {f.name: f"/outputs/{out_id}/{f.name}" for f in result.files},
        }
        if req.inline:
            answer["inline"] = {name: base64.b64encode((out / name).read_bytes()).decode("ascii")
                                for name in INLINE_FILES if (out / name).is_file()}
        return answer

    def _register(self, out_id: str, out: Path) -> None:
        """Keep ``out``; remove the oldest output folders beyond :attr:`keep_outputs`."""
        self.outputs[out_id] = out
        while len(self.outputs) > self.keep_outputs:
            _, old = self.outputs.popitem(last=False)
            shutil.rmtree(old, ignore_errors=True)

    async def output_file(self, request: web.Request) -> web.StreamResponse:
        """``GET /outputs/<id>/<file>``: one file of a kept ``/say`` output folder."""
        from aiohttp import web

        from ..pipeline.say import OUTPUT_FILES

        out_id, name = request.match_info["id"], request.match_info["name"]
        folder = self.outputs.get(out_id) if _ID.match(out_id) else None
        if folder is None:
            return _error(404, f"outputs: {out_id}: no such output (removed after {self.keep_outputs} newer ones, "
                               "or never made)")
        if name not in OUTPUT_FILES or not (folder / name).is_file():
            return _error(404, f"outputs: {out_id}/{name}: no such file")
        path = folder / name
        return web.FileResponse(path, headers={"Content-Type": CONTENT_TYPES.get(path.suffix,
                                                                                  "application/octet-stream")})

    # ---- WS /stream

    def parse_stream_query(self, query: Mapping[str, str]) -> tuple[str, int]:
        """``mode`` and ``seed`` of a ``/stream`` URL's query (defaults ``fluent``, 0).

        Raises:
            InputError: an unknown mode or a seed that is not an integer in [0, 2**63).
        """
        from .._io import brief
        from ..planning.schedule_types import MODES

        mode = query.get("mode", "fluent")
        if mode not in MODES:
            raise InputError("request", "mode", f"expected one of {', '.join(MODES)}, got {brief(mode)}")
        raw = query.get("seed", "0")
        seed = int(raw) if re.fullmatch(r"[0-9]{1,19}", raw) else -1
        if not 0 <= seed <= MAX_SEED:
            raise InputError("request", "seed", f"expected an integer in [0, 2**63), got {brief(raw)}")
        return mode, seed

    async def stream(self, request: web.Request) -> web.StreamResponse:
        """``WS /stream``: text fragments in, committed chunks out (docs/serve.md)."""
        from aiohttp import web

        try:
            mode, seed = self.parse_stream_query(request.query)
        except InputError as exc:
            return _error(400, str(exc))
        if self.streams >= MAX_STREAMS:
            return _error(503, f"request: busy: {self.streams} streams are open (at most {MAX_STREAMS})")
        ws = web.WebSocketResponse(max_msg_size=int(limits.limit("STREAM_MESSAGE_BYTES")))
        await ws.prepare(request)
        self.streams += 1
        self._sockets.add(ws)
        try:
            await StreamSession(self.lane, self.robot, self.library, ws, mode, seed).run()
        finally:
            self._sockets.discard(ws)
            self.streams -= 1
        return ws


# --------------------------------------------------------------------------- running



def run(service: Service, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
        ready: Callable[[str, int], None] | None = None) -> None:
    """Serve ``service`` on ``host:port`` until interrupted (SIGINT/SIGTERM).

    Args:
        service: the :class:`Service`.
        host: the address to listen on (checked with :func:`~.binding.check_bind` by the caller).
        port: the TCP port (0: any free port).
        ready: called with the bound host and port once the socket listens and the
            service is warm (:meth:`Service.warm`).

    The process's :func:`~wavesync_motion._parallel.fork_map` runs serially from here on
    (``WAVESYNC_WORKERS=1``): forking a process that runs an event loop thread beside the
    planning thread can copy a lock another thread holds, and the forked worker then
    waits on it forever (seen on the second ``/say`` of a test run).

    Raises:
        InputError: the address cannot be bound (in use, not an address of this machine).
    """
    from .._parallel import WORKERS_ENV

    os.environ[WORKERS_ENV] = "1"
    asyncio.run(_serve(service, host, port, ready))


async def _serve(service: Service, host: str, port: int, ready: Callable[[str, int], None] | None) -> None:
    import signal

    from aiohttp import web

    runner = web.AppRunner(service.app(), access_log=None, handle_signals=False)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    try:
        await site.start()
    except OSError as exc:
        await runner.cleanup()
        raise InputError("--port", "", f"cannot listen on {host}:{port} ({exc.strerror or exc})") from None
    addresses = runner.addresses
    bound_port = int(addresses[0][1]) if addresses else port
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    warm_s = await service.lane.run(SAY_PRIORITY, service.warm)   # requests meanwhile queue behind it
    logger.debug("warm-up took %.2f s", warm_s)
    if ready is not None:
        ready(host, bound_port)
    try:
        await stop.wait()
    finally:
        await runner.cleanup()
