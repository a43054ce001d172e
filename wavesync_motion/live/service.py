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
so every planning job runs on one worker thread, :class:`PlanLane`, off the event
loop: ``/health`` answers while a ``/say`` runs, and stream fragments go ahead of
queued ``/say`` jobs.
"""
from __future__ import annotations

import asyncio
import base64
import collections
import contextlib
import dataclasses
import functools
import hmac
import ipaddress
import itertools
import json
import logging
import os
import queue
import re
import secrets
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from .. import __version__, limits
from .._errors import InputError, LimitExceeded, OutputError, WavesyncError

if TYPE_CHECKING:   # aiohttp is imported where used: ``wavesync --help`` should not pay for it
    from aiohttp import web

logger = logging.getLogger(__name__)

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "KEEP_OUTPUTS", "MAX_PENDING", "PlanLane", "Service", "check_bind",
           "is_loopback", "run"]

T = TypeVar("T")

DEFAULT_HOST = "127.0.0.1"
"""The default address: loopback, reachable from this machine only."""
DEFAULT_PORT = 8765
"""The default TCP port."""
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
STREAM_PRIORITY, SAY_PRIORITY = 0, 1
"""Job priorities on the :class:`PlanLane` (lower first): stream fragments are live."""
STREAM_INBOX_MESSAGES = 256
"""Messages a stream reads ahead of its planner (then the socket waits: backpressure)."""
_ID = re.compile(r"^[0-9]{6}-[0-9a-f]{8}$")
_LOCAL_NAMES = ("localhost",)


# --------------------------------------------------------------------------- binding


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) can only be reached from this machine.

    A host name other than ``localhost`` counts as remote: what it resolves to is up to
    the resolver, not to this check.
    """
    if host.lower() in _LOCAL_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_bind(host: str, allow_remote: bool, token: str | None) -> None:
    """Refuse a bind that would expose the service without protection.

    Args:
        host: the address to listen on.
        allow_remote: the explicit ``--allow-remote`` flag.
        token: the bearer token (None: no token).

    Raises:
        InputError: a non-loopback ``host`` without ``allow_remote``, or without a token;
            an empty token.
    """
    if token is not None and not token.strip():
        raise InputError("--token", "", "the token is empty")
    if is_loopback(host):
        return
    if not allow_remote:
        raise InputError("--host", "", f"{host!r} is not a loopback address: other machines could reach the "
                                       "service; pass --allow-remote (and --token) to bind it anyway")
    if token is None:
        raise InputError("--token", "", f"binding {host!r} (--allow-remote) needs a token: anyone on the network "
                                        "could drive the robot otherwise")


# --------------------------------------------------------------------------- the planning lane


class PlanLane:
    """One worker thread that runs planning jobs in priority order, then arrival order.

    Args:
        name: the thread's name.
    """

    def __init__(self, name: str = "wavesync-plan"):
        self._jobs: queue.PriorityQueue = queue.PriorityQueue()
        self._order = itertools.count()
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    def submit(self, priority: int, fn: Callable[[], T]) -> Future[T]:
        """Queue ``fn`` (lower ``priority`` first); its future resolves on the lane's thread."""
        future: Future[T] = Future()
        self._jobs.put((priority, next(self._order), fn, future))
        return future

    async def run(self, priority: int, fn: Callable[[], T]) -> T:
        """Await ``fn`` run on the lane."""
        return await asyncio.wrap_future(self.submit(priority, fn))

    def close(self) -> None:
        """Finish the queued jobs, then stop the thread."""
        self._jobs.put((max(STREAM_PRIORITY, SAY_PRIORITY) + 1, next(self._order), None, None))
        self._thread.join()

    def _work(self) -> None:
        while True:
            _, _, fn, future = self._jobs.get()
            if fn is None:
                return
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn())
            except BaseException as exc:        # handed to the awaiting request
                future.set_exception(exc)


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
            limits.check("TEXT_CHARS", len(say_text), "request", "text", f"{len(say_text):,} characters")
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
        return web.json_response(answer, dumps=_dumps)

    def _plan_say(self, req: _Say, out_id: str) -> dict[str, Any]:
        """Run :func:`~.dialogue.say` into a new output folder (on the lane's thread)."""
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
            await StreamSession(self, ws, mode, seed).run()
        finally:
            self._sockets.discard(ws)
            self.streams -= 1
        return ws


