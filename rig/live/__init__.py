"""The live view: a rig session served to Foxglove over WebSocket while it runs (``--live``).

- `LiveServer` (rig.live.server): foxglove-sdk's WebSocket server behind our own bounded
  queue and publisher thread; nothing is published from the thread that makes the data,
  and what the queue drops is counted. `LiveServer.tap()` serves an MCAP log's channels
  (`rig.logio.McapLog` ``tap=``) with the file's schemas and bytes.
- `RigTelemetryFeed`, `SimFeed` (rig.live.feeds): a rig's telemetry stream, the pty
  simulator's telemetry and true state (``/sim/state``).
- `pace_to_wall_clock` (rig.live.pace): with ``--sim`` a live run is paced to real time.
- `add_live_argument`, `open_live` (rig.live.options): the commands' ``--live [[HOST:]PORT]``.
- `parse_live_address`, `is_loopback` (rig.live.address).

Failure modes are in each module; all are `RigError`s (`UsageError` for a port in use, a
bad address or a non-loopback host not asked for).
"""

from rig._lazy import lazy

_WHERE = {
    "DEFAULT_HOST": "address",
    "DEFAULT_PORT": "address",
    "LiveAddress": "address",
    "is_loopback": "address",
    "parse_live_address": "address",
    "WallClockPacer": "pace",
    "pace_to_wall_clock": "pace",
    "SUBPROTOCOL": "server",
    "LiveChannel": "server",
    "LiveServer": "server",
    "LogTap": "server",
}
"""Where each name of the package lives: imported on first use (PEP 562), so that the
commands' ``--live`` option (`rig.live.options`) does not load the server, foxglove-sdk
and MCAP for a ``--help``."""

__getattr__, __dir__ = lazy(__name__, globals(), _WHERE)


__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "LiveAddress",
    "LiveChannel",
    "LiveServer",
    "LogTap",
    "SUBPROTOCOL",
    "WallClockPacer",
    "is_loopback",
    "pace_to_wall_clock",
    "parse_live_address",
]
