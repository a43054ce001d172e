"""LLM scripting through an OpenAI-compatible chat-completions server (Ollama, vLLM, llama.cpp).

``POST {base_url}/v1/chat/completions`` with a JSON schema for the script
(``response_format`` ``json_schema``; servers that reject it are asked again with
``json_object``). The answer is validated with :meth:`Script.from_json` plus two
checks (the script speaks exactly the given text; actions are known labels); an
invalid answer gets one repair request, then :class:`LLMError` — or the offline
scripter when ``fallback=True``.

The server is not trusted. One deadline (``LLMConfig.timeout_s``, default
:data:`DEFAULT_TIMEOUT_S`) bounds a whole :func:`script_from_llm` call: connecting,
sending, every read of the status line, headers and body (each socket read gets the
time left, so a server that trickles bytes is cut off too), the retries with their
backoff, and the repair request. Network errors, timeouts, dropped connections,
HTTP 429 and 5xx are retried (:data:`DEFAULT_RETRIES` times) while time is left;
other HTTP errors, a reply that is not HTTP, a body that is not UTF-8, not JSON,
larger than :data:`MAX_RESPONSE_BYTES` or without ``choices[0].message.content``
fail at once. Every such failure is an :class:`LLMError` with a one-line message
that names the URL (never the key, never raw control characters); redirects are
not followed, so the key is only ever sent to the configured server.

Configuration comes from arguments or the environment: ``WAVESYNC_LLM_URL``
(or ``OPENAI_BASE_URL``), ``WAVESYNC_LLM_MODEL``, ``WAVESYNC_LLM_API_KEY`` (or
``OPENAI_API_KEY``), ``WAVESYNC_LLM_TIMEOUT`` (seconds). The key is sent as a bearer
token and never logged or shown. Only the standard library is used (``urllib``), so
the ``[llm]`` extra is empty.
"""
from __future__ import annotations

import functools
import http.client
import io
import json
import logging
import math
import os
import re
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from .._errors import InputError, WavesyncError
from .script import Script, Segment, normalize_word, tokenize
from .scripter import DEFAULT_VOCABULARY, ground_script, ground_segment, script_from_text

__all__ = ["LLMConfig", "LLMError", "SCRIPT_SCHEMA", "script_from_llm", "stream_script_from_llm"]

log = logging.getLogger(__name__)

#: Deadline of one :func:`script_from_llm` call [s]: every attempt, backoff wait, the
#: repair request and every read together. Local models on CPU can take a while.
DEFAULT_TIMEOUT_S = 120.0
#: Environment variable that sets the deadline [s] for :meth:`LLMConfig.from_env`.
TIMEOUT_ENV = "WAVESYNC_LLM_TIMEOUT"
#: Retries after a network error, timeout, dropped connection, HTTP 429 or 5xx (not after other 4xx).
DEFAULT_RETRIES = 2
#: First backoff [s]; doubles after each retry. A ``Retry-After`` header is honoured up to MAX_BACKOFF_S.
DEFAULT_BACKOFF_S = 1.0
MAX_BACKOFF_S = 30.0
#: Largest response body read [bytes]; a script answer is a few kB.
MAX_RESPONSE_BYTES = 4 * 1024 * 1024
#: Size of one body read [bytes].
READ_CHUNK_BYTES = 64 * 1024
#: Characters of a server's own text (an error body, a bad status line) quoted in an error message.
MAX_DETAIL_CHARS = 200
#: Longest error message [characters]; longer ones are cut.
MAX_MESSAGE_CHARS = 600

#: JSON schema of the answer (the scene-file format).
SCRIPT_SCHEMA: dict = {
    "type": "object",
    "properties": {
        "sequence": {
            "type": "array", "minItems": 1,
            "items": {
                "type": "object",
                "properties": {
                    "text": {"type": "string"},
                    "emphasized_word": {"type": ["string", "null"]},
                    "word_importance": {"type": "object", "additionalProperties": {"type": "number",
                                                                                   "minimum": 0, "maximum": 1}},
                    "body_language": {"type": "object", "properties": {"action": {"type": ["string", "null"]}},
                                      "required": ["action"]},
                    "emotion": {"type": "string"},
                },
                "required": ["text", "emphasized_word", "word_importance", "body_language", "emotion"],
            },
        }
    },
    "required": ["sequence"],
}

