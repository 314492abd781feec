"""The workflow's candidate fits on worker processes (rig.diagnose.pool): the same
diagnosis to the last bit as the serial run, the same progress lines, the same errors,
and no worker left behind by Ctrl-C, SIGTERM or a killed parent."""

from __future__ import annotations

import dataclasses
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rig import cli, threads
from rig.diagnose import diagnose, pool, workflow
from rig.errors import ModelError, RigError, UsageError
from rig.identify.fit import fit_output_error, substeps_for
from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects

ROOT = Path(__file__).resolve().parents[2]


def _two_effects():
    params = with_effects(base_plant(0.5), "torque_bias", "coulomb")
    return hidden_effect_record(params, rate_hz=500, duration_s=8, theta0_rad=1.3, noise_rad=3e-4, seed=9), {}


def _ambiguous_rivals():
    # Every rival of the leader is refined (in parallel: at once), and the stop rule
    # names nothing (see test_workflow).
    params = with_effects(base_plant(0.6, viscous_per_s=0.05), "stribeck", scale=0.7)
    record = hidden_effect_record(params, rate_hz=200, duration_s=15, theta0_rad=0.3, noise_rad=3e-4, seed=1)
    return record, {"model": "coulomb"}


def _assert_identical(a, b, path="diagnosis"):
    """Equal to the last bit: floats and arrays compared by their bytes."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            if f.name != "elapsed_s":
                _assert_identical(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, path
        assert a.tobytes() == b.tobytes(), path
    elif isinstance(a, float):
        assert isinstance(b, float) and struct.pack("<d", a) == struct.pack("<d", b), (path, a, b)
    elif isinstance(a, dict):
        assert list(a) == list(b), path
        for key in a:
            _assert_identical(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_identical(x, y, f"{path}[{i}]")
    elif callable(a):
        assert a is b, path
    else:
        assert type(a) is type(b) and a == b, (path, a, b)


@pytest.fixture
def counted_pools(monkeypatch):
    """The thread counts of the rounds of candidate fits shared out (so a parallel run is
    known to be one)."""
    started = []
    real = pool.map_fits

    def counted(function, tasks, order, count):
        started.append(count)
        return real(function, tasks, order, count)

    monkeypatch.setattr(pool, "map_fits", counted)
    return started


needs_threads = pytest.mark.skipif(
    not pool.simulations_release_gil(), reason="the plant's simulations hold the GIL here (RIG_NO_JIT or no compiler)"
)


@needs_threads
@pytest.mark.parametrize("make", [_two_effects, _ambiguous_rivals], ids=["two-effects", "ambiguous-rivals"])
def test_two_threads_give_the_serial_diagnosis_exactly(make, counted_pools):
    record, options = make()
    said = {1: [], 2: []}
    serial = diagnose(record, jobs=1, progress=said[1].append, **options)
    assert counted_pools == []
    parallel = diagnose(record, jobs=2, progress=said[2].append, **options)
    assert counted_pools and set(counted_pools) == {2}
    _assert_identical(serial, parallel)
    assert said[1] == said[2]
    assert serial.to_json() == parallel.to_json()
    assert serial.steps or serial.stop_reason.startswith("ambiguous between")


@needs_threads
def test_no_thread_to_be_had_means_the_same_fits_here(monkeypatch):
    record, _options = _two_effects()
    serial = diagnose(record, jobs=1)

    def refuse(self):
        raise RuntimeError("can't start new thread")

    monkeypatch.setattr(threads, "_pool", threads._Pool())  # no helper started yet, and none can be
    monkeypatch.setattr(threads.threading.Thread, "start", refuse)
    _assert_identical(serial, diagnose(record, jobs=2))


def test_a_plant_that_holds_the_gil_fits_serially_whatever_is_asked(monkeypatch):
    monkeypatch.setattr(pool, "simulations_release_gil", lambda: False)
    assert pool.worker_count(2, pool.PARALLEL_MIN_WORK) == 1
    assert pool.worker_count(None, 10 * pool.PARALLEL_MIN_WORK) == 1


def _fail_on(term, exc_factory):
    real = workflow.fit_output_error

    def fit(t, alpha, free_terms, *args, **kwargs):
        if term in free_terms:
            raise exc_factory()
        return real(t, alpha, free_terms, *args, **kwargs)

    return fit


@needs_threads
def test_a_candidate_fit_failing_on_a_thread_is_reported_as_in_a_serial_run(monkeypatch, counted_pools):
    record, _options = _two_effects()
    monkeypatch.setattr(
        workflow, "fit_output_error", _fail_on("quadratic_drag", lambda: ModelError("the simulation diverged (test)"))
    )
    serial = diagnose(record, jobs=1)
    parallel = diagnose(record, jobs=2)
    assert set(counted_pools) == {2}
    _assert_identical(serial, parallel)
    failed = [c for c in parallel.steps[0].ranking if c.candidate.name == "quadratic_drag"]
    assert failed[0].fit is None and failed[0].reason == "fit failed: the simulation diverged (test)"


class _TwoArgumentError(RigError):
    """A RigError whose constructor does not take its message alone (cannot be unpickled)."""

    exit_code = 3

    def __init__(self, what, detail):
        super().__init__(f"{what}: {detail}")


@needs_threads
@pytest.mark.parametrize(
    "error",
    [lambda: UsageError("a bad candidate (test)"), lambda: _TwoArgumentError("candidate", "it broke (test)")],
    ids=["usage-error", "unpicklable-rig-error"],
)
def test_an_error_raised_on_a_thread_prints_the_same_one_line_error(error, monkeypatch, tmp_path, capsys):
    path = tmp_path / "release.csv"
    record, _options = _two_effects()
    record_to_csv(record, path)
    real = workflow._fit_candidate

    def broken(t, alpha, current, c, *args, **kwargs):
        if c.name == "cubic":
            raise error()
        return real(t, alpha, current, c, *args, **kwargs)

    monkeypatch.setattr(workflow, "_fit_candidate", broken)
    previous = signal.getsignal(signal.SIGTERM)
    outcomes = []
    try:
        for jobs in ("1", "2"):
            monkeypatch.setenv(pool.JOBS_ENV, jobs)
            code = cli.main(["diagnose", str(path), "--json"])
            captured = capsys.readouterr()
            outcomes.append((code, captured.out, captured.err))
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert outcomes[0] == outcomes[1]
    code, out, err = outcomes[0]
    assert code == error().exit_code and out == ""
    assert err == f"rig diagnose: error: {error()}\n"


@needs_threads
def test_a_bug_on_a_thread_raises_the_same_exception_with_its_own_traceback(monkeypatch):
    record, _options = _two_effects()
    monkeypatch.setattr(workflow, "fit_output_error", _fail_on("cubic", lambda: ValueError("a bug (test)")))
    with pytest.raises(ValueError, match=r"^a bug \(test\)$") as serial:
        diagnose(record, jobs=1)
    with pytest.raises(ValueError, match=r"^a bug \(test\)$") as parallel:
        diagnose(record, jobs=2)
    assert serial.value.__cause__ is None and parallel.value.__cause__ is None
    frames = [entry.name for entry in parallel.traceback]
    assert "_fit_candidate" in frames and "fit" in frames  # where it was raised, not a copy
    assert threads.active() == 0


def test_jobs_from_the_argument_the_environment_or_the_cores(monkeypatch):
    monkeypatch.delenv(pool.JOBS_ENV, raising=False)
    for name in ("GOTO_NUM_THREADS", "OMP_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    monkeypatch.setattr(pool, "_openblas_threads", lambda: None)  # the variables decide
    monkeypatch.setattr(pool, "simulations_release_gil", lambda: True)
    monkeypatch.setattr(pool, "cores", lambda: 2)
    large, small = pool.PARALLEL_MIN_WORK, pool.PARALLEL_MIN_WORK - 1
    assert pool.worker_count(None, large) == 2
    assert pool.worker_count(None, small) == 1  # handing fits to threads would cost what they gain
    assert pool.worker_count(3, small) == 3  # asked for: done
    monkeypatch.setenv(pool.JOBS_ENV, "1")
    assert pool.worker_count(None, large) == 1
    assert pool.worker_count(2, large) == 2  # the argument wins
    monkeypatch.setenv(pool.JOBS_ENV, "auto")
    assert pool.worker_count(None, large) == 2
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")  # idle BLAS threads would spin in every worker
    assert pool.worker_count(None, large) == 1
    assert pool.worker_count(2, large) == 2
    monkeypatch.delenv("OPENBLAS_NUM_THREADS")  # NumPy's default: a thread per core
    assert pool.worker_count(None, large) == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert pool.worker_count(None, large) == 2
    monkeypatch.setattr(pool, "_openblas_threads", lambda: 2)  # the library's own answer wins
    assert pool.worker_count(None, large) == 1
    monkeypatch.setattr(pool, "_openblas_threads", lambda: 1)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    assert pool.worker_count(None, large) == 2
    monkeypatch.setattr(pool, "cores", lambda: 1)
    assert pool.worker_count(None, large) == 1
    monkeypatch.setattr(pool, "simulations_release_gil", lambda: False)
    assert pool.worker_count(2, large) == 1


def test_openblas_is_asked_how_many_threads_it_runs():
    threads = pool._openblas_threads()
    if threads is None:
        pytest.skip("no OpenBLAS that answers in this process")
    assert threads >= 1
    code = "import numpy; from rig.diagnose import pool; print(pool._openblas_threads())"
    for setting in ("1", "2"):
        env = {**os.environ, "OPENBLAS_NUM_THREADS": setting, "PYTHONPATH": str(ROOT)}
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        assert out.stdout.strip() == setting


@pytest.mark.parametrize("value", ["0", "-1", "two", "1.5"])
def test_a_bad_jobs_setting_is_a_usage_error(value, monkeypatch):
    monkeypatch.setenv(pool.JOBS_ENV, value)
    record, _options = _two_effects()
    with pytest.raises(UsageError, match=pool.JOBS_ENV):
        diagnose(record)
    monkeypatch.delenv(pool.JOBS_ENV)
    with pytest.raises(UsageError, match="jobs must be a positive whole number"):
        diagnose(record, jobs=0)


# --- stopping -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def long_csv(tmp_path_factory):
    """A recording long enough that the fits still run a second after the start."""
    path = tmp_path_factory.mktemp("data") / "long.csv"
    params = with_effects(base_plant(0.5, viscous_per_s=0.03), "coulomb", "quadratic_drag")
    record = hidden_effect_record(params, rate_hz=1000, duration_s=60, theta0_rad=1.2, noise_rad=3e-4, seed=50)
    record_to_csv(record, path)
    return path


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(x) for x in text.split()]


def _threads(pid: int) -> int:
    """How many threads process ``pid`` runs (Linux: /proc/PID/task; OpenBLAS runs one,
    as the CLI sets it, so a second is a helper of `rig.threads`)."""
    return len(list(Path(f"/proc/{pid}/task").glob("*")))


def _start(path: Path) -> tuple[subprocess.Popen, list[int]]:
    """`rig diagnose` started and caught fitting on its helper thread; (the process, any
    child processes seen meanwhile)."""
    env = {**os.environ, pool.JOBS_ENV: "2", "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "diagnose", str(path), "--json"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    children: set[int] = set()
    while _threads(process.pid) < 2:
        children.update(_children(process.pid))
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "no fit ever ran on a helper thread"
        time.sleep(0.02)
    time.sleep(0.3)  # well inside a fit
    children.update(_children(process.pid))
    return process, sorted(children)


@needs_threads
@pytest.mark.parametrize(
    "how, code, message",
    [("ctrl-c", 130, "rig: interrupted\n"), ("sigterm", 143, "rig: terminated (SIGTERM)\n")],
)
def test_ctrl_c_and_sigterm_stop_the_threaded_fits_promptly(long_csv, how, code, message):
    process, children = _start(long_csv)
    try:
        sent = time.monotonic()
        if how == "ctrl-c":
            os.killpg(process.pid, signal.SIGINT)  # the terminal's Ctrl-C goes to the whole group
        else:
            os.kill(process.pid, signal.SIGTERM)
        out, err = process.communicate(timeout=10)
        took = time.monotonic() - sent
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == code
    assert err.decode() == message  # one line: no traceback from either thread
    assert out == b""
    assert took < 8.0  # promptly: the fits left to do would take far longer (and communicate gives up at 10 s)
    assert children == []  # the fits ran on threads: no worker process to leave behind


def test_helper_threads_give_up_a_fit_whose_caller_was_stopped(monkeypatch):
    """In a library (a notebook's Ctrl-C), the helper thread stops at its next simulation
    instead of fitting on for nobody."""
    record, _options = _two_effects()
    calls = {"n": 0}
    real = workflow._fit_candidate

    def stopped_after_a_while(*args, **kwargs):
        if threading.current_thread() is threading.main_thread():
            calls["n"] += 1
            if calls["n"] == 2:
                raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(workflow, "_fit_candidate", stopped_after_a_while)
    with pytest.raises(KeyboardInterrupt):
        diagnose(record, jobs=2)
    deadline = time.monotonic() + 10
    while threads.active() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert threads.active() == 0


def test_fits_are_not_shared_out_for_a_small_job(counted_pools, monkeypatch):
    monkeypatch.delenv(pool.JOBS_ENV, raising=False)
    monkeypatch.setattr(pool, "blas_single_threaded", lambda: True)  # as in the CLI: the size alone decides
    params = with_effects(base_plant(0.5), "coulomb")
    record = hidden_effect_record(params, rate_hz=1000, duration_s=1.5, theta0_rad=1.0, noise_rad=3e-4, seed=2)
    assert record.t.shape[0] * substeps_for(record.t) < pool.PARALLEL_MIN_WORK
    assert diagnose(record).effects == ["coulomb"]
    assert counted_pools == []


def test_fits_from_separate_starts_combine_as_the_fit_core_combines_them():
    record, _options = _two_effects()
    fit = fit_output_error(record.t, record.theta, ("stiffness", "viscous"), {"stiffness": 29.4})
    cheaper = dataclasses.replace(fit, cost=fit.cost / 2, message="cheaper")
    second = dataclasses.replace(fit, message="second")
    failed = (None, "fit failed: the simulation diverged from every start (test)")

    def combined(*pieces):
        best, failure = workflow._combined(list(pieces))
        return (None if best is None else (best.message, best.starts)), failure

    assert combined((fit, ""), (cheaper, "")) == (("cheaper", 2), "")
    assert combined((cheaper, ""), (fit, "")) == (("cheaper", 2), "")
    assert combined((fit, ""), (second, "")) == ((fit.message, 2), "")  # the first of equal costs
    assert combined(failed, (second, "")) == (("second", 2), "")
    assert combined(failed, (None, "fit failed: other")) == (None, failed[1])
