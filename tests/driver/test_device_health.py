"""The device's own counters and reset cause (GetDiagnostics) as the driver and a recording see them."""

from __future__ import annotations

import contextlib
import io

from firmware_protocol.messages import Feature
from rig.cli import main
from rig.interface import DeviceHealth
from rig.logio import read_metadata


def test_device_health_at_handshake_and_on_request(any_rig):
    at_handshake = any_rig.info.health
    assert isinstance(at_handshake, DeviceHealth)
    assert at_handshake.reset_cause == "power_on" and not at_handshake.abnormal_reset
    assert at_handshake.watchdog_resets == 0 and at_handshake.output_failures == 0
    any_rig.start_telemetry(1000)
    any_rig.wait_for_sample(1.0)
    any_rig.clock.sleep(0.2)
    now = any_rig.device_health()
    assert now.reset_cause == "power_on"
    assert now.rx_frame_errors == 0 and now.tx_frames_dropped == 0
    assert any_rig.counters().crc_errors == 0


def test_a_recording_keeps_the_device_health_at_start_and_end(tmp_path):
    path = tmp_path / "free.mcap"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["record", "--sim", "--duration", "0.5", "--out", str(path), "--json"])
    assert code == 0, err.getvalue()
    metadata = read_metadata(path)
    assert metadata["device"]["health.reset_cause"] == "power_on"
    assert int(metadata["device"]["features"]) & Feature.SIMULATED
    end = metadata["device_health_at_end"]
    assert end["reset_cause"] == "power_on"
    assert end["watchdog_resets"] == "0" and end["rx_frame_errors"] == "0"


def test_the_reset_is_described_for_a_person():
    def reset(cause, exception=0):
        return DeviceHealth(reset_cause=cause, reset_exception=exception).describe_reset()

    assert reset("fault_handler", 3) == "fault handler (HardFault)"
    assert reset("fault_handler", 16 + 5) == "fault handler (interrupt 5 without a handler)"
    assert reset("fault_handler", 255) == "fault handler (a hardware wait timed out at start-up)"
    assert reset("mcu_watchdog") == "MCU watchdog (its main loop stopped)"
    assert DeviceHealth(reset_cause="fault_handler").abnormal_reset
    assert not DeviceHealth(reset_cause="pin").abnormal_reset
