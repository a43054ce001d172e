"""LLM scripting through an OpenAI-compatible chat-completions server (Ollama, vLLM, llama.cpp).

``POST {base_url}/v1/chat/completions`` with a JSON schema for the script
(``response_format`` ``json_schema``; servers that reject it are asked again with
``json_object``). The answer is validated with :meth:`Script.from_json` plus two
checks (the script speaks exactly the given text; actions are known labels); an
invalid answer gets one repair request, then :class:`LLMError` — or the offline
scripter when ``fallback=True``.

Configuration comes from arguments or the environment: ``WAVESYNC_LLM_URL``
(or ``OPENAI_BASE_URL``), ``WAVESYNC_LLM_MODEL``, ``WAVESYNC_LLM_API_KEY`` (or
``OPENAI_API_KEY``). The key is sent as a bearer token and never logged or shown.
Only the standard library is used (``urllib``), so the ``[llm]`` extra is empty.
"""
from __future__ import annotations

import json
import logging
import os
import re
import time
import urllib.error
import urllib.request
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from ._errors import InputError, WavesyncError
from .script import Script, normalize_word, tokenize
from .scripter import DEFAULT_VOCABULARY, script_from_text

__all__ = ["LLMConfig", "LLMError", "SCRIPT_SCHEMA", "script_from_llm"]

log = logging.getLogger(__name__)

#: Per-request timeout [s]; local models on CPU can take a while.
DEFAULT_TIMEOUT_S = 60.0
#: Retries after a network error, timeout, HTTP 429 or 5xx (not after other 4xx).
DEFAULT_RETRIES = 2
#: First backoff [s]; doubles after each retry. A ``Retry-After`` header is honoured up to MAX_BACKOFF_S.
DEFAULT_BACKOFF_S = 1.0
MAX_BACKOFF_S = 30.0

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
    """Where and how to ask.

    Attributes:
        base_url: server root, e.g. ``http://localhost:11434`` (``/v1/chat/completions`` is appended
            unless the URL already ends with it, or with ``/v1``).
        model: model name as the server knows it.
        api_key: bearer token, or None (never printed: excluded from ``repr``).
        timeout_s: per-request timeout [s].
        retries: extra attempts after transient failures.
        backoff_s: first wait between attempts [s], doubling.
    """

    base_url: str
    model: str
    api_key: str | None = field(default=None, repr=False)
    timeout_s: float = DEFAULT_TIMEOUT_S
    retries: int = DEFAULT_RETRIES
    backoff_s: float = DEFAULT_BACKOFF_S

    @classmethod
    def from_env(cls, base_url: str | None = None, model: str | None = None, api_key: str | None = None,
                 **kwargs: Any) -> LLMConfig:
        """Arguments first, then ``WAVESYNC_LLM_URL``/``OPENAI_BASE_URL``, ``WAVESYNC_LLM_MODEL``,
        ``WAVESYNC_LLM_API_KEY``/``OPENAI_API_KEY``."""
        env = os.environ
        base_url = base_url or env.get("WAVESYNC_LLM_URL") or env.get("OPENAI_BASE_URL")
        model = model or env.get("WAVESYNC_LLM_MODEL")
        api_key = api_key or env.get("WAVESYNC_LLM_API_KEY") or env.get("OPENAI_API_KEY")
        if not base_url:
            raise InputError("llm", "url", "no server URL: pass --llm-url or set WAVESYNC_LLM_URL")
        if not model:
            raise InputError("llm", "model", "no model: pass --llm-model or set WAVESYNC_LLM_MODEL")
        return cls(base_url=base_url, model=model, api_key=api_key, **kwargs)

    @property
    def endpoint(self) -> str:
        """The chat-completions URL."""
        url = self.base_url.rstrip("/")
        if url.endswith("/chat/completions"):
            return url
        if url.endswith("/v1"):
            return url + "/chat/completions"
        return url + "/v1/chat/completions"


