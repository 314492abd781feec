"""The one reader of recordings: `load_record(path) -> Record`.

A recording is a time series of the pendulum's encoder angle, optionally with the drive's
commanded velocity and the cart's position and velocity. Every command that reads data
(identify, diagnose, ...) goes through `load_record`, so the checks live in one place.

Formats:

- CSV (any suffix but ``.mcap``, UTF-8 with or without a byte-order mark, as
  spreadsheets write it): first line the column names, then numbers. Column
  ``t`` (seconds) is required, and ``theta`` (radians, the angle from hanging: 0 hanging
  at rest, pi upright, as rig/plant.py and the protocol name it) unless
  ``require_angle=False`` (drive data). Optional ``u`` (commanded cart velocity, m/s),
  ``x`` (cart position, m), ``v`` (cart velocity, m/s). Other columns are ignored.
  ``alpha`` is read as theta (the angle from hanging) in a file without a ``theta``
  column: the name earlier releases of rig wrote (`rig export`, ``t,alpha`` CSVs) and
  the shared real recordings use (`LEGACY_ANGLE_COLUMN`).
- MCAP (suffix ``.mcap``): read by ``rig.logio.load_mcap_record``, imported lazily; the
  recorder's issue provides it. When an angle is required, a log whose ``session``
  metadata record has kind ``drive_step`` (`rig record --drive-step`) is refused: it is
  drive data for ``rig identify --drive``, not a free vibration.

Failure modes, each a `DataError` naming the file: unreadable or empty file, a file that
is not a regular one (a FIFO, a device such as /dev/zero, a socket: refused before it is
read, `rig.files`), a CSV line over `MAX_LINE_CHARS` or a field over the csv module's
field limit (a binary or sparse file, a quote left open), missing
columns (the message lists the columns found), values that are not numbers, NaN or
infinite values (first row and column), time not strictly increasing (first place), too
few samples, time that is not seconds ("time looks like milliseconds": a median step
outside 1 us to 50 ms), sampling so irregular that over a tenth of the intervals are off
the median by more than half (`MAX_IRREGULAR_FRACTION`),
more than `MAX_GAPS` gaps, and (when an angle is required) no motion: the angle never
moves more than a few encoder steps, or an angle span far above a turn (`MAX_SPAN_RAD`:
degrees, not radians), or a drive-step MCAP log.

`not_a_free_vibration(path)` tells, from what a file says of itself (an MCAP log's
``session`` kind, a balance log's metadata, a CSV's header) and without loading it, why
it is not a free vibration: what a batch over a folder skips (`rig.batch.skip_by_kind`).

Gaps (`find_gaps`: samples missing for more than `GAP_FACTOR` median intervals and
`MIN_GAP_S`) are not refused: the fit core (`rig.identify.fit.split_segments`) fits the
motion on each side as its own segment with shared friction, and `describe_gaps` says so.
A few dropped telemetry frames are shorter than a gap and are integrated through.
"""

from __future__ import annotations

import csv
import io
import math
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.errors import DataError
from rig.files import open_input
from rig.numbers import parse_number, why_not_a_number
from rig.series import Record

MIN_SAMPLES = 20
"""The fewest samples a recording may have."""

MIN_MOTION_RAD = 1e-3
"""A recording whose angle spans less than this (radians) holds no motion to fit."""

MAX_SPAN_RAD = 4 * math.pi
"""A recording whose angle spans more than this (two turns) is taken to be in degrees."""

DRIVE_STEP_KIND = "drive_step"
"""The MCAP ``session`` kind of `rig record --drive-step` logs (rig.commands.record)."""

ANGLE_COLUMN = "theta"
"""The CSV column of the pendulum's angle from hanging, rad."""

LEGACY_ANGLE_COLUMN = "alpha"
"""Read as the angle from hanging when a CSV has no `ANGLE_COLUMN`: what earlier releases
wrote for it (the angle from upright is never stored in a recording)."""

OPTIONAL_COLUMNS = ("u", "x", "v")

MIN_RATE_HZ = 20.0
"""The slowest sampling that can follow a pendulum's swing (periods of 0.5 s and up)."""

MAX_RATE_HZ = 1e6
"""The fastest sampling taken to be in seconds (faster: the time is in another unit)."""

