"""The history shown (rig.history.view): the fleet's outlier by the rule of the module
docstring, the series in time order."""

from __future__ import annotations

from rig.history.store import Estimate, ModelFit, Session
from rig.history.view import fleet_outliers, series


def _session(rig: str, coulomb: float, viscous: float = 0.06, when: str = "2026-01-01T00:00:00", reliable=True, stderr=1e-4):
    parameters = {"viscous": Estimate(viscous, 1e-4, True), "coulomb": Estimate(coulomb, stderr, reliable)}
    return Session(rig_id=rig, source=f"{rig}.csv", kind="check", models={"coulomb": ModelFit(2e-4, parameters)}, recorded_utc=when)


def test_the_rig_whose_friction_stands_out_is_flagged_alone():
    fleet = [_session("a", 0.0427), _session("b", 0.0431), _session("c", 0.0424), _session("d", 0.0600)]
    found, note = fleet_outliers(fleet)
    assert note is None and [(o.rig_id, o.term) for o in found] == [("d", "coulomb")]
    assert "d stands out in coulomb (coulomb model)" in found[0].sentence() and "+41%" in found[0].sentence()


def test_a_small_difference_or_a_noisy_estimate_is_not_flagged():
    assert fleet_outliers([_session("a", 0.0427), _session("b", 0.0431), _session("c", 0.0424), _session("d", 0.0500)])[0] == []
    noisy = [_session("a", 0.0427), _session("b", 0.0431), _session("c", 0.0424), _session("d", 0.0600, stderr=0.01)]
    assert fleet_outliers(noisy)[0] == []  # 40% away, but its own error is 17%


def test_only_the_latest_reliable_estimate_of_each_rig_counts():
    fleet = [
        _session("a", 0.0427), _session("b", 0.0431), _session("c", 0.0424),
        _session("d", 0.0600, when="2026-01-01T00:00:00"), _session("d", 0.0429, when="2026-02-01T00:00:00"),
    ]
    assert fleet_outliers(fleet)[0] == []  # d was repaired
    at_bound = [_session("a", 0.0427), _session("b", 0.0431), _session("c", 0.0424), _session("d", 1e-9, reliable=False)]
    assert fleet_outliers(at_bound)[0] == []  # an estimate at its bound says nothing


def test_two_rigs_cannot_say_which_stands_out():
    found, note = fleet_outliers([_session("a", 0.0427), _session("b", 0.09)])
    assert found == [] and note.startswith("2 rigs: at least 3")


def test_series_are_in_time_order_per_rig_model_and_term():
    data = series([_session("a", 0.05, when="2026-02-01T00:00:00"), _session("a", 0.04, when="2026-01-01T00:00:00")])
    assert [p.value for p in data[("a", "coulomb", "coulomb")]] == [0.04, 0.05]
    assert [p.value for p in data[("a", "coulomb", "sigma")]] == [2e-4, 2e-4]
