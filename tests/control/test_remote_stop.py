"""The loop's remote stop (the live view's e-stop service): at once, in every phase, and the
device e-stopped so that it stays stopped."""

from __future__ import annotations

import pytest

from firmware_protocol.messages import Fault
from rig.connect import open_rig
from rig.control.config import BalanceConfig
from rig.control.loop import RemoteStop, run_balance
from rig.control.swingup import swing_up_plant

from .helpers import nominal_design, sim_config


class _AfterTicks(RemoteStop):
    """A request that arrives after ``ticks`` reads of ``requested`` (one a tick)."""

    def __init__(self, ticks: int):
        super().__init__()
        self._left = ticks

    @property
    def requested(self):
        self._left -= 1
        return "e-stop from a test" if self._left < 0 else None

    @requested.setter
    def requested(self, value):
        pass


@pytest.mark.parametrize("swing, ticks", [(False, 300), (False, 1500), (True, 800), (True, 4000)])
def test_a_remote_stop_stops_at_the_next_tick_and_estops_the_device(swing, ticks):
    config = BalanceConfig()
    sim = sim_config() if not swing else sim_config(start_angle_rad=0.0)
    rig = open_rig(sim=True, sim_config=sim)
    try:
        plant = swing_up_plant(nominal=config.nominal_plant.parameters()) if swing else None
        result = run_balance(rig, nominal_design(config.rate_hz), config, duration_s=10.0, swing_up=plant, remote_stop=_AfterTicks(ticks))
        assert result.reason == "remote_estop" and result.outcome == "aborted", result.message
        assert result.ticks == ticks  # the tick that read the request sent nothing more
        assert "e-stop from a test" in result.message
        rig.start_telemetry(1000)
        sample = rig.wait_for_sample(1.0)
        assert sample.faults & Fault.ESTOP and sample.commanded_velocity_m_s == 0.0, sample  # latched on the device
    finally:
        rig.close()


def test_a_request_is_kept_once_and_answered():
    remote = RemoteStop()
    assert remote.requested is None
    answer = remote.request("client 1")
    assert "e-stop requested" in answer and remote.requested == "e-stop from client 1"
    remote.request("client 2")
    assert remote.requested == "e-stop from client 1"  # the first one says who stopped it
