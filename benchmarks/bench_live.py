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

``--loop S`` measures instead what the live path costs a 1 kHz loop paced as the balance
loop is (RealClock sleep-then-spin, `RealtimeSession`: SCHED_FIFO, mlockall, gc frozen),
without the pty simulator, whose kernel path a loaded machine stalls: each tick hands a
telemetry sample to a stand-in driver (collected, as `rig balance --live` has the real
one do) and a tick to a `McapTickLog`. Rounds alternate: without the live view, with it
and a client, and (``--stall T``) with a client that stops reading for T s, 2 s in.
Reported: deadline misses, period jitter p99/max, ticks and telemetry received, and the
process's resident memory as the client sampled it.

    python benchmarks/bench_live.py [--messages 20000] [--rate 2000] [--rounds 3]
    python benchmarks/bench_live.py --loop 10 --rounds 3 --stall 5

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


class StandInRig:
    """What `RigTelemetryFeed` needs of a rig: collect, drain, clock; the loop pushes samples."""

    def __init__(self, clock):
        import collections
        import threading

        self.clock = clock
        self._samples = collections.deque()
        self._lock = threading.Lock()
        self.collecting = False

    def collect(self, enabled):
        self.collecting = enabled

    def push(self, sample):
        if self.collecting:
            with self._lock:
                self._samples.append(sample)

    def drain(self):
        with self._lock:
            out = list(self._samples)
            self._samples.clear()
        return out


def loop_round(duration_s: float, mode: str, stall_s: float) -> dict:
    """One paced 1 kHz run; ``mode``: "off", "client" or "stall"."""
    import tempfile

    import numpy as np

    from firmware_protocol.messages import Fault, Status
    from rig.control.config import load_balance_config
    from rig.control.loop import DurationHistogram
    from rig.control.realtime import RealtimeSession
    from rig.control.ticklog import McapTickLog
    from rig.interface import RealClock, Sample
    from rig.live.feeds import RigTelemetryFeed
    from rig.logio import TELEMETRY_TOPIC, read_channel

    config = load_balance_config(None)
    clock = RealClock(spin_s=config.realtime.spin_s)
    rig = StandInRig(clock)
    period = 1e-3
    ticks = int(duration_s / period)
    server = feed = client = None
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "loop.mcap"
        if mode != "off":
            server = LiveServer(LiveAddress("127.0.0.1", 0), name="bench_live")
            feed = RigTelemetryFeed(server, rig)
        log = McapTickLog(path, tap=server.tap() if server is not None else None)
        if server is not None:
            client = subprocess.Popen(
                [sys.executable, str(ROOT / "benchmarks" / "live_client.py"), server.url, "--topics", TICK_TOPIC, TELEMETRY_TOPIC,
                 "--pid", str(os.getpid()), "--stall", str(stall_s if mode == "stall" else 0.0), "--stall-at", "2"],
                stdout=subprocess.PIPE, text=True,
            )
            if client.stdout.readline().strip() != "ready":
                client.kill()
                raise SystemExit("bench_live: the client did not subscribe")
            deadline = time.monotonic() + 10
            while not all(c.subscribers for c in server.channels.values()) and time.monotonic() < deadline:
                time.sleep(0.01)
        jitter = DurationHistogram()
        misses = 0
        values = [0.0] * len(TICK_FIELDS)
        epoch_ns = time.time_ns()
        try:
            with RealtimeSession(config.realtime) as session:
                t0 = clock.now()
                next_t = t0 + period
                last = None
                for i in range(ticks):
                    clock.sleep_until(next_t)
                    wake = clock.now()
                    rig.push(Sample(i * 1000, 3.1, 0.0, 0.0, 0.0, Status.DRIVE_ENABLED, Fault.NONE, wake, i & 0xFFFF))
                    values[0], values[2], values[17] = float(i), wake - t0, float(misses)
                    log.tick(epoch_ns + int((wake - t0) * 1e9), tuple(values))
                    if last is not None:
                        jitter.add(abs(wake - last - period))
                    last = wake
                    next_t += period
                    after = clock.now()
                    if after > next_t:
                        missed = int((after - next_t) / period) + 1
                        next_t += missed * period
                        misses += missed
                notes = session.notes
        finally:
            if feed is not None:
                feed.stop()
            log.close()
            if server is not None:
                server.close()
        logged = read_channel(path, TICK_TOPIC).values
    received = json.loads(client.communicate(timeout=30)[0].strip().splitlines()[-1]) if client is not None else None
    window = None
    if received and received["stall"]["from_s"] is not None:
        first = (received["first_log_time_ns"][TICK_TOPIC] - epoch_ns) * 1e-9
        window = (first + received["stall"]["from_s"], first + received["stall"]["to_s"])
    else:
        window = (2.0, 2.0 + (stall_s or 5.0))
    inside = (logged["actual_wake_s"] >= window[0]) & (logged["actual_wake_s"] <= window[1])
    in_window = int(np.ptp(logged["deadline_misses"][inside])) if inside.sum() > 1 else 0
    return {
        "mode": mode, "misses": misses, "window_misses": in_window, "jitter_us": jitter.summary_us(), "ticks": ticks,
        "logged": len(logged), "dropped": server.dropped if server is not None else 0,
        "received": received["counts"] if received else None, "rss_kib": received["rss_kib"] if received else None,
        "telemetry_sent": server.stats()["channels"][TELEMETRY_TOPIC]["published"] if server is not None else 0,
        "notes": notes,
    }


