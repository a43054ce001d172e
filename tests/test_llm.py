"""LLM client against a local server that speaks the OpenAI chat-completions protocol."""
from __future__ import annotations

import json
import logging
import re
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from wavesync_motion._errors import InputError
from wavesync_motion.cli import main
from wavesync_motion.scripting import llm_config, llm_http
from wavesync_motion.scripting.llm import script_from_llm
from wavesync_motion.scripting.llm_config import LLMConfig, LLMError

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


class _LoopbackServer:
    """A real HTTP server on a free loopback port, in a thread (the stand-ins' common part)."""

    def _listen(self, handler):
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.01},
                                       daemon=True)
        self.thread.start()
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


class FakeServer(_LoopbackServer):
    """Replies with the queued (status, body) in order; records every request."""

    def __init__(self, replies, delay_s=0.0):
        self.replies = list(replies)
        self.requests = []
        self.delay_s = delay_s
        self.retry_after = self.location = None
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
                    for name, value in (("Retry-After", outer.retry_after), ("Location", outer.location)):
                        if value is not None:
                            self.send_header(name, value)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self._listen(Handler)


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


# --- a misbehaving server ---------------------------------------------------------------------------------

WORDS = "Hello everyone welcome to our lab"
CHAT_BODY = json.dumps(chat(json.dumps(GOOD))[1]).encode()


class RawServer:
    """A TCP server on a free loopback port: reads each request, then ``behave(conn, stop)`` answers."""

    def __init__(self, behave):
        self.behave = behave
        self.connections = 0
        self.stop = threading.Event()
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()

    def _accept(self):
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn):
        with conn:
            try:
                conn.settimeout(5.0)
                head = b""
                while b"\r\n\r\n" not in head:
                    head += conn.recv(65536)
                head, body = head.split(b"\r\n\r\n", 1)
                length = next(int(line.split(b":")[1]) for line in head.split(b"\r\n")
                              if line.lower().startswith(b"content-length:"))
                while len(body) < length:
                    body += conn.recv(65536)
                self.behave(conn, self.stop)
            except OSError:
                pass

    def close(self):
        self.stop.set()
        self.sock.close()
        self.thread.join(1.0)


def _headers(length):
    return (f"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {length}\r\n"
            "Connection: close\r\n\r\n").encode()


def garbage(conn, stop):
    conn.sendall(b"\x16\x03\x01\x00\xa5 not http at all\r\n\r\n")


def truncated(conn, stop):
    conn.sendall(_headers(len(CHAT_BODY)) + CHAT_BODY[:20])


def hang_up(conn, stop):
    pass  # closes the connection without a byte


def trickle(data):
    """Sends ``data`` one byte every 0.5 s."""
    def behave(conn, stop):
        for byte in data:
            conn.sendall(bytes([byte]))
            if stop.wait(0.5):
                return
    return behave


def trickle_body(conn, stop):
    conn.sendall(_headers(len(CHAT_BODY)))
    trickle(CHAT_BODY)(conn, stop)


@pytest.fixture
def raw():
    servers = []

    def start(behave):
        s = RawServer(behave)
        servers.append(s)
        return s

    yield start
    for s in servers:
        s.close()


def _refused_url():
    with socket.create_server(("127.0.0.1", 0)) as s:
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}"


# fault name -> (how to start the server, expected message, expected connections)
FAULTS = {
    "non-UTF-8 body": (lambda serve, raw: serve([(200, b'{"choices": "\xff\xfe"}')]), "not UTF-8 (byte 0xff", 1),
    "invalid JSON": (lambda serve, raw: serve([(200, b'{"choices": [')]), "did not answer JSON", 1),
    "JSON not an object": (lambda serve, raw: serve([(200, b"[1, 2]")]), "JSON that is not an object", 1),
    "wrong JSON shape": (lambda serve, raw: serve([(200, {"choices": "x"})]), "without choices[0]", 1),
    "non-HTTP reply": (lambda serve, raw: raw(garbage), "did not answer HTTP", 1),
    "truncated body": (lambda serve, raw: raw(truncated), "cut short after 20 byte(s)", 3),
    "hang-up": (lambda serve, raw: raw(hang_up), "closed the connection", 3),
    "connection refused": (lambda serve, raw: None, "cannot connect", None),
}


