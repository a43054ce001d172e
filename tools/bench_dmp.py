"""Benchmark: our DMP fit + rollout against movement_primitives on the same clip.

A smooth synthetic gesture (3 s at 30 fps, 17 joints: rest -> raised pose with a
beat -> rest) is fitted and rolled out at the demonstration's frames by both
libraries in the same process, interleaved, with the same number of basis
functions per joint. Reported: median wall times, reproduction errors (worst and
median joint RMS as a fraction of the joint's range of motion), the speed ratio,
and the cold first call (which builds our cached basis responses).

Usage: ``python tools/bench_dmp.py [--quick]`` prints JSON.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from wavesync_motion.gestures.dmp import DEFAULT_N_BASIS, DMP
from wavesync_motion.gestures.dmp_basis import phase_basis

N_JOINTS = 17
DURATION_S = 3.0
FPS = 30.0
SEED = 0


def gesture_clip(n_joints: int = N_JOINTS, duration_s: float = DURATION_S, fps: float = FPS,
                 seed: int = SEED) -> tuple[np.ndarray, float]:
    """Smooth gesture-like clip, shape (n_frames, n_joints) in [rad], and its period [s]."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration_s * fps)) + 1) / fps
    envelope = np.sin(np.pi * t / duration_s) ** 2
    rest = rng.uniform(-0.5, 0.5, n_joints)
    raise_amp = rng.uniform(-0.6, 0.6, n_joints)
    beat_amp = rng.uniform(-0.3, 0.3, n_joints)
    t_stroke = rng.uniform(0.35, 0.55) * duration_s
    width = 0.1 * duration_s
    beat = -(t - t_stroke) / width * np.exp(-0.5 * ((t - t_stroke) / width) ** 2)
    return rest + envelope[:, None] * raise_amp + (beat * envelope)[:, None] * beat_amp, 1.0 / fps


def _errors(q: np.ndarray, Y: np.ndarray) -> dict[str, float]:
    rms = np.sqrt(np.mean((q - Y) ** 2, axis=0))
    rel = rms / np.ptp(Y, axis=0)
    return {"max_rel_rms": float(rel.max()), "median_rel_rms": float(np.median(rel))}


def _ours(Y: np.ndarray, dt: float, t: np.ndarray, n_basis: int, method: str = "lstsq") -> np.ndarray:
    return DMP.fit(Y, dt, n_basis=n_basis, method=method).rollout(t, derivatives=False).q


def _theirs(Y: np.ndarray, dt: float, t: np.ndarray, n_basis: int) -> np.ndarray:
    from movement_primitives.dmp import DMP as MPDMP

    dmp = MPDMP(Y.shape[1], execution_time=float(t[-1]), dt=dt, n_weights_per_dim=n_basis)
    dmp.imitate(t, Y)
    dmp.configure(start_y=Y[0], goal_y=Y[-1])
    return dmp.open_loop()[1]


def _timed(fn) -> tuple[float, np.ndarray]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def run(quick: bool = False) -> dict:
    """Run the benchmark; returns a JSON-able dict (times in [ms])."""
    repeats = 15 if quick else 150
    Y, dt = gesture_clip()
    t = np.arange(Y.shape[0]) * dt
    n_basis = DEFAULT_N_BASIS

    phase_basis.cache_clear()
    cold_s, _ = _timed(lambda: _ours(Y, dt, t, n_basis))
    _theirs(Y, dt, t, n_basis)  # warm-up (imports)

    ours, theirs, ours_100hz = [], [], []
    q_ours = q_theirs = None
    dmp = DMP.fit(Y, dt, n_basis=n_basis)
    for _ in range(repeats):  # interleaved, so machine load hits both alike
        s, q_ours = _timed(lambda: _ours(Y, dt, t, n_basis))
        ours.append(s)
        s, q_theirs = _timed(lambda: _theirs(Y, dt, t, n_basis))
        theirs.append(s)
        s, _ = _timed(lambda: dmp.rollout(rate_hz=100.0, tau=0.67))
        ours_100hz.append(s)
    n = min(len(q_theirs), len(Y))
    med_ours, med_theirs = statistics.median(ours), statistics.median(theirs)

    lwr = {str(k): _errors(_ours(Y, dt, t, k, "lwr"), Y)["max_rel_rms"] for k in (n_basis, 120)}
    theirs_default = _errors(_theirs(Y, dt, t, 10)[:n], Y[:n])["max_rel_rms"]
    return {
        "clip": {"n_joints": N_JOINTS, "duration_s": DURATION_S, "fps": FPS, "n_frames": int(Y.shape[0]),
                 "seed": SEED},
        "n_basis": n_basis,
        "repeats": repeats,
        "ours": {"median_ms": 1e3 * med_ours, "cold_first_call_ms": 1e3 * cold_s, **_errors(q_ours, Y)},
        "movement_primitives": {"median_ms": 1e3 * med_theirs, **_errors(q_theirs[:n], Y[:n]),
                                "max_rel_rms_at_default_10_weights": theirs_default},
        "speed_ratio": med_theirs / med_ours,
        "ours_rollout_100hz_with_derivatives_ms": 1e3 * statistics.median(ours_100hz),
        "ours_lwr_max_rel_rms_by_n_basis": lwr,
        "targets_met": {"speed_ratio_ge_10": med_theirs / med_ours >= 10.0,
                        "error_le_movement_primitives": _errors(q_ours, Y)["max_rel_rms"]
                        <= _errors(q_theirs[:n], Y[:n])["max_rel_rms"],
                        "error_le_1_percent": _errors(q_ours, Y)["max_rel_rms"] <= 0.01},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args(argv)
    print(json.dumps(run(quick=args.quick), indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
