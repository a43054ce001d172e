"""One module per ``wavesync`` subcommand; see :mod:`wavesync_motion.cli`.

Shared option vocabulary: ``--rate-hz`` is a control rate in Hz, ``--rate-wpm`` a
speaking rate in words per minute. :func:`add_deprecated_alias` keeps a retired
option spelling working, hidden from ``--help``, with a warning on stderr.
"""
from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from typing import Any


class _DeprecatedAlias(argparse.Action):
    """Store the value like the replacement option and warn once on stderr."""

    def __init__(self, option_strings: list[str], dest: str, replacement: str = "", **kwargs: Any):
        self.replacement = replacement
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        print(f"{parser.prog}: warning: {option_string} is deprecated and will be removed; "
              f"use {self.replacement}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_deprecated_alias(parser: argparse.ArgumentParser, old: str, new: str, dest: str,
                         type: Callable[[str], Any]) -> None:
    """Accept ``old`` as a hidden alias of the option ``new`` (same ``dest``).

    The alias is not shown in ``--help``, leaves ``new``'s default alone, and prints a
    one-line deprecation warning to stderr when used.
    """
    parser.add_argument(old, dest=dest, type=type, action=_DeprecatedAlias, replacement=new,
                        default=argparse.SUPPRESS, help=argparse.SUPPRESS)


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

    ap = argparse.ArgumentParser(description=(doc or "").splitlines()[0] if doc else None)
    add_arguments(ap)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    try:
        return run(args)
    except WavesyncError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
