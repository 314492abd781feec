"""`McapLog(tap=...)`: what the live view is handed is what the file holds, and a failing tap loses nothing."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader

from rig.logio import McapLog, read_channel, read_events, read_metadata
from rig.logio.schema import Field

FIELDS = (Field("index", "uint32"), Field("value_m", "float64"))


class RecordingTap:
    def __init__(self, fail_closing: bool = False):
        self.channels: list[tuple[str, str, str]] = []
        self.messages: list[tuple[str, int, bytes]] = []
        self.closed_with = None
        self.fail_closing = fail_closing

    def channel(self, topic, layout):
        self.channels.append((topic, layout.schema_name, layout.schema_text))
        return topic

    def message(self, handle, log_time_ns, data):
        self.messages.append((handle, log_time_ns, data))

    def closing(self, log):
        self.closed_with = log
        if self.fail_closing:
            raise RuntimeError("the tap broke")
        log.add_metadata("tapped", {"messages": len(self.messages)})


def _file_messages(path):
    with open(path, "rb") as stream:
        return [(c.topic, m.log_time, bytes(m.data)) for _s, c, m in make_reader(stream, validate_crcs=True).iter_messages(log_time_order=False)]


def test_the_tap_gets_every_channel_and_the_files_bytes(tmp_path):
    tap = RecordingTap()
    path = tmp_path / "a.mcap"
    with McapLog(path, tap=tap) as log:
        data = log.add_channel("/data", "rig_msgs/msg/Test", FIELDS)
        for i in range(50):
            log.write(data, 1_000 + i, (i, i * 0.25))
        log.event(2_000, "done", n=50)
    assert tap.channels == [
        ("/events", "rig_msgs/msg/Event", "string name\nstring detail\n"),
        ("/data", "rig_msgs/msg/Test", "uint32 index\nfloat64 value_m\n"),
    ]
    assert tap.messages == _file_messages(path)
    assert len(read_channel(path, "/data")) == 50 and read_events(path)[-1].name == "done"
    assert read_metadata(path)["tapped"] == {"messages": "51"}  # the tap's closing ran before the summary
    assert tap.closed_with is log


def test_a_tap_that_fails_when_the_log_closes_still_leaves_a_finished_file(tmp_path):
    path = tmp_path / "b.mcap"
    log = McapLog(path, tap=RecordingTap(fail_closing=True))
    data = log.add_channel("/data", "rig_msgs/msg/Test", FIELDS)
    log.write(data, 1, (1, 1.0))
    with pytest.raises(RuntimeError, match="the tap broke"):
        log.close()
    assert [t for t, _l, _d in _file_messages(path)] == ["/data"]  # indexed, CRC-checked, complete
    assert log.closed


def test_without_a_tap_nothing_changes(tmp_path):
    path = tmp_path / "c.mcap"
    with McapLog(path) as log:
        data = log.add_channel("/data", "rig_msgs/msg/Test", FIELDS)
        log.write(data, 1, (1, 1.0))
    assert "live" not in read_metadata(path) and len(read_channel(path, "/data")) == 1
