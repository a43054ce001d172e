"""wavesync serve: the real server in a subprocess on a free loopback port, driven by aiohttp's client."""
from __future__ import annotations

import asyncio
import base64
import io
import json
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

#: one worker runs this module, so its module-scoped fixtures are built once (--dist loadgroup)
pytestmark = pytest.mark.xdist_group("serve")

aiohttp = pytest.importorskip("aiohttp")

ROOT = Path(__file__).resolve().parents[1]
S2 = json.loads((ROOT / "scenarios" / "s2_casual.json").read_text())
S2_TEXT = " ".join(seg["text"] for seg in S2["sequence"])
SHORT = "Hello everyone, welcome to our research space."
TOKEN = "s3cret-t0ken"
SMALL_TEXT_CHARS = 300      # the token server's TEXT_CHARS: a limit a stream reaches in a few messages
START_TIMEOUT_S = 120


class Server:
    """A ``wavesync serve`` child process; ``url`` once it listens."""

    def __init__(self, *args: str, env: dict | None = None):
        import tempfile

        self.log = tempfile.TemporaryFile(mode="w+")       # a file, not a pipe: a chatty server never blocks
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
                   **(env or {}))
        env.pop("WAVESYNC_SERVE_TOKEN", None)
        self.proc = subprocess.Popen([sys.executable, "-m", "wavesync_motion.cli", "serve", "--port", "0", *args],
                                     stdout=subprocess.PIPE, stderr=self.log, text=True, env=env, cwd=ROOT)
        line = self.proc.stdout.readline()      # the ready line, printed once the socket listens
        if "http://" not in line:
            self.stop()
            raise RuntimeError(f"the server did not start: {line!r} {self.stop()[-2000:]}")
        self.url = line.split("http://", 1)[1].split()[0]
        self.url = "http://" + self.url

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.seek(0)
        return self.log.read()


@pytest.fixture(scope="module")
def server():
    s = Server()
    yield s
    log = s.stop()
    assert s.proc.returncode == 0               # SIGTERM is a clean stop
    assert "Traceback" not in log and "Error" not in log, log[-3000:]   # no request crashed the handler


@pytest.fixture(scope="module")
def token_server():
    s = Server("--token", TOKEN, "--keep", "2", "--max-pending", "1", env={"WAVESYNC_MAX_TEXT_CHARS": str(SMALL_TEXT_CHARS)})
    yield s
    s.stop()


def run(coro):
    return asyncio.run(coro)


async def _request(method: str, url: str, **kwargs):
    async with aiohttp.ClientSession() as session:
        async with session.request(method, url, **kwargs) as r:
            body = await r.read()
            return r.status, r.headers, body


def request(method: str, url: str, **kwargs):
    return run(_request(method, url, **kwargs))


def post_say(server: Server, body, headers=None):
    data = body if isinstance(body, (bytes, str)) else json.dumps(body)
    status, _, raw = request("POST", server.url + "/say", data=data, headers=headers)
    return status, json.loads(raw)


# --------------------------------------------------------------------------- round trips


def test_health_and_robots(server):
    status, headers, raw = request("GET", server.url + "/health")
    assert status == 200 and headers["Content-Type"].startswith("application/json")
    health = json.loads(raw)
    assert health["status"] == "ok" and health["robot"] == "g1"
    status, _, raw = request("GET", server.url + "/robots")
    robots = json.loads(raw)
    assert status == 200 and robots["loaded"]["name"] == "g1"
    assert robots["loaded"]["n_joints"] == len(robots["loaded"]["joint_names"]) > 0
    assert "g1" in robots["builtin"] and "beat" in robots["loaded"]["gestures"]


