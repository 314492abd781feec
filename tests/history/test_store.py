"""The history database (rig.history.store): sessions round-trip; a process killed while
writing leaves only whole sessions; an old schema is migrated with its sessions kept; a
database that is not ours, or is newer, is refused with one line."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.history import store
from rig.history.store import Comparison, Estimate, HistoryError, ModelFit, Session, open_history

ROOT = Path(__file__).resolve().parents[2]


def _session(i: int = 0, **changes) -> Session:
    models = {
        "linear": ModelFit(2e-3 + i * 1e-6, {"stiffness": Estimate(29.43, 1e-3, True), "viscous": Estimate(0.1, 1e-3, True)}, 0.0),
        "coulomb": ModelFit(
            2e-4,
            {
                "stiffness": Estimate(29.43 + i * 1e-3, 2e-5, True),
                "viscous": Estimate(0.0615, 2e-5, True),
                "coulomb": Estimate(0.0427 + i * 1e-4, 6e-5, True),
            },
            0.3,
        ),
    }
    values = dict(
        rig_id="rig-1", source=f"logs/check-{i}.mcap", kind="check", models=models, firmware_id="rig-sim 0.1",
        recorded_utc=f"2026-01-{1 + i % 28:02d}T08:00:00+00:00", window_s=(0.5, 15.5), verdict="ok", summary="ok: ...",
        baseline="base.yaml", amplitude_rad=(0.56, 0.99),
        comparisons={"coulomb": Comparison(0.0427, 6e-5, 0.0427 + i * 1e-4, 6e-5, i * 1e-4 / 8.5e-5)},
    )
    values.update(changes)
    return Session(**values)


def test_sessions_round_trip(tmp_path):
    path = tmp_path / "deep" / "history.sqlite"  # the folder is created
    with open_history(path) as history:
        first = history.append(_session(0))
        second = history.append(_session(1, rig_id="rig-2", kind="identify", verdict=None, comparisons={}))
        assert (first, second) == (1, 2)
    with open_history(path, create=False) as history:
        read = history.sessions()
        assert history.rigs() == ["rig-1", "rig-2"]
        assert [s.id for s in history.sessions("rig-2")] == [2]
    assert read[0] == _session(0, id=1, analysed_utc=read[0].analysed_utc)
    assert read[1].models["coulomb"].parameters["coulomb"] == Estimate(0.0427 + 1e-4, 6e-5, True)
    assert read[1].comparisons == {} and read[1].verdict is None


def test_a_missing_database_is_not_created_when_only_read(tmp_path):
    with pytest.raises(HistoryError, match="no such history database"):
        open_history(tmp_path / "none.sqlite", create=False)
    assert not (tmp_path / "none.sqlite").exists()


WRITER = """
import sys
sys.path.insert(0, {root!r})
sys.path.insert(0, {tests!r})
from test_store import _session
from rig.history.store import open_history
with open_history({path!r}) as history:
    print("open", flush=True)
    i = 0
    while True:
        history.append(_session(i))
        i += 1
