"""The emulated firmware: how fast QEMU carries bytes to and from it, and its worst main-loop pass; run by hand.

    python benchmarks/bench_emulated.py [--board lm3s6965evb|stm32f4|both] [--seconds 5]
                                        [--pings 2000] [--shift 3] [--bursts 400]

Starts `firmware/emulate` for each board (lm3s6965evb, or netduinoplus2 for the STM32F4
port; the protocol UART on a pty) and measures, on the host's clock (figures of the
emulated link, not of the firmware: QEMU is not cycle-accurate and paces its UARTs its
own way):

- host -> device: a burst of Ping frames written at once, until the last Ack is back
  (or none came for 1 s); bytes per second the firmware took in (Ping frames are 9
  bytes) and the bytes it dropped for want of room (QEMU's UARTs deliver as fast as the
  guest reads, not at a baud rate: a long burst outruns the main loop there, which at
  1 Mbaud on hardware it does not);
- a 1 kHz SetVelocity stream (13 kB/s, the most a control loop sends) for --seconds
  with 1 kHz telemetry coming back: commands seen in telemetry, watchdog trips, samples,
  their device-time steps, late samples the device counted;
- Ping -> Ack round trips, p50 and p99.

Then the worst main-loop pass in instructions: the board boots again under
`-icount shift=SHIFT,sleep=on` (each instruction 2^SHIFT ns of guest time, so the
device's cycle counter counts instructions times a constant), runs telemetry at 1 kHz
while --bursts bursts of GetDiagnostics frames (7 to a 64-byte receive chunk, the
costliest answer per byte received) and SetVelocity arrive, and reads Diagnostics'
worst_loop_cycles: instructions = cycles / CPU clock x 1e9 / 2^SHIFT. The lm3s counts
CPU cycles (SysTick); QEMU's STM32F4 has no DWT cycle counter, so there the count
comes from the microsecond clock (1 us = 1000 / 2^SHIFT instructions: the resolution).
The worst pass is the one seen: bursts that line up with a telemetry sample and the
largest receive chunk make it; more --bursts make that likelier.

Then (``--loop``, or alone with ``--loop-only``) the balance loop's tick in instructions:
the board boots under -icount again, the nominal design's loads (zero gains, so that the
stand-in's fixed encoder angle and still cart keep the loop running; a product costs the
same for any coefficient in the fixed point) and an angle limit of pi are loaded, and on
a fresh boot each, at the slowest and the fastest rate the board offers, the loop only
tracks (loaded, not armed: the tick's reading and tracking estimate), balances, or swings
up for --loop-seconds with pings only (no telemetry); Diagnostics' worst_tick_cycles (the
longest main-loop pass that ran a tick: the tick with the board's and the stand-in's work
and a Ping's answer) is read after each, in instructions, with what it leaves of a 10 kHz period on a 168 MHz
Cortex-M4F at one instruction a cycle (an M4 takes 1-3 cycles for a load, a 64-bit
multiply-accumulate 1-2, a taken branch 2-4: read the figure as a lower bound, the
headroom as an upper one).

Prints the load average with the figures; QEMU on a busy host stalls now and then.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import serial

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_protocol import codec  # noqa: E402
from firmware_protocol.messages import (  # noqa: E402
    PROTOCOL_VERSION,
    Ack,
    Arm,
    ArmMode,
    ClearFaults,
    Diagnostics,
    Disarm,
    Fault,
    GetCapabilities,
    GetDiagnostics,
    Hello,
    HelloReply,
    LoadEstimator,
    LoadGain,
    LoadLimits,
    LoadSwingUp,
    Ping,
    SetVelocity,
    StartTelemetry,
    StopTelemetry,
    Telemetry,
)

EMULATE = Path(__file__).resolve().parents[1] / "firmware" / "emulate"
CPU_HZ = {"lm3s6965evb": 50_000_000, "stm32f4": 168_000_000}


class Link:
    def __init__(self, port: str):
        self.port = serial.Serial(port, timeout=0)
        self.decoder = codec.MessageDecoder()
        self.seq = 0

    def send(self, message) -> int:
        seq = self.seq
        self.seq = (self.seq + 1) & 0xFFFF
        self.port.write(codec.encode(message, seq))
        return seq

    def read(self):
        return self.decoder.feed(self.port.read(65536))

    def hello(self) -> HelloReply:
        self.port.write(b"\x00")
        for _attempt in range(3):
            self.send(Hello(PROTOCOL_VERSION))
            deadline = time.monotonic() + 2
            while time.monotonic() < deadline:
                for _s, m in self.read():
                    if isinstance(m, HelloReply):
                        return m
        sys.exit("bench_emulated: no HelloReply")

    def diagnostics(self) -> Diagnostics:
        seq = self.send(GetDiagnostics())
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            for _s, m in self.read():
                if isinstance(m, Diagnostics) and m.acked_seq == seq:
                    return m
        sys.exit("bench_emulated: no Diagnostics")


def emulate(board: str, *extra: str) -> tuple[subprocess.Popen, str]:
    process = subprocess.Popen([sys.executable, str(EMULATE), "--json", "--board", board, *extra],
                               stdout=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    if not line:
        process.wait(timeout=60)
        sys.exit(f"bench_emulated: firmware/emulate --board {board} failed")
    return process, json.loads(line)["port"]


def link_figures(board: str, args) -> None:
    emulator, port = emulate(board)
    try:
        link = Link(port)
        link.hello()

        # host -> device burst
        frames = b"".join(codec.encode(Ping(), (link.seq + i) & 0xFFFF) for i in range(args.pings))
        link.seq = (link.seq + args.pings) & 0xFFFF
        start = time.monotonic()
        # written from a thread while this one reads: QEMU's UART models write to the pty
        # with a blocking write, so a client that writes without reading stops the machine
        writer = threading.Thread(target=link.port.write, args=(frames,), daemon=True)
        writer.start()
        acks, last_ack = 0, start
        while acks < args.pings and time.monotonic() - last_ack < 1.0:
            got = sum(isinstance(m, Ack) for _s, m in link.read())
            if got:
                acks, last_ack = acks + got, time.monotonic()
        burst_s = last_ack - start
        writer.join(timeout=5)
        overruns = link.diagnostics().rx_overruns
        print(f"  host -> device: {args.pings} Pings ({len(frames)} B) written at once, {acks} Acks back in "
              f"{burst_s:.2f} s = {acks * len(frames) / args.pings / burst_s / 1e3:.1f} kB/s taken in; "
              f"{overruns} bytes the device had no room for (receive overruns)")

        # 1 kHz SetVelocity with 1 kHz telemetry: is each command followed, and how late?
        link.send(StartTelemetry(1000))
        sent: dict[int, float] = {}
        first_seen: dict[int, float] = {}
        samples: list[Telemetry] = []
        trips = 0
        faulted = False

        def take():
            nonlocal trips, faulted
            now = time.monotonic()
            for _s, m in link.read():
                if not isinstance(m, Telemetry):
                    continue
                samples.append(m)
                first_seen.setdefault(round(m.commanded_velocity_m_s * 1e6), now)
                if m.faults & Fault.WATCHDOG and not faulted:
                    trips += 1
                    link.send(ClearFaults())
                faulted = bool(m.faults & ~Fault.DEVICE_RESET)

        start = time.monotonic()
        i = 0
        while time.monotonic() - start < args.seconds:
            i += 1
            velocity_um_s = 100_000 + i  # a new value each time, so each one can be recognised
            link.send(SetVelocity(velocity_um_s / 1e6))
            sent[velocity_um_s] = time.monotonic()
            take()
            next_t = start + i / 1000
            while time.monotonic() < next_t:
                pass
        time.sleep(0.05)
        take()
        link.send(SetVelocity(0.0))
        link.send(StopTelemetry())
        time.sleep(0.05)
        take()
        lateness_ms = np.array([(first_seen[v] - t) * 1e3 for v, t in sent.items() if v in first_seen])
        t = np.array([s.device_time_us for s in samples])
        steps = sorted(set(np.diff(t).tolist()))
        faults = Fault(0)
        for sample in samples:
            faults |= sample.faults
        late = link.diagnostics().late_samples
        seen = (f"first seen after p50 {np.percentile(lateness_ms, 50):.1f} ms, p99 {np.percentile(lateness_ms, 99):.1f} ms, "
                f"max {lateness_ms.max():.1f} ms" if len(lateness_ms) else "none seen")
        print(f"  1 kHz SetVelocity for {args.seconds:g} s: {len(sent)} sent ({len(sent) * 13 / args.seconds / 1e3:.1f} kB/s); "
              f"{len(lateness_ms)} seen as commanded_velocity in telemetry (a 1 kHz sample misses those replaced "
              f"within its period), {seen}")
        print(f"  telemetry: {len(samples)} samples ({len(samples) * 37 / args.seconds / 1e3:.1f} kB/s), device-time "
              f"steps {steps[:4]}{' ...' if len(steps) > 4 else ''} us, {late} late samples counted by the device, "
              f"{trips} watchdog trips, faults seen {faults!r}, host sequence gaps {link.decoder.counters.sequence_gaps}")

        # round trips
        times = []
        for _ in range(300):
            seq = link.send(Ping())
            t0 = time.perf_counter()
            got = False
            while not got and time.perf_counter() - t0 < 1:
                got = any(isinstance(m, Ack) and m.acked_seq == seq for _s, m in link.read())
            times.append(time.perf_counter() - t0)
        times_us = np.array(times) * 1e6
        link.send(Hello(PROTOCOL_VERSION))
        print(f"  Ping -> Ack: p50 {np.percentile(times_us, 50):.0f} us, p99 {np.percentile(times_us, 99):.0f} us")
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)


def instructions(board: str, cycles: int, shift: int) -> float:
    return cycles / CPU_HZ[board] * 1e9 / 2**shift


def worst_pass(board: str, args) -> None:
    emulator, port = emulate(board, "--icount", str(args.shift))
    try:
        link = Link(port)
        link.hello()
        idle = link.diagnostics()
        link.send(StartTelemetry(1000))
        answers = 0
        for i in range(args.bursts):
            burst = b"".join(codec.encode(GetDiagnostics(), (link.seq + k) & 0xFFFF) for k in range(7))
            link.seq = (link.seq + 7) & 0xFFFF
            link.port.write(burst + codec.encode(SetVelocity(0.01 * (i % 3 - 1)), link.seq))
            link.seq = (link.seq + 1) & 0xFFFF
            # paced by the answers (QEMU's STM32 USART takes bytes in slowly), then a
            # different phase of the 1 ms telemetry grid for each burst
            got, deadline = 0, time.monotonic() + 0.5
            while got < 7 and time.monotonic() < deadline:
                got += sum(isinstance(m, Diagnostics) for _s, m in link.read())
            answers += got
            time.sleep(0.0003 * (i % 7))
        link.send(SetVelocity(0.0))
        link.send(StopTelemetry())
        time.sleep(0.1)
        link.read()
        busy = link.diagnostics()
        for label, d in (("after the handshake", idle), (f"after {args.bursts} bursts", busy)):
            print(f"  worst main-loop pass {label}: {d.worst_loop_cycles} cycles = "
                  f"{instructions(board, d.worst_loop_cycles, args.shift):.0f} instructions "
                  f"(worst_loop_us {d.worst_loop_us} at 2^{args.shift} ns per instruction)")
        print(f"  ({answers} Diagnostics answered during the bursts, {busy.late_samples} late samples, "
              f"{busy.rx_overruns} receive overruns, {busy.tx_frames_dropped} frames dropped)")
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)


def request(link: Link, message, timeout_s: float = 30.0):
    """Send and wait for the Ack / Nack (or the query's answer) of ``message``."""
    seq = link.send(message)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for _s, m in link.read():
            if getattr(m, "acked_seq", None) == seq:
                return m
    sys.exit(f"bench_emulated: no answer to {type(message).__name__}")


def worst_tick(board: str, args) -> None:
    """The worst pass with a tick, each rate (the slowest and fastest offered) and mode on
    a fresh boot (Diagnostics' worst figures count from power-on)."""
    emulator, port = emulate(board)
    try:
        link = Link(port)
        link.hello()
        rates = request(link, GetCapabilities()).loop_rates_hz
        link.send(Hello(PROTOCOL_VERSION))
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)
    if not rates:
        print("  no balance loop on this image")
        return
    for rate in sorted({min(rates), max(rates)}):
        for mode in (None, ArmMode.BALANCE, ArmMode.SWING_UP):
            tick_figure(board, rate, mode, args)