_SYSTEM_PROMPT = """You write gesture scripts for a humanoid robot that speaks.
Split the user's text into short prosodic segments (a clause or phrase each, in order, together
exactly the user's text, words unchanged). For each segment give:
- "text": the segment's words with their punctuation;
- "word_importance": every word of the segment (lower case) -> importance in [0, 1];
- "emphasized_word": the word or short phrase that carries the emphasis, or null;
- "body_language": {{"action": one of {labels} or null for no gesture}};
- "emotion": one of {emotions}.
Answer with JSON only: {{"sequence": [ ... ]}}."""

_EMOTIONS = ("neutral", "friendly", "happy", "confident", "serious", "surprised", "thinking", "sad", "angry")


class LLMError(WavesyncError):
    """The LLM server could not be reached or gave no valid script."""


@dataclass(frozen=True)
class LLMConfig:
    """Where and how to ask; validated on construction (:class:`InputError` otherwise).

    Attributes:
        base_url: server root, ``http://`` or ``https://``, e.g. ``http://localhost:11434``
            (``/v1/chat/completions`` is appended unless the URL already ends with it, or with ``/v1``).
        model: model name as the server knows it.
        api_key: bearer token, or None (never printed: excluded from ``repr``).
        timeout_s: deadline of a whole :func:`script_from_llm` call [s], retries and the
            repair request included; a positive finite number.
        retries: extra attempts after transient failures (>= 0).
        backoff_s: first wait between attempts [s], doubling (>= 0).
    """

    base_url: str
    model: str
    api_key: str | None = field(default=None, repr=False)
    timeout_s: float = DEFAULT_TIMEOUT_S
    retries: int = DEFAULT_RETRIES
    backoff_s: float = DEFAULT_BACKOFF_S

    def __post_init__(self) -> None:
        if not isinstance(self.base_url, str):
            raise InputError("llm", "url", f"expected a string, got {type(self.base_url).__name__}")
        shown = _one_line(self.base_url, MAX_DETAIL_CHARS)
        try:
            parts = urllib.parse.urlsplit(self.base_url)
            if parts.username is not None or parts.password is not None:  # checked first: never echoed
                raise InputError("llm", "url", "credentials in the URL are not supported; set WAVESYNC_LLM_API_KEY")
            parts.port  # noqa: B018 - raises ValueError on a bad port
        except ValueError as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError("llm", "url", f"not a URL: {shown!r}") from None
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise InputError("llm", "url", f"expected an http:// or https:// URL with a host, got {shown!r}")
        if not isinstance(self.model, str) or not self.model.strip():
            raise InputError("llm", "model", f"expected a model name, got {self.model!r}")
        if self.api_key is not None and (not isinstance(self.api_key, str) or not self.api_key.isascii()
                                         or not self.api_key.isprintable() or " " in self.api_key):
            raise InputError("llm", "api_key", "expected printable ASCII without spaces (the key is not shown)")
        _check_seconds(self.timeout_s, "timeout_s", positive=True)
        _check_seconds(self.backoff_s, "backoff_s", positive=False)
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) or self.retries < 0:
            raise InputError("llm", "retries", f"expected an integer >= 0, got {self.retries!r}")

    @classmethod
    def from_env(cls, base_url: str | None = None, model: str | None = None, api_key: str | None = None,
                 timeout_s: float | None = None, **kwargs: Any) -> LLMConfig:
        """Arguments first, then ``WAVESYNC_LLM_URL``/``OPENAI_BASE_URL``, ``WAVESYNC_LLM_MODEL``,
        ``WAVESYNC_LLM_API_KEY``/``OPENAI_API_KEY``, ``WAVESYNC_LLM_TIMEOUT`` [s] (default
        :data:`DEFAULT_TIMEOUT_S`).

        Raises:
            InputError: no URL or model, or ``WAVESYNC_LLM_TIMEOUT`` is not a positive number.
        """
        env = os.environ
        base_url = base_url or env.get("WAVESYNC_LLM_URL") or env.get("OPENAI_BASE_URL")
        model = model or env.get("WAVESYNC_LLM_MODEL")
        api_key = api_key or env.get("WAVESYNC_LLM_API_KEY") or env.get("OPENAI_API_KEY")
        if not base_url:
            raise InputError("llm", "url", "no server URL: pass --llm-url or set WAVESYNC_LLM_URL")
        if not model:
            raise InputError("llm", "model", "no model: pass --llm-model or set WAVESYNC_LLM_MODEL")
        if timeout_s is None:
            timeout_s = _env_seconds(TIMEOUT_ENV, DEFAULT_TIMEOUT_S)
        return cls(base_url=base_url, model=model, api_key=api_key, timeout_s=timeout_s, **kwargs)

    @property
    def endpoint(self) -> str:
        """The chat-completions URL."""
        url = self.base_url.rstrip("/")
        if url.endswith("/chat/completions"):
            return url
        if url.endswith("/v1"):
            return url + "/chat/completions"
        return url + "/v1/chat/completions"


