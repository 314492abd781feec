"""Comparing what a live-view client received with the MCAP file of the same run."""

from __future__ import annotations

import math

from mcap.reader import make_reader

from rig.logio import read_channel
from rig.logio.schema import layout_from_ros2msg


def file_channels(path):
    """topic -> (schema name, message encoding, schema encoding, schema text, [(log time, bytes)])."""
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        out = {}
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            out[channel.topic] = (schema.name, channel.message_encoding, schema.encoding, schema.data.decode(), [])
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            out[channel.topic][4].append((message.log_time, bytes(message.data)))
    return out


def advertised(client, topic):
    (channel,) = [c for c in client.channels.values() if c["topic"] == topic]
    return channel


def same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def check_against_the_file(client, path, topic):
    """The received messages of ``topic`` against the file's; returns (received, expected from the first)."""
    name, encoding, schema_encoding, schema, in_file = file_channels(path)[topic]
    channel = advertised(client, topic)
    assert (channel["schemaName"], channel["encoding"], channel["schemaEncoding"], channel["schema"]) == (name, encoding, schema_encoding, schema)
    received = client.messages.get(topic, [])
    assert received, f"nothing received on {topic}: advertised {client.channels}, subscribed {client.subscribed}, got {sorted(client.messages)}"
    by_time: dict[int, list[bytes]] = {}
    for t, data in in_file:
        by_time.setdefault(t, []).append(data)
    for t, payload in received:
        assert payload in by_time.get(t, []), f"{topic}: a message at {t} that the file does not hold"
    layout = layout_from_ros2msg(channel["schemaName"], channel["schema"])  # the project's decoder, from what was advertised
    decoded = [layout.unpack(p) for _t, p in received]
    in_file_layout = layout_from_ros2msg(name, schema)
    for (t, _p), values in zip(received, decoded):
        assert any(values == in_file_layout.unpack(d) or all(same(values[k], v) for k, v in in_file_layout.unpack(d).items()) for d in by_time[t])
    if layout.fixed:
        rows = read_channel(path, topic)
        index = {int(t): i for i, t in enumerate(rows.log_time_ns)}
        for (t, _p), values in zip(received, decoded):
            row = rows.values[index[t]]
            assert all(same(values[n], row[n].item()) for n in layout.names), f"{topic} at {t}: {values} != {row}"
    expected = [t for t, _d in in_file if t >= received[0][0]]
    return received, expected
