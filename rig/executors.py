"""Parallel work behind one `concurrent.futures.Executor` interface: local worker
processes, or a Dask cluster.

- `local_pool(count, shared)`: a `concurrent.futures.ProcessPoolExecutor` on the
  ``fork`` context (the workers share this process's loaded modules and compiled plant,
  and ``shared``, read back in a worker with `shared()`, without pickling it). Its
  initializer makes each worker ignore SIGINT (Ctrl-C is the parent's to handle), die on
  SIGTERM, and die with its parent (PR_SET_PDEATHSIG), so none is left behind.
- `dask_executor(address)`: `dask.distributed.Client(address).get_executor()`, the same
  interface on a cluster (the optional extra ``rig[dask]``).
- `submit(executor, function, *args)`: ``function(*args)`` on the executor through
  `call`, which sends an exception back as a value, so that one the parent could not
  unpickle (a `RigError` whose constructor takes other arguments) cannot break the pool;
  `result(future)` re-raises it in the parent, the same type with the same message, the
  worker's traceback attached as its cause (`RemoteTraceback`). One that cannot be sent
  whole arrives as a `RemoteRigError` (same message and exit code) or a RuntimeError
  naming its type.
- `ordered_map(executor, function, tasks, order)`: every task, handed out in ``order``
  (e.g. longest first), results yielded in the tasks' own order.
- `terminate(executor)`: stop a local pool now (running tasks included) and wait for its
  workers; a Dask executor's tasks are cancelled.

`single_blas_thread` limits NumPy's OpenBLAS to one thread, as rig.cli does before NumPy
is loaded; batch tasks call it first: idle BLAS threads spin a second core, and a
threaded BLAS sums long vectors in another order, so a fit on a Dask worker (which does
not inherit rig.cli's setting) would differ from the local pool's in the last digits.

Why ProcessPoolExecutor and no home-made pool: measured side by side on the diagnose
benchmark and on real recordings (`rig.diagnose.pool`'s docstring, README), the same
results to the last bit, the speed within about 10% either way.

Failure modes: a worker that dies (killed, crashed) raises
`concurrent.futures.process.BrokenProcessPool` (a RuntimeError) for its task;
`UsageError` for a Dask scheduler that cannot be reached or dask not installed.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import traceback
import warnings
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

if TYPE_CHECKING:  # multiprocessing and concurrent.futures are imported where a pool is made
    from concurrent.futures import Executor, Future, ProcessPoolExecutor

from rig.errors import RigError, UsageError

_SHARED: Any = None
_TERMINATE_WAIT_S = 2.0
DASK_CONNECT_TIMEOUT_S = 10.0
"""How long `dask_executor` waits for the scheduler before giving up."""


def cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def can_fork() -> bool:
    """Whether `local_pool` can work here (Linux with the fork start method)."""
    from multiprocessing import get_all_start_methods

    return sys.platform.startswith("linux") and "fork" in get_all_start_methods()


def shared() -> Any:
    """In a `local_pool` worker: the object the pool was started with."""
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


def os_threads() -> int:
    """Threads this process runs as the OS counts them (Python's and native, e.g. BLAS)."""
    try:
        with open("/proc/self/status") as status:
            return next(int(line.split()[1]) for line in status if line.startswith("Threads:"))
    except (OSError, StopIteration, ValueError):
        return 2  # unknown: assume others


def batch_context(preload: Sequence[str] = ()):
    """How a batch starts its workers: fork while this process runs one thread (as
    `rig.cli` does, OpenBLAS on one thread: no other thread can hold a lock the child
    would inherit), else from a clean single-threaded server (forkserver, with
    ``preload`` imported there once; slower to start, see the README's batch section).
    A batch shares nothing at the fork."""
    from multiprocessing import get_all_start_methods, get_context

    methods = get_all_start_methods()
    if "fork" in methods and os_threads() == 1:
        return get_context("fork")
    context = get_context("forkserver")
    context.set_forkserver_preload(list(preload))
    return context


def local_pool(count: int, shared_object: Any = None, *, context=None) -> ProcessPoolExecutor:
    """``count`` worker processes started now, forked from this one (see the module
    docstring) unless ``context`` (a multiprocessing context) says otherwise; only forked
    workers see ``shared_object``.

    Raises OSError when no process can be had (a process limit, memory)."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    global _SHARED
    context = context or get_context("fork")
    forked = context.get_start_method() == "fork"
    for stream in (sys.stdout, sys.stderr):  # else a worker could write pending output again
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):
            pass
    masked = {signal.SIGINT, signal.SIGTERM}
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, masked)  # no signal between fork and the worker's handlers
    _SHARED = shared_object
    executor = None
    try:
        executor = ProcessPoolExecutor(
            max_workers=count,
            mp_context=context,
            initializer=_start_worker,
            initargs=(os.getpid() if forked else None, old_mask),
        )
        # The fork context starts every worker at the first submit. Python 3.12 warns on
        # fork() in a process with other threads, as a lock one of them holds stays held in
        # the child. A worker takes none: it runs only module-level tasks (NumPy and the
        # compiled plant on the data it was forked with; no logging, printing or rig link),
        # stdio is flushed above, CPython holds the import lock across the fork, glibc
        # resets malloc's locks and OpenBLAS its thread pool in the child (pthread_atfork).
        # The CLI forks with one thread anyway; others appear in library use and tests.
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", r".*use of fork\(\) may lead to deadlocks", DeprecationWarning)
            executor.submit(int)
    except BaseException:
        if executor is not None:
            terminate(executor)
        raise
    finally:
        _SHARED = None
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)  # a Ctrl-C meanwhile is raised here
    return executor


def _start_worker(parent_pid: int | None, mask) -> None:
    from rig import threads

    threads.limit(1)  # the pool keeps every core busy already: one thread per worker's fits
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the CLI's handler inherited by fork
    _die_with_parent(parent_pid)
    signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def _die_with_parent(parent_pid: int | None) -> None:
    """Ask Linux to send SIGTERM when the parent dies; exit now if it already has (a
    forked worker: ``parent_pid``; a fork server's dies with the server, which watches
    its own parent)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)


