"""`rig export --out -` when standard output is closed, full, or its reader stops reading
(issue 23, section 3: an AttributeError before): one line, or a quiet exit 141 as
SIGPIPE would give, never a traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rig.cli import main

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "free.mcap"
    assert main(["record", "--sim", "--duration", "10", "--out", str(path), "--json"]) == 0
    return path


def _export(recording, **popen):
    return subprocess.Popen([sys.executable, "-m", "rig.cli", "export", str(recording), "--out", "-"], env=ENV, stderr=subprocess.PIPE, **popen)


def test_a_closed_standard_output_is_one_line(recording):
    process = _export(recording, stdout=subprocess.DEVNULL, preexec_fn=lambda: os.close(1))
    _out, err = process.communicate(timeout=120)
    assert process.returncode == 2
    assert err.decode() == "rig export: error: --out -: standard output is closed: give --out FILE, or run it with its output to a file or a pipe\n"


def test_a_reader_that_stops_reading_ends_it_quietly(recording):
    process = _export(recording, stdout=subprocess.PIPE)
    assert process.stdout.readline() == b"t,theta,u,x,v\n"  # `| head -1`
    process.stdout.close()
    err = process.stderr.read()
    process.wait(timeout=120)
    assert (process.returncode, err) == (141, b"")


def test_a_full_standard_output_is_one_line(recording):
    with open("/dev/full", "wb") as full:
        process = _export(recording, stdout=full)
        _out, err = process.communicate(timeout=120)
    assert process.returncode == 1
    assert err.decode() == "rig export: error: --out -: cannot write to standard output: No space left on device\n"