GAP_FACTOR = 5.0
MIN_GAP_S = 0.005
"""An interval longer than GAP_FACTOR median intervals and MIN_GAP_S is a gap in the
recording: samples are missing. Shorter ones (a few dropped telemetry frames) are
integrated through; the integrator's step stays at most MIN_GAP_S there."""

MAX_GAPS = 20
"""More gaps than this: the recording is not one continuous record (refused)."""

MAX_IRREGULAR_FRACTION = 0.1
"""Refused when more than this fraction of the intervals (gaps aside) differ from the
median by more than half of it: time stamps that jitter so are not a sampled signal."""


@dataclass(frozen=True)
class Gap:
    """Samples missing: ``length_s`` seconds without a sample after ``start_s`` (the time of
    the sample before the gap, sample ``index``)."""

    index: int
    start_s: float
    length_s: float

    def text(self) -> str:
        return f"a gap of {self.length_s:.3f} s at t = {self.start_s:.3f} s"


def find_gaps(t: np.ndarray) -> list[Gap]:
    """The gaps in the strictly increasing times ``t`` (see `GAP_FACTOR`)."""
    if t.shape[0] < 3:
        return []
    dt = np.diff(t)
    limit = max(GAP_FACTOR * float(np.median(dt)), MIN_GAP_S)
    return [Gap(int(i), float(t[i]), float(dt[i])) for i in np.flatnonzero(dt > limit)]


def describe_gaps(t: np.ndarray) -> str | None:
    """One line on the gaps in ``t`` and how the fits handle them, or None without gaps."""
    gaps = find_gaps(t)
    if not gaps:
        return None
    first = "; ".join(g.text() for g in gaps[:3]) + (f" and {len(gaps) - 3} more" if len(gaps) > 3 else "")
    pieces = "each side" if len(gaps) == 1 else "each piece"
    return (
        f"samples are missing ({first}): the free vibration on {pieces} is fitted as its own segment "
        "with its own initial state and the friction shared, as multiple shooting does"
    )


def _check_sampling(name: str, t: np.ndarray) -> None:
    """DataError for time that is not seconds, sampling too irregular, too many gaps."""
    dt = np.diff(t)
    step = float(np.median(dt))
    rate = 1.0 / step
    if rate < MIN_RATE_HZ:
        for unit, factor in (("milliseconds", 1e-3), ("microseconds", 1e-6)):
            # In that unit: a plausible rate, and at least half a second of swinging.
            if MIN_RATE_HZ <= rate / factor <= MAX_RATE_HZ and (t[-1] - t[0]) * factor >= 0.5:
                raise DataError(
                    f"{name}: time looks like {unit}: the median time step is {step:.4g} "
                    f"({rate / factor:.4g} Hz if that is {unit}, {rate:.3g} Hz if seconds) and the record "
                    f"lasts {t[-1] - t[0]:.4g}: give t in seconds (t * {factor:g})"
                )
        raise DataError(
            f"{name}: sampled at {rate:.3g} Hz (median time step {step:.4g} s): too slow to follow a "
            f"swing, at least {MIN_RATE_HZ:g} Hz is needed"
        )
    if rate > MAX_RATE_HZ:
        raise DataError(
            f"{name}: the median time step is {step:.3g}: {rate:.3g} Hz if seconds, which no encoder "
            "logs: is t in minutes or hours? give t in seconds"
        )
    gaps = find_gaps(t)
    if len(gaps) > MAX_GAPS:
        raise DataError(
            f"{name}: {len(gaps)} gaps in the time column (the first: {gaps[0].text()}): not one continuous "
            "recording; cut out a continuous stretch"
        )
    regular = np.ones(dt.shape[0], dtype=bool)
    regular[[g.index for g in gaps]] = False
    off = (np.abs(dt - step) > 0.5 * step) & regular
    if off.sum() > MAX_IRREGULAR_FRACTION * regular.sum():
        i = int(np.argmax(off))
        raise DataError(
            f"{name}: irregular sampling: {100 * off.sum() / regular.sum():.0f}% of the time steps differ "
            f"from the median {step:.4g} s by more than half (e.g. {dt[i]:.4g} s at t = {t[i]:.6g} s): "
            "resample to a fixed rate first"
        )