def loop_main(args) -> int:
    from rig.logio import TELEMETRY_TOPIC

    load = os.getloadavg()[0]
    modes = ["off", "client"] + (["stall"] if args.stall > 0 else [])
    print("| round | live view | misses | misses in the stall window | jitter p99/max | ticks received | telemetry received "
          "| dropped | memory first/max/last | load |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    notes = set()
    for k in range(args.rounds):
        for mode in modes:
            r = loop_round(args.loop, mode, args.stall)
            notes |= set(r["notes"])
            j, got = r["jitter_us"], r["received"]
            ticks = telemetry = memory = ""
            if got is not None:
                ticks = f"{got.get(TICK_TOPIC, 0)} / {r['logged']} ({100 * got.get(TICK_TOPIC, 0) / max(r['logged'], 1):.2f} %)"
                sent = r["telemetry_sent"]
                telemetry = f"{got.get(TELEMETRY_TOPIC, 0)} / {sent} sent ({100 * got.get(TELEMETRY_TOPIC, 0) / max(sent, 1):.2f} %)"
                m = r["rss_kib"]
                memory = f"{m['first'] / 1024:.1f} / {m['max'] / 1024:.1f} / {m['last'] / 1024:.1f} MiB" if m else ""
            label = {"off": "off", "client": "one client", "stall": f"client stalls {args.stall:g} s"}[mode]
            print(f"| {k + 1} | {label} | {r['misses']} | {r['window_misses']} | {j['p99']:.0f} / {j['max']:.0f} us | {ticks} | {telemetry} "
                  f"| {r['dropped'] if got is not None else ''} | {memory} | {os.getloadavg()[0]:.1f} |")
    print(f"{args.loop:g} s at 1 kHz a run; load average (1 min) before: {load:.2f} on {os.cpu_count()} CPUs")
    for note in sorted(notes):
        print(f"note: {note}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--messages", type=int, default=20_000)
    parser.add_argument("--rate", type=float, default=2000.0, help="messages per second (1 kHz ticks + 1 kHz telemetry: 2000)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--loop", type=float, default=0.0, metavar="S", help="measure a paced 1 kHz loop for S s a run instead")
    parser.add_argument("--stall", type=float, default=0.0, metavar="T", help="with --loop: add a run whose client stops reading for T s")
    args = parser.parse_args()
    if args.loop > 0:
        return loop_main(args)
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
