"""The real serial path in real time (pty simulator, a short smoke run); SIGTERM, Ctrl-C.

Nothing here asserts timing: the real-time figures are benchmarks/bench_loop.py's job.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.cli import main
from rig.logio import read_channel, read_events, read_metadata

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.realtime
def test_balance_over_the_pty_simulator_in_real_time(pty_simulator, tmp_path, capsys):
    log = tmp_path / "rt.mcap"
    code = main(["balance", "--port", pty_simulator, "--lift", "--rate", "200", "--duration", "2", "--json", "--out", str(log)])
    result = json.loads(capsys.readouterr().out)
    assert code == 0 and result["outcome"] == "balanced", result
    assert len(read_channel(log, "/balance/tick")) == result["ticks"]


def test_start_angle_needs_the_simulated_rig(capsys):
    assert main(["balance", "--start-angle", "3.0", "--duration", "1"]) == 2
    assert "--start-angle needs --sim" in capsys.readouterr().err


@pytest.mark.parametrize("signum, reason, status", [(signal.SIGTERM, "terminated", 143), (signal.SIGINT, "interrupted", 130)])
def test_signals_stop_the_run_with_a_named_reason_a_finished_log_and_the_shell_status(tmp_path, signum, reason, status):
    log = tmp_path / "term.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "balance", "--sim", "--duration", "600", "--json", "--out", str(log)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not log.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(0.5)
        os.kill(proc.pid, signum)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    result = json.loads(out)
    assert proc.returncode == status, err
    assert result["outcome"] == "aborted" and result["reason"] == reason, err
    assert [e.name for e in read_events(log)][-1] == "stop"  # the file was finished, not cut off
    assert read_metadata(log)["balance"]["reason"] == reason
