"""LQR gains designed in advance over the plausible drive constants: the loop's re-design.

A design takes a quarter of a second (`rig.control.design.design_lqr`, most of it the
delay margins) and python-control holds the GIL while it runs, so nothing is designed
inside the loop's tick or beside it in a thread. Instead, before anything moves,
`GainSchedule.around(design)` designs the discrete LQR (`dlqr` on the same augmented ZOH
model, Q, R and rate; only the drive constant a changes) on a geometric grid of a from
``low`` to ``high`` times the design's, `step` apart (3%: the gains change by under 1%
between neighbours), each one checked stable in the loop as it runs (with the filtered
difference's alpha' estimate, `rig.control.design.estimator_loop_eigenvalues`). At a
hand-over point the loop (`rig.control.machine`) asks `nearest(a)` for the gains of the
grid point nearest its estimate: five floats, loaded between two ticks.

Loading gains into a device-side loop (issue 20) works the same way, and its rules are
written in `LOADING_WHILE_ARMED`.

Failure modes: `ModelError` from the design functions when the LQR has no solution at a
grid point (that point is left out and the schedule says so in ``notes``); an empty
schedule (every point refused) is a `ModelError`.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import scipy.linalg

from rig.control.design import augment_delay, discrete_lqr, estimator_loop_eigenvalues, zoh
from rig.errors import ModelError
from rig.plant import linearise_upright

LOADING_WHILE_ARMED = """\
New gains while a device-side loop is armed (for the loop-on-device work, issue 20):
1. The host designs nothing while the device balances: the gains come from this schedule,
   made before the loop was armed, and the host only picks one.
2. The controller message carries a whole gain set (K's five gains, the set-point and the
   drive constant it was designed for) and a set number; the device keeps two slots, the
   active one and a pending one, and a load while armed goes into the pending slot only.
3. The device swaps at a tick boundary, never inside a tick: the pending set becomes
   active at the start of the next tick after it was acknowledged, and u_prev (the delay
   state) carries over unchanged, so the command is continuous apart from K's change
   times the state.
4. The device refuses (Nack) a set whose gains are not finite or whose design drive
   constant is outside the range it was armed with (the schedule's), and a second load
   before the first swapped; the host then keeps the active gains and logs why.
5. Telemetry reports the active set number, so the host logs which gains ran each tick;
   until it sees the new number the host's logs say the old one was running.
The host loop follows the same rules in spirit: `BalanceMachine.set_gains` is called
between ticks only, and each hand-over is a `redesign` event in the tick log.
"""


@dataclasses.dataclass(frozen=True)
class ScheduledGain:
    """One grid point: the drive constant (1/s), its five gains and its ZOH model."""

    drive_per_s: float
    K_discrete: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    period_s: float

    @property
    def gains(self) -> tuple[float, ...]:
        return tuple(float(v) for v in np.asarray(self.K_discrete).ravel())


@dataclasses.dataclass(frozen=True)
class GainSchedule:
    """Gains over a grid of drive constants (see the module docstring)."""

    points: tuple[ScheduledGain, ...]
    notes: tuple[str, ...] = ()

    @classmethod
    def around(cls, design, *, low: float = 0.5, high: float = 2.0, step: float = 0.03, velocity_filter_hz: float = 40.0):
        """The schedule for ``design``'s plant, Q, R and rate, a from ``low`` to ``high``
        times its own, ``step`` apart (relative), the design's own a included exactly."""
        return _around(design.params, design.rate_hz, design.q, design.r, low, high, step, velocity_filter_hz)

    @property
    def drive_values(self) -> np.ndarray:
        return np.array([p.drive_per_s for p in self.points])

    def nearest(self, drive_per_s: float) -> ScheduledGain:
        """The grid point whose drive constant is nearest ``drive_per_s`` (in ratio)."""
        values = self.drive_values
        i = int(np.argmin(np.abs(np.log(values / drive_per_s)))) if drive_per_s > 0 else 0
        return self.points[i]

    def covers(self, drive_per_s: float) -> bool:
        """Whether ``drive_per_s`` lies within the grid (not beyond its ends)."""
        values = self.drive_values
        return bool(values[0] <= drive_per_s <= values[-1])


def schedule_for(design, config) -> GainSchedule | None:
    """The schedule a balance loop with ``config`` (its ``online`` section) re-designs from,
    None when its re-design is off."""
    online = config.online
    if not (online.redesign and online.drive):
        return None
    return GainSchedule.around(design, low=online.schedule_low, high=online.schedule_high, step=online.schedule_step,
                               velocity_filter_hz=config.velocity_filter_hz)


@functools.lru_cache(maxsize=32)
def _around(params, rate_hz, q, r, low, high, step, velocity_filter_hz) -> GainSchedule:
    a0 = params.drive_per_s
    below = int(math.floor(math.log(1.0 / low) / math.log(1.0 + step)))
    above = int(math.floor(math.log(high) / math.log(1.0 + step)))
    drives = [a0 * (1.0 + step) ** n for n in range(-below, above + 1)]
    period = 1.0 / rate_hz
    Q = scipy.linalg.block_diag(np.diag(q), np.zeros((1, 1)))
    R = np.array([[float(r)]])
    points, notes = [], []
    for a in drives:
        p = dataclasses.replace(params, drive_per_s=float(a))
        try:
            A, B = linearise_upright(p)
            Ad, Bd = zoh(A, B, period)
            Aa, Ba = augment_delay(Ad, Bd)
            K, _eig = discrete_lqr(Aa, Ba, Q, R)
        except ModelError as exc:
            notes.append(f"drive {a:.3g} 1/s left out: {exc}")
            continue
        point = ScheduledGain(float(a), K, Ad, Bd, period)
        if not np.all(np.abs(estimator_loop_eigenvalues(point, velocity_filter_hz)) < 1.0):
            notes.append(f"drive {a:.3g} 1/s left out: the loop with its alpha' filter is unstable there")
            continue
        points.append(point)
    if not points:
        raise ModelError(f"no gain schedule: every drive constant from {drives[0]:.3g} to {drives[-1]:.3g} 1/s was refused")
    return GainSchedule(tuple(points), tuple(notes))
