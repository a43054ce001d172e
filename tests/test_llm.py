"""LLM client against a local server that speaks the OpenAI chat-completions protocol."""
from __future__ import annotations

import json
import logging
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from wavesync_motion.llm import LLMConfig, LLMError, script_from_llm

TEXT = "Hello everyone, welcome to our lab."
GOOD = {"sequence": [
    {"text": "Hello everyone,", "emphasized_word": "Hello", "word_importance": {"hello": 1.0, "everyone": 0.4},
     "body_language": {"action": "hello"}, "emotion": "friendly"},
    {"text": "welcome to our lab.", "emphasized_word": "welcome",
     "word_importance": {"welcome": 1.0, "to": 0.1, "our": 0.6, "lab": 0.7},
     "body_language": {"action": "welcome"}, "emotion": "happy"}]}
BAD_WEIGHT = json.loads(json.dumps(GOOD))
BAD_WEIGHT["sequence"][0]["word_importance"]["hello"] = 3.0
SECRET = "sk-test-very-secret"


class FakeServer:
    """Replies with the queued (status, body) in order; records every request."""

    def __init__(self, replies, delay_s=0.0):
        self.replies = list(replies)
        self.requests = []
        self.delay_s = delay_s
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append({"path": self.path, "headers": dict(self.headers), "body": body})
                if outer.delay_s:
                    time.sleep(outer.delay_s)
                status, reply = outer.replies.pop(0) if outer.replies else (500, {"error": "no more replies"})
                data = json.dumps(reply).encode() if not isinstance(reply, bytes) else reply
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.01},
                                       daemon=True)
        self.thread.start()
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


def chat(content):
    return 200, {"id": "x", "object": "chat.completion",
                 "choices": [{"index": 0, "message": {"role": "assistant", "content": content},
                              "finish_reason": "stop"}]}


@pytest.fixture
def serve():
    servers = []

    def start(replies, delay_s=0.0):
        s = FakeServer(replies, delay_s)
        servers.append(s)
        return s

    yield start
    for s in servers:
        s.close()


def cfg(url, **kw):
    kw.setdefault("backoff_s", 0.01)
    kw.setdefault("timeout_s", 5.0)
    return LLMConfig(base_url=url, model="llama3", api_key=SECRET, **kw)


def test_valid_answer(serve, caplog):
    srv = serve([chat(json.dumps(GOOD))])
    with caplog.at_level(logging.DEBUG):
        script = script_from_llm(TEXT, cfg(srv.url))
    assert script.segments[1].action == "welcome" and script.segments[0].emphasis == (0, 0)
    req = srv.requests[0]
    assert req["path"] == "/v1/chat/completions"
    assert req["headers"]["Authorization"] == f"Bearer {SECRET}"
    assert req["body"]["model"] == "llama3" and req["body"]["response_format"]["type"] == "json_schema"
    assert SECRET not in caplog.text and SECRET not in repr(cfg(srv.url))


def test_code_fenced_answer_is_accepted(serve):
    srv = serve([chat("```json\n" + json.dumps(GOOD) + "\n```")])
    assert len(script_from_llm(TEXT, cfg(srv.url)).segments) == 2


def test_invalid_answer_gets_one_repair(serve):
    srv = serve([chat(json.dumps(BAD_WEIGHT)), chat(json.dumps(GOOD))])
    script = script_from_llm(TEXT, cfg(srv.url))
    assert script.segments[0].weights[0] == 1.0
    repair = srv.requests[1]["body"]["messages"]
    assert repair[-1]["role"] == "user" and "outside [0, 1]" in repair[-1]["content"]


@pytest.mark.parametrize("first, second, match", [
    ("not json at all", "{\"sequence\": [", "not JSON"),
    (json.dumps(BAD_WEIGHT), json.dumps(BAD_WEIGHT), "outside"),
])
def test_still_invalid_after_repair_is_an_error(serve, first, second, match):
    srv = serve([chat(first), chat(second)])
    with pytest.raises(LLMError, match=match):
        script_from_llm(TEXT, cfg(srv.url))
    assert len(srv.requests) == 2


def test_wrong_text_and_unknown_label_are_invalid(serve):
    other = json.loads(json.dumps(GOOD))
    other["sequence"][1]["text"] = "welcome to my lab."
    other["sequence"][1]["word_importance"] = {"welcome": 1.0}
    unknown = json.loads(json.dumps(GOOD))
    unknown["sequence"][0]["body_language"]["action"] = "moonwalk"
    srv = serve([chat(json.dumps(other)), chat(json.dumps(unknown))])
    with pytest.raises(LLMError, match="unknown gesture 'moonwalk'"):
        script_from_llm(TEXT, cfg(srv.url))
    assert "are not the text" in srv.requests[1]["body"]["messages"][-1]["content"]


def test_fallback_to_offline_scripter(serve, caplog):
    srv = serve([chat("nonsense"), chat("nonsense")])
    with caplog.at_level(logging.WARNING):
        script = script_from_llm(TEXT, cfg(srv.url), fallback=True)
    assert "offline scripter" in caplog.text
    assert " ".join(script.words) == "Hello everyone welcome to our lab"


def test_retries_server_errors_with_backoff(serve):
    srv = serve([(503, {"error": "busy"}), (500, {"error": "oops"}), chat(json.dumps(GOOD))])
    assert script_from_llm(TEXT, cfg(srv.url, retries=2)).segments
    assert len(srv.requests) == 3
    srv = serve([(503, {"error": "busy"})] * 3)
    with pytest.raises(LLMError, match="after 2 attempt"):
        script_from_llm(TEXT, cfg(srv.url, retries=1))


def test_json_schema_rejected_falls_back_to_json_object(serve):
    srv = serve([(400, {"error": "response_format json_schema unsupported"}), chat(json.dumps(GOOD))])
    assert script_from_llm(TEXT, cfg(srv.url)).segments
    assert srv.requests[1]["body"]["response_format"] == {"type": "json_object"}


def test_auth_error_is_not_retried(serve):
    srv = serve([(401, {"error": "bad key"})])
    with pytest.raises(LLMError, match="HTTP 401") as err:
        script_from_llm(TEXT, cfg(srv.url))
    assert SECRET not in str(err.value) and len(srv.requests) == 1


def test_timeout_and_unreachable(serve):
    srv = serve([chat(json.dumps(GOOD))], delay_s=1.0)
    with pytest.raises(LLMError, match="failed after 1 attempt"):
        script_from_llm(TEXT, cfg(srv.url, timeout_s=0.2, retries=0))
    with pytest.raises(LLMError):
        script_from_llm(TEXT, cfg("http://127.0.0.1:9", retries=0))


def test_config_from_env(monkeypatch):
    monkeypatch.setenv("WAVESYNC_LLM_URL", "http://h:1/v1")
    monkeypatch.setenv("WAVESYNC_LLM_MODEL", "m")
    monkeypatch.setenv("WAVESYNC_LLM_API_KEY", "k")
    c = LLMConfig.from_env()
    assert c.endpoint == "http://h:1/v1/chat/completions" and c.api_key == "k"
    assert LLMConfig.from_env(model="other").model == "other"
    monkeypatch.delenv("WAVESYNC_LLM_URL")
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    from wavesync_motion import InputError

    with pytest.raises(InputError, match="WAVESYNC_LLM_URL"):
        LLMConfig.from_env()
