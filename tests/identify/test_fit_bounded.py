"""The fit core's work is bounded (issue 10, runaway work): gaps are cut out as segments
with shared friction, the integrator's step follows the typical interval, a fit stops at
its budget of integration steps and says so, and what cannot be fitted in bounded work is
refused before fitting."""

from __future__ import annotations

import numpy as np
import pytest

from rig import plant
from rig.errors import DataError
from rig.identify import fit as fitcore
from rig.identify.fit import fit_output_error, split_segments, substeps_for
from tests.identify.synthetic import PAPER_COULOMB, make_record

TRUTH = plant.PlantParameters.for_uniform_bar(0.5, **PAPER_COULOMB)
TERMS = ["viscous", "coulomb"]
FIXED = {"stiffness": TRUTH.stiffness_per_s2}


@pytest.fixture(scope="module")
def record():
    return make_record(TRUTH, duration_s=10.0, rate_hz=1000.0, theta0=1.0, noise_rad=5e-4, seed=3)


def _cut(record, *spans):
    keep = np.ones(record.t.shape[0], dtype=bool)
    for start, length in spans:
        keep &= ~((record.t > start) & (record.t < start + length))
    return record.t[keep], record.theta[keep]


@pytest.mark.parametrize("spans", [[(5.0, 1.0)], [(5.0, 3.0)], [(2.0, 0.5), (6.0, 1.0)]])
def test_a_record_with_gaps_is_fitted_in_segments_at_about_the_cost_without(record, spans):
    whole = fit_output_error(record.t, record.theta, TERMS, FIXED)
    t, alpha = _cut(record, *spans)
    fit = fit_output_error(t, alpha, TERMS, FIXED)
    assert len(fit.segment_slices) == len(spans) + 1  # one segment on each side of every gap
    for start, length in spans:  # no segment spans a gap
        assert not any(fit.t[s][0] <= start and fit.t[s][-1] >= start + length for s in fit.segment_slices)
    assert fit.values["coulomb"] == pytest.approx(TRUTH.coulomb_rad_s2, rel=0.03)
    assert fit.values["viscous"] == pytest.approx(TRUTH.viscous_per_s, rel=0.03)
    # The gap used to set the integration step of every interval (1000 substeps per sample
    # for a 1 s gap); now the work follows the samples that are there.
    assert fit.integration_steps < 3 * whole.integration_steps


def test_split_segments_cuts_at_gaps_and_leaves_out_a_sliver(record):
    t, _alpha = _cut(record, (3.0, 1.0), (4.01, 1.0))  # 10 samples between the two gaps
    slices = split_segments(t, None)
    assert len(slices) == 2
    assert t[slices[0]][-1] == pytest.approx(3.0) and t[slices[1]][0] > 5.0
    slices = split_segments(t, 2.0)
    assert all(t[s][-1] - t[s][0] <= 3.0 for s in slices)
    assert not any(t[s][0] <= 3.0 < 4.0 <= t[s][-1] for s in slices)
    only_slivers = np.concatenate([np.arange(10) * 1e-3 + 0.1 * i for i in range(5)])
    with pytest.raises(DataError, match="nothing continuous to fit"):
        split_segments(only_slivers, None)


def test_dropped_frames_do_not_multiply_the_substeps(record):
    keep = np.ones(record.t.shape[0], dtype=bool)
    keep[[500, 501, 502, 4000]] = False
    assert substeps_for(record.t[keep]) == substeps_for(record.t) == 1
    slow = np.arange(0, 5, 1 / 150)
    assert substeps_for(slow) == 7  # 6.67 ms intervals: seven 0.95 ms steps


def test_a_fit_stops_at_its_budget_and_says_so(record):
    full = fit_output_error(record.t, record.theta, TERMS, FIXED)
    assert full.success and not any("stopped before" in n for n in full.notes)
    budget = full.integration_steps // 4
    cut = fit_output_error(record.t, record.theta, TERMS, FIXED, max_steps=budget)
    assert not cut.success
    assert any(f"gave up: the budget of {budget:.3g} integration steps is spent" in n for n in cut.notes)
    one_iteration = (1 + 3 + len(TERMS)) * record.t.shape[0]
    assert budget <= cut.integration_steps <= budget + one_iteration


def test_every_start_shares_one_budget(record):
    starts = [{"viscous": 0.01, "coulomb": 0.0}, {"viscous": 0.2, "coulomb": 0.2}, {"viscous": 0.05, "coulomb": 0.05}]
    budget = 60 * record.t.shape[0]
    fit = fit_output_error(record.t, record.theta, TERMS, FIXED, starts, max_steps=budget)
    assert fit.integration_steps <= budget + (1 + 3 + len(TERMS)) * record.t.shape[0]


def test_a_simulation_too_long_for_bounded_work_is_refused_before_fitting(record, monkeypatch):
    monkeypatch.setattr(fitcore, "MAX_SIMULATION_STEPS", 5000)
    with pytest.raises(DataError, match=r"10001 samples .* too long to fit; cut a shorter window"):
        fit_output_error(record.t, record.theta, TERMS, FIXED)


def test_a_long_stretch_is_cut_so_no_compiled_call_runs_long(record, monkeypatch):
    monkeypatch.setattr(fitcore, "MAX_SEGMENT_STEPS", 3000)
    slices = split_segments(record.t, None)
    assert len(slices) >= 4
    assert all((s.stop - s.start) * substeps_for(record.t[s]) <= 3000 for s in slices)
    fit = fit_output_error(record.t, record.theta, TERMS, FIXED)
    assert len(fit.segment_slices) == len(slices)
    assert fit.values["coulomb"] == pytest.approx(TRUTH.coulomb_rad_s2, rel=0.05)


def test_levenberg_marquardt_ends_when_the_equations_stay_singular(monkeypatch):
    def singular(*_args):
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(fitcore.np.linalg, "solve", singular)
    solution = fitcore.levenberg_marquardt(
        lambda x: x - 1.0, lambda x: np.eye(1), np.array([3.0]), np.array([-np.inf]), np.array([np.inf])
    )
    assert not solution.success and solution.message == "gave up: the normal equations stay singular"
