"""Objective evaluation of the paper's Sec. 4.2: PAM, HbS (Table 2) and jerk (Fig. 4).

    python tools/evaluate.py [--annotations FILE] [--out DIR] [--robot g1] [--seed 0]
                             [--scenarios DIR] [--trim 0.1] [--quick]

The same as ``wavesync evaluate``; the evaluation is in :mod:`wavesync_motion.checks.evaluation`.
"""
from __future__ import annotations

from wavesync_motion.cli.evaluate import main

if __name__ == "__main__":
    raise SystemExit(main())
