"""The audit's report: the findings table, the excursion table, the summary line and the JSON.

By default the output fits one screen (at most :data:`TABLE_ROWS` findings and
:data:`EXCURSION_ROWS` excursion runs, the worst first, then the summary line);
``--all`` prints every row. Violations are counted one way: one per failed check
(per case for library styles), each check over sampled frames saying how many frames
fail it (:func:`summary`).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from .findings import ABLATION, BINDING, OK, VIOLATION, Excursion, Finding

__all__ = ["EXCURSION_ROWS", "SCREEN_LINES", "TABLE_ROWS", "excursion_table", "summary", "table", "to_json",
           "worst_first"]

#: Rows of the findings table and of the excursion table printed by default (the
#: worst first); with the header, the elisions and the summary the default output of
#: any target stays within :data:`SCREEN_LINES` lines. ``--all`` prints every row.
TABLE_ROWS = 25
EXCURSION_ROWS = 20
SCREEN_LINES = 40


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return str(x)
    return f"{x:.4g}"


def table(findings: Sequence[Finding], per_subject_worst: bool, max_rows: int | None = None) -> str:
    """A plain-text table; for libraries one row per (clip, check) with the worst case.

    With ``max_rows``, only the ``max_rows`` most critical rows (:func:`worst_first`)
    are printed, followed by one line saying how many were left out.
    """
    rows = list(findings)
    if per_subject_worst:
        best: dict[tuple[str, str], Finding] = {}
        for f in rows:
            key = (f.subject, f.check)
            cur = best.get(key)
            if cur is None or _worse(f, cur):
                best[key] = f
        rows = list(best.values())
    left_out = 0
    if max_rows is not None and len(rows) > max_rows:
        rows = worst_first(rows)
        left_out, rows = len(rows) - max_rows, rows[:max_rows]
    head = ("subject", "case", "check", "value", "limit", "status", "frames", "where")
    body = [(f.subject, f.case, f.check, _fmt(f.value), _fmt(f.limit), f.status,
             "" if f.frames is None else str(f.frames), f.where) for f in rows]
    widths = [max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths)), "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in body]
    if left_out:
        lines.append(f"... {left_out} more row(s), less critical (--all prints every row)")
    return "\n".join(lines)


def worst_first(findings: Sequence[Finding]) -> list[Finding]:
    """Findings ordered violations first, then binding, ablation, ok; within a status
    by check (in order of first appearance) and, within a check, the worst first
    (:func:`_worse`)."""
    order: dict[str, int] = {}
    for f in findings:
        order.setdefault(f.check, len(order))

    def severity(f: Finding) -> float:
        if not math.isfinite(f.value):
            return -math.inf
        if f.check.startswith(("position_margin", "self_distance")):
            return -f.value
        return f.value / (f.limit or 1)

    return sorted(findings, key=lambda f: (-_RANK[f.status], order[f.check], -severity(f)))


def summary(res: dict[str, Any]) -> str:
    """One line: the violations (failed checks) by check, with the frames they affect.

    ``4 violation(s) (failed checks): position_margin_rad (3 frames), velocity_ratio
    (2 frames), self_distance_m (96 frames), ...; 2 binding, 10 ok``. A check that
    fails in several cases (library styles) is counted once per case: ``velocity_ratio@D0
    x3 (41 frames)``.
    """
    by_check: dict[str, list[Finding]] = {}
    for f in res["findings"]:
        if f.violated:
            by_check.setdefault(f.check, []).append(f)
    parts = []
    for check, fs in by_check.items():
        frames = [f.frames for f in fs if f.frames is not None]
        times = f" x{len(fs)}" if len(fs) > 1 else ""
        parts.append(check + times + (f" ({sum(frames)} frame(s))" if frames else ""))
    n_binding = sum(f.status == BINDING for f in res["findings"])
    n_ok = sum(f.status == OK for f in res["findings"])
    head = f"{res['violations']} violation(s)"
    if parts:
        head += " (failed checks): " + ", ".join(parts)
    return f"{head}; {n_binding} binding, {n_ok} ok of {len(res['findings'])} check(s)"


_RANK = {VIOLATION: 3, BINDING: 2, ABLATION: 1, OK: 0}


def _worse(a: Finding, b: Finding) -> bool:
    """Is ``a`` the more critical of two findings of the same check?"""
    if _RANK[a.status] != _RANK[b.status]:
        return _RANK[a.status] > _RANK[b.status]
    lower_is_worse = a.check.startswith(("position_margin", "self_distance"))
    if not (math.isfinite(a.value) and math.isfinite(b.value)):
        return math.isfinite(b.value)
    return a.value < b.value if lower_is_worse else a.value / (a.limit or 1) > b.value / (b.limit or 1)


def excursion_table(exc: Sequence[Excursion], max_rows: int | None = None) -> str:
    """The excursions (runs of frames), in order; with ``max_rows``, at most that many:
    taken in turn from each kind (position, velocity, acceleration, penetration), the
    longest runs (then the largest excess) of each first, so every kind of failure
    shows, and one line for the ones left out."""
    if not exc:
        return "no limit excursions"
    rows = list(exc)
    left_out = 0
    if max_rows is not None and len(rows) > max_rows:
        by_kind: dict[str, list[Excursion]] = {}
        for e in sorted(rows, key=lambda e: (-(e.last_frame - e.first_frame), -e.worst)):
            by_kind.setdefault(e.kind, []).append(e)
        queues = list(by_kind.values())
        chosen: list[Excursion] = []
        while len(chosen) < max_rows:
            for queue in queues:
                if queue and len(chosen) < max_rows:
                    chosen.append(queue.pop(0))
        kept = {id(e) for e in chosen}
        left_out, rows = len(rows) - len(chosen), [e for e in rows if id(e) in kept]
    lines = [f"{'joint':<28} {'kind':<13} {'frames':<12} {'worst frame':<11} worst"]
    for e in rows:
        lines.append(f"{e.joint:<28} {e.kind:<13} {f'{e.first_frame}-{e.last_frame}':<12} {e.worst_frame:<11} "
                     f"{_fmt(e.worst)}")
    if left_out:
        lines.append(f"... {left_out} more run(s) (--all prints every run)")
    return "\n".join(lines)


def to_json(res: dict[str, Any]) -> dict[str, Any]:
    """The audit as a JSON-ready dict (``--json``): target, kind, robot, ok, findings, excursions."""
    def clean(x):
        return x if isinstance(x, (str, int)) or (isinstance(x, float) and math.isfinite(x)) else \
            (None if isinstance(x, float) else x)

    return {"target": res["target"], "kind": res["kind"], "robot": res["robot"].name,
            "violations": res["violations"], "ok": res["violations"] == 0,
            "findings": [{k: clean(v) for k, v in dataclasses.asdict(f).items()} for f in res["findings"]],
            "excursions": [dataclasses.asdict(e) for e in res["excursions"]]}
