"""The rig's history: every session's results in one SQLite database (stdlib `sqlite3`).

A session is one recording analysed: which rig (the operator's ``rig_id``), the firmware
id, when it was recorded and analysed, the recording, the window fitted, and per
friction model its sigma and every parameter with its standard error; a `rig check`
session adds its verdict, the baseline, the amplitude range and each parameter's
comparison with the baseline (schema 2). `History.append` writes
a session in one transaction (``BEGIN IMMEDIATE`` ... ``COMMIT``), so a process killed
mid-write leaves the database as it was before that session, never half a session.

The file is marked as ours by SQLite's ``application_id`` (`APPLICATION_ID`) and
versioned by its ``user_version`` (`SCHEMA_VERSION`); an older schema is migrated on
open, step by step in one transaction (`MIGRATIONS`). A database that is not ours (not
SQLite, or SQLite with another application id or tables of its own) and one from a newer
rig are refused with one line.

Parameters are stored under the fit core's term names (`rig.identify.fit.TERMS`:
stiffness, viscous, coulomb, cubic, ...; units in `rig.identify.fit.UNITS`), so the
paper's c1/c2, whose meaning depends on the model, never reach the database.

Failure modes: `HistoryError` (a UsageError, exit 2) naming the file for a database that
is not ours or is newer, a path that cannot be opened or created, or a database locked by
another writer for longer than `BUSY_TIMEOUT_S`.
"""

from __future__ import annotations

import datetime
import errno
import os
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from rig.errors import UsageError

APPLICATION_ID = 0x52494748
"""SQLite's application_id of a rig history ("RIGH")."""

SCHEMA_VERSION = 2
"""The schema this code writes; older ones are migrated (`MIGRATIONS`)."""

DEFAULT_PATH = Path("logs") / "history.sqlite"
BUSY_TIMEOUT_S = 10.0
"""How long to wait for another process's write to finish before giving up."""

_SQLITE_HEADER = b"SQLite format 3\x00"

SCHEMA_1 = """
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    rig_id TEXT NOT NULL,
    firmware_id TEXT,
    recorded_utc TEXT,
    analysed_utc TEXT NOT NULL,
    source TEXT NOT NULL,
    kind TEXT NOT NULL,
    window_start_s REAL,
    window_end_s REAL,
    verdict TEXT,
    summary TEXT
);
CREATE INDEX sessions_by_rig ON sessions (rig_id, recorded_utc);
CREATE TABLE models (
    session_id INTEGER NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
    model TEXT NOT NULL,
    sigma_rad REAL NOT NULL,
    ljung_box_p REAL,
    PRIMARY KEY (session_id, model)
);
CREATE TABLE parameters (
    session_id INTEGER NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
    model TEXT NOT NULL,
    name TEXT NOT NULL,
    value REAL NOT NULL,
    stderr REAL,
    reliable INTEGER,
    PRIMARY KEY (session_id, model, name)
);
"""
"""Version 1: sessions, each model's sigma, each model's parameters."""

OUR_TABLES = {"sessions", "models", "parameters"}

SCHEMA_2 = """
ALTER TABLE sessions ADD COLUMN baseline TEXT;
ALTER TABLE sessions ADD COLUMN amplitude_low_rad REAL;
ALTER TABLE sessions ADD COLUMN amplitude_high_rad REAL;
CREATE TABLE comparisons (
    session_id INTEGER NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    baseline_value REAL NOT NULL,
    baseline_stderr REAL,
    value REAL NOT NULL,
    stderr REAL,
    z REAL,
    PRIMARY KEY (session_id, name)
);
"""
"""Version 2 (`rig check`): the baseline a session was checked against, the amplitude
range fitted, and each parameter's comparison with the baseline."""

MIGRATIONS: dict[int, str] = {2: SCHEMA_2}
"""version -> the SQL that takes a database of version - 1 to it."""


class HistoryError(UsageError):
    """The history database cannot be used (see the module docstring)."""


@dataclass(frozen=True)
class Estimate:
    """One parameter: value (SI, `rig.identify.fit.UNITS`), standard error (None: not
    estimated, e.g. k fixed by a length), whether that error can be trusted."""

    value: float
    stderr: float | None = None
    reliable: bool | None = None


@dataclass(frozen=True)
class ModelFit:
    """One friction model of a session: sigma (rad), Ljung-Box p, its parameters by term."""

    sigma_rad: float
    parameters: Mapping[str, Estimate]
    ljung_box_p: float | None = None