@pytest.mark.parametrize("fallback", [False, True])
@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_misbehaving_server_is_an_llm_error_or_the_fallback(serve, raw, fault, fallback, caplog):
    start, match, connections = FAULTS[fault]
    srv = start(serve, raw)
    url = srv.url if srv is not None else _refused_url()
    config = cfg(url, retries=2)
    if fallback:
        with caplog.at_level(logging.WARNING):
            script = script_from_llm(TEXT, config, fallback=True)
        assert " ".join(script.words) == WORDS and "offline scripter" in caplog.text
        return
    with pytest.raises(LLMError, match=re.escape(match)) as err:
        script_from_llm(TEXT, config)
    message = str(err.value)
    assert f"{url}/v1/chat/completions" in message and "\n" not in message and SECRET not in message
    if connections is not None:
        count = srv.connections if isinstance(srv, RawServer) else len(srv.requests)
        assert count == connections


@pytest.mark.parametrize("behave", [trickle(_headers(len(CHAT_BODY)) + CHAT_BODY), trickle_body], ids=["status line", "body"])
def test_trickling_server_is_cut_off_at_the_deadline(raw, behave):
    srv = raw(behave)
    started = time.monotonic()
    with pytest.raises(LLMError, match=r"failed after 1 attempt\(s\): no answer within the 1.5 s timeout"):
        script_from_llm(TEXT, cfg(srv.url, timeout_s=1.5, retries=2))
    elapsed = time.monotonic() - started
    assert 1.4 < elapsed < 3 * 1.5
    script = script_from_llm(TEXT, cfg(srv.url, timeout_s=0.5), fallback=True)
    assert " ".join(script.words) == WORDS


def test_deadline_covers_the_repair_request(serve):
    srv = serve([chat(json.dumps(BAD_WEIGHT)), chat(json.dumps(GOOD))], delay_s=0.8)
    started = time.monotonic()
    with pytest.raises(LLMError, match="no answer within the 1.2 s timeout"):
        script_from_llm(TEXT, cfg(srv.url, timeout_s=1.2))
    assert time.monotonic() - started < 2 * 1.2 and len(srv.requests) == 2


def test_backoff_stays_within_the_deadline(serve):
    srv = serve([(503, {"error": "busy"})], delay_s=0.0)
    srv.retry_after = "3600"
    started = time.monotonic()
    with pytest.raises(LLMError, match="would start after the 1.5 s timeout"):
        script_from_llm(TEXT, cfg(srv.url, timeout_s=1.5, backoff_s=10.0))
    assert time.monotonic() - started < 1.0 and len(srv.requests) == 1


def test_error_body_is_one_line_and_never_shows_the_key(serve):
    srv = serve([(403, f"forbidden:\n\x1b[31m{SECRET}\x1b[0m\r\nbye".encode())])
    with pytest.raises(LLMError, match="HTTP 403: forbidden") as err:
        script_from_llm(TEXT, cfg(srv.url))
    message = str(err.value)
    assert SECRET not in message and "***" in message and "\n" not in message and "\x1b" not in message


def test_redirects_are_not_followed(serve):
    other = serve([chat(json.dumps(GOOD))])
    srv = serve([(302, {"error": "moved"})])
    srv.location = other.url + "/v1/chat/completions"
    with pytest.raises(LLMError, match="HTTP 302.*not followed"):
        script_from_llm(TEXT, cfg(srv.url))
    assert other.requests == []


def test_oversized_answer_is_refused(serve, monkeypatch):
    monkeypatch.setattr(llm_http, "MAX_RESPONSE_BYTES", 1000)
    srv = serve([(200, b" " * 5000 + CHAT_BODY)])
    with pytest.raises(LLMError, match="more than 1000 bytes"):
        script_from_llm(TEXT, cfg(srv.url))


def test_answer_that_is_a_json_string_is_not_read_as_a_file(serve, tmp_path):
    path = tmp_path / "script.json"
    path.write_text(json.dumps(GOOD))
    srv = serve([chat(json.dumps(str(path))), chat(json.dumps(str(path)))])
    with pytest.raises(LLMError, match="expected an object with a 'sequence', got str"):
        script_from_llm(TEXT, cfg(srv.url))


@pytest.mark.parametrize("kwargs, field", [
    ({"timeout_s": 0}, "timeout_s"), ({"timeout_s": -1.0}, "timeout_s"), ({"timeout_s": float("nan")}, "timeout_s"),
    ({"timeout_s": float("inf")}, "timeout_s"), ({"timeout_s": "5"}, "timeout_s"), ({"timeout_s": True}, "timeout_s"),
    ({"retries": -1}, "retries"), ({"backoff_s": -0.5}, "backoff_s"),
    ({"base_url": "localhost:11434"}, "url"), ({"base_url": "http://user:pw@h:1"}, "url"),
    ({"base_url": "http://h:port"}, "url"), ({"base_url": "http://u:pw@h:port"}, "url"), ({"api_key": "sk-\nX-Injected: 1"}, "api_key"),
])
def test_config_is_validated(kwargs, field):
    args = {"base_url": "http://127.0.0.1:1", "model": "m", **kwargs}
    with pytest.raises(InputError, match=f"llm: {field}:") as err:
        LLMConfig(**args)
    assert "X-Injected" not in str(err.value) and "pw" not in str(err.value)


