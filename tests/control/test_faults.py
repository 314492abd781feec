"""`balance --fault` names and schedules, the simulated e-stop button and encoder error
included: each latches its fault in the device and the run stops with device_fault, on the
Python device and on the C device alike."""

from __future__ import annotations

import math

import pytest

from firmware_protocol.messages import Fault, SimFaultKind
from rig.control.faults import FAULT_KINDS, FaultSchedule, parse_fault
from rig.control.supervisor import StopReason
from rig.errors import DeviceFault, UsageError
from tests.conftest import require_c_device
from tests.control.helpers import balance_config, balance_on_sim, sim_config


def test_the_fault_names():
    assert FAULT_KINDS == {
        "push": SimFaultKind.PUSH, "link_down": SimFaultKind.LINK_DOWN, "encoder_stuck": SimFaultKind.ENCODER_STUCK,
        "estop_button": SimFaultKind.ESTOP_BUTTON, "encoder_error": SimFaultKind.ENCODER_ERROR,
    }
    assert parse_fault("estop_button@1.5").kind == SimFaultKind.ESTOP_BUTTON
    fault = parse_fault("encoder_error@start+0.5")
    assert fault.kind == SimFaultKind.ENCODER_ERROR and fault.from_start and fault.label == "encoder_error@start+0.5"
    with pytest.raises(UsageError, match="known: push, link_down, encoder_stuck, estop_button, encoder_error"):
        parse_fault("estop@1")


class Recorder:
    def __init__(self):
        self.calls = []

    def fault(self, kind, value=0.0):
        self.calls.append((kind, value))


def test_each_kind_is_sent_with_its_configured_size():
    faults = [parse_fault(f"{name}@{i}") for i, name in enumerate(FAULT_KINDS)]
    schedule = FaultSchedule(faults, push_rad_s=0.7, link_down_s=0.1, encoder_stuck_s=0.2, estop_button_s=0.3, encoder_error_s=0.4)
    simulator = Recorder()
    assert [f.name for f in schedule.inject_due(simulator, since_catch_s=10.0)] == list(FAULT_KINDS)
    assert simulator.calls == [(SimFaultKind.PUSH, 0.7), (SimFaultKind.LINK_DOWN, 0.1), (SimFaultKind.ENCODER_STUCK, 0.2),
                               (SimFaultKind.ESTOP_BUTTON, 0.3), (SimFaultKind.ENCODER_ERROR, 0.4)]


@pytest.mark.parametrize("firmware", ["python", "c"])
@pytest.mark.parametrize("name, latched", [("estop_button", Fault.ESTOP), ("encoder_error", Fault.ENCODER)])
def test_a_pressed_estop_or_an_encoder_error_stops_the_balance(firmware, name, latched):
    if firmware == "c":
        require_c_device()
    config = balance_config(estop_button_s=0.3, encoder_error_s=0.3)
    result, rig = balance_on_sim(sim_config(firmware=firmware), config=config, duration_s=3.0, faults=[parse_fault(f"{name}@1")])
    assert result.outcome == "aborted" and result.reason == StopReason.DEVICE_FAULT
    assert latched.name.lower() in result.message
    assert result.engaged_s == pytest.approx(1.0, abs=0.01)  # stopped at the first sample that shows it
    device = rig.link.device
    assert device.faults & latched and device.state[3] == 0.0 and device.commanded_velocity_m_s == 0.0
    # the cause lasts estop_button_s / encoder_error_s (0.3 s) from the injection, which the run stopped
    # within 0.1 s of: ClearFaults is refused until then
    until = device.estop_button_until_s if latched == Fault.ESTOP else device.encoder_error_until_s
    assert 0.2 < until - device.time_s <= 0.3
    with rig:
        rig.keepalive(True)
        with pytest.raises(DeviceFault, match="fault latched"):
            rig.clear_faults()
        rig.clock.sleep(0.5)
        rig.clear_faults()
        rig.clock.sleep(0.01)
        assert device.faults == Fault.NONE
    assert math.isfinite(result.max_abs_alpha)
