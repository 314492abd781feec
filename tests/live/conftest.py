"""Fixtures of the live-view tests: the packages they need, free ports.

The live view needs foxglove-sdk (a dependency) and the independent test client needs
`websockets` (the test extra). Without them these tests skip, except under CI=true, where
they fail: a clean clone must not pass by skipping them.
"""

from __future__ import annotations

import importlib.util
import os
import socket
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def require(*modules: str) -> None:
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        message = f"the live-view tests need {', '.join(missing)} (pip install -e '.[test]')"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)


@pytest.fixture(autouse=True)
def _live_packages():
    require("foxglove", "websockets")


def free_port() -> int:
    """A TCP port free on loopback right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def server():
    """A `LiveServer` on a free loopback port, closed after the test."""
    from rig.live.address import LiveAddress
    from rig.live.server import LiveServer

    live = LiveServer(LiveAddress("127.0.0.1", 0))
    try:
        yield live
    finally:
        live.close()
