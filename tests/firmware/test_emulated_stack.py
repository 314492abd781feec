"""The stack in QEMU: what the firmware uses stays under the static bound, and that under the reserve.

firmware/tools/stack_depth.py bounds each image's stack from the compiler's call
graphs (the main path, the deepest interrupt on top, a fault on top of that). Here the
bound is checked against the running image, on both boards: through the gdbstub the
free stack below the stack pointer is painted with a pattern, then a session does what
a host does (handshake and both queries, telemetry at every offered rate, velocities,
clamp, zero, e-stop and clear, random bytes and an oversized frame)
and the machine is stopped again: the lowest word no longer holding the pattern is the
stack's high-water mark. It must be below the bound (the bound is an upper limit of
every path; a measured depth above it means the tool misses a path) and the bound below
the link script's STACK_SIZE.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import pytest

from rig.connect import open_rig
from rig.errors import DeviceFault
from tests.firmware.conftest import FIRMWARE, require_tool
from tests.firmware.gdb_remote import GdbRemote, symbols

pytestmark = pytest.mark.realtime

sys.path.insert(0, str(FIRMWARE / "tools"))
import stack_depth  # noqa: E402

PATTERN = bytes.fromhex("a5c3e187")
PAINTED = 4096  # bytes below the top of RAM looked at (the reserve is 2048)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module", params=["lm3s6965evb", "stm32f4"])
def board(request):
    for tool in ("make", "arm-none-eabi-gcc", "arm-none-eabi-nm", "arm-none-eabi-objdump", "arm-none-eabi-readelf",
                 "qemu-system-arm"):
        require_tool(tool, "gcc-arm-none-eabi, binutils-arm-none-eabi, libnewlib-arm-none-eabi, qemu-system-arm")
    gdb = free_port()
    process = subprocess.Popen([sys.executable, str(FIRMWARE / "emulate"), "--json", "--panel", "--board",
                                request.param, "--gdb", str(gdb)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    line = process.stdout.readline()
    if not line:
        process.wait(timeout=60)
        pytest.fail(f"firmware/emulate failed ({process.returncode}): {process.stderr.read()}")
    ports = json.loads(line)
    ports["gdb"] = gdb
    ports["target"] = FIRMWARE / "build" / request.param
    ports["symbols"] = symbols(ports["target"] / "rig-fw.elf")
    try:
        yield ports
    finally:
        process.terminate()
        process.wait(timeout=10)


def press(ports, byte: bytes) -> None:
    fd = os.open(ports["panel"], os.O_WRONLY | os.O_NOCTTY)
    try:
        os.write(fd, byte)
    finally:
        os.close(fd)


def session(ports) -> None:
    """What a host does to the device, and what an operator and a bad link do."""
    rig = open_rig(port=ports["port"])
    try:
        rig.device_health()
        for rate in rig.info.telemetry_rates_hz:
            rig.start_telemetry(rate)
            rig.wait_for_sample(2.0)
        rig.keepalive(True)
        for velocity in (0.05, -0.05, 0.0):
            rig.set_velocity(velocity)
            time.sleep(0.05)
        rig.clamp(True)
        rig.zero_encoder()
        rig.clamp(False)
        press(ports, b"E")  # the stand-in's e-stop, pressed and released
        time.sleep(0.1)
        press(ports, b"e")
        time.sleep(0.1)
        try:
            rig.clear_faults()
        except DeviceFault:
            pass
        rig.stop_telemetry()
    finally:
        rig.close()
    fd = os.open(ports["port"], os.O_WRONLY | os.O_NOCTTY)
    try:
        os.write(fd, os.urandom(512) + b"\x01" * 200 + b"\x00")
    finally:
        os.close(fd)
    time.sleep(0.3)
    again = open_rig(port=ports["port"])
    again.close()


def test_the_stack_used_stays_under_the_static_bound_and_that_under_the_reserve(board):
    bound = stack_depth.analyse(board["target"])["bound_bytes"]
    reserve = board["symbols"]["STACK_SIZE"]
    assert bound < reserve, f"the static bound {bound} B exceeds the stack reserve {reserve} B"
    top = board["symbols"]["_stack_top"]
    gdb = GdbRemote(board["gdb"])
    try:
        sp = gdb.register(13)
        assert top - PAINTED < sp <= top
        bottom = top - PAINTED
        gdb.write(bottom, PATTERN * ((sp - bottom) // 4))
        gdb.resume()
        session(board)
        gdb.interrupt()
        stack = gdb.read(bottom, PAINTED)
    finally:
        gdb.detach()
    assert stack[:4] == PATTERN, "the stack went below the painted region"
    lowest = next(i for i in range(0, PAINTED, 4) if stack[i : i + 4] != PATTERN)
    used = PAINTED - lowest
    print(f"{board['target'].name}: {used} B of stack used (static bound {bound} B, reserve {reserve} B)")
    assert 200 < used <= bound
