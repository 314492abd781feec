"""`rig record` as a separate process against the simulated rig on a pty, in real time.

These are the fault and signal cases that need a real serial path and a real process:
SIGKILL then `rig recover`, SIGTERM/SIGINT, the port vanishing mid-recording, and
`rig sim --pty` driven from the command line. Each keeps the recording to a few seconds.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader

from firmware_protocol.messages import Fault
from rig.cli import main
from rig.configuration import SimConfig
from rig.logio import read_channel, read_events
from rig.sim.pty_server import PtyServer

pytestmark = pytest.mark.realtime

REPO = Path(__file__).resolve().parent.parent.parent
ENV = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def spawn(argv, cwd):
    return subprocess.Popen(
        [sys.executable, "-m", "rig.cli", *map(str, argv)],
        cwd=cwd,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for_release(server: PtyServer, proc, timeout_s: float = 15.0) -> None:
    """Until the simulated operator has held the bar and let go (the recorder's sim_release)."""
    deadline = time.monotonic() + timeout_s
    was_held = False
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"recorder exited early ({proc.returncode}): {proc.stderr.read()}")
        held = server.device.held
        if was_held and not held:
            return
        was_held = was_held or held
        time.sleep(0.005)
    raise AssertionError("the recorder never released the pendulum")


REALTIME_WATCHDOG_S = 0.3
"""The simulator's watchdog in these tests: none of them is about its timing (the driver
suite is), and on a loaded two-core virtual machine a process can miss 100-150 ms of its
schedule, which a 0.1 s watchdog would call a dead host."""


@pytest.fixture
def server():
    with PtyServer(SimConfig(watchdog_s=REALTIME_WATCHDOG_S)) as running:
        yield running


def test_sigkill_then_recover_keeps_all_but_the_last_second(server, tmp_path):
    out = tmp_path / "killed.mcap"
    proc = spawn(["record", "--port", server.port, "--duration", "60", "--out", out, "--json"], tmp_path)
    wait_for_release(server, proc)
    time.sleep(2.5)
    killed_at_us = server.device.time_s * 1e6
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    with pytest.raises(McapError):  # no summary or footer: unreadable as it is
        with open(out, "rb") as stream:
            list(make_reader(stream, validate_crcs=True).iter_messages())
    fixed = tmp_path / "fixed.mcap"
    assert main(["recover", str(out), "--out", str(fixed)]) == 0
    with open(fixed, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        telemetry = [m for _s, _c, m in reader.iter_messages(topics=["/telemetry"])]
    device_us = read_channel(fixed, "/telemetry").values["device_time_us"].astype(np.int64)
    assert len(telemetry) == device_us.shape[0] > 2000
    assert [m.sequence for m in telemetry] == list(range(1, len(telemetry) + 1))
    assert killed_at_us - device_us[-1] <= 1_000_000  # at most one second lost
    # nothing lost before the end: the writer's sequence numbers above are contiguous, and the
    # device clock is covered (a loaded machine may drop a few frames on the pty itself)
    assert device_us.shape[0] >= 0.95 * (device_us[-1] - device_us[0]) / 1000
    assert "release_detected" in [e.name for e in read_events(fixed)]


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_and_ctrl_c_finish_a_valid_file_and_unclamp(server, tmp_path, signum, code):
    out = tmp_path / "stopped.mcap"
    proc = spawn(["record", "--port", server.port, "--duration", "60", "--out", out, "--json"], tmp_path)
    wait_for_release(server, proc)
    time.sleep(1.0)
    assert server.device.clamped
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=15)
    assert proc.returncode == code, stderr
    summary = json.loads(stdout)
    assert summary["ended"] == "interrupted" and summary["samples"] > 500
    with open(out, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        assert reader.get_summary() is not None
        count = sum(1 for _ in reader.iter_messages(topics=["/telemetry"]))
    assert count == summary["samples_logged"]
    names = [e.name for e in read_events(out)]
    assert names[-2:] == ["recording_ended", "unclamped"]
    assert not server.device.clamped


def test_port_disappearing_mid_recording_leaves_a_valid_file(server, tmp_path):
    out = tmp_path / "lost.mcap"
    proc = spawn(["record", "--port", server.port, "--duration", "60", "--out", out], tmp_path)
    wait_for_release(server, proc)
    time.sleep(1.5)
    server.stop()
    stdout, stderr = proc.communicate(timeout=15)
    assert proc.returncode == 1
    assert stderr.startswith("rig record: error: lost the connection to") and str(out) in stderr and "valid" in stderr
    with open(out, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        assert reader.get_summary() is not None
        assert sum(1 for _ in reader.iter_messages(topics=["/telemetry"])) > 1000
    names = [e.name for e in read_events(out)]
    assert "connection_lost" in names and "recording_ended" in names


def test_rig_sim_pty_then_rig_record_port(tmp_path):
    sim = spawn(["sim", "--pty", "--json"], tmp_path)
    try:
        port = json.loads(sim.stdout.readline())["port"]
        out = tmp_path / "pty.mcap"
        record = spawn(["record", "--port", port, "--duration", "1.5", "--out", out, "--json"], tmp_path)
        stdout, stderr = record.communicate(timeout=30)
        assert record.returncode == 0, stderr
        summary = json.loads(stdout)
        assert summary["port"] == port and summary["simulated"]
        assert summary["duration_s"] == pytest.approx(1.5, abs=0.002)
        assert summary["samples"] + summary["dropped_samples"] >= 1500
        assert summary["dropped_samples"] <= 30
        device_us = read_channel(out, "/telemetry").values["device_time_us"].astype(np.int64)
        assert summary["samples_logged"] == device_us.shape[0]
        assert int((np.diff(device_us) // 1000 - 1).sum()) == summary["dropped_samples"]
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.communicate(timeout=10)
    assert sim.returncode == 0


def test_recordings_after_a_killed_session_clear_its_watchdog_and_report_no_faults(server, tmp_path):
    """A recorder killed mid-run stops pinging: the device latches its watchdog. Every later
    recording on the same port, twice in a row, clears it and reports no fault."""
    killed = spawn(["record", "--port", server.port, "--duration", "60", "--out", tmp_path / "killed.mcap"], tmp_path)
    wait_for_release(server, killed)
    killed.send_signal(signal.SIGKILL)
    killed.wait(timeout=10)
    deadline = time.monotonic() + 10.0
    while not server.device.faults & Fault.WATCHDOG and time.monotonic() < deadline:
        time.sleep(0.01)
    assert server.device.faults & Fault.WATCHDOG
    for name, extra in (("drive1", ["--drive-step"]), ("drive2", ["--drive-step"]), ("free", ["--duration", "1"])):
        out = tmp_path / f"{name}.mcap"
        proc = spawn(["record", "--port", server.port, *extra, "--out", out, "--json"], tmp_path)
        stdout, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 0, stderr
        assert json.loads(stdout)["faults"] == "none"
        assert not read_channel(out, "/telemetry").values["faults"].any()