@dataclass(frozen=True)
class Comparison:
    """A check's comparison of one parameter: the baseline's value and standard error,
    the session's, and z = the difference in combined standard errors (None: no errors)."""

    baseline_value: float
    baseline_stderr: float | None
    value: float
    stderr: float | None
    z: float | None


@dataclass(frozen=True)
class Session:
    """One analysed recording (see the module docstring). Times are ISO 8601 UTC text;
    ``kind`` is "identify" or "check"; ``verdict`` a check's ok/drifted/unexplained."""

    rig_id: str
    source: str
    kind: str
    models: Mapping[str, ModelFit]
    firmware_id: str | None = None
    recorded_utc: str | None = None
    analysed_utc: str | None = None
    window_s: tuple[float, float] | None = None
    verdict: str | None = None
    summary: str | None = None
    baseline: str | None = None
    amplitude_rad: tuple[float, float] | None = None
    comparisons: Mapping[str, Comparison] = field(default_factory=dict)
    id: int | None = None

    @property
    def when_utc(self) -> str:
        """When the recording was made, else when it was analysed."""
        return self.recorded_utc or self.analysed_utc or ""


def utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


class History:
    """An open history database (`open_history`); use as a context manager."""

    def __init__(self, connection: sqlite3.Connection, path: Path):
        self.connection = connection
        self.path = path

    def __enter__(self) -> "History":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        self.connection.close()

    def append(self, session: Session) -> int:
        """Write ``session`` in one transaction; its new id."""
        c = self.connection
        try:
            c.execute("BEGIN IMMEDIATE")
            try:
                cursor = c.execute(
                    "INSERT INTO sessions (rig_id, firmware_id, recorded_utc, analysed_utc, source, kind, "
                    "window_start_s, window_end_s, verdict, summary, baseline, amplitude_low_rad, amplitude_high_rad) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        session.rig_id,
                        session.firmware_id,
                        session.recorded_utc,
                        session.analysed_utc or utc_now(),
                        session.source,
                        session.kind,
                        None if session.window_s is None else float(session.window_s[0]),
                        None if session.window_s is None else float(session.window_s[1]),
                        session.verdict,
                        session.summary,
                        session.baseline,
                        None if session.amplitude_rad is None else float(session.amplitude_rad[0]),
                        None if session.amplitude_rad is None else float(session.amplitude_rad[1]),
                    ),
                )
                session_id = int(cursor.lastrowid)
                for model, fit in session.models.items():
                    c.execute(
                        "INSERT INTO models (session_id, model, sigma_rad, ljung_box_p) VALUES (?, ?, ?, ?)",
                        (session_id, model, float(fit.sigma_rad), _real(fit.ljung_box_p)),
                    )
                    c.executemany(
                        "INSERT INTO parameters (session_id, model, name, value, stderr, reliable) "
                        "VALUES (?, ?, ?, ?, ?, ?)",
                        [
                            (session_id, model, name, float(e.value), _real(e.stderr), _flag(e.reliable))
                            for name, e in fit.parameters.items()
                        ],
                    )
                c.executemany(
                    "INSERT INTO comparisons (session_id, name, baseline_value, baseline_stderr, value, stderr, z) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?)",
                    [
                        (session_id, name, float(k.baseline_value), _real(k.baseline_stderr), float(k.value),
                         _real(k.stderr), _real(k.z))
                        for name, k in session.comparisons.items()
                    ],
                )
                c.execute("COMMIT")
            except BaseException:
                if c.in_transaction:  # SQLite rolls back itself on some errors (a full disk)
                    c.execute("ROLLBACK")
                raise
        except (sqlite3.Error, UnicodeDecodeError) as exc:
            raise _error(self.path, exc) from None
        return session_id

    def sessions(self, rig_id: str | None = None) -> list[Session]:
        """Every session (of ``rig_id`` if given), oldest first (by recording time, else
        analysis time, then id)."""
        c = self.connection
        try:
            where, args = ("WHERE rig_id = ?", (rig_id,)) if rig_id is not None else ("", ())
            rows = c.execute(
                "SELECT id, rig_id, firmware_id, recorded_utc, analysed_utc, source, kind, window_start_s, "
                "window_end_s, verdict, summary, baseline, amplitude_low_rad, amplitude_high_rad "
                f"FROM sessions {where} "
                "ORDER BY COALESCE(recorded_utc, analysed_utc), id",
                args,
            ).fetchall()
            models: dict[int, dict[str, dict]] = {}
            comparisons: dict[int, dict[str, Comparison]] = {}
            ids = [r[0] for r in rows]
            for chunk in _chunks(ids, 500):
                marks = ",".join("?" * len(chunk))
                for sid, model, sigma, p in c.execute(
                    f"SELECT session_id, model, sigma_rad, ljung_box_p FROM models WHERE session_id IN ({marks})", chunk
                ):
                    models.setdefault(sid, {})[model] = {"sigma": sigma, "p": p, "parameters": {}}
                for sid, model, name, value, stderr, reliable in c.execute(
                    "SELECT session_id, model, name, value, stderr, reliable FROM parameters "
                    f"WHERE session_id IN ({marks}) ORDER BY rowid",
                    chunk,
                ):
                    entry = models.setdefault(sid, {}).setdefault(model, {"sigma": float("nan"), "p": None, "parameters": {}})
                    entry["parameters"][name] = Estimate(value, stderr, None if reliable is None else bool(reliable))
                for sid, name, *numbers in c.execute(
                    "SELECT session_id, name, baseline_value, baseline_stderr, value, stderr, z FROM comparisons "
                    f"WHERE session_id IN ({marks}) ORDER BY rowid",
                    chunk,
                ):
                    comparisons.setdefault(sid, {})[name] = Comparison(*numbers)
        except (sqlite3.Error, UnicodeDecodeError) as exc:
            raise _error(self.path, exc) from None
        out = []
        for r in rows:
            fits = {
                name: ModelFit(m["sigma"], m["parameters"], m["p"]) for name, m in models.get(r[0], {}).items()
            }
            window = None if r[7] is None else (r[7], r[8])
            amplitude = None if r[12] is None else (r[12], r[13])
            out.append(
                Session(
                    rig_id=r[1], firmware_id=r[2], recorded_utc=r[3], analysed_utc=r[4], source=r[5], kind=r[6],
                    window_s=window, verdict=r[9], summary=r[10], baseline=r[11], amplitude_rad=amplitude,
                    comparisons=comparisons.get(r[0], {}), id=r[0], models=fits,
                )
            )
        return out

    def rigs(self) -> list[str]:
        """The rig ids in the database, sorted."""
        try:
            return [r[0] for r in self.connection.execute("SELECT DISTINCT rig_id FROM sessions ORDER BY rig_id")]
        except (sqlite3.Error, UnicodeDecodeError) as exc:
            raise _error(self.path, exc) from None


