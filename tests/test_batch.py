"""Batch analysis (rig.batch): inputs from files, folders and globs; every task run, each
failure one line and the batch going on; a worker that dies takes only its own recording
with it; the CLI's identify and diagnose batches; the Dask path gives the local pool's
numbers (an in-process LocalCluster)."""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
from pathlib import Path

import pytest

from rig import batch, cli, executors, plant
from rig.errors import DataError, UsageError
from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects

needs_fork = pytest.mark.skipif(not executors.can_fork(), reason="local worker processes need fork (Linux)")


def _csv(path: Path, seed: int = 0, duration_s: float = 4.0) -> Path:
    params = with_effects(base_plant(0.5), "coulomb")
    record = hidden_effect_record(params, rate_hz=500, duration_s=duration_s, theta0_rad=0.8, noise_rad=3e-4, seed=seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    record_to_csv(record, path)
    return path


def test_inputs_from_files_folders_and_patterns(tmp_path):
    a = tmp_path / "a.csv"
    a.write_text("t,alpha\n")
    (tmp_path / "day1").mkdir()
    b = tmp_path / "day1" / "b.mcap"
    b.write_bytes(b"")
    c = tmp_path / "day1" / "deeper" / "c.CSV"
    c.parent.mkdir()
    c.write_text("")
    (tmp_path / "day1" / "notes.txt").write_text("not a recording")
    assert batch.expand_inputs([str(a)]) == [a]
    assert batch.expand_inputs([str(tmp_path / "day1")]) == [b, c]  # recursively, sorted, recordings only
    assert batch.expand_inputs([str(tmp_path / "*.csv")]) == [a]
    assert batch.expand_inputs([str(tmp_path / "d*")]) == [b, c]  # a pattern matching a folder
    assert batch.expand_inputs([str(a), str(tmp_path), str(a)]) == [a, b, c]  # each once
    with pytest.raises(UsageError, match="no such recording"):
        batch.expand_inputs([str(tmp_path / "missing.csv")])
    with pytest.raises(UsageError, match="no recording matches"):
        batch.expand_inputs([str(tmp_path / "*.yaml")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(UsageError, match="without recordings"):
        batch.expand_inputs([str(tmp_path / "empty")])


def test_output_names_follow_the_recordings_and_never_collide():
    paths = [Path("x/run.csv"), Path("y/run.mcap"), Path("y/other.csv"), Path("z/run.csv")]
    assert batch.output_names(paths) == ["run", "run-2", "other", "run-3"]


def _square_or_fail(value):
    if value == 3:
        raise DataError(f"item {value}: unusable (test)")
    if value == 5:
        raise ValueError("a bug (test)")
    return value * value


def _die_on(value, victim):
    if value == victim:
        os.kill(os.getpid(), signal.SIGKILL)
    return value + 100


@pytest.mark.parametrize("jobs", [1, 2], ids=["here", "two-workers"])
def test_every_task_runs_and_each_failure_is_one_entry(jobs):
    if jobs > 1 and not executors.can_fork():
        pytest.skip("local worker processes need fork")
    tasks = [(i,) for i in range(8)]
    sources = [f"item{i}.csv" for i in range(8)]
    seen, shown = [], []
    with batch.open_executor(len(tasks), jobs=jobs) as executor:
        assert (executor is None) == (jobs == 1)
        results = batch.run_batch(
            _square_or_fail, tasks, sources, executor, on_result=lambda i, v: seen.append(i),
            progress=lambda done, total, failed: shown.append((done, total, failed)),
        )
    assert [r for i, r in enumerate(results) if i not in (3, 5)] == [0, 1, 4, 16, 36, 49]
    usage, bug = results[3], results[5]
    assert isinstance(usage, batch.Failure) and usage.exit_code == 2 and usage.message == "item 3: unusable (test)"
    assert isinstance(bug, batch.Failure) and bug.exit_code == 1 and "ValueError: a bug (test)" in bug.message
    assert "in _square_or_fail" in bug.traceback
    assert sorted(seen) == list(range(8))
    assert shown[-1] == (8, 8, 2) and [d for d, _t, _f in shown] == list(range(1, 9))


def test_failures_are_reported_one_line_each_with_the_batch_exit_code(capsys):
    results = [1, batch.Failure("a.csv", "a.csv: no motion", 2), batch.Failure("b.csv", "it broke", 1, "Traceback\n")]
    import sys

    assert batch.report_failures("identify", results, sys.stderr) == 2
    assert capsys.readouterr().err == "rig identify: error: a.csv: no motion\nrig identify: error: b.csv: it broke\nTraceback\n"
    assert batch.report_failures("identify", [1, 2]) == 0


@needs_fork
def test_a_worker_that_dies_takes_only_its_own_recording_with_it():
    tasks = [(i, 4) for i in range(7)]
    sources = [f"r{i}.csv" for i in range(7)]
    with batch.open_executor(len(tasks), jobs=2) as executor:
        results = batch.run_batch(_die_on, tasks, sources, executor)
    assert [r for i, r in enumerate(results) if i != 4] == [100, 101, 102, 103, 105, 106]
    assert isinstance(results[4], batch.Failure) and "worker process died" in results[4].message


def test_bad_jobs_are_refused():
    with pytest.raises(UsageError, match="--jobs"):
        with batch.open_executor(3, jobs=0):
            pass


def _strip(value):
    """JSON without the timing fields."""
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k != "elapsed_s"}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fleet")
    files = [_csv(folder / "rig_a" / "check.csv", seed=1), _csv(folder / "rig_b" / "check.csv", seed=2)]
    bad = folder / "rig_c" / "check.csv"
    bad.parent.mkdir()
    bad.write_text("t,alpha\n0,0.1\n0.01,0.2\n")
    return folder, files, bad


def _identify_json(capsys, *argv):
    code = cli.main(["identify", *argv, "--json"])
    captured = capsys.readouterr()
    return code, _strip(json.loads(captured.out)), captured.err


def test_identify_over_a_folder_reports_the_bad_recording_and_identifies_the_rest(recordings, capsys):
    folder, files, bad = recordings
    code, out, err = _identify_json(capsys, str(folder), "--model", "coulomb")
    assert code == 2
    assert err == (
        f"rig identify: error: {bad}: only 2 samples, at least 20 are needed: too short to fit\n"
        "rig identify: 2 identified, 1 failed, 0 skipped (not free vibrations)\n"
    )
    assert [o["source"] for o in out] == [str(files[0]), str(files[1]), str(bad)]
    assert out[2] == {"source": str(bad), "error": f"{bad}: only 2 samples, at least 20 are needed: too short to fit"}
    for o in out[:2]:
        assert o["models"]["coulomb"]["params"]["coulomb"] == pytest.approx(0.04, rel=0.1)
    serial = _identify_json(capsys, str(folder), "--model", "coulomb", "--jobs", "1")
    assert serial == (code, out, err)


def test_identify_out_over_a_folder_needs_joint(recordings, capsys, tmp_path):
    folder, _files, _bad = recordings
    assert cli.main(["identify", str(folder / "rig_a"), str(folder / "rig_b"), "--out", str(tmp_path / "r.yaml")]) == 2
    assert "needs --joint" in capsys.readouterr().err


@needs_fork
def test_diagnose_over_many_recordings_writes_a_report_and_results_per_recording(recordings, capsys, tmp_path):
    folder, files, bad = recordings
    reports, results = tmp_path / "reports", tmp_path / "results"
    code = cli.main(["diagnose", str(files[0]), str(files[1]), str(bad), "--report", str(reports), "--out", str(results)])
    captured = capsys.readouterr()
    failures = [line for line in captured.err.splitlines() if "created the folder" not in line]
    assert code == 2 and failures == [
        f"rig diagnose: error: {bad}: only 2 samples, at least 20 are needed: too short to fit",
        "rig diagnose: 2 diagnosed, 1 failed, 0 skipped (not free vibrations)",
    ]
    assert sorted(p.name for p in reports.iterdir()) == ["check", "check-2"]
    assert (reports / "check" / "report.md").is_file() and (reports / "check-2" / "report.md").is_file()
    assert sorted(p.name for p in results.iterdir()) == ["check-2.yaml", "check.yaml"]
    assert captured.out.count("start model linear") == 2
    single = tmp_path / "single.yaml"
    assert cli.main(["diagnose", str(files[0]), str(files[1]), "--out", str(results)]) == 2  # taken: --force
    assert "already exists" in capsys.readouterr().err
    assert cli.main(["diagnose", str(files[0]), "--out", str(single), "--json"]) == 0
    alone = json.loads(capsys.readouterr().out)
    assert single.read_text() == (results / "check.yaml").read_text()  # the same diagnosis, in a batch or alone
    assert alone["steps"][0]["effect"] == "coulomb"


def test_diagnose_batch_refuses_a_file_as_the_report_folder(recordings, capsys, tmp_path):
    _folder, files, _bad = recordings
    blocker = tmp_path / "taken"
    blocker.write_text("")
    assert cli.main(["diagnose", str(files[0]), str(files[1]), "--report", str(blocker)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def _dask():
    try:
        import distributed
    except ImportError:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("dask.distributed is missing under CI: the test extra installs it (pip install -e '.[test]')")
        pytest.skip("dask.distributed is not installed (pip install 'rig[dask]')")
    return distributed


def test_the_dask_path_gives_the_local_pools_numbers(recordings, capsys):
    distributed = _dask()
    folder, files, bad = recordings
    local = _identify_json(capsys, str(folder))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        remote = _identify_json(capsys, str(folder), "--scheduler", cluster.scheduler_address)
        code = cli.main(["diagnose", str(files[0]), str(files[1]), "--json", "--scheduler", cluster.scheduler_address])
        diagnosed = json.loads(capsys.readouterr().out)
    assert remote == local  # every number, the failure line and the exit code
    assert code == 0
    for path, item in zip(files, diagnosed):
        assert cli.main(["diagnose", str(path), "--json", "--jobs", "1"]) == 0
        assert json.loads(capsys.readouterr().out) == item


def test_an_unreachable_scheduler_is_one_line(recordings, capsys, monkeypatch):
    _dask()
    monkeypatch.setattr(executors, "DASK_CONNECT_TIMEOUT_S", 2.0)
    folder, _files, _bad = recordings
    assert cli.main(["identify", str(folder), "--scheduler", "tcp://127.0.0.1:9", "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rig identify: error: --scheduler tcp://127.0.0.1:9: no Dask scheduler answers") and err.count("\n") == 1


@pytest.mark.parametrize(
    "address, message",
    [
        ("bogus", "expected tcp://HOST:PORT with a port"),
        ("tcp://", "expected tcp://HOST:PORT with a port"),
        ("tcp://127.0.0.1", "expected tcp://HOST:PORT with a port"),
        ("tcp://127.0.0.1:0", "expected tcp://HOST:PORT with a port"),
        ("tcp://127.0.0.1:99999", "expected tcp://HOST:PORT with a port"),
        ("tcp://127.0.0.1:port", "expected tcp://HOST:PORT with a port"),
        ("http://127.0.0.1:8786", "not the scheme http://"),
        ("ftp://x", "not the scheme ftp://"),
    ],
)
@pytest.mark.parametrize("command", ["identify", "diagnose"])
def test_a_scheduler_address_that_is_none_is_one_line(recordings, capsys, address, message, command):
    _dask()
    _folder, files, _bad = recordings
    assert cli.main([command, str(files[0]), str(files[1]), "--scheduler", address, "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rig {command}: error: --scheduler {address}: ") and message in err and err.count("\n") == 1, err


def _server(behaviour: str):
    """A loopback TCP server that is not a Dask scheduler: it stays silent, or closes each
    connection at once. Returns (address, stop)."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    held = []
    stopping = threading.Event()

    def serve():
        listener.settimeout(0.1)
        while not stopping.is_set():
            try:
                connection, _ = listener.accept()
            except OSError:
                continue
            if behaviour == "close":
                connection.close()
            else:
                held.append(connection)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()

    def stop():
        stopping.set()
        thread.join()
        for c in held:
            c.close()
        listener.close()

    return f"tcp://127.0.0.1:{listener.getsockname()[1]}", stop


@pytest.mark.parametrize("behaviour, message", [("silent", "no Dask scheduler answers there within 1 s"), ("close", "not a Dask scheduler")])
def test_a_server_that_is_not_a_scheduler_is_one_line_within_the_timeout(recordings, capsys, monkeypatch, behaviour, message):
    _dask()
    monkeypatch.setattr(executors, "DASK_CONNECT_TIMEOUT_S", 1.0)
    _folder, files, _bad = recordings
    address, stop = _server(behaviour)
    try:  # before the probe, Dask waited on such a server for ever: this call did not return
        code = cli.main(["identify", str(files[0]), str(files[1]), "--scheduler", address, "--json"])
    finally:
        stop()
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"rig identify: error: --scheduler {address}: ") and message in err and err.count("\n") == 1, err


def test_a_scheduler_for_one_recording_or_a_joint_fit_is_refused(recordings, capsys):
    _folder, files, _bad = recordings
    assert cli.main(["identify", str(files[0]), "--scheduler", "tcp://127.0.0.1:8786"]) == 2
    assert "give several FILEs, a folder or a pattern" in capsys.readouterr().err
    assert cli.main(["identify", str(files[0]), str(files[1]), "--joint", "--scheduler", "tcp://127.0.0.1:8786"]) == 2
    assert "without --joint" in capsys.readouterr().err


@needs_fork
def test_with_other_threads_running_the_workers_come_from_a_fork_server(monkeypatch):
    monkeypatch.setattr(executors, "os_threads", lambda: 3)  # a lock another thread holds would stay held
    tasks = [(i,) for i in range(4)]
    with batch.open_executor(len(tasks), jobs=2) as executor:
        assert executor._mp_context.get_start_method() == "forkserver"
        results = batch.run_batch(_square_or_fail, tasks, [f"r{i}" for i in range(4)], executor)
    assert results[:3] == [0, 1, 4] and isinstance(results[3], batch.Failure)
    monkeypatch.setattr(executors, "os_threads", lambda: 1)
    with batch.open_executor(len(tasks), jobs=2) as executor:
        assert executor._mp_context.get_start_method() == "fork"


def _fit_threads(_i):
    from rig import threads

    return threads.default_threads()


@needs_fork
@pytest.mark.skipif(not plant.SIMULATIONS_RELEASE_GIL, reason="the plant's simulations hold the GIL here: one thread anyway")
def test_a_workers_fits_run_on_one_thread_the_pool_keeps_the_cores_busy():
    tasks = [(i,) for i in range(4)]
    with batch.open_executor(len(tasks), jobs=2) as executor:
        assert batch.run_batch(_fit_threads, tasks, [f"r{i}" for i in range(4)], executor) == [1, 1, 1, 1]
    done = []
    worker = threading.Thread(target=lambda: done.append(batch._task(_fit_threads, (0,))))  # a Dask worker's thread
    from rig import threads

    try:
        worker.start()
        worker.join()
        assert done == [1]
    finally:
        threads.limit(None)
