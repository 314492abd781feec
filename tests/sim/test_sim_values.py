"""sim.yaml values that load and used to fail later, and a plant that diverges (issue 23,
section 3): refused where read (file, key, range), and a divergence that happens all the
same stops the simulator with one line and a finished recording."""

from __future__ import annotations

import dataclasses
import math
import threading

import pytest

from rig import configuration as config
from rig import plant
from rig.cli import main
from rig.configuration import SimConfig
from rig.errors import ConfigError
from rig.logio import read_channel, read_events, read_metadata
from rig.sim import device as device_module
from rig.sim.board import SimulationDiverged

REFUSED = [
    ("firmware_id: abcdefghijklmnopq\n", "firmware_id", "1 to 16 printable ASCII"),
    ("firmware_id: 'rig-sim \u00e9'\n", "firmware_id", "printable ASCII"),
    ("firmware_id: ''\n", "firmware_id", "1 to 16"),
    ("firmware_id: \"a\\tb\"\n", "firmware_id", "printable ASCII"),
    ("watchdog_s: 0.0015\n", "watchdog_s", "whole number of milliseconds"),
    ("watchdog_s: 0.0004\n", "watchdog_s", "whole number of milliseconds from 1"),
    ("telemetry_rates_hz: [3]\n", r"telemetry_rates_hz\[0\]", "3 Hz is not offered"),
    ("telemetry_rates_hz: [100000]\n", r"telemetry_rates_hz\[0\]", "100000 Hz is not offered"),
    ("telemetry_rates_hz: [100, 300]\n", r"telemetry_rates_hz\[1\]", "not a multiple"),
    ("telemetry_rates_hz: [100, 100]\n", r"telemetry_rates_hz\[1\]", "listed twice"),
    ("telemetry_rates_hz: [1, 2, 4, 5, 8, 10, 20, 25, 40]\n", "telemetry_rates_hz", "at most 8"),
    ("physics_rate_hz: 1\ntelemetry_rates_hz: [1]\n", "physics_rate_hz", "too low: at least 1000 Hz"),
    ("physics_rate_hz: 500\ntelemetry_rates_hz: [100]\n", "physics_rate_hz", "too low"),
    ("physics_rate_hz: 3000\ntelemetry_rates_hz: [100]\n", "physics_rate_hz", "whole microseconds"),
    ("max_velocity_m_s: 1e-7\n", "max_velocity_m_s", "at least 0.001 m/s"),
    ("travel_min_m: 0.1\n", "travel_min_m", "must hold 0 m"),
    ("travel_max_m: -0.1\n", "travel_max_m", "must hold 0 m"),
    ("plant:\n  viscous_per_s: 1e200\n", "plant.viscous_per_s", "too fast for the simulator's physics at 4000 Hz"),
    ("plant:\n  viscous_per_s: 5000\n", "plant.viscous_per_s", "raise physics_rate_hz to 5000 Hz"),
    ("plant:\n  cubic_s_rad2: -100\n", "plant.cubic_s_rad2", "negative: the simulated bar's friction must dissipate"),
    ("plant:\n  cubic_s_rad2: -1e-6\n", "plant.cubic_s_rad2", "negative"),
    ("plant:\n  cubic_s_rad2: 100\n", "plant.cubic_s_rad2", "too fast"),
    ("plant:\n  length_m: 1e-300\n", "plant.length_m", "1e-300 m .k = 3g/2l = 1.47e.301"),
    ("plant:\n  length_m: 1e-9\n", "plant.length_m", "too fast"),
    ("plant:\n  length_m: null\n  stiffness_per_s2: 1e12\n", "plant.stiffness_per_s2", "raise physics_rate_hz to 1000000 Hz"),
    ("plant:\n  drive_per_s: 1e300\n", "plant.drive_per_s", "no physics rate up to 1 MHz"),
    ("plant:\n  quadratic_per_rad: 1e6\n", "plant.quadratic_per_rad", "too fast"),
    ("plant:\n  stribeck_rad_s2: 1e4\n  stribeck_velocity_rad_s: 0.001\n", "plant.stribeck_rad_s2", "too fast"),
    ("plant:\n  torque_bias_rad_s2: 1e300\n", "plant.torque_bias_rad_s2", "gravity's largest torque"),
    ("plant:\n  torque_bias_rad_s2: -30\n", "plant.torque_bias_rad_s2", "not below k = 29.43"),
]


