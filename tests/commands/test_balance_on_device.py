"""`rig balance --on-device --port <pty>`: the C device behind `rig sim --pty`, balanced
by its own loop in real time; and the host loop's start-up warning from the timing
pre-flight."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from tests.conftest import require_c_device

ROOT = Path(__file__).resolve().parents[2]


def sim_pty(firmware: str = "c"):
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--pty", "--firmware", firmware, "--json"], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return process, json.loads(process.stdout.readline())["port"]


def rig_cli(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "rig.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env=env)


def stop(process) -> None:
    process.send_signal(signal.SIGTERM)
    process.wait(timeout=10)


def test_the_c_device_balances_with_its_own_loop_over_the_pty(tmp_path):
    require_c_device()
    process, port = sim_pty("c")
    try:
        done = rig_cli("balance", "--port", port, "--on-device", "--lift", "--duration", "1.5", "--json",
                       "--out", str(tmp_path / "b.mcap"))
    finally:
        stop(process)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    # the device's own ticks: none missed, whatever the host's scheduling did
    assert result["outcome"] == "balanced" and result["deadline_misses"] == 0, result
    assert result["rms_alpha"] < 0.02 and abs(result["achieved_hz"] - 1000) < 5


def test_the_host_loop_warns_when_the_pre_flight_said_it_misses_deadlines(tmp_path):
    env = dict(os.environ, RIG_TIMING_DIR=str(tmp_path / "timing"))
    process, port = sim_pty("python")
    try:
        timing = rig_cli("status", "--timing", "--rate", "1000", "--duration", "0.3", "--json", env=env)
        kept = tmp_path / "timing"
        [path] = list(kept.iterdir())
        saved = json.loads(path.read_text())
        saved.update(deadline_misses=900, ticks=100, holds=False)  # as a loaded machine measures it
        path.write_text(json.dumps(saved))
        done = rig_cli("balance", "--port", port, "--lift", "--duration", "0.3", "--json", "--out", str(tmp_path / "h.mcap"), env=env)
    finally:
        stop(process)
    assert timing.returncode in (0, 1), timing.stderr
    assert done.returncode == 0, done.stderr
    warnings = [line for line in done.stderr.splitlines() if line.startswith("rig balance: warning:")]
    assert len(warnings) == 1 and "missed 900 of 100 deadlines at 1000 Hz" in warnings[0] and "--on-device" in warnings[0]
