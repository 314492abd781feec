"""rig.threads: calls run at once on helper threads, results and errors as a loop's."""

from __future__ import annotations

import os
import sys
import threading
import time

import numpy as np
import pytest

from rig import plant, threads
from rig.synthetic import base_plant


def test_results_come_back_in_the_calls_order_whatever_order_they_ran_in():
    ran = []

    def call(i):
        def run():
            ran.append(i)
            return i * i

        return run

    assert threads.run([call(i) for i in range(6)], 1, order=[5, 3, 1, 0, 2, 4]) == [0, 1, 4, 9, 16, 25]
    assert ran == [5, 3, 1, 0, 2, 4]  # one thread: started exactly in the order given
    assert threads.run([call(i) for i in range(6)], 3) == [0, 1, 4, 9, 16, 25]


def test_calls_run_at_once_on_as_many_threads_as_asked():
    meet = threading.Barrier(3, timeout=10)  # each call waits for the other two: a loop would time out
    seen = threads.run([lambda: (meet.wait(), threading.get_ident())[1] for _ in range(3)], 3)
    assert len(set(seen)) == 3 and threading.get_ident() in seen  # the caller is one of them
    assert threads.active() == 0


def test_an_error_is_the_first_in_list_order_raised_once_the_started_calls_are_over():
    finished = []

    def slow_ok():
        time.sleep(0.2)
        finished.append("slow")

    def fails(what):
        def run():
            raise ValueError(what)

        return run

    first = ValueError("first")

    def raise_first():
        raise first

    with pytest.raises(ValueError) as caught:
        threads.run([slow_ok, raise_first, fails("second")], 3)
    assert caught.value is first  # the same object, with the traceback of where it was raised
    assert any(entry.name == "raise_first" for entry in caught.traceback)
    assert finished == ["slow"]  # the caller did not leave while a call still ran
    assert threads.active() == 0


def test_a_bad_order_is_refused():
    with pytest.raises(ValueError, match="permutation"):
        threads.run([lambda: 1, lambda: 2], 2, order=[0, 0])


def test_a_stopped_caller_leaves_at_once_and_the_helpers_give_up():
    started = threading.Event()
    gave_up = threading.Event()

    def long_work():
        started.set()
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                threads.check_stop()
            except threads.Cancelled:
                gave_up.set()
                raise
            time.sleep(0.005)

    def interrupted():
        started.wait(10)
        raise KeyboardInterrupt

    begun = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        threads.run([interrupted, long_work, long_work], 2)
    assert time.monotonic() - begun < 5  # not the 20 s the helper's call would take
    assert gave_up.wait(5)
    deadline = time.monotonic() + 5
    while threads.active() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert threads.active() == 0
    threads.check_stop()  # outside a helper: never raises


def test_default_threads_follow_the_cores_the_limit_and_the_plant(monkeypatch):
    monkeypatch.setattr(plant, "SIMULATIONS_RELEASE_GIL", True)
    monkeypatch.setattr(threads, "cores", lambda: 4)
    assert threads.default_threads() == 4
    threads.limit(1)
    try:
        assert threads.default_threads() == 1
    finally:
        threads.limit(None)
    assert threads.default_threads() == 4
    assert threads.run([threads.default_threads], 2) == [4]  # a call may share out its own work
    nested = threads.run([lambda: threads.run([threads.default_threads], 2)], 2)
    assert nested == [[1]]  # but not a third level
    monkeypatch.setattr(plant, "SIMULATIONS_RELEASE_GIL", False)  # threads would only take turns
    assert threads.default_threads() == 1
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError):
            threads.limit(bad)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_a_forked_child_starts_helpers_of_its_own():
    threads.run([lambda: None, lambda: None], 2)  # helpers exist in this process now
    pid = os.fork()
    if pid == 0:  # the child: the parent's helper threads did not come along
        try:
            meet = threading.Barrier(2, timeout=10)
            threads.run([meet.wait, meet.wait], 2)
            code = 0
        except BaseException:  # noqa: BLE001 - reported as the exit status
            code = 1
        os._exit(code)
    _pid, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


@pytest.mark.skipif(plant.BACKEND == "python", reason="the plain Python plant holds the GIL")
def test_the_compiled_simulations_let_other_threads_run_meanwhile():
    """While one thread runs a whole simulation, a Python thread keeps counting: the
    compiled code released the GIL (with it held the count would stand still)."""
    assert plant.SIMULATIONS_RELEASE_GIL
    p = base_plant(0.5).vector()
    t = np.arange(0.0, 20.0, 1e-3)
    initial = np.tile([1.0, 0.0], (4, 1))
    params = np.tile(p, (4, 1))
    plant.simulate_clamped_batch(t[:10], initial, params, 2)
    count = [0]
    done = threading.Event()

    def counting():
        while not done.is_set():
            count[0] += 1

    previous = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)
    helper = threading.Thread(target=counting)
    helper.start()
    try:
        ratios = []
        for function, args in (
            (plant.simulate_clamped_batch, (t, initial, params, 8)),
            (plant.simulate_clamped, (t, 1.0, 0.0, p, 32)),
        ):
            before = count[0]
            begun = time.perf_counter()
            function(*args)
            during = count[0] - before
            took = time.perf_counter() - begun
            before, begun = count[0], time.perf_counter()
            time.sleep(took)  # the same time with the GIL surely free: the reference rate
            ratios.append(during / max(1, count[0] - before))
    finally:
        done.set()
        helper.join()
        sys.setswitchinterval(previous)
    assert min(ratios) > 0.2, ratios  # held: the count moves only at a switch, a few per cent at most


def test_an_inner_batch_gets_the_threads_that_are_idle_and_the_waiting_caller_helps():
    """A round of two calls, one short and one that shares out four pieces of its own:
    once the short one is over, its thread (here the caller) runs pieces of the long one."""
    ran_on: dict[int, int] = {}
    gate = threading.Event()

    def piece(i):
        def run():
            if i == 0:
                gate.wait(5)  # the first piece waits until the short call is surely over
            ran_on[i] = threading.get_ident()
            time.sleep(0.05)
            return i

        return run

    def long_call():
        return threads.run([piece(i) for i in range(4)], 2)

    def short_call():
        gate.set()
        return "short"

    caller = threading.get_ident()
    assert threads.run([short_call, long_call], 2) == ["short", [0, 1, 2, 3]]
    assert len(set(ran_on.values())) == 2  # the pieces ran on two threads
    assert caller in ran_on.values()  # one of them the caller, done with its own call
    assert threads.active() == 0


def test_a_failing_piece_of_an_inner_batch_fails_its_own_call_only():
    def inner():
        return threads.run([lambda: 1, lambda: (_ for _ in ()).throw(KeyError("piece"))], 2)

    with pytest.raises(KeyError, match="piece"):
        threads.run([lambda: "fine", inner], 2)
    assert threads.run([lambda: "fine", lambda: threads.run([lambda: 1, lambda: 2], 2)], 2) == ["fine", [1, 2]]
