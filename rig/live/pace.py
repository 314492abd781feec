"""Pacing a virtual clock to the wall clock, for a live view of the in-process simulated rig.

With ``--sim`` the rig runs on a `rig.sim.inprocess.VirtualClock`: 10 s of rig time take
a fraction of a second, which a live view would show as one burst. With ``--live`` the
commands therefore pace the virtual clock to real time: `pace_to_wall_clock` attaches a
pump that sleeps whenever simulated time runs ahead of the wall clock. The simulation
itself is unchanged (it is in lockstep with its own clock, not with the wall), so a
paced run writes the same ticks as an unpaced one, only slower. A simulation slower than
real time is not made to catch up in a burst: the pacer moves its origin instead.

Failure modes: none; on a real clock `pace_to_wall_clock` does nothing and says so.
"""

from __future__ import annotations

import time

SLACK_S = 0.002
"""Simulated time may run this far ahead of the wall clock before the pacer sleeps."""

BEHIND_RESET_S = 0.1
"""A simulation this far behind real time restarts the pacing from now (no burst)."""


class WallClockPacer:
    """A `VirtualClock` pump: ``pacer(t)`` sleeps until wall time has caught up with ``t``."""

    def __init__(self, slack_s: float = SLACK_S):
        self.slack_s = slack_s
        self._origin: float | None = None  # wall time (monotonic) at simulated time 0

    def __call__(self, t_s: float) -> None:
        now = time.monotonic()
        if self._origin is None:
            self._origin = now - t_s
            return
        ahead = t_s - (now - self._origin)
        if ahead > self.slack_s:
            time.sleep(ahead)
        elif ahead < -BEHIND_RESET_S:
            self._origin = now - t_s


def pace_to_wall_clock(clock) -> bool:
    """Pace ``clock`` to real time if it is virtual; True when it was paced."""
    if not clock.is_virtual:
        return False
    clock.attach(WallClockPacer())
    return True
