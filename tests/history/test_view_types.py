"""A history database whose columns hold what they should not (text or a blob in a REAL
column, a number where a name is): `rig history` leaves the session out with a note
and shows the rest (issue 23, section 3: a TypeError before)."""

from __future__ import annotations

import json
import sqlite3

import pytest

from rig.cli import main
from rig.history.store import open_history
from rig.history.view import NOTED_SESSIONS, fleet_outliers, format_table, usable_sessions
from tests.history.test_store import _session

DAMAGE = [
    ("UPDATE parameters SET value = 'abc' WHERE session_id = 2 AND name = 'viscous' AND model = 'coulomb'",
     "the coulomb model's viscous is 'abc', not a number"),
    ("UPDATE parameters SET value = x'00ff' WHERE session_id = 2 AND name = 'coulomb'", "the coulomb model's coulomb is a blob of 2 bytes"),
    ("UPDATE parameters SET stderr = 'big' WHERE session_id = 2 AND name = 'coulomb'", "has a standard error of 'big'"),
    ("UPDATE parameters SET stderr = -1.0 WHERE session_id = 2 AND name = 'coulomb'", "has a standard error of -1.0"),
    ("UPDATE models SET sigma_rad = 'small' WHERE session_id = 2 AND model = 'linear'", "the linear model's sigma is 'small'"),
    ("UPDATE models SET ljung_box_p = x'01' WHERE session_id = 2 AND model = 'linear'", "Ljung-Box p is a blob of 1 bytes"),
    ("UPDATE sessions SET rig_id = x'35' WHERE id = 2", "its rig_id is a blob of 1 bytes, not text"),  # TEXT affinity: 5 is '5'
    ("UPDATE sessions SET source = '' WHERE id = 2", "its source is empty"),
    ("UPDATE sessions SET kind = x'41' WHERE id = 2", "its kind is a blob of 1 bytes, not text"),
    ("UPDATE sessions SET recorded_utc = x'3230' WHERE id = 2", "its recorded_utc is a blob of 2 bytes, not text"),
    ("UPDATE sessions SET window_start_s = 'soon' WHERE id = 2", "its window holds 'soon', not a number"),
    ("UPDATE sessions SET amplitude_high_rad = 'wide' WHERE id = 2", "its amplitude holds 'wide'"),
    ("UPDATE comparisons SET z = 'far' WHERE session_id = 2", "the comparison of coulomb has a z of 'far'"),
    ("UPDATE comparisons SET value = '1e9x' WHERE session_id = 2", "the comparison of coulomb has a value of '1e9x'"),
    ("UPDATE parameters SET value = 9e999 WHERE session_id = 2 AND name = 'viscous' AND model = 'coulomb'", "is inf, not a number"),
]


def _database(path, sessions: int = 4):
    with open_history(path) as history:
        for i in range(sessions):
            history.append(_session(i, rig_id=f"rig-{1 + i % 3}"))
    return path


def _damaged(path, sql: str):
    connection = sqlite3.connect(path)
    with connection:
        changed = connection.execute(sql).rowcount
    connection.close()
    assert changed >= 1, sql
    return path


@pytest.mark.parametrize("sql, words", DAMAGE)
def test_a_session_with_a_field_of_the_wrong_type_is_left_out_with_a_note(tmp_path, capsys, sql, words):
    db = _damaged(_database(tmp_path / "h.sqlite"), sql)
    assert main(["history", "--history", str(db)]) == 0
    captured = capsys.readouterr()
    (note,) = captured.err.splitlines()
    assert note.startswith(f"rig history: note: {db}: session 2 (rig ") and "left out: " in note and words in note, note
    assert "3 sessions" in captured.out and "Traceback" not in captured.err
    with open_history(db, create=False) as history:
        kept, notes = usable_sessions(history.sessions(), str(db))
    assert [s.id for s in kept] == [1, 3, 4] and len(notes) == 1
    format_table(kept)
    fleet_outliers(kept)


def test_json_and_plots_work_on_the_rest(tmp_path, capsys):
    db = _damaged(_database(tmp_path / "h.sqlite"), DAMAGE[0][0])
    assert main(["history", "--history", str(db), "--json", "--plots", str(tmp_path / "plots")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [s["id"] for s in out["sessions"]] == [1, 3, 4] and len(out["notes"]) == 1 and out["plots"]


def test_many_damaged_sessions_are_counted_not_listed(tmp_path, capsys):
    db = _damaged(_database(tmp_path / "h.sqlite", sessions=12), "UPDATE models SET sigma_rad = 'x' WHERE session_id > 2")
    assert main(["history", "--history", str(db)]) == 0
    notes = capsys.readouterr().err.splitlines()
    assert len(notes) == NOTED_SESSIONS + 1 and notes[-1].endswith(f"{10 - NOTED_SESSIONS} more sessions left out for the same kind of reason")


def test_an_undamaged_database_has_no_notes(tmp_path, capsys):
    db = _database(tmp_path / "h.sqlite")
    assert main(["history", "--history", str(db)]) == 0
    assert capsys.readouterr().err == ""
