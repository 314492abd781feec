"""A small client of GDB's remote serial protocol, enough to inspect QEMU's emulated board.

QEMU's gdbstub (`-gdb tcp:127.0.0.1:PORT`) stops the emulated machine when a client
connects; `GdbRemote` then sets breakpoints, continues until one is hit, reads registers
and memory (peripheral registers included: a read goes to the device model), and detaches
(the machine runs on). Packets are ``$data#checksum``, each acknowledged with ``+``
(https://sourceware.org/gdb/current/onlinedocs/gdb.html/Remote-Protocol.html). Symbol
addresses come from the ELF (`symbols`, arm-none-eabi-nm).

Failure modes: `GdbError` for a reply that is an error or not what was asked, or a
target that does not stop within the timeout.
"""

from __future__ import annotations

import socket
import subprocess
import time
from pathlib import Path


class GdbError(AssertionError):
    """The gdbstub said no, or the target did not stop in time."""


def symbols(elf: Path) -> dict[str, int]:
    """Symbol name -> address (Thumb bit cleared) of the ELF."""
    out = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    found = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3:
            found[parts[2]] = int(parts[0], 16) & ~1
    return found


def return_address_of_first_call(elf: Path, function: str, callee: str) -> int:
    """The address right after the first ``bl callee`` in ``function`` (objdump -d)."""
    out = subprocess.run(["arm-none-eabi-objdump", "-d", f"--disassemble={function}", str(elf)], capture_output=True,
                         text=True, check=True).stdout
    for line in out.splitlines():
        if "bl" in line.split() and f"<{callee}>" in line:
            address = int(line.split(":")[0], 16)
            return address + 4  # BL is a 32-bit Thumb instruction
    raise GdbError(f"no call of {callee} in {function}")


class GdbRemote:
    def __init__(self, port: int, timeout_s: float = 10.0):
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise GdbError(f"no gdbstub on port {port}") from None
                time.sleep(0.05)
        self.buffer = b""
        self.breakpoints: set[int] = set()
        self.command("?")  # the machine stopped when we connected
        try:  # and says so once more on its own: drop that
            while True:
                self._packet(0.2)
        except GdbError:
            pass

    # -- packets ---------------------------------------------------------------------
    def _send(self, data: str) -> None:
        checksum = sum(data.encode()) & 0xFF
        self.sock.sendall(f"${data}#{checksum:02x}".encode())

    def _packet(self, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            start = self.buffer.find(b"$")
            end = self.buffer.find(b"#", start)
            if start >= 0 and end >= 0 and len(self.buffer) >= end + 3:
                data = self.buffer[start + 1 : end].decode()
                self.buffer = self.buffer[end + 3 :]
                self.sock.sendall(b"+")
                return data
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise GdbError("the gdbstub did not answer in time")
            self.sock.settimeout(remaining)
            try:
                chunk = self.sock.recv(4096)
            except socket.timeout:
                continue
            if not chunk:
                raise GdbError("the gdbstub closed the connection")
            self.buffer += chunk

    def command(self, data: str, timeout_s: float = 10.0) -> str:
        self._send(data)
        reply = self._packet(timeout_s)
        if reply.startswith("E") and len(reply) == 3:
            raise GdbError(f"{data!r}: error {reply}")
        return reply

    # -- what the tests use ------------------------------------------------------------
    def read_u32(self, address: int) -> int:
        reply = self.command(f"m{address:x},4")
        if len(reply) != 8:
            raise GdbError(f"read of 0x{address:08x}: {reply!r}")
        return int.from_bytes(bytes.fromhex(reply), "little")

    def read(self, address: int, length: int, chunk: int = 512) -> bytes:
        """`length` bytes of memory from `address`, in packets of `chunk` bytes."""
        data = b""
        while len(data) < length:
            n = min(chunk, length - len(data))
            reply = self.command(f"m{address + len(data):x},{n:x}")
            if len(reply) != 2 * n:
                raise GdbError(f"read of {n} bytes at 0x{address + len(data):08x}: {reply!r}")
            data += bytes.fromhex(reply)
        return data

    def write(self, address: int, data: bytes, chunk: int = 512) -> None:
        """Write `data` to memory at `address` ('M' packets of `chunk` bytes)."""
        for offset in range(0, len(data), chunk):
            part = data[offset : offset + chunk]
            if self.command(f"M{address + offset:x},{len(part):x}:{part.hex()}") != "OK":
                raise GdbError(f"write of {len(part)} bytes at 0x{address + offset:08x} refused")

    def interrupt(self, timeout_s: float = 10.0) -> int:
        """Stop the running machine (the protocol's out-of-band ^C): the address it stopped at."""
        self.sock.sendall(b"\x03")
        return self.wait_for_stop(timeout_s)

    def register(self, number: int) -> int:
        """r0..r15 are 0..15 (from the 'g' packet: every core register, 32 bits each)."""
        reply = self.command("g")
        word = reply[8 * number : 8 * number + 8]
        if len(word) != 8:
            raise GdbError(f"register {number}: {reply!r}")
        return int.from_bytes(bytes.fromhex(word), "little")

    def break_at(self, address: int) -> None:
        if self.command(f"Z0,{address:x},2") != "OK":
            raise GdbError(f"no breakpoint at 0x{address:08x}")
        self.breakpoints.add(address)

    def clear(self, address: int) -> None:
        self.command(f"z0,{address:x},2")
        self.breakpoints.discard(address)

    def run_until_stop(self, timeout_s: float = 20.0) -> int:
        """Continue until a breakpoint: the address it stopped at. A breakpoint at the
        present address is stepped over first (the stub does not do it itself: a client
        removes it, steps one instruction and puts it back, as gdb does)."""
        pc = self.register(15)
        if pc in self.breakpoints:
            self.command(f"z0,{pc:x},2")
            self.command("s", timeout_s)
            self.command(f"Z0,{pc:x},2")
        reply = self.command("c", timeout_s)
        if not reply.startswith(("T", "S")):
            raise GdbError(f"continue: {reply!r}")
        return self.register(15)

    def resume(self) -> None:
        """Continue without waiting for a stop (read the stop later with `wait_for_stop`)."""
        pc = self.register(15)
        if pc in self.breakpoints:
            self.command(f"z0,{pc:x},2")
            self.command("s")
            self.command(f"Z0,{pc:x},2")
        self._send("c")

    def wait_for_stop(self, timeout_s: float = 20.0) -> int:
        reply = self._packet(timeout_s)
        if not reply.startswith(("T", "S")):
            raise GdbError(f"continue: {reply!r}")
        return self.register(15)

    def detach(self) -> None:
        for address in list(self.breakpoints):
            self.clear(address)
        self.command("D")
        self.sock.close()
