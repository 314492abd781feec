"""User-facing text names the plant's parameters as rig/parameters.py does (viscous,
coulomb, cubic, stiffness, drive), never the paper's c1/c2 (whose c2 is Coulomb's in one
model and the cubic's in the other) nor the results file's raw keys (review finding 9)."""

from __future__ import annotations

import re

import pytest

from rig.cli import main
from rig.commands.balance import _estimates_text
from rig.control.config import BalanceConfig
from rig.control.drift import compare_estimates
from rig.control.preflight import parameter_origins
from rig.control.swingup import swing_up_plant
from tests.control.test_drift import baseline, estimates

PAPER_OR_RAW = re.compile(r"\bc[12]\b|_per_s\b|_rad_s2\b|_s_rad2\b|_per_s2\b")


def _clean(text: str) -> None:
    found = PAPER_OR_RAW.findall(text)
    assert not found, f"{found} in:\n{text}"


def test_lqr_names_the_parameters(tmp_path, capsys):
    results = tmp_path / "results.yaml"
    from rig.results import write_results

    write_results(results, baseline())
    assert main(["lqr", "--params", str(results)]) in (0, 1)
    out = capsys.readouterr().out
    _clean(out)
    assert "viscous 0.2107 1/s" in out and "s/rad^2: no effect on the linearisation" in out and "drive 20.0000 1/s" in out


def test_the_preflights_parameter_texts_name_the_parameters():
    params = BalanceConfig().nominal_plant.parameters()
    for results in (None, baseline()):
        origins = parameter_origins(params, results, source="r.yaml")
        texts = [o.text for o in origins]
        for text in texts:
            _clean(text)
        assert texts[0].startswith("stiffness ") and texts[1].startswith("drive ") and texts[2].startswith("viscous ")


def test_balance_online_line_names_viscous_and_coulomb():
    line = _estimates_text({
        "drive_per_s": {"value": 15.96, "stderr": 0.0074}, "design_drive_per_s": 20.0,
        "friction": {"viscous_per_s": {"value": 0.0644, "stderr": 0.0012}, "coulomb_rad_s2": {"value": 0.0306, "stderr": 0.0072},
                     "windows": 12},
    })
    _clean(line)
    assert "drive 15.96 +- 0.0074 1/s" in line and "viscous 0.0644 +- 0.0012 1/s, coulomb 0.0306 +- 0.0072 rad/s^2" in line


@pytest.mark.parametrize("results", [None, "coulomb", "plant only"])
def test_swing_up_plant_sources_name_the_parameters(results):
    nominal = BalanceConfig().nominal_plant.parameters()
    if results == "coulomb":
        plant = swing_up_plant(baseline(), nominal)
    elif results == "plant only":
        b = baseline()
        b.fits.pop("coulomb")
        plant = swing_up_plant(b, nominal)
    else:
        plant = swing_up_plant(None, nominal)
    _clean(plant.source)


def test_check_of_a_balance_run_labels_its_table_by_parameter_name():
    drift = compare_estimates(estimates(), baseline(), source="run.mcap", baseline_path="r.yaml")
    table = "\n".join(drift.lines()[2:-1])
    _clean(table)
    assert [line.split()[0] for line in drift.lines()[2:2 + len(drift.differences)]] == ["drive", "viscous", "coulomb"]
