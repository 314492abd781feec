"""The driver's one-line errors: no such port, busy port, no answer, version mismatch, lost link."""

from __future__ import annotations

import os
import tty

import pytest

from rig.configuration import RigConfig
from rig.connect import open_rig
from rig.driver.protocol_rig import DriverSettings, ProtocolRig
from rig.driver.serial_link import SerialLink
from rig.errors import ProtocolError, RigConnectionError, UsageError
from rig.sim.device import SimulatedDevice
from rig.sim.inprocess import InProcessLink
from rig.sim.pty_server import PtyServer

FAST = RigConfig(answer_timeout_s=0.3)


def test_no_such_port():
    with pytest.raises(RigConnectionError, match=r"no such port /dev/ttyNOPE0: is the rig plugged in"):
        open_rig(port="/dev/ttyNOPE0")


def test_busy_port():
    with PtyServer() as server:
        with open_rig(port=server.port):
            with pytest.raises(RigConnectionError, match="is busy"):
                SerialLink(server.port)


def test_silent_port_is_no_answer():
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        with pytest.raises(RigConnectionError, match=r"no answer from .* within 0.3 s: is the rig powered"):
            open_rig(port=os.ttyname(slave), rig_config=FAST)
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize(("version", "advice"), [(1, "flash the firmware of this release"), (3, "update this package")])
def test_protocol_version_mismatch(version, advice):
    """A version-1 firmware (no drive enable, reset cause or counters) is refused, not half-used."""
    device = SimulatedDevice()
    device.protocol_version = version
    with pytest.raises(ProtocolError, match=f"speaks protocol version {version}, this software speaks 2: {advice}"):
        ProtocolRig(InProcessLink(device), DriverSettings(answer_timeout_s=0.3))


def test_a_device_that_does_not_answer_its_queries_is_refused():
    device = SimulatedDevice()
    firmware = device.firmware
    handle = firmware._handle

    def without_queries(seq, message):  # a version-2 HelloReply, then nothing for the queries
        if type(message).__name__ in ("GetCapabilities", "GetDiagnostics"):
            return
        handle(seq, message)

    firmware._handle = without_queries
    with pytest.raises(ProtocolError, match="answered Hello but not GetCapabilities within 0.3 s"):
        ProtocolRig(InProcessLink(device), DriverSettings(answer_timeout_s=0.3))


def test_port_and_sim_are_exclusive():
    with pytest.raises(UsageError, match="either --port or --sim"):
        open_rig(port="/dev/null", sim=True)
    with pytest.raises(UsageError, match="no rig given"):
        open_rig()


def test_server_gone_mid_session_raises_on_next_command():
    server = PtyServer().start()
    rig = open_rig(port=server.port, rig_config=FAST)
    rig.start_telemetry(1000)
    rig.wait_for_sample(1.0)
    server.stop()
    with pytest.raises(RigConnectionError):
        rig.clamp(True)
    rig.close()


def test_handshake_after_garbage_on_the_line(make_rig):
    rig = make_rig("pty")
    port = rig.server.port
    rig.close()
    with open(port, "wb", buffering=0) as raw:
        raw.write(os.urandom(4096))
    again = open_rig(port=port)
    try:
        again.start_telemetry(1000)
        again.wait_for_sample(1.0)
        assert again.info.protocol_version == 2
    finally:
        again.close()


@pytest.mark.parametrize(
    "port, message",
    [
        ("bogus://x", r"cannot open port bogus://x: invalid URL.*give a device path or a pyserial URL"),
        ("/dev/null", r"/dev/null is not a serial device"),
        ("/tmp", r"/tmp is not a serial device"),
        ("socket://127.0.0.1:1", r"nothing is listening at socket://127.0.0.1:1"),
    ],
)
def test_other_bad_ports_say_what_they_are(port, message):
    with pytest.raises(RigConnectionError, match=message):
        open_rig(port=port)
