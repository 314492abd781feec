"""`rig record` on the in-process simulated rig (virtual time): files, summaries, bad input."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import sys
import threading

import numpy as np
import pytest
from mcap.reader import make_reader

from rig.cli import main
from rig.driver.protocol_rig import ProtocolRig
from rig.logio import load_mcap_record, read_attachments, read_channel, read_events, read_metadata
from rig.records import load_record
from tests.logio.jscheck import js_checker


def record(capsys, *argv):
    try:
        code = main(["record", "--sim", *map(str, argv)])
    except SystemExit as exc:  # an option argparse refused
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """One 3 s free-vibration recording with --json, shared by the checks below."""
    path = tmp_path_factory.mktemp("record") / "free.mcap"
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["record", "--sim", "--duration", "3", "--out", str(path), "--json", "--note", "bench 2, new bearing"])
    return path, code, out.getvalue(), err.getvalue()


@pytest.fixture
def clamp_calls(monkeypatch):
    calls = []
    original = ProtocolRig.clamp

    def spy(self, clamped):
        calls.append(clamped)
        return original(self, clamped)

    monkeypatch.setattr(ProtocolRig, "clamp", spy)
    return calls


def test_json_mode_prints_only_one_json_object(recording):
    path, code, out, err = recording
    assert code == 0 and err == ""
    summary = json.loads(out)
    assert summary["path"] == str(path)
    assert summary["samples"] == 3001 and summary["rate_hz"] == pytest.approx(1000.0)
    assert summary["duration_s"] == pytest.approx(3.0) and summary["ended"] == "duration"
    assert summary["dropped_samples"] == 0 and summary["crc_errors"] == 0
    assert summary["amplitude_start_rad"] == pytest.approx(1.0, abs=0.03)


def test_every_sample_is_in_the_file_with_crcs_valid(recording):
    path, _code, out, _err = recording
    summary = json.loads(out)
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        telemetry = [m for _s, _c, m in reader.iter_messages(topics=["/telemetry"])]
    assert len(telemetry) == summary["samples_logged"]
    assert [m.sequence for m in telemetry] == list(range(1, len(telemetry) + 1))
    device = read_channel(path, "/telemetry").values["device_time_us"]
    assert (np.diff(device) == 1000).all()  # no sample missing
    log_time = np.array([m.log_time for m in telemetry])
    assert (np.diff(log_time) == 1_000_000).all()  # log time follows the device clock
    assert abs(log_time[0] * 1e-9 - __import__("time").time()) < 3600  # Unix epoch


def test_events_metadata_and_attachments(recording):
    path, *_ = recording
    names = [e.name for e in read_events(path)]
    assert names == ["clamped", "sim_hold", "lifted", "release_detected", "recording_ended", "unclamped"]
    metadata = read_metadata(path)
    assert metadata["session"]["note"] == "bench 2, new bearing"
    assert metadata["session"]["kind"] == "free_vibration"
    assert metadata["device"]["firmware_id"].startswith("rig-sim")
    assert metadata["software"]["rig"]
    assert metadata["config.rig"]["telemetry_rate_hz"] == "1000"
    assert metadata["config.sim"]["plant.coulomb_rad_s2"] == "0.04273"
    assert metadata["summary"]["samples"] == "3001"
    assert set(read_attachments(path)) >= {"configs/rig.yaml", "configs/sim.yaml", "configs/record.yaml"}


def test_record_starts_at_the_release(recording):
    path, *_ = recording
    record = load_record(path)
    release = next(e for e in read_events(path) if e.name == "release_detected")
    assert record.t[0] == 0.0 and record.t.shape[0] == 3001
    assert record.theta[0] == pytest.approx(release.detail["angle_rad"])
    # released from the hold (1.0 rad) within a few samples: still near it, already falling
    assert 0.99 < record.theta[0] < 1.0 and release.detail["detected_after_s"] < 0.06
    assert record.theta[5] < record.theta[0] and record.theta.min() < -0.9


def test_independent_reader_agrees(recording):
    path, _code, out, _err = recording
    check = js_checker()
    summary = check(path)
    telemetry = summary["topics"]["/telemetry"]
    assert telemetry["count"] == json.loads(out)["samples_logged"] and telemetry["sequences_ok"]
    angle = read_channel(path, "/telemetry").values["angle_rad"]
    assert telemetry["fields"]["angle_rad"] == pytest.approx(math.fsum(angle), rel=1e-9)


def test_human_summary_and_no_progress_line_off_a_terminal(tmp_path, capsys):
    code, out, err = record(capsys, "--duration", "1", "--out", tmp_path / "a.mcap")
    assert code == 0
    assert out.startswith(f"recorded {tmp_path / 'a.mcap'}")
    assert "samples    1001 at 1000.0 Hz" in out and "CRC errors" in out and "amplitude" in out
    assert "\r" not in err


def test_recording_ends_when_the_swing_decays_into_the_noise(tmp_path, capsys):
    sim = tmp_path / "sim.yaml"
    sim.write_text("plant:\n  viscous_per_s: 2.0\n")
    code, out, _err = record(capsys, "--sim-config", sim, "--out", tmp_path / "d.mcap", "--json")
    summary = json.loads(out)
    assert code == 0 and summary["ended"] == "decayed"
    assert summary["amplitude_end_rad"] < summary["end_threshold_rad"] < 0.005
    assert summary["duration_s"] < 20


def test_existing_output_is_refused_without_force(tmp_path, capsys, clamp_calls):
    out = tmp_path / "x.mcap"
    out.write_bytes(b"precious")
    code, _out, err = record(capsys, "--duration", "1", "--out", out)
    assert code == 2 and "already exists" in err and "--force" in err
    assert out.read_bytes() == b"precious" and clamp_calls == []
    code, _out, _err = record(capsys, "--duration", "1", "--out", out, "--force")
    assert code == 0 and load_mcap_record(out).t.shape[0] == 1001


@pytest.mark.parametrize(
    "name, match",
    [("blocker/x.mcap", "is a file, not a folder"), ("x.csv", "must be an .mcap file"), ("adir", "is a folder; give a file name")],
)
def test_unwritable_output_fails_before_anything_is_clamped(tmp_path, capsys, clamp_calls, name, match):
    (tmp_path / "blocker").write_text("a file where a directory should be")
    (tmp_path / "adir.mcap").mkdir()
    out = tmp_path / (name if name != "adir" else "adir.mcap")
    code, _out, err = record(capsys, "--duration", "1", "--out", out)
    assert code == 2 and match in err and err.startswith("rig record: error:")
    assert clamp_calls == []


def test_no_release_within_the_timeout_leaves_no_file(tmp_path, capsys, clamp_calls):
    config = tmp_path / "record.yaml"
    config.write_text("release_timeout_s: 1.0\nsim_hold_angle_rad: 0.05\n")  # held below the lift threshold
    out = tmp_path / "never.mcap"
    code, _out, err = record(capsys, "--record-config", config, "--duration", "5", "--out", out)
    assert code == 1 and "no release detected within 1 s" in err
    assert not out.exists() and list(tmp_path.iterdir()) == [config]
    assert clamp_calls == [True, False]  # clamped, then unclamped again


def test_bad_duration_and_unknown_config_keys(tmp_path, capsys):
    code, _out, err = record(capsys, "--duration", "-1", "--out", tmp_path / "a.mcap")
    assert code == 2 and "--duration" in err
    config = tmp_path / "record.yaml"
    config.write_text("release_timeout: 3\n")
    code, _out, err = record(capsys, "--record-config", config, "--out", tmp_path / "a.mcap")
    assert code == 2 and "release_timeout: unknown key" in err
    assert not (tmp_path / "a.mcap").exists()


def test_drive_steps_log_commanded_velocity_and_cart_position(tmp_path, capsys):
    out = tmp_path / "drive.mcap"
    code, text, _err = record(capsys, "--drive-step", "--out", out, "--json")
    summary = json.loads(text)
    assert code == 0 and summary["kind"] == "drive_step" and summary["steps"] == 16
    record_ = load_record(out, require_angle=False)
    assert record_.t.shape[0] == summary["samples"]
    assert set(np.round(record_.u, 6)) == {-0.2, 0.0, 0.2}
    assert record_.u[0] == 0.0
    # +v for 0.5 s moves the cart 0.1 m less the drive's lag (1/a = 0.05 s at a = 20 1/s)
    assert record_.x.max() == pytest.approx(0.1, abs=0.012) and record_.x.min() == pytest.approx(-0.1, abs=0.012)
    assert abs(record_.x[-1]) < 0.005
    assert [e.name for e in read_events(out)][:3] == ["unclamped", "steps_started", "step"]


def test_drive_steps_refuse_a_cart_near_the_travel_limit(tmp_path, capsys):
    config = tmp_path / "record.yaml"
    config.write_text("drive_step:\n  velocity_m_s: 1.0\n  step_s: 0.5\n")
    code, _out, err = record(capsys, "--drive-step", "--record-config", config, "--out", tmp_path / "d.mcap")
    assert code == 2 and "move the cart to the middle" in err
    assert not (tmp_path / "d.mcap").exists()


def test_rig_identify_recovers_the_simulated_friction_and_drive_constant(tmp_path, capsys):
    pytest.importorskip("rig.identify")
    free, drive = tmp_path / "free.mcap", tmp_path / "drive.mcap"
    assert record(capsys, "--duration", "15", "--out", free, "--json")[0] == 0
    assert record(capsys, "--drive-step", "--out", drive, "--json")[0] == 0
    assert main(["identify", str(free), "--model", "coulomb", "--drive", str(drive), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    params = result["models"]["coulomb"]["params"]
    assert params["viscous"] == pytest.approx(0.06151, rel=0.05)  # configs/sim.yaml: the paper's Coulomb values
    assert params["coulomb"] == pytest.approx(0.04273, rel=0.05)
    assert result["drive"]["a"] == pytest.approx(20.0, rel=0.05)  # configs/sim.yaml drive_per_s


def test_progress_line_at_a_terminal(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(type(sys.stderr), "isatty", lambda self: True, raising=False)
    config = tmp_path / "record.yaml"
    config.write_text("progress_interval_s: 0.000001\n")
    code, out, err = record(capsys, "--record-config", config, "--duration", "1", "--out", tmp_path / "p.mcap")
    assert code == 0 and out.startswith("recorded")
    assert "\rwaiting for the release: angle +1.000" in err
    assert re.search(r"\rrecording +\d+\.\d s +\d+ samples  amplitude \d\.\d{4} rad", err)
    assert err.endswith("\r")  # the line is cleared before the summary


def test_ctrl_c_before_the_release_unclamps_and_leaves_no_file(tmp_path, capsys, clamp_calls):
    config = tmp_path / "record.yaml"
    config.write_text("release_timeout_s: 60.0\nsim_hold_angle_rad: 0.05\n")  # never lifted: waits
    out = tmp_path / "cancelled.mcap"
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        code, _out, err = record(capsys, "--record-config", config, "--out", out)
    finally:
        timer.cancel()
    assert code == 130 and "stopped before the pendulum was released" in err
    assert not out.exists() and clamp_calls == [True, False]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored


@pytest.mark.parametrize("duration", ["2", "3"])
def test_a_short_recordings_end_amplitude_is_not_its_start(tmp_path, capsys, duration):
    """Review of main, finding 16: on a run shorter than two amplitude windows the windows
    at the start and at the end overlapped (2 s: the same window, the same number)."""
    assert main(["record", "--sim", "--duration", duration, "--out", str(tmp_path / "r.mcap"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["amplitude_end_rad"] < summary["amplitude_start_rad"] - 0.01, summary
