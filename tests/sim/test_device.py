"""The simulated rig's device model: physics, sensors, limits and injected faults."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from firmware_protocol.messages import Fault, SimFaultKind
from rig import plant
from rig.configuration import SimConfig


def quiet(**changes):
    return dataclasses.replace(SimConfig(), angle_noise_rad=0.0, **changes)


def test_free_vibration_matches_the_plant_model(make_rig):
    rig = make_rig("inprocess", angle_noise_rad=0.0, counts_per_turn=2**30 // 1024)
    rig.start_telemetry(1000)
    rig.clamp(True)
    rig.keepalive(True)
    rig.simulator.hold(1.0)
    rig.collect(True)
    rig.clock.sleep(0.05)
    rig.simulator.release()
    rig.clock.sleep(3.0)
    samples = rig.drain()
    t = np.array([s.device_time_us for s in samples]) * 1e-6
    angle = np.array([s.angle_rad for s in samples])
    moving = np.flatnonzero(angle != angle[0])[0] - 1  # the last sample still held
    p = SimConfig().plant.parameters().vector()
    resolution = 2 * math.pi / rig.info.counts_per_turn
    # The release lands on a physics step (0.25 ms) within a sample period of the last
    # sample that still reads the held angle (just after a release the bar has not moved
    # a count yet): one of these shifts must reproduce the plant model to the encoder's
    # resolution.
    errors = []
    for shift_s in (-7.5e-4, -5e-4, -2.5e-4, 0.0, 2.5e-4, 5e-4, 7.5e-4):
        t_free = t[moving:] - t[moving] - shift_s
        keep = t_free > 0
        expected = plant.simulate_clamped(np.concatenate([[0.0], t_free[keep]]), 1.0, 0.0, p, 4)[1:]
        errors.append(np.max(np.abs(angle[moving:][keep] - expected)))
    assert min(errors) < resolution + 1e-6


def test_encoder_is_quantised_to_counts(make_rig):
    rig = make_rig("inprocess", angle_noise_rad=0.0, counts_per_turn=1024)
    rig.start_telemetry(1000)
    rig.clamp(True)
    rig.simulator.hold(0.3)
    rig.clock.sleep(0.01)
    sample, _ = rig.latest()
    step = 2 * math.pi / 1024
    assert sample.angle_rad / step == pytest.approx(round(0.3 / step), abs=1e-9)


def test_noise_has_the_configured_size(make_rig):
    rig = make_rig("inprocess", angle_noise_rad=1e-3, counts_per_turn=2**20)
    rig.start_telemetry(1000)
    rig.clamp(True)
    rig.keepalive(True)
    rig.simulator.hold(0.0)
    rig.collect(True)
    rig.clock.sleep(1.0)
    angles = np.array([s.angle_rad for s in rig.drain()])
    assert np.std(angles) == pytest.approx(1e-3, rel=0.1)


def test_zero_encoder(make_rig):
    rig = make_rig("inprocess", angle_noise_rad=0.0)
    rig.start_telemetry(1000)
    rig.clamp(True)
    rig.simulator.hold(0.5)
    rig.clock.sleep(0.01)
    rig.zero_encoder()
    rig.clock.sleep(0.01)
    assert rig.latest()[0].angle_rad == pytest.approx(0.0, abs=1e-3)


def test_encoder_stuck_freezes_the_reading(make_rig):
    rig = make_rig("inprocess", angle_noise_rad=0.0)
    rig.start_telemetry(1000)
    rig.clamp(True)
    rig.keepalive(True)
    rig.simulator.hold(1.0)
    rig.clock.sleep(0.01)
    rig.simulator.release()
    rig.clock.sleep(0.1)
    rig.simulator.fault(SimFaultKind.ENCODER_STUCK, 0.0)
    rig.clock.sleep(0.01)
    rig.collect(True)
    rig.clock.sleep(0.2)
    assert len({s.angle_rad for s in rig.drain()}) == 1


def test_push_kicks_the_pendulum(make_rig):
    rig = make_rig("inprocess", angle_noise_rad=0.0)
    rig.start_telemetry(1000)
    rig.clamp(True)
    rig.keepalive(True)
    rig.clock.sleep(0.05)
    assert rig.latest()[0].angle_rad == 0.0
    rig.simulator.fault(SimFaultKind.PUSH, 1.0)
    rig.clock.sleep(0.1)
    assert rig.latest()[0].angle_rad > 0.05


def test_travel_limit_latches_and_stops(make_rig):
    rig = make_rig("inprocess", travel_max_m=0.05)
    rig.start_telemetry(1000)
    start = rig.clock.now()
    for i in range(1, 400):
        rig.set_velocity(0.5)
        rig.clock.sleep_until(start + i * 0.001)
    sample, _ = rig.latest()
    assert sample.faults & Fault.TRAVEL_LIMIT
    assert sample.cart_position_m == pytest.approx(0.05, abs=1e-6)
    assert sample.cart_velocity_m_s == 0.0
    rig.clear_faults()
    # further out is refused; back in is allowed
    before = rig.counters().nacks
    rig.set_velocity(0.2)
    rig.clock.sleep(0.01)
    assert rig.counters().nacks == before + 1
    start = rig.clock.now()
    for i in range(1, 100):
        rig.set_velocity(-0.2)
        rig.clock.sleep_until(start + i * 0.001)
    assert rig.latest()[0].cart_position_m < 0.04


def test_latency_delays_replies(make_rig):
    rig = make_rig("inprocess", latency_s=0.005)
    start = rig.clock.now()
    rig.clamp(True)
    assert rig.clock.now() - start >= 0.010 - 1e-9


def test_physics_rate_must_be_a_multiple_of_telemetry_rates():
    from rig.sim.device import SimulatedDevice

    with pytest.raises(ValueError, match="not a multiple"):
        SimulatedDevice(dataclasses.replace(SimConfig(), physics_rate_hz=3500))
    with pytest.raises(ValueError, match="whole microseconds"):
        SimulatedDevice(dataclasses.replace(SimConfig(), physics_rate_hz=3000))
    with pytest.raises(ValueError, match="whole number of milliseconds"):
        SimulatedDevice(dataclasses.replace(SimConfig(), watchdog_s=0.0125))


def test_garbage_to_the_device_is_dropped_and_counted():
    from rig.sim.device import SimulatedDevice

    device = SimulatedDevice(quiet())
    rng = np.random.default_rng(1)
    device.receive(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(), 0.0)
    device.advance_to(0.01)
    assert device.frames_handled == 0


def test_device_to_host_type_sent_to_the_device_is_nacked():
    from firmware_protocol import codec
    from firmware_protocol.messages import Ack, Nack, NackReason
    from rig.sim.device import SimulatedDevice

    device = SimulatedDevice(quiet())
    device.receive(codec.encode(Ack(acked_seq=1, acked_type=2), 7), 0.0)
    device.advance_to(0.001)
    replies = codec.MessageDecoder().feed(device.take_output(0.001))
    assert [m for _s, m in replies] == [Nack(acked_seq=7, acked_type=0x83, reason=NackReason.UNKNOWN_TYPE)]


def test_bad_length_command_is_nacked():
    from firmware_protocol import codec, framing
    from firmware_protocol.messages import Nack, NackReason
    from rig.sim.device import SimulatedDevice

    device = SimulatedDevice(quiet())
    device.receive(framing.encode_frame(bytes([0x10, 5, 0, 1, 2])), 0.0)  # SetVelocity, 2-byte body
    device.advance_to(0.001)
    replies = codec.MessageDecoder().feed(device.take_output(0.001))
    assert [m for _s, m in replies] == [Nack(acked_seq=5, acked_type=0x10, reason=NackReason.BAD_LENGTH)]
