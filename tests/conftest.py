"""Shared fixtures: the simulated rig in-process (virtual time) and on a pty (real time)."""

from __future__ import annotations

import dataclasses

import pytest

from rig.configuration import SimConfig
from rig.connect import open_rig

SUITE_WATCHDOG_S = 0.3
"""The simulated rig's watchdog in the shared fixtures (configs/sim.yaml says 0.1 s). The
driver suite reads it from the handshake, so every watchdog test holds at any value; on a
loaded two-core virtual machine a process can miss 100-150 ms of its schedule, which at
0.1 s the pty rig would call a dead host in tests that are not about the watchdog."""


@pytest.fixture
def sim_config() -> SimConfig:
    return SimConfig(watchdog_s=SUITE_WATCHDOG_S)


def _open(kind: str, config: SimConfig):
    if kind == "inprocess":
        return open_rig(sim=True, sim_config=config), None
    from rig.sim.pty_server import PtyServer

    server = PtyServer(config).start()
    return open_rig(port=server.port), server


@pytest.fixture(params=["inprocess", "pty"])
def any_rig(request, sim_config):
    """The same driver over both simulated rigs: a test using it must pass unchanged on each."""
    rig, server = _open(request.param, sim_config)
    rig.kind = request.param
    rig.server = server
    try:
        yield rig
    finally:
        rig.close()
        if server is not None:
            server.stop()


@pytest.fixture
def make_rig():
    """Open a rig of a kind with a modified SimConfig: make_rig('pty', watchdog_s=0.05)."""
    opened = []

    def make(kind: str = "inprocess", **changes):
        rig, server = _open(kind, dataclasses.replace(SimConfig(), **changes))
        rig.server = server
        opened.append((rig, server))
        return rig

    yield make
    for rig, server in opened:
        rig.close()
        if server is not None:
            server.stop()
