"""Ctrl-C and SIGTERM end `rig identify` promptly, with one line and no worker left behind,
for one recording and for several (worker processes). The bound is a liveness check
only (figures: benchmarks/bench_interrupt.py, in the README).

The fits run on the plant as plain Python (RIG_NO_JIT=1, the same functions uncompiled):
about a hundred times slower, they take minutes on these recordings, so the signal always
lands inside them. Compiled, a 60 s recording fits in about 1.5 s on an idle machine,
within the wait before the signal: the test used to find the process already done."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.synthetic import base_plant, hidden_effect_record, record_to_csv, with_effects

ROOT = Path(__file__).resolve().parents[2]
LIVENESS_S = 8.0
"""Far above the figure measured (a few tenths of a second): only says it stopped at all
before the fits would have ended (they take minutes here, uncompiled)."""


@pytest.fixture(scope="module")
def long_csvs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("long")
    params = with_effects(base_plant(0.5, viscous_per_s=0.03), "coulomb", "quadratic_drag")
    record = hidden_effect_record(params, rate_hz=1000, duration_s=60, theta0_rad=1.2, noise_rad=3e-4, seed=50)
    paths = [folder / f"long{i}.csv" for i in range(3)]
    for path in paths:
        record_to_csv(record, path)
    return paths


def _family(pid: int) -> set[int]:
    found, todo = set(), [pid]
    while todo:
        p = todo.pop()
        try:
            children = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        for child in map(int, children):
            found.add(child)
            todo.append(child)
    return found


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("files", [1, 3])
@pytest.mark.parametrize(
    "how, code, message",
    [("ctrl-c", 130, "rig: interrupted\n"), ("sigterm", 143, "rig: terminated (SIGTERM)\n")],
)
def test_a_signal_ends_identify_at_once_with_one_line(long_csvs, files, how, code, message):
    argv = [sys.executable, "-m", "rig.cli", "identify", *map(str, long_csvs[:files])]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RIG_NO_JIT": "1"}  # fits of minutes: see the module docstring
    process = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while files > 1 and len(_family(process.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)  # the workers are up
        time.sleep(1.5)  # well inside the fits (they take minutes)
        assert process.poll() is None, process.communicate()
        family = _family(process.pid)
        sent = time.monotonic()
        if how == "ctrl-c":
            os.killpg(process.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole group
        else:
            os.kill(process.pid, signal.SIGTERM)
        out, err = process.communicate(timeout=LIVENESS_S + 2)
        while _alive(family) and time.monotonic() - sent < LIVENESS_S:
            time.sleep(0.01)
        took = time.monotonic() - sent
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == code
    assert err.decode() == message  # one line: no traceback from the parent or a worker
    assert out == b""
    assert _alive(family) == set()
    assert took < LIVENESS_S