def tick_figure(board: str, rate: int, mode, args) -> None:
    from rig.control.config import BalanceConfig
    from rig.plant import upright_energy

    emulator, port = emulate(board, "--icount", str(args.shift))
    try:
        link = Link(port)
        link.hello()
        upright = float(upright_energy(BalanceConfig().nominal_plant.parameters().vector()))
        period = 1.0 / rate
        beta = 0.2
        rows = [(1.0, period, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, period), (0.0, 0.0, 0.0, 1.0)]
        corrections = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, beta / period)]
        loads = [ClearFaults(), LoadGain(rate, (0.0, 0.0, 0.0, 0.0, 0.0))]
        loads += [LoadEstimator(i, rows[i], 0.001, corrections[i]) for i in range(4)]
        loads += [LoadLimits(0.0, 3.141593, 0.05, 1.0, 6.0, 0.5, 1, beta),
                  LoadSwingUp(upright / 2, 0.05, 4.0, 20 / upright, 1.04 * upright, 20.0, 3.0, 1.0, 0.01 * upright, 0.2,
                              1.4 * upright, 0.25, 3.0, 0.2 * upright, 60.0, 3)]
        for message in loads:
            answer = request(link, message)
            if not isinstance(answer, Ack):
                sys.exit(f"bench_emulated: {type(message).__name__} refused: {answer}")
        time.sleep(0.05)  # two ticks tracked before Arm
        name = "tracking" if mode is None else mode.name.lower()
        answer = request(link, Arm(mode) if mode is not None else Ping())
        if not isinstance(answer, Ack):
            print(f"  {rate} Hz {name}: Arm refused ({answer})")
            return
        end = time.monotonic() + args.loop_seconds
        while time.monotonic() < end:
            link.send(Ping())
            time.sleep(0.02)
            link.read()
        d = request(link, GetDiagnostics())
        request(link, Disarm())
        n = instructions(board, d.worst_tick_cycles, args.shift)
        # the STM32F4's cycles come from its microsecond clock in QEMU (no DWT), the lm3s's are SysTick's
        resolution = 1000 / 2**args.shift if board == "stm32f4" else instructions(board, 1, args.shift)
        print(f"  {rate:5d} Hz {name:8s}: worst pass with a tick {d.worst_tick_cycles} cycles = {n:.0f} "
              f"instructions (resolution {resolution:.3g}; the worst pass of all {d.worst_loop_cycles} cycles); "
              f"at 1 instruction a cycle on a 168 MHz M4F {n / 168:.1f} us, {n / 16_800:.0%} of a 10 kHz period")
        link.send(Hello(PROTOCOL_VERSION))
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--board", choices=("lm3s6965evb", "stm32f4", "both"), default="both")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--pings", type=int, default=2000)
    parser.add_argument("--shift", type=int, default=3, help="-icount shift for the worst pass (default 3: 8 ns)")
    parser.add_argument("--bursts", type=int, default=400)
    parser.add_argument("--loop", action="store_true", help="also the balance loop's worst tick in instructions")
    parser.add_argument("--loop-only", action="store_true", help="only the balance loop's worst tick")
    parser.add_argument("--loop-seconds", type=float, default=2.0, help="seconds of ticks per rate and mode (host time)")
    args = parser.parse_args()
    boards = ("lm3s6965evb", "stm32f4") if args.board == "both" else (args.board,)
    for board in boards:
        print(f"{board}:")
        if not args.loop_only:
            link_figures(board, args)
            worst_pass(board, args)
        if args.loop or args.loop_only:
            worst_tick(board, args)
    load = os.getloadavg()
    print(f"load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