def test_say_text_returns_the_schedule_and_urls_of_its_files(server):
    status, doc = post_say(server, {"text": SHORT, "preview": False})
    assert status == 200, doc
    assert doc["ok"] is True and doc["mode"] == "fluent" and doc["seed"] == 0
    assert doc["schedule"]["robot"] == "g1" and doc["schedule"]["gestures"]
    assert doc["audit"]["ok"] is True and doc["duration_s"] > 1.0
    assert "preview.html" not in doc["files"] and "inline" not in doc
    assert set(doc["files"]) >= {"speech.wav", "trajectory.npz", "schedule.json", "timings.json"}
    for name, url in doc["files"].items():
        assert url == f"/outputs/{doc['id']}/{name}"
    status, headers, wav = request("GET", server.url + doc["files"]["speech.wav"])
    assert status == 200 and headers["Content-Type"] == "audio/wav" and wav[:4] == b"RIFF"
    status, _, sched = request("GET", server.url + doc["files"]["schedule.json"])
    assert status == 200 and json.loads(sched) == doc["schedule"]     # the answer is the file


def test_say_is_deterministic_and_the_seed_matters(server):
    a = post_say(server, {"text": SHORT, "preview": False, "seed": 3})[1]
    b = post_say(server, {"text": SHORT, "preview": False, "seed": 3})[1]
    assert a["id"] != b["id"]
    assert a["schedule"] == b["schedule"]
    npz = [request("GET", server.url + d["files"]["trajectory.npz"])[2] for d in (a, b)]
    assert npz[0] == npz[1]                                           # byte-identical trajectories
    c = post_say(server, {"text": SHORT, "preview": False, "seed": 4})[1]
    assert c["schedule"] != a["schedule"]


def test_say_script_inline_returns_wav_npz_and_preview(server):
    status, doc = post_say(server, {"script": S2, "mode": "full", "inline": True})
    assert status == 200, doc
    assert doc["mode"] == "full" and doc["schedule"]["mode"] == "full"
    assert len(doc["schedule"]["gestures"]) + len(doc["schedule"].get("dropped", [])) >= 1
    inline = doc["inline"]
    assert set(inline) == {"speech.wav", "trajectory.npz", "preview.html"}
    assert base64.b64decode(inline["speech.wav"])[:4] == b"RIFF"
    with np.load(io.BytesIO(base64.b64decode(inline["trajectory.npz"]))) as z:
        assert z["q"].shape == (len(z["t"]), 17) and np.all(np.diff(z["t"]) > 0)
    assert b"<html" in base64.b64decode(inline["preview.html"])[:2000].lower()
    assert zipfile.is_zipfile(io.BytesIO(base64.b64decode(inline["trajectory.npz"])))


def test_health_answers_while_a_say_is_planning(server):
    long_text = " ".join([S2_TEXT] * 8)

    async def go():
        async with aiohttp.ClientSession() as session:
            say = asyncio.ensure_future(session.post(server.url + "/say", json={"text": long_text,
                                                                                 "preview": False}))
            seen_busy = False
            for _ in range(400):
                await asyncio.sleep(0.02)
                t0 = time.perf_counter()
                async with session.get(server.url + "/health") as r:
                    health = await r.json()
                    latency = time.perf_counter() - t0
                if health["pending_say"] == 1:
                    seen_busy = True
                    break
                if say.done():
                    break
            resp = await say
            status = resp.status
            resp.release()
            return seen_busy, latency, status

    seen_busy, latency, status = run(go())
    assert status == 200
    assert seen_busy, "/health never saw the /say in flight"
    assert latency < 1.0          # not a speed target: a blocked event loop would wait for the whole plan


# --------------------------------------------------------------------------- bad requests


