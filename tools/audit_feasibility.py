"""Audit the kinematic feasibility of gesture clips, libraries and schedules.

    python tools/audit_feasibility.py (LIBRARY_DIR | OUT_DIR | CLIP.npz | CLIP.json)
                                      [--robot g1] [--json FILE] [--plots DIR]

The same as ``wavesync audit``; the checks are in :mod:`wavesync_motion.checks.audit`, the tables in
:mod:`wavesync_motion.checks.audit_report`.
"""
from __future__ import annotations

from wavesync_motion.cli.audit import main

if __name__ == "__main__":
    raise SystemExit(main())
