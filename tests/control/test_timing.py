"""`rig status --timing`: the bare fixed-rate loop, its verdict, the figures kept for
`rig balance`, and the warning a host-loop run prints from them."""

from __future__ import annotations

import json

import pytest

from rig.cli import main
from rig.control.timing import TimingReport, measure_timing, save_report, warning_for


def report(rate_hz=1000.0, ticks=10_000, misses=0, p999_us=5.0) -> TimingReport:
    figures = {"p50": 1.0, "p99": 2.0, "p999": p999_us, "max": 2 * p999_us}
    return TimingReport(rate_hz=rate_hz, duration_s=ticks / rate_hz, ticks=ticks, deadline_misses=misses, lateness_us=figures,
                        jitter_us=figures, load_average=[0.0, 0.0, 0.0], host="testhost", measured_at=0.0)


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RIG_TIMING_DIR", str(tmp_path / "cache" / "timing"))
    monkeypatch.setattr("socket.gethostname", lambda: "testhost")


def test_the_bare_loop_counts_its_ticks_on_the_wall_clock():
    r = measure_timing(200.0, 0.5)
    assert 95 <= r.ticks + r.deadline_misses <= 100
    assert r.lateness_us["p50"] <= r.lateness_us["p99"] <= r.lateness_us["p999"] <= r.lateness_us["max"] + 1e-9


def test_the_verdict_follows_the_misses_and_the_lateness():
    assert report().holds and "holds 1000 Hz" in report().verdict()
    assert not report(misses=2).holds  # 2 in 10,000: above 1 in 10,000
    assert report(misses=1).holds
    late = report(p999_us=260.0)  # above a quarter of a 1 ms period
    assert not late.holds and "--on-device" in late.verdict()
    assert report(rate_hz=200.0, p999_us=260.0).holds  # a quarter of 5 ms is 1250 us


def test_a_balance_run_is_warned_only_by_a_failing_pre_flight_at_its_rate():
    assert warning_for(1000.0) is None  # none measured
    assert save_report(report(misses=50)) is None
    warning = warning_for(1000.0)
    assert "missed 50 of 10000 deadlines at 1000 Hz" in warning and "--on-device" in warning
    assert warning_for(500.0) is None  # another rate
    save_report(report())
    assert warning_for(1000.0) is None  # the last pre-flight holds


def test_a_corrupt_cache_gives_no_warning_and_no_error(tmp_path):
    save_report(report(misses=50))
    (tmp_path / "cache" / "timing" / "testhost-1000hz.json").write_text("{not json")
    assert warning_for(1000.0) is None


def test_rig_status_timing_prints_the_figures_and_keeps_them(capsys, tmp_path):
    code = main(["status", "--timing", "--rate", "500", "--duration", "0.4", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == (0 if out["holds"] else 1)
    assert out["rate_hz"] == 500.0 and out["ticks"] + out["deadline_misses"] >= 190
    kept = json.loads((tmp_path / "cache" / "timing" / "testhost-500hz.json").read_text())
    assert kept["ticks"] == out["ticks"]
    code = main(["status", "--timing", "--rate", "500", "--duration", "0.2"])
    text = capsys.readouterr().out
    assert "a bare loop at 500 Hz" in text and "verdict" in text and "p99.9" in text


def test_rate_without_timing_is_refused(capsys):
    assert main(["status", "--sim", "--rate", "500"]) == 2
    assert "--rate and --duration go with --timing" in capsys.readouterr().err


def test_the_kept_figures_follow_the_file_rule(tmp_path):
    """Written under a unique temporary name (an unrelated NAME.tmp is left alone), read only
    from a regular file (a FIFO left in its place is never opened, so nothing blocks)."""
    import os

    folder = tmp_path / "cache" / "timing"
    folder.mkdir(parents=True)
    bystander = folder / "testhost-1000hz.tmp"
    bystander.write_text("not ours")
    assert save_report(report(misses=50)) is None
    assert bystander.read_text() == "not ours"
    assert sorted(p.name for p in folder.iterdir()) == ["testhost-1000hz.json", "testhost-1000hz.tmp"]
    kept = folder / "testhost-1000hz.json"
    kept.unlink()
    os.mkfifo(kept)
    assert warning_for(1000.0) is None  # returns at once: a FIFO nobody writes would block a read


def test_a_cache_that_cannot_be_written_is_a_note_not_an_error(tmp_path):
    (tmp_path / "cache").write_text("a file where the cache folder should be")
    note = save_report(report())
    assert note is not None and note.startswith("the figures were not kept for `rig balance`")