@pytest.mark.parametrize("body, status, words", [
    ({"text": "Hi there.", "mode": "fast"}, 400, "request: mode: expected one of fluent"),
    ({"text": "Hi there.", "seed": -1}, 400, "request: seed: expected an integer"),
    ({"text": "Hi there.", "seed": "3"}, 400, "request: seed: expected an integer"),
    ({"text": "Hi there.", "seed": True}, 400, "request: seed: expected an integer"),
    ({"text": "Hi there.", "seed": 1.5}, 400, "request: seed: expected an integer"),
    ({"text": "Hi there.", "seed": 2**64}, 400, "request: seed: expected an integer"),
    ({"text": "Hi there.", "script": S2}, 400, "exactly one of 'text' and 'script'"),
    ({"mode": "full"}, 400, "exactly one of 'text' and 'script'"),
    ({"text": "   "}, 400, "request: text: nothing to say"),
    ({"text": 42}, 400, "request: text: expected a string"),
    ({"text": "Hi there.", "inline": "yes"}, 400, "request: inline: expected true or false"),
    ({"text": "Hi there.", "voice": "en"}, 400, "request: voice: unknown field"),
    ({"script": {"sequence": [{"text": 5}]}}, 400, "request.script: sequence[0].text: expected a string"),
    ({"script": []}, 400, "request: script: expected a script object"),
    (b"{not json", 400, "request: invalid JSON (line 1, column 2)"),
    (b"[1, 2]", 400, "request: expected a JSON object, got list"),
    (b"\xff\xfe{}", 400, "request: not UTF-8"),
    ({"text": "word " * 20_001}, 413, "exceeds the limit TEXT_CHARS"),
    (b" " * 5_000_000, 413, "exceeds the limit REQUEST_BYTES"),
])
def test_bad_say_requests_are_4xx_with_a_one_line_json_error(server, body, status, words):
    got, doc = post_say(server, body)
    assert got == status, doc
    assert set(doc) == {"error"} and words in doc["error"] and "\n" not in doc["error"]


def test_unknown_routes_and_outputs_are_json_404(server):
    for method, path, status in (("GET", "/nope", 404), ("GET", "/say", 405),
                                 ("GET", "/outputs/000001-deadbeef/speech.wav", 404),
                                 ("GET", "/outputs/..%2F..%2Fetc/passwd", 404)):
        got, _, raw = request(method, server.url + path)
        assert got == status and "error" in json.loads(raw)
    doc = post_say(server, {"text": SHORT, "preview": False})[1]
    got, _, raw = request("GET", server.url + f"/outputs/{doc['id']}/preview.html")   # not made: preview off
    assert got == 404 and "no such file" in json.loads(raw)["error"]


# --------------------------------------------------------------------------- token and binding


def test_token_is_checked_on_every_request(token_server):
    url = token_server.url
    for headers in (None, {"Authorization": "Bearer wrong"}, {"Authorization": TOKEN}):
        status, h, raw = request("GET", url + "/health", headers=headers)
        assert status == 401 and h["WWW-Authenticate"] == "Bearer" and "token" in json.loads(raw)["error"]
    status, _, raw = request("POST", url + "/say", data=json.dumps({"text": SHORT}))
    assert status == 401
    assert request("GET", url + "/health?token=" + TOKEN)[0] == 401        # the query token is for WS only
    auth = {"Authorization": f"Bearer {TOKEN}"}
    assert request("GET", url + "/health", headers=auth)[0] == 200
    assert request("GET", url + "/robots", headers=auth)[0] == 200


def test_the_oldest_outputs_are_removed_beyond_keep(token_server):
    auth = {"Authorization": f"Bearer {TOKEN}"}
    docs = [post_say(token_server, {"text": t, "preview": False}, headers=auth)[1]
            for t in ("One two three.", "Four five six.", "Seven eight nine.")]
    assert [d["ok"] for d in docs] == [True] * 3
    assert request("GET", token_server.url + docs[0]["files"]["speech.wav"], headers=auth)[0] == 404
    for d in docs[1:]:
        assert request("GET", token_server.url + d["files"]["speech.wav"], headers=auth)[0] == 200
    assert request("GET", token_server.url + docs[2]["files"]["speech.wav"])[0] == 401   # files need it too


