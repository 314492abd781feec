"""MCAP logs for the rig: writing (recorder, balance loop), reading, recovery, CSV export.

- `McapLog` (rig.logio.writer): typed ros2msg/CDR channels from a field list, per-channel
  sequence numbers, an /events channel, flushed at least every 0.5 s of log time,
  finished into a valid indexed file with CRCs by `close`.
- `open_session_log` (rig.logio.session): a McapLog with the standard /telemetry and
  /link channels, metadata and config attachments; `telemetry_values(sample)`.
- `TimeAnchor` (rig.logio.timebase): device microseconds to Unix-epoch nanoseconds.
- `load_mcap_record`, `read_channel`, `read_events`, `read_metadata` (rig.logio.reader).
- `recover` (rig.logio.recover): rebuild a complete file from one cut short.
- `export_csv` (rig.logio.export).

See each module for its failure modes; all are `RigError`s naming the file.
"""

from rig.errors import LogPathError, LogWriteError
from rig.logio.export import export_csv
from rig.logio.reader import (
    ChannelData,
    Event,
    load_mcap_record,
    read_attachments,
    read_channel,
    read_events,
    read_logs,
    read_metadata,
)
from rig.logio.recover import RecoveryReport, recover
from rig.logio.schema import Field, Layout
from rig.logio.session import (
    LINK_FIELDS,
    TELEMETRY_FIELDS,
    TELEMETRY_TOPIC,
    link_values,
    open_session_log,
    telemetry_values,
)
from rig.logio.timebase import TimeAnchor
from rig.logio.writer import EVENTS_TOPIC, Attachment, Channel, McapLog

__all__ = [
    "Attachment",
    "Channel",
    "ChannelData",
    "EVENTS_TOPIC",
    "Event",
    "Field",
    "LINK_FIELDS",
    "Layout",
    "LogPathError",
    "LogWriteError",
    "McapLog",
    "RecoveryReport",
    "TELEMETRY_FIELDS",
    "TELEMETRY_TOPIC",
    "TimeAnchor",
    "export_csv",
    "link_values",
    "load_mcap_record",
    "open_session_log",
    "read_attachments",
    "read_channel",
    "read_events",
    "read_logs",
    "read_metadata",
    "recover",
    "telemetry_values",
]
