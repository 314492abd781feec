"""The serial transport: a `rig.transport.Link` over a pyserial port or pty.

`SerialLink` opens a device path or pyserial URL (such as ``loop://``) and reads it on a
background thread, so the control loop never blocks on I/O.

Failure modes: `SerialLink.open` raises `RigConnectionError` with the likely cause for a
missing port, a busy port and a permission problem. A read or write error later marks
the link lost (`lost` holds the reason) and stops the reader; `send` then raises
`RigConnectionError`.
"""

from __future__ import annotations

import errno
import os
import re
import select
import threading
import time

from rig.errors import RigConnectionError
from rig.interface import RealClock
from rig.transport import Link


def _write_all(fd: int, data: bytes, timeout_s: float = 0.1) -> None:
    """os.write until all of ``data`` is out; OSError if the port will not take it in time."""
    view = memoryview(data)
    deadline = time.monotonic() + timeout_s
    while view:
        try:
            written = os.write(fd, view)
        except BlockingIOError:
            written = 0
        view = view[written:]
        if view:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise OSError(errno.ETIMEDOUT, "the port accepted no data for 0.1 s")
            select.select([], [fd], [], remaining)


def _error_numbers(exc: Exception) -> set[int]:
    """Every errno an exception carries: its own, and the ``[Errno N]`` or ``(N, '...')``
    pyserial embeds in its messages."""
    numbers = {int(n) for n in re.findall(r"\[Errno (\d+)\]|\((\d+), '", str(exc)) for n in n if n}
    code = getattr(exc, "errno", None)
    if isinstance(code, int):
        numbers.add(code)
    return numbers


def _open_error(port: str, exc: Exception) -> RigConnectionError:
    numbers = _error_numbers(exc)
    text = str(exc)
    if "exclusively lock" in text.lower() or numbers & {errno.EBUSY, errno.EAGAIN}:
        return RigConnectionError(
            f"port {port} is busy: another program (a second rig command, a serial monitor) has it open"
        )
    if errno.ENOENT in numbers:
        return RigConnectionError(
            f"no such port {port}: is the rig plugged in and powered? "
            "(try `ls /dev/ttyUSB* /dev/ttyACM*`, or `rig sim --pty` for the simulated rig)"
        )
    if numbers & {errno.EACCES, errno.EPERM}:
        return RigConnectionError(
            f"permission denied on {port}: add your user to the 'dialout' group (then log in again)"
        )
    if numbers & {errno.ENOTTY, errno.EISDIR, errno.EINVAL}:
        return RigConnectionError(f"{port} is not a serial device (give the rig's tty, e.g. /dev/ttyUSB0, or a pty)")
    if errno.ECONNREFUSED in numbers:
        return RigConnectionError(f"nothing is listening at {port}: connection refused")
    return RigConnectionError(f"cannot open port {port}: {text}")


class SerialLink(Link):
    """A pyserial port with a background reader thread (see the module docstring)."""

    def __init__(self, port: str, baud: int = 1_000_000):
        import serial  # pyserial: imported here so in-process use does not need it loaded

        self.name = port
        self.baud = baud
        self.clock = RealClock()
        self._serial_exception = serial.SerialException
        try:
            try:
                self._port = serial.serial_for_url(port, baudrate=baud, timeout=0.002, exclusive=True)
            except (TypeError, ValueError) as exc:
                if "exclusive" not in str(exc):
                    raise
                self._port = serial.serial_for_url(port, baudrate=baud, timeout=0.002)
        except (serial.SerialException, OSError) as exc:
            raise _open_error(port, exc) from None
        except ValueError as exc:  # pyserial: an unknown URL scheme or a bad option in it
            raise RigConnectionError(f"cannot open port {port}: {exc} (give a device path or a pyserial URL)") from None
        try:  # FTDI adapters buffer 16 ms by default; ptys and URLs do not support this
            self._port.set_low_latency_mode(True)
        except (AttributeError, ValueError, OSError, NotImplementedError):
            pass
        self._port.reset_input_buffer()
        self._running = False
        self._thread: threading.Thread | None = None
        self._write_lock = threading.Lock()

    def start(self, on_bytes, on_idle) -> None:
        self._running = True
        self._thread = threading.Thread(target=self._reader, args=(on_bytes, on_idle), name=f"rig-reader {self.name}", daemon=True)
        self._thread.start()

    def _reader(self, on_bytes, on_idle) -> None:
        fd = getattr(self._port, "fd", None)
        if isinstance(fd, int) and fd >= 0:
            self._read_fd(fd, on_bytes, on_idle)
        else:
            self._read_pyserial(on_bytes, on_idle)

    def _read_fd(self, fd: int, on_bytes, on_idle) -> None:
        """select + os.read on the port's descriptor: measured here to keep the control
        loop's writes under 0.3 ms where pyserial's in_waiting/read loop let them reach
        4-5 ms (it holds the GIL longer between reads)."""
        while self._running:
            try:
                readable, _w, _x = select.select([fd], [], [], 0.002)
                data = os.read(fd, 4096) if readable else b""
            except BlockingIOError:
                data = b""
            except (OSError, ValueError) as exc:
                if self._running:
                    self.lost = f"read failed: {exc}"
                self._running = False
                break
            if readable and not data:
                if self._running:
                    self.lost = "read failed: the port was closed (device unplugged?)"
                self._running = False
                break
            if data:
                on_bytes(data)
            on_idle(time.monotonic())

    def _read_pyserial(self, on_bytes, on_idle) -> None:
        port = self._port
        while self._running:
            try:
                waiting = port.in_waiting
                data = port.read(waiting if waiting > 0 else 1)
            except (self._serial_exception, OSError, TypeError, AttributeError) as exc:
                if self._running:
                    self.lost = f"read failed: {exc}"
                self._running = False
                break
            if data:
                on_bytes(data)
            on_idle(time.monotonic())

    def send(self, data: bytes) -> None:
        if self.lost:
            raise RigConnectionError(f"lost the connection to {self.name}: {self.lost}")
        fd = getattr(self._port, "fd", None)
        try:
            with self._write_lock:
                if isinstance(fd, int) and fd >= 0:
                    _write_all(fd, data)
                else:
                    self._port.write(data)
        except (self._serial_exception, OSError) as exc:
            self.lost = f"write failed: {exc}"
            raise RigConnectionError(f"lost the connection to {self.name}: {self.lost}") from None

    def close(self) -> None:
        self._running = False
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=0.5)
        try:
            self._port.close()
        except (self._serial_exception, OSError):
            pass
