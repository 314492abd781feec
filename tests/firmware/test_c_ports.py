"""The board ports' register logic on the host, under ASan + UBSan, built by gcc and clang.

firmware/tests/test_port_lm3s.c and test_port_stm32f4.c compile each port's board code
with -DRIG_MMIO_FAKE against a fake register file (firmware/tests/fake_mmio.c): the
order of the safety writes at reset and in the fault handlers (the drive off before
anything else), bounded waits for clocks that never start, the watchdogs' start and
feeding, the reset cause from each chip's flags, the STM32's TIM5 calibration, UART,
encoder, step/dir ramp and step count (and, built again, the analog drive), the
EXTI-latched switches. These are what QEMU 7.2 cannot run (its STM32 RCC, GPIO, IWDG and
DMA are stubs). firmware/tests/test_reset.c checks the reset record's rules.
"""

from __future__ import annotations

import re

import pytest


@pytest.mark.parametrize("program", ["test_reset", "test_port_lm3s", "test_port_stm32f4", "test_port_stm32f4_analog"])
def test_port_register_logic(host_build, program):
    done = host_build.run(program)
    assert done.returncode == 0, f"{host_build.cc} {program}:\n{done.stdout}{done.stderr}"
    checks = int(re.search(r"(\d+) checks, 0 failed", done.stdout).group(1))
    assert checks >= 10
