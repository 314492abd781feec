"""The Python device loop's safety rules beside the C core's own tests (firmware/tests/
test_loop.c): the "never further out" travel rule in every phase's command, on either side,
and Arm refused while an end switch is pressed. The simulated rig has no end switch of its
own, so the conformance streams cannot reach these; here the Python port is driven directly."""

from __future__ import annotations

import copy

import pytest

from firmware_protocol.messages import Fault, LoopPhase, LoopStop
from rig.errors import RigError
from rig.sim.loop import INT32_MAX, UM_S_TO_Q27, URAD_TO_Q29, DeviceLoop, Input, to_q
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


def limits(**changes):
    values = dict(setpoint_um=0, angle_limit_urad=500000, travel_margin_um=50000, velocity_clip_um_s=1000000,
                  innovation_limit_urad=100000, link_grace_ms=200, encoder_sign=1, tracking_gain_bits=0x3E4CCCCD)
    values.update(changes)
    return values


@pytest.mark.parametrize("innovation_urad", [3141593, 4000000, 4294967, 5000000, 6283186])
def test_an_innovation_limit_past_q29_saturates(innovation_urad):
    loop = DeviceLoop(16384, -400000, 400000, 20000000, 500)
    assert loop.load_limits(**limits(innovation_limit_urad=innovation_urad)) == 0
    assert loop.innovation_limit_q == min(to_q(innovation_urad, URAD_TO_Q29), INT32_MAX)
    assert loop.load_limits(**limits(innovation_limit_urad=6283187)) != 0


@pytest.mark.parametrize("clip_um_s", [15999999, 16000000, 17000000, 20000000])
def test_a_velocity_clip_past_q27_saturates(clip_um_s):
    loop = DeviceLoop(16384, -400000, 400000, 20000000, 500)
    assert loop.load_limits(**limits(velocity_clip_um_s=clip_um_s)) == 0
    assert 0 < loop.velocity_clip_q <= INT32_MAX
    assert loop.velocity_clip_q == min(to_q(clip_um_s, UM_S_TO_Q27), INT32_MAX)
    assert loop.load_limits(**limits(velocity_clip_um_s=20000001)) != 0


def step_with_alpha(live, alpha_q: int):
    loop = copy.deepcopy(live)
    x = loop.tracking[0]
    stop, _ = loop.step(Input(x_um=round(x / 2**30 * 1e6), x=x, v=0, has_v=False, alpha=alpha_q), 1, False, False)
    return stop


def test_the_angle_and_innovation_checks_have_both_signs(balancing):
    _rig, firmware = balancing
    live = firmware.loop
    limit, innovation = live.angle_limit_q, live.innovation_limit_q
    assert innovation < limit
    for sign in (1, -1):
        assert step_with_alpha(live, sign * (limit + 2**20)) == LoopStop.ANGLE, sign
        jump = copy.deepcopy(live)
        jump.angle_limit_q = INT32_MAX  # only the innovation check can stop it
        predicted = jump.estimate[2]
        assert step_with_alpha(jump, predicted + sign * (innovation + 2**24)) == LoopStop.ESTIMATOR, sign
        assert step_with_alpha(jump, predicted + sign * (innovation // 4)) == LoopStop.NONE, sign


def test_arm_needs_every_load():
    """Arm refused (INCOMPLETE) with the gain, any one estimator row or the limits missing."""
    from firmware_protocol.messages import LoadEstimator, LoadGain, LoadLimits
    from rig.connect import open_rig
    from rig.control.config import BalanceConfig
    from rig.control.device_loop import controller_loads
    from tests.control.helpers import nominal_design, sim_config

    def without(drop):
        rig = open_rig(sim=True, sim_config=sim_config(), sim_firmware="python")
        try:
            rig.clear_faults()
            rig.clamp(False)
            rig.start_telemetry(1000)
            rig.keepalive(True)
            rig.wait_for_sample(1.0)
            loads = controller_loads(nominal_design(), BalanceConfig(), rig.info, x_ref_m=0.0, travel_margin_m=0.05,
                                     velocity_clip_m_s=1.0)
            rig.load_controller([m for m in loads if not drop(m)])
            rig.clock.sleep(0.01)
            try:
                rig.arm_loop()
            except RigError as refused:
                return str(refused)
            return None
        finally:
            rig.close()

    assert without(lambda m: False) is None  # everything loaded: armed
    missing = [lambda m: isinstance(m, LoadGain), lambda m: isinstance(m, LoadLimits)]
    missing += [lambda m, i=i: isinstance(m, LoadEstimator) and m.row == i for i in range(4)]
    for drop in missing:
        refused = without(drop)
        assert refused is not None and "INCOMPLETE" in refused.upper().replace(" ", "_"), refused


def f32_bits(*values):
    import struct

    return [struct.unpack("<I", struct.pack("<f", v))[0] for v in values]


def test_timeouts_loaded_while_running_act_from_the_next_tick(balancing):
    """PROTOCOL.md 5.10: LoadSwingUp and LoadLetDown while running are used from the next tick,
    their timeouts too (counted from the phase's start)."""
    _rig, firmware = balancing
    down = copy.deepcopy(firmware.loop)
    down.let_down()
    hanging = Input(x_um=0, x=0, v=0, has_v=False, alpha=down.tracking[2])
    for _ in range(100):  # 100 ms at 1 kHz
        assert down.step(hanging, 1, False, False)[0] == LoopStop.NONE
    law = f32_bits(0.6, 5.0, 1.0, 0.002 * 117.72, 0.01)
    assert down.load_let_down(law, 50, 500) == 0
    assert down.step(hanging, 1, False, False)[0] == LoopStop.LET_DOWN
