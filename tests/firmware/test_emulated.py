"""The Cortex-M firmware in QEMU, checked over its pty with the real driver, on both ports.

`firmware/emulate --json --panel --board B` builds the board's image if needed, boots it
in qemu-system-arm (lm3s6965evb; netduinoplus2 for the STM32F4 port) and serves the
protocol UART and the stand-in plant's test panel (e-stop button, encoder error) on
ptys. Every check runs on both images, with the same exclusions: the stand-in has no
pendulum (a fixed angle) and real firmware refuses SimFault. The checks are those of the host against a
real rig: handshake and device information, Ping, telemetry at the highest offered rate
(device timestamps 1/rate apart, no frame lost), SetVelocity and its refusals, travel
limits, the watchdog trip, e-stop and ClearFaults with its cause check, ZeroEncoder,
UNSUPPORTED simulator commands, `rig status`. Device time is the test's clock for
anything timed: QEMU is not cycle-accurate and the host's scheduling jitters.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import serial

from firmware_protocol import codec
from firmware_protocol.messages import (
    Ack,
    Fault,
    Hello,
    HelloReply,
    NackReason,
    Ping,
    SetVelocity,
    SimFault,
    SimFaultKind,
    SimHold,
    SimRelease,
    Status,
)
from rig.connect import open_rig
from rig.errors import DeviceFault, UsageError
from tests.firmware.conftest import FIRMWARE, require_tool

REPO = FIRMWARE.parent
EMULATE = FIRMWARE / "emulate"
pytestmark = pytest.mark.realtime


def start_emulator(*args: str) -> tuple[subprocess.Popen, dict]:
    process = subprocess.Popen([sys.executable, str(EMULATE), "--json", *args], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    if not line:
        process.wait(timeout=60)
        pytest.fail(f"firmware/emulate failed ({process.returncode}): {process.stderr.read()}")
    return process, json.loads(line)


FIRMWARE_IDS = {"lm3s6965evb": "rig-fw lm3s 2", "stm32f4": "rig-fw stm32f4 2"}
"""The boards whose images these checks run on (QEMU's lm3s6965evb and netduinoplus2)."""


@pytest.fixture(scope="module", params=sorted(FIRMWARE_IDS))
def emulator(request):
    require_tool("make", "make")
    require_tool("arm-none-eabi-gcc", "gcc-arm-none-eabi and libnewlib-arm-none-eabi")
    require_tool("qemu-system-arm", "qemu-system-arm")
    process, ports = start_emulator("--panel", "--board", request.param)
    ports["board"] = request.param
    try:
        yield ports
    finally:
        process.terminate()
        process.wait(timeout=10)


@pytest.fixture
def rig(emulator):
    opened = open_rig(port=emulator["port"])
    try:
        opened.clear_faults()
    except DeviceFault:
        pass
    opened.clamp(False)
    yield opened
    opened.close()


def panel(emulator, byte: bytes) -> None:
    """Press or release the stand-in's e-stop (E/e) or encoder error (X/x)."""
    fd = os.open(emulator["panel"], os.O_WRONLY | os.O_NOCTTY)
    try:
        os.write(fd, byte)
    finally:
        os.close(fd)


def wait_for(rig, condition, timeout_s: float = 5.0):
    """The first sample that satisfies ``condition`` (device state, not host timing)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sample, _ = rig.latest()
        if sample is not None and condition(sample):
            return sample
        time.sleep(0.005)
    raise AssertionError(f"no sample satisfied the condition within {timeout_s} s; last: {rig.latest()[0]}")


def drive(rig, velocity_m_s: float, seconds: float, rate_hz: float = 500.0) -> None:
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        rig.set_velocity(velocity_m_s)
        time.sleep(1.0 / rate_hz)


def without_stalls(rig, step, tries: int = 3):
    """Run ``step(rig)``; run it again if the watchdog tripped meanwhile.

    Commands go out every few milliseconds here, so a WATCHDOG fault during the step
    means more than the watchdog time without one reaching the firmware: QEMU or this
    process stalled by a busy host (measured here at load 10: about one stall over 100
    ms in 2 s). A device whose watchdog trips too early trips on every try and fails.
    """
    for attempt in range(tries):
        try:
            return step(rig)
        except AssertionError:
            sample, _ = rig.latest()
            if attempt == tries - 1 or sample is None or not sample.faults & Fault.WATCHDOG:
                raise
            rig.clear_faults()
            rig.clamp(False)


def clear_until(rig, faults: Fault, timeout_s: float = 5.0) -> None:
    """ClearFaults until the latched faults are ``faults`` (a panel byte takes a moment)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            rig.clear_faults()
        except DeviceFault:
            pass
        time.sleep(0.01)
        sample, _ = rig.latest()
        if sample.faults == faults or time.monotonic() > deadline:
            assert sample.faults == faults
            return


def test_handshake_and_device_information(rig, emulator):
    info = rig.info
    assert (info.protocol_version, info.firmware_id) == (2, FIRMWARE_IDS[emulator["board"]])
    assert info.stand_in and info.health.reset_cause in ("power_on", "mcu_watchdog")
    # the balance loop on the device, ticked by the board's timer
    assert info.has_controller and info.max_link_grace_s == 0.5
    assert info.loop_rates_hz == {"lm3s6965evb": (500, 1000, 2000), "stm32f4": (500, 1000, 2000, 5000, 10000)}[emulator["board"]]
    assert info.counts_per_turn == 4096 and info.watchdog_s == 0.1
    assert (info.travel_min_m, info.travel_max_m, info.max_velocity_m_s) == (-0.4, 0.4, 1.5)
    assert info.telemetry_rates_hz == (100, 200, 500, 1000)
    rig.start_telemetry(100)
    sample = rig.wait_for_sample(2.0)
    assert not rig.is_simulated and not sample.status & Status.SIMULATED


def test_ping_is_acked_with_its_seq(emulator):
    with serial.Serial(emulator["port"], timeout=0.05) as port:
        decoder = codec.MessageDecoder()

        def answers(until_s: float):
            got = []
            deadline = time.monotonic() + until_s
            while time.monotonic() < deadline:
                got += [m for _s, m in decoder.feed(port.read(4096)) if not type(m).__name__ == "Telemetry"]
                if got:
                    return got
            return got

        for _attempt in range(3):  # as a host does (PROTOCOL.md 5.2): bytes written at open may be lost
            port.write(b"\x00" + codec.encode(Hello(2), 500))
            got = answers(1.0)
            if got:
                break
        assert [type(m) for m in got] == [HelloReply]
        for seq in (501, 65535, 0):
            port.write(codec.encode(Ping(), seq))
            assert answers(2.0) == [Ack(acked_seq=seq, acked_type=0x02)]
        port.write(codec.encode(Hello(2), 1))  # disarm the watchdog again


def test_a_burst_of_frames_is_taken_in_whole_and_the_pass_is_timed(emulator):
    """2000 Pings written at once (18 kB, far more than the 255-byte receive queue): every
    one is acked and the device lost no byte, because a port leaves bytes in the UART
    while its queue is full (QEMU's UARTs then hold the rest back). The device's own
    counters say so, and its worst main-loop pass is measured, in cycles and us alike."""
    count = 2000
    with serial.Serial(emulator["port"], timeout=0.05) as port:
        decoder = codec.MessageDecoder()
        port.write(b"\x00" + codec.encode(Hello(2), 1))
        time.sleep(0.2)
        decoder.feed(port.read(65536))
        frames = b"".join(codec.encode(Ping(), (100 + i) & 0xFFFF) for i in range(count))
        writer = threading.Thread(target=port.write, args=(frames,), daemon=True)  # read meanwhile:
        writer.start()  # QEMU's UART blocks on a full pty
        acked, last = [], time.monotonic()
        while len(acked) < count and time.monotonic() - last < 3.0:
            got = [m.acked_seq for _s, m in decoder.feed(port.read(4096)) if isinstance(m, Ack)]
            if got:
                acked += got
                last = time.monotonic()
        writer.join(timeout=10)
        port.write(codec.encode(Hello(2), 2))  # disarm the watchdog the Pings armed
    assert acked == [(100 + i) & 0xFFFF for i in range(count)]
    rig = open_rig(port=emulator["port"])
    try:
        health = rig.device_health()
    finally:
        rig.close()
    assert health.rx_overruns == 0 and health.rx_frame_errors == 0 and health.tx_frames_dropped == 0
    cpu_hz = {"lm3s6965evb": 50_000_000, "stm32f4": 168_000_000}[emulator["board"]]
    assert health.worst_loop_cycles > 0 and health.worst_loop_s is not None
    assert health.worst_loop_s == pytest.approx(health.worst_loop_cycles / cpu_hz, abs=1e-6)


def test_telemetry_at_the_highest_rate_is_read_on_the_grid(rig):
    """PROTOCOL.md 5.7: each sample is stamped when its sensors were read, and a port reads
    them at the grid points (it wakes when the device asks). A port whose main loop ran
    off the grid (a free-running wake-up timer, a poll at the end of a long pass) reads
    most samples far from their grid point: the median phase and the device's own count
    of late samples show it. QEMU runs on the host's time, so a stalled emulator skips
    grid points (the host sees gaps in device time, never samples read at one moment)."""
    rate = max(rig.info.telemetry_rates_hz)
    period = 1_000_000 // rate
    window = 200  # board_config.sample_window_us of this port
    rig.keepalive(True)
    rig.start_telemetry(rate)
    rig.wait_for_sample(2.0)
    late_before = rig.device_health().late_samples
    before = rig.counters()
    rig.collect(True)
    time.sleep(3.0)
    rig.collect(False)
    samples = rig.drain()
    late_after = rig.device_health().late_samples
    after = rig.counters()
    assert len(samples) > 1000, "fewer than 1000 samples in 3 s"
    stamps = [s.device_time_us for s in samples]
    slots = [t // period for t in stamps]
    assert all(a < b for a, b in zip(slots, slots[1:])), "two samples in one period: a burst, not readings on a grid"
    phases = sorted(t % period for t in stamps)
    assert phases[len(phases) // 2] < window, f"the median reading is {phases[len(phases) // 2]} us off its grid point"
    off = sum(1 for p in phases if p > window)
    # the device counts at least the late readings the host sees (and those of grid points
    # skipped by a stall, read more than a period late, which look on time to the host)
    assert off <= late_after - late_before
    assert after.sequence_gaps == before.sequence_gaps and after.crc_errors == before.crc_errors
    assert all(s.status & Status.TELEMETRY_ON and s.status & Status.STAND_IN for s in samples)
    assert len({s.sequence for s in samples}) == len(samples)


def test_set_velocity_moves_the_stand_in_cart_and_is_refused_beyond_max(rig):
    rig.keepalive(True)
    rig.start_telemetry(1000)
    rig.wait_for_sample(2.0)

    def follow(rig):
        start = rig.latest()[0]
        drive(rig, 0.2, 0.4)
        moving = rig.latest()[0]
        assert moving.commanded_velocity_m_s == pytest.approx(0.2)
        # eq. (1)'s lag, a = 20 1/s: after 0.4 s the velocity is within 0.1 % of the command
        assert moving.cart_velocity_m_s == pytest.approx(0.2, rel=0.01)
        assert moving.cart_position_m > start.cart_position_m + 0.03

    without_stalls(rig, follow)
    nacks = rig.counters().nacks
    rig._send(SetVelocity(2.0))  # beyond max_velocity: sent raw, the driver would clip it
    stopped = wait_for(rig, lambda s: s.commanded_velocity_m_s == 0.0)
    assert rig.counters().nacks == nacks + 1 and rig.last_nack.reason == NackReason.OUT_OF_RANGE
    slowing = wait_for(rig, lambda s: s.device_time_us >= stopped.device_time_us + 20_000)
    if not slowing.faults:
        assert 0.0 < slowing.cart_velocity_m_s < 0.2  # velocity zero: the drive's lag, not a quick stop
    rig.clear_faults()
    drive(rig, -0.2, 0.5)
    rig.set_velocity(0.0)


def test_travel_limit_latches_and_outward_motion_is_refused(rig):
    rig.keepalive(True)
    rig.start_telemetry(1000)
    rig.wait_for_sample(2.0)

    def to_the_limit(rig):
        if rig.latest()[0].cart_position_m > 0.2:  # a try cut short by a stall: start inside again
            clear_until(rig, Fault.NONE)
            drive(rig, -1.0, 0.5)
        drive(rig, 1.5, 0.35)
        tripped = wait_for(rig, lambda s: s.faults, timeout_s=5.0)
        assert tripped.faults == Fault.TRAVEL_LIMIT and tripped.cart_position_m >= 0.4 - 1e-6
        assert wait_for(rig, lambda s: s.cart_velocity_m_s == 0.0).commanded_velocity_m_s == 0.0

    without_stalls(rig, to_the_limit)
    rig.clear_faults()  # at the limit: allowed
    nacks = rig.counters().nacks
    rig.set_velocity(0.1)
    wait_for(rig, lambda s: rig.counters().nacks == nacks + 1)
    assert rig.last_nack.reason == NackReason.OUT_OF_RANGE

    def back_in(rig):
        drive(rig, -1.0, 0.6)
        back = rig.latest()[0]
        assert back.cart_position_m < 0.3 and back.faults == Fault.NONE

    without_stalls(rig, back_in)
    rig.set_velocity(0.0)


def test_watchdog_trip_stops_the_cart_and_latches(rig):
    rig.start_telemetry(1000)

    def moving(rig):
        rig.keepalive(False)
        drive(rig, 0.3, 0.3)
        sample = rig.latest()[0]
        assert sample.cart_velocity_m_s > 0.2 and not sample.faults
        return sample

    rig.collect(True)
    last_command = without_stalls(rig, moving)
    tripped = wait_for(rig, lambda s: s.faults & Fault.WATCHDOG, timeout_s=5.0)
    samples = rig.drain()
    # on the device clock, after the last sample seen while commands flowed and within a
    # second of it (when the last command arrived is not known here: the host's bytes can
    # take tens of ms through a busy QEMU; the trip's timing to the 250 us is checked by
    # firmware/tests/test_device.c)
    assert 0 < tripped.device_time_us - last_command.device_time_us < 1_000_000
    after = [s for s in samples if s.faults & Fault.WATCHDOG]
    assert after and all(s.cart_velocity_m_s == 0.0 and s.commanded_velocity_m_s == 0.0 for s in after)
    nacks = rig.counters().nacks
    rig.keepalive(True)
    rig.set_velocity(0.1)
    wait_for(rig, lambda s: rig.counters().nacks == nacks + 1)
    assert rig.last_nack.reason == NackReason.FAULTED
    clear_until(rig, Fault.NONE)  # again if a stall trips it anew meanwhile
    assert rig.latest()[0].commanded_velocity_m_s == 0.0  # ClearFaults does not restart motion
    drive(rig, -0.3, 0.3)
    rig.set_velocity(0.0)


def test_estop_latches_clamps_and_clear_faults_releases_the_fault_only(rig):
    rig.keepalive(True)
    rig.start_telemetry(1000)
    rig.estop()
    sample = wait_for(rig, lambda s: s.faults & Fault.ESTOP)
    assert sample.status & Status.CLAMPED and sample.commanded_velocity_m_s == 0.0
    # the quick stop brakes with the drive enabled for the stop-hold time (200 ms), then it is disabled
    released = wait_for(rig, lambda s: not s.status & Status.DRIVE_ENABLED)
    assert 0.15e6 <= released.device_time_us - sample.device_time_us <= 0.25e6 + 20e3
    assert released.faults & Fault.ESTOP and released.status & Status.CLAMPED
    with pytest.raises(DeviceFault, match="estop"):
        rig._request(SetVelocity(0.1))  # a refused SetVelocity is answered: Nack(FAULTED)
    rig.clear_faults()
    cleared = wait_for(rig, lambda s: s.faults == Fault.NONE)
    assert cleared.status & Status.CLAMPED
    rig.clamp(False)
    assert wait_for(rig, lambda s: not s.status & Status.CLAMPED).status & Status.DRIVE_ENABLED


def test_clear_faults_checks_the_cause(rig, emulator):
    rig.keepalive(True)
    rig.start_telemetry(1000)
    panel(emulator, b"E")  # the stand-in's e-stop button, held
    wait_for(rig, lambda s: s.faults & Fault.ESTOP and s.status & Status.CLAMPED)
    panel(emulator, b"X")  # and an encoder error
    wait_for(rig, lambda s: s.faults & Fault.ENCODER)
    with pytest.raises(DeviceFault):
        rig.clear_faults()
    assert rig.last_nack.reason == NackReason.CAUSE_PRESENT
    time.sleep(0.05)
    assert rig.latest()[0].faults == Fault.ESTOP | Fault.ENCODER
    panel(emulator, b"e")
    clear_until(rig, Fault.ENCODER)  # ESTOP goes, ENCODER stays while its cause does
    assert rig.last_nack.reason == NackReason.CAUSE_PRESENT
    panel(emulator, b"x")
    clear_until(rig, Fault.NONE)
    assert rig.latest()[0].status & Status.CLAMPED  # the button's clamp stays until released
    rig.clamp(False)


def test_zero_encoder_and_the_fixed_stand_in_angle(rig):
    rig.start_telemetry(1000)
    rig.zero_encoder()
    rig.wait_for_sample(2.0)
    zeroed = wait_for(rig, lambda s: True)
    assert zeroed.angle_rad == 0.0


def test_simulator_commands_are_unsupported(rig):
    assert rig.simulator is None  # the driver offers them only to a simulated rig
    for command in (SimHold(0.5), SimRelease(), SimFault(SimFaultKind.PUSH, 0.1)):
        with pytest.raises(UsageError, match="not supported"):
            rig._request(command)  # sent anyway: the firmware answers Nack(UNSUPPORTED)
        assert rig.last_nack.reason == NackReason.UNSUPPORTED


def test_rig_status_command(emulator):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    done = subprocess.run([sys.executable, "-m", "rig.cli", "status", "--port", emulator["port"]], capture_output=True,
                          text=True, timeout=60, env=env, cwd=REPO)
    assert done.returncode == 0, done.stderr
    assert f"{FIRMWARE_IDS[emulator['board']]} (protocol 2, stand-in plant)" in done.stdout and "faults none" in done.stdout


def children_of(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from /proc, no procps needed)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_emulate_stops_qemu_when_it_is_killed(emulator, how):
    process, ports = start_emulator()
    assert Path(ports["port"]).exists() and set(ports) == {"port"}
    qemu = children_of(process.pid)
    assert len(qemu) == 1
    process.send_signal(how)
    status = process.wait(timeout=10)
    assert status == {signal.SIGTERM: 143, signal.SIGINT: 130, signal.SIGKILL: -9}[how]
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and os.path.exists(f"/proc/{qemu[0]}"):
        time.sleep(0.05)
    assert not os.path.exists(f"/proc/{qemu[0]}") or "zombie" in Path(f"/proc/{qemu[0]}/status").read_text()


def test_angle_is_the_stand_ins_fixed_reading(emulator):
    with open_rig(port=emulator["port"]) as opened:
        opened.start_telemetry(100)
        sample = opened.wait_for_sample(2.0)
        # 1234 counts of 4096 before any ZeroEncoder of this test module's run, else 0
        assert sample.angle_rad in (0.0, pytest.approx(1234 * 2 * math.pi / 4096))
