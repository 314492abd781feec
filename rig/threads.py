"""Threads for work whose heavy part runs without the GIL: the plant's whole simulations
(`rig.plant.SIMULATIONS_RELEASE_GIL`), so that the fits use every core of one process
with no worker process to start, no data to pickle and nothing to import again.

`run(calls, threads)` runs a list of zero-argument callables, at most ``threads`` at a
time (the calling thread is one of them), and returns their results in the list's order,
as a loop would; an exception of a call is raised in the caller, the same object with its
own traceback (the first one in list order among those that ran), once every call that
had started is over. `default_threads()` is how many to use: the cores this process may
run on (`os.sched_getaffinity`), 1 when the simulations hold the GIL (the plain Python
plant: threads would only take turns), or what `limit(n)` set (a batch's worker
processes, which already keep every core busy, set 1).

Calls may run `run` themselves (a fit among a round of fits shares out its Jacobian's
simulations): such an inner batch gets no thread of its own, only the threads that are
idle meanwhile, the newest batch first, and a caller waiting for its own calls to end
helps with the batches opened inside them. So a round of unequal fits keeps every core
busy to its end, and a thread never waits while work it could do is left (the inner
caller runs whatever nobody took). Which thread runs a call never changes its result.

The helper threads are daemon threads started when first needed and reused (a forked
child starts its own). A call is never interrupted: when the caller is stopped (Ctrl-C,
SIGTERM: both raised in the main thread) while helpers still run, no further call of
that batch (or of a batch opened inside it) starts, `stopping()` turns true in the
helpers (long work, the fit core's simulations, checks it through `check_stop` and gives
up with `Cancelled`), and the stop is raised at once without waiting for them: a
helper's compiled simulation ends within `rig.identify.fit.MAX_SEGMENT_STEPS` steps
(about 22 ms), and its result is dropped.

Failure modes: those of the calls; when no thread can be started, every call runs in the
caller, as with one thread.
"""

from __future__ import annotations

import os
import threading
from typing import Any, Callable, Sequence

_limit: int | None = None
_local = threading.local()
_MAX_DEPTH = 2
"""Nesting of `run` that still shares out: a round of fits, then each fit's simulations."""


class Cancelled(Exception):
    """Raised in a helper thread whose batch of calls was given up (see `check_stop`)."""


class _Pool:
    """The helper threads and the batches open for them, under one lock."""

    def __init__(self):
        self.changed = threading.Condition(threading.Lock())
        self.open: list[_Batch] = []
        self.helpers: list[threading.Thread] = []
        self.busy: set[threading.Thread] = set()


_pool = _Pool()


def _after_fork() -> None:  # the parent's threads (and whoever held the lock) are not in the child
    global _pool
    _pool = _Pool()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork)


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
    plant's simulations hold the GIL, and 1 below `_MAX_DEPTH` nested `run` calls."""
    from rig import plant

    if not plant.SIMULATIONS_RELEASE_GIL or getattr(_local, "depth", 0) >= _MAX_DEPTH:
        return 1
    return _limit if _limit is not None else cores()


def active() -> int:
    """Helper threads of this process running a call now (0 once every `run` is over and
    every helper has let go of a batch that was given up)."""
    with _pool.changed:
        return len(_pool.busy)


def stopping() -> bool:
    """In a helper thread: whether the batch of calls it works for was given up."""
    batch = getattr(_local, "batch", None)
    return batch is not None and batch.given_up


def check_stop() -> None:
    """Raise `Cancelled` in a helper thread whose batch was given up (a no-op elsewhere)."""
    if stopping() and threading.current_thread() is not threading.main_thread():
        raise Cancelled()


class _Batch:
    """One `run`: the calls, where each result goes, and who is still at work (every
    field but the lists' items is guarded by the pool's lock)."""

    def __init__(self, calls: Sequence[Callable[[], Any]], order: Sequence[int], width: int):
        self.calls = calls
        self.order = order
        self.width = width  # at most this many threads at once, the caller among them
        self.results: list[Any] = [None] * len(calls)
        self.errors: list[BaseException | None] = [None] * len(calls)
        self.next = 0
        self.running = 0
        self.parent: _Batch | None = getattr(_local, "batch", None)
        self.depth = getattr(_local, "depth", 0)
        self._given_up = False

    @property
    def given_up(self) -> bool:
        return self._given_up or (self.parent is not None and self.parent.given_up)

    def give_up(self) -> None:
        self._given_up = True

    def take(self, caller: bool) -> int | None:
        """The next call's index, counted as running (None: none left for this thread)."""
        if self.next >= len(self.calls) or self.given_up or (not caller and self.running >= self.width):
            return None
        index = self.order[self.next]
        self.next += 1
        self.running += 1
        return index

    @property
    def over(self) -> bool:
        return self.running == 0 and (self.next >= len(self.calls) or self.given_up)


