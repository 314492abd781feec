"""Batch analysis: one function over many recordings, on one executor interface.

`expand_inputs` turns command-line arguments (files, folders searched recursively for
``.csv``/``.mcap`` recordings, glob patterns) into a list of recordings. `open_executor`
gives the executor a batch runs on: a local pool of worker processes
(`rig.executors.local_pool`, one per core by default, none for a single task; forked, or
from a fork server when this process runs other threads: `rig.executors.batch_context`), or the
Dask cluster at ``scheduler`` (`rig.executors.dask_executor`, the optional extra
``rig[dask]``; the recordings and output folders must then be visible to its workers, as
on a shared file system). `run_batch` runs a module-level function over the tasks on it:
results come back in the tasks' order, each failure as a `Failure` (the batch goes on),
``on_result`` is called as each task finishes (so a history database keeps what was done
when the batch is interrupted), and ``progress`` gets (done, total, failed).

`skip_by_kind` leaves out, before the batch runs, what is by its kind not a free
vibration (drive steps, balance logs: `rig.records.not_a_free_vibration`), and
`report_skipped` names each with the reason; a skip is not a failure.

Every task first limits OpenBLAS to one thread (`rig.executors.single_blas_thread`), so
the local pool and a Dask worker compute the same numbers to the last bit.

A local worker that dies (killed, out of memory, a crash in compiled code) breaks the
pool: the tasks it took with it are run again on a fresh pool, and those lost a second
time one at a time, so only the recording that kills its worker fails
("the worker process died").

Failure modes: `UsageError` for an argument that names nothing (no such file, an empty
folder, a glob without matches) and for a scheduler that cannot be reached; Ctrl-C and
SIGTERM terminate the workers (local) or cancel the tasks (Dask) and propagate.
"""

from __future__ import annotations

import glob
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

if TYPE_CHECKING:  # concurrent.futures is imported where a batch runs: one file needs none of it
    from concurrent.futures import Executor

from rig import executors, threads
from rig.errors import RigError, UsageError

_PRELOAD = ("rig.batch", "rig.identify.models", "rig.records")
"""What a fork server imports once for its workers (when workers cannot be forked here)."""

RECORDING_SUFFIXES = (".csv", ".mcap")
"""What a folder argument contributes: the files with these suffixes, at any depth."""


@dataclass(frozen=True)
class Failure:
    """A task that failed: the recording, the one-line message, the exit code it would
    have had alone, and the worker's traceback when it was a bug (not a `RigError`)."""

    source: str
    message: str
    exit_code: int
    traceback: str = ""


def expand_inputs(arguments: Sequence[str]) -> list[Path]:
    """The recordings named by ``arguments`` (files, folders, glob patterns), each once,
    in the order given (a folder's and a pattern's files sorted)."""
    found: list[Path] = []
    for argument in arguments:
        if glob.has_magic(argument):
            matches = [Path(m) for m in sorted(glob.glob(argument, recursive=True))]
            files = [p for m in matches for p in (_folder(m) if m.is_dir() else [m])]
            if not files:
                raise UsageError(f"{argument}: no recording matches this pattern")
        elif Path(argument).is_dir():
            files = _folder(Path(argument))
            if not files:
                raise UsageError(
                    f"{argument}: a folder without recordings (no {' or '.join(RECORDING_SUFFIXES)} files in it)"
                )
        elif Path(argument).exists():
            files = [Path(argument)]
        else:
            raise UsageError(f"{argument}: no such recording (no file or folder of that name)")
        found.extend(files)
    return list(dict.fromkeys(found))


def is_batch(arguments: Sequence[str], paths: Sequence) -> bool:
    """Whether ``arguments`` (expanded to ``paths``) are a batch: several recordings, or a
    folder or pattern (which may stand for one today and more tomorrow)."""
    return len(paths) > 1 or any(glob.has_magic(a) or Path(a).is_dir() for a in arguments)


