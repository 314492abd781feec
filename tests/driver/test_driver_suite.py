"""One driver test suite, run unchanged against the in-process and the pty simulated rig."""

from __future__ import annotations

import math

import pytest

from firmware_protocol.messages import Fault, SimFaultKind, Status
from rig.errors import RigConnectionError, UsageError


def settle(rig, seconds):
    rig.clock.sleep(seconds)


def test_handshake_reports_device_information(any_rig, sim_config):
    info = any_rig.info
    assert info.protocol_version == 2
    assert info.counts_per_turn == sim_config.counts_per_turn
    assert info.telemetry_rates_hz == tuple(sim_config.telemetry_rates_hz)
    assert info.watchdog_s == pytest.approx(sim_config.watchdog_s)
    assert any_rig.is_simulated


def test_telemetry_streams_at_the_asked_rate(any_rig):
    any_rig.start_telemetry(1000)
    first = any_rig.wait_for_sample(1.0)
    any_rig.collect(True)
    settle(any_rig, 0.3)
    samples = any_rig.drain()
    span_s = (samples[-1].device_time_us - samples[0].device_time_us) * 1e-6
    rate = (len(samples) - 1) / span_s
    assert rate == pytest.approx(1000, rel=0.01)
    gaps = {b.device_time_us - a.device_time_us for a, b in zip(samples, samples[1:])}
    assert gaps == {1000}
    assert first.status & Status.TELEMETRY_ON
    sample, age = any_rig.latest()
    assert sample.device_time_us >= samples[-1].device_time_us
    assert 0 <= age < 0.1


def test_rate_not_offered_is_refused(any_rig):
    with pytest.raises(UsageError, match="offers telemetry at"):
        any_rig.start_telemetry(333)


def test_hold_and_release_gives_a_free_vibration(any_rig):
    any_rig.start_telemetry(500)
    any_rig.clamp(True)
    any_rig.keepalive(True)
    any_rig.simulator.hold(0.8)
    settle(any_rig, 0.1)
    held, _ = any_rig.latest()
    assert held.status & Status.HELD and held.status & Status.CLAMPED
    assert held.angle_rad == pytest.approx(0.8, abs=2e-3)
    any_rig.simulator.release()
    settle(any_rig, 0.45)  # about half a period of a 0.5 m bar (T = 1.16 s)
    swung, _ = any_rig.latest()
    assert swung.angle_rad < -0.5
    assert not swung.faults  # keepalive fed the watchdog


def test_velocity_commands_move_the_cart_and_are_clipped(any_rig):
    any_rig.start_telemetry(1000)
    sent = any_rig.set_velocity(99.0)
    assert sent == pytest.approx(any_rig.safe_max_velocity_m_s)
    start = any_rig.clock.now()
    for i in range(1, 101):
        any_rig.set_velocity(0.2)
        any_rig.clock.sleep_until(start + i * 0.002)
    sample, _ = any_rig.latest()
    assert sample.cart_velocity_m_s == pytest.approx(0.2, rel=0.05)
    assert sample.cart_position_m > 0.02
    with pytest.raises(Exception, match="non-finite"):
        any_rig.set_velocity(math.nan)


def test_watchdog_stops_the_cart_and_latches(any_rig):
    any_rig.start_telemetry(1000)
    start = any_rig.clock.now()
    for i in range(1, 51):
        any_rig.set_velocity(0.2)
        any_rig.clock.sleep_until(start + i * 0.002)
    moving, _ = any_rig.latest()
    assert moving.cart_velocity_m_s > 0.1
    stopped_sending = any_rig.clock.now()
    any_rig.collect(True)
    settle(any_rig, any_rig.info.watchdog_s + 0.1)
    samples = any_rig.drain()
    # within the watchdog time plus one telemetry period, the cart is at rest and the
    # fault is latched (device time, so the pty's real-time scheduling does not matter)
    t_stop_us = samples[0].device_time_us + int((any_rig.info.watchdog_s + 0.001 + 0.002) * 1e6)
    after = [s for s in samples if s.device_time_us >= t_stop_us]
    assert after, "no samples after the watchdog time"
    assert all(s.cart_velocity_m_s == 0.0 for s in after)
    assert all(s.faults & Fault.WATCHDOG for s in after)
    assert stopped_sending < any_rig.clock.now()
    # commands are refused while it is latched, and ClearFaults clears it
    any_rig.set_velocity(0.1)
    settle(any_rig, 0.02)
    assert any_rig.counters().nacks >= 1
    any_rig.clear_faults()
    settle(any_rig, 0.01)
    assert not any_rig.latest()[0].faults


def test_estop_latches_clamps_and_refuses_motion(any_rig):
    any_rig.start_telemetry(1000)
    any_rig.estop()
    settle(any_rig, 0.01)
    sample, _ = any_rig.latest()
    assert sample.faults & Fault.ESTOP and sample.status & Status.CLAMPED
    nacks = any_rig.counters().nacks
    any_rig.set_velocity(0.3)
    settle(any_rig, 0.02)
    assert any_rig.counters().nacks == nacks + 1
    assert any_rig.latest()[0].cart_velocity_m_s == 0.0
    any_rig.clear_faults()
    settle(any_rig, 0.01)
    assert not any_rig.latest()[0].faults


