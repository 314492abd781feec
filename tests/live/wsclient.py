"""An independent Foxglove WebSocket client for the tests, written from the ws-protocol spec.

foxglove/ws-protocol docs/spec.md (protocol v1): the client opens the WebSocket offering
its subprotocol; the server sends text frames, JSON objects with an ``op``: first
``serverInfo`` (name, capabilities, ...), then ``advertise`` with ``channels`` (id, topic,
encoding, schemaName, schema, schemaEncoding); the client sends ``{"op": "subscribe",
"subscriptions": [{"id", "channelId"}]}``; message data arrives as binary frames: opcode
0x01, uint32 subscription id, uint64 log time in ns (both little-endian), the payload.

It uses only `websockets` and the standard library (no foxglove-sdk), runs in a thread of
its own with its own event loop, subscribes to every advertised channel as soon as it is
advertised (or only to ``topics``), and keeps every message: ``messages[topic]`` is a
list of (log_time_ns, payload bytes). ``read=False`` makes a client that connects and
subscribes but never reads another frame (a stalled viewer) until ``read`` is set True;
``pause(s)`` stops reading for ``s`` seconds; ``receive_buffer_bytes`` sets a small socket
receive buffer, so that a stalled client backs up into the server quickly.

Services (spec: ``advertiseServices`` with ``services`` (id, name, type, request,
response); a call is a binary frame, opcode 0x02, uint32 service id, uint32 call id,
uint32 encoding length, the encoding, the payload; the answer opcode 0x03 with the same
header, or a text ``serviceCallFailure`` with ``callId`` and ``message``):
``call_service(name, payload)`` sends a call and waits for its answer.
"""

from __future__ import annotations

import asyncio
import json
import queue
import socket
import struct
import threading
import time

import websockets

MESSAGE_DATA = 0x01
SERVICE_CALL_REQUEST = 0x02
SERVICE_CALL_RESPONSE = 0x03
_HEADER = struct.Struct("<BIQ")
_SERVICE_HEADER = struct.Struct("<BIII")


