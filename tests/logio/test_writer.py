"""McapLog: files valid for the mcap reader with CRCs, every message, sequences, flushing."""

from __future__ import annotations

import errno
import io
import math
import os
import struct

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from rig.errors import UsageError
from rig.logio import TELEMETRY_FIELDS, Field, Layout, LogPathError, McapLog, read_attachments, read_channel, read_events, read_metadata, recover
from rig.logio.schema import CDR_LE_HEADER, layout_from_ros2msg
from rig.logio.writer import path_error
from tests.logio.helpers import BASE_NS, telemetry_row, write_log


def test_every_message_is_read_back_with_crc_validation(tmp_path):
    path = tmp_path / "log.mcap"
    write_log(path, 2500)
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        messages = list(reader.iter_messages(topics=["/telemetry"]))
        summary = reader.get_summary()
    assert len(messages) == 2500
    assert [m.sequence for _s, _c, m in messages] == list(range(1, 2501))
    assert messages[0][2].log_time == BASE_NS
    assert summary.statistics.chunk_count >= 4  # flushed every 0.5 s of log time
    assert all(index.message_index_offsets for index in summary.chunk_indexes)
    # the non-seeking reader also checks the data-section CRC
    with open(path, "rb") as stream:
        streamed = [m for _s, _c, m in NonSeekingReader(stream, validate_crcs=True).iter_messages()]
    assert len(streamed) == 2502


def test_values_round_trip_exactly(tmp_path):
    path = tmp_path / "log.mcap"
    write_log(path, 300)
    data = read_channel(path, "/telemetry")
    expected = [telemetry_row(i) for i in range(300)]
    assert data.values["device_time_us"].tolist() == [r[0] for r in expected]
    assert data.values["angle_rad"].tolist() == [r[1] for r in expected]
    assert np.isnan(data.values["cart_velocity_m_s"]).all()
    assert data.values["frame_sequence"].tolist() == [r[7] for r in expected]


def test_events_metadata_and_attachments_are_stored(tmp_path):
    path = tmp_path / "log.mcap"
    write_log(path, 300)
    events = read_events(path)
    assert [e.name for e in events] == ["release_detected", "recording_ended"]
    assert events[0].detail["release_device_time_us"] == telemetry_row(100)[0]
    metadata = read_metadata(path)
    assert metadata["session"] == {"kind": "free_vibration", "note": "test"}
    assert metadata["config.sim"] == {"plant.length_m": "0.5"}
    assert read_attachments(path) == {"configs/sim.yaml": b"plant:\n  length_m: 0.5\n"}


