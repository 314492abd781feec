"""History sessions from a check or an identification, and who made a recording.

`recording_identity(path)` reads the rig's name, the firmware id and the start time from
an MCAP recording's metadata (``config.rig``'s ``rig_id``, ``device``'s ``firmware_id``,
``session``'s ``started_utc``); a CSV carries none of them. `rig_name` picks the name a
session is filed under: the one given (``--rig``), else the recording's, else the
baseline's, else it refuses (`UsageError`: "give --rig NAME").

`same_rig` refuses a check of one rig against another's baseline unless --rig asks for it
(a check compares a rig with its own past), `firmware_note` notes
a firmware that changed since the baseline. `check_session` and `identification_session` turn a `rig.check.compare.Check` and a
`rig identify --json` object into `rig.history.Session` records, every parameter under
the fit core's term names.

Failure modes: `UsageError` when no name is to be had or the baseline is another rig's; a
damaged MCAP file is the reader's `DataError`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

from rig.check.compare import Baseline, Check
from rig.errors import UsageError
from rig.history.store import Comparison, Estimate, ModelFit, Session
from rig.identify.models import MODELS
from rig.parameters import model_entry


def recording_identity(path: str | Path) -> dict[str, str | None]:
    """{"rig_id", "firmware_id", "recorded_utc"} of the recording at ``path`` (None where
    it does not say: always for a CSV)."""
    found: dict[str, str | None] = {"rig_id": None, "firmware_id": None, "recorded_utc": None}
    if Path(path).suffix.lower() != ".mcap":
        return found
    from rig.logio import read_metadata

    metadata = read_metadata(path)
    found["rig_id"] = metadata.get("config.rig", {}).get("rig_id") or None
    found["firmware_id"] = metadata.get("device", {}).get("firmware_id") or None
    found["recorded_utc"] = metadata.get("session", {}).get("started_utc") or None
    return found


def rig_name(given: str | None, recording: str | None, baseline: str | None, source: str) -> str:
    """The rig a session is filed under (see the module docstring)."""
    for name in (given, recording, baseline):
        if name is not None and str(name).strip():
            return str(name).strip()
    raise UsageError(
        f"{source}: the recording does not say which rig made it (a CSV, or a log from before rig_id): "
        "give --rig NAME"
    )


def same_rig(name: str, baseline: Baseline, recording: str, how: str, *, given: bool) -> str | None:
    """Whether the baseline is of the rig ``name`` the recording is of (``how`` says how
    that is known; ``given``: named by --rig). A check compares a rig with its own past:
    another rig's baseline, unasked, is a mix-up of files and a `UsageError`; asked for with
    --rig (a fleet checked against one reference rig), it is checked with a note saying so
    (returned; None when the rigs are the same or unknown)."""
    if baseline.rig_id is None or baseline.rig_id == name:
        return None
    if given:
        return (
            f"rig {name} checked against the baseline of rig {baseline.rig_id} (--rig): the verdict compares the two rigs, "
            f"not {name} with its own past"
        )
    raise UsageError(
        f"{recording}: the recording is of rig {name!r} ({how}), the baseline {baseline.path} of rig {baseline.rig_id!r}: "
        f"a check compares a rig with its own baseline; identify {name}'s own (`rig identify RECORDING --out FILE`), "
        f"or give --rig {name} to check it against {baseline.rig_id}'s all the same"
    )


def firmware_note(firmware_id: str | None, baseline: Baseline) -> str | None:
    """A note when the device's firmware is not the baseline's (None: the same, or unknown)."""
    if firmware_id is None or baseline.firmware_id is None or firmware_id == baseline.firmware_id:
        return None
    return (
        f"the firmware changed since the baseline ({baseline.firmware_id} -> {firmware_id}): a change of the device's "
        "sampling or filtering can move the estimates too"
    )


def check_session(
    check: Check, *, rig_id: str, firmware_id: str | None = None, recorded_utc: str | None = None
) -> Session:
    """The history session of ``check``: the checked model's new fit, the verdict and
    its sentence, the baseline and each parameter's comparison."""
    models = {}
    if check.fit is not None:
        parameters = {
            term: Estimate(check.fit.values[term], check.fit.stderr[term], check.fit.reliable[term])
            for term in check.baseline.terms
        }
        models[check.baseline.model] = ModelFit(check.fit.sigma, parameters, check.fit.ljung_box_p)
    comparisons = {
        d.term: Comparison(d.baseline, d.baseline_stderr, d.now, d.now_stderr, d.z) for d in check.differences
    }
    amplitude = None if check.amplitude is None else (check.amplitude.low, check.amplitude.high)
    return Session(
        rig_id=rig_id,
        source=check.source,
        kind="check",
        models=models,
        firmware_id=firmware_id,
        recorded_utc=recorded_utc,
        window_s=check.window_s,
        verdict=check.verdict,
        summary=check.text,
        baseline=check.baseline.path,
        amplitude_rad=amplitude,
        comparisons=comparisons,
    )


def identification_session(
    result: Mapping, *, rig_id: str, firmware_id: str | None = None, recorded_utc: str | None = None,
    amplitude_rad: tuple[float, float] | None = None,
) -> Session:
    """The history session of one `rig identify --json` object (one recording)."""
    models = {}
    for name, entry in result["models"].items():
        values, stderr, reliable = model_entry(name, entry)  # by name, or the c1/c2/k of earlier files
        parameters = {
            term: Estimate(value, stderr.get(term), reliable.get(term))
            for term, value in values.items()
            if term in MODELS[name] or term in stderr
        }
        models[name] = ModelFit(entry["sigma"], parameters, entry.get("ljung_box_p"))
    window = result.get("window")
    return Session(
        rig_id=rig_id,
        source=str(result["source"]),
        kind="identify",
        models=models,
        firmware_id=firmware_id,
        recorded_utc=recorded_utc,
        window_s=None if window is None else (float(window[0]), float(window[1])),
        amplitude_rad=amplitude_rad,
    )


__all__ = ["check_session", "firmware_note", "identification_session", "recording_identity", "rig_name", "same_rig"]
