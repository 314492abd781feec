"""The simulated rig on a pseudo-terminal, in real time, for any serial client.

`PtyServer` opens a pty pair, puts the slave end in raw mode and serves the
`SimulatedDevice` on the master end: it feeds arriving bytes to the device with their
arrival time, advances the device to the wall clock (monotonic), and writes whatever the
device sends. Clients open the slave path (printed by `rig sim --pty`) exactly as they
would open /dev/ttyUSB0; the driver's real serial path is exercised end to end.

A pty ignores the baud rate, so wire time is not modelled beyond the device's
configured latency. When no client reads, output that does not fit the pty buffer is
dropped (as a UART with nobody listening would), never blocking the simulation.

Failure modes: `RigError` if no pty can be opened; the serve loop ends on `stop()`,
SIGTERM/SIGINT (via the CLI) or an OS error on the master end.
"""

from __future__ import annotations

import errno
import os
import select
import threading
import time
import tty

from rig.config import SimConfig
from rig.errors import RigError
from rig.sim.device import SimulatedDevice


class PtyServer:
    """Serve a simulated rig on a new pty; `port` is the path clients open."""

    def __init__(self, config: SimConfig | None = None):
        self.device = SimulatedDevice(config or SimConfig())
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

    def serve_forever(self) -> None:
        """Run in real time until `stop()` is called."""
        start = time.monotonic()
        device = self.device
        tick = 1.0 / device.config.physics_rate_hz
        while not self._stop.is_set():
            now = time.monotonic() - start
            try:
                readable, _w, _x = select.select([self._master], [], [], tick)
            except InterruptedError:
                continue
            now = time.monotonic() - start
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
            if out:
                self._write(out)

    def _write(self, data: bytes) -> None:
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EAGAIN):
                raise
            written = 0
        self.bytes_dropped += len(data) - written

    def start(self) -> "PtyServer":
        """Serve in a background thread (for tests); returns self."""
        self._thread = threading.Thread(target=self.serve_forever, name="rig-sim-pty", daemon=True)
        self._thread.start()
        return self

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
