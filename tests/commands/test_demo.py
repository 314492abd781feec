"""`rig demo`, the README's first command: the whole pipeline on the simulated rig."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def test_demo_runs_every_step_and_recovers_the_simulated_truth(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "rig.cli", "demo", "--out", str(tmp_path / "demo"), "--balance-seconds", "4", "--json"],
        capture_output=True, text=True, timeout=400,
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    steps = {s["name"]: s for s in report["steps"]}
    assert [s["outcome"] for s in report["steps"]] == ["ok"] * 6, report
    coulomb = steps["identify"]["result"]["models"]["coulomb"]["params"]
    assert coulomb["viscous"] == pytest.approx(0.06151, rel=0.03)
    assert coulomb["coulomb"] == pytest.approx(0.04273, rel=0.03)
    assert steps["lqr"]["result"]["stable"] is True
    assert steps["balance"]["result"]["outcome"] == "balanced"
    assert steps["balance"]["result"]["swing_up"]["caught"] is True  # from hanging, no hands
    assert (tmp_path / "demo" / "plots" / "balance.png").is_file()
    assert [s["effect"] for s in steps["diagnose"]["result"]["steps"]] == ["coulomb"]
    for name in ("free_vibration.mcap", "drive_steps.mcap", "results.yaml", "balance.mcap"):
        assert (tmp_path / "demo" / name).is_file()


def test_demo_says_so_when_it_cannot_write(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = subprocess.run(
        [sys.executable, "-m", "rig.cli", "demo", "--out", str(blocker / "sub")],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2
    assert result.stderr.startswith("rig demo: error: cannot create")