def test_timeout_from_env_and_arguments(monkeypatch):
    monkeypatch.setenv("WAVESYNC_LLM_URL", "http://h:1")
    monkeypatch.setenv("WAVESYNC_LLM_MODEL", "m")
    monkeypatch.delenv("WAVESYNC_LLM_TIMEOUT", raising=False)
    assert LLMConfig.from_env().timeout_s == llm_config.DEFAULT_TIMEOUT_S
    monkeypatch.setenv("WAVESYNC_LLM_TIMEOUT", "2.5")
    assert LLMConfig.from_env().timeout_s == 2.5
    assert LLMConfig.from_env(timeout_s=7).timeout_s == 7
    for bad in ("abc", "0", "-1", "inf", "nan"):
        monkeypatch.setenv("WAVESYNC_LLM_TIMEOUT", bad)
        with pytest.raises(InputError, match=f"^WAVESYNC_LLM_TIMEOUT: expected a positive number of seconds, "
                                             f"got '{bad}'$"):
            LLMConfig.from_env()


# --- through the command line ---------------------------------------------------------------------------


def _say(url, out, *extra):
    return main(["say", TEXT, "--llm", "--llm-url", url, "--llm-model", "m", "--llm-timeout", "5", "-q",
                 "--no-preview", "--out", str(out), *extra])


def test_cli_llm_failure_is_one_line_and_exit_2(raw, tmp_path, capsys):
    srv = raw(garbage)
    assert _say(srv.url, tmp_path / "out") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("wavesync say: error: ") and srv.url in err[0] and "did not answer HTTP" in err[0]
    assert not (tmp_path / "out").exists()


def test_cli_llm_fallback_speaks_anyway(raw, tmp_path, capsys):
    srv = raw(truncated)
    assert _say(srv.url, tmp_path / "out", "--llm-fallback") == 0
    assert (tmp_path / "out" / "script.json").exists()
    assert "Traceback" not in capsys.readouterr().err


