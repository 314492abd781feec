"""How many threads the discrepancy workflow's candidate fits run on, and running them.

The plant's whole simulations release the GIL (`rig.plant.SIMULATIONS_RELEASE_GIL`), and
they are nine tenths of a fit's time, so the fits of one round run at once on threads of
the diagnosing process (`rig.threads`): no worker process to start, nothing to send
there or back, nothing imported twice. Measured side by side with the worker processes
this module used to fork (`python benchmarks/bench_diagnose.py --pools`: the same
diagnoses to the last bit; figures on the docs' benchmarks page).

`worker_count(jobs, work)` decides how many threads to use: ``jobs`` (the caller's, else
``RIG_DIAGNOSE_JOBS``: a positive whole number, or ``auto``) when given, else one per core
this process may run on (`os.sched_getaffinity`), but one (serial) when the simulations
hold the GIL (the plain Python plant, ``RIG_NO_JIT=1``), when there is one core, when the
job is small (under `PARALLEL_MIN_WORK` integration steps per simulation, where handing
fits to threads costs about what they gain), or when NumPy's BLAS may run several
threads (see `blas_single_threaded`; the CLI limits it to one).

`map_fits(function, tasks, order, count)` runs ``function(*task)`` for every task on
``count`` threads, handing them out in ``order`` (longest first), and returns the
results in the tasks' own order, so progress lines and rankings come out exactly as a
serial run's.

Errors: an exception raised by a task is raised in the diagnosing thread, the same
object with its own traceback (the first in task order, as a serial run would raise it).
Ctrl-C and SIGTERM stop the diagnosing thread at once; a fit still running on a helper
thread gives up at its next simulation (`rig.threads.check_stop`), so none runs on.
"""

from __future__ import annotations

import os
from typing import Any, Callable, Sequence

from rig import executors, threads
from rig.errors import UsageError
from rig.numbers import NotANumber, parse_number

JOBS_ENV = "RIG_DIAGNOSE_JOBS"
"""Environment variable: how many threads `rig diagnose` fits on (a number, or auto)."""

PARALLEL_MIN_WORK = 2_000
"""Below this many integration steps per simulation (samples x substeps: 2 s of motion,
whatever the sample rate), auto fits serially: a fit's own Python work (which holds the
GIL) is then as long as its simulations, and threads would mostly take turns."""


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

    Auto fits in parallel only then. With NumPy's default, a thread per core, idle BLAS
    threads spin: fits on two threads of their own beside two BLAS threads each on two
    cores would fight for them (worker processes so were 30-54% slower than one process,
    in-process, 10-40 s records at 1 kHz). The library is asked because the variable only
    counts before NumPy is imported (a process that imports `rig.cli` afterwards has it set
    and still runs a thread per core).
    """
    found = _openblas_threads()
    if found is not None:
        return found == 1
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


def cores() -> int:
    """The CPU cores this process may run on."""
    return threads.cores()


def simulations_release_gil() -> bool:
    """Whether the plant's simulations run without the GIL here (`rig.plant`)."""
    from rig import plant

    return plant.SIMULATIONS_RELEASE_GIL


def worker_count(jobs: int | None, work: float) -> int:
    """Threads to fit on: ``jobs`` (or ``RIG_DIAGNOSE_JOBS``) if set, else the cores, but 1
    when the simulations hold the GIL and, unless the count was asked for, on one core,
    when ``work`` (integration steps per simulation) is under `PARALLEL_MIN_WORK`, or
    when BLAS may run several threads (`blas_single_threaded`)."""
    asked = requested_jobs(jobs)
    if not simulations_release_gil():
        return 1
    if asked is not None:
        return asked
    if work < PARALLEL_MIN_WORK or not blas_single_threaded():
        return 1
    return cores()


def map_fits(function: Callable, tasks: Sequence[tuple], order: Sequence[int] | None, count: int) -> list[Any]:
    """``function(*task)`` for each task on ``count`` threads (this one among them),
    handed out in ``order`` (default: as given), in the tasks' order (module docstring)."""
    calls = [lambda task=task: function(*task) for task in tasks]
    return threads.run(calls, count, order)


__all__ = [
    "JOBS_ENV",
    "PARALLEL_MIN_WORK",
    "blas_single_threaded",
    "cores",
    "map_fits",
    "requested_jobs",
    "simulations_release_gil",
    "worker_count",
]
