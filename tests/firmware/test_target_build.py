"""The Cortex-M images build warning-free, fit, and use no floating point: both ports.

`make target BOARD=...` cross-compiles the core and the board port with
arm-none-eabi-gcc -Os and the same warnings-as-errors flags as the host: the
lm3s6965evb (Cortex-M3) and the STM32F4 (Cortex-M4, step/dir and analog drive, with the
stand-in for QEMU and without it for a cart); each image must stay under 32 KiB of flash
(16 KiB before the balance loop on the device: its fixed-point estimator, LQR, swing-up
and let-down took about 6 KiB; the smallest parts a lab would use, an STM32F103C8 or an
F401, have 64 KiB) and, with the stack reserve taken out, 4 KiB of static RAM; the
protocol, the state machine and the loop alone (the core objects) 24 KiB. No
soft-float helper may be linked (the wire is fixed point, and so is the loop: the same
code on the Cortex-M3 without an FPU), and the vector table must hold the stack top and
a Thumb reset address.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from tests.firmware.conftest import FIRMWARE, make, require_tool

STACK_RESERVE = 2048  # board/lm3s6965evb/link.ld


# (board, make variables, the directory it lands in, RAM origin and size, flash origin and size)
IMAGES = {
    "lm3s6965evb": ("lm3s6965evb", {}, "lm3s6965evb", 0x20000000, 64 * 1024, 0, 256 * 1024),
    "stm32f4": ("stm32f4", {}, "stm32f4", 0x20000000, 128 * 1024, 0x08000000, 1024 * 1024),
    "stm32f4-analog": ("stm32f4", {"DRIVE": "analog", "VARIANT": "-analog"}, "stm32f4-analog", 0x20000000,
                       128 * 1024, 0x08000000, 1024 * 1024),
    "stm32f4-cart": ("stm32f4", {"STANDIN": "0", "VARIANT": "-cart"}, "stm32f4-cart", 0x20000000, 128 * 1024,
                     0x08000000, 1024 * 1024),
}


@pytest.fixture(scope="module", params=sorted(IMAGES))
def image(request, tmp_path_factory):
    for tool in ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "arm-none-eabi-objcopy"):
        require_tool(tool, "gcc-arm-none-eabi and libnewlib-arm-none-eabi")
    require_tool("make", "make")
    board, variables, directory, *memory = IMAGES[request.param]
    build = tmp_path_factory.mktemp("target")
    make("target", BOARD=board, BUILD=str(build), **variables)
    return request.param, build / directory, memory


@pytest.fixture
def target(image):
    return image[1]


def size(*paths) -> list[tuple[int, int, int]]:
    out = subprocess.run(["arm-none-eabi-size", *map(str, paths)], capture_output=True, text=True, check=True).stdout
    return [tuple(int(v) for v in line.split()[:3]) for line in out.splitlines()[1:]]


def test_image_fits_the_budget(target):
    (text, data, bss), = size(target / "rig-fw.elf")
    assert text + data < 32 * 1024
    assert data + bss - STACK_RESERVE < 4 * 1024


def test_protocol_and_state_machine_fit_the_budget(target):
    objects = sorted((target / "core").glob("*.o"))
    assert [o.stem for o in objects] == ["rig_codec", "rig_crc32", "rig_device", "rig_frame", "rig_loop"]
    sizes = size(*objects)
    assert sum(t + d for t, d, _b in sizes) < 24 * 1024
    assert sum(d + b for _t, d, b in sizes) == 0  # no static state: the board owns the rig_device


def test_no_floating_point_is_linked(target):
    symbols = subprocess.run(["arm-none-eabi-nm", str(target / "rig-fw.elf")], capture_output=True, text=True,
                             check=True).stdout
    soft_float = re.findall(r"\b__aeabi_[fdi]2[fd]|\b__aeabi_[fd](add|sub|mul|div|cmp\w*)\b|\b__(add|sub|mul|div)[sd]f3\b",
                            symbols)
    assert soft_float == []
    assert "rig_device_poll" in symbols and "board_fault_stop" in symbols and "board_safe_outputs" in symbols


def test_every_fault_vector_stops_the_drive(target, tmp_path):
    """Every exception and interrupt entry is fault_entry or a handler of the port's own."""
    binary = tmp_path / "image.bin"
    subprocess.run(["arm-none-eabi-objcopy", "-O", "binary", "-j", ".text", str(target / "rig-fw.elf"), str(binary)],
                   check=True)
    symbols = {}
    for line in subprocess.run(["arm-none-eabi-nm", str(target / "rig-fw.elf")], capture_output=True, text=True,
                               check=True).stdout.splitlines():
        parts = line.split()
        if len(parts) == 3:
            symbols[int(parts[0], 16)] = parts[2]
    data = binary.read_bytes()
    entries = [int.from_bytes(data[4 * i : 4 * i + 4], "little") for i in range(2, 16 + 20)]
    handlers = {symbols.get(e & ~1) for e in entries if e}  # 0: a reserved entry
    assert "fault_entry" in handlers
    assert handlers <= {"fault_entry", "reset_handler", "board_systick_handler", "board_uart0_handler",
                        "board_watchdog_handler", "board_timer0a_handler", "board_usart1_handler", "board_exti_handler"}
    hardfault = symbols[int.from_bytes(data[12:16], "little") & ~1]
    assert hardfault == "fault_entry"


