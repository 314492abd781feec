"""Hardware in the loop: the real Cortex-M binary (the lm3s6965evb's HIL build) in QEMU
swings up and balances the simulator's plant over its second UART, in lock step with its
ticks (`firmware/emulate --hil`, rig/sim/hil.py), and follows the same trajectory as the
C core behind the simulator, tick for tick: the same fixed-point bits on the M3 as on
the host. The default run covers the swing-up, the catch and a short hold (about 20 s:
the plant steps at the emulator's pace, about a fifth of real time); `-m slow` runs
`rig balance --on-device --swing-up` to the end over the emulated board's pty."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from firmware_protocol.messages import LoopPhase
from rig.connect import open_rig
from rig.control.config import BalanceConfig
from rig.control.device_loop import controller_loads
from rig.control.swingup import swing_up_plant
from rig.sim.hil import hil_config
from tests.control.helpers import nominal_design
from tests.firmware.conftest import FIRMWARE, require_tool
from tests.firmware.test_emulated import start_emulator

pytestmark = pytest.mark.realtime

TICKS = 2900
"""Reports compared: the swing-up (caught about 2.4 s after Arm) and half a second held."""


def emulated_hil():
    require_tool("make", "make")
    require_tool("arm-none-eabi-gcc", "gcc-arm-none-eabi and libnewlib-arm-none-eabi")
    require_tool("qemu-system-arm", "qemu-system-arm")
    return start_emulator("--hil", "--angle-noise", "0")


def swing_up_reports(rig, ticks: int) -> list:
    """Load the nominal design and swing-up, arm to swing up, and collect the device's
    reports up to tick ``ticks`` (pinging meanwhile); then disarm."""
    config = BalanceConfig()
    swing = swing_up_plant(nominal=config.nominal_plant.parameters())
    rig.clear_faults()
    rig.clamp(False)
    rig.start_telemetry(1000)
    rig.keepalive(True)
    rig.wait_for_sample(5.0)
    rig.load_controller(controller_loads(nominal_design(), config, rig.info, x_ref_m=0.0, travel_margin_m=0.05,
                                         velocity_clip_m_s=1.0, swing_plant=swing))
    rig.clock.sleep(0.05)
    rig.arm_loop(swing_up=True)
    reports = []
    while not reports or reports[-1].tick < ticks:
        rig.clock.sleep(0.02)
        got = [r for r, _ in rig.drain_loop_reports()]
        assert got or rig.link_lost is None
        reports += got
    rig.disarm_loop()
    return [r for r in reports if r.phase != LoopPhase.IDLE and r.tick <= ticks]


def essence(reports) -> list[tuple]:
    return [(r.tick, r.applied_velocity_m_s, r.x_m, r.x_dot_m_s, r.alpha_rad, r.alpha_dot_rad_s, int(r.phase), r.attempt)
            for r in reports]


def test_the_binary_in_qemu_follows_the_c_core_behind_the_simulator_tick_for_tick():
    process, ports = emulated_hil()
    try:
        with open_rig(port=ports["port"]) as rig:
            assert rig.info.has_controller and rig.info.stand_in
            emulated = swing_up_reports(rig, TICKS)
    finally:
        process.terminate()
        process.wait(timeout=10)
    with open_rig(sim=True, sim_config=hil_config(angle_noise_rad=0.0), sim_firmware="c") as rig:
        simulated = swing_up_reports(rig, TICKS)
    phases = {r.phase for r in emulated}
    assert LoopPhase.SWINGING in phases and LoopPhase.BALANCING in phases, "swung up and caught within the window"
    assert len(emulated) >= TICKS - 5
    assert essence(emulated) == essence(simulated)


@pytest.mark.slow
def test_rig_balance_on_device_swings_up_the_hil_plant_over_the_emulated_pty(tmp_path):
    process, ports = emulated_hil()
    try:
        done = subprocess.run([sys.executable, "-m", "rig.cli", "balance", "--port", ports["port"], "--on-device",
                               "--swing-up", "--duration", "2", "--json", "--out", str(tmp_path / "hil.mcap")],
                              cwd=FIRMWARE.parent, capture_output=True, text=True, timeout=600)
    finally:
        process.terminate()
        process.wait(timeout=10)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout)
    assert result["outcome"] == "balanced" and result["swing_up"]["caught"] and result["deadline_misses"] == 0
