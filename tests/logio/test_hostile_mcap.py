"""MCAP files a hostile pass made (issue 23, s.2, s.3, s.6): length fields set huge,
schemas without the fields rig reads or with the wrong types, event details that are not
device times, a byte changed outside the chunks. Each is one line in our words, read
within a small memory limit (nothing is allocated from a length field), and `rig
recover` keeps every message the damage did not touch."""

from __future__ import annotations

import math

import pytest

from rig.errors import DataError
from rig.logio import load_mcap_record, read_channel, read_metadata, recover
from tests.logio.helpers import write_log
from tests.logio.hostile import chunks, records, with_chunk_field, with_record_length, write_custom_log
from tests.runner import Runner

LIBRARY_WORDS = ("Error", "Exceeded", "struct", "mcap.", "Traceback", "EOF", "KeyError", "TypeError", "ValueError")


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("hostile") / "log.mcap"
    write_log(path, 3000)
    return path


def _count(path) -> int:
    return len(read_channel(path, "/telemetry"))


HUGE = [
    ("a chunk's record length", lambda data, at: with_record_length(data, at, 1 << 40)),
    ("a chunk's record length just past the end", lambda data, at: with_record_length(data, at, len(data))),
    ("a chunk's uncompressed size", lambda data, at: with_chunk_field(data, at, "uncompressed_size", 1 << 40)),
    ("a chunk's data length", lambda data, at: with_chunk_field(data, at, "records_length", 1 << 40)),
]


@pytest.mark.parametrize("what, change", HUGE, ids=[h[0] for h in HUGE])
def test_a_huge_length_field_is_damage_in_our_words(log, tmp_path, what, change):
    data = log.read_bytes()
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(change(data, chunks(data)[1]))
    with pytest.raises(DataError) as caught:
        load_mcap_record(bad)
    message = str(caught.value)
    assert message.startswith(f"{bad}: damaged data: ") and "rig recover" in message and "\n" not in message
    assert not any(word in message for word in LIBRARY_WORDS), message


@pytest.fixture(scope="module")
def runner():
    with Runner(env={"RIG_DIAGNOSE_JOBS": "1"}) as running:
        yield running


@pytest.mark.parametrize("what, change", HUGE, ids=[h[0] for h in HUGE])
def test_every_command_reading_it_stays_small_and_says_one_line(log, tmp_path, what, change, runner):
    """Under a 300 MB address-space limit (over what the process maps already): the
    library's reader asked for 2**40 bytes here."""
    from rig.synthetic import base_plant, hidden_effect_record, record_to_csv

    data = log.read_bytes()
    (tmp_path / "bad.mcap").write_bytes(change(data, chunks(data)[1]))
    record_to_csv(hidden_effect_record(base_plant(0.5), duration_s=4, rate_hz=250, theta0_rad=0.5), tmp_path / "ok.csv")
    assert runner.run(["identify", "ok.csv", "--length", "0.5", "--out", "base.yaml", "--model", "linear"], tmp_path).code == 0
    for argv in (
        ["identify", "bad.mcap"],
        ["diagnose", "bad.mcap"],
        ["export", "bad.mcap", "--out", "out.csv"],
        ["check", "bad.mcap", "--baseline", "base.yaml", "--no-history"],
        ["identify", "ok.csv", "--drive", "bad.mcap"],
    ):
        run = runner.run(argv, tmp_path, timeout=60, memory_bytes=300 << 20)
        assert run.code == 2 and not run.traceback, str(run)
        assert run.stderr.count("\n") == 1 and "damaged data" in run.stderr, str(run)
    run = runner.run(["recover", "bad.mcap", "--out", "fixed.mcap"], tmp_path, timeout=60, memory_bytes=300 << 20)
    assert run.code == 0 and not run.traceback, str(run)


@pytest.mark.parametrize("length", [0, 1, -1, 100, 1 << 40], ids=["0", "+1", "-1", "+100", "2^40"])
def test_recover_keeps_every_message_of_a_chunk_whose_length_field_changed(log, tmp_path, length):
    data = log.read_bytes()
    at = chunks(data)[2]
    right = next(n for offset, _op, n in records(data) if offset == at)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(with_record_length(data, at, length if length in (0, 1 << 40) else right + length))
    report = recover(bad, tmp_path / "fixed.mcap")
    assert report.per_topic["/telemetry"] == _count(log) == 3000
    assert not report.complete and report.stopped_by
    assert load_mcap_record(tmp_path / "fixed.mcap").t.shape == load_mcap_record(log).t.shape


