"""Threads for work whose heavy part runs without the GIL: the plant's whole simulations
(`rig.plant.SIMULATIONS_RELEASE_GIL`), so that the fits use every core of one process
with no worker process to start, no data to pickle and nothing to import again.

`run(calls, threads)` runs a list of zero-argument callables, ``threads`` at a time (the
calling thread is one of them), and returns their results in the list's order, as a loop
would; an exception of a call is raised in the caller, the same object with its own
traceback (the first one in list order among those that ran), once every call that had
started is over. `default_threads()` is how many to use: the cores this process may run
on (`os.sched_getaffinity`), 1 when the simulations hold the GIL (the plain Python plant:
threads would only take turns), or what `limit(n)` set (a batch's worker processes, which
already keep every core busy, set 1).

The helper threads are daemon threads started once per process and reused (a fork gets
new ones: threads do not survive it). A call is never interrupted: when the caller is
stopped (Ctrl-C, SIGTERM: both raised in the main thread) while helpers still run, no
further call starts, `stopping()` turns true in the helpers (long work, the fit core's
simulations, checks it through `check_stop` and gives up with `Cancelled`), and the stop
is raised at once without waiting for them: a helper's compiled simulation ends within
`rig.identify.fit.MAX_SEGMENT_STEPS` steps (about 22 ms), and its result is dropped.

Failure modes: those of the calls; RuntimeError if no thread can be started (then
`run` runs every call in the caller, as with one thread).
"""

from __future__ import annotations

import os
import queue
import threading
from typing import Any, Callable, Sequence

_limit: int | None = None
_helpers: list[threading.Thread] = []
_tasks: "queue.SimpleQueue | None" = None
_owner_pid: int | None = None
_start_lock = threading.Lock()
_local = threading.local()
_busy: set[threading.Thread] = set()


class Cancelled(Exception):
    """Raised in a helper thread whose batch of calls was given up (see `check_stop`)."""


def cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def limit(threads: int | None) -> None:
    """Use at most ``threads`` threads from now on in this process (None: the default)."""
    global _limit
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads must be a positive whole number or None, got {threads!r}")
    _limit = threads


def default_threads() -> int:
    """Threads to run simulations on: `limit`'s setting, else the cores, but 1 when the
    plant's simulations hold the GIL, and 1 inside a call that `run` runs (its work is
    already shared out: one level of threads is enough)."""
    from rig import plant

    if not plant.SIMULATIONS_RELEASE_GIL or getattr(_local, "depth", 0):
        return 1
    return _limit if _limit is not None else cores()


def active() -> int:
    """Helper threads of this process running a call now (0 once every `run` is over and
    every helper has let go of a batch that was given up)."""
    return len(_busy)


def stopping() -> bool:
    """In a helper thread: whether the batch of calls it works for was given up."""
    batch = getattr(_local, "batch", None)
    return batch is not None and batch.given_up


def check_stop() -> None:
    """Raise `Cancelled` in a helper thread whose batch was given up (a no-op elsewhere)."""
    batch = getattr(_local, "batch", None)
    if batch is not None and batch.given_up:
        raise Cancelled()


class _Batch:
    """One `run`: the calls, where each result goes, and who is still at work."""

    def __init__(self, calls: Sequence[Callable[[], Any]], order: Sequence[int]):
        self.calls = calls
        self.order = order
        self.results: list[Any] = [None] * len(calls)
        self.errors: list[BaseException | None] = [None] * len(calls)
        self.next = 0
        self.running = 0
        self.given_up = False
        self.lock = threading.Lock()
        self.idle = threading.Condition(self.lock)

    def take(self) -> int | None:
        with self.lock:
            if self.given_up or self.next >= len(self.calls):
                return None
            index = self.order[self.next]
            self.next += 1
            self.running += 1
            return index

    def work(self, caller: bool = False) -> None:
        """Run calls until none is left (in the caller or a helper). In the caller, a stop
        (Ctrl-C, SIGTERM: not an `Exception`) raised during a call leaves at once."""
        while True:
            index = self.take()
            if index is None:
                return
            _local.depth = getattr(_local, "depth", 0) + 1
            try:
                self.results[index] = self.calls[index]()
            except Exception as exc:  # noqa: BLE001 - handed to the caller
                self.errors[index] = exc
            except BaseException as exc:
                if caller:
                    raise
                self.errors[index] = exc
            finally:
                _local.depth -= 1
                with self.lock:
                    self.running -= 1
                    self.idle.notify_all()

    def wait(self) -> None:
        with self.lock:
            while self.running or (self.next < len(self.calls) and not self.given_up):
                self.idle.wait()


def _helper(tasks: "queue.SimpleQueue") -> None:
    me = threading.current_thread()
    while True:
        batch = tasks.get()
        _local.batch = batch
        _busy.add(me)
        try:
            batch.work()
        finally:
            _busy.discard(me)
            _local.batch = None


def _ensure_helpers(count: int) -> "queue.SimpleQueue | None":
    """The task queue of at least ``count`` helper threads of this process (None: none
    could be started)."""
    global _tasks, _owner_pid
    with _start_lock:
        if _owner_pid != os.getpid():  # a forked child: the parent's threads are not here
            _helpers.clear()
            _tasks = queue.SimpleQueue()
            _owner_pid = os.getpid()
        try:
            while len(_helpers) < count:
                thread = threading.Thread(target=_helper, args=(_tasks,), name=f"rig-fit-{len(_helpers) + 1}", daemon=True)
                thread.start()
                _helpers.append(thread)
        except RuntimeError:
            if not _helpers:
                return None
        return _tasks


def run(calls: Sequence[Callable[[], Any]], threads: int | None = None, order: Sequence[int] | None = None) -> list[Any]:
    """The results of ``calls`` in their order, run ``threads`` (default
    `default_threads()`) at a time, started in ``order`` (indices of ``calls``, e.g.
    longest first; default as given); see the module docstring for errors and stops."""
    calls = list(calls)
    order = list(range(len(calls)) if order is None else order)
    if sorted(order) != list(range(len(calls))):
        raise ValueError("order must be a permutation of the call indices")
    threads = default_threads() if threads is None else threads
    helpers = min(threads, len(calls)) - 1
    tasks = _ensure_helpers(helpers) if helpers > 0 else None
    batch = _Batch(calls, order)
    if tasks is not None:
        for _ in range(helpers):
            tasks.put(batch)
    try:
        batch.work(caller=True)
        batch.wait()
    except BaseException:
        with batch.lock:
            batch.given_up = True
        raise
    for error in batch.errors:
        if error is not None:
            raise error
    return batch.results


__all__ = ["Cancelled", "active", "check_stop", "cores", "default_threads", "limit", "run", "stopping"]
