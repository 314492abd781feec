"""`rig balance --live`: what a Foxglove client receives is what the balance log holds.

The client is `wsclient.SpecClient` (written from the ws-protocol spec, no foxglove-sdk).
It subscribes to every channel as soon as it is advertised; messages before its
subscription reached the server are not sent, so each channel is compared from the first
message received: every message received must be in the file, byte for byte and decoded
with the project's schema, and at least 99% of the file's messages from there on must
have arrived.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from rig.cli import main
from rig.control.ticklog import TICK_TOPIC
from rig.live.feeds import TELEMETRY_LAYOUT
from rig.logio import read_channel, read_events, read_metadata
from rig.logio.session import TELEMETRY_SCHEMA, TELEMETRY_TOPIC

from .conftest import ROOT
from .mcapcheck import advertised, check_against_the_file
from .wsclient import SpecClient

ATTEMPTS = 3
"""Runs tried before giving up on one that lasts: on an overloaded machine (other agents'
real-time loops on both cores) the pty simulator can starve and the run abort early."""


def balance_with_a_client(pty_port, port, log):
    """One `rig balance --port ... --lift --live PORT` run watched by a spec client."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "balance", "--port", pty_port, "--lift", "--duration", "2",
         "--live", str(port), "--out", str(log), "--json", "--force"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    client = SpecClient(f"ws://127.0.0.1:{port}")
    stdout, stderr = proc.communicate(timeout=120)
    assert client.wait_closed(15), "the server did not close the connection at the end of the run"
    return proc.returncode, stdout, stderr, client


@pytest.mark.realtime
def test_balance_on_the_pty_simulator_serves_what_the_log_holds(pty_simulator, port, tmp_path):
    log = tmp_path / "balance.mcap"
    for _attempt in range(ATTEMPTS):
        code, stdout, stderr, client = balance_with_a_client(pty_simulator, port, log)
        assert code in (0, 1), stderr  # balanced, or aborted by the rig (overload): both must be served alike
        result = json.loads(stdout)
        if result["ticks"] >= 200:
            break
    else:
        pytest.fail(f"{ATTEMPTS} runs ended within 200 ticks ({result['reason']}): is the machine overloaded?")
    assert f"live view on ws://127.0.0.1:{port}" in stderr and "beyond this machine" not in stderr
    assert client.error is None and client.negotiated == "foxglove.sdk.v1"
    assert client.server_info["op"] == "serverInfo" and client.server_info["name"] == "rig balance"
    assert {c["topic"] for c in client.channels.values()} == {TELEMETRY_TOPIC, TICK_TOPIC, "/events"}

    ticks, expected = check_against_the_file(client, log, TICK_TOPIC)
    assert len(ticks) >= 0.99 * len(expected) and len(expected) > 150
    events, expected_events = check_against_the_file(client, log, "/events")
    assert [t for t, _p in events] == expected_events  # events are never lost
    assert [e.name for e in read_events(log)][-1] == "stop"

    # /telemetry is not in the balance log: it has the recorder's schema, and every tick's
    # sample is one of the telemetry samples served, with the same angle and cart position
    channel = advertised(client, TELEMETRY_TOPIC)
    assert (channel["schemaName"], channel["schema"]) == (TELEMETRY_SCHEMA, TELEMETRY_LAYOUT.schema_text)
    telemetry = TELEMETRY_LAYOUT.unpack_many([p for _t, p in client.messages[TELEMETRY_TOPIC]])
    assert len(telemetry) > 150 and np.all(np.diff(telemetry["device_time_us"].astype(np.int64)) > 0)
    rows = read_channel(log, TICK_TOPIC).values
    covered = rows[(rows["device_time_s"] * 1e6 >= telemetry["device_time_us"][0]) & (rows["device_time_s"] * 1e6 <= telemetry["device_time_us"][-1])]
    by_time = {int(t): i for i, t in enumerate(telemetry["device_time_us"])}
    found = [by_time.get(int(round(t * 1e6))) for t in covered["device_time_s"]]
    assert sum(f is not None for f in found) >= 0.99 * len(covered) and len(covered) > 150
    matched = [(row, telemetry[i]) for row, i in zip(covered, found) if i is not None]
    assert all(row["theta_rad"] == sample["angle_rad"] and row["x_m"] == sample["cart_position_m"] for row, sample in matched)

    live = read_metadata(log)["live"]  # what the server sent (only ever to subscribed channels) arrived
    assert live["dropped"] == "0"
    for topic in (TICK_TOPIC, "/events", TELEMETRY_TOPIC):
        assert len(client.messages[topic]) >= 0.99 * int(live[f"channels.{topic}.published"]) > 0
    assert f"live view ws://127.0.0.1:{port}: {live['published']} messages sent, 0 dropped" in stderr


