"""Where the live view listens: ``--live [[HOST:]PORT]`` parsed, and what counts as loopback.

``--live`` alone is 127.0.0.1:8765; ``--live 8766`` another port on loopback; ``--live
HOST:PORT`` (``[::1]:8765`` for IPv6) binds to HOST. Port 0 asks the OS for a free port
(the one chosen is printed). Only a HOST given explicitly may be anything but loopback:
`LiveAddress.explicit_host` says whether it was, and `rig.live.server.LiveServer`
refuses a non-loopback host unless told the operator asked for it.

Failure modes: `UsageError` (exit 2) naming the text for a port that is not a number in
0..65535, an empty host, or a host without a port.
"""

from __future__ import annotations

import ipaddress
import re
import socket
from dataclasses import dataclass

from rig.errors import UsageError
from rig.numbers import NotANumber, parse_number

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


@dataclass(frozen=True)
class LiveAddress:
    """host, port (0: any free port) and whether the host was given explicitly."""

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    explicit_host: bool = False

    def url(self, port: int | None = None) -> str:
        """The ws:// URL a client connects to (``port``: the one actually bound)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port if port is None else port}"


def parse_live_address(text: str | None) -> LiveAddress:
    """``[[HOST:]PORT]`` as a `LiveAddress` (None or "" = the default)."""
    if text is None or not text.strip():
        return LiveAddress()
    text = text.strip()
    host, explicit = DEFAULT_HOST, False
    if text.startswith("["):  # [v6]:port
        close = text.find("]")
        if close < 0 or not text[close + 1 :].startswith(":"):
            raise UsageError(f"--live {text}: write an IPv6 host as [ADDRESS]:PORT, e.g. --live [::1]:{DEFAULT_PORT}")
        host, port_text, explicit = text[1:close], text[close + 2 :], True
    elif ":" in text:
        host, port_text = text.rsplit(":", 1)
        explicit = True
        if ":" in host:
            if _is_ip(text):  # a bare IPv6 address, no port
                raise UsageError(f"--live {text}: write an IPv6 host in brackets, e.g. --live [{text}]:{DEFAULT_PORT}")
            if _is_ip(host):
                raise UsageError(f"--live {text}: write an IPv6 host in brackets, e.g. --live [{host}]:{port_text or DEFAULT_PORT}")
            raise UsageError(f"--live {text}: give PORT or HOST:PORT, with one colon (an IPv6 host in brackets: [::1]:{DEFAULT_PORT})")
    else:
        port_text = text
        if _port_number(text) is None:
            looks_like_host = re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9.-]*", text) is not None and not re.fullmatch(r"[0-9.]+", text) \
                or _is_ip(text)
            example = f" or --live {text}:{DEFAULT_PORT}" if looks_like_host else ""
            raise UsageError(f"--live {text}: give a PORT or HOST:PORT (PORT 0 to 65535, e.g. --live {DEFAULT_PORT}{example})")
    if explicit and not host:
        raise UsageError(f"--live {text}: the host is empty; give HOST:PORT, or only PORT for {DEFAULT_HOST}")
    port = _port_number(port_text)
    if port is None or not 0 <= port <= 65535:
        raise UsageError(f"--live {text}: the port must be a number from 0 to 65535 (0: any free port), got {port_text!r}")
    return LiveAddress(host, port, explicit)


def _port_number(text: str) -> int | None:
    """``text`` as a port number (`rig.numbers`' rule: ASCII digits, no underscores), or None."""
    try:
        return parse_number(text, integer=True) if text.strip() == text and text.isdigit() else None
    except NotANumber:
        return None


def is_loopback(host: str) -> bool:
    """Whether every address ``host`` names is a loopback address (127/8, ::1).

    A name is resolved; one that does not resolve counts as not loopback (binding to it
    then fails with its own error).
    """
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except (OSError, UnicodeError):
        return False
    addresses = {info[4][0] for info in infos}
    return bool(addresses) and all(ipaddress.ip_address(a.split("%", 1)[0]).is_loopback for a in addresses)


def _is_ip(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
    except ValueError:
        return False
    return True
