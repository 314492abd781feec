"""The simulated rig where PROTOCOL.md was silent and now says what a device does.

Each test names the section: the encoder frame of SimHold (4), the e-stop button and
encoder error as ClearFaults' causes (5.4), negative SimFault durations and LINK_DOWN's
sequence numbers (4), how the cart stops (5.8), the power-up state (5.9), the telemetry
grid across a rate change (5.7) and DRIVE_ENABLED while clamped (4). Each runs on both
device logics, the Python one and the C core (the conformance suite holds them to the
same frames; these hold them to the spec).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_protocol.messages import Fault, SimFaultKind, Status
from rig.errors import DeviceFault, RigError
from tests.conftest import require_c_device


@pytest.fixture(params=["python", "c"])
def firmware(request):
    if request.param == "c":
        require_c_device()
    return request.param


@pytest.fixture
def make_rig(make_rig, firmware):
    """The shared make_rig, with this module's device logic."""
    return lambda kind="inprocess", **changes: make_rig(kind, firmware=firmware, **changes)


def device_of(rig):
    return rig.link.device


def test_sim_hold_is_in_the_encoder_frame_after_zero_encoder(make_rig):
    # the case: zeroed at 0.5 rad, SimHold(0.2) read -0.30 rad
    rig = make_rig("inprocess", angle_noise_rad=0.0)
    rig.start_telemetry(1000)
    rig.clamp(True)
    rig.simulator.hold(0.5)
    rig.clock.sleep(0.01)
    rig.zero_encoder()
    rig.clock.sleep(0.01)
    assert rig.latest()[0].angle_rad == pytest.approx(0.0, abs=1e-3)  # the hand did not move
    rig.simulator.hold(0.2)
    rig.clock.sleep(0.01)
    assert rig.latest()[0].angle_rad == pytest.approx(0.2, abs=1e-3)


@pytest.mark.parametrize("offset_rad", [0.03, -2 * math.pi])
def test_sim_hold_is_in_the_encoder_frame_with_an_encoder_offset(make_rig, offset_rad):
    from rig.configuration import SimPlantConfig

    rig = make_rig("inprocess", angle_noise_rad=0.0, plant=SimPlantConfig(angle_offset_rad=offset_rad))
    rig.start_telemetry(1000)
    rig.clamp(True)
    rig.simulator.hold(0.8)
    rig.clock.sleep(0.01)
    assert rig.latest()[0].angle_rad == pytest.approx(0.8, abs=1e-3)
    assert device_of(rig).state[0] == pytest.approx(0.8 - offset_rad, abs=1e-3)  # the true angle


def test_zero_encoder_while_the_encoder_is_stuck_reads_zero(make_rig):
    rig = make_rig("inprocess", angle_noise_rad=0.0)
    rig.start_telemetry(1000)
    rig.clamp(True)
    rig.simulator.hold(0.7)
    rig.clock.sleep(0.01)
    rig.simulator.fault(SimFaultKind.ENCODER_STUCK, 0.0)
    rig.zero_encoder()
    rig.clock.sleep(0.01)
    assert rig.latest()[0].angle_rad == 0.0


def test_estop_button_blocks_clear_faults_until_released(make_rig):
    rig = make_rig("inprocess")
    rig.start_telemetry(1000)
    rig.keepalive(True)
    rig.simulator.fault(SimFaultKind.ESTOP_BUTTON, 0.2)
    rig.clock.sleep(0.01)
    sample, _ = rig.latest()
    assert sample.faults == Fault.ESTOP and sample.status & Status.CLAMPED
    with pytest.raises(DeviceFault, match="fault latched"):
        rig.clear_faults()
    assert rig.last_nack.reason == 6  # CAUSE_PRESENT
    rig.clock.sleep(0.01)
    assert rig.latest()[0].faults == Fault.ESTOP
    rig.clock.sleep(0.2)
    rig.clear_faults()
    rig.clock.sleep(0.01)
    sample, _ = rig.latest()
    assert sample.faults == Fault.NONE and sample.status & Status.CLAMPED  # ClearFaults leaves the clamp


