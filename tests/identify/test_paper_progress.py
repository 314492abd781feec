"""The paper's procedure (slow: minutes on a long window) reports every simulation with
an estimate of the time left."""

from __future__ import annotations

import re

from rig import plant
from rig.identify import identify_record, paper
from rig.identify.models import PAPER_TYPICAL_SIMULATIONS, paper_progress
from tests.identify.synthetic import PAPER_COULOMB, make_record


def test_the_estimate_counts_the_typical_simulations_left_and_the_bound_the_budget():
    # model 2 of 3 (2 values now, 3 later), 10 simulations in 5 s: 0.5 s each
    line = paper_progress("coulomb", 1, [2, 2, 3], 10, 5.0)
    typical = (PAPER_TYPICAL_SIMULATIONS * 3 - 10) + PAPER_TYPICAL_SIMULATIONS * 4
    most = (paper.MAX_SIMULATIONS_PER_TERM * 3 - 10) + paper.MAX_SIMULATIONS_PER_TERM * 4
    assert line.startswith(f"about {typical * 0.5:.0f} s left (at most {most * 0.5 / 60:.0f} min): paper's coulomb fit 2/3")
    assert line.endswith("10 simulations of 0.5 s")
    # past the typical count: at least one more round of finite differences
    assert paper_progress("linear", 0, [1], 100, 10.0).startswith("about 0 s left")
    assert paper_progress("linear", 0, [1], 100, 100.0).startswith("about 2 s left")


def test_identify_reports_each_simulation_with_the_time_left(monkeypatch):
    truth = plant.PlantParameters.for_uniform_bar(0.5, **PAPER_COULOMB)
    record = make_record(truth, duration_s=1.0, rate_hz=200.0, theta0=0.5, seed=3)
    calls = []
    original = paper.simulate_rk45
    monkeypatch.setattr(paper, "simulate_rk45", lambda *a: calls.append(1) or original(*a))
    lines = []
    identify_record(record, ("linear", "cubic"), length_m=0.5, method="paper", progress=lines.append)
    counted = [line for line in lines if " left (at most " in line]
    assert len(counted) == len(calls) > 4
    assert sum("fit 1/2" in line for line in counted) + sum("fit 2/2" in line for line in counted) == len(calls)
    numbers = [int(re.search(r"(\d+) simulations", line).group(1)) for line in counted if "fit 1/2" in line]
    assert numbers == list(range(1, len(numbers) + 1))
