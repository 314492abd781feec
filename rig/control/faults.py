"""Scheduled faults for the simulated rig: ``--fault push@1.5 --fault link_down@4``.

`parse_fault("push@1.5")` gives a `ScheduledFault`; `FaultSchedule` hands the balance
loop the faults that are due, in time order, counted in seconds from the moment the
controller engages (the first catch), so "push@2" means two seconds into the balance
whatever the catch took; "push@start+2" counts from the start of the run instead (for a
fault during a swing-up). Sizes come from the balance config: ``push_rad_s`` (the pendulum's
velocity jumps by it), ``link_down_s`` and ``encoder_stuck_s`` (0: for the rest of the
run), ``estop_button_s`` and ``encoder_error_s`` (how long the simulated e-stop button is
held, or the encoder signals an error: either latches a fault in the device, which
quick-stops the cart, and the run stops with ``device_fault``; 0: until the simulator is
powered off, so that ClearFaults is refused until then).

Failure modes: `UsageError` naming the bad ``--fault`` argument (unknown name, missing
or negative time, no '@'), and listing the known names; `UsageError` from
`check_within` naming a fault timed at or after the run's duration (never injected); `UsageError` from the loop when
faults are asked of a rig that is not the simulated one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_protocol.messages import SimFaultKind
from rig.errors import UsageError
from rig.interface import SimulatorControls
from rig.numbers import NotANumber, parse_number

FAULT_KINDS = {
    "push": SimFaultKind.PUSH,
    "link_down": SimFaultKind.LINK_DOWN,
    "encoder_stuck": SimFaultKind.ENCODER_STUCK,
    "estop_button": SimFaultKind.ESTOP_BUTTON,
    "encoder_error": SimFaultKind.ENCODER_ERROR,
}


@dataclass(frozen=True)
class ScheduledFault:
    """One fault: its name, the simulator's kind, and when (s after the catch, or after
    the start of the run with ``from_start``)."""

    name: str
    kind: SimFaultKind
    at_s: float
    from_start: bool = False

    @property
    def label(self) -> str:
        """The ``--fault`` argument's form: NAME@T or NAME@start+T."""
        return f"{self.name}@{'start+' if self.from_start else ''}{self.at_s:g}"


def parse_fault(text: str) -> ScheduledFault:
    """``NAME@T`` or ``NAME@start+T`` -> ScheduledFault; UsageError with the argument and the known names."""
    known = ", ".join(FAULT_KINDS)
    name, sep, when = text.partition("@")
    name = name.strip()
    if not sep:
        raise UsageError(
            f"--fault {text!r}: expected NAME@T (T in seconds after the catch) or NAME@start+T (after the start), NAME one of {known}"
        )
    when = when.strip()
    from_start = when.startswith("start+")
    if from_start:
        when = when[len("start+"):]
    if name not in FAULT_KINDS:
        raise UsageError(f"--fault {text!r}: unknown fault {name!r}; known: {known}")
    try:
        at_s = parse_number(when)
    except NotANumber as exc:
        raise UsageError(f"--fault {text!r}: time {when!r} is not a number of seconds ({exc.reason})") from None
    if not (math.isfinite(at_s) and at_s >= 0):
        raise UsageError(f"--fault {text!r}: time must be a finite number of seconds >= 0")
    return ScheduledFault(name, FAULT_KINDS[name], at_s, from_start)


def check_within(faults, duration_s: float, run_limit_s: float = math.inf) -> None:
    """UsageError naming the first fault that would never fire: one after the catch not
    before ``duration_s``, one from the start not before ``run_limit_s`` (the longest the
    run can last)."""
    for fault in faults:
        if fault.from_start:
            if fault.at_s >= run_limit_s:
                raise UsageError(
                    f"--fault {fault.label}: the run lasts at most {run_limit_s:g} s from its start, so it would never be injected"
                )
            continue
        if fault.at_s >= duration_s:
            raise UsageError(
                f"--fault {fault.name}@{fault.at_s:g}: {fault.at_s:g} s after the catch is not within the "
                f"--duration of {duration_s:g} s, so it would never be injected"
            )


class FaultSchedule:
    """The faults of one run, handed out as they fall due.

    ``next_s``: when the next fault after the catch is due (s after the first catch);
    ``next_start_s``: the next one counted from the start (s after the start).
    """

    def __init__(self, faults, *, push_rad_s: float, link_down_s: float, encoder_stuck_s: float,
                 estop_button_s: float = 0.5, encoder_error_s: float = 0.5):
        self.pending = sorted((f for f in faults if not f.from_start), key=lambda f: f.at_s)
        self.pending_start = sorted((f for f in faults if f.from_start), key=lambda f: f.at_s)
        self.values = {
            SimFaultKind.PUSH: push_rad_s,
            SimFaultKind.LINK_DOWN: link_down_s,
            SimFaultKind.ENCODER_STUCK: encoder_stuck_s,
            SimFaultKind.ESTOP_BUTTON: estop_button_s,
            SimFaultKind.ENCODER_ERROR: encoder_error_s,
        }
        self.injected: list[dict] = []
        self._update()

    def __bool__(self) -> bool:
        return bool(self.pending or self.pending_start)

    def not_injected(self) -> list[str]:
        """The ``--fault`` arguments whose time never came (the run ended first)."""
        return [f.label for f in (*self.pending_start, *self.pending)]

    def _update(self) -> None:
        self.next_s = self.pending[0].at_s if self.pending else math.inf
        self.next_start_s = self.pending_start[0].at_s if self.pending_start else math.inf

    def inject_due(self, simulator: SimulatorControls, since_catch_s: float, since_start_s: float = -math.inf) -> list[ScheduledFault]:
        """Send every fault due by ``since_catch_s`` (or ``since_start_s``) to the simulated rig's ``simulator``; returns them.

        ``injected`` lists {"fault": name, "t_s": when, "counted_from": "catch" or
        "start"}: t_s is seconds after the first catch, or after the start for a fault
        counted from there.
        """
        sent = []
        for queue, now in ((self.pending_start, since_start_s), (self.pending, since_catch_s)):
            while queue and queue[0].at_s <= now:
                fault = queue.pop(0)
                simulator.fault(fault.kind, self.values[fault.kind])
                self.injected.append({"fault": fault.name, "t_s": float(now), "counted_from": "start" if fault.from_start else "catch"})
                sent.append(fault)
        self._update()
        return sent