def test_clear_faults_clears_the_faults_whose_cause_is_gone(make_rig):
    rig = make_rig("inprocess")
    rig.start_telemetry(1000)
    rig.set_velocity(0.0)
    rig.clock.sleep(rig.info.watchdog_s + 0.01)  # no keepalive: the watchdog trips
    rig.keepalive(True)
    rig.simulator.fault(SimFaultKind.ENCODER_ERROR, 0.0)  # until power-off
    rig.clock.sleep(0.01)
    assert rig.latest()[0].faults == Fault.WATCHDOG | Fault.ENCODER
    with pytest.raises(DeviceFault):
        rig.clear_faults()
    rig.clock.sleep(0.01)
    assert rig.latest()[0].faults == Fault.ENCODER  # WATCHDOG cleared, ENCODER kept
    device = device_of(rig)
    device.encoder_error_until_s = -1.0  # the simulated encoder recovers
    rig.clear_faults()
    rig.clock.sleep(0.01)
    assert rig.latest()[0].faults == Fault.NONE


def test_estop_button_press_stops_a_moving_cart_at_once(make_rig):
    rig = make_rig("inprocess")
    rig.start_telemetry(1000)
    start = rig.clock.now()
    for i in range(1, 101):
        rig.set_velocity(0.3)
        rig.clock.sleep_until(start + i * 0.001)
    assert rig.latest()[0].cart_velocity_m_s > 0.25
    rig.collect(True)
    rig.simulator.fault(SimFaultKind.ESTOP_BUTTON, 0.05)
    rig.clock.sleep(0.005)
    samples = rig.drain()
    pressed = [s for s in samples if s.faults & Fault.ESTOP]
    assert pressed and all(s.cart_velocity_m_s == 0.0 and s.status & Status.CLAMPED for s in pressed)
    assert all(s.faults == Fault.NONE for s in samples[: len(samples) - len(pressed)])


@pytest.mark.parametrize("kind", [SimFaultKind.LINK_DOWN, SimFaultKind.ENCODER_STUCK, SimFaultKind.ESTOP_BUTTON, SimFaultKind.ENCODER_ERROR])
def test_negative_durations_are_refused_and_change_nothing(make_rig, kind):
    rig = make_rig("inprocess", angle_noise_rad=0.0)
    rig.start_telemetry(1000)
    rig.keepalive(True)
    with pytest.raises(RigError, match="OUT_OF_RANGE"):
        rig.simulator.fault(kind, -0.5)
    rig.clock.sleep(0.02)
    sample, age = rig.latest()
    assert age < 0.002 and sample.faults == Fault.NONE
    device = device_of(rig)
    assert device.estop_button_until_s < 0 and device.encoder_error_until_s < 0 and device._encoder_stuck_until < 0
    rig.clamp(True)  # the link is up


def test_link_down_loses_frames_that_still_use_their_sequence_numbers(make_rig):
    rig = make_rig("inprocess")
    rig.start_telemetry(1000)
    rig.keepalive(True)
    rig.wait_for_sample(0.1)
    rig.collect(True)
    before = rig.counters()
    rig.simulator.fault(SimFaultKind.LINK_DOWN, 0.05)  # acked: the Ack is the last frame before the outage
    last_before_us = rig.latest()[0].device_time_us
    rig.clock.sleep(0.1)
    samples = rig.drain()
    after = rig.counters()
    times = [last_before_us] + [s.device_time_us for s in samples if s.device_time_us > last_before_us]
    outage = max(b - a for a, b in zip(times, times[1:]))
    assert outage == pytest.approx(50_000, abs=1_000)
    lost_samples = outage // 1000 - 1
    # the keepalive pings sent into the outage were lost, so no answers used numbers either
    assert after.sequence_gaps - before.sequence_gaps == lost_samples
    assert after.crc_errors == before.crc_errors


