"""Audit the kinematic feasibility of gesture clips, libraries and schedules.

    wavesync audit (LIBRARY_DIR | OUT_DIR | CLIP.json | CLIP.npz) [--robot g1] [--json FILE] [--plots DIR]

The checks are in :mod:`wavesync_motion.checks.audit`, the tables and the summary in
:mod:`wavesync_motion.checks.audit_report`; this module parses the options and prints.
"""
from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

from .._errors import InputError
from ._common import script_main


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("audit", help="audit the feasibility of a library, a schedule output or a robot clip",
                       description="Check joint limits, velocity/acceleration ratios, TOPP-RA bounds, "
                                   "self-collision distances and the crossover/compression rules. "
                                   "Exit code 1 when anything is violated.")
    add_arguments(p)
    p.set_defaults(func=run)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The audit's command-line options (shared by ``wavesync audit`` and ``tools/audit_feasibility.py``)."""
    from ..planning.schedule_types import DEFAULT_RHO_D  # light: the scheduler is numbers only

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


def run(a: argparse.Namespace) -> int:
    """Run the audit for parsed arguments: print the table, write JSON/plots; exit code
    1 when anything is violated. User errors propagate as :class:`~._errors.WavesyncError`."""
    # the checks load TOPP-RA, Pinocchio and matplotlib: imported here, so that ``wavesync``
    # starts without them
    from .._io import write_text_atomic
    from ..checks.audit import audit
    from ..checks.audit_report import EXCURSION_ROWS, TABLE_ROWS, excursion_table, summary, table, to_json
    from ..outputs.plots import plot_joints

    try:
        res = audit(a.target, a.robot, rho_D=a.rho_d, emotions=not a.no_emotions, collisions=not a.no_collisions)
    except FileNotFoundError as exc:
        raise InputError(str(exc.filename or a.target), "", "not found") from None
    except (KeyError, json.JSONDecodeError) as exc:
        raise InputError(str(a.target), str(exc), "malformed input") from None
    print(f"{res['kind']} {res['target']} on {res['robot'].name}")
    print(table(res["findings"], per_subject_worst=res["kind"] == "library" and not a.all,
                max_rows=None if a.all else TABLE_ROWS))
    if res["kind"] == "clip":
        print()
        print(excursion_table(res["excursions"], max_rows=None if a.all else EXCURSION_ROWS))
    print(f"\n{summary(res)}")
    if a.json_path:
        write_text_atomic(Path(a.json_path), json.dumps(to_json(res), indent=1) + "\n")
    if a.plots:
        for path in plot_joints(res["robot"], res["traces"], Path(a.plots)):
            print(f"plot: {path}")
    return 1 if res["violations"] else 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python tools/audit_feasibility.py``: the same as ``wavesync audit``."""
    return script_main("audit", __doc__, add_arguments, run, argv)