def test_cli_timeout_is_validated(monkeypatch, capsys):
    monkeypatch.setenv("WAVESYNC_LLM_TIMEOUT", "soon")
    assert main(["say", TEXT, "--llm", "--llm-url", "http://127.0.0.1:1", "--llm-model", "m"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["wavesync say: error: WAVESYNC_LLM_TIMEOUT: expected a positive number of seconds, got 'soon'"]
    with pytest.raises(SystemExit) as exc:
        main(["say", TEXT, "--llm", "--llm-timeout", "-2"])
    assert exc.value.code == 2 and "--llm-timeout: expected a positive number" in capsys.readouterr().err


# --- streaming (server-sent events, a line-delimited script) ---------------------------------------------

from wavesync_motion.scripting.llm_stream import stream_script_from_llm  # noqa: E402

#: pause between two streamed tokens [s] (a local model on CPU: 10-50 tokens/s)
TOKEN_DELAY_S = 0.005


class SSEServer(_LoopbackServer):
    """Streams ``content`` as chat-completion chunks (a few characters per event, like tokens),
    then ``data: [DONE]``; ``drop_after`` events in, it closes the connection without [DONE]."""

    def __init__(self, content, drop_after=None, token_chars=4, delay_s=TOKEN_DELAY_S):
        self.requests = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append({"headers": dict(self.headers), "body": body})
                self.send_response(200)
                self.send_header("Content-Type", "text/event-stream")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                pieces = [content[i:i + token_chars] for i in range(0, len(content), token_chars)]
                try:
                    self.wfile.write(b": keep-alive\n\n")
                    for k, piece in enumerate(pieces):
                        if drop_after is not None and k == drop_after:
                            self.wfile.flush()
                            self.connection.shutdown(socket.SHUT_RDWR)
                            return
                        event = {"id": "c", "object": "chat.completion.chunk",
                                 "choices": [{"index": 0, "delta": {"content": piece}, "finish_reason": None}]}
                        self.wfile.write(b"data: " + json.dumps(event).encode() + b"\n\n")
                        self.wfile.flush()
                        time.sleep(delay_s)
                    self.wfile.write(b'data: {"choices": [{"index": 0, "delta": {}, "finish_reason": "stop"}]}\n\n')
                    self.wfile.write(b"data: [DONE]\n\n")
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self._listen(Handler)


@pytest.fixture
def sse():
    servers = []

    def start(content, **kw):
        s = SSEServer(content, **kw)
        servers.append(s)
        return s

    yield start
    for s in servers:
        s.close()


LINES = "\n".join(json.dumps(seg) for seg in GOOD["sequence"]) + "\n"


def test_stream_yields_segments_as_their_lines_complete(sse):
    srv = sse(LINES)
    t0 = time.perf_counter()
    arrivals = []
    segs = []
    for seg in stream_script_from_llm(TEXT, cfg(srv.url)):
        arrivals.append(time.perf_counter() - t0)
        segs.append(seg)
    total = time.perf_counter() - t0
    assert [s.text for s in segs] == ["Hello everyone,", "welcome to our lab."]
    assert segs[1].action == "welcome" and segs[0].emphasis == (0, 0)
    # the first segment came while the second was still streaming
    n_events = -(-len(LINES) // 4)
    first_line_events = -(-(len(LINES.split("\n")[0]) + 1) // 4)
    assert arrivals[0] < total - (n_events - first_line_events - 2) * TOKEN_DELAY_S
    req = srv.requests[0]
    assert req["body"]["stream"] is True and req["headers"]["Accept"] == "text/event-stream"
    assert req["headers"]["Authorization"] == f"Bearer {SECRET}"


def test_stream_without_final_newline_and_with_blank_lines(sse):
    srv = sse("\n" + LINES.rstrip("\n"), token_chars=1, delay_s=0.0)
    assert len(list(stream_script_from_llm(TEXT, cfg(srv.url)))) == 2


def test_dropped_stream_keeps_the_complete_segments(sse):
    first_line = len(LINES.split("\n")[0]) + 1
    srv = sse(LINES, drop_after=first_line // 4 + 3)       # a few events into the second line
    got = []
    with pytest.raises(LLMError, match=r"without \[DONE\] after 1 complete segment"):
        for seg in stream_script_from_llm(TEXT, cfg(srv.url)):
            got.append(seg)
    assert [s.text for s in got] == ["Hello everyone,"]


def test_dropped_stream_with_fallback_scripts_the_rest_offline(sse, caplog):
    first_line = len(LINES.split("\n")[0]) + 1
    srv = sse(LINES, drop_after=first_line // 4 + 3)
    with caplog.at_level(logging.WARNING):
        segs = list(stream_script_from_llm(TEXT, cfg(srv.url), fallback=True))
    assert segs[0].text == "Hello everyone," and " ".join(s.text for s in segs[1:]) == "welcome to our lab."
    assert "after 2 of 6 words" in caplog.text


@pytest.mark.parametrize("content, match", [
    ('{"text": "Hello there,", "emphasized_word": null, "word_importance": {}, "body_language": {"action": null}}\n',
     "not the next words"),
    ("not json\n", "not JSON"),
    (json.dumps({**GOOD["sequence"][0], "body_language": {"action": "juggle"}}) + "\n", "unknown gesture"),
    (json.dumps(GOOD["sequence"][0]) + "\n", "after 2 of the text's 6 words"),
])
def test_invalid_stream_is_an_llm_error(sse, content, match):
    srv = sse(content)
    with pytest.raises(LLMError, match=match):
        list(stream_script_from_llm(TEXT, cfg(srv.url)))


def test_stream_deadline_and_unreachable(sse):
    srv = sse(LINES, token_chars=1, delay_s=0.05)
    t0 = time.perf_counter()
    with pytest.raises(LLMError, match="timeout"):
        list(stream_script_from_llm(TEXT, cfg(srv.url, timeout_s=0.5)))
    assert time.perf_counter() - t0 < 2.0
    with pytest.raises(LLMError, match="cannot connect|failed after"):
        list(stream_script_from_llm(TEXT, cfg(_refused_url(), retries=0)))


def test_streamed_segments_feed_the_planner(sse, g1):
    from wavesync_motion.live.streaming import StreamingPlanner
    from wavesync_motion.pipeline.segment_gestures import load_library

    library = load_library(g1)
    srv = sse(LINES)
    planner = StreamingPlanner(g1, library)
    chunks = []
    for seg in stream_script_from_llm(TEXT, cfg(srv.url), library.vocabulary(), types=library.types()):
        chunks += planner.feed(seg)
    assert len(chunks) == 1 and chunks[0].text == "Hello everyone, welcome to our lab."   # one sentence
    chunks += planner.close()
    assert chunks[-1].final and [g["label"] for g in chunks[0].gestures]
