"""The tick log's writer thread: same file as the synchronous writer, finished after errors,
write failures reach the loop, drops counted, no compression on the loop's thread."""

from __future__ import annotations

import errno
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import lz4.frame
import pytest
from mcap.reader import make_reader

import rig.logio.writer as writer_module
from rig.connect import open_rig
from rig.control.config import BalanceConfig
from rig.control.loop import run_balance
from rig.control.ticklog import TICK_FIELDS, TICK_TOPIC, McapTickLog
from rig.logio import LogWriteError, McapLog, read_channel, read_events, read_metadata, recover
from tests.control.helpers import nominal_design, sim_config

ROOT = Path(__file__).resolve().parents[2]
T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def tick_values(i: int) -> tuple:
    """Values like the loop's: ints where it has ints, a NaN velocity now and then."""
    values = [i] + [0.001 * i + 0.1 * k + math.sin(i * (k + 1)) for k in range(1, len(TICK_FIELDS) - 1)] + [i // 97]
    if i % 41 == 0:
        values[TICK_FIELDS.index("x_dot_m_s")] = math.nan
    return tuple(values)


def write_run(log: McapTickLog, n: int = 3000, *, pause_every: int = 37) -> None:
    """n ticks at 1 ms of log time with the loop's events among them, then close."""
    log.event(T0, "start")
    for i in range(n):
        if i == 120:
            log.event(T0 + i * MS, "catch", alpha_rad=0.01, t_s=0.12)
        if i == 1500:
            log.event(T0 + i * MS, "fault", fault="push", t_s=1.38)
        log.tick(T0 + i * MS, tick_values(i))
        if i % pause_every == 0:
            time.sleep(0)  # let the writer thread in at varying places
    log.event(T0 + n * MS, "stop", reason="duration", message="held")
    log.close({"outcome": "balanced", "reason": "duration", "ticks": n})


def messages(path: Path) -> list[tuple]:
    """Every message in file order, with CRCs checked: (topic, sequence, log, publish time, data)."""
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        return [
            (channel.topic, m.sequence, m.log_time, m.publish_time, m.data)
            for _schema, channel, m in reader.iter_messages(log_time_order=False)
        ]


def chunks(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as stream:
        summary = make_reader(stream, validate_crcs=True).get_summary()
        return [(c.message_start_time, c.message_end_time) for c in summary.chunk_indexes]


@pytest.mark.parametrize("capacity, when_full", [(8192, "drop"), (64, "wait")])
def test_the_threaded_file_holds_what_the_synchronous_writer_writes(tmp_path, capacity, when_full):
    write_run(McapTickLog(tmp_path / "sync.mcap", background=False))
    threaded = McapTickLog(tmp_path / "thread.mcap", capacity_ticks=capacity, when_full=when_full)
    write_run(threaded)
    assert threaded.dropped_ticks == 0
    expected = messages(tmp_path / "sync.mcap")
    assert len(expected) == 3000 + 4
    assert messages(tmp_path / "thread.mcap") == expected  # messages, order, sequence numbers, bytes
    assert chunks(tmp_path / "thread.mcap") == chunks(tmp_path / "sync.mcap")  # flushed at the same log times
    sync_meta, thread_meta = read_metadata(tmp_path / "sync.mcap"), read_metadata(tmp_path / "thread.mcap")
    assert thread_meta["balance"] == sync_meta["balance"] == {"outcome": "balanced", "reason": "duration", "ticks": "3000"}
    assert thread_meta["tick_log"]["writer"] == "thread" and thread_meta["tick_log"]["dropped_ticks"] == "0"
    assert sync_meta["tick_log"]["writer"] == "inline"


def test_chunks_close_every_quarter_second_of_log_time(tmp_path):
    write_run(McapTickLog(tmp_path / "t.mcap"))
    spans = chunks(tmp_path / "t.mcap")
    assert len(spans) >= 3000 // 250
    assert all(end - start <= 250 * MS for start, end in spans)


@pytest.mark.parametrize("error", [RuntimeError("boom"), KeyboardInterrupt()])
def test_close_after_an_exception_finishes_a_valid_file(tmp_path, error):
    path = tmp_path / "err.mcap"
    log = McapTickLog(path)
    with pytest.raises(type(error)):
        try:
            for i in range(700):
                log.tick(T0 + i * MS, tick_values(i))
            raise error
        finally:
            log.close({"outcome": "error"})
    assert log.closed and log.queued_ticks == 0
    assert len(messages(path)) == 700  # the file's summary and CRCs are there: the reader checks them
    ticks = read_channel(path, TICK_TOPIC)
    assert list(ticks.values["tick"]) == list(range(700)) and list(ticks.sequence) == list(range(1, 701))
    assert read_metadata(path)["balance"] == {"outcome": "error"}
    with pytest.raises(ValueError, match="closed"):
        log.tick(T0, tick_values(0))


def test_a_program_that_never_closes_the_log_still_leaves_a_finished_file(tmp_path):
    path = tmp_path / "unclosed.mcap"
    script = f"""
        import sys; sys.path.insert(0, {str(ROOT)!r})
        from rig.control.ticklog import McapTickLog, TICK_FIELDS
        log = McapTickLog({str(path)!r})
        for i in range(500):
            log.tick(1_700_000_000_000_000_000 + i * 1_000_000, (float(i),) * len(TICK_FIELDS))
        raise SystemExit("exits without closing the log")
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "without closing" in proc.stderr
    assert len(read_channel(path, TICK_TOPIC)) == 500


def test_a_sigkill_loses_about_a_quarter_second(tmp_path):
    path = tmp_path / "killed.mcap"
    script = f"""
        import os, signal, sys, time; sys.path.insert(0, {str(ROOT)!r})
        from rig.control.ticklog import McapTickLog, TICK_FIELDS
        log = McapTickLog({str(path)!r})
        start = time.monotonic()
        for i in range(1200):  # 1.2 s at 1 kHz, paced like the loop
            while time.monotonic() < start + i * 1e-3:
                time.sleep(2e-4)
            log.tick(1_700_000_000_000_000_000 + i * 1_000_000, (float(i),) * len(TICK_FIELDS))
        os.kill(os.getpid(), signal.SIGKILL)
    """
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    report = recover(path, tmp_path / "fixed.mcap")
    last = int(read_channel(tmp_path / "fixed.mcap", TICK_TOPIC).values["tick"][-1])
    assert not report.complete and 1199 - last <= 250 + 150  # a chunk per 0.25 s, the writer a few ms behind


class FullDisk:
    """A log file whose disk fills up when ``full`` is set (or after ``budget`` bytes)."""

    def __init__(self, stream, budget=None):
        self.stream, self.budget, self.full, self.written = stream, budget, False, 0

    def write(self, data):
        if self.full or (self.budget is not None and self.written + len(data) > self.budget):
            self.full = True
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.written += len(data)
        return self.stream.write(data)

    def __getattr__(self, name):  # tell, flush, fileno, close
        return getattr(self.stream, name)


@pytest.fixture
def full_disk(monkeypatch):
    """open_for_writing hands out FullDisk files; yields the list of them."""
    opened = []
    real = writer_module.open_for_writing

    def fake(path, overwrite, **kw):
        stream = FullDisk(real(path, overwrite, **kw))
        opened.append(stream)
        return stream

    monkeypatch.setattr(writer_module, "open_for_writing", fake)
    return opened


def test_a_write_failure_on_the_writer_thread_is_raised_by_the_next_tick(tmp_path, full_disk):
    log = McapTickLog(tmp_path / "full.mcap")
    full_disk[0].full = True
    deadline = time.monotonic() + 30
    with pytest.raises(LogWriteError, match="no space left on the device") as raised:
        for i in range(10**9):  # the first chunk closes at 0.25 s of log time and fails
            log.tick(T0 + i * MS, tick_values(i))
            time.sleep(1e-4)
            assert time.monotonic() < deadline, "the failure never reached tick()"
    assert str(tmp_path / "full.mcap") in str(raised.value)
    with pytest.raises(LogWriteError):
        log.event(T0, "stop")
    with pytest.raises(LogWriteError, match="no space left"):  # the disk is still full: not finished
        log.close({"outcome": "aborted"})
    log.close()  # twice is fine


def test_a_write_failure_after_the_last_tick_is_raised_by_close(tmp_path, full_disk):
    log = McapTickLog(tmp_path / "full.mcap")
    for i in range(100):  # under 0.25 s: nothing is written before close
        log.tick(T0 + i * MS, tick_values(i))
    full_disk[0].full = True
    with pytest.raises(LogWriteError, match="no space left on the device"):
        log.close({"outcome": "balanced"})


def test_a_full_disk_during_a_run_ends_it_log_failed_with_the_rig_stopped(tmp_path, full_disk):
    rig = open_rig(sim=True, sim_config=sim_config())
    log = McapTickLog(tmp_path / "run.mcap")
    full_disk[0].budget = full_disk[0].written + 30_000  # a few chunks, then the disk is full
    try:
        result = run_balance(rig, nominal_design(), BalanceConfig(), duration_s=3.0, log=log)
    finally:
        with pytest.raises(LogWriteError):
            log.close(result.to_json())
    assert result.outcome == "aborted" and result.reason == "log_failed"
    assert "no space left on the device" in result.message and str(tmp_path / "run.mcap") in result.message
    device = rig.link.device
    assert device.clamped and device.commanded_velocity_m_s == 0.0


def calling_threads(monkeypatch) -> dict[str, set]:
    """The threads that compress chunks (lz4) and write messages (McapLog.write)."""
    seen = {"compress": set(), "write": set()}
    compress, write = lz4.frame.compress, McapLog.write

    def spy_compress(*args, **kw):
        seen["compress"].add(threading.get_ident())
        return compress(*args, **kw)

    def spy_write(self, *args, **kw):
        seen["write"].add(threading.get_ident())
        return write(self, *args, **kw)

    monkeypatch.setattr(lz4.frame, "compress", spy_compress)
    monkeypatch.setattr(McapLog, "write", spy_write)
    return seen


def test_the_calling_thread_never_compresses_or_serialises(tmp_path, monkeypatch):
    seen = calling_threads(monkeypatch)
    write_run(McapTickLog(tmp_path / "t.mcap"))
    assert seen["compress"] and seen["write"]  # the writer thread did it all ...
    assert threading.get_ident() not in seen["compress"] | seen["write"]  # ... tick, event and close none of it


def test_the_probe_sees_the_synchronous_writer_compress_on_the_calling_thread(tmp_path, monkeypatch):
    seen = calling_threads(monkeypatch)
    write_run(McapTickLog(tmp_path / "t.mcap", background=False))
    assert seen["compress"] == seen["write"] == {threading.get_ident()}


@pytest.fixture
def stalled_writer(monkeypatch):
    """McapLog.write blocks on other threads until the yielded Event is set (at most 20 s)."""
    gate = threading.Event()
    write = McapLog.write

    def stalled(self, *args, **kw):
        if threading.current_thread() is not threading.main_thread():
            gate.wait(20)
        return write(self, *args, **kw)

    monkeypatch.setattr(McapLog, "write", stalled)
    yield gate
    gate.set()


def test_a_full_ring_drops_ticks_without_waiting_and_counts_them(tmp_path, stalled_writer):
    path = tmp_path / "drops.mcap"
    log = McapTickLog(path, capacity_ticks=16)
    started = time.monotonic()
    for i in range(100):
        log.tick(T0 + i * MS, tick_values(i))
    assert time.monotonic() - started < 5  # the writer is stuck for 20 s: tick() did not wait for it
    assert log.dropped_ticks == 84 and log.queued_ticks == 16
    stalled_writer.set()
    deadline = time.monotonic() + 20
    while log.queued_ticks and time.monotonic() < deadline:
        time.sleep(0.001)
    for i in range(100, 110):
        log.tick(T0 + i * MS, tick_values(i))
    log.event(T0 + 110 * MS, "stop", reason="duration")
    log.close({"outcome": "balanced"})
    ticks = read_channel(path, TICK_TOPIC)
    assert list(ticks.values["tick"]) == [*range(16), *range(100, 110)]
    events = read_events(path)
    assert [e.name for e in events] == ["ticks_dropped", "stop"]
    assert events[0].detail == {"count": 84, "first_tick": 16, "last_tick": 99} and events[0].log_time_ns == T0 + 16 * MS
    assert read_metadata(path)["tick_log"]["dropped_ticks"] == "84"
    # in file order the drop is reported between the last tick before it and the first after
    topics = [(topic, data) for topic, _seq, _t, _p, data in messages(path)]
    assert [t for t, _ in topics].index("/events") == 16


def test_the_wait_policy_waits_for_the_writer_and_drops_only_after_wait_s(tmp_path, stalled_writer):
    log = McapTickLog(tmp_path / "wait.mcap", capacity_ticks=8, when_full="wait", wait_s=0.05)
    started = time.monotonic()
    for i in range(10):
        log.tick(T0 + i * MS, tick_values(i))
    assert log.dropped_ticks == 2 and time.monotonic() - started >= 0.1
    stalled_writer.set()
    log.close()
    assert len(read_channel(tmp_path / "wait.mcap", TICK_TOPIC)) == 8


def test_the_wait_policy_loses_nothing_to_a_fast_loop(tmp_path):
    log = McapTickLog(tmp_path / "fast.mcap", capacity_ticks=8, when_full="wait")
    for i in range(5000):
        log.tick(T0 + i * MS, tick_values(i))
    log.close()
    assert log.dropped_ticks == 0 and len(read_channel(tmp_path / "fast.mcap", TICK_TOPIC)) == 5000


def test_drops_in_a_run_are_a_note_on_the_result_and_in_the_log(tmp_path, monkeypatch):
    write = McapLog.write

    def slow(self, *args, **kw):  # a writer far slower than the virtual-clock loop
        time.sleep(0.002)
        return write(self, *args, **kw)

    monkeypatch.setattr(McapLog, "write", slow)
    rig = open_rig(sim=True, sim_config=sim_config())
    path = tmp_path / "slow.mcap"
    log = McapTickLog(path, capacity_ticks=64)
    try:
        result = run_balance(rig, nominal_design(), BalanceConfig(), duration_s=1.0, log=log)
    finally:
        log.close(result.to_json())
    assert result.outcome == "balanced" and log.dropped_ticks > 0
    assert any(f"the log dropped {log.dropped_ticks} of {result.ticks} ticks" in note for note in result.notes)
    assert read_metadata(path)["tick_log"]["dropped_ticks"] == str(log.dropped_ticks)
    events = read_events(path)
    assert events[-1].name == "stop" and sum(e.detail["count"] for e in events if e.name == "ticks_dropped") == log.dropped_ticks
    assert len(read_channel(path, TICK_TOPIC)) + log.dropped_ticks == result.ticks
