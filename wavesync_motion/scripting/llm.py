"""LLM scripting through an OpenAI-compatible chat-completions server (Ollama, vLLM, llama.cpp).

``POST {base_url}/v1/chat/completions`` with a JSON schema for the script
(``response_format`` ``json_schema``; servers that reject it are asked again with
``json_object``). The answer is validated with :meth:`Script.from_json` plus two
checks (the script speaks exactly the given text; actions are known labels); an
invalid answer gets one repair request, then :class:`~.llm_config.LLMError` — or the
offline scripter when ``fallback=True``.

One deadline (``LLMConfig.timeout_s``, default :data:`~.llm_config.DEFAULT_TIMEOUT_S`)
bounds a whole :func:`script_from_llm` call, the retries and the repair request
included; an answer without ``choices[0].message.content`` fails at once. The
client's other parts have a module each: :mod:`~.llm_config` (the configuration,
from arguments or the environment, and the error), :mod:`~.llm_http` (the
transport: the deadline, the retries, a server that is not trusted) and
:mod:`~.llm_stream` (a script streamed segment by segment). Only the standard
library is used (``urllib``), so the ``[llm]`` extra is empty.
"""
from __future__ import annotations

import json
import logging
import re
from collections.abc import Iterable, Mapping

from .._errors import InputError
from .grounding import ground_script
from .llm_config import LLMConfig, LLMError, llm_error
from .llm_http import BadRequest, Deadline, post
from .script import Script, normalize_word, tokenize
from .scripter import script_from_text
from .vocabulary import DEFAULT_VOCABULARY

__all__ = ["EMOTIONS", "SCRIPT_SCHEMA", "script_from_llm"]

log = logging.getLogger(__name__)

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

#: The emotions an answer may give a segment (both prompts name them).
EMOTIONS = ("neutral", "friendly", "happy", "confident", "serious", "surprised", "thinking", "sad", "angry")


def script_from_llm(text: str, config: LLMConfig, vocabulary: Mapping[str, Iterable[str]] | None = None,
                    fallback: bool = False, types: Mapping[str, str] | None = None) -> Script:
    """Ask the LLM to script ``text``, within ``config.timeout_s`` in all.

    Args:
        text: what the robot will say.
        config: server, model, key, deadline, retries.
        vocabulary: label -> words; its labels are the allowed actions (default the
            offline scripter's :data:`~wavesync_motion.scripting.vocabulary.DEFAULT_VOCABULARY`).
        fallback: on any :class:`~.llm_config.LLMError`, log a warning and return the offline scripter's script.
        types: label -> gesture type (default the offline scripter's
            :data:`~wavesync_motion.scripting.vocabulary.DEFAULT_TYPES`).

    The answer gets the offline scripter's affiliate check
    (:func:`~wavesync_motion.scripting.grounding.ground_segment`): a depictive action whose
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
        script = _ask(text, config, labels, Deadline(config.timeout_s))
    except LLMError as exc:
        if not fallback:
            raise
        log.warning("LLM scripting failed (%s); using the offline scripter", exc)
        return script_from_text(text, vocabulary, types)
    return ground_script(script, vocabulary, types)


def _ask(text: str, config: LLMConfig, labels: list[str], deadline: Deadline) -> Script:
    system = _SYSTEM_PROMPT.format(labels=json.dumps(labels), emotions=json.dumps(list(EMOTIONS)))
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
        raise llm_error(config, f"the LLM gave no valid script after one repair request: {exc}") from None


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


def _complete(config: LLMConfig, messages: list[dict], deadline: Deadline) -> str:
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
        reply = post(config, payload, deadline)
    except BadRequest:
        log.info("server rejected json_schema output; retrying with json_object")
        payload["response_format"] = {"type": "json_object"}
        try:
            reply = post(config, payload, deadline)
        except BadRequest as exc:
            raise llm_error(config, f"{config.endpoint} rejected the request: {exc}") from None
    try:
        content = reply["choices"][0]["message"]["content"]
    except (KeyError, IndexError, TypeError):
        raise llm_error(config, f"{config.endpoint} answered without choices[0].message.content") from None
    if not isinstance(content, str):
        raise llm_error(config, f"{config.endpoint} answered a non-text message content")
    return content
