"""Where ``wavesync serve`` may listen: loopback by default, another address only on request and with a token.

:func:`check_bind` refuses a bind that would expose the service without protection
(docs/serve.md, the security model); :func:`is_loopback` says which addresses count
as this machine only.
"""
from __future__ import annotations

import ipaddress

from .._errors import InputError

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "check_bind", "is_loopback"]

DEFAULT_HOST = "127.0.0.1"
"""The default address: loopback, reachable from this machine only."""
DEFAULT_PORT = 8765
"""The default TCP port."""
_LOCAL_NAMES = ("localhost",)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) can only be reached from this machine.

    A host name other than ``localhost`` counts as remote: what it resolves to is up to
    the resolver, not to this check.
    """
    if host.lower() in _LOCAL_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_bind(host: str, allow_remote: bool, token: str | None) -> None:
    """Refuse a bind that would expose the service without protection.

    Args:
        host: the address to listen on.
        allow_remote: the explicit ``--allow-remote`` flag.
        token: the bearer token (None: no token).

    Raises:
        InputError: a non-loopback ``host`` without ``allow_remote``, or without a token;
            an empty token.
    """
    if token is not None and not token.strip():
        raise InputError("--token", "", "the token is empty")
    if is_loopback(host):
        return
    if not allow_remote:
        raise InputError("--host", "", f"{host!r} is not a loopback address: other machines could reach the "
                                       "service; pass --allow-remote (and --token) to bind it anyway")
    if token is None:
        raise InputError("--token", "", f"binding {host!r} (--allow-remote) needs a token: anyone on the network "
                                        "could drive the robot otherwise")
