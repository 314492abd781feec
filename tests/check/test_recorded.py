"""--recorded never overrides a recording's own time (review of main, finding 12): it is
for a CSV, which does not say; an MCAP that says is refused with a different time, before
any fit and before anything is stored."""

from __future__ import annotations

import pytest

from rig.cli import main


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rec")
    mcap = folder / "free.mcap"
    assert main(["record", "--sim", "--duration", "3", "--out", str(mcap), "--json"]) == 0
    results = folder / "results.yaml"
    assert main(["identify", str(mcap), "--out", str(results), "--model", "coulomb"]) == 0
    return mcap, results


@pytest.mark.parametrize("command", ["identify", "check"])
def test_recorded_with_a_recording_that_says_its_own_time_is_refused(tmp_path, capsys, made, command):
    mcap, results = made
    db = tmp_path / "h.sqlite"
    argv = [command, str(mcap), "--recorded", "2020-01-01", "--history", str(db)]
    if command == "check":
        argv += ["--baseline", str(results)]
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rig {command}: error: --recorded 2020-01-01T00:00:00+00:00: {mcap} says it was recorded at "), err
    assert not db.exists()  # refused before the history was opened


def test_recorded_with_a_recording_made_now_is_refused(capsys, made):
    _mcap, results = made
    assert main(["check", "--sim", "--baseline", str(results), "--recorded", "2020-01-01", "--no-history"]) == 2
    assert "a recording made now has its own time" in capsys.readouterr().err


def test_recorded_is_used_for_a_csv(tmp_path, capsys):
    import json

    from tests.test_batch_skip import _free_csv

    csv = _free_csv(tmp_path / "free.csv")
    db = tmp_path / "h.sqlite"
    assert main(["identify", str(csv), "--model", "coulomb", "--history", str(db), "--rig", "bench", "--recorded", "2020-01-01"]) == 0
    capsys.readouterr()
    assert main(["history", "--history", str(db), "--json"]) == 0
    (session,) = json.loads(capsys.readouterr().out)["sessions"]
    assert session["recorded_utc"].startswith("2020-01-01T00:00:00")
