"""The emulated firmware's link: how fast QEMU carries bytes to and from it; run by hand.

    python benchmarks/bench_emulated.py [--seconds 5] [--pings 2000]

Starts `firmware/emulate` (lm3s6965evb under QEMU, UART0 on a pty) and measures, on the
host's clock (these are figures of the emulated link, not of the firmware: QEMU is not
cycle-accurate):

- host -> device: a burst of Ping frames written at once, until the last Ack is back;
  bytes per second the firmware received (Ping frames are 9 bytes);
- a 1 kHz SetVelocity stream (13 kB/s, the most a control loop sends) for --seconds
  with 1 kHz telemetry coming back: commands lost (the device's commanded velocity in
  telemetry against what was sent), watchdog trips, telemetry samples and gaps;
- Ping -> Ack round trips, p50 and p99.

Prints the load average with the figures; QEMU on a busy host stalls now and then.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import serial

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_protocol import codec  # noqa: E402
from firmware_protocol.messages import (  # noqa: E402
    Ack,
    ClearFaults,
    Fault,
    Hello,
    HelloReply,
    Ping,
    SetVelocity,
    StartTelemetry,
    StopTelemetry,
    Telemetry,
)

EMULATE = Path(__file__).resolve().parents[1] / "firmware" / "emulate"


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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--pings", type=int, default=2000)
    args = parser.parse_args()
    emulator = subprocess.Popen([sys.executable, str(EMULATE), "--json"], stdout=subprocess.PIPE, text=True)
    try:
        port = json.loads(emulator.stdout.readline())["port"]
        link = Link(port)
        link.port.write(b"\x00")
        link.send(Hello(1))
        deadline = time.monotonic() + 2
        while not any(isinstance(m, HelloReply) for _s, m in link.read()):
            if time.monotonic() > deadline:
                sys.exit("bench_emulated: no HelloReply")

        # host -> device burst
        frames = b"".join(codec.encode(Ping(), (link.seq + i) & 0xFFFF) for i in range(args.pings))
        link.seq = (link.seq + args.pings) & 0xFFFF
        start = time.monotonic()
        link.port.write(frames)
        acks = 0
        while acks < args.pings and time.monotonic() - start < 60:
            acks += sum(isinstance(m, Ack) for _s, m in link.read())
        burst_s = time.monotonic() - start
        print(f"host -> device: {args.pings} Pings ({len(frames)} B) in {burst_s:.2f} s = {len(frames) / burst_s / 1e3:.1f} kB/s, "
              f"{acks} Acks")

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
                faulted = bool(m.faults)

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
        lateness_ms = np.array([(first_seen[v] - t) * 1e3 for v, t in sent.items() if v in first_seen])
        t = np.array([s.device_time_us for s in samples])
        print(f"1 kHz SetVelocity for {args.seconds:g} s: {len(sent)} sent ({len(sent) * 13 / args.seconds / 1e3:.1f} kB/s); "
              f"{len(lateness_ms)} seen as commanded_velocity in telemetry (a 1 kHz sample misses those replaced within "
              f"its period), first seen after p50 {np.percentile(lateness_ms, 50):.1f} ms, p99 {np.percentile(lateness_ms, 99):.1f} ms, "
              f"max {lateness_ms.max():.1f} ms; {len(samples)} samples, device-time steps {sorted(set(np.diff(t).tolist()))[:4]} us, "
              f"{trips} watchdog trips, host sequence gaps {link.decoder.counters.sequence_gaps}")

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
        link.send(Hello(1))
        print(f"Ping -> Ack: p50 {np.percentile(times_us, 50):.0f} us, p99 {np.percentile(times_us, 99):.0f} us")
        load = os.getloadavg()
        print(f"load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
