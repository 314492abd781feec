"""`LiveServer`: the Foxglove WebSocket server of one rig session, behind our own bounded queue.

The server is `foxglove-sdk`'s (``foxglove.start_server`` in a `foxglove.Context` of its
own, so two servers in one process do not share channels). It speaks the Foxglove
WebSocket protocol; foxglove-sdk 0.30 accepts only the subprotocol ``foxglove.sdk.v1``
(a client offering only the older ``foxglove.websocket.v1`` gets HTTP 400). Channels
carry the project's own ros2msg schemas and CDR messages (`rig.logio.schema.Layout`):
the bytes a client receives are the bytes the MCAP file holds.

Threads. Nothing here runs on the thread that produces the data beyond `put`: it appends
``(channel, log time, CDR bytes)`` to a bounded queue (`queue_messages` entries) and
returns; it never waits. When the queue is full the oldest entry is dropped and counted
against its channel. A publisher thread (``rig-live-publisher``) takes entries off the
queue and hands them to the SDK, whose own per-client backlog (``message_backlog_size``,
`backlog_messages` here) drops a slow client's oldest messages without telling anyone:
a client that stops reading loses messages there, and those are not counted (the SDK
offers no count: its Python ``Client`` has only an ``id``); what we drop is. The
publisher also polls "sources" (callables registered with `add_source`: the balance
loop's telemetry, the simulator's frames) and publishes what they return through
`publish`. Messages for a channel nobody subscribed to are not queued at all; whether
anyone is subscribed is the SDK's ``has_sinks()``, read by the publisher on every pass.
One SDK callback into Python is registered, the e-stop service's: a callback takes the
GIL on one of the SDK's threads, which run on normal scheduling and, preempted while
holding it, could stall the loop, so the service runs only when a client calls it and
its handler only sets a flag.

The e-stop service (``/rig/estop``, JSON; the ws-protocol's services): while a run
listens (`on_estop`), a call asks it to stop at once and e-stop the device
(`rig.control.loop.RemoteStop`) and is answered ``{"accepted": true, "message": ...}``;
with nothing listening the call fails with a sentence saying so. It adds a way to stop,
never one to move: the same rule as the CLI, where every stop is allowed.

`tap()` gives a tap for `rig.logio.McapLog` (``tap=``): every channel the log registers
is served under the same topic and schema, every message it writes is `put`, and when
the log closes the tap waits (up to a second) for the queue to be published and adds a
``live`` metadata record with the counts (`stats`).

Failure modes: `UsageError` (exit 2) naming HOST:PORT when the port is in use, the host
is not an address of this machine or does not resolve, or the port needs privileges; a
non-loopback host without ``allow_network`` (only an explicitly given HOST may bind
beyond loopback); `RigError` when foxglove-sdk is not installed or the server fails
otherwise. A source that raises is dropped from the poll and noted in `notes`; `put`
and `publish` never raise. `channel` with a topic already served under another schema:
ValueError (a programming error).
"""

from __future__ import annotations

import collections
import json
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from rig.errors import RigError, UsageError
from rig.live.address import LiveAddress, is_loopback
from rig.logio.schema import MESSAGE_ENCODING, SCHEMA_ENCODING, Layout

SUBPROTOCOL = "foxglove.sdk.v1"
"""The only WebSocket subprotocol foxglove-sdk 0.30's server accepts."""

DEFAULT_QUEUE_MESSAGES = 8192
"""Our queue in front of the SDK: 4 s of the balance loop's telemetry and ticks at 1 kHz."""

DEFAULT_BACKLOG_MESSAGES = 4096
"""The SDK's per-client backlog: about 2 s of the balance loop's messages at 1 kHz,
some 0.7 MB per client at most (messages of 60-170 bytes plus the SDK's framing)."""

WAKE_EVERY_MESSAGES = 8
"""`put` wakes the publisher every this many queued messages (a power of two)."""

