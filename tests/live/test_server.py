"""`LiveServer`: what a client sees, the bounded queue, slow and stalled clients, binding rules."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from pathlib import Path

import pytest

from rig.errors import UsageError
from rig.live.address import LiveAddress
from rig.live.server import ESTOP_SERVICE, SUBPROTOCOL, LiveServer
from rig.logio import McapLog, read_channel, read_events, read_metadata
from rig.logio.schema import Field, Layout, layout_from_ros2msg

from .wsclient import SpecClient

LAYOUT = Layout("rig_msgs/msg/Test", (Field("index", "uint32"), Field("value_m", "float64")))


def wait_until(condition, timeout_s: float = 10.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} not reached within {timeout_s} s")
        time.sleep(0.005)


PROBE = 0xFFFFFFFF


def watched(server, topic="/test", clients=1, layout=LAYOUT, **client_options):
    """A channel on ``server`` and ``clients`` spec clients, each known to receive it.

    The server learns of a subscription on its own threads; until a client has received
    something the test cannot know it is subscribed there, so probes are sent until each
    client has one, and then forgotten.
    """
    channel = server.channel(topic, layout)
    viewers = [SpecClient(server.url, **client_options) for _ in range(clients)]
    for viewer in viewers:
        viewer.wait_subscribed([topic])
    rest = tuple("" if f.type == "string" else 0 for f in layout.fields[1:])
    probe, marker = layout.pack((PROBE,) + rest), layout.pack((PROBE - 1,) + rest)
    deadline = time.monotonic() + 10
    while not all(v.messages.get(topic) for v in viewers if v.read):
        assert time.monotonic() < deadline, "the server did not start sending"
        server.put(channel, 0, probe)
        time.sleep(0.01)
    server.put(channel, 0, marker)  # a client gets its messages in order: after the marker, no probe
    wait_until(lambda: all(v.messages.get(topic, [])[-1][1] == marker for v in viewers if v.read), what="the marker")
    for viewer in viewers:
        viewer.messages.pop(topic, None)
    channel.published = 0
    return channel, viewers


def values(client, topic="/test"):
    return [LAYOUT.unpack(payload)["index"] for _t, payload in client.messages.get(topic, [])]


def test_a_client_sees_the_subprotocol_server_info_and_the_layouts_schema(server):
    server.channel("/test", LAYOUT)
    client = SpecClient(server.url)
    assert client.ready.wait(10), client.error
    assert client.negotiated == SUBPROTOCOL == "foxglove.sdk.v1"
    assert client.server_info["op"] == "serverInfo" and client.server_info["name"] == "rig"
    (advertised,) = client.channels.values()
    assert advertised["topic"] == "/test"
    assert (advertised["encoding"], advertised["schemaEncoding"]) == ("cdr", "ros2msg")
    assert advertised["schemaName"] == "rig_msgs/msg/Test"
    assert advertised["schema"] == "uint32 index\nfloat64 value_m\n" == LAYOUT.schema_text
    assert layout_from_ros2msg(advertised["schemaName"], advertised["schema"]).names == LAYOUT.names
    client.stop()


def test_only_the_sdk_subprotocol_is_accepted(server):
    import websockets

    async def connect(subprotocol):
        async with websockets.connect(server.url, subprotocols=[subprotocol], open_timeout=5) as ws:
            return ws.subprotocol

    with pytest.raises(websockets.InvalidStatus) as info:
        asyncio.run(connect("foxglove.websocket.v1"))
    assert info.value.response.status_code == 400
    assert asyncio.run(connect(SUBPROTOCOL)) == SUBPROTOCOL


def test_messages_arrive_as_put_with_their_log_times(server):
    channel, (client,) = watched(server)
    for i in range(500):
        server.put(channel, 1_700_000_000_000_000_000 + i * 1000, LAYOUT.pack((i, i * 0.5)))
    wait_until(lambda: len(client.messages.get("/test", [])) == 500, what="500 messages")
    received = client.messages["/test"]
    assert [t for t, _p in received] == [1_700_000_000_000_000_000 + i * 1000 for i in range(500)]
    assert [LAYOUT.unpack(p)["value_m"] for _t, p in received] == [i * 0.5 for i in range(500)]
    assert (channel.published, channel.dropped, server.dropped) == (500, 0, 0)
    client.stop()


def test_a_full_queue_drops_the_oldest_and_counts_them():
    live = LiveServer(LiveAddress("127.0.0.1", 0), queue_messages=64)
    try:
        channel, (client,) = watched(live)
        entered, gate = threading.Event(), threading.Event()

        def stalled_publisher():  # a source that holds the publisher thread until the gate opens
            entered.set()
            gate.wait(30)

        live.add_source(stalled_publisher)
        assert entered.wait(10)
        for i in range(1000):  # must all return although nothing is taken off the queue
            live.put(channel, i, LAYOUT.pack((i, 0.0)))
        assert live.max_queued == 64
        assert (channel.dropped, live.dropped, channel.published) == (936, 936, 0)
        gate.set()
        wait_until(lambda: len(values(client)) == 64, what="the queued 64")
        time.sleep(0.1)
        assert values(client) == list(range(936, 1000))  # the newest: the view stays current
        assert live.stats()["channels"]["/test"] == {"published": 64, "dropped": 936}
        assert "936 dropped" in live.summary() and "/test 936" in live.summary()
        client.stop()
    finally:
        live.close()


def test_a_channel_nobody_watches_queues_nothing(server):
    channel = server.channel("/test", LAYOUT)
    for i in range(100):
        server.put(channel, i, LAYOUT.pack((i, 0.0)))
    assert (server.max_queued, channel.published, channel.dropped) == (0, 0, 0)


def test_two_clients_at_once_each_receive_everything(server):
    channel, clients = watched(server, clients=2)
    for i in range(2000):
        server.put(channel, i, LAYOUT.pack((i, 0.0)))
    for client in clients:
        wait_until(lambda c=client: len(values(c)) == 2000, what="2000 messages at each client")
        assert values(client) == list(range(2000))
        client.stop()
    assert channel.published == 2000  # handed to the SDK once, sent to both


BULKY = Layout("rig_msgs/msg/Bulky", (Field("index", "uint32"), Field("padding", "string")))


def test_a_client_that_stops_reading_holds_up_neither_the_producer_nor_the_others():
    live = LiveServer(LiveAddress("127.0.0.1", 0), backlog_messages=256)
    try:
        channel, (reader,) = watched(live, "/bulky", layout=BULKY)
        stalled = SpecClient(live.url, read=False, receive_buffer_bytes=8192)
        stalled.wait_subscribed(["/bulky"])
        time.sleep(0.2)  # its subscription reaches the server
        total = 4000  # 8 MB in 2 s: more than the stalled client's socket buffers and backlog hold
        for i in range(total):
            live.put(channel, i, BULKY.pack((i, "x" * 2000)))
            if i % 20 == 19:
                time.sleep(0.01)
        indices = lambda c: [BULKY.unpack(p)["index"] for _t, p in c.messages.get("/bulky", [])]  # noqa: E731
        # the reading client keeps receiving to the end (on a loaded machine it may lose some
        # to its own backlog in the SDK when it falls behind, as any slow client does)
        wait_until(lambda: indices(reader) and indices(reader)[-1] == total - 1, timeout_s=60, what="the last message at the reading client")
        assert len(indices(reader)) >= 0.5 * total and indices(reader) == sorted(set(indices(reader)))
        assert (channel.published, live.dropped) == (total, 0)  # our queue kept up: the producer was not held
        assert indices(stalled) == []
        stalled.read = True  # it reads again: what the SDK kept for it is the newest, the oldest are gone
        wait_until(lambda: indices(stalled) and indices(stalled)[-1] == total - 1, timeout_s=30, what="the stalled client's newest")
        assert 0 < len(indices(stalled)) < total
        stalled.stop()
        reader.stop()
    finally:
        live.close()


def test_a_failing_source_is_dropped_with_a_note_and_the_rest_goes_on(server):
    channel, (client,) = watched(server)

    def broken():
        raise RuntimeError("the rig went away")

    server.add_source(broken)
    wait_until(lambda: server.notes, what="a note")
    assert "the rig went away" in server.notes[0]
    server.put(channel, 1, LAYOUT.pack((7, 0.0)))
    wait_until(lambda: values(client) == [7], what="the message after the failure")
    client.stop()


def test_a_topic_keeps_its_schema(server):
    first = server.channel("/test", LAYOUT)
    assert server.channel("/test", Layout("rig_msgs/msg/Test", LAYOUT.fields)) is first
    with pytest.raises(ValueError, match="/test"):
        server.channel("/test", Layout("rig_msgs/msg/Other", LAYOUT.fields))


def _listening_hosts(port: int) -> set[str]:
    """The local addresses with a TCP socket listening on ``port`` (Linux /proc/net/tcp)."""
    hosts = set()
    for table, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, _remote, state = line.split()[1:4]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:
                hosts.add(address if width == 32 else ".".join(str(b) for b in reversed(bytes.fromhex(address))))
    return hosts


@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.2"])
def test_a_non_loopback_bind_is_refused_unless_asked_for(host):
    with pytest.raises(UsageError) as info:
        LiveServer(LiveAddress(host, 0, explicit_host=False))
    assert host in str(info.value) and "loopback" in str(info.value)
    with pytest.raises(UsageError):  # explicit in the address is not enough: the caller must allow it
        LiveServer(LiveAddress(host, 0, explicit_host=True))


def test_asked_for_it_binds_beyond_loopback_and_by_default_it_does_not():
    if not Path("/proc/net/tcp").exists():
        pytest.skip("needs Linux /proc/net/tcp to see what a socket is bound to")
    wide = LiveServer(LiveAddress("0.0.0.0", 0, explicit_host=True), allow_network=True)
    try:
        assert _listening_hosts(wide.port) == {"0.0.0.0"}
    finally:
        wide.close()
    narrow = LiveServer(LiveAddress())
    narrow.close()
    default = LiveServer(LiveAddress("127.0.0.1", 0))
    try:
        assert _listening_hosts(default.port) == {"127.0.0.1"}
    finally:
        default.close()


def test_a_port_in_use_is_one_error_naming_it():
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(UsageError) as info:
            LiveServer(LiveAddress("127.0.0.1", port))
    message = str(info.value)
    assert f"127.0.0.1:{port}" in message and "in use" in message and f"--live {port + 1}" in message and "\n" not in message


def test_a_second_server_on_the_same_port_is_refused(server):
    with pytest.raises(UsageError, match=f"port {server.port} is in use"):
        LiveServer(LiveAddress("127.0.0.1", server.port))


def test_an_unknown_host_is_one_usage_error():
    with pytest.raises(UsageError, match="cannot resolve the host name no-such-host.invalid"):
        LiveServer(LiveAddress("no-such-host.invalid", 0, True), allow_network=True)


def test_a_log_tap_serves_the_files_channels_and_bytes(server, tmp_path):
    path = tmp_path / "tapped.mcap"
    log = McapLog(path, tap=server.tap())
    data = log.add_channel("/data", "rig_msgs/msg/Test", LAYOUT.fields)
    client = SpecClient(server.url)
    client.wait_subscribed(["/data", "/events"])
    wait_until(lambda: all(c.subscribers for c in server.channels.values()), what="the server sees both subscribed")
    for i in range(300):
        log.write(data, 1_000_000 * i, (i, i / 3))
    log.event(300_000_000, "done", count=300)
    log.close()
    wait_until(lambda: len(client.messages.get("/data", [])) == 300 and client.messages.get("/events"), what="all of the file")
    in_file = read_channel(path, "/data")
    assert [p for _t, p in client.messages["/data"]] == [LAYOUT.pack(row) for row in zip(in_file.values["index"], in_file.values["value_m"])]
    assert [t for t, _p in client.messages["/data"]] == list(in_file.log_time_ns)
    events = read_events(path)
    served = client.channels[next(k for k, c in client.channels.items() if c["topic"] == "/events")]
    decoded = [layout_from_ros2msg(served["schemaName"], served["schema"]).unpack(p) for _t, p in client.messages["/events"]]
    assert [(e["name"], json.loads(e["detail"])) for e in decoded] == [(e.name, e.detail) for e in events]
    live = read_metadata(path)["live"]
    assert (live["published"], live["dropped"]) == ("301", "0")
    client.stop()


@pytest.mark.parametrize("host", ["::1", "localhost"])
def test_other_loopback_hosts_need_no_permission(host):
    live = LiveServer(LiveAddress(host, 0, explicit_host=True))
    try:
        channel, (client,) = watched(live)
        live.put(channel, 5, LAYOUT.pack((5, 0.0)))
        wait_until(lambda: values(client) == [5], what="a message over " + host)
        client.stop()
    finally:
        live.close()


def test_the_estop_service_is_advertised_and_calls_the_run_listening(server):
    server.channel("/test", LAYOUT)
    client = SpecClient(server.url)
    try:
        assert client.ready.wait(10), client.error
        assert "services" in client.server_info.get("capabilities", []), client.server_info
        kind, said = client.call_service(ESTOP_SERVICE)
        assert kind == "failed" and "nothing this server shows is running now" in said  # no run listening
        calls = []
        server.on_estop(lambda who: calls.append(who) or "stopping")
        kind, answer = client.call_service(ESTOP_SERVICE)
        assert kind == "ok" and json.loads(answer) == {"accepted": True, "message": "stopping"}
        assert len(calls) == 1 and calls[0].startswith("live view client ")
        server.on_estop(None)
        assert client.call_service(ESTOP_SERVICE)[0] == "failed"
        service = client.services[ESTOP_SERVICE]
        assert service["request"]["encoding"] == "json" and service["response"]["encoding"] == "json"
    finally:
        client.stop()
