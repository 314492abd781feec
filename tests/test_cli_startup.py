"""`rig --help` and `rig CMD --help` start fast: they import no heavy library.

Timing is the benchmark's (benchmarks/bench_speed.py help); this checks the cause, which
does not depend on the machine's load: a command's options are built from light modules,
and NumPy, SciPy, PyYAML, MCAP, foxglove-sdk, pyserial, python-control, numba and
matplotlib are imported only where a command runs.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rig import cli

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "matplotlib", "yaml", "mcap", "foxglove", "serial", "control", "numba", "dask")

_PROBE = """
import json, runpy, sys
sys.argv = ["rig", *sys.argv[1:]]
try:
    runpy.run_module("rig.cli", run_name="__main__")
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "modules": sorted(sys.modules)}), file=sys.stderr)
"""


def _imported(arguments: list[str]) -> tuple[int, set[str], str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, *arguments], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60
    )
    report = json.loads(done.stderr.strip().splitlines()[-1])
    assert "usage: rig" in done.stdout
    return report["code"], {name.split(".")[0] for name in report["modules"]}, done.stdout


@pytest.mark.parametrize("command", ["", *cli.COMMANDS])
def test_help_imports_no_heavy_library(command):
    code, modules, text = _imported([command, "--help"] if command else ["--help"])
    assert code == 0
    heavy = set(HEAVY)
    if re.search(r"\bin\s+configs/", text):  # a default shown from a config file, read for it
        heavy.discard("yaml")
    assert sorted(modules & heavy) == []


def test_the_probe_sees_a_heavy_import_when_there_is_one():
    """The check above can fail: a command that runs (not --help) imports NumPy."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    code = _PROBE.replace('sys.argv = ["rig", *sys.argv[1:]]', 'sys.argv = ["rig", *sys.argv[1:]]; import rig.records')
    done = subprocess.run([sys.executable, "-c", code, "--help"], cwd=ROOT, env=env, capture_output=True, text=True)
    assert "numpy" in {m.split(".")[0] for m in json.loads(done.stderr.strip().splitlines()[-1])["modules"]}


def test_a_lazy_package_gives_its_names_as_an_eager_one_would():
    import rig.live
    import rig.record
    from rig.live import LiveServer as lazily
    from rig.live.server import LiveServer
    from rig.record.detect import RecordingEnd
    assert lazily is LiveServer and rig.record.RecordingEnd is RecordingEnd
    assert set(rig.live.__all__) <= set(dir(rig.live)) and set(rig.record.__all__) <= set(dir(rig.record))
    for package in (rig.live, rig.record):
        for name in package.__all__:
            assert getattr(package, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        rig.live.nothing  # noqa: B018