def load_record(path: str | Path, *, require_angle: bool = True) -> Record:
    """Read and check the recording at ``path`` (CSV, or MCAP by suffix ``.mcap``).

    With ``require_angle=False`` the angle column may be missing (drive data ``t,u,x``).
    Raises DataError with the file name and the likely cause for every unusable input.
    """
    path = Path(path)
    if path.suffix.lower() == ".mcap":
        try:
            from rig.logio import load_mcap_record, read_metadata
        except ImportError:
            raise DataError(
                f"{path}: cannot read MCAP recordings: MCAP support not installed yet "
                "(rig.logio is missing); convert to CSV with columns t,theta"
            ) from None
        if require_angle:
            kind = read_metadata(path).get("session", {}).get("kind")
            if kind == DRIVE_STEP_KIND:
                raise DataError(
                    f"{path}: a drive-step log (session kind {kind}), not a free-vibration recording: "
                    f"fit the drive constant with `rig identify --drive {path}`"
                )
        record = load_mcap_record(path)
    else:
        return _load_csv(path, require_angle)
    return check_record(record, require_angle=require_angle)


FREE_VIBRATION_KIND = "free_vibration"
"""The MCAP ``session`` kind of `rig record` (and `rig check`) free vibrations."""

HEADER_PROBE_CHARS = 1 << 16
"""How much of a CSV `not_a_free_vibration` reads to find its header line."""


def not_a_free_vibration(path: str | Path) -> str | None:
    """Why the recording at ``path`` is, by its kind, not a free vibration to identify
    (a drive-step or balance log, drive data or a balance log's ticks as CSV), or None.

    The kind is read from what the file says of itself (an MCAP log's ``session``
    metadata, a balance log's ``balance``/``tick_log`` records; a CSV's header), without
    loading it. None also when the kind cannot be told (a damaged or cut-off log, an
    unreadable file, a CSV without the columns of any kind): `load_record` then says
    what is wrong with it, as an error.
    """
    path = Path(path)
    try:
        if path.suffix.lower() == ".mcap":
            return _mcap_kind(path)
        return _csv_kind(path)
    except (OSError, DataError, UnicodeDecodeError, ImportError):
        return None


def _mcap_kind(path: Path) -> str | None:
    from rig.logio.reader import read_metadata

    metadata = read_metadata(path)
    kind = metadata.get("session", {}).get("kind")
    if kind == DRIVE_STEP_KIND:
        return "a drive-step recording (`rig record --drive-step`): its drive constant is fitted with --drive FILE"
    if kind is None and ("balance" in metadata or "tick_log" in metadata):
        return "a balance log (`rig balance`), not a free vibration"
    if kind is not None and kind != FREE_VIBRATION_KIND:
        return f"a recording of kind {kind!r}, not a free vibration"
    return None


def _csv_kind(path: Path) -> str | None:
    with open_input(path, "recording") as raw:
        head = raw.read(HEADER_PROBE_CHARS)
    line = head.decode("utf-8-sig", errors="replace").splitlines()[0] if head.strip() else ""
    names = {name.strip() for name in next(csv.reader([line]), [])}
    if ANGLE_COLUMN in names or LEGACY_ANGLE_COLUMN in names:
        return None
    if {"tick", "theta_rad"} <= names or {"tick", "alpha_rad"} <= names:
        return "a balance log's ticks as CSV (`rig export` of a balance log), not a free vibration"
    if {"t", "u", "x"} <= names:
        return "drive data (columns t,u,x without an angle): its drive constant is fitted with --drive FILE"
    return None