def _real(value) -> float | None:
    return None if value is None else float(value)


def _flag(value) -> int | None:
    return None if value is None else int(bool(value))


def _chunks(items: Sequence, size: int) -> Iterable[Sequence]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


def _error(path: Path, exc: Exception) -> HistoryError:
    if isinstance(exc, UnicodeDecodeError):
        return HistoryError(f"{path}: a damaged history database (a text in it is not readable): restore it from a copy")
    text = str(exc)
    if "locked" in text or "busy" in text:
        return HistoryError(
            f"{path}: the history database is locked by another process for over {BUSY_TIMEOUT_S:g} s: "
            "is another rig check or batch writing to it?"
        )
    if "full" in text:
        return HistoryError(f"{path}: no space left on the device: nothing was added (the history is as it was)")
    return HistoryError(f"{path}: the history database cannot be used: {text}")


def open_history(path: str | Path = DEFAULT_PATH, *, create: bool = True) -> History:
    """Open (creating it if ``create`` and it is missing) and migrate the history at
    ``path``; `HistoryError` for one that is not ours or is newer (module docstring), or
    that is not a regular file (a device such as /dev/null, a FIFO: SQLite would put its
    journal next to it). A new database is built under a temporary name and put in place
    whole, so a failure (a full disk) leaves no file behind."""
    from rig.files import check_input

    path = Path(path)
    check_input(path, "history database", HistoryError)
    if path.exists():
        if not create and path.stat().st_size == 0:
            raise HistoryError(f"{path}: an empty file, not a history database (`rig check` or `rig identify --history` write one)")
        _check_header(path)
    elif not create:
        raise HistoryError(f"{path}: no such history database")
    else:
        _create(Path(os.path.realpath(path)))  # a dangling link: the history goes where it points
    try:
        connection = sqlite3.connect(str(path), timeout=BUSY_TIMEOUT_S, isolation_level=None)
    except sqlite3.Error as exc:
        raise HistoryError(f"{path}: cannot open the history database: {exc}") from None
    connection.text_factory = _text  # a damaged byte in a text is shown, not a UnicodeDecodeError
    try:
        connection.execute("PRAGMA foreign_keys = ON")
        _prepare(connection, path)
    except UnicodeDecodeError:  # SQLite's own message quotes the damaged schema text
        connection.close()
        raise HistoryError(f"{path}: a damaged history database (its schema text is not readable): restore it from a copy") from None
    except sqlite3.DatabaseError as exc:
        connection.close()
        if "not a database" in str(exc) or "malformed" in str(exc):
            raise HistoryError(f"{path}: not a rig history database (not a readable SQLite file: {exc})") from None
        raise _error(path, exc) from None
    except BaseException:
        connection.close()
        raise
    return History(connection, path)


