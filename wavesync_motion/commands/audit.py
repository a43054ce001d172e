"""``wavesync audit (LIBRARY_DIR | OUT_DIR | CLIP.json | CLIP.npz) [--robot g1] [--json FILE] [--plots DIR]``."""
from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("audit", help="audit the feasibility of a library, a schedule output or a robot clip",
                       description="Check joint limits, velocity/acceleration ratios, TOPP-RA bounds, "
                                   "self-collision distances and the crossover/compression rules. "
                                   "Exit code 1 when anything is violated.")
    from ..audit import add_arguments

    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..audit import run as audit_run

    return audit_run(args)
