"""The simulated rig on a pseudo-terminal, in real time, for any serial client.

`PtyServer` opens a pty pair, puts the slave end in raw mode and serves a simulated
device (`rig.sim.device`: the Python device logic or the C firmware core, the sim
config's ``firmware`` or the ``firmware`` argument) on the master end: it feeds arriving bytes to the device with their
arrival time, advances the device to the wall clock (monotonic), and writes whatever the
device sends. Clients open the slave path (printed by `rig sim --pty`) exactly as they
would open /dev/ttyUSB0; the driver's real serial path is exercised end to end.

The device's clock follows the wall clock except across a stall of this process: a pass of
the serve loop longer than `MAX_PASS_S` (the kernel can hold a pty's select for 100 ms
when its buffer worker is starved, a loaded virtual machine loses its CPU) advances the
device by `MAX_PASS_S` only, as if the world had paused. A microcontroller does not stall,
so the simulated one must not see its own stall as the host's silence (its watchdog would
trip, its telemetry would come in a burst); device time then runs behind the wall clock
by the stalls' length.

A pty ignores the baud rate, so wire time is not modelled beyond the device's
configured latency. Output the pty does not take at once waits for the next pass (a
frame is never cut); when nobody reads and more than 64 KiB pile up, the oldest whole
frames are dropped, as a UART with nobody listening would lose them. The simulation
never blocks.

An ``observer`` (``PtyServer(config, observer=f)`` or the attribute), if set, is called
on the serve thread after every pass as ``f(device, now_s, written)``: the live view's
hook (`rig.live.feeds.SimFeed.observe`); it must only queue, never wait.

Failure modes: `RigError` if no pty can be opened, `CFirmwareUnavailable` (a RigError)
if the C device is asked for and cannot be built; the serve loop ends on `stop()`,
SIGTERM/SIGINT (via the CLI) or an OS error on the master end, and when the simulated
plant diverges (`rig.sim.board.SimulationDiverged`, kept in ``failure``: the device has
halted, its clients see the link go silent; `rig sim` prints it and exits 1).
"""

from __future__ import annotations

import errno
import os
import select
import threading
import time
import tty

from rig.configuration import SimConfig
from rig.errors import RigError
from rig.sim.board import SimulationDiverged
from rig.sim.device import make_device

MAX_PASS_S = 0.02
"""The longest step of device time one pass of the serve loop may take, s (see the module
docstring): well above a normal pass (a 0.25 ms wait plus the work), well below the
100 ms watchdog."""

MAX_PENDING_BYTES = 65536
"""Output kept for a slow reader before the oldest whole frames are dropped (about 1.8 s
of 1 kHz telemetry)."""


class PtyServer:
    """Serve a simulated rig on a new pty; `port` is the path clients open."""

    def __init__(self, config: SimConfig | None = None, observer=None, firmware: str | None = None):
        self.device = make_device(config or SimConfig(), firmware)
        self.observer = observer
        try:
            self._master, self._slave = os.openpty()
        except OSError as exc:
            raise RigError(f"cannot open a pseudo-terminal: {exc.strerror}") from None
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.bytes_dropped = 0
        self._pending = bytearray()
        self.failure: SimulationDiverged | None = None
        """Why serving ended on its own (the plant diverged), None otherwise."""

    def serve_forever(self) -> None:
        """Run in real time until `stop()` is called (or the plant diverges: ``failure``)."""
        try:
            self._serve()
        except SimulationDiverged as exc:
            self.failure = exc

    def _serve(self) -> None:
        start = time.monotonic()
        device = self.device
        tick = 1.0 / device.config.physics_rate_hz
        previous = 0.0
        while not self._stop.is_set():
            try:
                readable, _w, _x = select.select([self._master], [], [], tick)
            except InterruptedError:
                continue
            now = time.monotonic() - start
            if now - previous > MAX_PASS_S:  # this process stalled: freeze the excess out of device time
                start += now - previous - MAX_PASS_S
                now = previous + MAX_PASS_S
            previous = now
            if readable:
                try:
                    data = os.read(self._master, 65536)
                except BlockingIOError:
                    data = b""
                except OSError as exc:
                    if exc.errno == errno.EIO:  # no client has the slave open: nothing to read
                        data = b""
                    else:
                        raise
                device.receive(data, now)
            device.advance_to(now)
            out = device.take_output(now)
            if out or self._pending:
                self._write(out)
            if self.observer is not None:
                self.observer(device, now, out)

    def _write(self, data: bytes) -> None:
        """Write what the pty takes now; keep the rest for the next pass.

        A frame is never cut: the remainder waits. Only when more than
        ``MAX_PENDING_BYTES`` pile up (nobody is reading) are the oldest whole frames
        dropped, as a UART with nobody listening would lose them.
        """
        self._pending += data
        if not self._pending:
            return
        try:
            written = os.write(self._master, self._pending)
        except BlockingIOError:
            written = 0
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EAGAIN):
                raise
            written = 0
        del self._pending[:written]
        if len(self._pending) > MAX_PENDING_BYTES:
            cut = self._pending.rfind(0, 0, len(self._pending) - MAX_PENDING_BYTES // 2) + 1
            self.bytes_dropped += cut
            del self._pending[:cut]

    def start(self) -> "PtyServer":
        """Serve in a background thread (for tests); returns self."""
        self._thread = threading.Thread(target=self.serve_forever, name="rig-sim-pty", daemon=True)
        self._thread.start()
        return self

    def request_stop(self) -> None:
        """Make `serve_forever` return after its present pass (safe from a signal handler)."""
        self._stop.set()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> "PtyServer":
        return self.start()

    def __exit__(self, *exc_info) -> None:
        self.stop()
