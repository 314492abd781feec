"""Fixtures of the balance tests."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def pty_simulator():
    """A `rig sim --pty` process (configs/sim.yaml: the bar hanging); yields its port."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "sim", "--pty", "--json"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        yield json.loads(proc.stdout.readline())["port"]
    finally:
        proc.terminate()
        proc.wait(timeout=5)