@pytest.mark.parametrize("args, words", [
    (["--host", "0.0.0.0"], "--host: '0.0.0.0' is not a loopback address"),
    (["--host", "0.0.0.0", "--allow-remote"], "--token: binding '0.0.0.0' (--allow-remote) needs a token"),
    (["--host", "192.0.2.1", "--allow-remote", "--token", " "], "--token: the token is empty"),
    (["--port", "70000"], "--port: expected a port in [0, 65535]"),
])
def test_remote_bind_without_a_token_is_refused(args, words):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("WAVESYNC_SERVE_TOKEN", None)
    p = subprocess.run([sys.executable, "-m", "wavesync_motion.cli", "serve", *args], capture_output=True,
                       text=True, env=env, timeout=60)
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("wavesync serve: error: ") and words in lines[0]


def test_a_port_in_use_is_a_one_line_error(server):
    port = server.url.rsplit(":", 1)[1]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-m", "wavesync_motion.cli", "serve", "--port", port], capture_output=True,
                       text=True, env=env, timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and f"cannot listen on 127.0.0.1:{port}" in lines[0]


# --------------------------------------------------------------------------- WS /stream


async def _stream(url: str, fragments, *, close: bool = True, params=None, headers=None):
    """Send ``fragments`` (str or dict), then ``{"close": true}``; returns (messages, chunks_before_close)."""
    messages: list = []
    async with aiohttp.ClientSession() as session:
        async with session.ws_connect(url + "/stream", params=params, headers=headers) as ws:
            async def drain(timeout):
                while True:
                    try:
                        msg = await ws.receive(timeout=timeout)
                    except asyncio.TimeoutError:
                        return
                    if msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.CLOSING):
                        messages.append(("close", ws.close_code))
                        return
                    messages.append(("json", json.loads(msg.data)) if msg.type == aiohttp.WSMsgType.TEXT
                                    else ("bytes", msg.data))

            for f in fragments:
                if isinstance(f, dict):
                    await ws.send_json(f)
                else:
                    await ws.send_str(f)
                await drain(0.001)
            before = sum(1 for kind, m in messages if kind == "json" and m.get("type") == "chunk")
            if close:
                await ws.send_json({"close": True})
            await drain(120)
    return messages, before


def _chunks(messages):
    """(chunk JSON, audio bytes) pairs; asserts each JSON is followed by its audio."""
    out = []
    for i, (kind, m) in enumerate(messages):
        if kind == "json" and m.get("type") == "chunk":
            kind2, audio = messages[i + 1]
            assert kind2 == "bytes" and len(audio) == m["audio_bytes"]
            out.append((m, audio))
    return out


def test_stream_of_the_s2_text_word_by_word(server):
    words = S2_TEXT.split()
    messages, before = run(_stream(server.url, [w + " " for w in words]))
    chunks = _chunks(messages)
    assert chunks, messages[:3]
    assert [c["index"] for c, _ in chunks] == list(range(len(chunks)))
    assert chunks[0][0]["t0"] == 0.0 and chunks[-1][0]["final"] is True
    assert not any(c["final"] for c, _ in chunks[:-1])
    for (a, _), (b, _) in zip(chunks, chunks[1:]):
        assert b["t0"] == pytest.approx(a["t1"], abs=1e-9)          # one continuous timeline
    spoken = [w["word"] for c, _ in chunks for w in c["words"]]
    assert [s.strip(",.").lower() for s in spoken] == [w.strip(",.").lower() for w in words]
    audio = np.concatenate([np.frombuffer(a, dtype="<i2") for _, a in chunks])
    sr = chunks[0][0]["sample_rate"]
    assert audio.size / sr == pytest.approx(chunks[-1][0]["t1"], abs=2.0 / sr + 1e-3)
    assert np.abs(audio).max() > 1000                                  # speech, not silence
    t = np.concatenate([c["t"] for c, _ in chunks])
    q = np.concatenate([np.asarray(c["q"], dtype=float).reshape(len(c["t"]), len(c["joint_names"]))
                        for c, _ in chunks])
    assert np.all(np.diff(t) > 0) and q.shape == (len(t), 17) and len(t) > 100
    assert np.all(np.abs(np.diff(q, axis=0)) < 0.1)                    # no jump at a seam (100 Hz, rad)
    end = [m for kind, m in messages if kind == "json" and m.get("type") == "end"]
    assert len(end) == 1 and end[0]["chunks"] == len(chunks)
    assert end[0]["duration_s"] == pytest.approx(chunks[-1][0]["t1"])
    assert messages[-1] == ("close", 1000)


