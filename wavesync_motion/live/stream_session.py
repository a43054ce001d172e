"""One WebSocket stream of ``wavesync serve``: text fragments in, committed chunks out (docs/serve.md).

A :class:`StreamSession` reads the client's messages as they arrive, feeds them to its
:class:`~.streaming.StreamingPlanner` on the planning lane, and sends each committed
chunk as its JSON (:func:`~.wire.chunk_json`) and its audio; it closes the socket
with a WebSocket close code on a user error (1008, 1009 for a limit) or an internal
one (1011).
"""
from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
from typing import TYPE_CHECKING, Any

from .. import limits
from .._errors import InputError, LimitExceeded, WavesyncError
from .lane import STREAM_PRIORITY, PlanLane
from .wire import chunk_json

if TYPE_CHECKING:   # aiohttp is imported where used: ``wavesync --help`` should not pay for it
    from aiohttp import web

#: The service's logger: its messages keep the name of :mod:`~.service` whichever module logs them.
logger = logging.getLogger(__package__ + ".service")

__all__ = ["STREAM_INBOX_MESSAGES", "StreamSession"]

STREAM_INBOX_MESSAGES = 256
"""Messages a stream reads ahead of its planner (then the socket waits: backpressure)."""


class StreamSession:
    """One WebSocket stream: feeds a planner, sends each committed chunk (docs/serve.md).

    Args:
        lane: the service's planning lane (the planner is made and fed on it).
        robot, library: the service's :class:`~.model.Robot` and its
            :class:`~.store.GestureLibrary`.
        ws: the prepared WebSocket.
        mode, seed: the planner's mode and style seed.
    """

    def __init__(self, lane: PlanLane, robot, library, ws: web.WebSocketResponse, mode: str, seed: int):
        self.lane = lane
        self.robot = robot
        self.library = library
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

        lane = self.lane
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
                self.robot, self.library, mode=self.mode, seed=self.seed))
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
            await self.ws.send_str(chunk_json(chunk, {"type": "chunk", "audio_bytes": len(audio),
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
