"""The history figure: every rig's estimates visible (none on top of another), named
axes, a title that says which parameter of which model (tests/figures.py)."""

from __future__ import annotations

import numpy as np

from rig.history.store import Estimate, ModelFit, Session
from rig.history.view import figure_series, plot_series
from tests.figures import check_figure


def _session(rig, coulomb, when, verdict=None):
    parameters = {"viscous": Estimate(0.06, 1e-4, True), "coulomb": Estimate(coulomb, 2e-4, True)}
    return Session(rig_id=rig, source=f"{rig}.csv", kind="check", models={"coulomb": ModelFit(2e-4, parameters)},
                   recorded_utc=when, verdict=verdict)


def _data_x(fig):
    return [np.asarray(line.get_xdata(), float) for line in fig.axes[0].get_lines() if line.get_gid() == "data"]


def test_weekly_checks_of_three_rigs_on_a_date_axis_side_by_side():
    weeks = [f"2026-01-{d:02d}T09:00:00+00:00" for d in (1, 8, 15, 22, 29)]
    sessions = [_session(rig, 0.0427 * (1.03 ** i if rig == "rig-3" else 1), w, "drifted" if rig == "rig-3" and i else "ok")
                for rig in ("rig-1", "rig-2", "rig-3") for i, w in enumerate(weeks)]
    fig = figure_series(sessions, "coulomb", "coulomb")
    check_figure(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "t, recorded (UTC)"
    assert ax.get_ylabel() == "c_c, coulomb (rad/s^2)"
    assert ax.get_title().startswith("c_c, coulomb: the coulomb model's estimates")
    xs = _data_x(fig)
    assert len(xs) == 3 and all(len(set(x)) == 5 for x in xs)
    assert all(not np.any(np.isclose(a, b)) for i, a in enumerate(xs) for b in xs[i + 1 :])  # dodged
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"rig-1", "rig-2", "rig-3", "rig-3: drifted / unexplained"} <= set(legend)


def test_one_days_checks_are_spread_in_time_order():
    sessions = [_session("rig-1", 0.0427 + 1e-4 * i, f"2026-03-01T09:{i:02d}:00+00:00") for i in range(6)]
    sessions += [_session("rig-2", 0.0430, "2026-03-01T09:00:00+00:00")]
    fig = figure_series(sessions, "coulomb", "coulomb")
    check_figure(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "n, session in time order (recorded, UTC)"
    x1, x2 = _data_x(fig)
    assert np.all(np.diff(x1) > 0.5)  # one apart, not on top of each other
    assert not np.isclose(x1[0], x2[0])  # the same moment, two rigs: side by side


def test_a_plot_per_model_and_parameter(tmp_path):
    sessions = [_session("a", 0.0427, "2026-01-01T00:00:00"), _session("a", 0.0428, "2026-02-01T00:00:00")]
    names = sorted(p.name for p in plot_series(sessions, tmp_path))
    assert names == ["coulomb-coulomb.png", "coulomb-sigma.png", "coulomb-viscous.png"]