def test_stream_commits_a_sentence_while_the_stream_is_open(server):
    async def go():
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(server.url + "/stream", params={"seed": "2"}) as ws:
                await ws.send_json({"text": "Hello everyone. Welcome"})     # one complete sentence, one open
                first = await ws.receive_json(timeout=60)
                audio = await ws.receive_bytes(timeout=10)
                await ws.send_str(" to our research space.")
                second = await ws.receive_json(timeout=60)
                await ws.receive_bytes(timeout=10)
                await ws.send_json({"text": " Thanks", "close": True})       # text and close in one message
                rest = []
                async for msg in ws:
                    rest.append(json.loads(msg.data) if msg.type == aiohttp.WSMsgType.TEXT else msg.data)
                return first, audio, second, rest, ws.close_code

    first, audio, second, rest, code = run(go())
    assert first["type"] == "chunk" and first["index"] == 0 and not first["final"]
    assert [w["word"] for w in first["words"]] == ["Hello", "everyone"]
    assert len(audio) == first["audio_bytes"] == 2 * first["n_audio_samples"] > 0
    assert [w["word"] for w in second["words"]] == ["Welcome", "to", "our", "research", "space"]
    assert second["t0"] == first["t1"] and second["index"] == 1
    last, end = rest[0], rest[-1]
    assert last["final"] and [w["word"] for w in last["words"]] == ["Thanks"]
    assert end == {"type": "end", "chunks": 3, "duration_s": last["t1"], "characters": 53}
    assert code == 1000


def test_a_client_that_disconnects_mid_stream_leaves_the_server_healthy(server):
    async def drop():
        session = aiohttp.ClientSession()
        ws = await session.ws_connect(server.url + "/stream")
        for w in S2_TEXT.split()[:6]:
            await ws.send_str(w + " ")
        await ws.send_str("consequences. And then")
        await asyncio.sleep(0.05)
        ws._response.connection.transport.abort()        # no close handshake: the socket just goes away
        await session.close()

    run(drop())
    time.sleep(0.5)
    status, _, raw = request("GET", server.url + "/health")
    assert status == 200 and json.loads(raw)["status"] == "ok"
    messages, _ = run(_stream(server.url, ["Hello there, ", "friends."]))
    chunks = _chunks(messages)
    assert chunks and chunks[-1][0]["final"] and messages[-1] == ("close", 1000)
    deadline = time.time() + 10
    while json.loads(request("GET", server.url + "/health")[2])["open_streams"] and time.time() < deadline:
        time.sleep(0.1)
    assert json.loads(request("GET", server.url + "/health")[2])["open_streams"] == 0


def test_sigterm_closes_open_streams_and_stops_cleanly():
    s = Server()

    async def go():
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(s.url + "/stream") as ws:
                await ws.send_str("Hello there, this sentence never ends")
                await asyncio.sleep(0.2)
                t0 = time.perf_counter()
                s.proc.terminate()
                msg = await ws.receive(timeout=30)
                return msg.type, ws.close_code, time.perf_counter() - t0

    try:
        kind, code, waited_s = run(go())
        s.proc.wait(timeout=30)
    finally:
        log = s.stop()
    assert kind == aiohttp.WSMsgType.CLOSE and code == 1001
    assert waited_s < 10 and s.proc.returncode == 0 and "Traceback" not in log, log[-2000:]


