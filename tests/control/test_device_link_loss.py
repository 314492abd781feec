"""Link loss while the device balances (PROTOCOL.md 5.3), cut at random moments, on the
Python device and the C core behind the simulator: within watchdog_s + link_grace_s the
loop balances on and comes back; past it, with the let-down loaded, the device lets the
bar down on its own and then stops (LINK_LOST), without it it stops at once; either way
WATCHDOG latches and the drive ends disabled, every time."""

from __future__ import annotations

import math
import random

import pytest

from firmware_protocol.messages import Fault, LoopFlag, LoopPhase, LoopStop, SimFault, SimFaultKind, Status
from rig.connect import open_rig
from rig.control.config import BalanceConfig
from rig.control.device_loop import LINK_GRACE_S, controller_loads
from rig.control.swingup import swing_up_plant
from tests.control.helpers import nominal_design, sim_config

WATCHDOG_S = 0.1
GRACE_S = LINK_GRACE_S


def armed_rig(firmware: str, let_down: bool):
    """A simulated rig whose device balances (armed near upright), pinged by the driver."""
    config = BalanceConfig()
    rig = open_rig(sim=True, sim_config=sim_config(), sim_firmware=firmware)
    swing = swing_up_plant(nominal=config.nominal_plant.parameters()) if let_down else None
    rig.clear_faults()
    rig.clamp(False)
    rig.start_telemetry(1000)
    rig.keepalive(True)
    rig.wait_for_sample(1.0)
    rig.load_controller(controller_loads(nominal_design(), config, rig.info, x_ref_m=0.0, travel_margin_m=0.05,
                                         velocity_clip_m_s=1.0, swing_plant=swing))
    rig.clock.sleep(0.01)
    rig.arm_loop()
    return rig


def offset_s(rig) -> float:
    """Host clock minus device time (s): the in-process link has no latency."""
    sample, _age = rig.latest()
    return sample.received_s - sample.device_time_us * 1e-6


def reports_after(rig, t_s: float):
    return [r for r, _ in rig.drain_loop_reports() if r.device_time_us * 1e-6 + offset_s(rig) >= t_s]


CASES = [(firmware, let_down, seed) for firmware in ("python", "c") for let_down in (False, True) for seed in range(6)]


@pytest.mark.parametrize("firmware,let_down,seed", CASES)
def test_a_silent_host_gets_the_grace_then_the_promised_stop(firmware, let_down, seed):
    rng = random.Random(seed * 7 + let_down)
    rig = armed_rig(firmware, let_down)
    try:
        rig.clock.sleep(rng.uniform(0.05, 1.5))  # balancing, pinged
        rig.drain_loop_reports()
        silent = rig._last_sent_s  # the last frame the device got
        rig.keepalive(False)
        quiet = rng.choice([rng.uniform(0.0, WATCHDOG_S + GRACE_S - 0.05), rng.uniform(WATCHDOG_S + GRACE_S + 0.05, 2.0)])
        rig.clock.sleep(quiet)
        back = quiet < WATCHDOG_S + GRACE_S - 0.03  # the host comes back within the grace
        if back:
            rig.keepalive(True)
            rig.clock.sleep(0.3)
        else:
            rig.clock.sleep(20.0 if let_down else 0.2)  # a let-down takes seconds
        reports = [r for r, _ in rig.drain_loop_reports()]
        sample = rig.wait_for_sample(0.1)
        device = offset_s(rig)
        grace = [r for r in reports if r.flags & LoopFlag.GRACE]
        if quiet > WATCHDOG_S + 0.003:
            assert grace, "the watchdog expired but no report says GRACE"
            assert silent + WATCHDOG_S <= grace[0].device_time_us * 1e-6 + device <= silent + WATCHDOG_S + 0.003
        if back:
            assert sample.status & Status.LOOP_RUNNING and not sample.faults, (sample.status, sample.faults)
            assert reports[-1].phase == LoopPhase.BALANCING and not reports[-1].flags
            return
        stops = [r for r in reports if r.phase == LoopPhase.IDLE]
        assert stops and stops[-1].stop_reason == LoopStop.LINK_LOST, [r.stop_reason for r in stops]
        grace_end = silent + WATCHDOG_S + GRACE_S
        lowering = [r for r in reports if r.phase == LoopPhase.LETTING_DOWN]
        if let_down:  # a controlled stop first: the bar let down, then the loop stops
            assert lowering and lowering[0].flags & LoopFlag.LINK_LOST
            assert grace_end <= lowering[0].device_time_us * 1e-6 + device <= grace_end + 0.003
            assert abs(sample.angle_rad) < 0.3 or abs(abs(sample.angle_rad) - 2 * math.pi) < 0.3  # hanging
        else:  # a quick stop at once
            assert not lowering
            assert grace_end <= stops[-1].device_time_us * 1e-6 + device <= grace_end + 0.003
        assert sample.faults & Fault.WATCHDOG
        assert not sample.status & (Status.LOOP_RUNNING | Status.DRIVE_ENABLED)
        assert sample.commanded_velocity_m_s == 0.0
    finally:
        rig.close()


@pytest.mark.parametrize("firmware", ["python", "c"])
@pytest.mark.parametrize("seed", range(4))
def test_a_cut_link_both_ways_ends_the_same_way(firmware, seed):
    """SimFault LINK_DOWN drops both directions: no report of the grace or the stop comes
    through, so the host learns it from the telemetry once the link is back."""
    rng = random.Random(100 + seed)
    rig = armed_rig(firmware, let_down=seed % 2 == 1)
    try:
        rig.clock.sleep(rng.uniform(0.05, 1.0))
        down = rng.choice([rng.uniform(0.01, 0.4), rng.uniform(0.8, 1.5)])
        rig._send(SimFault(SimFaultKind.LINK_DOWN, down))  # its Ack is lost with the link
        rig.clock.sleep(down + (20.0 if seed % 2 else 0.3))
        sample = rig.wait_for_sample(0.2)
        if down + 0.025 < WATCHDOG_S + GRACE_S:
            assert sample.status & Status.LOOP_RUNNING and not sample.faults
        else:
            assert sample.faults & Fault.WATCHDOG
            assert not sample.status & (Status.LOOP_RUNNING | Status.DRIVE_ENABLED)
    finally:
        rig.close()
