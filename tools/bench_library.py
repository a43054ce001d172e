"""Benchmark: a full G1 library build (all demonstrations, process pool, files written).

Measures the wall time of ``build_library("g1")`` + ``save`` into a temporary
folder, as ``tools/build_library.py`` runs it (a fresh pool whose workers each build
their Retargeter), and checks the result against the committed ``library/g1``
manifest. Target: < 60 s on the project machine.

Usage: ``python tools/bench_library.py [--quick] [--jobs N]`` prints JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from wavesync_motion import _paths
from wavesync_motion.gestures.build import build_library
from wavesync_motion.gestures.store import MANIFEST

TARGET_S = 60.0
REPEATS = 3


def _one_build(robot: str, jobs: int | None) -> tuple[float, dict[str, Any]]:
    t0 = time.perf_counter()
    result = build_library(robot, jobs=jobs)
    with tempfile.TemporaryDirectory() as tmp:
        result.library.save(tmp)
        elapsed = time.perf_counter() - t0
        manifest = (Path(tmp) / MANIFEST).read_text(encoding="utf-8")
    committed = _paths.data_dir("library") / robot / MANIFEST
    same = committed.is_file() and committed.read_text(encoding="utf-8") == manifest
    fps = [t["ik_frames_per_s"] for t in result.timings.values() if "ik_frames_per_s" in t]
    return elapsed, {"clips": len(result.library), "rejected": len(result.rejections),
                     "matches_committed": same, "median_ik_frames_per_s": statistics.median(fps) if fps else None}


def run(quick: bool = False, robot: str = "g1", jobs: int | None = None) -> dict[str, Any]:
    """Full build time [s] of ``robot``'s library (median of :data:`REPEATS` unless ``quick``)."""
    times, info = [], {}
    for _ in range(1 if quick else REPEATS):
        elapsed, info = _one_build(robot, jobs)
        times.append(elapsed)
    build_s = statistics.median(times)
    return {"quick": quick, "robot": robot, "jobs": jobs or os.cpu_count(), "build_s": build_s,
            "build_s_all": times, "target_s": TARGET_S, "meets_target": build_s < TARGET_S, **info}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="one build instead of the median of three")
    p.add_argument("--robot", default="g1")
    p.add_argument("--jobs", type=int, default=None)
    args = p.parse_args(argv)
    print(json.dumps(run(args.quick, args.robot, args.jobs), indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
