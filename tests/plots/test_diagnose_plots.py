"""The diagnosis report's figures show what a reader needs (tests/figures.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rig.diagnose import diagnose, report
from rig.synthetic import base_plant, hidden_effect_record, with_effects
from tests.figures import check_figure, data_fill


@pytest.fixture(scope="module")
def diagnosis():
    record = hidden_effect_record(with_effects(base_plant(0.5), "coulomb"), duration_s=12.0, rate_hz=500.0, theta0_rad=1.0)
    return diagnose(record, model="linear", jobs=1)


def test_every_figure_passes_the_reader_checks(diagnosis):
    assert diagnosis.effects == ["coulomb"]
    for fig in (report.figure_sigma(diagnosis), report.figure_envelope(diagnosis), report.figure_torque(diagnosis),
                report.figure_fit(diagnosis.steps[0].fit_before, diagnosis.steps[0].fit_after, "step 1")):
        check_figure(fig)


def test_the_envelope_axis_is_the_records_and_the_laws_say_what_they_mean(diagnosis):
    fig = report.figure_envelope(diagnosis)
    ax = fig.axes[0]
    assert data_fill(ax) > 0.8  # no law curve sets the axis
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("straight-line (Coulomb-like) law fitted to the record (R^2 ") for t in texts)
    assert "model (linear friction, the start)" in texts and "model (final: + coulomb)" in texts
    assert not any(t == "start model (linear)" for t in texts)


def test_the_torque_figure_is_scaled_to_the_binned_mean_where_the_coulomb_step_shows(diagnosis):
    fig = report.figure_torque(diagnosis)
    ax = fig.axes[0]
    low, high = ax.get_ylim()
    mean = next(line for line in ax.get_lines() if line.get_gid() == "data")
    w, y = (np.asarray(v) for v in mean.get_data())
    # dry friction left out: the mean torque steps by about 2 c_c across w = 0, and fills the axes
    step = np.mean(y[(w > 0.5) & (w < 2.0)]) - np.mean(y[(w < -0.5) & (w > -2.0)])
    assert step == pytest.approx(-2 * 0.04273, rel=0.35)
    assert high - low < 10 * abs(step)


def test_the_sigma_bars_stand_on_a_linear_axis_from_zero(diagnosis):
    ax = report.figure_sigma(diagnosis).axes[0]
    assert ax.get_yscale() == "linear" and ax.get_ylim()[0] == 0.0


def test_binned_mean_against_a_known_answer():
    x = np.repeat(np.arange(4.0), 10)
    y = 2.0 * x + np.tile([-1.0, 1.0], 20)
    centres, mean, err = report.binned_mean(x, y, bins=4)
    assert np.allclose(mean, [0, 2, 4, 6]) and np.allclose(err, 1.0 / np.sqrt(10))
    assert np.allclose(centres, [0.375, 1.125, 1.875, 2.625])
