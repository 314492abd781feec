"""The balance / swing-up figure shows what a reader needs (tests/figures.py): the
balanced stretch at its own scale, the limits and the events named, the command."""

from __future__ import annotations

import pytest

from rig.cli import main
from rig.control.swingup_plots import figure_run, plot_run
from tests.figures import check_figure, data_fill


@pytest.fixture(scope="module")
def swing_log(tmp_path_factory):
    log = tmp_path_factory.mktemp("swing") / "swing.mcap"
    assert main(["balance", "--sim", "--swing-up", "--duration", "3", "--fault", "push@1.5", "--out", str(log)]) == 0
    return log


@pytest.fixture(scope="module")
def lift_log(tmp_path_factory):
    log = tmp_path_factory.mktemp("lift") / "lift.mcap"
    assert main(["balance", "--sim", "--lift", "--duration", "2", "--fault", "push@1", "--out", str(log)]) == 0
    return log


def _figure(log, **extra):
    return figure_run(log, upright_energy_rad2_s2=58.86, span_m=(-0.35, 0.35), energy_cap_fraction=1.4,
                      angle_limit_rad=0.5, velocity_limit_m_s=1.0, title="rig balance --swing-up", **extra)


def test_swing_up_figure_passes_the_reader_checks(swing_log):
    fig = _figure(swing_log)
    check_figure(fig)
    labels = [a.get_ylabel() for a in fig.axes]
    assert labels[:4] == ["α, from upright (rad)", "α, angle from upright (rad)", "x, cart position (m)", "u, command (m/s)"]
    held = fig.axes[1]
    assert data_fill(held) > 0.7  # the 0.2 rad peak of the catch fills its panel, not a flat line at -pi
    assert held.get_ylim()[1] - held.get_ylim()[0] < 1.0
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any(t.startswith("catch at 2.4") for t in legend)
    assert any(t.startswith("fault injected: push at") for t in legend)
    assert any(t.startswith("stop: duration at") for t in legend)
    assert "angle limit ±0.5 rad (beyond the axis)" in [t.get_text() for t in held.get_legend().get_texts()]
    assert "safe span -0.35 to +0.35 m (beyond the axis)" in [t.get_text() for t in fig.axes[2].get_legend().get_texts()]
    # the swing-up runs the command into the clip: the clip lies on the axis
    assert "velocity clip ±1 m/s" in [t.get_text() for t in fig.axes[3].get_legend().get_texts()]


def test_a_plain_balance_has_no_swing_panels(lift_log, tmp_path):
    fig = _figure(lift_log)
    check_figure(fig)
    assert [a.get_ylabel() for a in fig.axes][0] == "α, angle from upright (rad)"
    assert len(fig.axes) == 4  # held angle, cart, command, phase
    written = plot_run(lift_log, tmp_path / "plots", upright_energy_rad2_s2=58.86)
    assert [p.name for p in written] == ["balance.png"] and written[0].stat().st_size > 10_000
