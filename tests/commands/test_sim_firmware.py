"""The C device from the command line: `rig sim --pty --firmware c`, `--sim-firmware c` on
the commands with --sim (record, identify, balance --lift), and the refusals."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rig.cli import main
from rig.records import load_record
from tests.conftest import require_c_device
from tests.sim.test_cbuild import fresh  # noqa: F401 - a fixture

ROOT = Path(__file__).resolve().parents[2]


def test_record_identify_balance_on_the_c_device(tmp_path, capsys):
    require_c_device()
    for firmware in ("python", "c"):
        out = tmp_path / f"free-{firmware}.mcap"
        assert main(["record", "--sim", "--sim-firmware", firmware, "--duration", "4", "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["samples"] > 4000
    python, c = load_record(tmp_path / "free-python.mcap"), load_record(tmp_path / "free-c.mcap")
    # one board, one noise seed, the same frames from both logics: the same recording
    assert np.array_equal(python.t, c.t) and np.array_equal(python.theta, c.theta) and np.array_equal(python.x, c.x)
    assert main(["identify", str(tmp_path / "free-c.mcap"), "--model", "coulomb", "--length", "0.5", "--json"]) == 0
    coulomb = json.loads(capsys.readouterr().out)["models"]["coulomb"]["params"]
    assert coulomb["coulomb"] == pytest.approx(0.04273, rel=0.1)
    code = main(["balance", "--sim", "--sim-firmware", "c", "--lift", "--duration", "2", "--fault", "push@1",
                 "--out", str(tmp_path / "b.mcap"), "--json"])
    result = json.loads(capsys.readouterr().out)
    assert code == 0 and result["outcome"] == "balanced", result


def test_rig_sim_serves_the_c_device_on_a_pty():
    require_c_device()
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "--pty", "--firmware", "c", "--json"], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = json.loads(process.stdout.readline())
        assert list(first) == ["port"]
        status = subprocess.run([sys.executable, "-m", "rig.cli", "status", "--port", first["port"], "--json"], cwd=ROOT,
                                capture_output=True, text=True, timeout=60)
        assert status.returncode == 0, status.stderr
        assert json.loads(status.stdout)["simulated"] is True
    finally:
        process.send_signal(signal.SIGTERM)
        process.wait(timeout=10)
    assert process.returncode == 0
    assert "device logic: the C firmware core" in process.stderr.read()


def test_sim_firmware_needs_sim(capsys):
    assert main(["status", "--port", "/dev/null", "--sim-firmware", "c"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rig status: error: --sim-firmware chooses the simulated rig's device logic") and err.count("\n") == 1
    with pytest.raises(SystemExit) as exited:
        main(["status", "--sim", "--sim-firmware", "rust"])
    assert exited.value.code == 2 and "invalid choice: 'rust'" in capsys.readouterr().err


def test_the_c_device_without_a_compiler_is_one_line(fresh, monkeypatch, capsys):  # noqa: F811
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert main(["status", "--sim", "--sim-firmware", "c"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("rig status: error: the C device needs a C compiler") and err.count("\n") == 1
    assert main(["status", "--sim"]) == 0  # the Python device needs none