def test_sim_is_paced_to_real_time_and_simulates_the_same(port, tmp_path, capsys):
    duration = 0.5
    args = ["balance", "--sim", "--duration", f"{duration}", "--json"]
    assert main([*args, "--out", str(tmp_path / "plain.mcap")]) == 0
    client = SpecClient(f"ws://127.0.0.1:{port}", topics=[TICK_TOPIC])
    capsys.readouterr()
    start = time.monotonic()
    assert main([*args, "--out", str(tmp_path / "live.mcap"), "--live", f"0.0.0.0:{port}"]) == 0
    elapsed = time.monotonic() - start
    err = capsys.readouterr().err
    assert "--live with --sim: the simulated rig runs at real speed" in err
    assert f"listens on ws://0.0.0.0:{port}, beyond this machine, because you gave the host 0.0.0.0" in err
    a, b = read_channel(tmp_path / "plain.mcap", TICK_TOPIC), read_channel(tmp_path / "live.mcap", TICK_TOPIC)
    assert len(a) == len(b) >= duration * 1000
    for name in a.values.dtype.names:  # pacing changes the wall clock, not the simulation
        assert np.array_equal(a.values[name], b.values[name], equal_nan=True), name
    assert elapsed >= duration
    assert client.wait_closed(15) and len(client.messages[TICK_TOPIC]) > 0.9 * len(b)
    arrived = client.arrived_s[TICK_TOPIC]  # paced: the ticks came over the run's simulated time, not in a burst
    assert arrived[-1] - arrived[0] >= 0.8 * (len(arrived) - 1) / 1000.0


def test_a_port_in_use_is_refused_before_the_rig_or_the_log_is_touched(tmp_path, capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        code = main(["balance", "--sim", "--duration", "0.2", "--out", str(tmp_path / "b.mcap"), "--live", str(taken)])
    assert code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"rig balance: error: --live 127.0.0.1:{taken}: port {taken} is in use (another `rig ... --live`, or a Foxglove bridge?): "
        f"two processes need two ports; give another, e.g. --live {taken + 1}"
    ]
    assert not (tmp_path / "b.mcap").exists()


@pytest.mark.parametrize("spec, says", [("0.0.0.0", "PORT or HOST:PORT"), ("99999", "0 to 65535"), ("[::1", "[ADDRESS]:PORT")])
def test_a_bad_live_address_is_exit_2(spec, says, tmp_path, capsys):
    code = main(["balance", "--sim", "--duration", "0.2", "--out", str(tmp_path / "b.mcap"), "--live", spec])
    err = capsys.readouterr().err
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "b.mcap").exists()


@pytest.mark.parametrize("swing", [False, True])
def test_the_live_views_estop_stops_the_run_at_once_and_estops_the_device(port, tmp_path, swing):
    log = tmp_path / "estop.mcap"
    start = ["--swing-up"] if swing else ["--lift"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "balance", "--sim", *start, "--duration", "60", "--live", str(port), "--out", str(log), "--json"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    client = SpecClient(f"ws://127.0.0.1:{port}", topics=[TICK_TOPIC])
    try:
        deadline = time.monotonic() + 60
        while True:  # the service answers "nothing running" until the loop listens
            kind, answer = client.call_service("/rig/estop", timeout_s=60)
            if kind == "ok":
                break
            assert "nothing this server shows is running now" in answer and time.monotonic() < deadline, answer
            time.sleep(0.1)
        assert "e-stop requested" in json.loads(answer)["message"]
        stdout, stderr = proc.communicate(timeout=60)  # a hang, not a speed: the next tick is tests/control/test_remote_stop.py
    finally:
        client.stop()
        if proc.poll() is None:
            proc.kill()
    result = json.loads(stdout)
    assert proc.returncode == 1 and result["outcome"] == "aborted" and result["reason"] == "remote_estop", stderr
    assert "e-stop from live view client" in stderr
    stop = [e for e in read_events(log) if e.name == "stop"][-1]
    assert stop.detail["reason"] == "remote_estop"
