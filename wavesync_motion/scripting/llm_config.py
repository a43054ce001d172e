"""The LLM client's configuration and its one error type.

:class:`LLMConfig` says where and how to ask (server, model, key, deadline, retries);
it comes from arguments or the environment: ``WAVESYNC_LLM_URL`` (or
``OPENAI_BASE_URL``), ``WAVESYNC_LLM_MODEL``, ``WAVESYNC_LLM_API_KEY`` (or
``OPENAI_API_KEY``), ``WAVESYNC_LLM_TIMEOUT`` (seconds). The key is sent as a bearer
token and never logged or shown. Every failure of the client is an :class:`LLMError`
with a one-line message (:func:`llm_error`: printable characters only, the key
masked should a server echo it).
"""
from __future__ import annotations

import math
import os
import urllib.parse
from dataclasses import dataclass, field
from typing import Any

from .._errors import InputError, WavesyncError

__all__ = ["DEFAULT_TIMEOUT_S", "TIMEOUT_ENV", "LLMConfig", "LLMError", "llm_error", "mask_key", "one_line"]

#: Deadline of one :func:`~.llm.script_from_llm` call [s]: every attempt, backoff wait, the
#: repair request and every read together. Local models on CPU can take a while.
DEFAULT_TIMEOUT_S = 120.0
#: Environment variable that sets the deadline [s] for :meth:`LLMConfig.from_env`.
TIMEOUT_ENV = "WAVESYNC_LLM_TIMEOUT"
#: Retries after a network error, timeout, dropped connection, HTTP 429 or 5xx (not after other 4xx).
DEFAULT_RETRIES = 2
#: First backoff [s]; doubles after each retry. A ``Retry-After`` header is honoured up to
#: :data:`~.llm_http.MAX_BACKOFF_S`.
DEFAULT_BACKOFF_S = 1.0
#: Characters of a server's own text (an error body, a bad status line) quoted in an error message.
MAX_DETAIL_CHARS = 200
#: Longest error message [characters]; longer ones are cut.
MAX_MESSAGE_CHARS = 600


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
        timeout_s: deadline of a whole :func:`~.llm.script_from_llm` call [s], retries and the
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
        shown = one_line(self.base_url, MAX_DETAIL_CHARS)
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
        raise InputError(name, "", f"expected a positive number of seconds, got {one_line(raw, 60)!r}")
    return value


def one_line(text: str, limit: int) -> str:
    """``text`` on one line of printable characters, at most ``limit`` long."""
    flat = " ".join("".join(c if c.isprintable() else " " for c in text).split())
    return flat if len(flat) <= limit else flat[:limit - 1] + "…"


def llm_error(config: LLMConfig, message: str) -> LLMError:
    """An LLMError with ``message`` on one line, the key (should a server echo it) masked."""
    return LLMError(one_line(mask_key(message, config), MAX_MESSAGE_CHARS))


def mask_key(text: str, config: LLMConfig) -> str:
    """``text`` with ``config``'s API key replaced by ``***``."""
    return text.replace(config.api_key, "***") if config.api_key else text
