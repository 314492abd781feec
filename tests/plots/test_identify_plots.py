"""The identification's figures show what a reader needs (tests/figures.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rig import plant
from rig.identify import identify_record, plots
from rig.identify.drive import fit_drive
from rig.series import Record
from tests.figures import check_figure, has_marked_data
from tests.identify.synthetic import PAPER_COULOMB, make_record

TRUTH = plant.PlantParameters.for_uniform_bar(0.5, **PAPER_COULOMB)


@pytest.fixture(scope="module")
def ident():
    return identify_record(make_record(TRUTH, duration_s=5.0, rate_hz=500.0, theta0=1.0, rest_s=0.5, seed=41))


def test_motion_initial_and_each_model(ident):
    figures = [plots.figure_motion(ident), plots.figure_initial(ident)]
    for name, model in ident.models.items():
        figures += [plots.figure_model(name, model, ident.data[0]), plots.figure_residuals(name, model, ident.data[0])]
    for fig in figures:
        assert has_marked_data(fig)
        check_figure(fig)


def test_the_model_title_names_each_value_with_its_unit(ident):
    fig = plots.figure_model("coulomb", ident.models["coulomb"], ident.data[0])
    title = fig.axes[0].get_title()
    assert "viscous 0.06" in title and "1/s" in title and "coulomb 0.04" in title and "rad/s^2" in title


def test_the_drive_plot_shows_the_command_in_the_legend_and_its_own_panel():
    t = np.arange(0, 4.0, 0.001)
    u = np.where((t > 0.5) & (t < 2.0), 0.2, np.where(t >= 2.0, -0.1, 0.0))
    x = np.zeros_like(t)
    v = 0.0
    for i in range(1, t.shape[0]):
        v += 20.0 * (u[i - 1] - v) * 0.001
        x[i] = x[i - 1] + v * 0.001
    drive = fit_drive(Record(t=t, theta=np.zeros_like(t), u=u, x=x, source="steps.csv"))
    fig = plots.figure_drive(drive)
    check_figure(fig, fill=0.7)
    position, command = fig.axes
    labels = [text.get_text() for text in command.get_legend().get_texts()]
    assert labels == ["commanded u"]
    assert "x'' = a (u - x')" in position.get_legend().get_texts()[1].get_text()
    # the legend stands above the trace, not on it
    fig.canvas.draw()
    legend_box = position.get_legend().get_window_extent()
    assert legend_box.y0 >= position.get_window_extent().y1 - 1
