"""The feeds: a rig's telemetry (balance) and the pty simulator's frames and state, bounded and counted."""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from firmware_protocol import codec
from firmware_protocol.messages import Fault, Status, Telemetry
from rig.interface import RealClock, Sample
from rig.live import feeds
from rig.live.feeds import SIM_STATE_LAYOUT, SIM_STATE_TOPIC, TELEMETRY_LAYOUT, RigTelemetryFeed, SimFeed
from rig.logio.session import TELEMETRY_TOPIC

from .test_server import wait_until, watched


class FakeRig:
    """Just what RigTelemetryFeed uses: collect, drain (one batch, then nothing), clock."""

    def __init__(self, batch):
        self.clock = RealClock()
        self.collecting = None
        self._batch = batch
        self._lock = threading.Lock()

    def collect(self, enabled):
        self.collecting = enabled

    def drain(self):
        with self._lock:
            batch, self._batch = self._batch, []
        return batch


def sample(i, now):
    return Sample(
        device_time_us=1000 * i, angle_rad=0.001 * i, cart_position_m=0.01, cart_velocity_m_s=None if i % 2 else 0.5,
        commanded_velocity_m_s=0.25, status=Status.DRIVE_ENABLED, faults=Fault.NONE, received_s=now - 1e-3 * (6000 - i), sequence=i,
    )


def test_the_rig_feed_publishes_every_sample_and_counts_what_one_pass_cannot_take(server, monkeypatch):
    monkeypatch.setattr(feeds, "MAX_SAMPLES_PER_PASS", 1000)
    channel, (client,) = watched(server, TELEMETRY_TOPIC, layout=TELEMETRY_LAYOUT)
    now, wall = time.monotonic(), time.time_ns()
    rig = FakeRig([sample(i, now) for i in range(1200)])
    feed = RigTelemetryFeed(server, rig)
    assert rig.collecting is True
    wait_until(lambda: len(client.messages.get(TELEMETRY_TOPIC, [])) == 1000, what="the newest 1000 samples")
    got = TELEMETRY_LAYOUT.unpack_many([p for _t, p in client.messages[TELEMETRY_TOPIC]])
    assert list(got["device_time_us"]) == [1000 * i for i in range(200, 1200)]
    assert (channel.dropped, channel.published) == (200, 1000)
    assert np.isnan(got["cart_velocity_m_s"][1::2]).all() and (got["cart_velocity_m_s"][0::2] == 0.5).all()
    times = np.array([t for t, _p in client.messages[TELEMETRY_TOPIC]])
    assert np.allclose(np.diff(times), 1e6, atol=2)  # log time: arrival on the host clock (1 ms apart here)
    last_arrival = sample(1199, now).received_s
    assert abs(times[-1] - (wall - (now - last_arrival) * 1e9)) < 0.2e9  # anchored to the wall clock
    feed.stop()
    assert rig.collecting is False and feed.poll not in server._sources


class FakeDevice:
    def __init__(self):
        self.time_s = 0.0
        self.state = np.array([1.0, 2.0, 0.1, 0.2, 0.0])
        self.commanded_velocity_m_s = 0.2
        self.clamped, self.held, self.faults, self.telemetry_rate_hz = False, False, Fault.NONE, 1000


def frame(i):
    message = Telemetry(
        device_time_us=1000 * i, encoder_counts=4096 + i, cart_position_m=0.01 * i, cart_velocity_m_s=0.5,
        commanded_velocity_m_s=0.25, status=Status.SIMULATED, faults=Fault.NONE,
    )
    return codec.encode(message, i & 0xFFFF)


def test_the_sim_feed_decodes_its_frames_and_samples_its_state(server):
    feed = SimFeed(server, counts_per_turn=16384)
    channel, (client,) = watched(server, TELEMETRY_TOPIC, layout=TELEMETRY_LAYOUT)
    wait_until(lambda: feed.state.subscribers, what="/sim/state subscribed")
    device = FakeDevice()
    for i in range(100):
        device.time_s = i * 0.00025  # serve-loop passes at 4 kHz, a frame every fourth
        feed.observe(device, device.time_s, frame(i // 4) if i % 4 == 0 else b"")
    wait_until(lambda: len(client.messages.get(TELEMETRY_TOPIC, [])) == 25 and len(client.messages.get(SIM_STATE_TOPIC, [])) == 25,
               what="25 frames and 25 states")
    got = TELEMETRY_LAYOUT.unpack_many([p for _t, p in client.messages[TELEMETRY_TOPIC]])
    assert list(got["frame_sequence"]) == list(range(25))
    assert np.allclose(got["angle_rad"], (4096 + np.arange(25)) * 2 * math.pi / 16384)
    state = SIM_STATE_LAYOUT.unpack_many([p for _t, p in client.messages[SIM_STATE_TOPIC]])
    assert list(state["device_time_us"]) == [1000 * i for i in range(25)]  # one state per ms of device time
    assert (state["theta_rad"] == 1.0).all() and (state["omega_rad_s"] == 2.0).all() and not state["sticking"].any()
    times = [t for t, _p in client.messages[TELEMETRY_TOPIC]]
    assert all(b - a == 1_000_000 for a, b in zip(times, times[1:]))  # device time on the wall clock


def test_the_sim_feed_keeps_a_bounded_backlog_and_counts_the_frames_it_drops(server, monkeypatch):
    monkeypatch.setattr(feeds, "MAX_WIRE_CHUNKS", 64)
    feed = SimFeed(server, counts_per_turn=16384)
    channel, (client,) = watched(server, TELEMETRY_TOPIC, layout=TELEMETRY_LAYOUT)
    entered, gate = threading.Event(), threading.Event()

    def stalled():
        entered.set()
        gate.wait(30)

    server.add_source(stalled)
    assert entered.wait(10)
    device = FakeDevice()
    for i in range(100):
        device.time_s = i * 0.001
        feed.observe(device, device.time_s, frame(i) + frame(1000 + i))  # two frames a pass
    assert len(feed._wire) == 64 and channel.dropped == 2 * 36
    gate.set()
    wait_until(lambda: channel.published == 128, what="the 64 passes kept")
    wait_until(lambda: len(client.messages.get(TELEMETRY_TOPIC, [])) == 128, what="them at the client")
    got = TELEMETRY_LAYOUT.unpack_many([p for _t, p in client.messages[TELEMETRY_TOPIC]])
    assert sorted(got["frame_sequence"]) == sorted(list(range(36, 100)) + list(range(1036, 1100)))
