"""tools/bench.py in its smoke mode: every section runs, targets sit beside the figures."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parents[1] / "tools"
sys.path.insert(0, str(TOOLS))

import bench  # noqa: E402
import bench_serve  # noqa: E402

#: one worker runs this module, so its module-scoped fixtures are built once (--dist loadgroup)
pytestmark = pytest.mark.xdist_group("bench")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    rc = bench.main(["--quick", "--json", str(out / "bench.json"), "--markdown", str(out / "bench.md")])
    return rc, out


def test_quick_bench_writes_json_and_markdown(quick):
    rc, out = quick
    assert rc == 0
    res = json.loads((out / "bench.json").read_text())
    errors = {k: v["error"] for k, v in res.items() if isinstance(v, dict) and "error" in v}
    assert not errors
    m = res["machine"]
    assert m["cores"] >= 1 and m["python"] and m["numpy"]
    md = (out / "bench.md").read_text()
    assert "| target | goal | measured | met |" in md and m["cpu"] in md


def test_quick_bench_measures_every_figure(quick):
    _, out = quick
    res = json.loads((out / "bench.json").read_text())
    assert res["retarget"]["self_collision_on"]["frames_per_s"] > 0
    assert res["dmp"]["speed_ratio"] > 0
    assert res["scheduler"]["scheduler"]["sizes"] == [3, 14, 100, 1000, 10000]
    assert "growth_exponent" in res["scheduler"]["scheduler"]
    assert res["scheduler"]["topp"]["17_joints"]["median_s"] > 0
    assert res["pipeline"]["s2_plan_ms"] > 0
    assert {"tts_s", "schedule_compose_audit_s", "write_outputs_s"} <= set(res["pipeline"]["say_stages"])
    assert "skipped" in res["library"]                               # --quick never builds the library
    assert res["say"]["cold_s"] > 0                                  # the say command exists: it is measured
    fl = res["fluency"]["modes"]                                     # both modes side by side
    assert set(fl) == {"fluent", "full"} and fl["fluent"]["requested"] == fl["full"]["requested"] > 0
    assert fl["fluent"]["silence_pct_total"] < fl["full"]["silence_pct_total"]
    assert res["fluency"]["time_ratio"] > 0
    st = res["streaming"]                                            # new sentences, paced and in a burst
    assert st["first_chunk_sentences"] == 2 * bench.QUICK_SENTENCES and 0 < st["first_chunk_ms"] <= st["first_chunk_max_ms"]
    assert st["burst_sentences"] == bench.QUICK_SENTENCES and st["word_feeds"] > 0 and st["realtime_factor"] > 0
    sv = res["serve"]                                                # the real server, on loopback
    assert sv["ws_first_chunk_ms"] > 0 and sv["ws_first_chunk_sentences"] == bench_serve.QUICK_STREAMS and sv["ws_burst_first_chunk_ms"] > 0
    assert sv["load"]["requests"] > 0 and sv["load"]["errors"] == 0
    assert sv["load"]["p50_s"] <= sv["load"]["p99_s"] and sv["load"]["rss_before_mb"] > 0
    # warm and first bag are both measured; which is faster is the bench's figure, not a unit test's
    assert res["ros2"]["bag_ms"] > 0 and res["ros2"]["first_bag_ms"] > 0 and res["ros2"]["points"] > 0
    names = [t["target"] for t in res["targets"]]
    assert len(names) == len(bench.TARGETS) + 1
    for t in res["targets"]:
        assert t["met"] in (True, False) or t["note"]                  # measured, or why not
