"""End to end on the in-process simulated rig (lockstep, virtual time): catch, hold, faults.

The simulated rig's friction is Coulomb (the paper's values) while the controller is
designed on the cubic model, as on the real rig.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_protocol.messages import Fault
from rig.control.faults import parse_fault
from rig.control.supervisor import StopReason
from rig.plant import PlantParameters
from rig.sim.device import SimulatedDevice
from tests.control.helpers import (
    balance_config,
    balance_on_sim,
    design_for,
    read_ticks,
    sim_config,
)


def test_end_to_end_record_identify_design_balance_on_a_coulomb_rig(tmp_path, capsys, monkeypatch):
    """rig record --sim -> rig identify (cubic) -> rig lqr -> rig balance --sim, as an operator would."""
    import json

    from rig.cli import main
    from rig.results import load_results

    monkeypatch.chdir(tmp_path)
    assert main(["record", "--sim", "--duration", "8", "--out", "rec.mcap", "--json"]) == 0
    assert main(["identify", "rec.mcap", "--model", "cubic", "--out", "results.yaml", "--json"]) == 0
    identified = load_results("results.yaml")
    assert identified.model == "cubic" and identified.plant.coulomb_rad_s2 == 0.0
    assert identified.plant.viscous_per_s > 0.0
    capsys.readouterr()
    assert main(["lqr", "--params", "results.yaml", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["verdict"] == "stable"
    assert main(["balance", "--sim", "--params", "results.yaml", "--duration", "5", "--json", "--out", "bal.mcap"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["outcome"] == "balanced" and result["max_abs_alpha"] < 0.1
    ticks = read_ticks(tmp_path / "bal.mcap")
    held = ticks[ticks["engaged"] > 0]
    # held upright, not at the bottom: the raw encoder angle stays near pi
    assert np.all(np.abs(held["theta_rad"] - math.pi) < 0.1)
    assert np.sqrt(np.mean(held["alpha_rad"][-1000:] ** 2)) < 0.01


def test_flipped_encoder_sign_fails_to_balance():
    held, rig = balance_on_sim(sim_config(), duration_s=2.0)
    assert held.outcome == "balanced"
    assert abs(rig.link.device.state[0] - math.pi) < 0.05  # the true angle: upright
    flipped, rig = balance_on_sim(sim_config(), config=balance_config(encoder_sign=-1.0), duration_s=2.0)
    assert flipped.outcome == "fell" and flipped.reason == "angle_limit"


def test_hanging_pendulum_is_never_caught_at_the_bottom():
    result, rig = balance_on_sim(sim_config(start_angle_rad=0.02), config=balance_config(catch_timeout_s=1.0), duration_s=2.0)
    assert result.outcome == "aborted" and result.reason == "not_caught"
    assert result.engaged_s == 0.0


def test_push_is_rejected(tmp_path):
    result, rig = balance_on_sim(sim_config(), duration_s=4.0, faults=[parse_fault("push@1.5")], log_path=tmp_path / "push.mcap")
    assert result.outcome == "balanced", result.message
    assert [f["fault"] for f in result.faults_injected] == ["push"]
    ticks = read_ticks(tmp_path / "push.mcap")
    engaged = ticks[ticks["engaged"] > 0]
    since = engaged["actual_wake_s"] - engaged["actual_wake_s"][0]
    before = np.abs(engaged["alpha_rad"][(since > 1.0) & (since < 1.5)]).max()
    after = np.abs(engaged["alpha_rad"][(since > 1.5) & (since < 2.0)]).max()
    settled = np.abs(engaged["alpha_rad"][since > 3.5]).max()
    assert after > before + 0.02  # the push moved it ...
    assert settled < 0.01  # ... and the loop brought it back


def test_link_loss_aborts_with_the_cart_stopped():
    result, rig = balance_on_sim(sim_config(), duration_s=4.0, faults=[parse_fault("link_down@1")])
    assert result.outcome == "aborted" and result.reason == StopReason.LINK_LOST
    assert result.engaged_s == pytest.approx(1.0 + 0.1, abs=0.05)  # stale ticks + link timeout
    device: SimulatedDevice = rig.link.device
    rig.clock.sleep(0.5)
    assert device.faults & Fault.WATCHDOG
    assert abs(device.state[3]) < 1e-3
    assert device.commanded_velocity_m_s == 0.0


def test_stuck_encoder_is_detected():
    result, rig = balance_on_sim(sim_config(), duration_s=4.0, faults=[parse_fault("encoder_stuck@1")])
    assert result.outcome == "aborted" and result.reason == StopReason.ENCODER_FROZEN
    assert result.engaged_s < 1.5


@pytest.mark.parametrize(
    "fa, fl, fc",
    [(fa, fl, fc) for fa in (0.8, 1.2) for fl in (0.8, 1.2) for fc in (0.8, 1.2)],
)
def test_robust_to_20_percent_errors_in_a_l_c1(fa, fl, fc):
    # the true (simulated, Coulomb) plant is off by +-20 % in a, l and c1; the design is nominal
    sim = sim_config(plant_drive_per_s=20.0 * fa, plant_length_m=0.5 * fl, plant_viscous_per_s=0.06151 * fc)
    result, rig = balance_on_sim(sim, duration_s=3.0, faults=[parse_fault("push@1")])
    assert result.outcome == "balanced", result.message
    assert abs(rig.link.device.state[0] - math.pi) < 0.02


def _slow_mode_seen(ticks, design, window):
    """The design's slowest mode as seen in the logged states: ln(q_{k+1}/q_k)/T, 1/s.

    q is the modal coordinate w' z of the loop's slowest eigenvalue (w its left
    eigenvector); for the linear closed loop q(t) = q(0) exp(s t) exactly, so a line fit of
    log|q| and of its phase over ``window`` (s after the catch) gives Re s and Im s.
    """
    eig, left = np.linalg.eig((design.Aa - design.Ba @ design.K_discrete).T)
    w = left[:, int(np.argmax(np.where(eig.imag >= 0, np.abs(eig), 0.0)))]
    engaged = ticks[ticks["engaged"] > 0]
    t = engaged["actual_wake_s"] - engaged["actual_wake_s"][0]
    z = np.column_stack(
        [engaged["x_m"], engaged["x_dot_m_s"], engaged["alpha_rad"], engaged["est_alpha_dot_rad_s"], np.r_[0.0, engaged["u_sent_m_s"][:-1]]]
    )
    q = z @ w
    sel = (t >= window[0]) & (t <= window[1])
    real = np.polyfit(t[sel], np.log(np.abs(q[sel])), 1)[0]
    imag = np.polyfit(t[sel], np.unwrap(np.angle(q[sel])), 1)[0]
    return complex(real, abs(imag))


def _lqr_json(capsys, *argv):
    import json

    from rig.cli import main

    code = main(["lqr", "--json", *argv])
    return code, json.loads(capsys.readouterr().out)


def _plant_of(summary) -> PlantParameters:
    plant = summary["plant"]
    return PlantParameters(
        stiffness_per_s2=plant["stiffness_per_s2"],
        drive_per_s=plant["drive_per_s"],
        viscous_per_s=plant["viscous_per_s"],
        cubic_s_rad2=plant["cubic_s_rad2"],
    )


def test_eigenvalues_from_rig_lqr_agree_with_the_decay_in_simulation(tmp_path, capsys):
    code, summary = _lqr_json(capsys)
    assert code == 0
    slowest = max((complex(e["re"], abs(e["im"])) for e in summary["eigenvalues_with_estimator_s"]), key=lambda s: s.real)
    design = design_for(_plant_of(summary))
    # A noise-free, finely resolved rig whose friction is the design's own linear model.
    # The prediction assumes a full sample of delay; the in-process rig acts within a
    # quarter of one, so the loop it shows is a little different (about 8 % here).
    exact = sim_config(angle_noise_rad=0.0, counts_per_turn=1 << 24, plant_viscous_per_s=design.params.viscous_per_s, plant_coulomb_rad_s2=0.0)
    _result, _rig = balance_on_sim(exact, design=design, duration_s=3.0, log_path=tmp_path / "exact.mcap")
    seen = _slow_mode_seen(read_ticks(tmp_path / "exact.mcap"), design, (0.5, 2.5))
    assert abs(seen - slowest) < 0.12 * abs(slowest)
    assert -seen.real == pytest.approx(-slowest.real, rel=0.12)
    # The Coulomb rig the design is meant for: the same decay while the amplitude is well
    # above the friction's dead band (c2/k, about 1.5 mrad); below it stick-slip takes over.
    _result, _rig = balance_on_sim(
        sim_config(angle_noise_rad=0.0, counts_per_turn=1 << 24, start_angle_rad=math.pi - 0.12),
        design=design,
        duration_s=2.0,
        log_path=tmp_path / "coulomb.mcap",
    )
    seen = _slow_mode_seen(read_ticks(tmp_path / "coulomb.mcap"), design, (0.3, 1.0))
    assert -seen.real == pytest.approx(-slowest.real, rel=0.2)


def test_a_too_slow_velocity_filter_is_predicted_unstable_and_is(tmp_path, capsys):
    config = tmp_path / "slow.yaml"
    config.write_text("velocity_filter_hz: 15.0\n")
    code, summary = _lqr_json(capsys, "--balance-config", str(config))
    assert code == 1 and summary["verdict"] == "unstable" and summary["stable_state_feedback"] is True
    growing = max((complex(e["re"], abs(e["im"])) for e in summary["eigenvalues_with_estimator_s"]), key=lambda s: s.real)
    assert growing.real > 0
    exact = sim_config(plant_viscous_per_s=0.2107, plant_coulomb_rad_s2=0.0)
    for corner, oscillating in ((15.0, True), (40.0, False)):
        _result, _rig = balance_on_sim(
            exact, config=balance_config(velocity_filter_hz=corner), duration_s=3.0, log_path=tmp_path / f"f{corner:g}.mcap"
        )
        ticks = read_ticks(tmp_path / f"f{corner:g}.mcap")
        late = ticks["est_alpha_dot_rad_s"][-1000:]
        assert (late.std() > 0.3) == oscillating, (corner, late.std())
        if oscillating:  # at the predicted frequency
            spectrum = np.abs(np.fft.rfft(late - late.mean()))
            peak = np.fft.rfftfreq(late.size, 1e-3)[int(np.argmax(spectrum))] * 2 * math.pi
            assert peak == pytest.approx(abs(growing.imag), rel=0.2)