def test_recover_resumes_at_the_next_whole_chunk_after_garbage(log, tmp_path):
    data = bytearray(log.read_bytes())
    at = chunks(bytes(data))[2]
    data[at : at + 40] = b"\x00" * 40  # the record's head and the chunk's header destroyed
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    report = recover(bad, tmp_path / "fixed.mcap")
    kept = read_channel(tmp_path / "fixed.mcap", "/telemetry")
    assert 3000 - 600 <= len(kept) < 3000  # one chunk (about 500 samples) lost, the rest kept
    assert kept.log_time_ns[-1] == read_channel(log, "/telemetry").log_time_ns[-1]
    assert "unreadable data at bytes" in report.stopped_by and "skipped" in report.stopped_by


def test_a_byte_changed_outside_the_chunks_fails_the_data_sections_crc(log, tmp_path):
    data = bytearray(log.read_bytes())
    text = data.index(b"free_vibration")  # in the session metadata record, outside every chunk
    assert not any(offset < text < offset + 9 + n for offset, opcode, n in records(bytes(data)) if opcode == 0x06)
    data[text] = ord("F")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(DataError, match="damaged data: the data section fails its CRC check"):
        load_mcap_record(bad)
    report = recover(bad, tmp_path / "fixed.mcap")
    assert report.messages == 3002 and not report.complete
    assert "data section fails its CRC check" in report.stopped_by


TELEMETRY = [("device_time_us", "uint64"), ("angle_rad", "float64"), ("cart_position_m", "float64"),
             ("cart_velocity_m_s", "float64"), ("commanded_velocity_m_s", "float64"), ("status", "uint32")]


@pytest.mark.parametrize("fields, words", [
    ([f for f in TELEMETRY if f[0] != "device_time_us"], "has no field device_time_us"),
    ([f for f in TELEMETRY if f[0] != "cart_velocity_m_s"], "has no field cart_velocity_m_s"),
    ([(n, "string" if n == "angle_rad" else k) for n, k in TELEMETRY], "gives angle_rad as string, where rig reads a number"),
    ([(n, "float64" if n == "device_time_us" else k) for n, k in TELEMETRY], "gives device_time_us as float64, where rig reads a whole number"),
    ([(n, "bool" if n == "angle_rad" else k) for n, k in TELEMETRY], "gives angle_rad as bool"),
])
def test_a_telemetry_schema_without_what_rig_reads_says_what_is_wrong(tmp_path, fields, words):
    path = write_custom_log(tmp_path / "log.mcap", telemetry=fields)
    with pytest.raises(DataError) as caught:
        load_mcap_record(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: channel /telemetry: its schema rig_msgs/msg/Telemetry {words}")
    assert "a byte of the file changed" not in message and "\n" not in message


def test_an_events_schema_without_detail_says_so(tmp_path):
    path = write_custom_log(tmp_path / "log.mcap", events_schema=(("name", "string"),))
    with pytest.raises(DataError, match=r"channel /events: its schema rig_msgs/msg/Event has no field detail"):
        load_mcap_record(path)


def test_a_schema_that_is_not_ros2msg_text_says_so(tmp_path):
    path = write_custom_log(tmp_path / "log.mcap", telemetry=(("device_time_us", "uint64"), ("angle rad", "float64")))
    with pytest.raises(DataError, match=r"channel /telemetry: its schema 'rig_msgs/msg/Telemetry' cannot be read"):
        load_mcap_record(path)


@pytest.mark.parametrize("value", ["abc", [1, 2], True, 1.5, -5, 2**70, None, {"us": 1}])
def test_a_release_time_that_is_not_a_device_time_is_named(tmp_path, value):
    events = (("release_detected", {"release_device_time_us": value}), ("recording_ended", {"reason": "duration"}))
    path = write_custom_log(tmp_path / "log.mcap", events=events)
    with pytest.raises(DataError) as caught:
        load_mcap_record(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: the release_detected event gives release_device_time_us as ")
    assert "not a device time in whole microseconds" in message


def test_a_whole_number_release_time_written_as_a_float_is_read(tmp_path):
    events = (("release_detected", {"release_device_time_us": 5_100_000.0}), ("recording_ended", {"reason": "duration"}))
    path = write_custom_log(tmp_path / "log.mcap", events=events)
    assert load_mcap_record(path).t.shape[0] == 500


def test_the_custom_writer_makes_a_log_rig_reads(tmp_path):
    """The helper itself: with rig's own schema its log reads like a recorder's."""
    path = write_custom_log(tmp_path / "log.mcap")
    record = load_mcap_record(path)
    assert record.t.shape[0] == 500 and record.theta[0] == pytest.approx(0.8 * math.cos(0.54) * math.exp(-0.005), rel=1e-12)
    assert read_metadata(path)["session"]["kind"] == "free_vibration"
