"""The Python device loop's safety rules beside the C core's own tests (firmware/tests/
test_loop.c): the "never further out" travel rule in every phase's command, on either side,
and Arm refused while an end switch is pressed. The simulated rig has no end switch of its
own, so the conformance streams cannot reach these; here the Python port is driven directly."""

from __future__ import annotations

import copy

import pytest

from firmware_protocol.messages import Fault, LoopPhase, LoopStop
from rig.errors import RigError
from rig.sim.loop import Input
from tests.control.test_device_link_loss import armed_rig


def commands(live, at_min: bool, at_max: bool, x: int, v: int):
    loop = copy.deepcopy(live)
    loop.tracking[0] = loop.estimate[0] = x
    loop.tracking[1] = loop.estimate[1] = v
    stop, _changed = loop.step(Input(x_um=round(x / 2**30 * 1e6), x=x, v=0, has_v=False, alpha=loop.tracking[2]),
                               1, at_min, at_max)
    return stop, loop.u1


def assert_the_travel_rule_holds(live):
    signs = set()
    checked = 0
    for k in range(-8, 9):
        for j in range(-4, 5):
            x, v = round(k * 0.02 * 2**30), round(j * 0.25 * 2**27)
            runs = [commands(live, a, b, x, v) for a, b in ((False, False), (True, False), (False, True))]
            if any(stop != LoopStop.NONE for stop, _ in runs):
                continue
            (_, free), (_, at_min), (_, at_max) = runs
            assert at_min == max(free, 0) and at_max == min(free, 0), (k, j, free, at_min, at_max)
            signs.add((free > 0) - (free < 0))
            checked += 1
    assert checked > 20 and {-1, 1} <= signs, (checked, signs)


@pytest.fixture
def balancing():
    rig = armed_rig("python", let_down=True)
    try:
        rig.clock.sleep(0.05)
        yield rig, rig.link.device.firmware
    finally:
        rig.close()


def test_the_travel_rule_holds_in_every_phase(balancing):
    _rig, firmware = balancing
    live = firmware.loop
    assert live.phase == LoopPhase.BALANCING and not live.starting
    assert_the_travel_rule_holds(live)
    down = copy.deepcopy(live)
    down.let_down()
    assert_the_travel_rule_holds(down)
    swinging = copy.deepcopy(live)
    swinging.mode, swinging.attempt = 2, 1
    swinging._enter(LoopPhase.SWINGING)
    swinging.tracking[2] = round(-2.8 * 2**29)  # hanging nearly still: the swing-up law pumps
    assert_the_travel_rule_holds(swinging)


@pytest.mark.parametrize("side", ["end_switch_min", "end_switch_max"])
def test_arm_is_refused_while_an_end_switch_is_pressed(balancing, side):
    rig, firmware = balancing
    rig.disarm_loop()
    setattr(firmware.hal, side, True)
    rig.clock.sleep(0.01)
    assert rig.latest()[0].faults & Fault.TRAVEL_LIMIT
    rig.clear_faults()  # clears: the way back in (PROTOCOL.md 5.4)
    with pytest.raises(RigError, match="(?i)out.of.range|range"):
        rig.arm_loop()
    assert firmware.loop.phase == LoopPhase.IDLE
    setattr(firmware.hal, side, False)
    rig.clock.sleep(0.01)
    rig.arm_loop()
    assert firmware.loop.phase == LoopPhase.BALANCING
