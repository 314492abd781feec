"""The transport interface under the protocol driver: how bytes reach a device and come back.

A `Link` moves raw bytes; it knows nothing of frames or messages. `start(on_bytes,
on_idle)` begins delivering received bytes to ``on_bytes`` and calls ``on_idle(now)``
regularly (at least every few milliseconds) so the driver can run its keepalive.
Implementations: `rig.driver.serial_link.SerialLink` (a serial port or pty, real time) and
`rig.sim.inprocess.InProcessLink` (the simulated device in this process, on a virtual
clock). Both the driver and the simulator depend on this module, not on each other.

Failure modes: `send` raises `RigConnectionError` once the link is lost; `lost` then
holds the reason.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Callable

from rig.interface import Clock


class Link(ABC):
    """Bytes to and from the device, on a clock."""

    name: str
    clock: Clock
    lost: str | None = None
    baud: int | None = None
    """The line rate in bit/s where one applies (a serial line), for messages; else None."""

    @abstractmethod
    def start(self, on_bytes: Callable[[bytes], None], on_idle: Callable[[float], None]) -> None:
        """Begin delivering received bytes and idle calls."""

    @abstractmethod
    def send(self, data: bytes) -> None:
        """Write ``data`` to the device (RigConnectionError if the link is lost)."""

    @abstractmethod
    def close(self) -> None:
        """Stop delivering and release the port. Safe to call twice."""
