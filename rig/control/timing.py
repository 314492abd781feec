"""The host timing pre-flight (`rig status --timing`): can this machine hold a loop rate?

`measure_timing` runs a bare fixed-rate loop for a few seconds the way `run_balance`
does (the same `RealClock` sleep-then-spin, the same `RealtimeSession`, a deadline missed
when a tick ends after the next one was due), doing nothing in its ticks, as cyclictest
does: the wake-up lateness and period jitter it sees are this host's floor, before any
Python control work or serial I/O is added. `TimingReport.verdict` says whether the host
loop can hold the rate here, or recommends ``--on-device``.

The figures are kept per host and rate (`save_report`, under ``$RIG_CACHE_DIR/timing``,
else ``$XDG_CACHE_HOME/rig/timing``, else ``~/.cache/rig/timing``) so that `rig balance`
on the host loop can warn at its start when the last pre-flight here said it will miss
deadlines (`warning_for`). ``$RIG_TIMING_DIR``, when set, is used instead (tests).

Failure modes: none raised by the measurement (real-time refusals are notes, as in
`RealtimeSession`); a cache that cannot be written or read is ignored (a note, or no
warning).
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from rig.control.config import RealtimeConfig
from rig.control.loop import DurationHistogram
from rig.control.realtime import RealtimeSession
from rig.interface import RealClock

MISS_FRACTION_OK = 1e-4
"""Above this fraction of missed deadlines (1 in 10,000 ticks) the host loop is not
recommended: a miss is a period with a stale command, and the bare loop's misses only
grow once the control work and the serial I/O are added."""

LATENESS_FRACTION_OK = 0.25
"""The p99.9 wake-up lateness must stay below this fraction of a period."""


@dataclass
class TimingReport:
    """What the bare loop saw (times in us): ticks, deadline misses, wake-up lateness and
    period jitter percentiles, the real-time settings that were refused (notes)."""

    rate_hz: float
    duration_s: float
    ticks: int
    deadline_misses: int
    lateness_us: dict
    jitter_us: dict
    load_average: list
    host: str
    measured_at: float
    notes: list = field(default_factory=list)

    @property
    def miss_fraction(self) -> float:
        return self.deadline_misses / max(1, self.ticks + self.deadline_misses)

    @property
    def holds(self) -> bool:
        """Whether the host loop can hold the rate here (see the module constants)."""
        period_us = 1e6 / self.rate_hz
        return self.miss_fraction <= MISS_FRACTION_OK and self.lateness_us["p999"] <= LATENESS_FRACTION_OK * period_us

    def verdict(self) -> str:
        period_us = 1e6 / self.rate_hz
        if self.holds:
            return (f"this host holds {self.rate_hz:g} Hz for the host loop ({self.deadline_misses} misses in {self.ticks} ticks, "
                    f"p99.9 lateness {self.lateness_us['p999']:.0f} us of a {period_us:.0f} us period)")
        return (f"this host will miss deadlines at {self.rate_hz:g} Hz ({self.deadline_misses} misses in {self.ticks} ticks, "
                f"{self.miss_fraction:.2%}; p99.9 lateness {self.lateness_us['p999']:.0f} us of a {period_us:.0f} us period): "
                "use `rig balance --on-device` on a device with the loop")

    def to_json(self) -> dict:
        out = asdict(self)
        out["miss_fraction"] = self.miss_fraction
        out["holds"] = self.holds
        out["verdict"] = self.verdict()
        return out


def _percentiles_us(h: DurationHistogram) -> dict:
    s = h.summary_us()
    return {"p50": s["p50"], "p99": s["p99"], "p999": h.percentile(99.9) * 1e6, "max": s["max"]}


def measure_timing(rate_hz: float, duration_s: float = 3.0, realtime: RealtimeConfig | None = None, progress=None) -> TimingReport:
    """Run the bare loop at ``rate_hz`` for ``duration_s`` seconds (see the module docstring)."""
    realtime = realtime or RealtimeConfig()
    clock = RealClock(spin_s=realtime.spin_s)
    period = 1.0 / rate_hz
    lateness, jitter = DurationHistogram(), DurationHistogram()
    ticks = misses = 0
    with RealtimeSession(realtime) as session:
        t0 = clock.now()
        next_t = t0 + period
        end = t0 + duration_s
        last_wake = None
        while next_t < end:
            clock.sleep_until(next_t)
            wake = clock.now()
            lateness.add(wake - next_t if wake > next_t else 0.0)
            if last_wake is not None:
                jitter.add(abs(wake - last_wake - period))
            last_wake = wake
            ticks += 1
            next_t += period
            after = clock.now()
            if after > next_t:
                missed = int((after - next_t) / period) + 1
                next_t += missed * period
                misses += missed
            if progress is not None and ticks % int(rate_hz) == 0:
                progress(ticks, misses)
        notes = list(session.notes)
    return TimingReport(
        rate_hz=float(rate_hz), duration_s=float(duration_s), ticks=ticks, deadline_misses=misses,
        lateness_us=_percentiles_us(lateness), jitter_us=_percentiles_us(jitter), load_average=list(os.getloadavg()),
        host=socket.gethostname(), measured_at=time.time(), notes=notes,
    )


def cache_directory() -> Path:
    if os.environ.get("RIG_TIMING_DIR"):
        return Path(os.environ["RIG_TIMING_DIR"])
    if os.environ.get("RIG_CACHE_DIR"):
        return Path(os.environ["RIG_CACHE_DIR"]) / "timing"
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rig" / "timing"


def _path(rate_hz: float, host: str | None = None) -> Path:
    return cache_directory() / f"{host or socket.gethostname()}-{int(round(rate_hz))}hz.json"


def save_report(report: TimingReport) -> str | None:
    """Keep ``report`` for `warning_for`; a note when it could not be written, else None."""
    from rig.files import writing

    path = _path(report.rate_hz, report.host)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with writing(path) as stream:  # a unique temporary name, renamed into place
            stream.write(json.dumps(report.to_json()).encode())
    except (OSError, ValueError) as exc:  # ValueError: rig.files' LogPathError, which names the path
        return f"the figures were not kept for `rig balance` ({getattr(exc, 'strerror', None) or exc})"
    return None


def warning_for(rate_hz: float) -> str | None:
    """The warning `rig balance` prints at the start of a host-loop run when this host's
    last pre-flight at ``rate_hz`` said it misses deadlines; None otherwise (or without one)."""
    from rig.files import read_input

    try:  # a regular file of ours only: a FIFO or a device left there is never opened
        saved = json.loads(read_input(_path(rate_hz), "timing", OSError, max_bytes=1 << 16))
        misses, ticks = int(saved["deadline_misses"]), int(saved["ticks"])
        p999, holds = float(saved["lateness_us"]["p999"]), bool(saved["holds"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if holds or not math.isfinite(p999):
        return None
    when = time.strftime("%Y-%m-%d %H:%M", time.localtime(float(saved.get("measured_at", 0))))
    return (f"this host missed {misses} of {ticks} deadlines at {rate_hz:g} Hz in its timing pre-flight ({when}, "
            f"`rig status --timing --rate {rate_hz:g}`): the host loop will miss deadlines here; `--on-device` runs the loop "
            "on a device that has it")
