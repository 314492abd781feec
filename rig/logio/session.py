"""The standard content of a rig log: telemetry and link channels, metadata, attachments.

Every log a command writes from a live rig (recorder, balance loop) has the same base:

- ``/telemetry`` (`TELEMETRY_FIELDS`, schema ``rig_msgs/msg/Telemetry``): every sample,
  log time from the device clock, publish time = host arrival time;
- ``/link`` (`LINK_FIELDS`): the driver's link counters, about once a second;
- ``/events`` (from `McapLog`);
- metadata ``device`` (handshake), ``software`` (versions), ``session`` (kind, note, port,
  start time), ``config.<name>`` for each configuration given (flattened dataclass);
- the configuration YAML files as attachments (``configs/<name>.yaml``, application/yaml).

`open_session_log` builds such a log; `telemetry_values` turns a `Sample` into the
telemetry channel's values. Failure modes: those of `McapLog` (LogPathError before
anything is written, LogWriteError later); a config file that cannot be read for its
attachment is a `LogPathError` naming it.
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import platform
import socket
from pathlib import Path
from typing import Any, Mapping

import mcap

from rig._version import __version__
from rig.errors import LogPathError
from rig.interface import LinkCounters, Rig, Sample
from rig.logio.schema import Field
from rig.logio.writer import Attachment, Channel, McapLog

TELEMETRY_TOPIC = "/telemetry"
TELEMETRY_SCHEMA = "rig_msgs/msg/Telemetry"
TELEMETRY_FIELDS = (
    Field("device_time_us", "uint64"),
    Field("angle_rad", "float64"),
    Field("cart_position_m", "float64"),
    Field("cart_velocity_m_s", "float64"),
    Field("commanded_velocity_m_s", "float64"),
    Field("status", "uint32"),
    Field("faults", "uint32"),
    Field("frame_sequence", "uint32"),
)
"""angle_rad: encoder frame (0 = hanging, pi = upright). cart_velocity_m_s: NaN when the
drive does not measure it. status/faults: firmware_protocol Status/Fault bits.
frame_sequence: the device's frame sequence number (gaps = frames lost on the link)."""

LINK_TOPIC = "/link"
LINK_SCHEMA = "rig_msgs/msg/LinkCounters"
LINK_FIELDS = tuple(Field(f.name, "uint64") for f in dataclasses.fields(LinkCounters))


def telemetry_values(sample: Sample) -> tuple:
    """The /telemetry values of ``sample``, in `TELEMETRY_FIELDS` order."""
    velocity = sample.cart_velocity_m_s
    return (
        sample.device_time_us,
        sample.angle_rad,
        sample.cart_position_m,
        math.nan if velocity is None else velocity,
        sample.commanded_velocity_m_s,
        int(sample.status),
        int(sample.faults),
        sample.sequence & 0xFFFFFFFF,
    )


def link_values(counters: LinkCounters) -> tuple:
    """The /link values of ``counters``, in `LINK_FIELDS` order."""
    return tuple(int(getattr(counters, f.name)) for f in LINK_FIELDS)


def software_metadata() -> dict[str, str]:
    return {
        "rig": __version__,
        "python": platform.python_version(),
        "mcap": getattr(mcap, "__version__", "") or _dist_version("mcap"),
        "platform": platform.platform(),
        "host": socket.gethostname(),
    }


def _dist_version(name: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


def device_metadata(rig: Rig) -> dict[str, Any]:
    info = dataclasses.asdict(rig.info)
    info["simulated"] = rig.is_simulated
    return info


def config_metadata(config: Any) -> dict[str, Any]:
    """A config dataclass as a (nested) mapping for `McapLog` metadata."""
    return dataclasses.asdict(config) if dataclasses.is_dataclass(config) else dict(config)


def yaml_attachment(name: str, path: str | Path) -> Attachment:
    """The config file at ``path`` as an attachment ``configs/<name>.yaml``."""
    from rig.files import read_input

    path = Path(path)
    try:
        data = read_input(path, "config", LogPathError, max_bytes=1 << 20)
    except OSError as exc:
        raise LogPathError(f"{path}: cannot read the {name} config to attach it: {exc.strerror}") from None
    return Attachment(f"configs/{name}.yaml", data, "application/yaml")


def open_session_log(
    path: str | Path,
    rig: Rig,
    *,
    kind: str,
    note: str = "",
    configs: Mapping[str, Any] | None = None,
    config_files: Mapping[str, str | Path | None] | None = None,
    session: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    flush_interval_s: float | None = None,
    tap=None,
) -> tuple[McapLog, Channel, Channel]:
    """A new log with the standard metadata; returns (log, telemetry channel, link channel).

    ``kind`` names the session ("free_vibration", "drive_step", "balance"); ``configs``
    maps names to config dataclasses (metadata ``config.<name>``); ``config_files`` maps
    names to the YAML files they came from (attached; None entries are skipped);
    ``session`` adds keys to the ``session`` metadata record; ``tap``: see `McapLog`
    (the live view).
    """
    metadata: dict[str, Mapping[str, Any]] = {
        "session": {
            "kind": kind,
            "note": note,
            "port": rig.info.port,
            "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds"),
            **dict(session or {}),
        },
        "device": device_metadata(rig),
        "software": software_metadata(),
    }
    for name, config in (configs or {}).items():
        metadata[f"config.{name}"] = config_metadata(config)
    attachments = [yaml_attachment(name, p) for name, p in (config_files or {}).items() if p is not None]
    options = {} if flush_interval_s is None else {"flush_interval_s": flush_interval_s}
    log = McapLog(path, metadata=metadata, attachments=attachments, overwrite=overwrite, tap=tap, **options)
    telemetry = log.add_channel(TELEMETRY_TOPIC, TELEMETRY_SCHEMA, TELEMETRY_FIELDS)
    link = log.add_channel(LINK_TOPIC, LINK_SCHEMA, LINK_FIELDS)
    return log, telemetry, link
