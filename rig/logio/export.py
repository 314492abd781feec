"""`export_csv`: a recording's telemetry as CSV, for people and tools that want CSV.

The CSV holds what `load_mcap_record` returns (the identifier's view: from the release,
or the first step, to the end of the recording) with the header ``t,theta,u,x[,v]``:
t in s from the first row, theta in rad (the angle from hanging: 0 hanging, pi upright),
u the commanded cart velocity in m/s, x the cart position in m, v the measured cart
velocity in m/s when the drive reports it. `rig.records.load_record` reads it back to the same arrays (to the printed
precision: t to 1 us, the rest to 10 significant digits). ``whole=True`` exports every
sample instead.

A balance log (from `rig balance`: /balance/tick, no /telemetry) is exported tick by
tick instead, one column per tick field in the log's order (tick, planned_wake_s, ...,
theta_rad, alpha_rad (from upright), x_m, u_sent_m_s, ...), every tick (it has no
recorded window), to 15 significant digits.

Failure modes: the reader's `DataError`s for the input; `LogPathError` for an output
that exists (without ``overwrite``) or cannot be created. The CSV is written to a
temporary name and renamed into place, so a failure leaves no partial CSV behind.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO

import numpy as np

from rig.errors import LogPathError
from rig.files import writing
from rig.logio.reader import BALANCE_TOPIC, list_topics, load_mcap_record, read_channel
from rig.logio.session import TELEMETRY_TOPIC


def export_csv(mcap_path: str | Path, csv_path: str | Path, *, overwrite: bool = False, whole: bool = False) -> int:
    """Write the recording at ``mcap_path`` as CSV to ``csv_path``; returns the row count."""
    return write_csv(mcap_path, csv_path, overwrite=overwrite, whole=whole)[0]


def write_csv(
    mcap_path: str | Path, csv_path: str | Path | BinaryIO, *, overwrite: bool = False, whole: bool = False
) -> tuple[int, list[str]]:
    """`export_csv`, returning (row count, the column names written). ``csv_path`` may be
    an open binary stream (standard output) instead of a path."""
    if not hasattr(csv_path, "write"):
        csv_path = Path(csv_path)
    if isinstance(csv_path, Path) and csv_path.exists() and not overwrite:
        raise LogPathError(f"{csv_path}: already exists; refusing to overwrite it")
    topics = list_topics(mcap_path)
    if TELEMETRY_TOPIC not in topics and BALANCE_TOPIC in topics:
        ticks = read_channel(mcap_path, BALANCE_TOPIC).values
        names = list(ticks.dtype.names)
        table = np.column_stack([np.asarray(ticks[name], dtype=np.float64) for name in names]).reshape(len(ticks), len(names))
        _write_table(csv_path, names, table, "%.15g")
        return int(table.shape[0]), names
    record = load_mcap_record(mcap_path, whole=whole)
    columns = [("t", record.t, "%.6f"), ("theta", record.theta, "%.10g"), ("u", record.u, "%.10g"), ("x", record.x, "%.10g")]
    if record.v is not None:
        columns.append(("v", record.v, "%.10g"))
    names = [c[0] for c in columns]
    table = np.column_stack([c[1] for c in columns])
    _write_table(csv_path, names, table, [c[2] for c in columns])
    return int(table.shape[0]), names


def _write_table(csv_path: Path | BinaryIO, names: list[str], table: np.ndarray, fmt) -> None:
    """Write ``table`` under the header ``names``, replacing ``csv_path`` only when the
    whole table is written; every error names ``csv_path``. A stream is written directly."""
    if not isinstance(csv_path, Path):
        csv_path.write((",".join(names) + "\n").encode())
        np.savetxt(csv_path, table, fmt=fmt, delimiter=",")
        csv_path.flush()
        return
    with writing(csv_path) as stream:
        stream.write((",".join(names) + "\n").encode())
        np.savetxt(stream, table, fmt=fmt, delimiter=",")