class SpecClient:
    """A ws-protocol client on a thread (see the module docstring)."""

    def __init__(
        self,
        url: str,
        *,
        subprotocol: str = "foxglove.sdk.v1",
        topics=None,
        read: bool = True,
        receive_buffer_bytes: int | None = None,
        connect_timeout_s: float = 10.0,
    ):
        self.url = url
        self.subprotocol = subprotocol
        self.topics = None if topics is None else set(topics)
        self.read = read
        self.receive_buffer_bytes = receive_buffer_bytes
        self.connect_timeout_s = connect_timeout_s
        self.server_info: dict | None = None
        self.channels: dict[int, dict] = {}  # channel id -> the advertised channel
        self.subscribed: dict[int, int] = {}  # subscription id -> channel id
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self.arrived_s: dict[str, list[float]] = {}  # time.monotonic() at each message's arrival
        self.subscribed_at: dict[str, float] = {}
        self.negotiated: str | None = None
        self.resubscribed = 0  # subscriptions sent again after the SDK refused them (see _session)
        self.error: BaseException | None = None
        self.closed = threading.Event()
        self.connected = threading.Event()  # serverInfo read
        self.ready = threading.Event()  # serverInfo and a first advertise read
        self.services: dict[str, dict] = {}  # name -> the advertised service
        self.answers: dict[int, tuple[str, bytes | str]] = {}  # call id -> ("ok", payload) or ("failed", message)
        self._outgoing: queue.SimpleQueue = queue.SimpleQueue()
        self._next_call = 1
        self._pause_until = 0.0
        self._stop = False
        self._thread = threading.Thread(target=self._main, name="spec-client", daemon=True)
        self._thread.start()

    def pause(self, seconds: float) -> None:
        self._pause_until = time.monotonic() + seconds

    def stop(self) -> None:
        self._stop = True
        self._thread.join(timeout=10)

    def call_service(self, name: str, payload: bytes = b"{}", *, encoding: str = "json", timeout_s: float = 10.0):
        """("ok", response payload) or ("failed", the server's message) of one call."""
        deadline = time.monotonic() + timeout_s
        while name not in self.services:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{name} was not advertised within {timeout_s} s (services: {sorted(self.services)})")
            time.sleep(0.01)
        call_id, self._next_call = self._next_call, self._next_call + 1
        code = encoding.encode()
        frame = _SERVICE_HEADER.pack(SERVICE_CALL_REQUEST, self.services[name]["id"], call_id, len(code)) + code + payload
        self._outgoing.put(frame)
        while call_id not in self.answers:
            if self.error is not None:
                raise self.error
            if time.monotonic() > deadline:
                raise TimeoutError(f"no answer to the call of {name} within {timeout_s} s")
            time.sleep(0.01)
        return self.answers[call_id]

    def wait_closed(self, timeout_s: float) -> bool:
        return self.closed.wait(timeout_s)

    def wait_subscribed(self, topics, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not set(topics) <= set(self.subscribed_at):
            if self.error is not None:
                raise self.error
            if time.monotonic() > deadline:
                raise TimeoutError(f"not subscribed to {sorted(set(topics) - set(self.subscribed_at))} within {timeout_s} s")
            time.sleep(0.01)

    def _main(self) -> None:
        try:
            asyncio.run(self._session())
        except BaseException as exc:  # kept for the test to look at
            self.error = exc
        finally:
            self.closed.set()

    async def _connect(self):
        deadline = time.monotonic() + self.connect_timeout_s
        host, port = self.url.removeprefix("ws://").rsplit(":", 1)
        while True:
            try:
                sock = socket.socket(socket.AF_INET6 if host.startswith("[") else socket.AF_INET)
                if self.receive_buffer_bytes:  # before connecting: a small window, no autotuning
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.receive_buffer_bytes)
                sock.setblocking(False)
                await asyncio.get_running_loop().sock_connect(sock, (host.strip("[]"), int(port)))
                return await websockets.connect(self.url, sock=sock, subprotocols=[self.subprotocol], max_size=None, open_timeout=5)
            except OSError:
                sock.close()
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.05)

    async def _session(self) -> None:
        ws = await self._connect()
        self.negotiated = ws.subprotocol
        try:
            next_id = 1
            while not self._stop:
                if not self.read and self.ready.is_set():
                    await asyncio.sleep(0.05)  # a stalled viewer: never reads again
                    continue
                if time.monotonic() < self._pause_until:
                    await asyncio.sleep(0.01)
                    continue
                while not self._outgoing.empty():
                    await ws.send(self._outgoing.get())
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.05)
                except asyncio.TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if isinstance(frame, str):
                    message = json.loads(frame)
                    op = message.get("op")
                    if op == "status" and str(message.get("message", "")).startswith("Unknown channel ID:"):
                        # foxglove-sdk 0.30.3 sends an advertise before it records the channel for
                        # the connection: a subscription that arrives in between is refused.
                        # Subscribe again (the refused subscription id was not taken).
                        channel_id = int(message["message"].rsplit(":", 1)[1])
                        again = [{"id": sub, "channelId": ch} for sub, ch in self.subscribed.items() if ch == channel_id]
                        self.resubscribed += len(again)
                        await asyncio.sleep(0.01)
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": again}))
                    elif op == "advertiseServices":
                        for service in message["services"]:
                            self.services[service["name"]] = service
                    elif op == "serviceCallFailure":
                        self.answers[int(message["callId"])] = ("failed", str(message["message"]))
                    elif op == "serverInfo":
                        self.server_info = message
                        self.connected.set()
                    elif op == "advertise":
                        wanted = []
                        for channel in message["channels"]:
                            self.channels[channel["id"]] = channel
                            if self.topics is None or channel["topic"] in self.topics:
                                wanted.append({"id": next_id, "channelId": channel["id"]})
                                self.subscribed[next_id] = channel["id"]
                                next_id += 1
                        if wanted:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
                            now = time.monotonic()
                            for sub in wanted:
                                self.subscribed_at.setdefault(self.channels[sub["channelId"]]["topic"], now)
                        if self.server_info is not None:
                            self.ready.set()
                    continue
                if frame[0] == SERVICE_CALL_RESPONSE:
                    _op, _service, call_id, length = _SERVICE_HEADER.unpack_from(frame)
                    self.answers[call_id] = ("ok", bytes(frame[_SERVICE_HEADER.size + length :]))
                    continue
                opcode, subscription, log_time_ns = _HEADER.unpack_from(frame)
                if opcode != MESSAGE_DATA:
                    continue
                topic = self.channels[self.subscribed[subscription]]["topic"]
                self.messages.setdefault(topic, []).append((log_time_ns, bytes(frame[_HEADER.size :])))
                self.arrived_s.setdefault(topic, []).append(time.monotonic())
        finally:
            await ws.close()
