"""Reading logs: the identifier's window, clear errors for broken files, CSV export."""

from __future__ import annotations

import numpy as np
import pytest

from rig.errors import DataError
from rig.logio import LogPathError, export_csv, load_mcap_record
from rig.records import load_record
from tests.logio.helpers import damaged_copy, telemetry_row, write_balance_log, write_log


def test_record_starts_at_the_release_and_ends_with_the_recording(tmp_path):
    path = tmp_path / "log.mcap"
    write_log(path, 1000)
    record = load_mcap_record(path)
    assert record.t.shape[0] == 900
    assert record.t[0] == 0.0 and record.t[-1] == pytest.approx(0.899)
    assert record.theta[0] == telemetry_row(100)[1]
    assert record.v is None  # the drive did not measure velocity (NaN)
    assert record.x[0] == pytest.approx(0.1)
    whole = load_mcap_record(path, whole=True)
    assert whole.t.shape[0] == 1000


def test_load_record_dispatches_mcap(tmp_path):
    path = tmp_path / "log.mcap"
    write_log(path, 1000)
    record = load_record(path)
    assert record.theta.shape == (900,) and record.source == str(path)


def test_truncated_file_error_names_recover(tmp_path):
    path = tmp_path / "log.mcap"
    write_log(path, 2000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-300])
    with pytest.raises(DataError, match="rig recover"):
        load_mcap_record(cut)


@pytest.mark.parametrize("content, match", [(b"", "empty file"), (b"hello world, not mcap", "not an MCAP file")])
def test_non_mcap_files_are_data_errors(tmp_path, content, match):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(DataError, match=match):
        load_mcap_record(path)


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match="no such recording"):
        load_mcap_record(tmp_path / "nope.mcap")


def test_csv_export_reads_back_to_the_same_arrays(tmp_path):
    path = tmp_path / "log.mcap"
    write_log(path, 1000)
    csv = tmp_path / "log.csv"
    assert export_csv(path, csv) == 900
    assert csv.read_text().splitlines()[0] == "t,theta,u,x"
    from_csv, from_mcap = load_record(csv), load_mcap_record(path)
    np.testing.assert_allclose(from_csv.t, from_mcap.t, atol=1e-6)
    np.testing.assert_allclose(from_csv.theta, from_mcap.theta, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(from_csv.x, from_mcap.x, rtol=1e-9)
    with pytest.raises(LogPathError, match="already exists"):
        export_csv(path, csv)
    assert export_csv(path, csv, overwrite=True, whole=True) == 1000


@pytest.mark.parametrize("where", ["frame", "middle"])
def test_a_damaged_chunk_is_a_data_error_naming_the_file_and_recover(tmp_path, where):
    path = tmp_path / "log.mcap"
    write_log(path, 3000)
    bad = damaged_copy(path, tmp_path, where)
    with pytest.raises(DataError) as caught:
        load_mcap_record(bad)
    message = str(caught.value)
    assert message.startswith(f"{bad}: damaged data: a chunk ") and "\n" not in message
    assert f"rig recover {bad} --out" in message


def test_the_balance_topic_is_the_one_the_balance_loop_writes():
    from rig.control.ticklog import TICK_TOPIC
    from rig.logio.reader import BALANCE_TOPIC

    assert BALANCE_TOPIC == TICK_TOPIC


def test_a_balance_log_is_named_as_such_with_what_to_do(tmp_path):
    path = tmp_path / "balance.mcap"
    write_balance_log(path)
    with pytest.raises(DataError) as caught:
        load_mcap_record(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: a balance log from `rig balance`") and "\n" not in message
    assert f"rig export {path} --out OUT.csv" in message


def test_csv_export_of_a_balance_log_writes_every_tick_field(tmp_path):
    path = tmp_path / "balance.mcap"
    fields = write_balance_log(path, 50)
    csv = tmp_path / "balance.csv"
    assert export_csv(path, csv) == 50
    lines = csv.read_text().splitlines()
    assert lines[0].split(",") == list(fields)
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert table.shape == (50, len(fields))
    np.testing.assert_array_equal(table[:, 0], np.arange(50))
    np.testing.assert_allclose(table[7, 1:], [0.007 + k for k in range(1, len(fields))], rtol=1e-14)


LIBRARY_WORDS = ("Error", "Exceeded", "struct", "mcap.", "Traceback", "EOF")


@pytest.mark.parametrize("fraction", [0.02, 0.3, 0.5, 0.77, 0.999])
def test_a_recording_cut_anywhere_is_called_cut_off_in_our_words(tmp_path, fraction):
    from rig.logio import read_metadata
    from rig.records import load_record

    path = tmp_path / "log.mcap"
    write_log(path, 3000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: max(9, int(len(data) * fraction))])
    for read in (load_mcap_record, load_record, read_metadata):
        with pytest.raises(DataError) as caught:
            read(cut)
        message = str(caught.value)
        assert message.startswith(f"{cut}: the recording is cut off")
        # rig recover when it can rebuild something (tests/logio/test_cut_advice.py), else why not
        assert f"rig recover {cut} --out FIXED.mcap" in message or "nothing in it can be recovered" in message
        assert not any(word in message for word in LIBRARY_WORDS), message


@pytest.mark.parametrize("where, words", [("frame", "a chunk does not decompress"), ("middle", "a chunk ")])
def test_a_finished_recording_with_a_changed_byte_is_damaged_in_our_words(tmp_path, where, words):
    path = tmp_path / "log.mcap"
    write_log(path, 3000)
    bad = damaged_copy(path, tmp_path, where)
    with pytest.raises(DataError) as caught:
        load_mcap_record(bad)
    message = str(caught.value)
    assert message.startswith(f"{bad}: damaged data: {words}") and "a byte of the file changed" in message
    assert not any(word in message for word in LIBRARY_WORDS), message
