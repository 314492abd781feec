"""Worker processes for the discrepancy workflow's candidate fits.

The compiled plant (`rig.plant`) holds the GIL, so threads cannot run two fits at once;
processes forked from the diagnosing one can: they share its loaded modules and the data
handed over at the fork (`Workers(count, shared)`, read back with `shared()`), so a task
carries only its own arguments and a result only its fit. `Workers.map` runs a list of
tasks, dispatching them in a given order (longest first) to whichever worker is free,
and yields their results in the tasks' own order, so progress lines and rankings come
out exactly as a serial run's.

`worker_count(jobs, work)` decides how many processes to use: ``jobs`` (the caller's, else
``RIG_DIAGNOSE_JOBS``: a positive whole number, or ``auto``) when given, else one per core
this process may run on (`os.sched_getaffinity`), but one (serial, no pool) when there is
one core, when the platform cannot fork, when the job is small (under
`PARALLEL_MIN_WORK` integration steps per simulation, where starting the pool costs more
than the fits it shares out), or when NumPy's BLAS may run several threads (see
`blas_single_threaded`; the CLI limits it to one).

The processes are a `concurrent.futures.ProcessPoolExecutor` on the fork context
(`rig.executors.local_pool`), not a pool of our own: measured side by side with the
home-made one it replaced (`python benchmarks/bench_diagnose.py --pools`; README, "Home-made
or standard"), the same diagnoses to the last bit and the speed within the noise.

Errors (`rig.executors`): an exception raised by a task is re-raised in the diagnosing
process, the same type with the same message (so a `RigError` still prints as the CLI's
one line); one that cannot be sent back whole arrives as a `RigError` with the same
message and exit code (`RemoteRigError`), any other as a RuntimeError naming its type,
with the worker's traceback attached as its cause. A worker that dies (killed, crashed)
raises RuntimeError (BrokenProcessPool). Ctrl-C and SIGTERM reach the diagnosing process
only (workers ignore SIGINT and die on SIGTERM); leaving the `with` block for any reason
terminates the workers and waits for them, and a worker whose parent dies is killed with
it (PR_SET_PDEATHSIG), so none is left behind.
"""

from __future__ import annotations

import os
from typing import Any, Callable, Iterator, Sequence

from rig import executors
from rig.errors import UsageError
from rig.executors import can_fork, cores
from rig.numbers import NotANumber, parse_number

JOBS_ENV = "RIG_DIAGNOSE_JOBS"
"""Environment variable: how many processes `rig diagnose` fits on (a number, or auto)."""

PARALLEL_MIN_WORK = 2_000
"""Below this many integration steps per simulation (samples x substeps: 2 s of motion,
whatever the sample rate), auto fits serially: starting the workers and sending the fits
back then costs about what two processes gain (the break-even measured near 1,000 steps
on two cores; README, "What is the model missing")."""


def requested_jobs(jobs: int | None = None) -> int | None:
    """``jobs`` if given, else ``RIG_DIAGNOSE_JOBS`` (None: auto); `UsageError` if not a
    positive whole number."""
    if jobs is None:
        text = os.environ.get(JOBS_ENV, "").strip()
        if text.lower() in ("", "auto"):
            return None
        try:
            jobs = parse_number(text, integer=True)
        except NotANumber:
            raise UsageError(f"{JOBS_ENV} must be a positive whole number or 'auto', got {text!r}") from None
        source = JOBS_ENV
    else:
        source = "jobs"
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise UsageError(f"{source} must be a positive whole number, got {jobs!r}")
    return jobs


def blas_single_threaded() -> bool:
    """Whether NumPy's OpenBLAS runs one thread: as it says itself when it can be asked
    (`_openblas_threads`), else as ``OPENBLAS_NUM_THREADS`` (or GOTO_/OMP_NUM_THREADS in
    its absence) says; `rig.cli` sets one thread before NumPy is loaded.

    Auto fits in parallel only then. With NumPy's default, a thread per core, every
    process's idle BLAS threads spin: two workers with two threads each on two cores were
    30-54% slower than one process (in-process, 10-40 s records at 1 kHz), and the workers
    cannot be given one thread while the parent runs two, because a threaded BLAS sums long
    vectors in another order (kawata's fit differs in the last digits between the two).
    The library is asked because the variable only counts before NumPy is imported (a
    process that imports `rig.cli` afterwards has it set and still runs a thread per core).
    """
    threads = _openblas_threads()
    if threads is not None:
        return threads == 1
    for name in ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS"):
        value = os.environ.get(name, "").strip()
        if value:
            return value == "1"
    return False


def _openblas_threads() -> int | None:
    """The most threads any OpenBLAS loaded in this process runs (None: none found or
    none answers; Linux only)."""
    found = [getter() for getter, _setter in executors.openblas_libraries()]
    return max(found) if found else None


def worker_count(jobs: int | None, work: float) -> int:
    """Processes to fit on: ``jobs`` (or ``RIG_DIAGNOSE_JOBS``) if set, else the cores,
    but 1 without fork, and, unless the count was asked for, on one core, when ``work``
    (integration steps per simulation) is under `PARALLEL_MIN_WORK`, or when BLAS may run
    several threads (`blas_single_threaded`)."""
    asked = requested_jobs(jobs)
    if not can_fork():
        return 1
    if asked is not None:
        return asked
    if work < PARALLEL_MIN_WORK or not blas_single_threaded():
        return 1
    return cores()


class Workers:
    """``count`` worker processes forked from this one (`rig.executors.local_pool`),
    which see ``shared_object`` (`shared()`).

    Use as a context manager; `map` runs tasks on them. Leaving the block terminates the
    workers (they are idle unless an error or Ctrl-C cut a `map` short).
    """

    def __init__(self, count: int, shared_object: Any = None):
        self._executor = executors.local_pool(count, shared_object)
        self._count = count

    def __enter__(self) -> "Workers":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __len__(self) -> int:
        return self._count

    def map(self, function: Callable, tasks: Sequence[tuple], order: Sequence[int] | None = None) -> Iterator[Any]:
        """``function(*task)`` for each task on the workers, yielded in the tasks' order.

        function: a module-level function. order: the indices of ``tasks`` in the order to
        hand them out (default: as given). An exception of a task is raised when its turn
        to be yielded comes (see `rig.executors`); the workers are then closed.
        """
        if self._executor is None:
            raise RuntimeError("the diagnose worker processes are closed")
        yield from executors.ordered_map(self._executor, function, tasks, order, cut_short=self.close)

    def close(self) -> None:
        """Terminate the workers and wait for them."""
        executor, self._executor = self._executor, None
        if executor is not None:
            executors.terminate(executor)


shared = executors.shared
RemoteRigError = executors.RemoteRigError
RemoteTraceback = executors.RemoteTraceback


__all__ = [
    "JOBS_ENV",
    "PARALLEL_MIN_WORK",
    "RemoteRigError",
    "RemoteTraceback",
    "Workers",
    "blas_single_threaded",
    "cores",
    "shared",
    "worker_count",
]
