"""Benchmark: what the live view costs in CPU, per message, with one client subscribed.

CPU time is less at the mercy of other work on the machine than the loop's timing, so
this complements ``bench_loop.py --live``. It starts a `rig.live.LiveServer`, a client
in a process of its own (benchmarks/live_client.py) subscribed to a channel with the
balance tick's layout (152-byte messages), and puts ``--messages`` ticks at ``--rate``
(paced by sleeping, like the tick log's writer thread), several rounds. It reports:

- ``put``: the producer's cost per message (what the tick log's writer thread pays),
  thread CPU time over the puts;
- ``process``: the whole process's CPU time per message (producer, our publisher thread
  and the SDK's threads encoding and sending), less the same pacing without a server;
- what the client received of what was sent.

    python benchmarks/bench_live.py [--messages 20000] [--rate 2000] [--rounds 3]

Failure modes: exits with a message when the client does not subscribe.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rig.control.ticklog import TICK_FIELDS, TICK_SCHEMA, TICK_TOPIC  # noqa: E402
from rig.live import LiveAddress, LiveServer  # noqa: E402
from rig.logio.schema import Field, Layout  # noqa: E402

LAYOUT = Layout(TICK_SCHEMA, [Field(name, "float64") for name in TICK_FIELDS])


def paced(n: int, rate_hz: float, action) -> tuple[float, float]:
    """Call ``action(i)`` n times at ``rate_hz`` in bursts of 8 (as the tick log's writer
    is woken every 8 ticks); returns (thread CPU s spent in the actions, process CPU s)."""
    period = 8.0 / rate_hz
    start_process = time.process_time()
    in_actions = 0.0
    next_t = time.monotonic()
    for first in range(0, n, 8):
        t0 = time.thread_time()
        for i in range(first, min(first + 8, n)):
            action(i)
        in_actions += time.thread_time() - t0
        next_t += period
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return in_actions, time.process_time() - start_process


def one_round(n: int, rate_hz: float) -> dict:
    payloads = [LAYOUT.pack((float(i),) + (0.5,) * (len(TICK_FIELDS) - 1)) for i in range(256)]
    _idle, baseline = paced(n, rate_hz, lambda i: None)
    server = LiveServer(LiveAddress("127.0.0.1", 0), name="bench_live")
    try:
        channel = server.channel(TICK_TOPIC, LAYOUT)
        client = subprocess.Popen(
            [sys.executable, str(ROOT / "benchmarks" / "live_client.py"), server.url, "--topics", TICK_TOPIC],
            stdout=subprocess.PIPE, text=True,
        )
        if client.stdout.readline().strip() != "ready":
            client.kill()
            raise SystemExit("bench_live: the client did not subscribe")
        deadline = time.monotonic() + 10
        while not channel.subscribers and time.monotonic() < deadline:
            time.sleep(0.01)
        put = server.put
        in_puts, process = paced(n, rate_hz, lambda i: put(channel, 1_700_000_000_000_000_000 + i * 1_000_000, payloads[i & 255]))
        server.flush()
        sent, dropped = channel.published, channel.dropped
    finally:
        server.close()
    received = json.loads(client.communicate(timeout=30)[0].strip().splitlines()[-1])["counts"].get(TICK_TOPIC, 0)
    return {
        "put_us": 1e6 * in_puts / n,
        "process_us": 1e6 * (process - baseline) / n,
        "sent": sent,
        "dropped": dropped,
        "received": received,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--messages", type=int, default=20_000)
    parser.add_argument("--rate", type=float, default=2000.0, help="messages per second (1 kHz ticks + 1 kHz telemetry: 2000)")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    load = os.getloadavg()[0]
    print("| round | put, producer thread | whole process | at the rate, of one core | sent | dropped | received |")
    print("|---|---|---|---|---|---|---|")
    for k in range(args.rounds):
        r = one_round(args.messages, args.rate)
        print(
            f"| {k + 1} | {r['put_us']:.2f} us | {r['process_us']:.1f} us | {r['process_us'] * args.rate / 1e4:.1f} % "
            f"| {r['sent']} | {r['dropped']} | {r['received']} ({100 * r['received'] / max(r['sent'], 1):.2f} %) |"
        )
    print(f"{args.messages} messages of {LAYOUT.size} bytes at {args.rate:g}/s a round; load average (1 min) before: {load:.2f} "
          f"on {os.cpu_count()} CPUs, after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
