"""Shared fixtures: the simulated rig in-process (virtual time) and on a pty (real time),
with either device logic (the Python one, or the C firmware core behind the same plant)."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rig.configuration import SimConfig
from rig.connect import open_rig
from tests.special import small_disk  # noqa: F401 - a fixture: a folder on a small tmpfs that fills up

ROOT = Path(__file__).resolve().parents[1]

SUITE_WATCHDOG_S = 0.3
"""The simulated rig's watchdog in the shared fixtures (configs/sim.yaml says 0.1 s). The
driver suite reads it from the handshake, so every watchdog test holds at any value; on a
loaded two-core virtual machine a process can miss 100-150 ms of its schedule, which at
0.1 s the pty rig would call a dead host in tests that are not about the watchdog."""


RIG_KINDS = [("inprocess", "python"), ("inprocess", "c"), ("pty", "python"), ("pty", "c")]


def require_c_device() -> None:
    """Skip (outside CI) or fail (under CI=true) unless the C firmware core builds and loads here."""
    from rig.sim import cbuild

    try:
        cbuild.load_library()
    except cbuild.CFirmwareUnavailable as exc:
        if os.environ.get("CI") == "true":
            pytest.fail(f"the C device is needed under CI ({exc}); .ci/run installs gcc")
        pytest.skip(f"no C device here: {exc}")


def require_c_compiler() -> None:
    """Skip (outside CI) or fail (under CI=true) unless a C compiler is on the PATH (or $CC)."""
    from rig.sim import cbuild

    if cbuild.compiler() is None:
        if os.environ.get("CI") == "true":
            pytest.fail("no C compiler under CI; .ci/run installs gcc")
        pytest.skip("no C compiler here (cc, gcc, clang or $CC): install gcc")


def _open(kind: str, config: SimConfig, firmware: str = "python"):
    if firmware == "c":
        require_c_device()
    if kind == "inprocess":
        return open_rig(sim=True, sim_config=config, sim_firmware=firmware), None
    from rig.sim.pty_server import PtyServer

    server = PtyServer(config, firmware=firmware).start()
    return open_rig(port=server.port), server


@pytest.fixture
def sim_config() -> SimConfig:
    return SimConfig(watchdog_s=SUITE_WATCHDOG_S)


@pytest.fixture(params=RIG_KINDS, ids=[f"{kind}-{firmware}" for kind, firmware in RIG_KINDS])
def any_rig(request, sim_config):
    """The same driver over the simulated rigs, in process and on a pty, with the Python
    device and the C device: a test using it must pass unchanged on each."""
    kind, firmware = request.param
    rig, server = _open(kind, sim_config, firmware)
    rig.kind = kind
    rig.firmware = firmware
    rig.server = server
    try:
        yield rig
    finally:
        rig.close()
        if server is not None:
            server.stop()


@pytest.fixture
def make_rig():
    """Open a rig of a kind with a modified SimConfig: make_rig('pty', watchdog_s=0.05);
    make_rig('inprocess', firmware='c') for the C device."""
    opened = []

    def make(kind: str = "inprocess", firmware: str = "python", **changes):
        rig, server = _open(kind, dataclasses.replace(SimConfig(), **changes), firmware)
        rig.server = server
        opened.append((rig, server))
        return rig

    yield make
    for rig, server in opened:
        rig.close()
        if server is not None:
            server.stop()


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
