"""``wavesync evaluate [--annotations FILE] [--out DIR] [--quick]``: the paper's objective evaluation."""
from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="the paper's evaluation: PAM, HbS and jerk on the five scenes",
                       description="Run S1-S5 in the four modes and both alignments; print Table-2-style tables "
                                   "and write results.json and jerk.png.")
    from ..evaluation import add_arguments

    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..evaluation import run as evaluation_run

    return evaluation_run(args)
