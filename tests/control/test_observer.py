"""The Kalman observer (`estimator: kalman`): its gain, its error dynamics, its estimates, the loop with it."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from rig.control.config import BalanceConfig
from rig.control.design import closed_loop_eigenvalues, design_observer, observer_from_config, observer_loop_eigenvalues, steady_state_kalman
from rig.control.estimator import KalmanEstimator
from rig.control.faults import parse_fault
from rig.control.supervisor import StopReason
from rig.errors import ModelError, UsageError
from rig.plant import PlantParameters
from tests.control.helpers import balance_config, balance_on_sim, design_for, nominal_design, read_ticks, sim_config

KALMAN = balance_config(estimator="kalman")


def nominal_observer(design=None):
    design = design or nominal_design()
    return observer_from_config(design, BalanceConfig().kalman)


@pytest.mark.parametrize("a, q, r", [(1.2, 0.5, 2.0), (0.9, 1e-3, 1.0), (1.0, 4.0, 0.25), (3.0, 0.0, 1.0)])
def test_scalar_gain_matches_the_closed_form_riccati_solution(a, q, r):
    # x+ = a x + w, y = x + v: p = a^2 p r / (p + r) + q, the positive root of
    # p^2 - (q + (a^2 - 1) r) p - q r = 0; the current-estimator gain is p / (p + r)
    b = q + (a * a - 1.0) * r
    p = 0.5 * (b + math.sqrt(b * b + 4.0 * q * r))
    P, M = steady_state_kalman(np.array([[a]]), np.array([[1.0]]), np.array([[q]]), np.array([[r]]))
    assert P[0, 0] == pytest.approx(p, rel=1e-9)
    assert M[0, 0] == pytest.approx(p / (p + r), rel=1e-9)
    assert abs(a * (1.0 - M[0, 0])) < 1.0 or (q == 0.0 and a <= 1.0)


def test_unstable_scalar_without_process_noise_is_observed_at_its_mirror_pole():
    # q = 0, |a| > 1: p = (a^2 - 1) r, and the error pole a (1 - M) lands at 1/a
    P, M = steady_state_kalman(np.array([[3.0]]), np.array([[1.0]]), np.array([[0.0]]), np.array([[1.0]]))
    assert P[0, 0] == pytest.approx(8.0)
    assert 3.0 * (1.0 - M[0, 0]) == pytest.approx(1.0 / 3.0)


def test_gain_agrees_with_python_control_dlqe():
    import control

    design = nominal_design()
    observer = nominal_observer(design)
    L, P, _E = control.dlqe(design.Ad, np.eye(4), observer.C, observer.Q, observer.R)
    # dlqe's predictor gain is Ad M; the a priori covariances are the same
    assert np.allclose(L, design.Ad @ observer.M, rtol=1e-8, atol=1e-8 * np.abs(L).max())
    assert np.allclose(P, observer.P, rtol=1e-8, atol=1e-12)


def test_error_dynamics_are_stable_and_separate_from_the_controller():
    design = nominal_design()
    observer = nominal_observer(design)
    assert observer.stable and np.all(np.abs(observer.eig) < 1.0)
    loop = np.sort_complex(observer_loop_eigenvalues(design, observer))
    separated = np.sort_complex(np.r_[design.eig_discrete, observer.eig])
    assert np.allclose(loop, separated, atol=1e-9)


@pytest.mark.parametrize("fa, fl, fc", [(fa, fl, fc) for fa in (0.8, 1.2) for fl in (0.8, 1.2) for fc in (0.8, 1.2)])
def test_the_loop_with_the_observer_is_stable_on_plants_20_percent_off(fa, fl, fc):
    design = nominal_design()
    nominal = design.params
    true = PlantParameters.for_uniform_bar(
        0.5 * fl, drive_per_s=nominal.drive_per_s * fa, viscous_per_s=nominal.viscous_per_s * fc, cubic_s_rad2=0.0
    )
    assert np.max(np.abs(closed_loop_eigenvalues(design, true))) < 1.0
    assert np.max(np.abs(observer_loop_eigenvalues(design, nominal_observer(design), true))) < 1.0


def test_bad_noise_model_is_a_usage_error_and_an_unobservable_one_a_model_error():
    design = nominal_design()
    with pytest.raises(UsageError, match="position_noise_m"):
        design_observer(design, angle_noise_rad=1e-4, position_noise_m=0.0, angle_accel_noise_rad_s2=1.0, cart_accel_noise_m_s2=1.0)
    # the unstable pendulum mode seen by nothing: alpha not measured, x blind to it
    with pytest.raises(ModelError, match="Kalman"):
        steady_state_kalman(np.diag([2.0, 0.5]), np.array([[0.0, 1.0]]), np.eye(2), np.eye(1))


def _linear_run(design, observer, x0, steps, *, angle_noise=2e-4, seed=1, start_error=None):
    """The design's own discrete model under the LQR on the KalmanEstimator's estimate; (true, estimate) per tick."""
    rng = np.random.default_rng(seed)
    est = KalmanEstimator(observer, velocity_filter_hz=40.0)
    k = design.K_discrete.ravel()
    x = np.array(x0, dtype=float)
    u_prev = 0.0
    true, estimate = [], []
    for i in range(steps):
        alpha = x[2] + rng.normal(0.0, angle_noise)
        est.update(i * 1000, math.pi + alpha, float(x[0]), None)
        if i == 0:
            est.start()
            if start_error is not None:
                est.x, est.x_dot, est.alpha, est.alpha_dot = (float(v) for v in x + start_error)
        true.append(x.copy())
        estimate.append((est.x, est.x_dot, est.alpha, est.alpha_dot))
        u = -(k[:4] @ np.array(estimate[-1]) + k[4] * u_prev)
        est.command(float(u))
        x = design.Ad @ x + design.Bd.ravel() * u_prev
        u_prev = float(u)
    return np.array(true), np.array(estimate)


def test_estimate_converges_from_a_wrong_start_at_the_observer_rate():
    design = nominal_design()
    observer = nominal_observer(design)
    error0 = np.array([0.01, 0.2, 0.02, 0.5])
    true, estimate = _linear_run(design, observer, [0.0, 0.0, 0.03, 0.0], 400, angle_noise=0.0, start_error=error0)
    error = np.abs(estimate - true)
    assert error[1].max() > 1e-3  # it did start wrong
    assert error[-100:].max() < 1e-9  # noise-free: exactly onto the true state
    # the error decays at least as fast as the slowest observer pole allows (plus transient)
    slowest = float(np.max(np.abs(observer.eig)))
    assert np.linalg.norm(error[60]) < 50 * slowest**60 * np.linalg.norm(error0)


def test_estimate_follows_the_simulated_rig(monkeypatch):
    """On the simulated (Coulomb, noisy, quantised) rig: the estimate against the true state, tick by tick."""
    import rig.control.loop as loop

    seen = []
    made = loop.make_estimator

    def recording(design, config, counts_per_turn):
        est = made(design, config, counts_per_turn)
        update = est.update

        def update_and_record(*sample):
            new = update(*sample)
            if est.running:
                seen.append((tuple(rig_box[0].link.device.state[:4]), (est.x, est.x_dot, est.alpha, est.alpha_dot)))
            return new

        est.update = update_and_record
        return est

    rig_box = []
    import tests.control.helpers as helpers

    opened = helpers.open_rig

    def open_and_keep(**kw):
        rig = opened(**kw)
        rig_box.append(rig)
        return rig

    monkeypatch.setattr(loop, "make_estimator", recording)
    monkeypatch.setattr(helpers, "open_rig", open_and_keep)
    result, _rig = balance_on_sim(sim_config(), config=KALMAN, duration_s=3.0, faults=[parse_fault("push@1.5")])
    assert result.outcome == "balanced"
    true = np.array([s[0] for s in seen])
    est = np.array([s[1] for s in seen])
    true = np.column_stack([true[:, 2], true[:, 3], np.remainder(true[:, 0], 2 * math.pi) - math.pi, true[:, 1]])
    err = est - true
    rms = np.sqrt(np.mean(err[200:] ** 2, axis=0))
    # x (m), x' (m/s), alpha (rad), alpha' (rad/s): the true state is a little newer than the
    # sample (the in-process rig runs ahead by up to a physics step), hence not tighter
    assert rms[0] < 2e-4 and rms[1] < 0.02 and rms[2] < 5e-4 and rms[3] < 0.05, rms


def test_kalman_cuts_the_command_noise_at_rest(tmp_path):
    stds = {}
    for name in ("filtered", "kalman"):
        result, _rig = balance_on_sim(
            sim_config(), config=balance_config(estimator=name), duration_s=4.0, log_path=tmp_path / f"{name}.mcap"
        )
        assert result.outcome == "balanced"
        ticks = read_ticks(tmp_path / f"{name}.mcap")
        held = ticks[ticks["engaged"] > 0]
        stds[name] = float(held["u_sent_m_s"][-2000:].std())
    assert stds["filtered"] == pytest.approx(0.12, abs=0.02)  # the README's figure
    assert stds["kalman"] < 0.6 * stds["filtered"], stds


def test_kalman_loop_rejects_a_push(tmp_path):
    result, _rig = balance_on_sim(sim_config(), config=KALMAN, duration_s=4.0, faults=[parse_fault("push@1.5")], log_path=tmp_path / "p.mcap")
    assert result.outcome == "balanced", result.message
    ticks = read_ticks(tmp_path / "p.mcap")
    engaged = ticks[ticks["engaged"] > 0]
    since = engaged["actual_wake_s"] - engaged["actual_wake_s"][0]
    assert np.abs(engaged["alpha_rad"][(since > 1.5) & (since < 2.0)]).max() > 0.02
    assert np.abs(engaged["alpha_rad"][since > 3.5]).max() < 0.01
    # the log keeps the measured angle and the estimate apart
    assert not np.array_equal(engaged["alpha_rad"], engaged["est_alpha_rad"])


@pytest.mark.parametrize("fa, fl, fc", [(fa, fl, fc) for fa in (0.8, 1.2) for fl in (0.8, 1.2) for fc in (0.8, 1.2)])
def test_kalman_robust_to_20_percent_errors_in_a_l_c1(fa, fl, fc):
    sim = sim_config(plant_drive_per_s=20.0 * fa, plant_length_m=0.5 * fl, plant_viscous_per_s=0.06151 * fc)
    result, rig = balance_on_sim(sim, config=KALMAN, duration_s=3.0, faults=[parse_fault("push@1")])
    assert result.outcome == "balanced", result.message
    assert abs(rig.link.device.state[0] - math.pi) < 0.02


def test_stuck_encoder_is_still_detected_with_the_observer():
    # the supervisor judges the measured angle, not the (moving) estimate
    result, _rig = balance_on_sim(sim_config(), config=KALMAN, duration_s=4.0, faults=[parse_fault("encoder_stuck@1")])
    assert result.outcome == "aborted" and result.reason == StopReason.ENCODER_FROZEN


def test_kalman_on_the_identified_design_and_another_rate():
    # 500 Hz loop, 500 Hz telemetry: the observer is designed at the loop period
    config = dataclasses.replace(KALMAN, rate_hz=500.0)
    design = design_for(BalanceConfig().nominal_plant.parameters(), 500.0)
    result, _rig = balance_on_sim(sim_config(), design=design, config=config, duration_s=2.0)
    assert result.outcome == "balanced", result.message


def test_cli_estimator_option(tmp_path, capsys):
    from rig.cli import main

    assert main(["lqr", "--estimator", "kalman", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["estimator"] == "kalman" and summary["verdict"] == "stable"
    slowest = max(e["re"] for e in summary["eigenvalues_with_estimator_s"])
    assert slowest == pytest.approx(-nominal_design().slowest_decay_per_s, rel=1e-6)  # separation: the controller's
    argv = ["balance", "--sim", "--estimator", "kalman", "--duration", "2", "--json", "--out", str(tmp_path / "k.mcap")]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["outcome"] == "balanced"
    with pytest.raises(SystemExit):
        main(["balance", "--sim", "--estimator", "observer"])


def test_config_estimator_is_checked(tmp_path):
    from rig.control.config import load_balance_config
    from rig.errors import ConfigError

    path = tmp_path / "b.yaml"
    path.write_text("estimator: luenberger\n")
    with pytest.raises(ConfigError, match="estimator"):
        load_balance_config(path)
    path.write_text("estimator: kalman\nkalman:\n  angle_accel_noise_rad_s2: 5.0\n")
    config = load_balance_config(path)
    assert config.estimator == "kalman" and config.kalman.angle_accel_noise_rad_s2 == 5.0
