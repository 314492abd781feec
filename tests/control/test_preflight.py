"""The pre-flight of rig lqr and rig balance: what is identified, what +-20% does, when it refuses."""

from __future__ import annotations

import dataclasses
import json

import pytest
import yaml

from rig.cli import main
from rig.control.config import BalanceConfig, OnlineConfig
from rig.control.preflight import AT_RISK_FRACTION, parameter_origins, run_preflight
from rig.results import IdentifiedParameters, plant_config, write_results

from .helpers import nominal_design


def results_file(tmp_path, *, drive_identified: bool, length_given: bool = False, drive: float = 20.0):
    params = dataclasses.replace(BalanceConfig().nominal_plant.parameters(), drive_per_s=drive)
    plant = plant_config(params, length_m=0.5 if length_given else None)
    results = IdentifiedParameters(plant=plant, model="cubic", drive_identified=drive_identified, sources=["logs/free.mcap"],
                                   fits={"coulomb": {"params": {"c1": 0.06151, "c2": 0.04273}}})
    path = tmp_path / ("steps.yaml" if drive_identified else "nosteps.yaml")
    write_results(path, results)
    return path, results


def test_origins_say_what_was_identified_and_what_is_a_default(tmp_path):
    params = BalanceConfig().nominal_plant.parameters()
    _path, without = results_file(tmp_path, drive_identified=False)
    names = {o.name: o for o in parameter_origins(params, without, "r.yaml")}
    assert names["length"].identified and "fitted to the free vibration" in names["length"].how
    assert not names["drive"].identified and "drive_identified: false" in names["drive"].how
    assert names["viscous"].identified
    _path, given = results_file(tmp_path, drive_identified=True, length_given=True)
    names = {o.name: o for o in parameter_origins(params, given, "r.yaml")}
    assert names["drive"].identified and "--length" in names["length"].how
    assert not any(o.identified for o in parameter_origins(params, None))


def _preflight(results, half_span_m, **kwargs):
    return run_preflight(nominal_design(), BalanceConfig(), half_span_m=half_span_m, velocity_limit_m_s=1.0, results=results,
                         source="r.yaml", **kwargs)


def test_the_rows_cover_plus_minus_twenty_percent_in_a_and_l_and_a_slower_drive_needs_more_track(tmp_path):
    found = _preflight(None, 0.35)
    labels = [r.label for r in found.rows]
    assert labels[0] == "as designed" and {"a x0.8", "a x1.2", "l x0.8", "l x1.2", "a x0.8, l x1.2"} <= set(labels)
    rows = {r.label: r for r in found.rows}
    assert rows["a x0.8"].max_abs_x_m > rows["as designed"].max_abs_x_m > rows["a x1.2"].max_abs_x_m
    assert rows["l x1.2"].max_abs_x_m > rows["l x0.8"].max_abs_x_m  # a longer bar falls slower but further
    assert all(r.held for r in found.rows)
    assert found.worst("max_abs_x_m").label == "a x0.8, l x1.2"


def test_a_default_drive_constant_whose_error_puts_the_margin_at_risk_is_refused_with_the_fix(tmp_path):
    _path, results = results_file(tmp_path, drive_identified=False)
    rows = {r.label: r for r in _preflight(None, 0.35).rows}
    # a span the design fits as designed but not with a 20% slower drive
    span = (rows["as designed"].max_abs_x_m + rows["a x0.8"].max_abs_x_m) / 2 / AT_RISK_FRACTION
    found = _preflight(results, span)
    reason = found.refusal()
    assert reason is not None and "drive 20 1/s is the default" in reason and "a x0.8" in reason
    assert "rig record --drive-step" in reason and "rig identify logs/free.mcap --drive drive.mcap" in reason
    # the same span: not refused when the drive was identified, nor without a results file
    _path, identified = results_file(tmp_path, drive_identified=True)
    assert _preflight(identified, span).refusal() is None
    assert _preflight(None, span).refusal() is None


def test_a_length_error_is_not_blamed_on_the_drive(tmp_path):
    _path, results = results_file(tmp_path, drive_identified=False)
    rows = {r.label: r for r in _preflight(None, 0.35).rows}
    # a span only the longer bar runs out of: l is identified, so no refusal
    span = (rows["a x0.8"].max_abs_x_m + rows["l x1.2"].max_abs_x_m) / 2 / AT_RISK_FRACTION
    assert _preflight(results, span).refusal() is None


