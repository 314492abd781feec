"""The recorder: clamped free vibrations and drive steps from a rig into MCAP logs.

- `record(rig, path, kind=...)`: one recording on an open `Rig` into a new log; returns
  the summary dict (what `rig record --json` prints).
- `rig.record.detect`: the release and decay detectors, pure state machines fed sample
  by sample (testable without a rig).
- `rig.record.session`: the I/O session shared by both kinds (telemetry into the log,
  events, faults, summary).
- `rig.record.free_vibration`, `rig.record.drive_steps`: the two kinds.
- `rig.record.config`: `RecordConfig` (configs/record.yaml).

The log layout is `rig.logio.session`'s (channels /telemetry, /link, /events; metadata
session, device, software, config.*; the config YAML files attached). Events: clamped,
sim_hold, lifted, release_detected, recording_ended, unclamped (drive steps: unclamped,
steps_started, step, recording_ended). Failure modes: see each module; every error is a
`RigError`, and an error before the release leaves no file behind.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

from rig._lazy import lazy

if TYPE_CHECKING:
    from rig.console import Console, StopSignals
    from rig.interface import Rig
    from rig.record.config import RecordConfig

_WHERE = {
    "DriveStepConfig": "config",
    "RecordConfig": "config",
    "DecayDetector": "detect",
    "Lifted": "detect",
    "RecordingEnd": "detect",
    "Release": "detect",
    "ReleaseDetector": "detect",
    "wrap_angle": "detect",
    "plan_drive_steps": "drive_steps",
    "record_drive_steps": "drive_steps",
    "record_free_vibration": "free_vibration",
    "RecordingCancelled": "session",
    "RecordingSession": "session",
    "ReleaseTimeout": "session",
}
"""Where each name of the package lives: imported on first use (PEP 562), so that a
command's options (`rig.record.config`) do not load NumPy and MCAP for a ``--help``."""

__getattr__, __dir__ = lazy(__name__, globals(), _WHERE)


FREE_VIBRATION = "free_vibration"
DRIVE_STEP = "drive_step"


def record(
    rig: Rig,
    path: str | Path,
    *,
    kind: str = FREE_VIBRATION,
    config: RecordConfig | None = None,
    telemetry_rate_hz: int = 1000,
    duration_s: float | None = None,
    sim_hold_angle_rad: float | None = None,
    note: str = "",
    configs: Mapping[str, Any] | None = None,
    config_files: Mapping[str, str | Path | None] | None = None,
    overwrite: bool = False,
    stop: StopSignals | None = None,
    console: Console | None = None,
    tap=None,
) -> dict:
    """Record a ``kind`` session (free_vibration or drive_step) on ``rig`` into ``path``.

    ``configs``/``config_files`` are stored in the log's metadata and attachments
    (default: the record config alone).
    ``stop`` (a `StopSignals`, active or not) ends the recording when requested;
    ``console`` gets the operator's messages and the progress line (default: silent).
    ``tap``: the live view's (`rig.live.LiveServer.tap`; see `rig.logio.McapLog`).
    Returns the summary (path, samples, rate_hz, duration_s, ended, amplitudes, ...).
    """
    from rig.console import Console, StopSignals
    from rig.logio import open_session_log
    from rig.record.config import RecordConfig
    from rig.record.drive_steps import record_drive_steps
    from rig.record.free_vibration import record_free_vibration
    from rig.record.session import RecordingSession

    if kind not in (FREE_VIBRATION, DRIVE_STEP):
        raise ValueError(f"kind must be {FREE_VIBRATION!r} or {DRIVE_STEP!r}, got {kind!r}")
    config = config or RecordConfig()
    stop = stop or StopSignals()
    console = console or Console(show_progress=False, speak=False)
    log, telemetry, link = open_session_log(
        path,
        rig,
        kind=kind,
        note=note,
        configs=configs if configs is not None else {"record": config},
        config_files=config_files,
        overwrite=overwrite,
        flush_interval_s=config.flush_interval_s,
        tap=tap,
    )
    session = RecordingSession(
        rig,
        log,
        telemetry,
        link,
        config,
        telemetry_rate_hz=telemetry_rate_hz,
        first_sample_timeout_s=rig.answer_timeout_s,
        stop=stop,
        console=console,
    )
    if kind == DRIVE_STEP:
        summary = record_drive_steps(session, duration_s)
    else:
        summary = record_free_vibration(session, duration_s, sim_hold_angle_rad)
    summary["path"] = str(path)
    return summary


__all__ = [
    "DRIVE_STEP",
    "DecayDetector",
    "DriveStepConfig",
    "FREE_VIBRATION",
    "Lifted",
    "RecordConfig",
    "RecordingCancelled",
    "RecordingEnd",
    "RecordingSession",
    "Release",
    "ReleaseDetector",
    "ReleaseTimeout",
    "plan_drive_steps",
    "record",
    "record_drive_steps",
    "record_free_vibration",
    "wrap_angle",
]
