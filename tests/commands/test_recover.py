"""`rig recover IN --out OUT` at the command line: summary, JSON, and refusals."""

from __future__ import annotations

import json
import re

import pytest
from mcap.reader import make_reader

from rig.cli import main
from rig.logio import read_channel, read_events
from tests.logio.helpers import damaged_copy, write_log


@pytest.fixture
def truncated(tmp_path):
    path = tmp_path / "complete.mcap"
    write_log(path, 3000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 3 // 4])
    return cut


def test_recover_prints_what_it_kept(truncated, tmp_path, capsys):
    out = tmp_path / "fixed.mcap"
    assert main(["recover", str(truncated), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    first = text.splitlines()[0]
    assert re.fullmatch(
        rf"recovered {re.escape(str(out))} from {re.escape(str(truncated))} \(the file ends inside a record "
        r"\(cut off by a crash\): \d+ messages recovered up to byte \d+\)",
        first,
    )
    assert "unpack" not in text and "error" not in text
    assert "/telemetry" in text
    with open(out, "rb") as stream:
        assert make_reader(stream, validate_crcs=True).get_summary().statistics.message_count > 1000


def test_recover_json(truncated, tmp_path, capsys):
    out = tmp_path / "fixed.mcap"
    assert main(["recover", str(truncated), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["output"] == str(out) and report["complete"] is False
    assert report["per_topic"]["/telemetry"] == report["messages"] - report["per_topic"].get("/events", 0)
    assert 0 < report["span_s"] < 3.0


def test_recover_refusals(truncated, tmp_path, capsys):
    out = tmp_path / "fixed.mcap"
    out.write_bytes(b"old")
    assert main(["recover", str(truncated), "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err and out.read_bytes() == b"old"
    assert main(["recover", str(truncated), "--out", str(truncated), "--force"]) == 2
    assert "that is an input of this command" in capsys.readouterr().err
    assert main(["recover", str(tmp_path / "missing.mcap"), "--out", str(tmp_path / "n.mcap")]) == 2
    assert "no such recording" in capsys.readouterr().err
    assert main(["recover", str(truncated), "--out", str(tmp_path / "n.csv")]) == 2
    assert ".mcap" in capsys.readouterr().err
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert main(["recover", str(empty), "--out", str(tmp_path / "n.mcap")]) == 2
    assert "empty file" in capsys.readouterr().err
    assert not (tmp_path / "n.mcap").exists()


def test_recover_of_a_damaged_chunk_says_so(tmp_path, capsys):
    path = tmp_path / "complete.mcap"
    write_log(path, 3000)
    bad = damaged_copy(path, tmp_path, "frame")
    out = tmp_path / "fixed.mcap"
    assert main(["recover", str(bad), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert not report["complete"] and len(report["damaged_chunks"]) == 1
    assert report["stopped_by"].startswith(f"damaged data in 1 chunk(s) at byte {report['damaged_chunks'][0]} (a chunk does not decompress)")
    assert report["stopped_by"].endswith(f"): skipped; {report['messages']} messages recovered from the rest")
    # only the damaged chunk (the second of six, 500 samples) is lost: the end of the recording is kept
    original = read_channel(path, "/telemetry")
    kept = read_channel(out, "/telemetry")
    assert len(kept) == len(original) - 500
    assert kept.log_time_ns[-1] == original.log_time_ns[-1]
    assert [e.name for e in read_events(out)] == [e.name for e in read_events(path)]


def test_recover_into_an_unwritable_directory_names_the_output(truncated, capsys):
    assert main(["recover", str(truncated), "--out", "/proc/x.mcap"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rig recover: error: /proc/x.mcap: cannot write in /proc: ") and err.count("\n") == 1
    assert "recovering-" not in err and "does not exist" not in err
