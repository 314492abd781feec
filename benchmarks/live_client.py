"""A Foxglove WebSocket client for benchmarks/bench_loop.py --live, in a process of its own.

It connects with the subprotocol foxglove.sdk.v1, subscribes to every advertised channel,
prints ``ready`` once it has subscribed to ``--topics``, counts the messages of each topic
(and keeps the first and last log time) until the server closes the connection, then
prints one JSON object. ``--stall S --stall-at T`` stops reading for S seconds T seconds
after the first message (a viewer that hangs); ``--pid P`` samples that process's resident
memory (VmRSS) every 0.1 s. Written from the ws-protocol spec with `websockets` only, like
tests/live/wsclient.py; a process of its own so that it never shares the loop's GIL.

    python benchmarks/live_client.py ws://127.0.0.1:PORT --topics /telemetry /balance/tick [--pid P] [--stall 5 --stall-at 2]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import struct
import sys
import time

import websockets

HEADER = struct.Struct("<BIQ")


def rss_kib(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as status:
            for line in status:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


async def run(args) -> dict:
    host, port = args.url.removeprefix("ws://").rsplit(":", 1)
    deadline = time.monotonic() + 30
    while True:
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, args.receive_buffer)
        sock.setblocking(False)
        try:
            await asyncio.get_running_loop().sock_connect(sock, (host, int(port)))
            ws = await websockets.connect(args.url, sock=sock, subprotocols=["foxglove.sdk.v1"], max_size=None, max_queue=16)
            break
        except OSError:
            sock.close()
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.05)
    counts: dict[str, int] = {}
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    topics: dict[int, str] = {}
    subscribed: set[str] = set()
    rss: list[int] = []
    stall = {"from_s": None, "to_s": None}
    start = None
    ready = False

    async def sample_memory():
        while args.pid:
            value = rss_kib(args.pid)
            if value is not None:
                rss.append(value)
            await asyncio.sleep(0.1)

    sampler = asyncio.create_task(sample_memory())
    next_id = 1
    try:
        while True:
            if start is not None and args.stall and stall["from_s"] is None and time.monotonic() - start >= args.stall_at:
                stall["from_s"] = time.monotonic() - start
                await asyncio.sleep(args.stall)  # reads nothing: the server's queue for us fills
                stall["to_s"] = time.monotonic() - start
            try:
                frame = await ws.recv()
            except websockets.ConnectionClosed:
                break
            if isinstance(frame, str):
                message = json.loads(frame)
                if message.get("op") == "advertise":
                    wanted = []
                    for channel in message["channels"]:
                        topics[next_id] = channel["topic"]
                        wanted.append({"id": next_id, "channelId": channel["id"]})
                        subscribed.add(channel["topic"])
                        next_id += 1
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
                elif message.get("op") == "status" and str(message.get("message", "")).startswith("Unknown channel ID:"):
                    channel_id = int(message["message"].rsplit(":", 1)[1])  # foxglove-sdk's advertise race: ask again
                    await asyncio.sleep(0.01)
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": next_id, "channelId": channel_id}]}))
                    next_id += 1
                if not ready and set(args.topics) <= subscribed:
                    ready = True
                    print("ready", flush=True)
                continue
            _op, subscription, log_time_ns = HEADER.unpack_from(frame)
            topic = topics.get(subscription, "?")
            if start is None:
                start = time.monotonic()
            counts[topic] = counts.get(topic, 0) + 1
            first.setdefault(topic, log_time_ns)
            last[topic] = log_time_ns
    finally:
        sampler.cancel()
    return {
        "counts": counts,
        "first_log_time_ns": first,
        "last_log_time_ns": last,
        "stall": stall,
        "rss_kib": {"first": rss[0], "max": max(rss), "last": rss[-1], "samples": len(rss)} if rss else None,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("url")
    parser.add_argument("--topics", nargs="+", default=[])
    parser.add_argument("--pid", type=int, default=0)
    parser.add_argument("--stall", type=float, default=0.0, help="seconds without reading")
    parser.add_argument("--stall-at", type=float, default=2.0, help="seconds after the first message")
    parser.add_argument("--receive-buffer", type=int, default=65536, help="SO_RCVBUF in bytes")
    args = parser.parse_args()
    print(json.dumps(asyncio.run(run(args))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