def _check_seconds(value: object, name: str, positive: bool) -> None:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        if value > 0 or (value == 0 and not positive):
            return
    what = "a positive" if positive else "a non-negative"
    raise InputError("llm", name, f"expected {what} finite number of seconds, got {value!r}")


def _env_seconds(name: str, default: float) -> float:
    raw = os.environ.get(name)
    if raw is None or not raw.strip():
        return default
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise InputError(name, "", f"expected a positive number of seconds, got {_one_line(raw, 60)!r}")
    return value


def script_from_llm(text: str, config: LLMConfig, vocabulary: Mapping[str, Iterable[str]] | None = None,
                    fallback: bool = False, types: Mapping[str, str] | None = None) -> Script:
    """Ask the LLM to script ``text``, within ``config.timeout_s`` in all.

    Args:
        text: what the robot will say.
        config: server, model, key, deadline, retries.
        vocabulary: label -> words; its labels are the allowed actions (default the
            offline scripter's :data:`~wavesync_motion.scripting.scripter.DEFAULT_VOCABULARY`).
        fallback: on any :class:`LLMError`, log a warning and return the offline scripter's script.
        types: label -> gesture type (default the offline scripter's
            :data:`~wavesync_motion.scripting.scripter.DEFAULT_TYPES`).

    The answer gets the offline scripter's affiliate check
    (:func:`~wavesync_motion.scripting.scripter.ground_segment`): a depictive action whose
    emphasized word does not retrieve it has its stroke moved onto the segment's word
    that does (``prosodic_emphasis`` keeps the LLM's word), or is kept, with no
    affiliate, when no word of the segment retrieves it.

    Raises:
        LLMError: unreachable or misbehaving server, the deadline passed, or no valid
            script after one repair (unless ``fallback``).
        InputError: ``text`` has no words.
    """
    if not isinstance(text, str) or not tokenize(text):
        raise InputError("text", "", f"no words in {str(text)[:60]!r}")
    vocabulary = DEFAULT_VOCABULARY if vocabulary is None else vocabulary
    labels = sorted(vocabulary)
    try:
        script = _ask(text, config, labels, _Deadline(config.timeout_s))
    except LLMError as exc:
        if not fallback:
            raise
        log.warning("LLM scripting failed (%s); using the offline scripter", exc)
        return script_from_text(text, vocabulary, types)
    return ground_script(script, vocabulary, types)


_STREAM_PROMPT = """You write gesture scripts for a humanoid robot that speaks while you write.
Split the user's text into short prosodic segments (a clause or phrase each, in order, together
exactly the user's text, words unchanged). Write ONE JSON object per line, one line per segment,
in speaking order, and nothing else (no list around them, no code fence). Each object has:
- "text": the segment's words with their punctuation;
- "word_importance": every word of the segment (lower case) -> importance in [0, 1];
- "emphasized_word": the word or short phrase that carries the emphasis, or null;
- "body_language": {{"action": one of {labels} or null for no gesture}};
- "emotion": one of {emotions}."""


