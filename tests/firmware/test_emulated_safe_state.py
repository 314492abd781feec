"""The safe state in QEMU: a hung main loop and a HardFault, on the lm3s6965evb test build.

The test build (`make target TEST_HOOKS=1`: the stand-in's panel takes 'H', hang the main
loop, and 'F', execute an undefined instruction) boots under QEMU with its gdbstub open,
and QEMU's model of the Stellaris watchdog does what the chip's does: an interrupt at the
first time-out, a reset at the second. Through the gdbstub (tests/firmware/gdb_remote.py)
the tests stop the machine at the moments that matter and read the safety lines (GPIO
port B: PB0 drive enable, PB1 quick stop) and the reset record in RAM:

- hang: the watchdog's interrupt has switched the drive off before it notes the cause;
  after the reset, at reset_handler's first instruction, the pins are inputs (the reset
  state, which the wiring's pull-down keeps disabled), and right after
  board_safe_outputs they drive the enable low and the quick stop high; the host then
  sees why (Diagnostics' reset_cause MCU_WATCHDOG, one more watchdog reset) and
  DEVICE_RESET latched, the drive disabled until it is cleared;
- HardFault: the fault handler's C part is entered with exception 3 and the drive still
  on, has switched it off before it writes its note, then waits; the watchdog resets the
  device and the host sees FAULT_HANDLER with exception 3.

The order inside the handler is also checked on the host against a fake register file
(firmware/tests/test_port_lm3s.c). The STM32F4's IWDG is a stub in QEMU 7.2: there these
are host tests only.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import pytest

from firmware_protocol.messages import Fault, Status
from rig.connect import open_rig
from rig.errors import DeviceFault
from tests.firmware.conftest import FIRMWARE, require_tool
from tests.firmware.gdb_remote import GdbRemote, return_address_of_first_call, symbols

pytestmark = pytest.mark.realtime

ELF = FIRMWARE / "build" / "lm3s6965evb-test-hooks" / "rig-fw.elf"
GPIOB_DATA = 0x40005000 + (0x7 << 2)  # masked read of PB0..PB2
GPIOB_DIR = 0x40005400
ENABLE, QUICK_STOP = 0x1, 0x2
NOTE_FAULT, NOTE_WATCHDOG = 1, 2


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def hooked():
    for tool in ("make", "arm-none-eabi-gcc", "arm-none-eabi-nm", "arm-none-eabi-objdump", "qemu-system-arm"):
        require_tool(tool, "gcc-arm-none-eabi, libnewlib-arm-none-eabi, qemu-system-arm")
    gdb = free_port()
    process = subprocess.Popen([sys.executable, str(FIRMWARE / "emulate"), "--json", "--panel", "--test-hooks",
                                "--gdb", str(gdb)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    if not line:
        process.wait(timeout=60)
        pytest.fail(f"firmware/emulate failed ({process.returncode}): {process.stderr.read()}")
    ports = json.loads(line)
    ports["gdb"] = gdb
    ports["symbols"] = symbols(ELF)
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


def engaged_rig(ports):
    """A session with the drive enabled (faults from an earlier test cleared)."""
    rig = open_rig(port=ports["port"])
    rig.keepalive(True)  # pinging first: a busy host's late first Ping must not trip the watchdog again
    rig.start_telemetry(100)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        sample, _ = rig.latest()
        if sample is not None and sample.status & Status.DRIVE_ENABLED and not sample.faults:
            return rig
        if sample is not None and sample.faults:
            try:
                rig.clear_faults()
            except DeviceFault:
                pass
        time.sleep(0.01)
    raise AssertionError(f"the drive was not enabled: {rig.latest()[0]}")


def record(gdb: GdbRemote, ports) -> tuple[int, int, int]:
    """The reset record's note, exception and watchdog count."""
    base = ports["symbols"]["board_reset_record"]
    return gdb.read_u32(base + 4), gdb.read_u32(base + 8), gdb.read_u32(base + 12)


def reopened(ports):
    """The rig after its reset: a new session (the old one died with the firmware)."""
    deadline = time.monotonic() + 10
    while True:
        try:
            return open_rig(port=ports["port"])
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def test_a_hung_main_loop_is_reset_by_the_watchdog_with_the_drive_off(hooked):
    sy = hooked["symbols"]
    rig = engaged_rig(hooked)
    resets_before = rig.info.health.watchdog_resets
    gdb = GdbRemote(hooked["gdb"])
    try:
        assert gdb.read_u32(GPIOB_DATA) & ENABLE, "the drive is enabled while the session runs"
        gdb.break_at(sy["rig_reset_note_watchdog"])
        gdb.break_at(sy["reset_handler"])
        after_safe = return_address_of_first_call(ELF, "reset_handler", "board_safe_outputs")
        gdb.break_at(after_safe)
        gdb.resume()
        press(hooked, b"H")  # the main loop hangs (interrupts still run)
        assert gdb.wait_for_stop() == sy["rig_reset_note_watchdog"]
        pins = gdb.read_u32(GPIOB_DATA)
        assert not pins & ENABLE and pins & QUICK_STOP, "the watchdog's first time-out stopped the drive"
        assert gdb.run_until_stop() == sy["reset_handler"], "then the watchdog reset the device"
        assert gdb.read_u32(GPIOB_DIR) & (ENABLE | QUICK_STOP) == 0, "at the first instruction: inputs (reset state)"
        assert record(gdb, hooked)[0] == NOTE_WATCHDOG
        assert gdb.run_until_stop() == after_safe
        assert gdb.read_u32(GPIOB_DIR) & ENABLE and gdb.read_u32(GPIOB_DATA) & (ENABLE | QUICK_STOP) == QUICK_STOP, (
            "right after board_safe_outputs: the enable driven low, the quick stop high"
        )
    finally:
        gdb.detach()
        rig.close()
    again = reopened(hooked)
    try:
        health = again.info.health
        assert health.reset_cause == "mcu_watchdog" and health.watchdog_resets == resets_before + 1
        again.start_telemetry(100)
        sample = again.wait_for_sample(2.0)
        assert sample.faults & Fault.DEVICE_RESET and not sample.status & Status.DRIVE_ENABLED
        again.clear_faults()  # its cause has gone
        again.keepalive(True)
        deadline = time.monotonic() + 5
        while not (again.latest()[0].status & Status.DRIVE_ENABLED) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert again.latest()[0].status & Status.DRIVE_ENABLED, "cleared: a session enables the drive again"
    finally:
        again.close()


