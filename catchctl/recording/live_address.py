"""Where a live server listens: ``HOST:PORT`` parsed, and refused before anything starts.

``catchctl press --live`` and ``calibrate --live`` publish the run on a Foxglove
WebSocket server (:mod:`catchctl.recording.live`). The address is checked here, before
the run's numerics are imported or its folder made, so a refusal is one line and exit
code 2 with nothing started and nothing written: an address that is not loopback without
``--live-allow-remote`` (the server has no authentication: anyone who can reach it sees
the run), and a port another process holds. Imports only the standard library.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

from catchctl.errors import InputError

__all__ = [
    "DEFAULT_LIVE_ADDRESS",
    "DEFAULT_LIVE_HOST",
    "DEFAULT_LIVE_PORT",
    "LiveAddress",
    "check_live_address",
    "is_loopback",
    "parse_live_address",
]

DEFAULT_LIVE_HOST = "127.0.0.1"
DEFAULT_LIVE_PORT = 8765
"""Foxglove's default: the app's "Open connection" dialog proposes ws://localhost:8765."""
DEFAULT_LIVE_ADDRESS = f"{DEFAULT_LIVE_HOST}:{DEFAULT_LIVE_PORT}"


@dataclass(frozen=True)
class LiveAddress:
    """A live server's address: ``host`` (name or IP literal) and TCP ``port`` (0: any free)."""

    host: str
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"

    @property
    def url(self) -> str:
        """The ``ws://`` URL a Foxglove client opens."""
        return f"ws://{self}"


def parse_live_address(text: str, option: str = "--live-address") -> LiveAddress:
    """``HOST:PORT``, ``HOST``, ``:PORT`` or ``[IPv6]:PORT`` as a :class:`LiveAddress`.

    A missing host is :data:`DEFAULT_LIVE_HOST`, a missing port :data:`DEFAULT_LIVE_PORT`.

    Raises
    ------
    InputError
        Not an address, or a port outside 0 to 65535.
    """
    raw = text.strip()
    host, port_text = raw, ""
    if raw.startswith("["):
        end = raw.find("]")
        if end < 0:
            raise InputError(f"{option} {text!r}: unclosed '[' in an IPv6 address")
        host, rest = raw[1:end], raw[end + 1 :]
        if rest and not rest.startswith(":"):
            raise InputError(f"{option} {text!r}: expected HOST:PORT")
        port_text = rest[1:]
    elif raw.count(":") == 1:
        host, port_text = raw.split(":")
    elif raw.count(":") > 1:
        host = raw  # a bare IPv6 literal
    if port_text:
        if not port_text.isdigit() or int(port_text) > 65535:
            raise InputError(
                f"{option} {text!r}: the port must be an integer 0 to 65535, got {port_text!r}"
            )
        port = int(port_text)
    else:
        port = DEFAULT_LIVE_PORT
    return LiveAddress(host or DEFAULT_LIVE_HOST, port)


def is_loopback(host: str) -> bool:
    """Does ``host`` name this machine's loopback interface only (every address it resolves to)?"""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None, proto=socket.IPPROTO_TCP)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(info[4][0]).is_loopback for info in infos)


def _port_free(addr: LiveAddress) -> str | None:
    """None if ``addr`` can be bound now, else the operating system's reason."""
    try:
        infos = socket.getaddrinfo(addr.host, addr.port, type=socket.SOCK_STREAM)
    except OSError as err:
        return f"cannot resolve the host ({err.strerror or err})"
    family, kind, proto, _, sockaddr = infos[0]
    with socket.socket(family, kind, proto) as probe:
        # as the server binds: a port in TIME_WAIT after an earlier run is free
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(sockaddr)
        except OSError as err:
            return err.strerror or str(err)
    return None


def check_live_address(
    text: str, allow_remote: bool, option: str = "--live-address"
) -> LiveAddress:
    """The address of ``--live-address``, refused unless it is safe and free.

    Parameters
    ----------
    text : str
        ``HOST:PORT`` (see :func:`parse_live_address`).
    allow_remote : bool
        ``--live-allow-remote``: accept an address other machines can reach.
    option : str
        The option the address came from, as the error names it.

    Raises
    ------
    InputError
        One line: a bad address, a non-loopback one without ``allow_remote``, or a port
        that cannot be bound (in use, or not allowed).
    """
    addr = parse_live_address(text, option)
    if not allow_remote and not is_loopback(addr.host):
        raise InputError(
            f"{option} {addr}: not a loopback address; the live server has no "
            "authentication, so anyone who can reach it sees the run: add "
            "--live-allow-remote to serve it there"
        )
    reason = _port_free(addr)
    if reason is not None:
        raise InputError(f"{option} {addr}: cannot listen there ({reason})")
    return addr