def test_velocity_zero_decays_with_the_drive_lag_and_a_fault_stops_at_once(make_rig):
    rig = make_rig("inprocess", angle_noise_rad=0.0)
    a = rig.link.device.params.drive_per_s
    rig.start_telemetry(1000)

    def run_at(v, ms):
        start = rig.clock.now()
        for i in range(1, ms + 1):
            rig.set_velocity(v)
            rig.clock.sleep_until(start + i * 0.001)

    def next_velocities(n):
        rig.collect(True)
        rig.clock.sleep(n * 0.001 + 1e-4)
        return [s.cart_velocity_m_s for s in rig.drain()]

    for stop in ("zero", "out_of_range"):
        run_at(0.3, 300)
        v0 = rig.latest()[0].cart_velocity_m_s
        if stop == "zero":
            rig.set_velocity(0.0)
        else:
            from firmware_protocol.messages import SetVelocity

            rig._send(SetVelocity(2.0))  # past max_velocity, sent raw (the driver would clip it)
        v = next_velocities(20)
        # the first-order lag: after 20 ms about exp(-a * 0.02) of v0 is left, not 0
        assert v[-1] == pytest.approx(v0 * math.exp(-a * 0.02), rel=0.15), stop
        rig.keepalive(True)
        rig.clock.sleep(0.5)
        rig.keepalive(False)
    run_at(-0.3, 300)
    rig.collect(True)
    rig.clock.sleep(rig.info.watchdog_s + 0.005)  # the watchdog trips: a quick stop
    samples = rig.drain()
    tripped = [s for s in samples if s.faults & Fault.WATCHDOG]
    assert tripped and all(s.cart_velocity_m_s == 0.0 for s in tripped)
    rig.keepalive(True)
    rig.clear_faults()
    run_at(0.3, 300)
    rig.clamp(True)  # a quick stop too
    assert next_velocities(2)[-1] == 0.0


def test_power_up_state(make_rig, firmware):
    from firmware_protocol import codec
    from firmware_protocol.codec import MessageDecoder
    from firmware_protocol.messages import StartTelemetry
    from rig.configuration import SimConfig
    from rig.sim.device import make_device

    rig = make_rig("inprocess")
    rig.start_telemetry(1000)
    sample = rig.wait_for_sample(0.1)
    assert sample.faults == Fault.NONE and sample.commanded_velocity_m_s == 0.0
    assert sample.status == Status.SIMULATED | Status.TELEMETRY_ON | Status.DRIVE_ENABLED | Status.DRIVE_READY
    device = make_device(SimConfig(), firmware)
    assert device.telemetry_rate_hz == 0 and not device.clamped and not device.held and device.faults == Fault.NONE
    assert device.counters == dict.fromkeys(device.counters, 0) and device.firmware.observe().tx_seq == 0
    device.receive(codec.encode(StartTelemetry(100), 0), 0.0)
    device.advance_to(0.0105)
    frames = MessageDecoder().feed(device.take_output(0.0105))
    assert [seq for seq, _ in frames] == [0, 1]  # the device's seq starts at 0
    device.advance_to(0.2)
    assert device.faults == Fault.WATCHDOG  # armed by the command
    device = make_device(SimConfig(), firmware)
    device.advance_to(0.2)
    assert device.faults == Fault.NONE  # the watchdog starts disarmed


def test_telemetry_stays_on_the_grid_across_a_rate_change(make_rig):
    rig = make_rig("inprocess")
    rig.start_telemetry(200)
    rig.keepalive(True)
    rig.collect(True)
    rig.clock.sleep(0.0123)  # change in the middle of a 5 ms period
    rig.start_telemetry(500)
    changed_us = int(round(rig.clock.now() * 1e6))
    rig.clock.sleep(0.02)
    samples = rig.drain()
    old = [s.device_time_us for s in samples if s.device_time_us < changed_us]
    new = [s.device_time_us for s in samples if s.device_time_us > changed_us]
    assert all(t % 5000 == 0 for t in old) and all(t % 2000 == 0 for t in new)
    assert np.all(np.diff(new) == 2000) and np.all(np.diff(old) == 5000)
    assert 0 < new[0] - old[-1] < 5000 + 2000


def test_drive_enabled_stays_set_while_clamped(make_rig):
    rig = make_rig("inprocess")
    rig.start_telemetry(1000)
    rig.clamp(True)
    rig.set_velocity(0.2)  # accepted, not followed
    rig.clock.sleep(0.01)
    sample, _ = rig.latest()
    assert sample.status & Status.CLAMPED and sample.status & Status.DRIVE_ENABLED
    assert sample.commanded_velocity_m_s == 0.0 and rig.counters().nacks == 0