def _call(batch: _Batch, index: int, own: bool) -> None:
    """Run call ``index`` of ``batch`` in this thread. A stop (not an `Exception`) raised in
    a caller's own call, or in the main thread, leaves at once; other errors are kept for
    the batch's caller."""
    saved = getattr(_local, "batch", None), getattr(_local, "depth", 0)
    _local.batch, _local.depth = batch, batch.depth + 1
    try:
        batch.results[index] = batch.calls[index]()
    except Exception as exc:  # noqa: BLE001 - handed to the batch's caller
        batch.errors[index] = exc
    except BaseException as exc:
        batch.errors[index] = exc
        if own or threading.current_thread() is threading.main_thread():
            raise
    finally:
        _local.batch, _local.depth = saved
        with _pool.changed:
            batch.running -= 1
            _pool.changed.notify_all()


def _newest(min_depth: int) -> tuple[_Batch, int] | None:
    """(batch, call index) of the newest open batch at ``min_depth`` or deeper that has a
    call for a helping thread (the pool's lock held)."""
    for batch in reversed(_pool.open):
        if batch.depth >= min_depth:
            index = batch.take(caller=False)
            if index is not None:
                return batch, index
    return None


def _helper(pool: _Pool) -> None:
    me = threading.current_thread()
    while True:
        with pool.changed:
            found = _newest(0)
            while found is None:
                pool.changed.wait()
                found = _newest(0)
            pool.busy.add(me)
        try:
            _call(*found, own=False)
        finally:
            with pool.changed:
                pool.busy.discard(me)


def _ensure_helpers(count: int) -> None:
    """At least ``count`` helper threads in this process (fewer if none can be started);
    the pool's lock held."""
    pool = _pool
    try:
        while len(pool.helpers) < count:
            thread = threading.Thread(target=_helper, args=(pool,), name=f"rig-fit-{len(pool.helpers) + 1}", daemon=True)
            thread.start()
            pool.helpers.append(thread)
    except RuntimeError:  # no thread to be had: the caller runs what nobody takes
        pass


def run(calls: Sequence[Callable[[], Any]], threads: int | None = None, order: Sequence[int] | None = None) -> list[Any]:
    """The results of ``calls`` in their order, run at most ``threads`` (default
    `default_threads()`) at a time, started in ``order`` (indices of ``calls``, e.g.
    longest first; default as given); see the module docstring for errors and stops."""
    calls = list(calls)
    order = list(range(len(calls)) if order is None else order)
    if sorted(order) != list(range(len(calls))):
        raise ValueError("order must be a permutation of the call indices")
    threads = default_threads() if threads is None else threads
    batch = _Batch(calls, order, max(1, min(threads, len(calls))))
    shared = batch.width > 1
    if shared:
        with _pool.changed:
            if batch.depth == 0:
                _ensure_helpers(batch.width - 1)
            _pool.open.append(batch)
            _pool.changed.notify_all()
    try:
        while True:
            with _pool.changed:
                index = batch.take(caller=True)
            if index is None:
                break
            _call(batch, index, own=True)
        if shared:
            _help_until_over(batch)
    except BaseException:
        with _pool.changed:
            batch.give_up()
        raise
    finally:
        if shared:
            with _pool.changed:
                _pool.open.remove(batch)
    for error in batch.errors:
        if error is not None:
            raise error
    return batch.results


def _help_until_over(batch: _Batch) -> None:
    """Wait for ``batch``'s calls on other threads to end, meanwhile running calls of the
    batches opened inside them."""
    while True:
        with _pool.changed:
            found = _newest(batch.depth + 1)
            while found is None:
                if batch.over:
                    return
                _pool.changed.wait()
                found = _newest(batch.depth + 1)
        _call(*found, own=False)


__all__ = ["Cancelled", "active", "check_stop", "cores", "default_threads", "limit", "run", "stopping"]
