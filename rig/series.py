"""`Record`: one recording as arrays, the type every stage of rig hands a recording on as.

The pendulum's angle is ``theta``, from hanging (0 hanging at rest, pi upright), as in
rig/plant.py and the wire protocol; ``alpha`` is the angle from upright (theta - pi) and
belongs to the balance loop, so a Record has no ``alpha`` (asking for it says so).

Readers (`rig.records.load_record` for CSV and MCAP, `rig.logio.load_mcap_record`), the
simulator's synthetic recordings (`rig.synthetic`) and the identifier, diagnosis and
check all speak it; it depends on nothing but NumPy, so none of them depends on another
to have it. Failure modes: none; the readers check the data before building one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Record:
    """One recording: t in s, theta in rad (0 = hanging), optional u (m/s), x (m), v (m/s).

    ``theta`` is None only for drive data loaded with ``require_angle=False``.
    ``source`` is the path the record was read from (or a label for synthetic data).
    """

    t: np.ndarray
    theta: np.ndarray | None
    u: np.ndarray | None = None
    x: np.ndarray | None = None
    v: np.ndarray | None = None
    source: str = "<memory>"

    def __getattr__(self, name: str):
        if name == "alpha":  # what the angle from hanging was called in earlier releases: say where it went
            raise AttributeError(
                "Record has no alpha: its angle from hanging is Record.theta (alpha, the angle from upright, is theta - pi)"
            )
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample, s."""
        return float(self.t[-1] - self.t[0])

    @property
    def sample_rate_hz(self) -> float:
        """The median sample rate, Hz."""
        return float(1.0 / np.median(np.diff(self.t)))

    def between(self, start_s: float, end_s: float) -> "Record":
        """The samples with start_s <= t <= end_s, as a new Record."""
        keep = (self.t >= start_s) & (self.t <= end_s)
        pick = lambda a: None if a is None else a[keep]  # noqa: E731
        return Record(self.t[keep], pick(self.theta), pick(self.u), pick(self.x), pick(self.v), self.source)
