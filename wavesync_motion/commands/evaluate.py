"""``wavesync evaluate [--annotations FILE] [--out DIR] [--quick]``: the paper's objective evaluation."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="the paper's evaluation: PAM, HbS and jerk on the five scenes",
                       description="Run S1-S5 in the four modes and both alignments; print Table-2-style tables "
                                   "and write results.json and jerk.png.")
    add_arguments(p)
    p.set_defaults(func=run)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The evaluation's command-line options (shared by ``wavesync evaluate`` and ``tools/evaluate.py``)."""
    ap.add_argument("--annotations", type=Path, default=None, help="human press times (JSON, see above)")
    ap.add_argument("--out", type=Path, default=Path("out/evaluation"), help="output folder")
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--library", type=Path, default=None, help="library folder (default: the shipped one)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenarios", type=Path, default=None, help="folder with s*.json (default: scenarios/)")
    ap.add_argument("--trim", type=float, default=None, help="consensus trim fraction (default: metrics.DEFAULT_TRIM)")
    ap.add_argument("--quick", action="store_true", help="S1 and S5, stroke alignment only (smoke test)")


def run(args: argparse.Namespace) -> int:
    from ..evaluation import run as evaluation_run

    return evaluation_run(args)
