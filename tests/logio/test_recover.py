"""recover(): a truncated log becomes a complete indexed file with every message before the cut."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader

from rig.errors import DataError, UsageError
from rig.logio import LogPathError, load_mcap_record, read_attachments, read_channel, read_metadata, recover
from tests.logio.helpers import telemetry_row, write_log


def _messages(path):
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        return [(c.topic, m.sequence, m.log_time) for _s, c, m in reader.iter_messages(log_time_order=False)]


@pytest.fixture(scope="module")
def complete(tmp_path_factory):
    path = tmp_path_factory.mktemp("recover") / "complete.mcap"
    write_log(path, 3000)
    return path


@pytest.mark.parametrize("keep", [0.2, 0.45, 0.7, 0.93, 0.999])
def test_every_message_before_the_cut_is_kept(tmp_path, complete, keep):
    data = complete.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep)])
    out = tmp_path / "fixed.mcap"
    report = recover(cut, out)
    assert not report.complete and report.stopped_by
    recovered = _messages(out)
    original = _messages(complete)
    assert recovered == original[: len(recovered)]  # a prefix, in order, nothing invented
    assert report.messages == len(recovered) > 0
    # the chunks that were wholly on disk are all there
    with open(complete, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    whole = [c for c in chunks if c.chunk_start_offset + c.chunk_length + 200 <= len(data) * keep]
    assert report.per_topic.get("/telemetry", 0) >= sum(1 for _ in whole) * 500 - 500
    assert read_metadata(out)["recovery"]["complete_input"] == "False"
    assert read_attachments(out) == read_attachments(complete)


def test_a_complete_file_is_copied_whole(tmp_path, complete):
    out = tmp_path / "copy.mcap"
    report = recover(complete, out)
    assert report.complete and report.stopped_by == ""
    assert _messages(out) == _messages(complete)
    metadata = read_metadata(out)
    assert metadata["session"]["kind"] == "free_vibration"
    assert load_mcap_record(out).t.shape == load_mcap_record(complete).t.shape


def test_recovered_record_has_the_samples_up_to_the_cut(tmp_path, complete):
    data = complete.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    recover(cut, tmp_path / "fixed.mcap")
    device = read_channel(tmp_path / "fixed.mcap", "/telemetry").values["device_time_us"].tolist()
    assert device == [telemetry_row(i)[0] for i in range(len(device))]
    record = load_mcap_record(tmp_path / "fixed.mcap")  # no recording_ended event: up to the last sample
    assert record.t.shape[0] == len(device) - 100


def test_empty_and_foreign_files_are_refused(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(DataError, match="empty file"):
        recover(empty, tmp_path / "out.mcap")
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"t,alpha\n0,1\n")
    with pytest.raises(DataError, match="not an MCAP file"):
        recover(foreign, tmp_path / "out.mcap")
    with pytest.raises(DataError, match="no such recording"):
        recover(tmp_path / "missing.mcap", tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_header_only_file_has_nothing_to_recover(tmp_path, complete):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(complete.read_bytes()[:40])
    with pytest.raises(DataError, match="no message could be read|header"):
        recover(cut, tmp_path / "out.mcap")
    assert list(tmp_path.iterdir()) == [cut]


def test_output_rules(tmp_path, complete):
    out = tmp_path / "out.mcap"
    out.write_bytes(b"old")
    with pytest.raises(LogPathError, match="already exists"):
        recover(complete, out)
    assert out.read_bytes() == b"old"
    recover(complete, out, overwrite=True)
    assert len(_messages(out)) == 3002
    with pytest.raises(UsageError, match="not the input itself"):
        recover(out, out, overwrite=True)
    with pytest.raises(LogPathError, match="does not exist"):
        recover(complete, tmp_path / "no" / "out.mcap")
