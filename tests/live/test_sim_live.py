"""`rig sim --pty --live`: the simulator's telemetry as its client receives it, and its true state."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

import numpy as np

from rig.connect import open_rig
from rig.live.feeds import SIM_STATE_LAYOUT, SIM_STATE_SCHEMA, SIM_STATE_TOPIC, TELEMETRY_LAYOUT
from rig.logio.schema import layout_from_ros2msg
from rig.logio.session import TELEMETRY_SCHEMA, TELEMETRY_TOPIC, telemetry_values

from .conftest import ROOT
from .wsclient import SpecClient


def decoded(client, topic):
    (channel,) = [c for c in client.channels.values() if c["topic"] == topic]
    layout = layout_from_ros2msg(channel["schemaName"], channel["schema"])
    return layout.unpack_many([p for _t, p in client.messages.get(topic, [])]), channel


def test_the_pty_simulator_serves_what_its_client_receives_and_its_state(port):
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "sim", "--pty", "--json", "--live", str(port)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        pty = json.loads(proc.stdout.readline())["port"]
        client = SpecClient(f"ws://127.0.0.1:{port}")
        client.wait_subscribed([TELEMETRY_TOPIC, SIM_STATE_TOPIC])
        time.sleep(0.3)  # the subscriptions reach the server
        with open_rig(port=pty) as rig:
            rig.collect(True)
            rig.start_telemetry(1000)
            rig.clamp(True)
            rig.simulator.hold(1.0)
            time.sleep(0.5)
            rig.simulator.release()
            time.sleep(0.5)
            rig.clamp(False)
            time.sleep(0.2)
            samples = rig.drain()
            rig.stop_telemetry()
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert client.wait_closed(10) and client.error is None
    assert client.server_info["name"] == "rig sim" and "rig sim: live view" in err and ", 0 dropped" in err

    telemetry, channel = decoded(client, TELEMETRY_TOPIC)
    assert (channel["schemaName"], channel["schema"]) == (TELEMETRY_SCHEMA, TELEMETRY_LAYOUT.schema_text)
    served = {int(row["device_time_us"]): tuple(row[n].item() for n in TELEMETRY_LAYOUT.names) for row in telemetry}
    received = [telemetry_values(s) for s in samples]
    assert len(received) > 1000
    matched = [served.get(v[0]) for v in received]
    assert sum(m is not None for m in matched) >= 0.99 * len(received)
    for values, twin in zip(received, matched):
        if twin is not None:  # the same sample as the pty's client decoded it: angle, cart, command, status, faults, sequence
            assert all(a == b or (math.isnan(a) and math.isnan(b)) for a, b in zip(values, twin)), (values, twin)

    state, channel = decoded(client, SIM_STATE_TOPIC)
    assert (channel["schemaName"], channel["schema"]) == (SIM_STATE_SCHEMA, SIM_STATE_LAYOUT.schema_text)
    times = state["device_time_us"].astype(np.int64)
    assert len(state) > 200 and np.all(np.diff(times) > 0) and len(set(times // 1000)) == len(times)  # the first pass of each ms
    assert state["clamped"].any() and not state["clamped"][-1]  # clamped, then released
    held = state["theta_rad"][state["held"]]
    assert len(held) > 100 and np.isclose(held[1:], 1.0).all()  # (the first: the hold took effect after that pass)
    held_from = times[np.argmax(state["held"])] + 1000  # after the hold's jump from hanging to 1 rad
    inside = (telemetry["device_time_us"] >= held_from) & (telemetry["device_time_us"] <= times[-1])
    t = telemetry["device_time_us"][inside].astype(np.int64)
    nearest = np.clip(np.searchsorted(times, t), 0, len(times) - 1)
    dt = (t - times[nearest]) * 1e-6
    near = np.abs(dt) <= 5e-4
    true_angle = state["theta_rad"][nearest] + state["omega_rad_s"][nearest] * dt  # the state moved on by dt
    assert near.sum() > 200
    assert np.max(np.abs(telemetry["angle_rad"][inside][near] - true_angle[near])) < 0.005  # the true angle under the encoder's noise