def test_a_flipped_byte_is_caught_by_crc_validation(tmp_path):
    path = tmp_path / "log.mcap"
    write_log(path, 2000, events=False)
    data = bytearray(path.read_bytes())
    with open(path, "rb") as stream:
        first_chunk = make_reader(stream).get_summary().chunk_indexes[0]
    data[first_chunk.chunk_start_offset + first_chunk.chunk_length // 2] ^= 0x40
    with pytest.raises((McapError, ValueError, struct.error)):
        reader = make_reader(io.BytesIO(bytes(data)), validate_crcs=True)
        list(reader.iter_messages())


def test_a_kill_loses_at_most_the_flush_interval(tmp_path):
    path = tmp_path / "log.mcap"
    log = write_log(path, 3200, close=False, events=False)
    snapshot = tmp_path / "killed.mcap"
    snapshot.write_bytes(path.read_bytes())  # what a SIGKILL now would leave on disk
    report = recover(snapshot, tmp_path / "fixed.mcap")
    log.close()
    assert 3200 - 500 <= report.per_topic["/telemetry"] < 3200
    assert read_channel(tmp_path / "fixed.mcap", "/telemetry").values["device_time_us"].tolist() == [
        telemetry_row(i)[0] for i in range(report.per_topic["/telemetry"])
    ]


def test_cdr_layout_aligns_each_field_to_its_size():
    layout = Layout("t/msg/Mixed", [Field("flag", "uint8"), Field("value_m", "float64"), Field("count", "uint16")])
    data = layout.pack((1, 2.5, 7))
    assert data == CDR_LE_HEADER + b"\x01" + b"\x00" * 7 + struct.pack("<d", 2.5) + struct.pack("<H", 7)
    assert layout.schema_text == "uint8 flag\nfloat64 value_m\nuint16 count\n"
    assert layout.unpack(data) == {"flag": 1, "value_m": 2.5, "count": 7}
    assert layout.unpack_many([data, data])["value_m"].tolist() == [2.5, 2.5]


def test_cdr_strings_round_trip_and_are_aligned():
    layout = Layout("t/msg/Event", [Field("code", "uint8"), Field("name", "string"), Field("value", "float64")])
    data = layout.pack((3, "réglé", math.pi))
    encoded = "réglé".encode() + b"\x00"
    assert data[4:12] == b"\x03\x00\x00\x00" + struct.pack("<I", len(encoded))
    assert layout.unpack(data) == {"code": 3, "name": "réglé", "value": math.pi}


def test_schema_text_parses_back_to_the_same_layout():
    layout = Layout("rig_msgs/msg/Telemetry", TELEMETRY_FIELDS)
    again = layout_from_ros2msg(layout.schema_name, layout.schema_text)
    assert again.fields == layout.fields and again.size == layout.size == 56


@pytest.mark.parametrize(
    "field",
    [("Angle", "float64"), ("angle", "double"), ("class", "float64"), ("angle_", "float64")],
)
def test_bad_fields_are_refused_at_declaration(field):
    with pytest.raises(ValueError):
        Field(*field)


def test_existing_file_is_refused_without_overwrite(tmp_path):
    path = tmp_path / "log.mcap"
    path.write_bytes(b"keep me")
    with pytest.raises(LogPathError, match="already exists") as info:
        McapLog(path)
    assert isinstance(info.value, UsageError)
    assert path.read_bytes() == b"keep me"
    McapLog(path, overwrite=True).close()
    assert read_events(path) == []


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda tmp: tmp / "missing" / "log.mcap", "does not exist"),
        (lambda tmp: (tmp / "file.txt").write_text("x") and tmp / "file.txt" / "log.mcap", "not a directory"),
        (lambda tmp: tmp, "is a directory"),
    ],
)
def test_unwritable_paths_are_clear_errors(tmp_path, make, match):
    path = make(tmp_path)
    with pytest.raises(LogPathError, match=match):
        McapLog(path)


def test_channels_cannot_be_registered_twice(tmp_path):
    with McapLog(tmp_path / "log.mcap") as log:
        log.add_channel("/a", "t/msg/A", [Field("x_m", "float64")])
        with pytest.raises(ValueError, match="already registered"):
            log.add_channel("/a", "t/msg/A", [Field("x_m", "float64")])


@pytest.mark.parametrize(
    "code, expected",
    [
        (errno.EACCES, "cannot write in {d}: permission denied"),
        (errno.EPERM, "cannot write in {d}: permission denied"),
        (errno.EROFS, "cannot write in {d}: read-only file system"),
        (errno.ENOENT, "cannot write in {d}: it exists but refuses new files (ENOENT: no such file or directory)"),
    ],
)
def test_path_errors_follow_the_real_errno(tmp_path, code, expected):
    error = path_error(tmp_path / "x.mcap", OSError(code, os.strerror(code)))
    assert str(error).startswith(f"{tmp_path / 'x.mcap'}: " + expected.format(d=tmp_path))


def test_a_missing_directory_is_still_named_as_missing(tmp_path):
    error = path_error(tmp_path / "nope" / "x.mcap", OSError(errno.ENOENT, os.strerror(errno.ENOENT)))
    assert "directory" in str(error) and "does not exist" in str(error)


def test_a_directory_that_refuses_new_files_is_not_called_missing():
    with pytest.raises(LogPathError) as caught:
        McapLog("/proc/x.mcap")
    message = str(caught.value)
    assert message.startswith("/proc/x.mcap: cannot write in /proc: ") and "does not exist" not in message
