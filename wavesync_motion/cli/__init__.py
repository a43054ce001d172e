"""The ``wavesync`` command line: argument parsing only, each subcommand calls the API.

Subcommands live in this package, one module each, exposing
``register(subparsers)``; the module adds its parser and sets ``func`` to a callable
``func(args) -> int`` (the exit code). Exit codes: 0 success; 1 the outputs were
written but their audit failed (``say``, ``schedule``, ``audit``); 2 a user error
(:class:`WavesyncError`: bad input, bad profile, infeasible gesture); 3 an I/O error
while writing (disk full, read-only filesystem, permissions: :class:`OutputError`);
130 interrupted. Errors are one line on stderr, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from .. import __version__
from .._errors import OutputError, WavesyncError

#: Subcommand modules of this package, in ``--help`` order.
COMMANDS = ("say", "speak", "retarget", "schedule", "preview", "export", "audit", "evaluate", "serve")

EXIT_USER_ERROR = 2
EXIT_IO_ERROR = 3


def build_parser() -> argparse.ArgumentParser:
    """The ``wavesync`` parser with one subparser per module of :data:`COMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="wavesync",
        description="Humanoid robots that gesture in time with their speech (WaveSync): speak a text with "
                    "synchronized gestures, or run one stage of the pipeline.",
        epilog="Start with: wavesync say \"Hello everyone, welcome to our research space.\" --out out/hello",
        allow_abbrev=False)
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    parser.add_argument("--version", action="version", version=f"wavesync-motion {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"wavesync_motion.cli.{name}").register(sub)
    for command in sub.choices.values():   # an option is spelt out: no prefix stands in for it
        command.allow_abbrev = False
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``wavesync``; returns the exit code (2 for user errors, 130 when interrupted)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USER_ERROR
    try:
        return int(args.func(args) or 0)
    except OutputError as exc:
        print(f"wavesync {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_IO_ERROR
    except WavesyncError as exc:
        print(f"wavesync {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except OSError as exc:           # an I/O error no writer turned into an OutputError
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"wavesync {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_IO_ERROR
    except KeyboardInterrupt:
        print(f"wavesync {args.command}: interrupted", file=sys.stderr)
        return 130