@pytest.mark.parametrize("text, key, words", REFUSED)
def test_a_value_the_simulator_would_choke_on_is_refused_where_read(tmp_path, text, key, words):
    path = tmp_path / "sim.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"^{path}: {key}: .*{words}") as refused:
        config.load(path, SimConfig)
    assert "\n" not in str(refused.value)


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"physics_rate_hz": 1000, "telemetry_rates_hz": (100, 200, 500, 1000), "loop_rates_hz": (500, 1000)},
        {"physics_rate_hz": 1_000_000},
        {"watchdog_s": 0.001},
        {"watchdog_s": 10.0},
        {"firmware_id": "x" * 16},
        {"telemetry_rates_hz": (1, 2, 4, 5, 8, 10, 20, 1000)},
        {"plant": dataclasses.replace(SimConfig().plant, viscous_per_s=4000.0)},  # just inside one per step
        {"plant": dataclasses.replace(SimConfig().plant, length_m=0.01)},
        {"plant": dataclasses.replace(SimConfig().plant, cubic_s_rad2=0.5, torque_bias_rad_s2=29.0)},
        {"travel_min_m": -0.001, "travel_max_m": 0.001, "max_velocity_m_s": 0.001},
    ],
)
def test_values_at_the_edge_of_their_range_are_accepted_and_simulated(changes):
    device = device_module.make_device(dataclasses.replace(SimConfig(), **changes))
    device.advance_to(0.05)
    assert device.halted is None and all(math.isfinite(v) for v in device.state)


def test_rig_record_refuses_the_value_in_one_line_and_writes_nothing(tmp_path, capsys):
    (tmp_path / "sim.yaml").write_text("plant:\n  viscous_per_s: 1e200\n")
    out = tmp_path / "free.mcap"
    assert main(["record", "--sim", "--sim-config", str(tmp_path / "sim.yaml"), "--duration", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "plant.viscous_per_s: 1e+200 1/s is too fast" in err and "NaN" not in err
    assert not out.exists()


# -- divergence all the same -----------------------------------------------------------------


def _diverging(after_s: float, monkeypatch):
    """make_device's simulated rigs turn anti-damped (their plant vector changed under
    them, as no config can) once ``after_s`` of device time has passed."""
    real = device_module.make_device

    def make(config=None, firmware=None):
        device = real(config, firmware)
        step = device._physics_step

        def later():
            if device.time_s > after_s:
                device._p[plant.VISCOUS] = -3e4
            step()

        device._physics_step = later
        return device

    from rig.sim import pty_server

    monkeypatch.setattr(device_module, "make_device", make)
    monkeypatch.setattr(pty_server, "make_device", make)
    return make


@pytest.mark.parametrize("firmware", ["python", "c"])
def test_the_board_halts_once_with_one_line_and_stays_silent(firmware, monkeypatch):
    if firmware == "c":
        from tests.conftest import require_c_device

        require_c_device()
    device = _diverging(0.02, monkeypatch)(SimConfig(), firmware)
    device.state[1] = 0.5  # swinging
    with pytest.raises(SimulationDiverged, match=r"^the simulated plant diverged at t = 0\.0\d+ s .*the simulated device has stopped$"):
        device.advance_to(1.0)
    assert device.halted is not None
    halted_at = device.time_s
    device.receive(b"\x00\x01\x02\x00", halted_at)
    device.advance_to(2.0)  # no second error, no physics, no firmware
    assert device.time_s == halted_at and device.take_output(10.0) == b""


def test_a_state_that_is_not_finite_is_never_converted_to_counts():
    device = device_module.make_device(SimConfig())
    device.state[0] = math.nan  # "cannot convert float NaN to integer" in the sensors before
    with pytest.raises(SimulationDiverged):
        device.advance_to(0.01)


def test_rig_record_sim_finishes_the_recording_and_says_it_in_one_line(tmp_path, monkeypatch, capsys):
    _diverging(3.0, monkeypatch)
    out = tmp_path / "free.mcap"
    assert main(["record", "--sim", "--duration", "8", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("rig record: error: the simulated plant diverged at t = 3.0"), err
    events = [e.name for e in read_events(out)]  # a finished file: the indexed reader takes it
    assert events[-2:] == ["recording_ended", "unclamped"] or events[-1] == "recording_ended", events
    assert read_metadata(out)["summary"]["ended"] == "error"
    assert 2000 < len(read_channel(out, "/telemetry").log_time_ns) < 3100


def test_rig_sim_pty_stops_with_one_line_and_exit_1(monkeypatch, capsys):
    import os
    import signal

    _diverging(0.2, monkeypatch)
    stop = threading.Timer(60.0, os.kill, (os.getpid(), signal.SIGINT))  # a server that never halts: stop it, fail below
    stop.start()
    try:
        assert main(["sim", "--pty", "--start-angle", "1.0"]) == 1
    finally:
        stop.cancel()
    out, err = capsys.readouterr()
    assert "simulated rig serving on /dev/pts/" in out
    assert err.splitlines()[-1].startswith("rig sim: error: the simulated plant diverged"), err


def test_a_client_of_the_pty_server_sees_the_link_go_silent(monkeypatch, tmp_path):
    from rig.connect import open_rig
    from rig.errors import RigConnectionError
    from rig.record import record
    from rig.sim.pty_server import PtyServer

    _diverging(1.5, monkeypatch)
    server = PtyServer(dataclasses.replace(SimConfig(), watchdog_s=0.3))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        rig = open_rig(port=server.port)
        try:
            with pytest.raises(RigConnectionError):
                record(rig, tmp_path / "free.mcap", duration_s=10.0, sim_hold_angle_rad=1.0)
        finally:
            rig.close()
        thread.join(timeout=10)
        assert not thread.is_alive() and isinstance(server.failure, SimulationDiverged)
    finally:
        server.stop()