def stream_script_from_llm(text: str, config: LLMConfig, vocabulary: Mapping[str, Iterable[str]] | None = None,
                           fallback: bool = False, types: Mapping[str, str] | None = None) -> Iterator[Segment]:
    """Ask the LLM to script ``text`` and yield each segment as soon as its line is complete.

    The request has ``"stream": true``; the server answers with server-sent events
    (``data: {...choices[0].delta.content...}`` lines, ``data: [DONE]`` at the end).
    The content is a line-delimited script: one segment object of the scene-file
    format per line (``docs/streaming.md`` says why lines and not one JSON document).
    Each line is validated when its newline arrives (a segment of the scene-file
    format, a known action, its words the next words of ``text``), grounded like
    :func:`script_from_llm`'s answer (:func:`~.scripter.ground_segment`), and yielded.
    There is no repair request: a segment once yielded may already be spoken.

    ``config.timeout_s`` bounds the whole stream (each read gets the time left);
    failures before the first byte of the answer are retried as in
    :func:`script_from_llm`, later ones are not.

    Args:
        text: what the robot will say.
        config: server, model, key, deadline, retries.
        vocabulary: label -> words; its labels are the allowed actions.
        fallback: on an :class:`LLMError`, log a warning and yield the offline
            scripter's segments of the words not yet yielded instead of raising.
        types: label -> gesture type.

    Yields:
        :class:`~.script.Segment` objects whose words, in order, are the words of ``text``.

    Raises:
        LLMError: unreachable server, the deadline passed, a stream that ends without
            ``[DONE]`` (a dropped connection) or with words missing, a line that is no
            valid segment (unless ``fallback``). The segments yielded before the
            error stay valid: they are complete and checked, and speak a prefix of
            ``text``; the incomplete line is discarded.
        InputError: ``text`` has no words.
    """
    if not isinstance(text, str) or not tokenize(text):
        raise InputError("text", "", f"no words in {str(text)[:60]!r}")
    vocabulary = DEFAULT_VOCABULARY if vocabulary is None else vocabulary
    labels = sorted(vocabulary)
    tokens = tokenize(text)
    done = 0                    # words of ``text`` yielded so far
    try:
        for seg in _stream_segments(text, config, labels, _Deadline(config.timeout_s)):
            seg = ground_segment(seg, vocabulary, types)
            done += len(seg.words)
            yield seg
    except LLMError as exc:
        if not fallback:
            raise
        log.warning("LLM scripting failed after %d of %d words (%s); the offline scripter scripts the rest",
                    done, len(tokens), exc)
        if done < len(tokens):
            yield from script_from_text(text[tokens[done][1]:], vocabulary, types).segments


def _stream_segments(text: str, config: LLMConfig, labels: list[str], deadline: _Deadline) -> Iterator[Segment]:
    """The validated segments of one streamed answer, each as its line completes."""
    system = _STREAM_PROMPT.format(labels=json.dumps(labels), emotions=json.dumps(list(_EMOTIONS)))
    payload = {"model": config.model, "temperature": 0, "stream": True,
               "messages": [{"role": "system", "content": system}, {"role": "user", "content": text}]}
    want = [normalize_word(t[0]) for t in tokenize(text)]
    url = config.endpoint
    resp = _post(config, payload, deadline, stream=True)
    content = ""                # streamed content not yet part of a complete line
    n_words = n_segments = 0
    size = 0
    finished = False
    with resp:
        while not finished:
            try:
                deadline.left()
                raw = resp.readline(MAX_RESPONSE_BYTES + 1)
            except TimeoutError:
                raise _error(config, f"{url}: {deadline.reason()} (stream cut off after {n_segments} "
                                     "segment(s))") from None
            except (OSError, http.client.HTTPException) as exc:
                raise _error(config, f"{url}: the stream broke after {n_segments} segment(s) "
                                     f"({type(exc).__name__})") from None
            if not raw:
                raise _error(config, f"{url}: the stream ended without [DONE] after {n_segments} complete "
                                     "segment(s)")
            size += len(raw)
            if size > MAX_RESPONSE_BYTES:
                raise _error(config, f"{url} answered more than {MAX_RESPONSE_BYTES} bytes")
            delta, finished = _sse_delta(raw, config)
            content += delta
            if finished:
                content += "\n"        # the last line needs no newline of its own
            *lines, content = content.split("\n")
            for line in lines:
                if not line.strip() or line.strip().startswith("```"):
                    continue
                seg = _stream_line(line, n_segments, config)
                got = [normalize_word(w) for w in seg.words]
                if got != want[n_words:n_words + len(got)]:
                    raise _error(config, f"{url}: segment {n_segments}'s words {' '.join(got)!r} are not the "
                                         f"next words of the text {' '.join(want[n_words:n_words + len(got)])!r}")
                if seg.action is not None and seg.action not in labels:
                    raise _error(config, f"{url}: segment {n_segments} has the unknown gesture {seg.action!r}")
                n_words += len(got)
                n_segments += 1
                yield seg
    if n_words != len(want):
        raise _error(config, f"{url}: the stream ended after {n_words} of the text's {len(want)} words")


