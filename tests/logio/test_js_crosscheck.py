"""The TypeScript MCAP implementation (@mcap/core) and Foxglove's CDR decoder read our logs."""

from __future__ import annotations

import math

import pytest

from rig.logio import recover
from tests.logio.helpers import telemetry_row, write_log


def test_indexed_reader_with_crcs_reads_every_message_and_field(tmp_path, mcap_js):
    path = tmp_path / "log.mcap"
    write_log(path, 2000)
    summary = mcap_js(path)
    telemetry = summary["topics"]["/telemetry"]
    assert telemetry["count"] == 2000 and telemetry["sequences_ok"]
    rows = [telemetry_row(i) for i in range(2000)]
    assert telemetry["fields"]["angle_rad"] == pytest.approx(math.fsum(r[1] for r in rows), rel=1e-12)
    assert telemetry["fields"]["device_time_us"] == sum(r[0] for r in rows)
    assert telemetry["fields"]["frame_sequence"] == sum(r[7] for r in rows)
    assert summary["topics"]["/events"]["names"] == ["release_detected", "recording_ended"]
    assert set(summary["metadata"]) == {"session", "config.sim"}
    assert summary["attachments"] == ["configs/sim.yaml"]


def test_recovered_file_is_complete_for_the_indexed_reader(tmp_path, mcap_js):
    path = tmp_path / "log.mcap"
    write_log(path, 3000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    report = recover(cut, tmp_path / "fixed.mcap")
    summary = mcap_js(tmp_path / "fixed.mcap")
    assert summary["topics"]["/telemetry"]["count"] == report.per_topic["/telemetry"]
    assert "recovery" in summary["metadata"]