IDLE_POLL_S = 0.01
"""The publisher also polls its sources and the queue this often without being woken."""

ESTOP_SERVICE = "/rig/estop"
"""The live view's e-stop service (see the module docstring)."""

LINGER_S = 0.5
"""At `close`, time left to the SDK to send what it has queued to subscribed clients."""


@dataclass
class LiveChannel:
    """A served channel: topic, layout and its counts (see `LiveServer.stats`)."""

    topic: str
    layout: Layout
    sdk_channel: object = field(repr=False)
    subscribers: bool = False
    """Whether a client is subscribed: the SDK's ``has_sinks()``, refreshed by the
    publisher on every pass (so the producers read a plain attribute)."""
    published: int = 0
    dropped: int = 0

    @property
    def id(self) -> int:
        return self.sdk_channel.id()


class LiveServer:
    """A Foxglove WebSocket server fed through a bounded queue (see the module docstring)."""

    def __init__(
        self,
        address: LiveAddress,
        *,
        allow_network: bool = False,
        name: str = "rig",
        queue_messages: int = DEFAULT_QUEUE_MESSAGES,
        backlog_messages: int = DEFAULT_BACKLOG_MESSAGES,
    ):
        if queue_messages < 1 or backlog_messages < 1:
            raise ValueError("queue_messages and backlog_messages must be positive")
        if not allow_network and not is_loopback(address.host):
            raise UsageError(
                f"live view on {address.host}:{address.port}: {address.host} is not a loopback address; the rig is served "
                f"beyond this machine only when you ask for it with --live {address.host}:{address.port}"
            )
        try:
            import foxglove
        except ImportError as exc:
            raise RigError(f"the live view needs foxglove-sdk ({exc}): pip install 'foxglove-sdk>=0.30'") from None
        self._foxglove = foxglove
        self.address = address
        self.notes: list[str] = []
        self._channels: dict[str, LiveChannel] = {}
        self._by_sdk_id: dict[int, LiveChannel] = {}
        self._queue: collections.deque = collections.deque()
        self._capacity = int(queue_messages)
        self.backlog_messages = int(backlog_messages)
        self.max_queued = 0
        self._lock = threading.Lock()
        self._sources: list[Callable[[], None]] = []
        self._pass_lock = threading.Lock()
        self._wake = threading.Event()
        self._stopping = False
        self._closed = False
        self._context = foxglove.Context()
        self._estop: Callable[[str], str] | None = None
        try:
            self._server = foxglove.start_server(
                name=name,
                host=address.host,
                port=address.port,
                context=self._context,
                message_backlog_size=self.backlog_messages,
                capabilities=[foxglove.websocket.Capability.Services],
                supported_encodings=["json"],
                services=[self._estop_service()],
            )
        except RuntimeError as exc:
            raise _bind_error(address, exc) from None
        self.port = self._server.port
        self.url = address.url(self.port)
        self._thread = threading.Thread(target=self._run, name="rig-live-publisher", daemon=True)
        self._thread.start()

    # -- the e-stop service ---------------------------------------------------------------
    def on_estop(self, handler: Callable[[str], str] | None) -> None:
        """While a run listens: ``handler(who)`` is called (on an SDK thread) when a client
        calls the e-stop service and returns the answer's sentence; None: nothing listens."""
        self._estop = handler

    def _estop_service(self):
        from foxglove import Schema
        from foxglove.websocket import MessageSchema, Service, ServiceSchema

        def json_schema(name: str, properties: dict) -> MessageSchema:
            data = json.dumps({"type": "object", "properties": properties}).encode()
            return MessageSchema(encoding="json", schema=Schema(name=name, encoding="jsonschema", data=data))

        schema = ServiceSchema(
            name="rig/EStop",
            request=json_schema("rig/EStopRequest", {}),
            response=json_schema("rig/EStopResponse", {"accepted": {"type": "boolean"}, "message": {"type": "string"}}),
        )
        return Service(name=ESTOP_SERVICE, schema=schema, handler=self._on_estop_call)

    def _on_estop_call(self, request) -> bytes:
        handler = self._estop
        if handler is None:
            raise RuntimeError("nothing this server shows is running now: no stop to ask for")
        message = handler(f"live view client {request.client_id}")
        return json.dumps({"accepted": True, "message": message}).encode()

    # -- channels ----------------------------------------------------------------------
    def channel(self, topic: str, layout: Layout) -> LiveChannel:
        """The channel serving ``topic`` with ``layout``'s schema (created the first time)."""
        with self._lock:
            served = self._channels.get(topic)
            if served is not None:
                if (served.layout.schema_name, served.layout.schema_text) != (layout.schema_name, layout.schema_text):
                    raise ValueError(f"live channel {topic} is served with schema {served.layout.schema_name}, not {layout.schema_name}")
                return served
        schema = self._foxglove.Schema(name=layout.schema_name, encoding=SCHEMA_ENCODING, data=layout.schema_text.encode())
        sdk_channel = self._foxglove.Channel(topic, schema=schema, message_encoding=MESSAGE_ENCODING, context=self._context)
        served = LiveChannel(topic, layout, sdk_channel, subscribers=sdk_channel.has_sinks())
        with self._lock:
            self._channels[topic] = served
            self._by_sdk_id[served.id] = served
        return served

    @property
    def channels(self) -> dict[str, LiveChannel]:
        return dict(self._channels)

    def tap(self) -> "LogTap":
        """A tap for `rig.logio.McapLog` (``tap=``) serving that log's channels."""
        return LogTap(self)

    # -- producing (any thread) ------------------------------------------------------------
    def put(self, channel: LiveChannel, log_time_ns: int, data: bytes) -> None:
        """Queue one message for the publisher; never blocks (full: the oldest is dropped)."""
        if not channel.subscribers or self._closed:
            return
        queue = self._queue
        if len(queue) >= self._capacity:
            try:
                oldest = queue.popleft()
            except IndexError:  # the publisher emptied it meanwhile
                oldest = None
            if oldest is not None:
                with self._lock:
                    oldest[0].dropped += 1
        queue.append((channel, log_time_ns, data))
        queued = len(queue)
        if queued > self.max_queued:
            self.max_queued = queued
        if not queued & (WAKE_EVERY_MESSAGES - 1):
            self._wake.set()

    def add_source(self, poll: Callable[[], None]) -> None:
        """Have the publisher thread call ``poll()`` on every pass (it publishes with `publish`)."""
        with self._lock:
            self._sources.append(poll)
        self._wake.set()

    def remove_source(self, poll: Callable[[], None]) -> None:
        """Stop polling ``poll`` (no error if it is not polled); it has run its last pass."""
        with self._lock:
            if poll in self._sources:
                self._sources.remove(poll)
        if threading.current_thread() is not self._thread:
            self._pass_lock.acquire()  # wait for a pass in progress to end
            self._pass_lock.release()

    def publish(self, channel: LiveChannel, log_time_ns: int, data: bytes) -> None:
        """Hand one message to the SDK now (for sources, on the publisher thread)."""
        if not channel.subscribers:
            return
        channel.sdk_channel.log(data, log_time=log_time_ns)
        channel.published += 1

    def count_dropped(self, channel: LiveChannel, n: int) -> None:
        """Count ``n`` messages a source had to drop for ``channel``."""
        with self._lock:
            channel.dropped += n

    # -- the publisher thread -----------------------------------------------------------------
    def _run(self) -> None:
        while not self._stopping:
            self._wake.wait(IDLE_POLL_S)
            self._wake.clear()
            self._pass()
        self._pass()

    def _pass(self) -> None:
        for served in list(self._channels.values()):
            served.subscribers = served.sdk_channel.has_sinks()
        with self._pass_lock:
            for poll in list(self._sources):
                try:
                    poll()
                except Exception as exc:  # a source failing must not stop the view of the others
                    with self._lock:
                        if poll in self._sources:
                            self._sources.remove(poll)
                    self.notes.append(f"live view: a source stopped: {exc!r}")
        queue = self._queue
        while queue:
            try:
                channel, log_time_ns, data = queue.popleft()
            except IndexError:
                break
            channel.sdk_channel.log(data, log_time=log_time_ns)
            channel.published += 1

    # -- the end ----------------------------------------------------------------------------------
    @property
    def dropped(self) -> int:
        return sum(c.dropped for c in self._channels.values())

    @property
    def published(self) -> int:
        return sum(c.published for c in self._channels.values())

    def stats(self) -> dict:
        """What was served: clients, messages published and dropped (per channel too)."""
        return {
            "url": self.url,
            "published": self.published,
            "dropped": self.dropped,
            "queue_messages": self._capacity,
            "max_queued": self.max_queued,
            "client_backlog_messages": self.backlog_messages,
            "channels": {c.topic: {"published": c.published, "dropped": c.dropped} for c in self._channels.values()},
        }

    def summary(self) -> str:
        """One line for the operator: the counts, and where drops would not show."""
        s = self.stats()
        text = f"live view {self.url}: {s['published']} messages sent, {s['dropped']} dropped"
        if s["dropped"]:
            worst = ", ".join(f"{t} {c['dropped']}" for t, c in s["channels"].items() if c["dropped"])
            text += f" by the publisher's queue ({worst}): it fell behind"
        return text

    def flush(self, timeout_s: float = 1.0) -> bool:
        """Wait (at most ``timeout_s``) until the publisher has handed every queued message on."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._wake.set()
            if not self._queue and not self._pass_lock.locked():
                return True
            if time.monotonic() > deadline or not self._thread.is_alive():
                return False
            time.sleep(0.001)

    def close(self) -> None:
        """Publish what is queued, give clients `LINGER_S` to receive it, stop the server."""
        if self._closed:
            return
        self._stopping = True
        self._wake.set()
        self._thread.join(timeout=5.0)
        self._closed = True
        if any(c.subscribers for c in self._channels.values()):
            time.sleep(LINGER_S)
        self._server.stop()

    def __enter__(self) -> "LiveServer":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


class LogTap:
    """The `rig.logio.McapLog` tap of a `LiveServer` (see `McapLog`'s ``tap``)."""

    def __init__(self, server: LiveServer):
        self.server = server
        self.put = server.put

    def channel(self, topic: str, layout: Layout) -> LiveChannel:
        return self.server.channel(topic, layout)

    def message(self, channel: LiveChannel, log_time_ns: int, data: bytes) -> None:
        self.put(channel, log_time_ns, data)

    def closing(self, log) -> None:
        self.server.flush()
        log.add_metadata("live", self.server.stats())


def _bind_error(address: LiveAddress, exc: Exception) -> RigError:
    """The one-line error for a server that could not start on ``address``."""
    where = f"--live {address.url()[5:]}"
    text = str(exc)
    lowered = text.lower()
    if "address already in use" in lowered:
        other = address.port + 1 if 0 < address.port < 65535 else 8766
        return UsageError(
            f"{where}: port {address.port} is in use (another `rig ... --live`, or a Foxglove bridge?): "
            f"two processes need two ports; give another, e.g. --live {other}"
        )
    if "cannot assign requested address" in lowered:
        return UsageError(f"{where}: {address.host} is not an address of this machine")
    if "lookup" in lowered or "name or service not known" in lowered or "nodename nor servname" in lowered:
        return UsageError(f"{where}: cannot resolve the host name {address.host}")
    if "permission denied" in lowered:
        return UsageError(f"{where}: port {address.port} needs privileges (ports below 1024); use e.g. --live 8765")
    return RigError(f"{where}: the live view server did not start: {text}")
