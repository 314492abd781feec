"""Asking Linux for real-time behaviour for the duration of a balance run.

`RealtimeSession` (a context manager) does what is permitted and notes what is not:
SCHED_FIFO at the configured priority for the calling thread (the loop) and one below
for the process's other threads (the driver's reader, which shares the GIL), mlockall of
current and future pages, a 1 ns timer slack through prctl(PR_SET_TIMERSLACK), a short
interpreter switch interval (so the driver's reader thread gets the GIL within a
fraction of a period), and garbage collection collected, frozen and disabled. Leaving
the block undoes each of them.

Failure modes: none raised. Each refusal (no CAP_SYS_NICE, RLIMIT_MEMLOCK too small, not
Linux) becomes a line in ``notes`` saying what was refused and what to do
(`sudo setcap cap_sys_nice,cap_ipc_lock+ep $(readlink -f $(which python3))`, or an
rtprio/memlock entry in /etc/security/limits.conf); the loop then runs on normal
scheduling and its jitter figures show it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys
import threading

from rig.control.config import RealtimeConfig

_MCL_CURRENT = 1
_MCL_FUTURE = 2
_PR_SET_TIMERSLACK = 29
_PR_GET_TIMERSLACK = 30


def _libc():
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    except OSError:
        return None


class RealtimeSession:
    """Real-time settings for a ``with`` block; ``notes`` says what was refused."""

    def __init__(self, config: RealtimeConfig, *, enabled: bool = True):
        self.config = config
        self.enabled = enabled
        self.notes: list[str] = []
        self.fifo = False
        self.locked = False
        self._old_policy = None
        self._old_switch = None
        self._old_slack = None
        self._gc_was_enabled = False
        self._libc = None
        self._companions: list = []

    def __enter__(self) -> "RealtimeSession":
        self._gc_was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        if not self.enabled:
            return self
        self._old_switch = sys.getswitchinterval()
        sys.setswitchinterval(self.config.switch_interval_s)
        self._libc = _libc() if sys.platform.startswith("linux") else None
        self._enter_fifo()
        self._enter_mlock()
        self._enter_slack()
        return self

    def _enter_fifo(self) -> None:
        if self.config.fifo_priority <= 0:
            self.notes.append("SCHED_FIFO not requested (realtime.fifo_priority is 0): normal scheduling")
            return
        if not hasattr(os, "sched_setscheduler"):
            self.notes.append("SCHED_FIFO unavailable on this platform: normal scheduling")
            return
        try:
            self._old_policy = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.config.fifo_priority))
            self.fifo = True
        except (PermissionError, OSError) as exc:
            self._old_policy = None
            self.notes.append(
                f"SCHED_FIFO refused ({exc.strerror}): running on normal scheduling, expect ms spikes; "
                "grant CAP_SYS_NICE (setcap cap_sys_nice+ep on the python binary) or an rtprio limit"
            )
            return
        # The driver's reader thread shares the GIL with the loop: left on normal
        # scheduling it can be preempted while holding it and stall the loop for ms.
        for thread in threading.enumerate():
            if thread is threading.current_thread() or not thread.native_id:
                continue
            try:
                old = (os.sched_getscheduler(thread.native_id), os.sched_getparam(thread.native_id))
                os.sched_setscheduler(thread.native_id, os.SCHED_FIFO, os.sched_param(max(1, self.config.fifo_priority - 1)))
                self._companions.append((thread.native_id, old))
            except OSError as exc:
                self.notes.append(f"SCHED_FIFO refused for thread {thread.name!r} ({exc.strerror}): it may delay the loop")

    def _enter_mlock(self) -> None:
        if not self.config.lock_memory:
            return
        if self._libc is None:
            self.notes.append("mlockall unavailable (no libc): memory not locked")
            return
        if self._libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            self.locked = True
        else:
            err = ctypes.get_errno()
            self.notes.append(
                f"mlockall refused ({os.strerror(err)}): memory not locked, page faults may add latency; "
                "raise the memlock limit (ulimit -l unlimited) or grant CAP_IPC_LOCK"
            )

    def _enter_slack(self) -> None:
        if self._libc is None:
            return
        slack = self._libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
        if slack >= 0 and self._libc.prctl(_PR_SET_TIMERSLACK, self.config.timer_slack_ns, 0, 0, 0) == 0:
            self._old_slack = slack
        else:
            self.notes.append("prctl(PR_SET_TIMERSLACK) refused: default timer slack (about 50 us) applies")

    def __exit__(self, *exc_info) -> None:
        if self._old_slack is not None and self._libc is not None:
            self._libc.prctl(_PR_SET_TIMERSLACK, self._old_slack, 0, 0, 0)
        if self.locked and self._libc is not None:
            self._libc.munlockall()
            self.locked = False
        for native_id, (policy, param) in self._companions:
            try:
                os.sched_setscheduler(native_id, policy, param)
            except OSError:
                pass
        self._companions = []
        if self._old_policy is not None:
            policy, param = self._old_policy
            try:
                os.sched_setscheduler(0, policy, param)
            except OSError:
                pass
            self._old_policy = None
            self.fifo = False
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)
            self._old_switch = None
        gc.unfreeze()
        if self._gc_was_enabled:
            gc.enable()