class StreamSession:
    """One WebSocket stream: feeds a planner, sends each committed chunk (docs/serve.md).

    Args:
        service: the :class:`Service` (robot, library, planning lane).
        ws: the prepared WebSocket.
        mode, seed: the planner's mode and style seed.
    """

    def __init__(self, service: Service, ws: web.WebSocketResponse, mode: str, seed: int):
        self.service = service
        self.ws = ws
        self.mode = mode
        self.seed = seed
        self.planner: Any = None
        self.chars = 0
        self.sent = 0
        self.t_end_s = 0.0

    async def run(self) -> None:
        """Serve the stream until the client closes it, sends ``{"close": true}`` or errs."""
        from aiohttp import WSMsgType

        from .streaming import StreamingPlanner

        lane = self.service.lane
        # messages are read as they arrive, so that a fragment fed while the next one
        # is already here skips the planner's look-ahead (it would only delay it)
        inbox: asyncio.Queue = asyncio.Queue(maxsize=STREAM_INBOX_MESSAGES)

        async def read() -> None:
            try:
                async for message in self.ws:
                    await inbox.put(message)
            except (ConnectionResetError, OSError) as exc:      # the client went away
                logger.debug("stream: reading stopped: %s", exc)
            finally:
                await inbox.put(None)

        reader = asyncio.create_task(read())
        try:
            self.planner = await lane.run(STREAM_PRIORITY, lambda: StreamingPlanner(
                self.service.robot, self.service.library, mode=self.mode, seed=self.seed))
            while (msg := await inbox.get()) is not None:
                if msg.type == WSMsgType.TEXT:
                    fragment, close = self._parse(msg.data)
                elif msg.type == WSMsgType.BINARY:
                    raise InputError("stream", "message", "binary messages are not accepted: send text fragments")
                else:                                 # ERROR (too large, broken frame): aiohttp closes the socket
                    break
                if fragment:
                    self.chars += len(fragment)
                    limits.check("TEXT_CHARS", self.chars, "stream", "text", f"{self.chars:,} characters")
                    feed = functools.partial(self.planner.feed, fragment, prepare_ahead=inbox.empty())
                    await self._send(await lane.run(STREAM_PRIORITY, feed))
                if close:
                    await self._send(await lane.run(STREAM_PRIORITY, self.planner.close))
                    await self.ws.send_json({"type": "end", "chunks": self.sent, "duration_s": self.t_end_s,
                                             "characters": self.chars})
                    await self.ws.close()
                    return
        except WavesyncError as exc:
            await self._fail(exc, 1009 if isinstance(exc, LimitExceeded) else 1008)
        except ConnectionResetError:                  # the client went away mid-send: nothing to answer
            logger.debug("stream: the client disconnected after %d chunk(s)", self.sent)
        except Exception:
            logger.exception("stream failed")
            await self._fail(None, 1011)
        finally:
            reader.cancel()

    def _parse(self, data: str) -> tuple[str, bool]:
        """A text message: ``(fragment, close)``. A message starting with ``{`` is JSON
        (``{"text": ...}`` and/or ``{"close": true}``); any other is a raw fragment."""
        from .._io import brief, parse_json

        if not data.lstrip().startswith("{"):
            return data, False
        obj = parse_json(data, "stream")
        unknown = sorted(set(obj) - {"text", "close"})
        if unknown:
            raise InputError("stream", unknown[0], "unknown field; expected 'text' and/or 'close'")
        text = obj.get("text", "")
        if not isinstance(text, str):
            raise InputError("stream", "text", f"expected a string, got {brief(text)}")
        close = obj.get("close", False)
        if not isinstance(close, bool):
            raise InputError("stream", "close", f"expected true or false, got {brief(close)}")
        return text, close

    async def _send(self, chunks: list) -> None:
        """Each chunk: its JSON (``type: chunk``), then its audio as one binary message."""
        for chunk in chunks:
            audio = chunk.audio.astype("<i2", copy=False).tobytes()
            await self.ws.send_str(_chunk_json(chunk, {"type": "chunk", "audio_bytes": len(audio),
                                                       "audio_format": "s16le"}))
            await self.ws.send_bytes(audio)
            self.sent += 1
            self.t_end_s = float(chunk.t1)

    async def _fail(self, exc: WavesyncError | None, code: int) -> None:
        message = str(exc) if exc is not None else "stream: internal error while planning (see the server log)"
        with contextlib.suppress(ConnectionError, RuntimeError):
            if not self.ws.closed:
                await self.ws.send_json({"type": "error", "error": message})
                await self.ws.close(code=code, message=message[:120].encode())


def _dumps(obj: Any) -> str:
    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


#: A chunk's JSON fields that hold its trajectory (most of its bytes).
_ARRAY_FIELDS = ("t", "q", "qd", "qdd")


def _chunk_json(chunk: Any, extra: dict[str, Any]) -> str:
    """A chunk's JSON message: :meth:`~.streaming.Chunk.to_json` and ``extra``.

    Written by ``orjson`` when it is installed (the ``serve`` extra): the trajectory
    arrays are ~0.45 MB of text for a 3-s chunk, which the ``json`` module takes
    ~11 ms to write (after ~1 ms of ``tolist``) and ``orjson`` ~0.6 ms from the arrays
    themselves: the same numbers (shortest round-trip floats; tested). ``orjson``
    writes NaN as null where ``json`` refuses it, so the arrays are checked finite and
    the other fields go through :func:`_dumps` first.
    """
    import numpy as np

    try:
        import orjson
    except ImportError:                                 # the json module alone: slower, the same numbers
        return _dumps({**chunk.to_json(), **extra})
    doc = {**chunk.to_json(arrays=False), **extra}
    _dumps(doc)                                         # refused where json refuses it
    out: dict[str, Any] = {}
    for key, value in doc.items():
        out[key] = value
        if key == "joint_names":                        # the arrays where to_json puts them
            for name in _ARRAY_FIELDS:
                a = np.ascontiguousarray(getattr(chunk, name), dtype=float)
                if not np.all(np.isfinite(a)):
                    raise ValueError(f"chunk {chunk.index}: {name} holds a non-finite value")
                out[name] = a
    return orjson.dumps(out, option=orjson.OPT_SERIALIZE_NUMPY).decode()


# --------------------------------------------------------------------------- running


def run(service: Service, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
        ready: Callable[[str, int], None] | None = None) -> None:
    """Serve ``service`` on ``host:port`` until interrupted (SIGINT/SIGTERM).

    Args:
        service: the :class:`Service`.
        host: the address to listen on (checked with :func:`check_bind` by the caller).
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
