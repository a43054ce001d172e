"""What the subcommand modules of :mod:`wavesync_motion.cli` share: the ``tools/`` entry point.

Shared option vocabulary: ``--rate-hz`` is a control rate in Hz, ``--rate-wpm`` a
speaking rate in words per minute. Options are never accepted abbreviated (a removed
option would otherwise live on as a prefix of another, as ``--rate`` of ``--rate-wpm``).
"""
from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence


def script_main(name: str, doc: str | None, add_arguments: Callable[[argparse.ArgumentParser], None],
                run: Callable[[argparse.Namespace], int], argv: Sequence[str] | None = None) -> int:
    """The ``main`` of a script in ``tools/`` that does what a ``wavesync`` subcommand does.

    Args:
        name: the name in error messages (``"audit"``).
        doc: the module docstring (its first line is the description).
        add_arguments: adds the subcommand's options to a parser.
        run: runs the parsed arguments; returns the exit code.
        argv: the arguments (default ``sys.argv[1:]``).

    Returns:
        the exit code: ``run``'s, or 2 for a user error (one line on stderr).
    """
    from .._errors import WavesyncError

    ap = argparse.ArgumentParser(description=(doc or "").splitlines()[0] if doc else None, allow_abbrev=False)
    add_arguments(ap)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    try:
        return run(args)
    except WavesyncError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
