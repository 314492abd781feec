"""The ``--live [[HOST:]PORT]`` option the commands share, and opening the server it asks for.

`add_live_argument` adds the option; `open_live(args.live, command=...)` starts the
`LiveServer` (None when ``--live`` was not given) and tells the operator on stderr where
to connect, and when the server is reachable beyond this machine (only when a HOST was
given explicitly). A server opened with `shared` stays up across several commands in one
process (``rig demo --live``): `open_live` for the same address then returns that
server, and closing it there leaves it running until the owner closes it.

Failure modes: those of `rig.live.address.parse_live_address` and `LiveServer` (a
`UsageError` naming HOST:PORT for a port in use, a bad address, a non-loopback host not
asked for), raised before the command touches the rig or creates a file.
"""

from __future__ import annotations

import contextlib
import sys
from typing import TYPE_CHECKING

from rig.live.address import DEFAULT_HOST, DEFAULT_PORT, is_loopback, parse_live_address

if TYPE_CHECKING:  # imported where a server is opened: `rig CMD --help` does not load foxglove or MCAP
    from rig.live.server import LiveServer

LAYOUT_FILE = "configs/foxglove-layout.json"

_shared: dict[tuple[str, int], "LiveServer"] = {}


def add_live_argument(parser, *, sim_note: bool = True) -> None:
    """``--live [[HOST:]PORT]`` with the help text every command shows."""
    paced = " With --sim the simulated rig then runs at real speed (paced to the wall clock)." if sim_note else ""
    parser.add_argument(
        "--live",
        nargs="?",
        const="",
        default=None,
        metavar="[HOST:]PORT",
        help=(
            f"serve the run live to Foxglove (WebSocket, subprotocol foxglove.sdk.v1) on {DEFAULT_HOST}:{DEFAULT_PORT}, "
            f"another PORT, or HOST:PORT (only a HOST given explicitly can be reachable from the network); "
            f"layout: {LAYOUT_FILE}.{paced}"
        ),
    )


class _Borrowed:
    """A shared server seen by one command: everything but `close`, which leaves it running."""

    def __init__(self, server: LiveServer):
        self._server = server

    def __getattr__(self, name):
        return getattr(self._server, name)

    def close(self) -> None:
        pass


def open_live(spec: str | None, *, command: str, stream=None):
    """The live server ``--live`` asks for (None without it); says where it listens."""
    if spec is None:
        return None
    stream = stream or sys.stderr
    address = parse_live_address(spec)
    shared = _shared.get((address.host, address.port))
    if shared is not None:
        return _Borrowed(shared)
    from rig.live.server import LiveServer

    server = LiveServer(address, allow_network=address.explicit_host, name=f"rig {command}")
    if not is_loopback(address.host):
        print(
            f"rig {command}: the live view listens on {server.url}, beyond this machine, because you gave the host "
            f"{address.host}: anyone who can reach port {server.port} here can watch the rig",
            file=stream,
            flush=True,
        )
    print(
        f"rig {command}: live view on {server.url} (Foxglove: Open connection, Foxglove WebSocket; layout {LAYOUT_FILE})",
        file=stream,
        flush=True,
    )
    return server


@contextlib.contextmanager
def shared(spec: str | None, *, command: str, stream=None):
    """A live server that `open_live` hands to every command run inside the block."""
    server = open_live(spec, command=command, stream=stream)
    if server is None:
        yield None
        return
    key = (server.address.host, server.address.port)
    _shared[key] = server
    if server.address.port == 0:  # the commands inside ask for the port actually bound
        _shared[(server.address.host, server.port)] = server
    try:
        yield server
    finally:
        for k in [k for k, v in _shared.items() if v is server]:
            del _shared[k]
        server.close()