def test_a_hardfault_stops_the_drive_before_anything_else(hooked):
    sy = hooked["symbols"]
    rig = engaged_rig(hooked)
    resets_before = rig.info.health.watchdog_resets
    gdb = GdbRemote(hooked["gdb"])
    try:
        for name in ("board_fault_stop", "rig_reset_note_fault", "board_wait_for_reset", "reset_handler"):
            gdb.break_at(sy[name])
        gdb.resume()
        press(hooked, b"F")  # an undefined instruction: UsageFault, escalated to HardFault
        assert gdb.wait_for_stop() == sy["board_fault_stop"]
        assert gdb.register(0) == 3, "entered with the exception number of HardFault"
        assert gdb.read_u32(GPIOB_DATA) & ENABLE, "the drive still on at the handler's entry"
        assert gdb.run_until_stop() == sy["rig_reset_note_fault"]
        pins = gdb.read_u32(GPIOB_DATA)
        assert not pins & ENABLE and pins & QUICK_STOP, "off before the handler does anything else"
        assert gdb.run_until_stop() == sy["board_wait_for_reset"]
        assert record(gdb, hooked)[:2] == (NOTE_FAULT, 3)
        gdb.clear(sy["board_wait_for_reset"])  # a branch to itself: it would stop there again
        assert gdb.run_until_stop() == sy["reset_handler"], "the watchdog resets it"
    finally:
        gdb.detach()
        rig.close()
    again = reopened(hooked)
    try:
        health = again.info.health
        assert (health.reset_cause, health.reset_exception) == ("fault_handler", 3)
        assert health.watchdog_resets == resets_before + 1
        assert health.describe_reset() == "fault handler (HardFault)"
        again.start_telemetry(100)
        assert again.wait_for_sample(2.0).faults & Fault.DEVICE_RESET
    finally:
        again.close()


def test_rig_status_says_why_the_device_reset(hooked):
    env = dict(os.environ, PYTHONPATH=str(FIRMWARE.parent))
    done = subprocess.run([sys.executable, "-m", "rig.cli", "status", "--port", hooked["port"]], capture_output=True,
                          text=True, timeout=60, env=env, cwd=FIRMWARE.parent)
    assert done.returncode == 0, done.stderr
    assert "last reset     fault handler (HardFault)" in done.stdout and "device reset" in done.stdout
    assert "the device restarted by itself" in done.stdout


@pytest.fixture(scope="module")
def hooked_stm32():
    for tool in ("make", "arm-none-eabi-gcc", "arm-none-eabi-nm", "qemu-system-arm"):
        require_tool(tool, "gcc-arm-none-eabi, libnewlib-arm-none-eabi, qemu-system-arm")
    gdb = free_port()
    process = subprocess.Popen([sys.executable, str(FIRMWARE / "emulate"), "--json", "--panel", "--test-hooks",
                                "--board", "stm32f4", "--gdb", str(gdb)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    if not line:
        process.wait(timeout=60)
        pytest.fail(f"firmware/emulate failed ({process.returncode}): {process.stderr.read()}")
    ports = json.loads(line)
    ports["gdb"] = gdb
    ports["symbols"] = symbols(FIRMWARE / "build" / "stm32f4-test-hooks" / "rig-fw.elf")
    try:
        yield ports
    finally:
        process.terminate()
        process.wait(timeout=10)


def test_a_hardfault_on_the_stm32f4_reaches_the_wait_with_its_note(hooked_stm32):
    """QEMU's netduinoplus2 stubs GPIO and the IWDG: the pins cannot be read there and no
    reset follows. What it can show: the fault enters the handler with exception 3, which
    notes it and waits (the order of the pin writes is host-tested: test_port_stm32f4.c)."""
    sy = hooked_stm32["symbols"]
    rig = engaged_rig(hooked_stm32)
    gdb = GdbRemote(hooked_stm32["gdb"])
    try:
        gdb.break_at(sy["board_fault_stop"])
        gdb.break_at(sy["board_wait_for_reset"])
        gdb.resume()
        press(hooked_stm32, b"F")
        assert gdb.wait_for_stop() == sy["board_fault_stop"] and gdb.register(0) == 3
        assert gdb.run_until_stop() == sy["board_wait_for_reset"]
        assert record(gdb, hooked_stm32)[:2] == (NOTE_FAULT, 3)
    finally:
        gdb.detach()
        rig.close()