"""


@pytest.mark.parametrize("after_s", [0.3, 0.7, 1.1])
def test_a_process_killed_mid_write_leaves_only_whole_sessions(tmp_path, after_s):
    path = tmp_path / "history.sqlite"
    code = WRITER.format(root=str(ROOT), tests=str(Path(__file__).parent), path=str(path))
    writer = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout.readline().strip() == "open"
        time.sleep(after_s)
    finally:
        os.kill(writer.pid, signal.SIGKILL)
        writer.wait(timeout=10)
    with open_history(path) as history:
        assert history.connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        sessions = history.sessions()
        counts = history.connection.execute(
            "SELECT (SELECT COUNT(*) FROM models), (SELECT COUNT(*) FROM parameters), (SELECT COUNT(*) FROM comparisons)"
        ).fetchone()
    assert len(sessions) >= 1
    assert counts == (2 * len(sessions), 5 * len(sessions), len(sessions))  # no half session
    for i, s in enumerate(sorted(sessions, key=lambda s: s.id)):
        assert s == _session(i, id=i + 1, analysed_utc=s.analysed_utc)


def test_an_old_schema_is_migrated_and_keeps_its_sessions(tmp_path):
    path = tmp_path / "v1.sqlite"
    old = sqlite3.connect(path)
    old.executescript(store.SCHEMA_1)
    old.execute(f"PRAGMA application_id = {store.APPLICATION_ID}")
    old.execute("PRAGMA user_version = 1")
    old.execute(
        "INSERT INTO sessions (rig_id, firmware_id, recorded_utc, analysed_utc, source, kind, window_start_s, "
        "window_end_s, verdict, summary) VALUES ('rotary', NULL, NULL, '2025-06-01T10:00:00+00:00', "
        "'rotary_free_swing_1.csv', 'identify', 0.44, 5.0, NULL, NULL)"
    )
    old.execute("INSERT INTO models VALUES (1, 'coulomb', 0.0082, 0.0)")
    old.execute("INSERT INTO parameters VALUES (1, 'coulomb', 'coulomb', 1.93, 0.3, 1)")
    old.commit()
    old.close()
    with open_history(path) as history:
        assert history.connection.execute("PRAGMA user_version").fetchone()[0] == store.SCHEMA_VERSION == 2
        (kept,) = history.sessions()
        assert kept.rig_id == "rotary"
        assert kept.models["coulomb"] == ModelFit(0.0082, {"coulomb": Estimate(1.93, 0.3, True)}, 0.0)
        assert kept.comparisons == {} and kept.baseline is None and kept.amplitude_rad is None
        history.append(_session(3, rig_id="rotary"))
    with open_history(path) as history:
        assert [s.source for s in history.sessions("rotary")][0] == "rotary_free_swing_1.csv"
        assert len(history.sessions("rotary")) == 2


def _one_line(error: HistoryError) -> str:
    text = str(error)
    assert "\n" not in text
    return text


def test_a_database_that_is_not_ours_is_refused_in_one_line(tmp_path):
    text = tmp_path / "notes.sqlite"
    text.write_text("these are my notes\n")
    with pytest.raises(HistoryError) as refused:
        open_history(text)
    assert "not an SQLite file" in _one_line(refused.value)
    other = tmp_path / "other.sqlite"
    connection = sqlite3.connect(other)
    connection.execute("CREATE TABLE inventory (item TEXT)")
    connection.commit()
    connection.close()
    before = other.read_bytes()
    with pytest.raises(HistoryError) as refused:
        open_history(other)
    assert "not a rig history" in _one_line(refused.value) and "inventory" in str(refused.value)
    assert other.read_bytes() == before  # untouched
    stamped = tmp_path / "stamped.sqlite"
    connection = sqlite3.connect(stamped)
    connection.execute("PRAGMA application_id = 1234")
    connection.commit()
    connection.close()
    with pytest.raises(HistoryError, match="application id 0x4d2"):
        open_history(stamped)
    with pytest.raises(HistoryError, match="a folder"):
        open_history(tmp_path)


def test_a_viewer_never_turns_an_empty_file_into_a_history(tmp_path):
    empty = tmp_path / "empty.sqlite"
    empty.touch()
    with pytest.raises(HistoryError) as refused:
        open_history(empty, create=False)
    assert "an empty file, not a history database" in _one_line(refused.value)
    assert empty.stat().st_size == 0
    with open_history(empty) as history:  # a writer may start one there (an empty file is nothing yet)
        assert history.sessions() == []


def test_a_newer_schema_is_refused(tmp_path):
    path = tmp_path / "new.sqlite"
    open_history(path).close()
    connection = sqlite3.connect(path)
    connection.execute(f"PRAGMA user_version = {store.SCHEMA_VERSION + 1}")
    connection.commit()
    connection.close()
    with pytest.raises(HistoryError) as refused:
        open_history(path)
    assert "written by a newer rig" in _one_line(refused.value)


def test_an_empty_file_becomes_a_history(tmp_path):
    path = tmp_path / "empty.sqlite"
    path.write_bytes(b"")
    with open_history(path) as history:
        history.append(_session())
        assert len(history.sessions()) == 1


def test_a_busy_database_is_one_line(tmp_path, monkeypatch):
    path = tmp_path / "busy.sqlite"
    open_history(path).close()
    monkeypatch.setattr(store, "BUSY_TIMEOUT_S", 0.2)
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        with pytest.raises(HistoryError) as refused:
            with open_history(path) as history:
                history.append(_session())
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert "locked by another process" in _one_line(refused.value)


def test_a_history_that_is_a_device_or_a_fifo_is_refused_and_gets_no_journal(tmp_path):
    from tests.special import assert_dev_null_intact, fifo, null_device

    for path in (null_device(tmp_path), fifo(tmp_path)):
        mode = os.stat(path).st_mode
        with pytest.raises(HistoryError, match=rf"^{path}: a (character device|FIFO).*, not a history database file"):
            open_history(path)
        assert os.stat(path).st_mode == mode
        assert not Path(f"{path}-journal").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "null"]
    assert_dev_null_intact()


def test_a_new_history_on_a_full_disk_leaves_no_file(small_disk):
    (small_disk / "filler").write_bytes(b"x" * (small_disk_free(small_disk) - 2048))
    with pytest.raises(HistoryError, match="no space left on the device"):
        open_history(small_disk / "history.sqlite")
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler"]


def small_disk_free(path: Path) -> int:
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize


def test_a_new_history_over_the_file_size_limit_leaves_no_file(tmp_path):
    """The same class without a mount: RLIMIT_FSIZE makes every write past 2 KiB fail."""
    code = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (2048, 2048))\n"
        "from rig.history.store import HistoryError, open_history\n"
        "try:\n"
        f"    open_history({str(tmp_path / 'history.sqlite')!r})\n"
        "except HistoryError as exc:\n"
        "    print(exc)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=Path(__file__).resolve().parents[2])
    assert "no space left on the device" in done.stdout or "cannot be used" in done.stdout, done
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_while_appending_keeps_the_history_as_it_was(small_disk):
    with open_history(small_disk / "history.sqlite") as history:
        history.append(_session())
    before = (small_disk / "history.sqlite").read_bytes()
    (small_disk / "filler").write_bytes(b"x" * max(small_disk_free(small_disk) - 512, 0))
    with open_history(small_disk / "history.sqlite") as history:
        with pytest.raises(HistoryError, match="no space left on the device: nothing was added"):
            for _ in range(200):
                history.append(_session())
    (small_disk / "filler").unlink()
    with open_history(small_disk / "history.sqlite") as history:
        count = len(history.sessions())
    assert count >= 1 and (count > 1 or (small_disk / "history.sqlite").read_bytes() == before)
