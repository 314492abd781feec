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

Errors: an exception raised by a task is re-raised in the diagnosing process, the same
type with the same message (so a `RigError` still prints as the CLI's one line); one
that cannot be sent back whole arrives as a `RigError` with the same message and exit
code (`RemoteRigError`), any other as a RuntimeError naming its type, with the worker's
traceback attached as its cause. A worker that dies (killed, crashed) raises
RuntimeError. Ctrl-C and SIGTERM reach the diagnosing process only (workers ignore
SIGINT and die on SIGTERM); leaving the `with` block for any reason terminates the
workers and waits for them, and a worker whose parent dies is killed with it
(PR_SET_PDEATHSIG), so none is left behind.
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
import traceback
import warnings
from multiprocessing import get_all_start_methods, get_context
from multiprocessing.connection import wait
from typing import Any, Callable, Iterator, Sequence

from rig.errors import RigError, UsageError

JOBS_ENV = "RIG_DIAGNOSE_JOBS"
"""Environment variable: how many processes `rig diagnose` fits on (a number, or auto)."""

PARALLEL_MIN_WORK = 2_000
"""Below this many integration steps per simulation (samples x substeps: 2 s of motion,
whatever the sample rate), auto fits serially. Measured on two cores (in-process, 1 kHz
synthetic records, medians of 11 alternated runs, load 0.9): starting two workers costs
about 5 ms, and a diagnosis starts them once; at 500-750 steps (a whole diagnosis in
0.05 s) two processes were 12-18% slower, at 1,000 13% faster, at 2,000 25% and at 5,000
32% faster, for 0.03-0.07 s more CPU (the forked workers' first touches of memory, the
fits sent back). The break-even is near 1,000 steps; below 2,000 the gain is a few
hundredths of a second for up to half as much CPU again."""

_SHARED: Any = None
_TERMINATE_WAIT_S = 2.0


def cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def can_fork() -> bool:
    return sys.platform.startswith("linux") and "fork" in get_all_start_methods()


def requested_jobs(jobs: int | None = None) -> int | None:
    """``jobs`` if given, else ``RIG_DIAGNOSE_JOBS`` (None: auto); `UsageError` if not a
    positive whole number."""
    if jobs is None:
        text = os.environ.get(JOBS_ENV, "").strip()
        if text.lower() in ("", "auto"):
            return None
        try:
            jobs = int(text)
        except ValueError:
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


_OPENBLAS_GETTERS = (
    "scipy_openblas_get_num_threads64_",
    "scipy_openblas_get_num_threads",
    "openblas_get_num_threads64_",
    "openblas_get_num_threads",
)


def _openblas_threads() -> int | None:
    """The most threads any OpenBLAS loaded in this process runs (None: none found or
    none answers; Linux only)."""
    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line.lower()}
        import ctypes
    except (OSError, ImportError):
        return None
    found = []
    for path in sorted(p for p in paths if p.startswith("/")):
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _OPENBLAS_GETTERS:
            getter = getattr(library, name, None)
            if getter is not None:
                getter.restype = ctypes.c_int
                found.append(int(getter()))
                break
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


def shared() -> Any:
    """In a worker: the object the pool was started with."""
    return _SHARED


class RemoteRigError(RigError):
    """A `RigError` raised in a worker that could not be sent back as itself: the same
    message and exit code."""

    def __init__(self, message: str, exit_code: int = 1):
        super().__init__(message)
        self.exit_code = exit_code

    def __reduce__(self):
        return (RemoteRigError, (str(self), self.exit_code))


class RemoteTraceback(Exception):
    """The cause attached to an exception re-raised from a worker: its traceback there."""

    def __init__(self, text: str):
        super().__init__(text)
        self.text = text

    def __str__(self) -> str:
        return "\n\n(in the worker process)\n" + self.text