def _text(raw: bytes) -> str:
    return raw.decode("utf-8", errors="replace")


def _create(path: Path) -> None:
    """A new, empty history at ``path``: made under a unique temporary name next to it
    and linked into place (a database another process made meanwhile is kept)."""
    import secrets

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        from rig.files import folder_error

        raise HistoryError(f"--history {path}: cannot create its folder {path.parent}: {folder_error(path.parent, exc)}") from None
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        connection = sqlite3.connect(str(temporary), timeout=BUSY_TIMEOUT_S, isolation_level=None)
        try:
            _prepare(connection, path)
        finally:
            connection.close()
        try:
            os.link(temporary, path)
        except FileExistsError:
            pass  # another process made it first: theirs is opened
        except OSError as exc:
            if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP) or path.exists():
                raise
            os.replace(temporary, path)  # a file system without hard links (FAT)
    except sqlite3.Error as exc:
        raise _error(path, exc) from None
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            raise HistoryError(f"{path}: no space left on the device: the history database was not created") from None
        raise HistoryError(f"{path}: cannot create the history database: {exc.strerror or exc}") from None
    finally:
        for leftover in (temporary, Path(f"{temporary}-journal")):
            try:
                leftover.unlink()
            except FileNotFoundError:
                pass


def _check_header(path: Path) -> None:
    try:
        with open(path, "rb") as stream:
            head = stream.read(len(_SQLITE_HEADER))
    except OSError as exc:
        raise HistoryError(f"{path}: cannot read the history database: {exc.strerror or exc}") from None
    if head and head != _SQLITE_HEADER:
        raise HistoryError(f"{path}: not a rig history database (not an SQLite file): give another database file")


def _prepare(connection: sqlite3.Connection, path: Path) -> None:
    """Create, check or migrate the schema (module docstring), in one transaction."""
    connection.execute("BEGIN IMMEDIATE")
    try:
        application = connection.execute("PRAGMA application_id").fetchone()[0]
        version = connection.execute("PRAGMA user_version").fetchone()[0]
        tables = {r[0] for r in connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if application == 0 and not tables:
            _run_script(connection, SCHEMA_1)
            for step in range(2, SCHEMA_VERSION + 1):
                _run_script(connection, MIGRATIONS[step])
            connection.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            connection.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        elif application != APPLICATION_ID:
            listed = ", ".join(sorted(tables)) or "none"
            raise HistoryError(
                f"{path}: an SQLite database, but not a rig history (application id {application:#x}, "
                f"tables: {listed}): give another database file"
            )
        elif version > SCHEMA_VERSION:
            raise HistoryError(
                f"{path}: written by a newer rig (history schema {version}; this rig knows up to "
                f"{SCHEMA_VERSION}): upgrade rig to read it"
            )
        elif version < 1 or not OUR_TABLES <= tables:
            raise HistoryError(f"{path}: a damaged rig history (schema {version}, tables {sorted(tables)})")
        else:
            for step in range(version + 1, SCHEMA_VERSION + 1):
                _run_script(connection, MIGRATIONS[step])
            if version < SCHEMA_VERSION:
                connection.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        connection.execute("COMMIT")
    except BaseException:
        if connection.in_transaction:
            connection.execute("ROLLBACK")
        raise


def _run_script(connection: sqlite3.Connection, script: str) -> None:
    """Each statement of ``script`` inside the open transaction (executescript would
    commit it first)."""
    for statement in script.split(";"):
        if statement.strip():
            connection.execute(statement)


__all__ = [
    "APPLICATION_ID",
    "Comparison",
    "DEFAULT_PATH",
    "SCHEMA_VERSION",
    "Estimate",
    "History",
    "HistoryError",
    "ModelFit",
    "Session",
    "open_history",
]