@pytest.mark.parametrize("fragment, code, words", [
    ("{not json", 1008, "stream: invalid JSON"),
    ('{"text": 3}', 1008, "stream: text: expected a string"),
    ('{"close": "yes"}', 1008, "stream: close: expected true or false"),
    ('{"txt": "hi"}', 1008, "stream: txt: unknown field"),
])
def test_bad_stream_messages_end_the_stream_with_an_error(server, fragment, code, words):
    messages, _ = run(_stream(server.url, ["Hello ", fragment], close=False))
    errors = [m for kind, m in messages if kind == "json" and m.get("type") == "error"]
    assert len(errors) == 1 and words in errors[0]["error"]
    assert messages[-1] == ("close", code)


def test_a_stream_message_over_the_limit_is_refused(server):
    messages, _ = run(_stream(server.url, ["x" * 70_000], close=False))
    assert messages[-1] == ("close", 1009)
    assert request("GET", server.url + "/health")[0] == 200


def test_stream_query_is_validated_and_the_token_checked(server, token_server):
    for params in ({"mode": "fast"}, {"seed": "-1"}, {"seed": "x"}):
        with pytest.raises(aiohttp.WSServerHandshakeError) as err:
            run(_stream(server.url, [], params=params))
        assert err.value.status == 400
    with pytest.raises(aiohttp.WSServerHandshakeError) as err:
        run(_stream(token_server.url, []))
    assert err.value.status == 401
    with pytest.raises(aiohttp.WSServerHandshakeError) as err:
        run(_stream(token_server.url, [], params={"token": "wrong"}))
    assert err.value.status == 401
    messages, _ = run(_stream(token_server.url, ["Hi there."], params={"token": TOKEN}))
    assert _chunks(messages) and messages[-1] == ("close", 1000)
    messages, _ = run(_stream(token_server.url, ["Hi there."], headers={"Authorization": f"Bearer {TOKEN}"}))
    assert _chunks(messages)


def test_the_text_limit_applies_to_say_and_to_a_whole_stream(token_server):
    auth = {"Authorization": f"Bearer {TOKEN}"}
    status, doc = post_say(token_server, {"text": "word " * 70}, headers=auth)       # 350 characters
    assert status == 413 and "exceeds the limit TEXT_CHARS = 300" in doc["error"]
    # each message is small; together they pass the limit (no sentence end: nothing is planned)
    messages, _ = run(_stream(token_server.url, ["word " * 40] * 2, close=False, headers=auth))
    errors = [m for kind, m in messages if kind == "json" and m.get("type") == "error"]
    assert len(errors) == 1 and "stream: text: 400 characters exceeds the limit TEXT_CHARS" in errors[0]["error"]
    assert messages[-1] == ("close", 1009)


def test_say_beyond_max_pending_is_503(token_server):
    auth = {"Authorization": f"Bearer {TOKEN}"}
    long_text = " ".join(["We built a small robot with big ideas."] * 7)          # 280 characters

    async def go():
        async with aiohttp.ClientSession(headers=auth) as session:
            first = asyncio.ensure_future(session.post(token_server.url + "/say",
                                                       json={"text": long_text, "preview": False}))
            for _ in range(500):
                await asyncio.sleep(0.01)
                async with session.get(token_server.url + "/health") as r:
                    if (await r.json())["pending_say"] == 1:
                        break
            async with session.post(token_server.url + "/say", json={"text": "Hi there."}) as r:
                second = (r.status, r.headers.get("Retry-After"), await r.json())
            resp = await first
            status = resp.status
            resp.release()
            return status, second

    first_status, (status, retry, doc) = run(go())
    assert first_status == 200
    assert status == 503 and retry == "1" and "busy: 1 /say jobs are queued (at most 1)" in doc["error"]
