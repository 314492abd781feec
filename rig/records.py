"""The one reader of recordings: `load_record(path) -> Record`.

A recording is a time series of the pendulum's encoder angle, optionally with the drive's
commanded velocity and the cart's position and velocity. Every command that reads data
(identify, diagnose, ...) goes through `load_record`, so the checks live in one place.

Formats:

- CSV (any suffix but ``.mcap``, UTF-8 with or without a byte-order mark, as
  spreadsheets write it): first line the column names, then numbers. Column
  ``t`` (seconds) is required, and ``alpha`` (radians, encoder frame, 0 = hanging at
  rest) unless ``require_angle=False`` (drive data). Optional ``u`` (commanded cart
  velocity, m/s), ``x`` (cart position, m), ``v`` (cart velocity, m/s). Other columns
  are ignored.
- MCAP (suffix ``.mcap``): read by ``rig.logio.load_mcap_record``, imported lazily; the
  recorder's issue provides it. When an angle is required, a log whose ``session``
  metadata record has kind ``drive_step`` (`rig record --drive-step`) is refused: it is
  drive data for ``rig identify --drive``, not a free vibration.

Failure modes, each a `DataError` naming the file: unreadable or empty file, missing
columns (the message lists the columns found), values that are not numbers, NaN or
infinite values (first row and column), time not strictly increasing (first place), too
few samples, and (when an angle is required) no motion: the angle never moves more than
a few encoder steps, or an angle span far above a turn (`MAX_SPAN_RAD`: degrees, not
radians), or a drive-step MCAP log.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from rig.errors import DataError
from rig.series import Record

MIN_SAMPLES = 20
"""The fewest samples a recording may have."""

MIN_MOTION_RAD = 1e-3
"""A recording whose angle spans less than this (radians) holds no motion to fit."""

MAX_SPAN_RAD = 4 * math.pi
"""A recording whose angle spans more than this (two turns) is taken to be in degrees."""

DRIVE_STEP_KIND = "drive_step"
"""The MCAP ``session`` kind of `rig record --drive-step` logs (rig.commands.record)."""

OPTIONAL_COLUMNS = ("u", "x", "v")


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
                "(rig.logio is missing); convert to CSV with columns t,alpha"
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
        record = _load_csv(path, require_angle)
    return check_record(record, require_angle=require_angle)


def check_record(record: Record, *, require_angle: bool = True) -> Record:
    """Validate ``record`` (lengths, finiteness, monotonic time, length, motion)."""
    name = record.source
    t = np.asarray(record.t, dtype=np.float64)
    arrays = {"t": t}
    if record.alpha is not None:
        arrays["alpha"] = np.asarray(record.alpha, dtype=np.float64)
    elif require_angle:
        raise DataError(f"{name}: the recording has no angle (alpha)")
    for column in OPTIONAL_COLUMNS:
        value = getattr(record, column)
        if value is not None:
            arrays[column] = np.asarray(value, dtype=np.float64)
    for column, values in arrays.items():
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
    if require_angle:
        alpha = arrays["alpha"]
        span = float(alpha.max() - alpha.min())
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
        alpha=arrays.get("alpha"),
        u=arrays.get("u"),
        x=arrays.get("x"),
        v=arrays.get("v"),
        source=name,
    )


def _load_csv(path: Path, require_angle: bool) -> Record:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DataError(f"{path}: no such recording") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise DataError(f"{path}: empty file, expected a CSV with columns t,alpha") from None
    names = [h.strip() for h in header]
    needed = ["t", "alpha"] if require_angle else ["t"]
    missing = [c for c in needed if c not in names]
    if missing:
        found = ", ".join(names) if any(names) else "none"
        raise DataError(
            f"{path}: missing column(s) {', '.join(missing)} (columns found: {found}); "
            "expected a CSV with header t,alpha[,u,x,v]"
        )
    wanted = [c for c in ["t", "alpha", *OPTIONAL_COLUMNS] if c in names]
    index = {c: names.index(c) for c in wanted}
    columns: dict[str, list[float]] = {c: [] for c in wanted}
    for line_number, row in enumerate(reader, start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        for c in wanted:
            i = index[c]
            try:
                columns[c].append(float(row[i]))
            except IndexError:
                raise DataError(f"{path}: line {line_number} has {len(row)} fields, column {c} is missing") from None
            except ValueError:
                raise DataError(f"{path}: line {line_number}: column {c} is not a number: {row[i]!r}") from None
    get = lambda c: np.asarray(columns[c], dtype=np.float64) if c in columns else None  # noqa: E731
    return Record(t=get("t"), alpha=get("alpha"), u=get("u"), x=get("x"), v=get("v"), source=str(path))
