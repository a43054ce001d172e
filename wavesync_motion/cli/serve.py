"""``wavesync serve``: a local HTTP + WebSocket service for live dialogue.

``POST /say`` plans a text or a script (as ``wavesync say`` does), ``WS /stream``
turns text fragments into committed chunks of speech and motion, ``GET /health``
and ``GET /robots`` report the state. The robot and its library are loaded once.
Loopback only unless ``--allow-remote``, which needs ``--token``; the protocol and
the security model are in docs/serve.md.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

TOKEN_ENV = "WAVESYNC_SERVE_TOKEN"
"""The environment variable read when ``--token`` is not given (keeps the token out of ``ps``)."""


def register(sub: argparse._SubParsersAction) -> None:
    from ..live.binding import DEFAULT_HOST, DEFAULT_PORT
    from ..live.service import KEEP_OUTPUTS, MAX_PENDING  # light: aiohttp loads on use

    p = sub.add_parser("serve", help="a local HTTP + WebSocket service (POST /say, WS /stream)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address to listen on (default: {DEFAULT_HOST}, loopback)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"TCP port; 0 picks a free one "
                                                                 f"(default: {DEFAULT_PORT})")
    p.add_argument("--robot", default="g1", help="robot name or profile .toml path (default: g1)")
    p.add_argument("--library", type=Path, default=None, help="gesture library folder (default: the robot's)")
    p.add_argument("--token", default=None,
                   help=f"bearer token every request must carry (or {TOKEN_ENV}); needed with --allow-remote")
    p.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --host (needs a token)")
    p.add_argument("--keep", type=int, default=KEEP_OUTPUTS, metavar="N",
                   help=f"/say output folders kept; the oldest is removed (default: {KEEP_OUTPUTS})")
    p.add_argument("--max-pending", type=int, default=MAX_PENDING, metavar="N",
                   help=f"/say jobs admitted at once, running or queued; more get a 503 (default: {MAX_PENDING})")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .._errors import InputError

    if not 0 <= args.port <= 65535:
        raise InputError("--port", "", f"expected a port in [0, 65535], got {args.port}")
    token = args.token if args.token is not None else os.environ.get(TOKEN_ENV) or None
    try:
        from ..live import service
    except ImportError as exc:
        raise InputError("serve", "", f"the service needs aiohttp ({exc}): pip install 'wavesync-motion[serve]'") \
            from None
    from ..live.binding import check_bind

    check_bind(args.host, args.allow_remote, token)   # before the slow load
    from ..pipeline.plan import load_library
    from ..robot_model.model import Robot

    robot = Robot.load(args.robot)
    library = load_library(robot, args.library)
    svc = service.Service(robot, library, token=token, keep_outputs=args.keep, max_pending=args.max_pending)

    def ready(host: str, port: int) -> None:
        shown = f"[{host}]" if ":" in host else host
        print(f"wavesync serve: {robot.name} on http://{shown}:{port} (POST /say, WS /stream, GET /health, "
              f"GET /robots){'; token required' if token else ''}", flush=True)

    try:
        service.run(svc, args.host, args.port, ready=ready)
    finally:
        svc.close()
    print("wavesync serve: stopped", file=sys.stderr)
    return 0