def skip_by_kind(paths: Sequence[str], why: Callable[[str], str | None] | None = None) -> tuple[list[str], list[tuple[str, str]]]:
    """(the recordings of ``paths`` to analyse, [(recording, why it is skipped)]): a batch
    skips what is, by its kind, not a free vibration (``why``, by default
    `rig.records.not_a_free_vibration`: drive steps, balance logs, drive data). A
    damaged or cut-off recording is not skipped: it stays a failure of the batch."""
    if why is None:
        from rig.records import not_a_free_vibration as why
    kept: list[str] = []
    skipped: list[tuple[str, str]] = []
    for path in paths:
        reason = why(path)
        if reason is None:
            kept.append(path)
        else:
            skipped.append((path, reason))
    return kept, skipped


def report_skipped(label: str, skipped: Sequence[tuple[str, str]], stream=None) -> None:
    """One line per skipped recording on stderr: ``rig LABEL: skipped FILE: REASON``."""
    stream = stream or sys.stderr
    for path, reason in skipped:
        stream.write(f"rig {label}: skipped {path}: {reason}\n")
    stream.flush()


def _folder(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in RECORDING_SUFFIXES and p.is_file())


def output_names(paths: Sequence[Path]) -> list[str]:
    """A name per recording for the files written about it: its stem, with -2, -3, ...
    for later recordings of the same stem."""
    taken = {Path(path).stem for path in paths}  # a later free-2.csv keeps its own name
    seen: dict[str, int] = {}
    names: list[str] = []
    for path in paths:
        stem = Path(path).stem
        seen[stem] = seen.get(stem, 0) + 1
        name = stem
        if seen[stem] > 1:
            number = seen[stem]
            while f"{stem}-{number}" in taken or f"{stem}-{number}" in names:
                number += 1
            name = f"{stem}-{number}"
        names.append(name)
    return names


@contextmanager
def open_executor(tasks: int, *, scheduler: str | None = None, jobs: int | None = None) -> Iterator[Executor | None]:
    """The executor for ``tasks`` tasks: Dask's at ``scheduler``, else a local pool of
    ``jobs`` (default: the cores) worker processes, or None (run here) for one task, one
    job, or where processes cannot be forked."""
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise UsageError(f"--jobs must be a positive whole number, got {jobs!r}")
    if scheduler:
        client, executor = executors.dask_executor(scheduler)
        try:
            yield executor
        finally:
            client.close()
        return
    count = min(jobs or executors.cores(), tasks)
    if count <= 1 or not executors.can_fork():
        yield None
        return
    executor = executors.local_pool(count, context=executors.batch_context(_PRELOAD))
    try:
        yield executor
    except BaseException:
        executors.terminate(executor)
        raise
    executor.shutdown(wait=True)


def _task(function: Callable, args: tuple) -> Any:
    """What a worker runs: one BLAS thread (and, off the main thread, as on a Dask worker,
    one thread for its fits: `rig.threads`), then ``function(*args)``."""
    executors.single_blas_thread()
    if threading.current_thread() is not threading.main_thread():
        threads.limit(1)
    return function(*args)


def _failure(source: str, error: BaseException, text: str = "") -> Failure:
    if isinstance(error, RigError):
        return Failure(source, str(error), error.exit_code)
    return Failure(source, f"{type(error).__name__}: {error} (a bug in rig: please report it)", 1, text)


def _outcome(source: str, outcome: tuple) -> Any:
    if outcome[0] == "ok":
        return outcome[1]
    _kind, error, text = outcome
    return _failure(source, error, text)


def run_batch(
    function: Callable,
    tasks: Sequence[tuple],
    sources: Sequence[str],
    executor: Executor | None,
    *,
    on_result: Callable[[int, Any], None] | None = None,
    progress: Callable[[int, int, int], None] | None = None,
) -> list[Any]:
    """``function(*task)`` for every task (see the module docstring): a list in the tasks'
    order of the values, or `Failure` for those that failed. ``sources`` names each
    task's recording (for the failure lines)."""
    results: list[Any] = [None] * len(tasks)
    state = {"done": 0, "failed": 0}

    def finished(index: int, value: Any) -> None:
        results[index] = value
        state["done"] += 1
        state["failed"] += isinstance(value, Failure)
        if on_result is not None:
            on_result(index, value)
        if progress is not None:
            progress(state["done"], len(tasks), state["failed"])

    if executor is None:
        for index, args in enumerate(tasks):
            finished(index, _outcome(sources[index], executors.call(_task, (function, args))))
        return results
    lost = _round(function, tasks, sources, executor, range(len(tasks)), finished)
    if lost:
        lost = _rerun_lost(function, tasks, sources, lost, finished, alone=False)
    if lost:
        _rerun_lost(function, tasks, sources, lost, finished, alone=True)
    return results


