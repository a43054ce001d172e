"""Figures of the algorithms' results: ``pulses.png`` (the schedule), ``siw.png``
(the Semantic Importance Wave), the audit's per-joint plots, the evaluation's
jerk figure (the paper's Fig. 4) and its side-by-side timelines of two modes.

The algorithms (:mod:`~.wavefront`, :mod:`~.siw`) compute numbers only; this module
draws them. matplotlib is imported inside each function (it is heavy and only needed
when a figure is written). Images are written atomically.
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError
from .._io import atomic_path
from ..checks.metrics import jerk
from ..planning.pulses import crossover_time, pulse
from ..planning.schedule_types import Plan
from ..planning.siw import SIW

__all__ = ["MAX_FIGURE_WIDTH_IN", "MAX_LEGEND_ENTRIES", "MAX_PLOT_POINTS", "plot_jerk", "plot_joints",
           "plot_pulses", "plot_siw", "plot_timelines"]

#: Widest timeline figure [in] (a long dialogue is drawn compressed, not as a
#: metres-wide image).
MAX_FIGURE_WIDTH_IN = 40.0
#: Most points of a drawn curve (a long dialogue gets a coarser time grid).
MAX_PLOT_POINTS = 40_000
#: Gestures beyond which the pulses plot has no legend.
MAX_LEGEND_ENTRIES = 24
#: Most word labels on the SIW plot's time axis.
MAX_WORD_LABELS = 150


def plot_pulses(plan: Plan, path: str | os.PathLike, siw_t_s: np.ndarray | None = None,
                siw_s: np.ndarray | None = None, dt_s: float = 0.005, title: str | None = None) -> None:
    """Write ``pulses.png``: the SIW, the pulses, crossovers, compressions and delays.

    Args:
        plan: the schedule.
        path: output image path (written atomically).
        siw_t_s, siw_s: an SIW to draw, shape (T,) each; default: the plan's own
            normalized s(t) on a ``dt_s`` grid.
        dt_s: grid step in [s] of the drawn curves.
        title: figure title.

    Drawn: s(t) (grey), each scheduled pulse (solid), its nominal uncompressed
    pulse around the same peak (dashed, only where compressed), targets (dotted
    verticals), the playing windows crossover_in..crossover_out (thick bar at the
    bottom), crossover points (dots) and inserted pauses (shaded).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    g = plan.gestures
    t_lo = min([w.start_s for w in plan.words] + [x.start_s for x in g]) - 0.2
    t_hi = max([w.end_s for w in plan.words] + [x.end_s for x in g]) + 0.2
    dt_s = max(dt_s, (t_hi - t_lo) / MAX_PLOT_POINTS)      # a long dialogue: a coarser grid, same memory
    t = np.arange(t_lo, t_hi, dt_s)
    if siw_t_s is None or siw_s is None:
        siw_t_s, siw_s = t, plan.siw(t)
    fig, ax = plt.subplots(figsize=(min(MAX_FIGURE_WIDTH_IN, max(6.0, 1.2 * (t_hi - t_lo))), 3.6))
    siw_fill = ax.fill_between(siw_t_s, siw_s, color="0.85", label="SIW s(t)")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for pz in plan.pauses:
        w0 = plan.words[pz.word_index].start_s
        ax.axvspan(w0 - pz.delay_s, w0, color="tab:red", alpha=0.12, lw=0)
        ax.text(w0 - pz.delay_s / 2, 1.08, f"+{pz.delay_s * 1e3:.0f} ms", ha="center", fontsize=7, color="tab:red")
    # one collection per kind of line (a long dialogue has hundreds of gestures)
    solid, dashed, bars, color_of, dashed_colors = [], [], [], [], []
    for x in g:
        c = colors[x.index % len(colors)]
        lo, hi = np.searchsorted(t, [x.peak_s - x.nominal_duration_s, x.peak_s + x.nominal_duration_s])
        ts = t[max(0, lo - 1):hi + 1]                       # each pulse on its own support only
        solid.append(np.column_stack([ts, pulse(ts, x.peak_s, x.duration_s, x.stroke_phase)]))
        color_of.append(c)
        if x.duration_s < x.nominal_duration_s - 1e-6:
            dashed.append(np.column_stack([ts, pulse(ts, x.peak_s, x.nominal_duration_s, x.stroke_phase)]))
            dashed_colors.append(c)
        bars.append([(x.crossover_in_s, -0.06), (x.crossover_out_s, -0.06)])
    ax.add_collection(LineCollection(solid, colors=color_of, linewidths=1.5))
    ax.add_collection(LineCollection(dashed, colors=dashed_colors, linewidths=0.8, linestyles="--"))
    ax.add_collection(LineCollection(bars, colors=color_of, linewidths=4, capstyle="butt"))
    ax.vlines([x.target_s for x in g], -0.12, 1.18, colors=color_of, lw=0.8, linestyles=":")
    handles = [Line2D([], [], color=c, lw=1.5, label=f"{x.index}:{x.label} tau={x.tau:.2f}")
               for x, c in zip(g, color_of)] if len(g) <= MAX_LEGEND_ENTRIES else []
    overlapping = [(a, b) for a, b in zip(g[:-1], g[1:]) if a.end_s > b.start_s]
    cross = [crossover_time(a.peak_s, a.fall_s, b.peak_s, b.rise_s) for a, b in overlapping]
    heights = [float(pulse(np.array([tx]), b.peak_s, b.duration_s, b.stroke_phase)[0])
               for tx, (_, b) in zip(cross, overlapping)]
    if cross:
        ax.plot(cross, heights, "k.", ms=5)
    ax.axhline(plan.params.rho_C, color="0.4", lw=0.6, ls="-.")
    ax.vlines([w.start_s for w in plan.words], -0.12, 1.18, color="0.7", lw=0.3)
    ax.set_xlim(t_lo, t_hi)
    ax.set_ylim(-0.12, 1.18)
    ax.set_xlabel("time [s]")
    ax.set_title(title or f"wavefront ({plan.params.mode}, {plan.params.alignment}), "
                          f"total delay {plan.total_delay_s * 1e3:.0f} ms", fontsize=9)
    if len(g) <= MAX_LEGEND_ENTRIES:
        ax.legend(handles=[siw_fill, *handles], fontsize=6, loc="upper right", ncol=2)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def plot_siw(path: str | os.PathLike, wave: SIW, words: Sequence[str], emphasized: Sequence[int] = (),
             t_max_s: float | None = None, title: str | None = None, dpi: int = 120) -> None:
    """Write a PNG of the wave (``siw.png``): s(t), each s_j(t) dashed, the words on
    the time axis at their centres, emphasized words' peaks marked.

    Args:
        path: output PNG (written atomically).
        wave: the :class:`SIW`.
        words: word labels, shape (n_words,), in the order of ``wave.centers_s``.
        emphasized: indices of emphasized words.
        t_max_s: end of the time axis [s]; default last centre + 3 sigma.
        title: figure title.
        dpi: image resolution [dots per inch].

    Raises:
        InputError: ``words`` does not have one label per word centre.
    """
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    c = wave.centers_s
    if len(words) != len(c):
        raise InputError("plot_siw", "words", f"expected {len(c)} words, got {len(words)}")
    t_end = t_max_s if t_max_s is not None else (float(c.max()) + 3 * wave.sigma_s if len(c) else 1.0)
    t = np.linspace(0.0, t_end, min(MAX_PLOT_POINTS, max(200, int(t_end * 200))))
    fig = Figure(figsize=(max(6.0, min(MAX_FIGURE_WIDTH_IN, 0.9 * t_end + 2)), 3.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    seg = np.asarray(wave.segment_of_word)
    reach = 6.0 * wave.sigma_s
    curves = []
    for j in np.unique(seg):
        cj = c[seg == j]                                  # each segment's curve on its own support only
        lo, hi = np.searchsorted(t, [cj.min() - reach, cj.max() + reach])
        curves.append(np.column_stack([t[lo:hi], wave.segment(int(j), t[lo:hi])]))
    cycle = [p["color"] for p in matplotlib.rcParams["axes.prop_cycle"]]
    ax.add_collection(LineCollection(curves, colors=[cycle[i % len(cycle)] for i in range(len(curves))],
                                     linewidths=0.8, linestyles="--", alpha=0.7))
    ax.plot(t, wave(t), color="k", lw=1.6, label="s(t)")
    marks = np.asarray(list(emphasized), dtype=int)
    if marks.size:
        ax.plot(c[marks], wave(c[marks]), "v", color="crimson", ms=8, ls="none")
    step = max(1, math.ceil(len(c) / MAX_WORD_LABELS))  # a long dialogue: every step-th word is labelled
    ax.set_xticks(c[::step])
    ax.set_xticklabels(list(words)[::step], rotation=60, fontsize=7)
    ax.set_ylim(0, 1.08)
    ax.set_xlim(0, t_end)
    ax.set_ylabel("importance")
    ax.set_title(title or f"Semantic Importance Wave (sigma = {wave.sigma_s:g} s)", fontsize=9)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")


def plot_joints(robot, traces: dict[str, dict[str, Any]], out_dir: Path) -> list[Path]:
    """One PNG per subject: every joint's q(t) with its limits (violations in red)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    n = robot.n_joints
    cols = 4
    rows = math.ceil(n / cols)
    for subject, tr in traces.items():
        if not tr or "t" not in tr:
            continue
        t, q = tr["t"], tr["q"]
        fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.2 * rows), sharex=True, squeeze=False)
        for j in range(rows * cols):
            ax = axes[j // cols][j % cols]
            if j >= n:
                ax.axis("off")
                continue
            ax.plot(t, q[:, j], lw=1.0)
            ax.axhline(robot.lower[j], color="k", ls="--", lw=0.6)
            ax.axhline(robot.upper[j], color="k", ls="--", lw=0.6)
            bad = (q[:, j] < robot.lower[j]) | (q[:, j] > robot.upper[j])
            if bad.any():
                ax.plot(t[bad], q[bad, j], "r.", ms=3)
            ax.set_title(robot.joint_names[j], fontsize=7)
            ax.tick_params(labelsize=6)
        fig.suptitle(f"{subject}: {tr.get('case', '')} [rad] vs t [s]", fontsize=9)
        fig.tight_layout()
        path = out_dir / f"{subject}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    return written


def plot_jerk(series: Sequence[tuple[str, dict[str, Any] | None]], path: Path, scenario: str = "S1") -> Path:
    """Fig. 4: J(t) of each mode's run of one scenario.

    Args:
        series: ``(legend name, runs)`` per mode, ``runs`` mapping scenario ids to the
            evaluation's run records (``trajectory``, ``jerk_rms``) or None (not run).
        path: the PNG (written atomically).
        scenario: which scenario to draw.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3))
    colors = ("C0", "C2", "C3", "C1", "C4")
    for (name, runs), color in zip(series, colors):
        r = (runs or {}).get(scenario)
        if r is None or "error" in r:
            ax.plot([], [], color=color, label=f"{name}: {'not run' if r is None else 'failed'}")
            continue
        t, q = r["trajectory"]
        ax.plot(t, jerk(t, q), color=color, lw=1.0, label=f"{name} (RMS {r['jerk_rms']:.1f})")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("J(t) [rad/s$^3$]")
    ax.set_title(f"Joint jerk magnitude, scenario {scenario}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return path


def plot_timelines(results: Sequence[tuple[str, Any]], path: str | os.PathLike, title: str = "") -> Path:
    """Both modes' timelines of one dialogue, one row each: the words (with the
    inserted silence shaded), each played gesture's window, its stroke and its target,
    and the requested gestures that were dropped or replaced.

    Args:
        results: ``(name, DialogueResult)`` per row.
        path: the PNG (written atomically).
        title: figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_hi = max(max(r.trajectory.t[-1], r.plan.words[-1].end_s if r.plan.words else 0.0) for _, r in results) + 0.2
    fig, axes = plt.subplots(len(results), 1, figsize=(max(7.0, 1.1 * t_hi), 1.9 * len(results)), sharex=True,
                             squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (name, r) in zip(axes[:, 0], results):
        plan = r.plan
        for w in plan.words:
            ax.add_patch(plt.Rectangle((w.start_s, 0.0), w.end_s - w.start_s, 0.35, color="0.85", lw=0))
        for wd, w in zip(r.timings.words, plan.words):
            ax.text(0.5 * (w.start_s + w.end_s), 0.17, wd.text, ha="center", va="center", fontsize=6, rotation=90)
        silence = 0.0
        for pz in plan.pauses:
            w0 = plan.words[pz.word_index].start_s
            silence += pz.delay_s
            ax.axvspan(w0 - pz.delay_s, w0, ymax=0.4, color="tab:red", alpha=0.35, lw=0)
        for g, win in zip(plan.gestures, r.composition.windows):
            c = colors[g.segment % len(colors)]
            if win is not None:
                ax.plot(win, [0.6, 0.6], color=c, lw=5, solid_capstyle="butt")
            ax.plot([g.peak_s], [0.6], "kv", ms=5)
            ax.plot([g.target_s, g.target_s], [0.35, 0.75], color=c, lw=0.8, ls=":")
            ax.text(g.peak_s, 0.8, g.label, ha="center", fontsize=7, color=c)
        for b in r.composition.blends:
            ax.plot([b.t0_s, b.t1_s], [0.6, 0.6], color="0.5", lw=1.5)
        dropped = ", ".join(f"{d.label} {d.action}" for d in plan.dropped)
        audio_s = len(r.audio) / r.sample_rate if r.audio is not None and r.sample_rate else t_hi
        ax.set_title(f"{name}: {len(plan.gestures)} gestures, silence {1e3 * silence:.0f} ms "
                     f"({100 * silence / audio_s:.1f} % of the audio)" + (f"; {dropped}" if dropped else ""),
                     fontsize=8, loc="left")
        ax.set_ylim(-0.05, 1.0)
        ax.set_yticks([])
    axes[-1, 0].set_xlim(0.0, t_hi)
    axes[-1, 0].set_xlabel("time [s] (final timeline: speech and motion share it)")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return Path(path)
