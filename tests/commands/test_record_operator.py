"""`rig record` on "hardware": the recorder only prompts, a scripted operator moves the bar.

The in-process simulated rig is made to look like hardware (is_simulated False), so the
recorder takes the hardware path: it never sends sim_hold/sim_release, and it must find
the release from the angle alone. The operator acts directly on the simulated device in
virtual time: lifts the bar slowly, holds it with a tremor, then lets go (or lowers it
back by hand, which is no release).
"""

from __future__ import annotations

import json
import math

import pytest

import rig.connect
from rig.cli import main
from rig.driver.protocol_rig import ProtocolRig, _ProtocolSimulatorControls
from rig.logio import read_events, read_metadata
from rig.records import load_record

LIFT_START_S, LIFT_END_S, LET_GO_S, HOLD_RAD = 0.5, 1.5, 2.7, 0.8


def _operator(script):
    """open_rig that attaches ``script(device, t)`` to the virtual clock of the rig it opens."""
    original = rig.connect.open_rig

    def open_rig(*args, **kwargs):
        opened = original(*args, **kwargs)
        device = opened.link.device
        opened.clock.attach(lambda _now: script(device, device.time_s))
        return opened

    return open_rig


def lift_hold_and_let_go(device, t):
    if t < LIFT_START_S:
        return
    if t < LET_GO_S:
        device.held = True
        ramp = min((t - LIFT_START_S) / (LIFT_END_S - LIFT_START_S), 1.0)
        device.hold_angle_rad = HOLD_RAD * ramp + 0.002 * math.sin(2 * math.pi * 7.0 * t)  # a shaky hand
    elif device.held:
        device.held = False


def lift_then_lower_by_hand(device, t):
    if t < LIFT_START_S:
        return
    device.held = True
    if t < LIFT_END_S:
        device.hold_angle_rad = HOLD_RAD * (t - LIFT_START_S) / (LIFT_END_S - LIFT_START_S)
    elif t < LET_GO_S:
        device.hold_angle_rad = HOLD_RAD
    else:
        device.hold_angle_rad = max(HOLD_RAD - 0.08 * (t - LET_GO_S), 0.0)  # lowered at 0.08 rad/s


@pytest.fixture
def hardware(monkeypatch):
    monkeypatch.setattr(ProtocolRig, "simulator", property(lambda self: None))
    sent = []
    for name in ("hold", "release"):
        monkeypatch.setattr(_ProtocolSimulatorControls, name, lambda self, *a, _n=name: sent.append(_n))
    return monkeypatch, sent


def test_release_is_found_from_the_angle_alone(tmp_path, capsys, hardware):
    monkeypatch, sent = hardware
    monkeypatch.setattr(rig.connect, "open_rig", _operator(lift_hold_and_let_go))
    out = tmp_path / "hand.mcap"
    code = main(["record", "--sim", "--duration", "3", "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert sent == []  # the recorder never told the device to hold or release
    summary = json.loads(captured.out)
    assert summary["simulated"] is False and summary["ended"] == "duration"
    release = next(e for e in read_events(out) if e.name == "release_detected")
    let_go_us = LET_GO_S * 1e6
    # within a quarter tremor period before, or a few samples after, the hand opened
    assert let_go_us - 40_000 <= release.detail["release_device_time_us"] <= let_go_us + 30_000
    record = load_record(out)
    assert record.theta[0] == pytest.approx(HOLD_RAD, abs=0.01)
    assert record.theta.min() < -0.7  # it swung through to the other side
    assert read_metadata(out)["device"]["simulated"] == "False"


def test_prompt_on_hardware(tmp_path, capsys, hardware):
    monkeypatch, _sent = hardware
    monkeypatch.setattr(rig.connect, "open_rig", _operator(lift_hold_and_let_go))
    code = main(["record", "--sim", "--duration", "1", "--out", str(tmp_path / "p.mcap")])
    err = capsys.readouterr().err
    assert code == 0 and "Lift the pendulum" in err and "let go" in err


def test_lowering_the_bar_by_hand_is_no_release(tmp_path, capsys, hardware):
    monkeypatch, _sent = hardware
    monkeypatch.setattr(rig.connect, "open_rig", _operator(lift_then_lower_by_hand))
    config = tmp_path / "record.yaml"
    config.write_text("release_timeout_s: 5.0\n")
    out = tmp_path / "lowered.mcap"
    code = main(["record", "--sim", "--record-config", str(config), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and "no release detected within 5 s" in err
    assert not out.exists()
