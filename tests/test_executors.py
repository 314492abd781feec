"""rig.executors: stopping a local pool never hangs, whatever its workers are doing."""

from __future__ import annotations

import concurrent.futures.process
import gc
import multiprocessing.queues
import os
import pathlib
import pickle
import struct
import threading
import time

import pytest

from rig import executors


def _send_a_result_slowly(flag: str, pause_s: float) -> None:
    """In a worker: send a result down the pool's result pipe as a worker does (under the
    pipe's write lock), but with a pause halfway, where a kill would cut the message."""
    result_queue = next(o for o in gc.get_objects() if isinstance(o, multiprocessing.queues.SimpleQueue))
    message = pickle.dumps(concurrent.futures.process._ResultItem(-1, result=bytes(100_000)))
    frame = struct.pack("!i", len(message)) + message
    with result_queue._wlock:
        os.write(result_queue._writer.fileno(), frame[:1000])
        pathlib.Path(flag).touch()
        time.sleep(pause_s)
        view = memoryview(frame)[1000:]
        while view:
            view = view[os.write(result_queue._writer.fileno(), view):]


def _terminate_within(executor, timeout_s: float) -> bool:
    done = threading.Event()

    def stop():
        executors.terminate(executor)
        done.set()

    threading.Thread(target=stop, daemon=True).start()
    return done.wait(timeout_s)


def test_terminate_while_a_worker_is_halfway_through_sending_a_result_does_not_hang(tmp_path):
    executor = executors.local_pool(2)
    flag = tmp_path / "half-sent"
    future = executor.submit(_send_a_result_slowly, str(flag), 0.5)
    deadline = time.monotonic() + 30.0
    while not flag.exists():
        assert time.monotonic() < deadline and not future.done(), "the worker never started sending"
        time.sleep(0.005)
    assert _terminate_within(executor, 20.0), "terminate hung: the worker was killed halfway through its message"
    assert all(p.exitcode is not None for p in (executor._processes or {}).values())


def test_terminate_stops_long_tasks_at_once():
    executor = executors.local_pool(2)
    futures = [executors.submit(executor, time.sleep, 60.0) for _ in range(3)]
    time.sleep(0.2)
    assert _terminate_within(executor, 30.0), "terminate waited for tasks of 60 s"
    assert all(f.done() for f in futures)


def test_a_pool_stopped_by_terminate_takes_no_more_tasks():
    executor = executors.local_pool(1)
    executors.terminate(executor)
    with pytest.raises(RuntimeError):
        executors.submit(executor, time.sleep, 0.0)
