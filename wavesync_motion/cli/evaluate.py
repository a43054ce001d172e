"""Objective evaluation of the paper's Sec. 4.2: PAM, HbS (Table 2) and jerk (Fig. 4).

    wavesync evaluate [--annotations FILE] [--out DIR] [--robot g1] [--seed 0] [--scenarios DIR] [--quick]

The evaluation is in :mod:`wavesync_motion.checks.evaluation`; this module parses the options and prints.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from .._errors import InputError
from ._common import script_main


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


def run(a: argparse.Namespace) -> int:
    """Run the evaluation for parsed arguments and print its tables."""
    from ..checks.evaluation import evaluate  # the whole pipeline: imported here, not at ``wavesync`` start

    try:
        res = evaluate(a.out, a.annotations, robot_name=a.robot, seed=a.seed, scenarios_dir=a.scenarios,
                       trim=a.trim, quick=a.quick, library_dir=a.library)
    except OSError as exc:
        raise InputError(str(exc.filename or a.out), "", exc.strerror or str(exc)) from None
    print(res["text"])
    print("\nwrote " + ", ".join(res["files"]))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python tools/evaluate.py``: the same as ``wavesync evaluate``."""
    return script_main("evaluate", __doc__, add_arguments, run, argv)
