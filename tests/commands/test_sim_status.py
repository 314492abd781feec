"""`rig sim --pty` and `rig status` as separate processes, as an operator would run them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest


def rig_command(*args, timeout=30):
    return subprocess.run([sys.executable, "-m", "rig.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def pty_sim():
    process = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "sim", "--pty", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        line = process.stdout.readline()
        port = json.loads(line)["port"]
        yield port
    finally:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
    assert process.returncode == 0, process.stderr.read()


def test_status_over_pty_then_again_after_random_bytes(pty_sim):
    first = rig_command("status", "--port", pty_sim, "--json")
    assert first.returncode == 0, first.stderr
    report = json.loads(first.stdout)
    assert report["protocol_version"] == 2
    assert report["simulated"] is True and report["stand_in"] is False
    assert report["sample"] is not None
    assert report["health"]["reset_cause"] == "power_on" and report["reset"] == "power on"
    assert "simulated" in report["features"] and "drive_enable" in report["features"]
    with open(pty_sim, "wb", buffering=0) as raw:
        raw.write(os.urandom(4096))
    second = rig_command("status", "--port", pty_sim, "--json")
    assert second.returncode == 0, second.stderr
    again = json.loads(second.stdout)
    assert again["protocol_version"] == 2
    assert again["health"]["rx_frame_errors"] > 0  # the device counted the random bytes it dropped


def test_status_human_output_in_process():
    result = rig_command("status", "--sim")
    assert result.returncode == 0, result.stderr
    assert "protocol 2, simulated" in result.stdout
    assert "16384 counts/turn" in result.stdout
    assert "last reset     power on; 0 watchdog resets since power-on" in result.stdout
    assert "0 UART errors, 0 receive overruns" in result.stdout
    assert "the balance loop on the device" in result.stdout and "device loop at 500, 1000, 2000, 4000 Hz" in result.stdout


def test_status_says_when_a_device_has_no_balance_loop(tmp_path):
    (tmp_path / "sim.yaml").write_text("loop_rates_hz: []\n")
    result = rig_command("status", "--sim", "--sim-config", str(tmp_path / "sim.yaml"))
    assert result.returncode == 0, result.stderr
    assert "no balance loop on the device (balance runs on the host)" in result.stdout


def test_status_errors_are_one_line_with_nonzero_exit():
    result = rig_command("status", "--port", "/dev/ttyNOPE7")
    assert result.returncode == 1
    assert result.stderr.strip().count("\n") == 0
    assert result.stderr.startswith("rig status: error: no such port /dev/ttyNOPE7")
    assert "Traceback" not in result.stderr


def test_sim_serves_on_a_pty_by_default():
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--json"], stdout=subprocess.PIPE, text=True)
    try:
        port = json.loads(process.stdout.readline())["port"]
        status = rig_command("status", "--port", port, "--json")
        assert status.returncode == 0 and json.loads(status.stdout)["simulated"] is True
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=5)
    assert process.returncode == 0


def test_bad_sim_config_names_file_and_key(tmp_path):
    bad = tmp_path / "sim.yaml"
    bad.write_text("plant:\n  length_m: half a metre\n")
    result = rig_command("status", "--sim", "--sim-config", str(bad))
    assert result.returncode == 2
    assert f"{bad}: plant.length_m: expected a number" in result.stderr
