"""The C core behind the simulated board: its observers, callbacks and refusals (the
behaviour itself is held to the Python device's by tests/sim/test_conformance.py)."""

from __future__ import annotations

import dataclasses

import pytest

from firmware_protocol import codec
from firmware_protocol.messages import Fault, Ping, SetVelocity, StartTelemetry, Status
from rig.configuration import SimConfig
from rig.sim.device import CDevice, SimulatedDevice, make_device
from tests.conftest import require_c_device


@pytest.fixture(autouse=True)
def c_device():
    require_c_device()


def test_the_c_device_is_the_c_core():
    device = make_device(SimConfig(), "c")
    assert type(device) is CDevice and device.firmware_name == "c"
    assert type(make_device(SimConfig())) is SimulatedDevice  # the default
    assert type(make_device(dataclasses.replace(SimConfig(), firmware="c"))) is CDevice
    with pytest.raises(ValueError, match="unknown simulated firmware 'rust'"):
        make_device(SimConfig(), "rust")


def test_observers_follow_the_core():
    device = CDevice(dataclasses.replace(SimConfig(), angle_noise_rad=0.0))
    assert device.faults == Fault.NONE and not device.clamped and device.telemetry_rate_hz == 0
    device.receive(codec.encode(StartTelemetry(500), 0) + codec.encode(SetVelocity(0.25), 1), 0.0)
    device.advance_to(0.01)
    assert device.telemetry_rate_hz == 500 and device.commanded_velocity_m_s == pytest.approx(0.25)
    assert device.drive_velocity_um_s == 250_000 and device.state[3] > 0.01  # the board follows the core
    assert device.counters["messages_ok"] == 2 and device.frames_handled == 2
    samples = [m for _s, m in codec.MessageDecoder().feed(device.take_output(0.01))[1:]]
    assert [s.device_time_us for s in samples] == list(range(2000, 10001, 2000))
    assert all(s.status & Status.SIMULATED for s in samples)
    device.advance_to(0.2)  # no command for the watchdog time
    assert device.faults == Fault.WATCHDOG and device.commanded_velocity_m_s == 0.0 and device.quick_stop


def test_an_exception_in_a_callback_is_raised_from_the_call():
    device = CDevice()

    def broken(frame):
        raise RuntimeError("the board's UART is on fire")

    device.transmit = broken
    device.receive(codec.encode(Ping(), 0), 0.0)
    with pytest.raises(RuntimeError, match="on fire"):
        device.advance_to(0.001)


def test_a_configuration_the_core_refuses_is_a_value_error():
    from rig.sim.cfirmware import CFirmware
    from rig.sim.firmware import FirmwareConfig

    board = SimulatedDevice()
    good = FirmwareConfig.from_sim(SimConfig())
    CFirmware(board, good)
    for bad in (dataclasses.replace(good, rates_hz=(333,)), dataclasses.replace(good, travel_min_um=good.travel_max_um),
                dataclasses.replace(good, max_velocity_um_s=0), dataclasses.replace(good, watchdog_ms=0)):
        with pytest.raises(ValueError, match="refuses the configuration"):
            CFirmware(board, bad)