def check_record(record: Record, *, require_angle: bool = True, angle_column: str = ANGLE_COLUMN) -> Record:
    """Validate ``record`` (lengths, finiteness, monotonic time, length, motion); messages
    name the angle ``angle_column`` (a CSV's own name for it)."""
    name = record.source
    t = np.asarray(record.t, dtype=np.float64)
    arrays = {"t": t}
    if record.theta is not None:
        arrays["theta"] = np.asarray(record.theta, dtype=np.float64)
    elif require_angle:
        raise DataError(f"{name}: the recording has no angle (theta)")
    for column in OPTIONAL_COLUMNS:
        value = getattr(record, column)
        if value is not None:
            arrays[column] = np.asarray(value, dtype=np.float64)
    for column, values in arrays.items():
        column = angle_column if column == ANGLE_COLUMN else column
        if values.ndim != 1 or values.shape[0] != t.shape[0]:
            raise DataError(f"{name}: column {column} has {values.shape} values, t has {t.shape[0]}")
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.argmax(bad))
            more = f" and at {int(bad.sum()) - 1} more samples" if bad.sum() > 1 else ""
            raise DataError(
                f"{name}: column {column} is NaN or infinite at sample {i} (t = {float(t[i]):.6g} s)"
                f"{more}: drop or fill the gaps before identifying"
            )
    if t.shape[0] < MIN_SAMPLES:
        raise DataError(f"{name}: only {t.shape[0]} samples, at least {MIN_SAMPLES} are needed: too short to fit")
    dt = np.diff(t)
    if not (dt > 0).all():
        i = int(np.argmax(~(dt > 0)))
        raise DataError(
            f"{name}: time is not strictly increasing at sample {i + 1} "
            f"(t = {float(t[i]):.9g} s then {float(t[i + 1]):.9g} s): merged or reordered log?"
        )
    _check_sampling(name, t)
    if require_angle:
        theta = arrays["theta"]
        span = float(theta.max() - theta.min())
        if span < MIN_MOTION_RAD:
            raise DataError(
                f"{name}: no motion: the angle spans only {span:.3g} rad over {t[-1] - t[0]:.3g} s "
                "(was the bar released? is the encoder connected?)"
            )
        if span > MAX_SPAN_RAD:
            raise DataError(
                f"{name}: the angle spans {span:.4g} rad, more than {MAX_SPAN_RAD / (2 * math.pi):.0f} turns: "
                "angles must be radians (degrees?)"
            )
    return Record(
        t=t,
        theta=arrays.get("theta"),
        u=arrays.get("u"),
        x=arrays.get("x"),
        v=arrays.get("v"),
        source=name,
    )


MAX_LINE_CHARS = 1 << 20
"""The longest CSV line read (a recording's lines are tens of characters)."""


def _lines(stream, path: Path):
    """The lines of ``stream``, each read within `MAX_LINE_CHARS` (a file without line
    breaks, such as a sparse or binary one, is refused before it fills the memory)."""
    number = 0
    while True:
        line = stream.readline(MAX_LINE_CHARS + 1)
        if not line:
            return
        number += 1
        if len(line) > MAX_LINE_CHARS:
            raise DataError(
                f"{path}: line {number} is longer than {MAX_LINE_CHARS:,} characters: not a CSV recording (a binary file?)"
            )
        yield line


def _csv_problem(path: Path, line: int, exc: csv.Error) -> DataError:
    text = str(exc)
    if "field larger than field limit" in text:
        why = f"a field of more than {csv.field_size_limit():,} characters (a quote left open?)"
    elif "NUL" in text:
        why = "a NUL byte (a binary file?)"
    else:
        why = "not a line of CSV (a quote in the wrong place?)"
    return DataError(f"{path}: line {line}: {why}: expected a CSV recording with columns t,theta")


def _load_csv(path: Path, require_angle: bool) -> Record:
    """The CSV at ``path``, read and checked (`check_record`, naming the file's columns)."""
    try:
        raw = open_input(path, "recording")
    except FileNotFoundError:
        raise DataError(f"{path}: no such recording") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read: {exc.strerror or exc}") from None
    with io.TextIOWrapper(raw, encoding="utf-8-sig", newline="") as stream:
        reader = csv.reader(_lines(stream, path))
        try:
            record, angle = _read_rows(path, reader, require_angle)
        except UnicodeDecodeError as exc:
            raise DataError(f"{path}: cannot read: {exc}") from None
        except csv.Error as exc:
            raise _csv_problem(path, reader.line_num, exc) from None
    return check_record(record, require_angle=require_angle, angle_column=angle)


