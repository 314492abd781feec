"""The simulated rig in the same process, on a virtual clock that advances in lockstep.

`VirtualClock.sleep_until(t)` is where simulated time passes: it advances the device in
small quanta, hands the bytes it sent to the driver, and calls the driver's idle hook, so
a program that sleeps on the clock sees exactly what it would see in real time, only
faster and deterministically. `InProcessLink` is the `Link` (see rig.transport) that
connects the protocol driver to a `SimulatedDevice` through real protocol bytes.

Failure modes: none of its own; the device never raises on bad bytes.
"""

from __future__ import annotations

from typing import Callable

from rig.interface import Clock
from rig.sim.device import SimulatedDevice
from rig.transport import Link


class VirtualClock(Clock):
    """Simulated seconds; sleeping advances the attached device."""

    def __init__(self, quantum_s: float = 2.5e-4):
        self._now = 0.0
        self.quantum_s = quantum_s
        self._pumps: list[Callable[[float], None]] = []

    @property
    def is_virtual(self) -> bool:
        return True

    def attach(self, pump: Callable[[float], None]) -> None:
        """Call ``pump(t)`` each time the clock moves to ``t``."""
        self._pumps.append(pump)

    def now(self) -> float:
        return self._now

    def sleep_until(self, deadline_s: float) -> None:
        while self._now < deadline_s:
            self._now = min(deadline_s, self._now + self.quantum_s)
            for pump in self._pumps:
                pump(self._now)


class InProcessLink(Link):
    """Real protocol bytes between the driver and an in-process `SimulatedDevice`."""

    def __init__(self, device: SimulatedDevice, clock: VirtualClock | None = None):
        self.name = "in-process simulated rig"
        self.device = device
        self.clock = clock or VirtualClock()
        self._on_bytes: Callable[[bytes], None] | None = None
        self._on_idle: Callable[[float], None] | None = None
        self.clock.attach(self._pump)

    def start(self, on_bytes, on_idle) -> None:
        self._on_bytes = on_bytes
        self._on_idle = on_idle

    def _pump(self, now: float) -> None:
        self.device.advance_to(now)
        data = self.device.take_output(now)
        if data and self._on_bytes is not None:
            self._on_bytes(data)
        if self._on_idle is not None:
            self._on_idle(now)

    def send(self, data: bytes) -> None:
        self.device.receive(data, self.clock.now())

    def close(self) -> None:
        self._on_bytes = None
        self._on_idle = None