def _round(function, tasks, sources, executor, indices, finished) -> list[int]:
    """One pass over ``indices`` on ``executor``; the indices lost to a broken pool."""
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    futures = {}
    lost: list[int] = []
    try:
        for index in indices:
            futures[executors.submit(executor, _task, function, tasks[index])] = index
        for future in as_completed(futures):
            index = futures[future]
            try:
                outcome = future.result()
            except BrokenProcessPool:
                lost.append(index)
                continue
            except Exception as exc:  # noqa: BLE001 - e.g. dask's KilledWorker: this task failed
                finished(index, _failure(sources[index], exc))
                continue
            finished(index, _outcome(sources[index], outcome))
    except BaseException:
        executors.terminate(executor)
        raise
    return sorted(lost)


def _rerun_lost(function, tasks, sources, lost, finished, alone: bool) -> list[int]:
    """Run ``lost`` again on a fresh local pool (``alone``: one pool of one worker per
    task, so that only the one that kills its worker fails). The indices still lost."""
    if not alone:
        fresh = executors.local_pool(min(executors.cores(), len(lost)), context=executors.batch_context(_PRELOAD))
        try:
            again = _round(function, tasks, sources, fresh, lost, finished)
        finally:
            executors.terminate(fresh)
        return again
    for index in lost:
        single = executors.local_pool(1, context=executors.batch_context(_PRELOAD))
        try:
            if _round(function, tasks, sources, single, [index], finished):
                finished(index, Failure(sources[index], "the worker process died (killed or crashed)", 1))
        finally:
            executors.terminate(single)
    return []


class ProgressBar:
    """A progress bar on the `rig.console.Console` line, at a terminal only:
    ``rig identify: [#######.......] 412/1000, 3 failed, 12.3/s, 48 s left``."""

    WIDTH = 24

    def __init__(self, label: str, stream=None):
        from rig.console import Console

        self.console = Console(prefix=f"rig {label}: ", stream=stream)
        self.started = time.monotonic()

    def __call__(self, done: int, total: int, failed: int) -> None:
        elapsed = max(time.monotonic() - self.started, 1e-9)
        filled = int(self.WIDTH * done / max(total, 1))
        rate = done / elapsed
        text = f"[{'#' * filled}{'.' * (self.WIDTH - filled)}] {done}/{total}"
        text += (f", {failed} failed" if failed else "") + f", {rate:.3g}/s"
        if done < total and rate > 0:
            text += f", {(total - done) / rate:.0f} s left"
        self.console.progress(text, 0.0 if done == total else 0.1)

    def done(self) -> None:
        self.console.done()


def report_counts(label: str, done: str, results: Sequence[Any], skipped: int, stream=None) -> None:
    """The batch's closing line on stderr when anything failed or was skipped:
    ``rig identify: 4 identified, 2 failed, 2 skipped (not free vibrations)``."""
    failed = sum(isinstance(r, Failure) for r in results)
    if failed or skipped:
        (stream or sys.stderr).write(
            f"rig {label}: {len(results) - failed} {done}, {failed} failed, {skipped} skipped (not free vibrations)\n"
        )


def report_failures(label: str, results: Sequence[Any], stream=None) -> int:
    """One line per `Failure` on stderr (``rig LABEL: error: FILE: ...``, the prefix of
    every error; a bug's traceback after its line); the exit code
    of the batch: 0 if none failed, else the largest exit code among the failures."""
    stream = stream or sys.stderr
    codes = []
    for item in results:
        if isinstance(item, Failure):
            named = item.message if item.source in item.message else f"{item.source}: {item.message}"
            stream.write(f"rig {label}: error: {named}\n")
            if item.traceback:
                stream.write(item.traceback)
            codes.append(item.exit_code)
    return max(codes) if codes else 0


__all__ = [
    "RECORDING_SUFFIXES",
    "Failure",
    "ProgressBar",
    "expand_inputs",
    "is_batch",
    "open_executor",
    "output_names",
    "report_counts",
    "report_failures",
    "report_skipped",
    "run_batch",
    "skip_by_kind",
]
