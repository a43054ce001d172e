"""Streamed LLM scripting: each segment yielded as soon as its line of the answer is complete.

The answer comes as server-sent events whose content is a line-delimited script, one
segment of the scene-file format per line (:func:`stream_script_from_llm`,
``docs/streaming.md``); each line is checked and grounded as it completes. The
request goes through :mod:`~.llm_http` (its deadline and retries) with
:mod:`~.llm`'s emotions.
"""
from __future__ import annotations

import http.client
import json
import logging
from collections.abc import Iterable, Iterator, Mapping

from .._errors import InputError
from .grounding import ground_segment
from .llm import EMOTIONS
from .llm_config import MAX_DETAIL_CHARS, LLMConfig, LLMError, llm_error, one_line
from .llm_http import MAX_RESPONSE_BYTES, Deadline, post
from .script import Segment, normalize_word, tokenize
from .scripter import script_from_text
from .vocabulary import DEFAULT_VOCABULARY

__all__ = ["stream_script_from_llm"]

#: The LLM client's logger: its messages keep the name of :mod:`~.llm` whichever module logs them.
log = logging.getLogger(__package__ + ".llm")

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
    :func:`~.llm.script_from_llm`'s answer (:func:`~.grounding.ground_segment`), and yielded.
    There is no repair request: a segment once yielded may already be spoken.

    ``config.timeout_s`` bounds the whole stream (each read gets the time left);
    failures before the first byte of the answer are retried as in
    :func:`~.llm.script_from_llm`, later ones are not.

    Args:
        text: what the robot will say.
        config: server, model, key, deadline, retries.
        vocabulary: label -> words; its labels are the allowed actions.
        fallback: on an :class:`~.llm_config.LLMError`, log a warning and yield the offline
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
        for seg in _stream_segments(text, config, labels, Deadline(config.timeout_s)):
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


def _stream_segments(text: str, config: LLMConfig, labels: list[str], deadline: Deadline) -> Iterator[Segment]:
    """The validated segments of one streamed answer, each as its line completes."""
    system = _STREAM_PROMPT.format(labels=json.dumps(labels), emotions=json.dumps(list(EMOTIONS)))
    payload = {"model": config.model, "temperature": 0, "stream": True,
               "messages": [{"role": "system", "content": system}, {"role": "user", "content": text}]}
    want = [normalize_word(t[0]) for t in tokenize(text)]
    url = config.endpoint
    resp = post(config, payload, deadline, stream=True)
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
                raise llm_error(config, f"{url}: {deadline.reason()} (stream cut off after {n_segments} "
                                        "segment(s))") from None
            except (OSError, http.client.HTTPException) as exc:
                raise llm_error(config, f"{url}: the stream broke after {n_segments} segment(s) "
                                        f"({type(exc).__name__})") from None
            if not raw:
                raise llm_error(config, f"{url}: the stream ended without [DONE] after {n_segments} complete "
                                        "segment(s)")
            size += len(raw)
            if size > MAX_RESPONSE_BYTES:
                raise llm_error(config, f"{url} answered more than {MAX_RESPONSE_BYTES} bytes")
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
                    raise llm_error(config, f"{url}: segment {n_segments}'s words {' '.join(got)!r} are not the "
                                            f"next words of the text {' '.join(want[n_words:n_words + len(got)])!r}")
                if seg.action is not None and seg.action not in labels:
                    raise llm_error(config, f"{url}: segment {n_segments} has the unknown gesture {seg.action!r}")
                n_words += len(got)
                n_segments += 1
                yield seg
    if n_words != len(want):
        raise llm_error(config, f"{url}: the stream ended after {n_words} of the text's {len(want)} words")


def _sse_delta(raw: bytes, config: LLMConfig) -> tuple[str, bool]:
    """``(content, done)`` of one server-sent-event line (other lines give ``("", False)``)."""
    try:
        line = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise llm_error(config, f"{config.endpoint} streamed a line that is not UTF-8") from None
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
        raise llm_error(config, f"{config.endpoint} streamed an event without choices[0].delta: "
                                f"{one_line(data, MAX_DETAIL_CHARS)!r}") from None
    if not isinstance(piece, str):
        raise llm_error(config, f"{config.endpoint} streamed a non-text delta content")
    return piece, False


def _stream_line(line: str, index: int, config: LLMConfig) -> Segment:
    """One line of the streamed script as a segment (LLMError when it is none)."""
    try:
        obj = json.loads(line)
    except (json.JSONDecodeError, RecursionError, ValueError) as exc:
        raise llm_error(config, f"{config.endpoint}: line {index} of the script is not JSON "
                                f"({type(exc).__name__})") from None
    try:
        return Segment.from_json(obj, "llm stream", f"segment {index}")
    except InputError as exc:
        raise llm_error(config, f"{config.endpoint}: {exc}") from None
    except (OverflowError, RecursionError, TypeError, AttributeError) as exc:
        raise llm_error(config, f"{config.endpoint}: segment {index} is unreadable ({type(exc).__name__})") from None
