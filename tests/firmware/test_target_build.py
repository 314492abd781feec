"""The Cortex-M3 image (lm3s6965evb): it builds warning-free, fits, and uses no floating point.

`make target` cross-compiles the core and the board port with arm-none-eabi-gcc -Os and
the same warnings-as-errors flags as the host; the image must stay under 16 KiB of flash
and, with the stack reserve taken out, 4 KiB of static RAM; the protocol and state
machine alone (the core objects) likewise. No soft-float helper may be linked (the wire
is fixed point), and the vector table must hold the stack top and a Thumb reset address.
"""

from __future__ import annotations

import re
import subprocess

import pytest

from tests.firmware.conftest import make, require_tool

STACK_RESERVE = 2048  # board/lm3s6965evb/link.ld


@pytest.fixture(scope="module")
def target(tmp_path_factory):
    for tool in ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "arm-none-eabi-objcopy"):
        require_tool(tool, "gcc-arm-none-eabi and libnewlib-arm-none-eabi")
    require_tool("make", "make")
    build = tmp_path_factory.mktemp("target")
    make("target", BUILD=str(build))
    return build / "lm3s6965evb"


def size(*paths) -> list[tuple[int, int, int]]:
    out = subprocess.run(["arm-none-eabi-size", *map(str, paths)], capture_output=True, text=True, check=True).stdout
    return [tuple(int(v) for v in line.split()[:3]) for line in out.splitlines()[1:]]


def test_image_fits_the_budget(target):
    (text, data, bss), = size(target / "rig-fw.elf")
    assert text + data < 16 * 1024
    assert data + bss - STACK_RESERVE < 4 * 1024


def test_protocol_and_state_machine_fit_the_budget(target):
    objects = sorted((target / "core").glob("*.o"))
    assert [o.stem for o in objects] == ["rig_codec", "rig_crc32", "rig_device", "rig_frame"]
    sizes = size(*objects)
    assert sum(t + d for t, d, _b in sizes) < 16 * 1024
    assert sum(d + b for _t, d, b in sizes) == 0  # no static state: the board owns the rig_device


def test_no_floating_point_is_linked(target):
    symbols = subprocess.run(["arm-none-eabi-nm", str(target / "rig-fw.elf")], capture_output=True, text=True,
                             check=True).stdout
    soft_float = re.findall(r"\b__aeabi_[fdi]2[fd]|\b__aeabi_[fd](add|sub|mul|div|cmp\w*)\b|\b__(add|sub|mul|div)[sd]f3\b",
                            symbols)
    assert soft_float == []
    assert "rig_device_poll" in symbols and "board_uart0_handler" in symbols


def test_vector_table_holds_the_stack_top_and_a_thumb_reset(target, tmp_path):
    binary = tmp_path / "image.bin"
    subprocess.run(["arm-none-eabi-objcopy", "-O", "binary", str(target / "rig-fw.elf"), str(binary)], check=True)
    head = binary.read_bytes()[:8]
    stack_top = int.from_bytes(head[:4], "little")
    reset = int.from_bytes(head[4:8], "little")
    assert stack_top == 0x20000000 + 64 * 1024
    assert reset & 1 and reset < 256 * 1024
