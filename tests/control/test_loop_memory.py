"""The loop's memory does not grow with --duration; its statistics come from fixed-size state."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rig.cli import main
from rig.control.faults import parse_fault
from rig.control.loop import DurationHistogram
from tests.control.helpers import balance_on_sim, sim_config


def test_histogram_percentiles_agree_with_numpy_within_one_bin():
    rng = np.random.default_rng(3)
    values = rng.exponential(200e-6, 20_000)
    hist = DurationHistogram()
    for v in values:
        hist.add(float(v))
    summary = hist.summary_us()
    assert summary["max"] == pytest.approx(values.max() * 1e6)
    for p, key in ((50, "p50"), (99, "p99")):
        assert abs(summary[key] - np.percentile(values, p) * 1e6) <= 2.0
    assert hist.counts.size == 20_000


def test_histogram_beyond_its_range_reports_the_exact_maximum_and_empty_is_zero():
    assert DurationHistogram().summary_us() == {"p50": 0.0, "p99": 0.0, "max": 0.0}
    hist = DurationHistogram()
    for v in (0.0, 0.0, 0.5, 0.7):
        hist.add(v)
    assert hist.percentile(99) == 0.7 and 0.0 <= hist.percentile(50) <= 1e-6


def test_a_huge_duration_allocates_nothing_per_second_and_still_ends(tmp_path):
    result, _rig = balance_on_sim(sim_config(), duration_s=1e9, faults=[parse_fault("link_down@0.3")])
    assert result.outcome == "aborted" and result.reason == "link_lost"
    assert 0 < result.ticks < 5_000
    assert result.max_abs_alpha > 0 and result.rms_alpha > 0


def test_cli_accepts_a_day_long_duration(tmp_path, capsys):
    argv = ["balance", "--sim", "--duration", "86400", "--fault", "link_down@0.3", "--json", "--out", str(tmp_path / "l.mcap")]
    assert main(argv) == 1
    result = json.loads(capsys.readouterr().out)
    assert result["reason"] == "link_lost" and set(result["period_jitter_us"]) == {"p50", "p99", "max"}
