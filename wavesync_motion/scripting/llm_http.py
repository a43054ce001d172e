"""The LLM client's transport: one JSON POST to an OpenAI-compatible server, within one deadline.

The server is not trusted. One deadline (:class:`Deadline`, ``LLMConfig.timeout_s``)
bounds a whole call: connecting, sending, every read of the status line, headers and
body (each socket read gets the time left, so a server that trickles bytes is cut
off too), the retries with their backoff, and the repair request. Network errors,
timeouts, dropped connections, HTTP 429 and 5xx are retried
(:data:`~.llm_config.DEFAULT_RETRIES` times) while time is left; other HTTP errors, a
reply that is not HTTP, a body that is not UTF-8, not JSON or larger than
:data:`MAX_RESPONSE_BYTES` fail at once. Every such failure is an
:class:`~.llm_config.LLMError` with a one-line message that names the URL (never the
key, never raw control characters); redirects are not followed, so the key is only
ever sent to the configured server. Only the standard library is used (``urllib``).
"""
from __future__ import annotations

import functools
import http.client
import io
import json
import logging
import socket
import time
import urllib.error
import urllib.request
from typing import Any

from .llm_config import MAX_DETAIL_CHARS, LLMConfig, llm_error, mask_key, one_line

__all__ = ["MAX_RESPONSE_BYTES", "BadRequest", "Deadline", "post"]

#: The LLM client's logger: its messages keep the name of :mod:`~.llm` whichever module logs them.
log = logging.getLogger(__package__ + ".llm")

#: Longest wait between attempts [s]; a ``Retry-After`` header is honoured up to it.
MAX_BACKOFF_S = 30.0
#: Largest response body read [bytes]; a script answer is a few kB.
MAX_RESPONSE_BYTES = 4 * 1024 * 1024
#: Size of one body read [bytes].
READ_CHUNK_BYTES = 64 * 1024


class BadRequest(Exception):
    """HTTP 400: the server refused the request (:func:`post` does not retry it)."""


class _Transient(Exception):
    """A failure worth another attempt (network, dropped connection, HTTP 429/5xx)."""

    def __init__(self, reason: str, retry_after_s: float | None = None):
        super().__init__(reason)
        self.retry_after_s = retry_after_s


class Deadline:
    """The moment (``time.monotonic``) by which a whole call must be done."""

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self.at = time.monotonic() + timeout_s

    def left(self) -> float:
        """Seconds left [s]; raises TimeoutError when there are none."""
        left = self.at - time.monotonic()
        if left <= 0:
            raise TimeoutError("deadline passed")
        return left

    def reason(self) -> str:
        """The failure message once the deadline passed."""
        return f"no answer within the {self.timeout_s:g} s timeout"


class _DeadlineReader(io.RawIOBase):
    """Reads a socket with its timeout set to the time left before every read."""

    def __init__(self, sock: socket.socket, deadline: Deadline):
        super().__init__()
        self._sock = sock
        self._raw = sock.makefile("rb", buffering=0)  # holds a reference, so the socket stays open while read
        self._deadline = deadline

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int | None:
        self._sock.settimeout(self._deadline.left())
        return self._raw.readinto(buffer)

    def close(self) -> None:
        if not self.closed:
            self._raw.close()
        super().close()


class _DeadlineSocket:
    """A connected socket (plain or TLS) whose sends and reads all end by the deadline.

    http.client sends with ``sendall`` and reads through ``makefile("rb")``; the rest is
    passed through.
    """

    def __init__(self, sock: socket.socket, deadline: Deadline):
        self._sock = sock
        self._deadline = deadline

    def sendall(self, data: Any, *args: Any) -> None:
        self._sock.settimeout(self._deadline.left())  # since Python 3.5 the timeout bounds the whole sendall
        self._sock.sendall(data, *args)

    def makefile(self, mode: str = "rb", *args: Any, **kwargs: Any) -> io.BufferedReader:
        return io.BufferedReader(_DeadlineReader(self._sock, self._deadline))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sock, name)