def test_counters_start_clean(any_rig):
    any_rig.start_telemetry(1000)
    settle(any_rig, 0.05)
    counters = any_rig.counters()
    assert counters.crc_errors == 0 and counters.sequence_gaps == 0
    assert counters.telemetry_samples > 10


def test_link_down_is_noticed(any_rig):
    any_rig.start_telemetry(1000)
    any_rig.wait_for_sample(1.0)
    any_rig.simulator.fault(SimFaultKind.LINK_DOWN, 0.0)
    settle(any_rig, 0.05)
    _, age = any_rig.latest()
    assert age > 0.03
    with pytest.raises(RigConnectionError, match="no answer"):
        any_rig.clamp(True)


def _device(rig):
    return rig.server.device if rig.server is not None else rig.link.device


def test_close_zeroes_the_drive(any_rig):
    import time

    any_rig.start_telemetry(1000)
    any_rig.set_velocity(0.2)
    settle(any_rig, 0.02)
    assert _device(any_rig).commanded_velocity_m_s == pytest.approx(0.2)
    any_rig.close()
    if any_rig.server is not None:
        time.sleep(0.05)  # the pty server handles the last frames in real time
    else:
        any_rig.clock.sleep(0.01)
    assert _device(any_rig).commanded_velocity_m_s == 0.0
    assert _device(any_rig).telemetry_rate_hz == 0


def test_error_inside_with_block_zeroes_the_drive(any_rig):
    import time

    any_rig.start_telemetry(1000)
    with pytest.raises(ZeroDivisionError):
        with any_rig:
            any_rig.set_velocity(-0.3)
            settle(any_rig, 0.02)
            raise ZeroDivisionError("an error inside the block")
    if any_rig.server is not None:
        time.sleep(0.05)
    else:
        any_rig.clock.sleep(0.01)
    assert _device(any_rig).commanded_velocity_m_s == 0.0


def test_clean_close_leaves_no_fault_but_a_vanished_host_does(any_rig):
    import time

    from firmware_protocol.messages import Fault

    device = _device(any_rig)
    any_rig.start_telemetry(1000)
    any_rig.set_velocity(0.1)
    settle(any_rig, 0.02)
    any_rig.close()
    wait = any_rig.info.watchdog_s + 0.1
    if any_rig.server is not None:
        time.sleep(wait)
    else:
        any_rig.clock.sleep(wait)
    assert device.faults == Fault.NONE
    assert device.commanded_velocity_m_s == 0.0


def test_host_that_stops_sending_trips_the_watchdog(any_rig):
    from firmware_protocol.messages import Fault

    any_rig.start_telemetry(1000)
    any_rig.set_velocity(0.1)
    settle(any_rig, any_rig.info.watchdog_s + 0.1)
    assert _device(any_rig).faults & Fault.WATCHDOG


def _arrives(rig, expected, within_s=1.0):
    """Whether the device applies ``expected`` m/s within ``within_s`` (its fixed point: 1 um/s)."""
    deadline = rig.clock.now() + within_s
    while rig.clock.now() < deadline:
        if abs(_device(rig).commanded_velocity_m_s - expected) <= 1e-6:
            return True
        rig.clock.sleep(0.002)
    return abs(_device(rig).commanded_velocity_m_s - expected) <= 1e-6


def test_the_velocity_clip_holds_both_signs_and_its_exact_limits(any_rig):
    """The safety clip in the last step before sending: what is returned is what the device
    is told, for every command, whatever its sign or size."""
    from rig.errors import RigError

    limit = any_rig.safe_max_velocity_m_s
    assert 0 < limit <= any_rig.info.max_velocity_m_s
    any_rig.start_telemetry(1000)
    any_rig.keepalive(True)  # the waits below send nothing: keep the device watchdog fed
    cases = [
        (99.0, limit), (-99.0, -limit), (limit, limit), (-limit, -limit),
        (limit * (1 + 1e-12), limit), (-limit * (1 + 1e-12), -limit), (limit * 0.999, limit * 0.999),
        (-0.25, -0.25), (1e308, limit), (-1e308, -limit), (0.0, 0.0), (-0.0, 0.0),
    ]
    for command, expected in cases:
        sent = any_rig.set_velocity(command)
        assert sent == pytest.approx(expected, abs=1e-12), command
        assert -limit <= sent <= limit
        assert _arrives(any_rig, expected), (command, _device(any_rig).commanded_velocity_m_s)
        any_rig.set_velocity(0.0)
        assert _arrives(any_rig, 0.0)
    for bad in (math.nan, math.inf, -math.inf, float("-nan")):
        any_rig.set_velocity(-0.3)
        assert _arrives(any_rig, -0.3)
        with pytest.raises(RigError, match=r"refused a non-finite velocity command .*; sent 0 instead"):
            any_rig.set_velocity(bad)
        assert _arrives(any_rig, 0.0), bad  # and the drive was zeroed, not left at -0.3
