"""How far library builds under different OpenBLAS kernels differ.

    python tools/bench_determinism.py [--robot g1] [--cores Haswell Sandybridge SkylakeX]

Builds the library once per kernel (``OPENBLAS_CORETYPE``, each in its own process,
into a temporary folder) and prints, against the first kernel's build, the largest
difference of: keyframes [rad], DMP rollout positions [rad], velocities [rad/s] and
accelerations [rad/s^2] at 200 Hz, durations [s], and forcing weights (absolute and
relative to the clip's largest weight); then whether ``compare_libraries`` accepts
each build. The figures in docs/determinism.md come from this script.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from wavesync_motion.gestures.dmp import DMP
from wavesync_motion.gestures.staleness import compare_libraries
from wavesync_motion.gestures.store import GestureLibrary

ROOT = Path(__file__).resolve().parents[1]
DURATIONS = ("nominal_duration_s", "topp_min_duration_s", "uniform_min_duration_s", "demo_duration_s")


def build(robot: str, core: str, out: Path) -> None:
    env = {**os.environ, "OPENBLAS_CORETYPE": core}
    subprocess.run([sys.executable, str(ROOT / "tools" / "build_library.py"), "--robot", robot, "--out", str(out),
                    "--allow-rejects", "--no-progress", "--jobs", "2"], env=env, check=True,
                   stdout=subprocess.DEVNULL)


def differences(a: Path, b: Path) -> dict[str, float]:
    worst = {k: 0.0 for k in ("keyframes_rad", "q_rad", "qd_rad_s", "qdd_rad_s2", "durations_s", "weights_abs",
                              "weights_rel")}
    for f in sorted(a.glob("*.json")):
        if f.name == "manifest.json":
            continue
        ra, rb = json.loads(f.read_text()), json.loads((b / f.name).read_text())
        worst["keyframes_rad"] = max(worst["keyframes_rad"],
                                     float(np.abs(np.subtract(ra["keyframes"], rb["keyframes"])).max()))
        worst["durations_s"] = max(worst["durations_s"], *(abs(ra[k] - rb[k]) for k in DURATIONS))
        da, db = DMP.from_dict(ra["dmp"]), DMP.from_dict(rb["dmp"])
        wa, wb = da.weights, db.weights
        worst["weights_abs"] = max(worst["weights_abs"], float(np.abs(wa - wb).max()))
        worst["weights_rel"] = max(worst["weights_rel"], float(np.abs(wa - wb).max() / np.abs(wa).max()))
        t = np.linspace(0.0, min(da.duration_s, db.duration_s), 1 + int(200 * da.duration_s))
        pa, pb = da.rollout(t), db.rollout(t)
        for key, x, y in (("q_rad", pa.q, pb.q), ("qd_rad_s", pa.qd, pb.qd), ("qdd_rad_s2", pa.qdd, pb.qdd)):
            worst[key] = max(worst[key], float(np.abs(x - y).max()))
    return worst


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default="g1")
    p.add_argument("--cores", nargs="+", default=["Haswell", "Sandybridge", "SkylakeX"])
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folders = {}
        for core in args.cores:
            folders[core] = Path(tmp) / core
            build(args.robot, core, folders[core])
        ref = args.cores[0]
        committed = ROOT / "library" / args.robot
        rows = {}
        for core in args.cores[1:]:
            rows[f"{core} vs {ref}"] = differences(folders[ref], folders[core])
        for core in args.cores:
            rows[f"committed vs {core}"] = differences(committed, folders[core])
        keys = list(next(iter(rows.values())))
        print(f"{'':28}" + "".join(f"{k:>14}" for k in keys) + f"{'accepted':>10}")
        for name, row in rows.items():
            other = name.split(" vs ")[1]
            base = committed if name.startswith("committed") else folders[ref]
            ok = not compare_libraries(GestureLibrary.load(base), GestureLibrary.load(folders[other]))
            print(f"{name:28}" + "".join(f"{row[k]:>14.2e}" for k in keys) + f"{str(ok):>10}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