class _DeadlineHTTPConnection(http.client.HTTPConnection):
    def __init__(self, *args: Any, deadline: Deadline, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self._deadline = deadline

    def connect(self) -> None:
        super().connect()  # bounded by the timeout given to urlopen (the time left)
        self.sock = _DeadlineSocket(self.sock, self._deadline)


class _DeadlineHTTPSConnection(_DeadlineHTTPConnection, http.client.HTTPSConnection):
    pass  # HTTPSConnection.connect wraps the socket in TLS; the deadline wraps that


class _DeadlineHTTPHandler(urllib.request.HTTPHandler):
    def __init__(self, deadline: Deadline):
        super().__init__()
        self._deadline = deadline

    def http_open(self, req: urllib.request.Request) -> http.client.HTTPResponse:
        return self.do_open(functools.partial(_DeadlineHTTPConnection, deadline=self._deadline), req)


class _DeadlineHTTPSHandler(urllib.request.HTTPSHandler):
    def __init__(self, deadline: Deadline):
        super().__init__()
        self._deadline = deadline

    def https_open(self, req: urllib.request.Request) -> http.client.HTTPResponse:
        return self.do_open(functools.partial(_DeadlineHTTPSConnection, deadline=self._deadline), req)


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    """Redirects are errors: the key goes to the configured server only."""

    def redirect_request(self, *args: Any, **kwargs: Any) -> None:
        return None


def post(config: LLMConfig, payload: dict, deadline: Deadline, *, stream: bool = False) -> Any:
    """POST ``payload``, retrying transient failures while the deadline allows; the reply object
    (``stream``: the open response, its body unread; failures after it opened are not retried)."""
    data = json.dumps(payload).encode("utf-8")
    headers = {"Content-Type": "application/json", "Accept": "text/event-stream" if stream else "application/json"}
    if config.api_key:
        headers["Authorization"] = f"Bearer {config.api_key}"
    opener = urllib.request.build_opener(_DeadlineHTTPHandler(deadline), _DeadlineHTTPSHandler(deadline),
                                         _NoRedirect())
    url = config.endpoint
    last_error, retry_after_s, attempts = "no attempt", None, 0
    for attempt in range(config.retries + 1):
        if attempt:
            wait = config.backoff_s * 2 ** (attempt - 1)
            wait = min(MAX_BACKOFF_S, max(wait, retry_after_s or 0.0))
            if wait >= deadline.at - time.monotonic():
                last_error += f"; the next attempt would start after the {config.timeout_s:g} s timeout"
                break
            log.info("retrying %s in %.2f s (%s)", url, wait, last_error)
            time.sleep(wait)
        attempts += 1
        req = urllib.request.Request(url, data=data, headers=headers, method="POST")
        log.debug("POST %s model=%s", url, config.model)
        try:
            raw = _exchange(opener, req, deadline, config, stream=stream)
        except _Transient as exc:
            last_error, retry_after_s = str(exc), exc.retry_after_s
            continue
        except TimeoutError:
            last_error = deadline.reason()
            break
        return raw if stream else _decode(raw, config)
    raise llm_error(config, f"{url} failed after {attempts} attempt(s): {last_error}")


def _exchange(opener: urllib.request.OpenerDirector, req: urllib.request.Request, deadline: Deadline,
              config: LLMConfig, *, stream: bool = False) -> Any:
    """One request and its whole body (``stream``: the open response).

    Raises:
        _Transient: worth another attempt.
        TimeoutError: the deadline passed.
        BadRequest: HTTP 400.
        LLMError: anything else.
    """
    url = config.endpoint
    try:
        resp = opener.open(req, timeout=deadline.left())
        if stream:
            return resp
        with resp:
            return _read_body(resp, deadline, config)
    except urllib.error.HTTPError as exc:
        with exc:
            detail = _error_body(exc, deadline, config)
        if exc.code == 400:
            raise BadRequest(f"HTTP 400{detail}") from None
        if exc.code == 429 or exc.code >= 500:
            raise _Transient(f"HTTP {exc.code}{detail}", _retry_after_s(exc.headers)) from None
        if 300 <= exc.code < 400:
            detail = " (redirects are not followed; give the server's final URL)"
        raise llm_error(config, f"{url}: HTTP {exc.code}{detail}") from None
    except urllib.error.URLError as exc:  # connecting or sending failed
        if isinstance(exc.reason, TimeoutError):
            raise exc.reason from None
        raise _Transient(f"cannot connect: {one_line(str(exc.reason), MAX_DETAIL_CHARS)}") from None
    except TimeoutError:
        raise
    except http.client.IncompleteRead as exc:
        raise _Transient(f"the answer was cut short after {len(exc.partial)} byte(s)") from None
    except http.client.RemoteDisconnected:
        raise _Transient("the server closed the connection without answering") from None
    except http.client.BadStatusLine as exc:
        raise llm_error(config, f"{url} did not answer HTTP (status line "
                                f"{one_line(str(exc), MAX_DETAIL_CHARS)})") from None
    except http.client.HTTPException as exc:
        raise llm_error(config, f"{url} gave a broken HTTP answer ({type(exc).__name__}: "
                                f"{one_line(str(exc), MAX_DETAIL_CHARS)})") from None
    except OSError as exc:  # ConnectionError, TLS errors, ...
        raise _Transient(f"{type(exc).__name__}: {one_line(str(exc), MAX_DETAIL_CHARS)}") from None
    except ValueError as exc:  # http.client refuses the URL or a header; its text may quote the key
        raise llm_error(config, f"{url}: the request could not be sent ({type(exc).__name__})") from None


def _read_body(resp: http.client.HTTPResponse, deadline: Deadline, config: LLMConfig) -> bytes:
    """The body in chunks, each read bounded by the time left, at most MAX_RESPONSE_BYTES."""
    chunks: list[bytes] = []
    size = 0
    while True:
        deadline.left()
        chunk = resp.read(READ_CHUNK_BYTES)
        if not chunk:
            body = b"".join(chunks)
            if resp.length:  # read(amt) does not check Content-Length itself
                raise http.client.IncompleteRead(body, resp.length)
            return body
        size += len(chunk)
        if size > MAX_RESPONSE_BYTES:
            raise llm_error(config, f"{config.endpoint} answered more than {MAX_RESPONSE_BYTES} bytes")
        chunks.append(chunk)


def _error_body(exc: urllib.error.HTTPError, deadline: Deadline, config: LLMConfig) -> str:
    """': <start of the error body>' on one line and masked, or '' when it cannot be read in time."""
    try:
        deadline.left()
        raw = exc.read(MAX_DETAIL_CHARS * 2)
    except (OSError, http.client.HTTPException, ValueError):
        return ""
    text = one_line(mask_key(raw.decode("utf-8", "replace"), config), MAX_DETAIL_CHARS)
    return f": {text}" if text else ""


def _retry_after_s(headers: Any) -> float | None:
    value = headers.get("Retry-After") if headers is not None else None
    return float(value) if isinstance(value, str) and value.strip().isdigit() else None


def _decode(raw: bytes, config: LLMConfig) -> dict:
    url = config.endpoint
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise llm_error(config, f"{url} answered a body that is not UTF-8 (byte {raw[exc.start]:#04x} at offset "
                                f"{exc.start})") from None
    try:
        reply = json.loads(text)
    except json.JSONDecodeError as exc:
        raise llm_error(config, f"{url} did not answer JSON ({exc.msg} at line {exc.lineno}, column "
                                f"{exc.colno})") from None
    except (RecursionError, ValueError):
        raise llm_error(config, f"{url} answered JSON this program does not read (nested too deeply or a "
                                "number too long)") from None
    if not isinstance(reply, dict):
        raise llm_error(config, f"{url} answered JSON that is not an object ({type(reply).__name__})")
    return reply
