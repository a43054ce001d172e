"""Benchmark of ``wavesync serve`` against the real server on loopback.

    python tools/bench_serve.py [--quick] [--requests N]

* **first chunk over the WebSocket**: a ``WS /stream`` session sends a sentence word
  by word; the clock starts when the word that completes it (with its full stop) is
  sent and stops when the first committed chunk's JSON arrives. The target figure:
  the 20 held-out first sentences of ``scenarios/heldout.json`` (``--quick``: 3),
  which the server has never planned, each word sent :data:`WORD_PACE_S` after the
  one before (an LLM streaming ~45 tokens/s); beside it the 20 sentences of
  ``scenarios/texts.json``, also new, each sent in one burst of words, and the
  10-word sentence repeated (the server's caches answer it);
* **load**: ``N`` ``POST /say`` requests (default 200; ``--quick`` 4) from 4
  concurrent clients, cycling the 20 sentences of ``scenarios/texts.json`` (``--quick``:
  the first :data:`QUICK_TEXTS`) with the
  preview on (the default request); p50 / p99 latency, errors, and the server's RSS
  (``/proc/<pid>/status`` ``VmRSS``) after a warm-up pass over the same sentences and
  after the load. The planning lane is one thread, so a request's latency is about
  (clients x one plan).
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SENTENCE_10 = "Hello everyone, welcome to our research space and the big screen."
"""The first-chunk sentence (the same as the in-process ``streaming`` figure)."""
WORD_PACE_S = 0.03
"""Gap between the words of a paced stream [s] (~33 words/s, ~45 tokens/s)."""
CLIENTS = 4
"""Concurrent ``/say`` clients of the load test."""
REQUESTS = 200
"""``/say`` requests of the load test."""
QUICK_REQUESTS = 4
"""``/say`` requests with ``--quick``."""
QUICK_STREAMS = 3
"""Streamed sentences per set with ``--quick``."""
QUICK_TEXTS = 4
"""Sentences of the warm-up pass and the load with ``--quick`` (a smoke test)."""
START_TIMEOUT_S = 120.0
"""How long the server may take to load the robot and listen [s]."""


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS")


def _start() -> tuple[subprocess.Popen, str]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    env.pop("WAVESYNC_SERVE_TOKEN", None)
    proc = subprocess.Popen([sys.executable, "-m", "wavesync_motion.cli", "serve", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env, cwd=ROOT)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if "http://" not in line:
        proc.kill()
        raise RuntimeError(f"wavesync serve did not start: {line!r}")
    return proc, "http://" + line.split("http://", 1)[1].split()[0]


def _loads(text: str) -> Any:
    """A chunk message's JSON, read as a client should: with ``orjson`` when installed
    (~1 ms for a 3-s chunk's 0.45 MB, against ~7 ms for the ``json`` module)."""
    try:
        import orjson
    except ImportError:
        return json.loads(text)
    return orjson.loads(text)


async def _first_chunk_s(session, url: str, text: str = SENTENCE_10, pace_s: float = 0.0) -> float:
    """One stream of ``text``, word by word (``pace_s`` [s] apart): seconds from sending
    the word that completes its first sentence to the first chunk."""
    words = text.split(" ")
    async with session.ws_connect(url + "/stream") as ws:
        t0 = 0.0
        for k, w in enumerate(words):
            if k and pace_s:
                await asyncio.sleep(pace_s)
            t0 = time.perf_counter()
            await ws.send_str(w + (" " if k + 1 < len(words) else ""))
            if w.rstrip("\"')]").endswith((".", "!", "?")):
                break
        doc = await ws.receive_json(loads=_loads, timeout=60)
        dt = time.perf_counter() - t0
        if doc.get("type") != "chunk" or doc.get("index") != 0:
            raise RuntimeError(f"expected the first chunk, got {str(doc)[:200]}")
        await ws.send_json({"close": True})
        async for _ in ws:                     # drain to the server's close
            pass
    return dt


async def _load(url: str, texts: list[str], n_requests: int) -> tuple[list[float], int, list[str]]:
    import aiohttp

    todo = list(range(n_requests))
    latencies: list[float] = []
    failures: list[str] = []
    timeout = aiohttp.ClientTimeout(total=600)

    async def client() -> None:
        async with aiohttp.ClientSession(timeout=timeout) as session:
            while todo:
                k = todo.pop(0)
                t0 = time.perf_counter()
                async with session.post(url + "/say", json={"text": texts[k % len(texts)]}) as r:
                    body = await r.read()
                    if r.status != 200:
                        failures.append(f"{r.status}: {body[:200]!r}")
                latencies.append(time.perf_counter() - t0)

    await asyncio.gather(*(client() for _ in range(CLIENTS)))
    return latencies, len(failures), failures[:3]


async def _bench(url: str, pid: int, quick: bool, n_requests: int) -> dict[str, Any]:
    import aiohttp

    sentences = json.loads((ROOT / "scenarios" / "texts.json").read_text(encoding="utf-8"))["sentences"]
    texts = sentences[:QUICK_TEXTS] if quick else sentences     # the warm-up pass and the load cycle over these
    async with aiohttp.ClientSession() as session:
        await _first_chunk_s(session, url)                                # warm
        held = json.loads((ROOT / "scenarios" / "heldout.json").read_text(encoding="utf-8"))["sentences"]
        held = held[:QUICK_STREAMS] if quick else held
        paced = [await _first_chunk_s(session, url, t, WORD_PACE_S) for t in held]
        burst_texts = sentences[:QUICK_STREAMS] if quick else sentences                  # also new
        burst = [await _first_chunk_s(session, url, t) for t in burst_texts]
        repeats = 2 if quick else 15
        lat = sorted([await _first_chunk_s(session, url) for _ in range(repeats)])
        for t in texts:                                                    # warm-up pass: every sentence once
            async with session.post(url + "/say", json={"text": t}) as r:
                if r.status != 200:
                    raise RuntimeError(f"warm-up /say failed: {r.status} {(await r.read())[:200]!r}")
                await r.read()
    rss_before = _rss_mb(pid)
    t0 = time.perf_counter()
    latencies, errors, samples = await _load(url, texts, n_requests)
    wall = time.perf_counter() - t0
    rss_after = _rss_mb(pid)
    ordered = sorted(latencies)
    p99 = ordered[min(len(ordered) - 1, int(round(0.99 * (len(ordered) - 1))))]
    return {
        "ws_first_chunk_ms": 1e3 * statistics.median(paced), "ws_first_chunk_max_ms": 1e3 * max(paced),
        "ws_first_chunk_sentences": len(paced), "ws_word_pace_s": WORD_PACE_S,
        "ws_burst_first_chunk_ms": 1e3 * statistics.median(burst), "ws_burst_first_chunk_max_ms": 1e3 * max(burst),
        "ws_repeat_first_chunk_ms": 1e3 * statistics.median(lat), "ws_repeat_first_chunk_min_ms": 1e3 * lat[0],
        "ws_repeat_first_chunk_max_ms": 1e3 * lat[-1], "ws_repeats": repeats, "repeat_sentence": SENTENCE_10,
        "load": {"requests": n_requests, "clients": CLIENTS, "errors": errors, "error_samples": samples,
                 "p50_s": statistics.median(ordered), "p99_s": p99, "max_s": ordered[-1], "wall_s": wall,
                 "throughput_per_s": n_requests / wall, "rss_before_mb": rss_before, "rss_after_mb": rss_after,
                 "rss_growth_mb": rss_after - rss_before, "texts": len(texts), "preview": True},
    }


def run(quick: bool = False, n_requests: int | None = None) -> dict[str, Any]:
    """The section's figures (module doc); the server is started and stopped here."""
    n = n_requests if n_requests is not None else (QUICK_REQUESTS if quick else REQUESTS)
    proc, url = _start()
    try:
        return asyncio.run(_bench(url, proc.pid, quick, n))
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_REQUESTS} requests, 3 streams")
    ap.add_argument("--requests", type=int, default=None, help=f"/say requests (default {REQUESTS})")
    args = ap.parse_args(argv)
    print(json.dumps(run(args.quick, args.requests), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
