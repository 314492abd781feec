"""`rig record` after a session that left a fault latched: cleared first, not reported.

Every session leaves the device watchdog latched when it closes (the host stops pinging),
so the next recording on the same device starts with a latched fault. The recorder
clears it before starting telemetry and reports only faults latched during its own run.
"""

from __future__ import annotations

import json

import pytest

import rig.connect
from firmware_protocol.messages import Fault
from rig.cli import main
from rig.driver.protocol_rig import ProtocolRig
from rig.errors import DeviceFault


@pytest.fixture
def latched_watchdog(monkeypatch):
    """open_rig whose simulated device starts with the watchdog latched, as a previous session leaves it."""
    original = rig.connect.open_rig

    def open_rig(*args, **kwargs):
        opened = original(*args, **kwargs)
        opened.link.device.faults |= Fault.WATCHDOG
        return opened

    monkeypatch.setattr(rig.connect, "open_rig", open_rig)


def test_drive_steps_after_a_latched_watchdog_run_and_report_no_fault(tmp_path, capsys, latched_watchdog):
    code = main(["record", "--sim", "--drive-step", "--out", str(tmp_path / "d.mcap"), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    summary = json.loads(out)
    assert summary["ended"] == "steps_done" and summary["faults"] == "none"


def test_free_vibration_after_a_latched_watchdog_reports_no_fault(tmp_path, capsys, latched_watchdog):
    code = main(["record", "--sim", "--duration", "1", "--out", str(tmp_path / "f.mcap"), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert json.loads(out)["faults"] == "none"


def test_a_fault_whose_cause_is_present_is_one_line_and_leaves_no_file(tmp_path, capsys, monkeypatch):
    clamps = []

    def refuse(self):
        raise DeviceFault(f"{self.link.name} refused ClearFaults: fault latched (travel limit)", int(Fault.TRAVEL_LIMIT))

    monkeypatch.setattr(ProtocolRig, "clear_faults", refuse)
    monkeypatch.setattr(ProtocolRig, "clamp", lambda self, clamped: clamps.append(clamped))
    for extra in (["--duration", "1"], ["--drive-step"]):
        out = tmp_path / "never.mcap"
        code = main(["record", "--sim", *extra, "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 1
        assert err.startswith("rig record: error: ") and err.count("\n") == 1
        assert "cannot clear the latched fault (travel limit): its cause is still present" in err
        assert "during the drive steps" not in err
        assert not out.exists()
    assert clamps == []


def test_a_fault_latched_before_the_steps_is_not_blamed_on_them(tmp_path, capsys, monkeypatch):
    original = ProtocolRig.clamp

    def clamp_then_trip(self, clamped):
        original(self, clamped)
        self.link.device.faults |= Fault.ESTOP  # latched after the clear, before the first step

    monkeypatch.setattr(ProtocolRig, "clamp", clamp_then_trip)
    out = tmp_path / "d.mcap"
    code = main(["record", "--sim", "--drive-step", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1
    assert "latched a fault at rest, before the drive steps started: estop" in err
    assert "during the drive steps" not in err