def script_from_llm(text: str, config: LLMConfig, vocabulary: Mapping[str, Iterable[str]] | None = None,
                    fallback: bool = False) -> Script:
    """Ask the LLM to script ``text``.

    Args:
        text: what the robot will say.
        config: server, model, key, timeouts.
        vocabulary: label -> words; its labels are the allowed actions (default the
            offline scripter's :data:`~wavesync_motion.scripter.DEFAULT_VOCABULARY`).
        fallback: on failure, log a warning and return the offline scripter's script.

    Raises:
        LLMError: unreachable server or no valid script after one repair (unless ``fallback``).
        InputError: ``text`` has no words.
    """
    if not isinstance(text, str) or not tokenize(text):
        raise InputError("text", "", f"no words in {str(text)[:60]!r}")
    vocabulary = DEFAULT_VOCABULARY if vocabulary is None else vocabulary
    labels = sorted(vocabulary)
    try:
        return _ask(text, config, labels)
    except LLMError as exc:
        if not fallback:
            raise
        log.warning("LLM scripting failed (%s); using the offline scripter", exc)
        return script_from_text(text, vocabulary)


def _ask(text: str, config: LLMConfig, labels: list[str]) -> Script:
    system = _SYSTEM_PROMPT.format(labels=json.dumps(labels), emotions=json.dumps(list(_EMOTIONS)))
    messages = [{"role": "system", "content": system}, {"role": "user", "content": text}]
    answer = _complete(config, messages)
    try:
        return _validate(answer, text, labels)
    except InputError as exc:
        log.info("LLM answer invalid (%s); asking for a repair", exc)
        messages += [{"role": "assistant", "content": answer},
                     {"role": "user", "content": f"That answer is invalid: {exc}. Reply with the corrected JSON "
                                                 "only, same schema, the same text."}]
    answer = _complete(config, messages)
    try:
        return _validate(answer, text, labels)
    except InputError as exc:
        raise LLMError(f"the LLM gave no valid script after one repair request: {exc}") from None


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
    script = Script.from_json(obj, source="llm answer")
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


def _complete(config: LLMConfig, messages: list[dict]) -> str:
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
        reply = _post(config, payload)
    except _BadRequest:
        log.info("server rejected json_schema output; retrying with json_object")
        payload["response_format"] = {"type": "json_object"}
        try:
            reply = _post(config, payload)
        except _BadRequest as exc:
            raise LLMError(f"{config.endpoint} rejected the request: {exc}") from None
    try:
        content = reply["choices"][0]["message"]["content"]
    except (KeyError, IndexError, TypeError):
        raise LLMError(f"{config.endpoint} answered without choices[0].message.content") from None
    if not isinstance(content, str):
        raise LLMError(f"{config.endpoint} answered a non-text message content")
    return content


class _BadRequest(Exception):
    pass


def _post(config: LLMConfig, payload: dict) -> dict:
    data = json.dumps(payload).encode("utf-8")
    headers = {"Content-Type": "application/json", "Accept": "application/json"}
    if config.api_key:
        headers["Authorization"] = f"Bearer {config.api_key}"
    last_error = "no attempt"
    for attempt in range(config.retries + 1):
        if attempt:
            wait = min(MAX_BACKOFF_S, config.backoff_s * 2 ** (attempt - 1))
            log.info("retrying %s in %.2f s (%s)", config.endpoint, wait, last_error)
            time.sleep(wait)
        req = urllib.request.Request(config.endpoint, data=data, headers=headers, method="POST")
        log.debug("POST %s model=%s", config.endpoint, config.model)
        try:
            with urllib.request.urlopen(req, timeout=config.timeout_s) as resp:
                raw = resp.read()
        except urllib.error.HTTPError as exc:
            detail = exc.read()[:300].decode("utf-8", "replace")
            if exc.code == 400:
                raise _BadRequest(f"HTTP 400: {detail}") from None
            if exc.code == 429 or exc.code >= 500:
                last_error = f"HTTP {exc.code}"
                retry_after = exc.headers.get("Retry-After") if exc.headers else None
                if retry_after and retry_after.isdigit() and attempt < config.retries:
                    time.sleep(min(MAX_BACKOFF_S, float(retry_after)))
                continue
            raise LLMError(f"{config.endpoint}: HTTP {exc.code}: {detail}") from None
        except (urllib.error.URLError, TimeoutError, ConnectionError, OSError) as exc:
            last_error = str(getattr(exc, "reason", exc))
            continue
        try:
            return json.loads(raw)
        except (json.JSONDecodeError, RecursionError, ValueError):
            raise LLMError(f"{config.endpoint} did not answer JSON") from None
    raise LLMError(f"{config.endpoint} failed after {config.retries + 1} attempt(s): {last_error}")