def dask_executor(address: str, timeout_s: float | None = None):
    """(client, executor) for the Dask scheduler at ``address`` ("tcp://host:8786", or a
    `LocalCluster`'s address). Close the client when done. UsageError (one line) when dask
    is not installed or the scheduler does not answer."""
    try:
        from distributed import Client
    except ImportError:
        raise UsageError(
            "--scheduler needs dask.distributed, an optional extra: pip install 'rig[dask]'"
        ) from None
    timeout_s = DASK_CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
    endpoint = scheduler_endpoint(address)
    if endpoint is not None:
        _probe_scheduler(address, endpoint, timeout_s)
    try:
        client = Client(address, timeout=timeout_s)
    except (OSError, TimeoutError) as exc:
        raise UsageError(
            f"--scheduler {address}: no Dask scheduler answers there within {timeout_s:g} s ({exc}): "
            "is `dask scheduler` running and the address right?"
        ) from None
    except Exception as exc:  # dask's own errors on an address it cannot use
        raise UsageError(f"--scheduler {address}: Dask cannot connect there ({type(exc).__name__}: {exc})") from None
    return client, client.get_executor()


_SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")


def scheduler_endpoint(address: str) -> tuple[str, int] | None:
    """(host, port) of a ``tcp://HOST:PORT`` (or bare ``HOST:PORT``) scheduler address, None
    for the other schemes Dask speaks; UsageError (one line) for an address that is none."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme not in _SCHEMES:
        raise UsageError(f"--scheduler {address}: expected tcp://HOST:PORT (a Dask scheduler's address), not the scheme {scheme}://")
    if scheme != "tcp":
        return None
    host, colon, port = rest.rpartition(":")
    host = host.strip("[]")
    if not colon or not host or not port.isascii() or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--scheduler {address}: expected tcp://HOST:PORT with a port from 1 to 65535 (dask scheduler prints its address)")
    return host, int(port)


def _probe_scheduler(address: str, endpoint: tuple[str, int], timeout_s: float) -> None:
    """A Dask scheduler speaks first (its handshake) as soon as a connection is made: a port
    that refuses, or accepts and stays silent (another server), is a UsageError within
    ``timeout_s`` instead of a wait that Dask does not bound."""
    import socket

    try:
        with socket.create_connection(endpoint, timeout=timeout_s) as connection:
            connection.settimeout(timeout_s)
            first = connection.recv(1)
    except (OSError, TimeoutError) as exc:
        raise UsageError(
            f"--scheduler {address}: no Dask scheduler answers there within {timeout_s:g} s ({exc}): "
            "is `dask scheduler` running and the address right?"
        ) from None
    if not first:
        raise UsageError(f"--scheduler {address}: something there closed the connection at once: not a Dask scheduler?")


_OPENBLAS_NAMES = (
    "scipy_openblas{}_num_threads64_",
    "scipy_openblas{}_num_threads",
    "openblas{}_num_threads64_",
    "openblas{}_num_threads",
)


def openblas_libraries() -> list[tuple[Callable[[], int], Callable[[int], None] | None]]:
    """(get threads, set threads) of every OpenBLAS loaded in this process (Linux: found in
    /proc/self/maps and asked through ctypes, under 1 ms; empty elsewhere)."""
    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line.lower()}
        import ctypes
    except (OSError, ImportError):
        return []
    found = []
    for path in sorted(p for p in paths if p.startswith("/")):
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _OPENBLAS_NAMES:
            getter = getattr(library, name.format("_get"), None)
            if getter is not None:
                getter.restype = ctypes.c_int
                setter = getattr(library, name.format("_set"), None)
                if setter is not None:
                    setter.argtypes = [ctypes.c_int]
                    setter.restype = None
                found.append((getter, setter))
                break
    return found


def single_blas_thread() -> None:
    """Limit every OpenBLAS loaded in this process to one thread (see the module
    docstring); batch tasks call it first."""
    for getter, setter in openblas_libraries():
        if setter is not None and getter() != 1:
            setter(1)


def call(function: Callable, args: tuple) -> tuple:
    """In a worker: ("ok", function(*args)) or ("error", exception, its traceback text),
    the exception replaced by one that survives pickling both ways if it would not."""
    try:
        return ("ok", function(*args))
    except Exception as exc:  # noqa: BLE001 - sent back and raised in the parent
        return ("error", _sendable(exc), "".join(traceback.format_exception(exc)))


def _sendable(exc: Exception) -> Exception:
    import pickle

    try:
        pickle.loads(pickle.dumps(exc, protocol=pickle.HIGHEST_PROTOCOL))
        return exc
    except Exception:  # noqa: BLE001 - a constructor that takes other arguments fails here
        pass
    if isinstance(exc, RigError):
        return RemoteRigError(str(exc), exc.exit_code)
    return RuntimeError(f"{type(exc).__name__}: {exc}")


def submit(executor: Executor, function: Callable, *args) -> Future:
    """``function(*args)`` on ``executor`` (read it back with `result`)."""
    return executor.submit(call, function, args)


def result(future: Future) -> Any:
    """The value of a `submit` future, or its exception re-raised here (module docstring)."""
    outcome = future.result()
    if outcome[0] == "ok":
        return outcome[1]
    _kind, error, text = outcome
    raise error from RemoteTraceback(text)


def ordered_map(
    executor: Executor,
    function: Callable,
    tasks: Sequence[tuple],
    order: Sequence[int] | None = None,
    cut_short: Callable[[], None] | None = None,
) -> Iterator[Any]:
    """``function(*task)`` for each task, handed out in ``order`` (indices of ``tasks``;
    default as given), yielded in the tasks' order. An exception of a task is raised when
    its turn to be yielded comes. Left with tasks still unfinished (that error, Ctrl-C,
    the caller stopped), ``cut_short`` is called (default: `terminate` the executor),
    since their results would be stale."""
    pending = list(range(len(tasks)) if order is None else order)
    if sorted(pending) != list(range(len(tasks))):
        raise ValueError("order must be a permutation of the task indices")
    futures: dict[int, Future] = {}
    try:
        for index in pending:
            futures[index] = submit(executor, function, *tasks[index])
        for index in range(len(tasks)):
            yield result(futures[index])
    finally:
        if len(futures) < len(tasks) or not all(f.done() for f in futures.values()):
            (cut_short or (lambda: terminate(executor)))()


def terminate(executor: Executor) -> None:
    """Stop ``executor`` now: a local pool's workers are terminated (SIGKILL after
    `_TERMINATE_WAIT_S`) and waited for; a Dask executor's tasks are cancelled."""
    from concurrent.futures import ProcessPoolExecutor

    if not isinstance(executor, ProcessPoolExecutor):
        executor.shutdown(wait=False)  # dask's ClientExecutor cancels its futures
        return
    # The pool's own processes and manager thread (ProcessPoolExecutor has no public way
    # to stop running tasks before Python 3.14): the workers go first, then shutdown
    # lets the manager thread see them gone and waits for it, so no thread of the pool
    # is left to touch its pipes while the interpreter exits. A worker killed halfway
    # through sending its result would leave the manager thread waiting for the rest of
    # that message forever (and shutdown, and the interpreter's exit, waiting for it):
    # the workers are killed while this process holds the result pipe's write lock, so
    # none is in the middle of a send.
    processes = list((getattr(executor, "_processes", None) or {}).values())
    with _result_pipe_quiet(executor):
        for process in processes:
            if process.exitcode is None:
                process.terminate()
        for process in processes:
            process.join(_TERMINATE_WAIT_S)
            if process.exitcode is None:  # pragma: no cover - SIGTERM is not ignored
                process.kill()
                process.join()
    executor.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def _result_pipe_quiet(executor: ProcessPoolExecutor):
    """Hold the write lock of the pool's result pipe (the lock every worker takes to send a
    result), waiting at most `_TERMINATE_WAIT_S` for a send under way to end."""
    lock = getattr(getattr(executor, "_result_queue", None), "_wlock", None)
    held = lock is not None and lock.acquire(timeout=_TERMINATE_WAIT_S)
    try:
        yield
    finally:
        if held:
            lock.release()


__all__ = [
    "RemoteRigError",
    "RemoteTraceback",
    "batch_context",
    "call",
    "can_fork",
    "cores",
    "dask_executor",
    "local_pool",
    "openblas_libraries",
    "os_threads",
    "ordered_map",
    "result",
    "shared",
    "single_blas_thread",
    "submit",
    "terminate",
]