def _sse_delta(raw: bytes, config: LLMConfig) -> tuple[str, bool]:
    """``(content, done)`` of one server-sent-event line (other lines give ``("", False)``)."""
    try:
        line = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise _error(config, f"{config.endpoint} streamed a line that is not UTF-8") from None
    if not line.startswith("data:"):
        return "", False        # comments (": ping"), "event:", "id:", blank separators
    data = line[len("data:"):].strip()
    if data == "[DONE]":
        return "", True
    try:
        event = json.loads(data)
        choice = event["choices"][0]
        piece = (choice.get("delta") or {}).get("content") or ""
    except (json.JSONDecodeError, RecursionError, ValueError, KeyError, IndexError, TypeError, AttributeError):
        raise _error(config, f"{config.endpoint} streamed an event without choices[0].delta: "
                             f"{_one_line(data, MAX_DETAIL_CHARS)!r}") from None
    if not isinstance(piece, str):
        raise _error(config, f"{config.endpoint} streamed a non-text delta content")
    return piece, False


def _stream_line(line: str, index: int, config: LLMConfig) -> Segment:
    """One line of the streamed script as a segment (LLMError when it is none)."""
    try:
        obj = json.loads(line)
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:
        raise _error(config, f"{config.endpoint}: line {index} of the script is not JSON "
                             f"({type(exc).__name__})") from None
    try:
        return Segment.from_json(obj, "llm stream", f"segment {index}")
    except InputError as exc:
        raise _error(config, f"{config.endpoint}: {exc}") from None
    except (OverflowError, RecursionError, TypeError, AttributeError) as exc:
        raise _error(config, f"{config.endpoint}: segment {index} is unreadable ({type(exc).__name__})") from None


def _ask(text: str, config: LLMConfig, labels: list[str], deadline: _Deadline) -> Script:
    system = _SYSTEM_PROMPT.format(labels=json.dumps(labels), emotions=json.dumps(list(_EMOTIONS)))
    messages = [{"role": "system", "content": system}, {"role": "user", "content": text}]
    answer = _complete(config, messages, deadline)
    try:
        return _validate(answer, text, labels)
    except InputError as exc:
        log.info("LLM answer invalid (%s); asking for a repair", exc)
        messages += [{"role": "assistant", "content": answer},
                     {"role": "user", "content": f"That answer is invalid: {exc}. Reply with the corrected JSON "
                                                 "only, same schema, the same text."}]
    answer = _complete(config, messages, deadline)
    try:
        return _validate(answer, text, labels)
    except InputError as exc:
        raise _error(config, f"the LLM gave no valid script after one repair request: {exc}") from None


def _validate(answer: str, text: str, labels: list[str]) -> Script:
    body = answer.strip()
    fence = re.match(r"^```(?:json)?\s*(.*?)\s*```$", body, re.S)
    if fence:
        body = fence.group(1)
    try:
        obj = json.loads(body)
    except json.JSONDecodeError as exc:
        raise InputError("llm answer", "", f"not JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") from None
    except (RecursionError, ValueError) as exc:  # nested too deeply; an integer literal too long
        reason = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
        raise InputError("llm answer", "", f"not JSON ({reason})") from None
    if not isinstance(obj, dict):  # Script.from_json would take a string for a file name
        raise InputError("llm answer", "", f"expected an object with a 'sequence', got {type(obj).__name__}")
    try:
        script = Script.from_json(obj, source="llm answer")
    except (OverflowError, RecursionError) as exc:
        raise InputError("llm answer", "", f"unreadable script ({type(exc).__name__})") from None
    want = [normalize_word(t[0]) for t in tokenize(text)]
    got = [normalize_word(w) for w in script.words]
    if got != want:
        raise InputError("llm answer", "sequence", f"the segments' words {' '.join(got)!r} are not the text "
                                                   f"{' '.join(want)!r}")
    for i, seg in enumerate(script.segments):
        if seg.action is not None and seg.action not in labels:
            raise InputError("llm answer", f"sequence[{i}].body_language.action",
                             f"unknown gesture {seg.action!r}; use one of {labels} or null")
    return script


