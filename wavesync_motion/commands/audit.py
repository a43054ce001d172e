"""``wavesync audit (LIBRARY_DIR | OUT_DIR | CLIP.json | CLIP.npz) [--robot g1] [--json FILE] [--plots DIR]``."""
from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("audit", help="audit the feasibility of a library, a schedule output or a robot clip",
                       description="Check joint limits, velocity/acceleration ratios, TOPP-RA bounds, "
                                   "self-collision distances and the crossover/compression rules. "
                                   "Exit code 1 when anything is violated.")
    add_arguments(p)
    p.set_defaults(func=run)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The audit's command-line options (shared by ``wavesync audit`` and ``tools/audit_feasibility.py``)."""
    from ..wavefront import DEFAULT_RHO_D  # light: the scheduler is numbers only

    ap.add_argument("target", help="LIBRARY_DIR, OUT_DIR (schedule.json + trajectory.npz), CLIP.json or CLIP.npz")
    ap.add_argument("--robot", default=None, help="robot profile (default: the one the target names, else g1)")
    ap.add_argument("--json", dest="json_path", default=None, help="write every finding to this JSON file")
    ap.add_argument("--plots", default=None, help="write per-joint plots (PNG) into this folder")
    ap.add_argument("--rho-d", type=float, default=DEFAULT_RHO_D, help="maximum compression ratio rho_D (Eq. 7)")
    ap.add_argument("--no-emotions", action="store_true", help="library: identity and max amplitude only")
    ap.add_argument("--no-collisions", action="store_true", help="skip the self-collision distances")
    ap.add_argument("--all", action="store_true",
                    help="print every row (library: every case, not the worst per check); "
                         "default: the worst rows, one screen")


def run(args: argparse.Namespace) -> int:
    from ..audit import run as audit_run

    return audit_run(args)