class Workers:
    """``count`` worker processes forked from this one, which see ``shared`` (`shared()`).

    Use as a context manager; `map` runs tasks on them. Leaving the block terminates the
    workers (they are idle unless an error or Ctrl-C cut a `map` short).
    """

    def __init__(self, count: int, shared_object: Any = None):
        global _SHARED
        context = get_context("fork")
        self._workers: list[tuple[Any, Any]] = []
        for stream in (sys.stdout, sys.stderr):  # else a worker could write pending output again
            try:
                if stream is not None:
                    stream.flush()
            except (OSError, ValueError):
                pass
        masked = {signal.SIGINT, signal.SIGTERM}
        old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, masked)  # no signal between fork and the worker's handlers
        _SHARED = shared_object
        try:
            try:
                for _ in range(count):
                    mine, theirs = context.Pipe()
                    # The worker closes the parent's ends it inherits (its siblings' too), so
                    # that it sees end-of-file when the parent goes.
                    inherited = [c for _p, c in self._workers] + [mine]
                    process = context.Process(
                        target=_serve, args=(theirs, os.getpid(), old_mask, inherited), daemon=True
                    )
                    # Python 3.12 warns on fork() in a process with other threads, as a lock one
                    # of them holds stays held in the child. A worker takes none: it runs only
                    # _serve (NumPy and the compiled plant on the data it was forked with; no
                    # logging, printing or rig link), stdio is flushed above, CPython holds the
                    # import lock across the fork, glibc resets malloc's locks and OpenBLAS its
                    # thread pool in the child (pthread_atfork). The CLI forks with one thread
                    # anyway; others appear in library use and tests (a pty simulator, BLAS).
                    with warnings.catch_warnings():
                        warnings.filterwarnings("ignore", r".*use of fork\(\) may lead to deadlocks", DeprecationWarning)
                        process.start()
                    theirs.close()
                    self._workers.append((process, mine))
            finally:
                _SHARED = None
                signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)  # a Ctrl-C meanwhile is raised here
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> "Workers":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __len__(self) -> int:
        return len(self._workers)

    def map(
        self, function: Callable, tasks: Sequence[tuple], order: Sequence[int] | None = None
    ) -> Iterator[Any]:
        """``function(*task)`` for each task on the workers, yielded in the tasks' order.

        function: a module-level function (sent by name). order: the indices of ``tasks``
        in the order to hand them out (default: as given). An exception of a task is
        raised when its turn to be yielded comes (see the module docstring).
        """
        pending = list(range(len(tasks)) if order is None else order)
        if sorted(pending) != list(range(len(tasks))):
            raise ValueError("order must be a permutation of the task indices")
        pending.reverse()
        done: dict[int, tuple] = {}
        busy: dict[Any, tuple[int, Any]] = {}  # connection -> (task index, process)
        idle = list(self._workers)
        if not idle:
            raise RuntimeError("the diagnose worker processes are closed")
        try:
            yield from self._run(function, tasks, pending, done, busy, idle)
        finally:
            if busy:  # cut short (an error, Ctrl-C, the caller stopped): results would be stale
                self.close()

    def _run(self, function, tasks, pending, done, busy, idle) -> Iterator[Any]:
        following = 0
        while following < len(tasks):
            while idle and pending:
                process, connection = idle.pop(0)
                index = pending.pop()
                try:
                    connection.send((function, tasks[index]))
                except OSError:
                    raise _died(process, index) from None
                busy[connection] = (index, process)
            if following in done:
                outcome = done.pop(following)
                following += 1
                if outcome[0] == "ok":
                    yield outcome[1]
                    continue
                _kind, error, text = outcome
                raise error from RemoteTraceback(text)
            sentinels = {process.sentinel: connection for connection, (_i, process) in busy.items()}
            for ready in wait([*busy, *sentinels]):
                connection = sentinels.get(ready, ready)
                if connection not in busy:
                    continue  # its result and its death in one wait
                index, process = busy[connection]
                try:
                    outcome = connection.recv()
                except (EOFError, OSError):
                    raise _died(process, index) from None
                del busy[connection]
                idle.append((process, connection))
                done[index] = outcome

    def close(self) -> None:
        """Terminate the workers and wait for them (SIGKILL after `_TERMINATE_WAIT_S`)."""
        workers, self._workers = self._workers, []
        for process, connection in workers:
            connection.close()
            if process.exitcode is None:
                process.terminate()
        for process, _connection in workers:
            process.join(_TERMINATE_WAIT_S)
            if process.exitcode is None:  # pragma: no cover - SIGTERM is not ignored
                process.kill()
                process.join()


def _died(process, index: int) -> RuntimeError:
    process.join(0.1)
    return RuntimeError(f"a diagnose worker process died (exit code {process.exitcode}) running task {index}")


def _serve(connection, parent_pid: int, mask, inherited) -> None:
    """A worker's loop: run what arrives, send back ("ok", result) or ("error", exc, tb)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the CLI's handler inherited by fork
    _die_with_parent(parent_pid)
    signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    for other in inherited:
        other.close()
    while True:
        try:
            data = connection.recv_bytes()
        except (EOFError, OSError):
            return
        try:
            function, task = pickle.loads(data)
            outcome = ("ok", function(*task))
            payload = pickle.dumps(outcome, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:
            payload = _error_payload(exc)
        try:
            connection.send_bytes(payload)
        except (EOFError, OSError):
            return


def _error_payload(exc: Exception) -> bytes:
    text = "".join(traceback.format_exception(exc))
    try:
        payload = pickle.dumps(("error", exc, text), protocol=pickle.HIGHEST_PROTOCOL)
        pickle.loads(payload)  # an exception whose constructor takes other arguments fails here
        return payload
    except Exception:
        pass
    if isinstance(exc, RigError):
        substitute: Exception = RemoteRigError(str(exc), exc.exit_code)
    else:
        substitute = RuntimeError(f"{type(exc).__name__}: {exc}")
    return pickle.dumps(("error", substitute, text), protocol=pickle.HIGHEST_PROTOCOL)


def _die_with_parent(parent_pid: int) -> None:
    """Ask Linux to send SIGTERM when the parent dies; exit now if it already has."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
    if os.getppid() != parent_pid:
        os._exit(1)


__all__ = [
    "JOBS_ENV",
    "PARALLEL_MIN_WORK",
    "RemoteRigError",
    "Workers",
    "blas_single_threaded",
    "cores",
    "shared",
    "worker_count",
]