def _complete(config: LLMConfig, messages: list[dict], deadline: _Deadline) -> str:
    """One chat completion (with retries); returns the message content."""
    payload = {
        "model": config.model,
        "messages": messages,
        "temperature": 0,
        "stream": False,
        "response_format": {"type": "json_schema",
                            "json_schema": {"name": "wavesync_script", "schema": SCRIPT_SCHEMA}},
    }
    try:
        reply = _post(config, payload, deadline)
    except _BadRequest:
        log.info("server rejected json_schema output; retrying with json_object")
        payload["response_format"] = {"type": "json_object"}
        try:
            reply = _post(config, payload, deadline)
        except _BadRequest as exc:
            raise _error(config, f"{config.endpoint} rejected the request: {exc}") from None
    try:
        content = reply["choices"][0]["message"]["content"]
    except (KeyError, IndexError, TypeError):
        raise _error(config, f"{config.endpoint} answered without choices[0].message.content") from None
    if not isinstance(content, str):
        raise _error(config, f"{config.endpoint} answered a non-text message content")
    return content


# --- transport --------------------------------------------------------------------------------------------


class _BadRequest(Exception):
    pass


class _Transient(Exception):
    """A failure worth another attempt (network, dropped connection, HTTP 429/5xx)."""

    def __init__(self, reason: str, retry_after_s: float | None = None):
        super().__init__(reason)
        self.retry_after_s = retry_after_s


class _Deadline:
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
        return f"no answer within the {self.timeout_s:g} s timeout"


