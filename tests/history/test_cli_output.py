"""rig history's header line (review of main, finding 21): on stdout without the message
prefix, singular for one, each database once however often it is named."""

from __future__ import annotations

import json

from rig.cli import main


def _database(tmp_path, capsys):
    from tests.test_batch_skip import _free_csv

    db = tmp_path / "h.sqlite"
    csv = _free_csv(tmp_path / "free.csv")
    assert main(["identify", str(csv), "--model", "coulomb", "--history", str(db), "--rig", "bench",
                 "--recorded", "2026-01-01T00:00:00Z"]) == 0
    capsys.readouterr()
    return db


def test_the_header_says_one_session_of_one_rig(tmp_path, capsys):
    db = _database(tmp_path, capsys)
    assert main(["history", "--history", str(db)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first == f"{db}: 1 session of 1 rig"


def test_a_database_named_twice_is_listed_and_read_once(tmp_path, capsys):
    db = _database(tmp_path, capsys)
    assert main(["history", "--history", str(db), "--db", str(db), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["databases"] == [str(db)] and len(payload["sessions"]) == 1
