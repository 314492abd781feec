"""`rig lqr --params` and `rig balance --params` with a plant at the edge of its range (k or
a of 1e300 or 1e-300, ...): one line or a verdict, never NumPy's or SciPy's warnings first
(issue 23, section 3)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import pytest

from rig.cli import main
from rig.plant import PlantParameters
from rig.results import IdentifiedParameters, plant_config, write_results

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _results(path, **changes):
    values = dict(stiffness_per_s2=29.43, drive_per_s=20.0, viscous_per_s=0.08, cubic_s_rad2=-0.0004)
    values.update(changes)
    write_results(path, IdentifiedParameters(plant=plant_config(PlantParameters(**values)), model="cubic"))
    return path


EDGES = [
    {"stiffness_per_s2": 1e300},
    {"stiffness_per_s2": 1e-300},
    {"stiffness_per_s2": 1e-6},
    {"stiffness_per_s2": 1e6},
    {"drive_per_s": 1e300},
    {"drive_per_s": 1e-300},
    {"drive_per_s": 1e6},
    {"viscous_per_s": 1e300},
    {"viscous_per_s": 1e-300},
    {"cubic_s_rad2": 1e300},
    {"cubic_s_rad2": -1e300},
]


@pytest.mark.parametrize("command", ["lqr", "balance"])
@pytest.mark.parametrize("changes", EDGES, ids=lambda c: ",".join(f"{k}={v:g}" for k, v in c.items()))
def test_a_plant_at_the_edge_gives_a_verdict_or_one_line_and_no_warning(tmp_path, capsys, command, changes):
    params = _results(tmp_path / "r.yaml", **changes)
    argv = ["lqr", "--params", str(params)] if command == "lqr" else ["balance", "--sim", "--params", str(params), "--duration", "0.5"]
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        code = main(argv + ["--json"] if command == "lqr" else argv)
    captured = capsys.readouterr()
    assert [str(w.message) for w in seen] == []
    assert code in (0, 1, 2), captured.err
    if code in (1, 2) and command == "lqr" and not captured.out:
        assert captured.err.count("\n") == 1 and captured.err.startswith(f"rig {command}: error: "), captured.err
    if "beyond what the LQR design can compute" in captured.err:
        assert f"--params {params}: the plant (stiffness " in captured.err


def test_as_a_program_nothing_but_one_line_reaches_stderr(tmp_path):
    params = _results(tmp_path / "r.yaml", stiffness_per_s2=1e300)
    env = {**os.environ, "PYTHONPATH": ROOT}
    done = subprocess.run([sys.executable, "-m", "rig.cli", "lqr", "--params", str(params)], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 1 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "Warning" not in done.stderr, done.stderr
    assert "stiffness 1e+300 1/s^2" in done.stderr


def test_an_ordinary_plant_still_designs(tmp_path, capsys):
    assert main(["lqr", "--params", str(_results(tmp_path / "r.yaml"))]) == 0
    assert "verdict: STABLE" in capsys.readouterr().out