def test_the_swing_up_preflight_judges_the_catches_the_loop_would_make(tmp_path):
    from rig.control.schedule import GainSchedule
    from rig.control.swingup import swing_up_plant

    config = BalanceConfig()
    plant = swing_up_plant(nominal=config.nominal_plant.parameters())
    found = _preflight(None, 0.35, swing_up=True, swing_plant=plant, schedule=GainSchedule.around(nominal_design()))
    assert "predicts each one" in found.scenario
    rows = {r.label: r for r in found.rows}
    assert all(rows[label].held for label in ("as designed", "a x0.8", "a x1.2", "l x0.8"))
    # the prediction is made on the design's bar: a bar 20% longer than it, caught at the edge of what the
    # prediction accepts, runs out of track (the length is identified, and a results file's is never refused for it)
    assert not rows["l x1.2"].held
    # a slower drive is caught with the gains designed for it (the online estimate has converged by the catch)
    assert rows["a x0.8"].gains_drive_per_s == pytest.approx(16.0, rel=0.02)
    assert rows["as designed"].gains_drive_per_s == 20.0


def test_rig_lqr_prints_the_preflight_and_refuses_a_default_drive_on_a_short_track(tmp_path, capsys):
    path, _ = results_file(tmp_path, drive_identified=False)
    rows = {r.label: r for r in _preflight(None, 0.35).rows}
    span = (rows["as designed"].max_abs_x_m + rows["a x0.8"].max_abs_x_m) / 2 / AT_RISK_FRACTION
    assert main(["lqr", "--params", str(path), "--half-span", f"{span:.6f}"]) == 1
    out = capsys.readouterr().out
    assert "pre-flight:" in out and "drive 20 1/s DEFAULT" in out and "verdict: REFUSED" in out and "rig record --drive-step" in out
    assert main(["lqr", "--params", str(path), "--half-span", f"{span:.6f}", "--json"]) == 1
    summary = json.loads(capsys.readouterr().out)
    assert summary["preflight"]["refused"] and summary["stable"] is True
    assert len(summary["preflight"]["rows"]) == 9
    # the simulator's own defaults without --params: said, never refused
    assert main(["lqr", "--half-span", f"{span:.6f}"]) == 0
    assert "verdict: STABLE" in capsys.readouterr().out


def test_rig_balance_refuses_before_anything_moves_and_leaves_no_log(tmp_path, capsys):
    path, _ = results_file(tmp_path, drive_identified=False)
    rows = {r.label: r for r in _preflight(None, 0.35).rows}
    span = (rows["as designed"].max_abs_x_m + rows["a x0.8"].max_abs_x_m) / 2 / AT_RISK_FRACTION
    sim = tmp_path / "sim.yaml"
    margin = 0.05
    sim.write_text(yaml.safe_dump({"travel_min_m": -(span + margin), "travel_max_m": span + margin}))
    log = tmp_path / "run.mcap"
    code = main(["balance", "--sim", "--sim-config", str(sim), "--params", str(path), "--duration", "1", "--out", str(log)])
    err = capsys.readouterr().err
    assert code == 2 and "refused: drive 20 1/s is the default" in err and "rig identify logs/free.mcap --drive" in err
    assert "pre-flight:" in err and not log.exists()
    steps, _ = results_file(tmp_path, drive_identified=True)
    assert main(["balance", "--sim", "--sim-config", str(sim), "--params", str(steps), "--duration", "1", "--out", str(log)]) == 0


def test_without_online_redesign_a_swing_up_row_uses_the_design_gains():
    from rig.control.swingup import swing_up_plant

    config = dataclasses.replace(BalanceConfig(), online=OnlineConfig(redesign=False))
    plant = swing_up_plant(nominal=config.nominal_plant.parameters())
    found = run_preflight(nominal_design(), config, half_span_m=0.35, velocity_limit_m_s=1.0, swing_up=True, swing_plant=plant,
                          schedule=None)
    assert {r.gains_drive_per_s for r in found.rows} == {20.0}
