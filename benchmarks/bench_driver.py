"""Driver over the pty simulator, in real time: command round trip and telemetry age.

Run by hand: `python benchmarks/bench_driver.py [--seconds S] [--reader both|fd|pyserial]`. Prints the Ping -> Ack
round-trip percentiles, the age of the newest sample as a 1 kHz loop would see it, and
the link counters (CRC errors, sequence gaps) over the run. Figures go in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from firmware_protocol.messages import Ping
from rig.connect import open_rig
from rig.sim.pty_server import PtyServer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--reader", choices=["both", "fd", "pyserial"], default="both",
                        help="the SerialLink reader: select+os.read on the descriptor, pyserial's read, or both side by side")
    args = parser.parse_args()
    for reader in (["fd", "pyserial"] if args.reader == "both" else [args.reader]):
        print(f"-- reader: {reader}")
        measure(args.seconds, reader)


def measure(seconds: float, reader: str) -> None:
    from rig.driver import serial_link as link

    original = link.SerialLink._reader
    if reader == "pyserial":
        link.SerialLink._reader = lambda self, on_bytes, on_idle: self._read_pyserial(on_bytes, on_idle)
    try:
        _measure(seconds)
    finally:
        link.SerialLink._reader = original


def _measure(seconds: float) -> None:
    with PtyServer() as server:
        rig = open_rig(port=server.port)
        try:
            round_trips = []
            for _ in range(500):
                start = time.perf_counter()
                rig._request(Ping())
                round_trips.append(time.perf_counter() - start)
            rig.start_telemetry(1000)
            rig.wait_for_sample(1.0)
            ages = []
            deadline = time.monotonic()
            end = deadline + seconds
            while deadline < end:
                deadline += 1e-3
                rig.clock.sleep_until(deadline)
                _sample, age = rig.latest()
                ages.append(age)
                rig.set_velocity(0.0)
            counters = rig.counters()
        finally:
            rig.close()
    rt = np.array(round_trips) * 1e6
    age = np.array(ages) * 1e6
    print(f"Ping->Ack round trip over pty: p50 {np.percentile(rt, 50):.0f} us, p99 {np.percentile(rt, 99):.0f} us, max {rt.max():.0f} us (n={rt.size})")
    print(f"newest-sample age at 1 kHz: p50 {np.percentile(age, 50):.0f} us, p99 {np.percentile(age, 99):.0f} us, max {age.max():.0f} us (n={age.size})")
    print(f"link: {counters.telemetry_samples} samples, {counters.crc_errors} CRC errors, {counters.sequence_gaps} sequence gaps, {counters.resyncs} resyncs")


if __name__ == "__main__":
    main()