def test_reset_handler_writes_the_safety_lines_first(target):
    """The first call in reset_handler is board_safe_outputs, before .data and .bss."""
    out = subprocess.run(["arm-none-eabi-objdump", "-d", "--disassemble=reset_handler", str(target / "rig-fw.elf")],
                         capture_output=True, text=True, check=True).stdout
    instructions = [line.split("\t")[2] for line in out.splitlines() if re.match(r"\s+[0-9a-f]+:\t", line)]
    first_call = next(i for i, ins in enumerate(instructions) if ins.startswith(("bl", "b.", "b\t", "blx")))
    assert "<board_safe_outputs>" in out.splitlines()[[j for j, line in enumerate(out.splitlines())
                                                        if re.match(r"\s+[0-9a-f]+:\t", line)][first_call]]
    assert not any(ins.startswith("str") for ins in instructions[:first_call]), "no store before it (a push only)"


def test_vector_table_holds_the_stack_top_and_a_thumb_reset(image, tmp_path):
    _name, target, (ram, ram_size, flash, flash_size) = image
    binary = tmp_path / "image.bin"
    subprocess.run(["arm-none-eabi-objcopy", "-O", "binary", str(target / "rig-fw.elf"), str(binary)], check=True)
    head = binary.read_bytes()[:8]
    stack_top = int.from_bytes(head[:4], "little")
    reset = int.from_bytes(head[4:8], "little")
    assert stack_top == ram + ram_size
    assert reset & 1 and flash <= reset < flash + flash_size


def test_the_static_stack_bound_fits_the_reserve(target):
    """firmware/tools/stack_depth.py's bound (the main path, an interrupt and a fault on top)
    is below STACK_SIZE; the main path is the protocol's answer path, every handler is seen."""
    require_tool("arm-none-eabi-readelf", "binutils-arm-none-eabi")
    done = subprocess.run([sys.executable, str(FIRMWARE / "tools" / "stack_depth.py"), str(target), "--json"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert 400 < result["bound_bytes"] < STACK_RESERVE
    chain = [c.split(":")[-1] for c in result["main"]["chain"]]
    assert chain[:2] == ["reset_handler", "main"] and "rig_device_receive" in chain
    exceptions = {e for entry in result["handlers"].values() for e in entry["exceptions"]}
    assert {"NMI", "HardFault", "MemManage", "BusFault", "UsageFault", "SysTick"} <= exceptions
