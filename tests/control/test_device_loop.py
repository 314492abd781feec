"""`rig balance --on-device`: the loop on the device behind the simulator (the Python device
and the C core), its log, the fallback to the host loop, and the loads it sends."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from firmware_protocol.messages import LoadEstimator, LoadGain, LoadLimits, LoadSwingUp
from rig.cli import main
from rig.connect import open_rig
from rig.control.config import BalanceConfig
from rig.control.device_loop import controller_loads, run_device_balance, tracking_gain
from rig.control.loop import run_balance
from rig.control.supervisor import Outcome, StopReason
from rig.control.ticklog import TICK_FIELDS, McapTickLog
from rig.errors import UsageError
from tests.control.helpers import nominal_design, read_ticks, sim_config


def device_run(firmware: str, *, duration_s=2.0, log_path=None, rate_hz=1000.0, swing_up=None, **sim_changes):
    config = BalanceConfig()
    design = nominal_design(rate_hz)
    log = McapTickLog(log_path) if log_path is not None else None
    with open_rig(sim=True, sim_config=sim_config(**sim_changes), sim_firmware=firmware) as rig:
        try:
            result = run_device_balance(rig, design, config, duration_s=duration_s, log=log, swing_up=swing_up)
        finally:
            if log is not None:
                log.close(result.to_json())
    return result


@pytest.mark.parametrize("firmware", ["python", "c"])
def test_the_device_loop_balances_as_well_as_the_host_loop(firmware):
    device = device_run(firmware)
    with open_rig(sim=True, sim_config=sim_config(), sim_firmware=firmware) as rig:
        host = run_balance(rig, nominal_design(), BalanceConfig(), duration_s=2.0)
    assert device.outcome == Outcome.BALANCED and device.reason == StopReason.DURATION, device.message
    assert device.deadline_misses == 0 and device.ticks >= 2000
    assert abs(device.achieved_hz - 1000.0) < 1.0
    # the same design and estimator on the device: the same hold within a few percent
    assert device.rms_alpha == pytest.approx(host.rms_alpha, rel=0.05)
    # the host estimates the drive constant from the telemetry while the device balances
    drive = device.estimates["drive_per_s"]
    assert drive["converged"] and drive["value"] == pytest.approx(20.0, rel=0.01)
    assert device.max_abs_x == pytest.approx(host.max_abs_x, rel=0.1)


def test_the_c_core_and_the_python_device_give_the_same_run():
    python, c = device_run("python"), device_run("c")
    assert python.to_json() == c.to_json()


def test_the_log_has_one_tick_per_report_with_the_host_loops_schema(tmp_path):
    path = tmp_path / "device.mcap"
    result = device_run("c", log_path=path, duration_s=1.0)
    ticks = read_ticks(path)
    assert tuple(ticks.dtype.names) == TICK_FIELDS
    # telemetry at 1 kHz, the loop at 1 kHz: one report per device tick
    assert len(ticks) >= result.ticks - 2
    assert np.all(np.diff(ticks["tick"][:-1]) == 1)
    # the last is the device's report of the stop (Disarm), at the tick it stopped
    assert ticks["phase"][-1] == 5 and ticks["tick"][-1] == ticks["tick"][-2]
    held = ticks["engaged"] == 1.0
    assert held.sum() > 900
    # the estimate the device reports follows the measured angle, and its command is clipped
    assert np.nanmax(np.abs(ticks["est_alpha_rad"][held] - ticks["alpha_rad"][held])) < 1e-3
    assert np.all(np.abs(ticks["u_sent_m_s"]) <= 1.0 + 1e-6)


def test_a_rate_the_device_does_not_offer_is_refused_naming_the_ones_it_does():
    with open_rig(sim=True, sim_config=sim_config(), sim_firmware="python") as rig:
        with pytest.raises(UsageError, match="500, 1000, 2000, 4000 Hz, not 800"):
            run_device_balance(rig, nominal_design(800.0), BalanceConfig(rate_hz=800.0))


def test_the_loads_carry_the_host_design():
    design = nominal_design()
    config = BalanceConfig()
    with open_rig(sim=True, sim_config=sim_config(), sim_firmware="python") as rig:
        loads = controller_loads(design, config, rig.info, x_ref_m=0.0, travel_margin_m=0.05, velocity_clip_m_s=1.0)
    gain = next(m for m in loads if isinstance(m, LoadGain))
    assert gain.rate_hz == 1000 and gain.gain == pytest.approx(tuple(design.K_discrete.ravel()), rel=1e-6)
    rows = sorted((m for m in loads if isinstance(m, LoadEstimator)), key=lambda m: m.row)
    beta = tracking_gain(config, 1e-3)
    assert [r.row for r in rows] == [0, 1, 2, 3] and rows[3].correction == pytest.approx((0, 0, beta / 1e-3), rel=1e-6)
    limits = next(m for m in loads if isinstance(m, LoadLimits))
    assert limits.angle_limit_rad == pytest.approx(config.supervisor.angle_limit_rad, rel=1e-6)
    assert not any(isinstance(m, LoadSwingUp) for m in loads)


@pytest.mark.parametrize("firmware", ["python", "c"])
def test_swing_up_on_the_device_catches_holds_and_lets_down(firmware):
    from rig.control.swingup import swing_up_plant

    swing = swing_up_plant(nominal=BalanceConfig().nominal_plant.parameters())
    result = device_run(firmware, swing_up=swing, start_angle_rad=0.0, duration_s=2.0)
    assert result.outcome == Outcome.BALANCED, result.message
    assert result.swing_up["caught"] and result.swing_up["time_s"] < 6.0
    assert result.deadline_misses == 0


def test_on_device_with_the_cli(tmp_path, capsys):
    log = tmp_path / "b.mcap"
    assert main(["balance", "--sim", "--on-device", "--sim-firmware", "c", "--duration", "1", "--json", "--out", str(log)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["outcome"] == "balanced" and out["deadline_misses"] == 0 and out["log"] == str(log)


def test_a_device_without_the_loop_falls_back_to_the_host_loop_saying_so(tmp_path, capsys):
    sim_yaml = tmp_path / "sim.yaml"
    sim_yaml.write_text("loop_rates_hz: []\n")
    code = main(["balance", "--sim", "--sim-config", str(sim_yaml), "--on-device", "--duration", "0.5", "--json",
                 "--out", str(tmp_path / "b.mcap")])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    fallback = [line for line in captured.err.splitlines() if "no balance loop on the device" in line]
    assert len(fallback) == 1 and "host loop instead" in fallback[0]
    out = json.loads(captured.out)
    assert out["outcome"] == "balanced"
    ticks = read_ticks(tmp_path / "b.mcap")
    assert np.all(np.isfinite(ticks["compute_s"]))  # the host loop's ticks (the device loop's have no compute time)


def test_the_device_loop_runs_at_10_khz_behind_a_10_khz_plant():
    """The simulator's physics raised to 10 kHz (a multiple of every telemetry rate): the
    device ticks at every step, reports at 1 kHz, misses none; both logics alike."""
    changes = dict(physics_rate_hz=10_000, loop_rates_hz=(1000, 2000, 5000, 10_000))
    results = [device_run(firmware, rate_hz=10_000.0, duration_s=1.0, **changes) for firmware in ("python", "c")]
    assert results[0].to_json() == results[1].to_json()
    fast = results[0]
    assert fast.outcome == Outcome.BALANCED and fast.deadline_misses == 0
    assert fast.ticks >= 10_000 and abs(fast.achieved_hz - 10_000) < 10
    assert fast.rms_alpha < 0.015


def test_the_live_view_serves_the_device_loops_ticks(tmp_path, capsys):
    from rig.control.ticklog import TICK_TOPIC
    from rig.logio import read_channel
    from tests.live.conftest import free_port
    from tests.live.wsclient import SpecClient

    port = free_port()
    log = tmp_path / "live.mcap"
    client = SpecClient(f"ws://127.0.0.1:{port}", topics=[TICK_TOPIC])
    assert main(["balance", "--sim", "--on-device", "--duration", "0.5", "--json", "--out", str(log), "--live", str(port)]) == 0
    capsys.readouterr()
    logged = read_channel(log, TICK_TOPIC)
    assert client.wait_closed(15) and len(logged) >= 500
    assert len(client.messages[TICK_TOPIC]) > 0.9 * len(logged)


def test_a_device_whose_reports_stop_ends_the_run_and_is_disarmed():
    """Reports that stop coming while armed (a device or link gone quiet) end the run
    after STALE_REPORTS_S, the loop disarmed and the cart stopped."""
    from firmware_protocol.messages import Status

    with open_rig(sim=True, sim_config=sim_config(), sim_firmware="c") as rig:
        drain = rig.drain_loop_reports
        calls = {"n": 0}

        def quiet_after_a_while():
            calls["n"] += 1
            reports = drain()
            return reports if calls["n"] < 300 else []

        rig.drain_loop_reports = quiet_after_a_while
        result = run_device_balance(rig, nominal_design(), BalanceConfig(), duration_s=5.0)
        assert result.reason == StopReason.STALE_TELEMETRY and "no report from the device loop" in result.message
        rig.clock.sleep(0.05)
        sample, _ = rig.latest()
        assert not sample.status & Status.LOOP_RUNNING and sample.commanded_velocity_m_s == 0.0


def test_a_drive_faster_than_designed_is_re_designed_while_the_device_balances():
    """The simulated drive 20% faster than the design's: the host's estimate converges, the
    schedule's gains for it go to the running device (a LoadGain while armed), and the
    device's commands change from the next tick on; with the re-design off they do not."""
    from rig.control.config import OnlineConfig

    results = []
    for redesign in (True, False):
        config = dataclasses.replace(BalanceConfig(), online=dataclasses.replace(OnlineConfig(), redesign=redesign))
        with open_rig(sim=True, sim_config=sim_config(plant_drive_per_s=24.0), sim_firmware="c") as rig:
            result = run_device_balance(rig, nominal_design(), config, duration_s=3.0)
        results.append(result)
    on, off = results
    assert on.outcome == off.outcome == Outcome.BALANCED
    [redesign] = on.estimates["redesigns"]
    assert redesign["drive_per_s_loaded"] == pytest.approx(24.0, rel=0.03) and redesign["previous_drive_per_s"] == 20.0
    assert on.estimates["gains_drive_per_s"] == redesign["drive_per_s_loaded"]
    assert off.estimates["redesigns"] == [] and off.estimates["gains_drive_per_s"] == 20.0
    assert on.rms_alpha != off.rms_alpha  # the device ran the new gains