def _number(cell: str) -> float:
    """A CSV cell as a number by the one rule (`rig.numbers.parse_number`: no ``1_0``, no
    other digits than ASCII's); Python's ``float`` where the two agree, an ASCII cell
    without an underscore (the fast path: checked cell by cell, the file is a stream)."""
    return float(cell) if cell.isascii() and "_" not in cell else parse_number(cell)


def _read_rows(path: Path, reader, require_angle: bool) -> tuple[Record, str]:
    """(the rows as a Record, the name of the file's angle column)."""
    try:
        header = next(reader)
    except StopIteration:
        raise DataError(f"{path}: empty file, expected a CSV with columns t,theta") from None
    names = [h.strip() for h in header]
    angle = ANGLE_COLUMN if ANGLE_COLUMN in names or LEGACY_ANGLE_COLUMN not in names else LEGACY_ANGLE_COLUMN
    needed = ["t", angle] if require_angle else ["t"]
    missing = [c for c in needed if c not in names]
    if missing:
        found = ", ".join(names) if any(names) else "none"
        if len(found) > 200:
            found = found[:197] + "..."
        raise DataError(
            f"{path}: missing column(s) {', '.join(missing)} (columns found: {found}); "
            "expected a CSV with header t,theta[,u,x,v] (theta: the angle from hanging, rad)"
        )
    wanted = [c for c in ["t", angle, *OPTIONAL_COLUMNS] if c in names]
    index = {c: names.index(c) for c in wanted}
    columns: dict[str, array] = {c: array("d") for c in wanted}
    first = 2  # the CSV record number of the chunk's first row (the header is 1)
    while True:
        rows, stopped = _chunk(reader)
        if not _append_plain(rows, index, columns):
            _append_checked(path, rows, first, index, columns)
        if stopped is not None:  # after the rows before it, as a row-by-row reader would
            raise stopped
        if len(rows) < _CHUNK_ROWS:
            break
        first += len(rows)
    get = lambda c: np.frombuffer(columns[c], dtype=np.float64) if c in columns else None  # noqa: E731
    return Record(t=get("t"), theta=get(angle), u=get("u"), x=get("x"), v=get("v"), source=str(path)), angle


_CHUNK_ROWS = 4096
"""Rows parsed at a time: the plain fast path of a whole chunk, memory a chunk's."""


def _chunk(reader) -> tuple[list, BaseException | None]:
    """The next `_CHUNK_ROWS` rows of ``reader``, and the error that stopped it early
    (a bad line, a decoding error), to be raised once the rows before it are taken."""
    rows: list = []
    try:
        for _ in range(_CHUNK_ROWS):
            rows.append(next(reader))
    except StopIteration:
        pass
    except Exception as exc:  # noqa: BLE001 - raised by the caller after these rows
        return rows, exc
    return rows, None


def _append_plain(rows: list, index: dict[str, int], columns: dict[str, array]) -> bool:
    """Append ``rows`` when every one is plain (every wanted cell ASCII, no underscore, a
    number to ``float``, no blank row): `_number`'s fast path for the whole chunk at
    once, the same floats. False, appending nothing, otherwise."""
    parsed = {}
    try:
        for c, i in index.items():
            cells = [row[i] for row in rows]
            text = "".join(cells)
            if not text.isascii() or "_" in text:
                return False
            parsed[c] = array("d", map(float, cells))
    except (IndexError, ValueError):  # a short or blank row, a cell that is not a number
        return False
    for c, values in parsed.items():
        columns[c].extend(values)
    return True


def _append_checked(path: Path, rows: list, first: int, index: dict[str, int], columns: dict[str, array]) -> None:
    """Append ``rows`` one by one, blank rows skipped, each cell by `_number`; the first
    problem is a `DataError` naming its line (``first``: the first row's)."""
    for line_number, row in enumerate(rows, start=first):
        if not row or all(not cell.strip() for cell in row):
            continue
        for c, i in index.items():
            try:
                columns[c].append(_number(row[i]))
            except IndexError:
                raise DataError(f"{path}: line {line_number} has {len(row)} fields, column {c} is missing") from None
            except ValueError:
                shown = row[i] if len(row[i]) <= 40 else row[i][:37] + "..."
                raise DataError(
                    f"{path}: line {line_number}: column {c} is not a number: {shown!r} ({why_not_a_number(row[i])})"
                ) from None
