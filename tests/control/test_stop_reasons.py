"""Every way a run ends has its own reason: a NaN command, a lost link, a failing log."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from rig.cli import main
from rig.connect import open_rig
from rig.control.config import BalanceConfig
from rig.control.loop import run_balance
from rig.control.ticklog import McapTickLog, TickLog
from rig.errors import LogWriteError, RigConnectionError
from tests.control.helpers import balance_on_sim, nominal_design, sim_config


def _device(rig):
    return rig.link.device


def test_a_nan_command_is_a_bad_command_and_the_cart_is_clamped():
    broken = dataclasses.replace(nominal_design(), K_discrete=np.full((1, 5), np.nan))
    result, rig = balance_on_sim(sim_config(), design=broken, duration_s=1.0)
    assert result.outcome == "aborted" and result.reason == "bad_command", result.message
    assert "non-finite command" in result.message
    assert _device(rig).clamped and _device(rig).commanded_velocity_m_s == 0.0


def test_a_send_that_loses_the_connection_is_link_lost():
    rig = open_rig(sim=True, sim_config=sim_config())
    real = rig.set_velocity
    calls = []

    def send(u):
        calls.append(u)
        if len(calls) > 300:
            raise RigConnectionError("write to the simulated port failed")
        return real(u)

    rig.set_velocity = send
    result = run_balance(rig, nominal_design(), BalanceConfig(), duration_s=2.0)
    assert result.reason == "link_lost" and "could not be sent" in result.message


class FailingLog(TickLog):
    """A log whose disk fills up after ``ticks`` ticks."""

    def __init__(self, ticks):
        self.left = ticks

    def tick(self, log_time_ns, values):
        self.left -= 1
        if self.left < 0:
            raise LogWriteError("run.mcap: writing the log failed: no space left on the device")


def test_a_failing_log_stops_the_rig_first_then_reports_log_failed():
    rig = open_rig(sim=True, sim_config=sim_config())
    result = run_balance(rig, nominal_design(), BalanceConfig(), duration_s=2.0, log=FailingLog(500))
    assert result.outcome == "aborted" and result.reason == "log_failed"
    assert "no space left" in result.message
    assert _device(rig).clamped and _device(rig).commanded_velocity_m_s == 0.0
    assert 400 < result.ticks < 600


def test_cli_reports_a_full_disk_as_log_failed(tmp_path, capsys, monkeypatch):
    count = {"n": 0}
    tick = McapTickLog.tick

    def failing_tick(self, log_time_ns, values):
        count["n"] += 1
        if count["n"] > 300:
            raise LogWriteError(f"{self.path}: writing the log failed: no space left on the device")
        tick(self, log_time_ns, values)

    def failing_close(self, summary=None):
        raise LogWriteError(f"{self.path}: writing the log failed: no space left on the device")

    monkeypatch.setattr(McapTickLog, "tick", failing_tick)
    monkeypatch.setattr(McapTickLog, "close", failing_close)
    assert main(["balance", "--sim", "--duration", "2", "--json", "--out", str(tmp_path / "full.mcap")]) == 1
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["outcome"] == "aborted" and result["reason"] == "log_failed"
    assert "the log was not finished" in captured.err