class _DeadlineReader(io.RawIOBase):
    """Reads a socket with its timeout set to the time left before every read."""

    def __init__(self, sock: socket.socket, deadline: _Deadline):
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

    def __init__(self, sock: socket.socket, deadline: _Deadline):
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
    def __init__(self, *args: Any, deadline: _Deadline, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self._deadline = deadline

    def connect(self) -> None:
        super().connect()  # bounded by the timeout given to urlopen (the time left)
        self.sock = _DeadlineSocket(self.sock, self._deadline)


class _DeadlineHTTPSConnection(_DeadlineHTTPConnection, http.client.HTTPSConnection):
    pass  # HTTPSConnection.connect wraps the socket in TLS; the deadline wraps that


class _DeadlineHTTPHandler(urllib.request.HTTPHandler):
    def __init__(self, deadline: _Deadline):
        super().__init__()
        self._deadline = deadline

    def http_open(self, req: urllib.request.Request) -> http.client.HTTPResponse:
        return self.do_open(functools.partial(_DeadlineHTTPConnection, deadline=self._deadline), req)


class _DeadlineHTTPSHandler(urllib.request.HTTPSHandler):
    def __init__(self, deadline: _Deadline):
        super().__init__()
        self._deadline = deadline

    def https_open(self, req: urllib.request.Request) -> http.client.HTTPResponse:
        return self.do_open(functools.partial(_DeadlineHTTPSConnection, deadline=self._deadline), req)


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    """Redirects are errors: the key goes to the configured server only."""

    def redirect_request(self, *args: Any, **kwargs: Any) -> None:
        return None


def _post(config: LLMConfig, payload: dict, deadline: _Deadline, *, stream: bool = False) -> Any:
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
    raise _error(config, f"{url} failed after {attempts} attempt(s): {last_error}")


def _exchange(opener: urllib.request.OpenerDirector, req: urllib.request.Request, deadline: _Deadline,
              config: LLMConfig, *, stream: bool = False) -> Any:
    """One request and its whole body (``stream``: the open response).

    Raises:
        _Transient: worth another attempt.
        TimeoutError: the deadline passed.
        _BadRequest: HTTP 400.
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
            raise _BadRequest(f"HTTP 400{detail}") from None
        if exc.code == 429 or exc.code >= 500:
            raise _Transient(f"HTTP {exc.code}{detail}", _retry_after_s(exc.headers)) from None
        if 300 <= exc.code < 400:
            detail = " (redirects are not followed; give the server's final URL)"
        raise _error(config, f"{url}: HTTP {exc.code}{detail}") from None
    except urllib.error.URLError as exc:  # connecting or sending failed
        if isinstance(exc.reason, TimeoutError):
            raise exc.reason from None
        raise _Transient(f"cannot connect: {_one_line(str(exc.reason), MAX_DETAIL_CHARS)}") from None
    except TimeoutError:
        raise
    except http.client.IncompleteRead as exc:
        raise _Transient(f"the answer was cut short after {len(exc.partial)} byte(s)") from None
    except http.client.RemoteDisconnected:
        raise _Transient("the server closed the connection without answering") from None
    except http.client.BadStatusLine as exc:
        raise _error(config, f"{url} did not answer HTTP (status line "
                             f"{_one_line(str(exc), MAX_DETAIL_CHARS)})") from None
    except http.client.HTTPException as exc:
        raise _error(config, f"{url} gave a broken HTTP answer ({type(exc).__name__}: "
                             f"{_one_line(str(exc), MAX_DETAIL_CHARS)})") from None
    except OSError as exc:  # ConnectionError, TLS errors, ...
        raise _Transient(f"{type(exc).__name__}: {_one_line(str(exc), MAX_DETAIL_CHARS)}") from None
    except ValueError as exc:  # http.client refuses the URL or a header; its text may quote the key
        raise _error(config, f"{url}: the request could not be sent ({type(exc).__name__})") from None


def _read_body(resp: http.client.HTTPResponse, deadline: _Deadline, config: LLMConfig) -> bytes:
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
            raise _error(config, f"{config.endpoint} answered more than {MAX_RESPONSE_BYTES} bytes")
        chunks.append(chunk)


def _error_body(exc: urllib.error.HTTPError, deadline: _Deadline, config: LLMConfig) -> str:
    """': <start of the error body>' on one line and masked, or '' when it cannot be read in time."""
    try:
        deadline.left()
        raw = exc.read(MAX_DETAIL_CHARS * 2)
    except (OSError, http.client.HTTPException, ValueError):
        return ""
    text = _one_line(_mask(raw.decode("utf-8", "replace"), config), MAX_DETAIL_CHARS)
    return f": {text}" if text else ""


def _retry_after_s(headers: Any) -> float | None:
    value = headers.get("Retry-After") if headers is not None else None
    return float(value) if isinstance(value, str) and value.strip().isdigit() else None


def _decode(raw: bytes, config: LLMConfig) -> dict:
    url = config.endpoint
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _error(config, f"{url} answered a body that is not UTF-8 (byte {raw[exc.start]:#04x} at offset "
                             f"{exc.start})") from None
    try:
        reply = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _error(config, f"{url} did not answer JSON ({exc.msg} at line {exc.lineno}, column "
                             f"{exc.colno})") from None
    except (RecursionError, ValueError):
        raise _error(config, f"{url} answered JSON this program does not read (nested too deeply or a "
                             "number too long)") from None
    if not isinstance(reply, dict):
        raise _error(config, f"{url} answered JSON that is not an object ({type(reply).__name__})")
    return reply


def _one_line(text: str, limit: int) -> str:
    """``text`` on one line of printable characters, at most ``limit`` long."""
    flat = " ".join("".join(c if c.isprintable() else " " for c in text).split())
    return flat if len(flat) <= limit else flat[:limit - 1] + "…"


def _error(config: LLMConfig, message: str) -> LLMError:
    """An LLMError with ``message`` on one line, the key (should a server echo it) masked."""
    return LLMError(_one_line(_mask(message, config), MAX_MESSAGE_CHARS))


def _mask(text: str, config: LLMConfig) -> str:
    return text.replace(config.api_key, "***") if config.api_key else text
