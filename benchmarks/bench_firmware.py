"""Cost of the C firmware's work on the host, and its size on the target, per CRC method; run by hand.

    python benchmarks/bench_firmware.py [--rounds 15] [--iterations 20000] [--cc gcc]

Builds firmware/tests/bench_device.c three times (RIG_CRC32_TABLE = 0 bitwise, 16 the
nibble table, 256 the byte table) with -O2, runs the three alternately (so load from
other work hits them alike) and prints, per case, the best of the rounds and the median
in brackets, in nanoseconds: each received frame from its first byte to the answer
handed to the HAL, a poll that takes and sends a telemetry sample, an idle poll, a poll
writing a refused output again, the worst main-loop pass (a sample due and a 64-byte
receive chunk full of queries, each answered) and the CRC of a telemetry payload. Then
the same in cycles of the x86 time-stamp counter (a constant-rate clock at the CPU's
nominal frequency; this machine's VM offers no core cycle counter). Then the flash each
CRC method costs in the Cortex-M3 build (arm-none-eabi-gcc -Os), and per image (lm3s,
STM32F4 step/dir, analog, cart) its flash, RAM and the static stack bound of
firmware/tools/stack_depth.py. Prints the load average: timing on a shared machine is
noisy, compare the columns of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[1] / "firmware"
METHODS = (0, 16, 256)
IMAGES = (
    ("lm3s6965evb", "lm3s6965evb", [], "lm3s6965evb"),
    ("stm32f4 (step/dir, stand-in)", "stm32f4", [], "stm32f4"),
    ("stm32f4 (analog, stand-in)", "stm32f4", ["DRIVE=analog", "VARIANT=-analog"], "stm32f4-analog"),
    ("stm32f4 (step/dir, cart)", "stm32f4", ["STANDIN=0", "VARIANT=-cart"], "stm32f4-cart"),
)


def tsc_mhz() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("cpu MHz"):
                return line.split(":")[1].strip()
    except OSError:
        pass
    return "?"


def run(argv: list[str]) -> str:
    done = subprocess.run(argv, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"bench_firmware: {' '.join(argv)} failed:\n{done.stdout}{done.stderr}")
    return done.stdout


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--iterations", type=int, default=20000)
    parser.add_argument("--cc", default="gcc")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-firmware-"))
    programs = {}
    for method in METHODS:
        build = tmp / f"crc{method}"
        run(["make", "-s", "-C", str(FIRMWARE), f"CC={args.cc}", f"BUILD={build}",
             f"EXTRA_CFLAGS=-DRIG_CRC32_TABLE={method}", f"{build}/bench_device"])
        programs[method] = build / "bench_device"
    results: dict[int, dict[str, list[dict]]] = {m: {} for m in METHODS}
    batches = 3
    for _ in range(batches):
        for method in METHODS:
            out = run([str(programs[method]), "--rounds", str(max(1, args.rounds // batches)),
                       "--iterations", str(args.iterations)])
            for line in out.splitlines():
                case = json.loads(line)
                results[method].setdefault(case["case"], []).append(case)
    load = os.getloadavg()
    print(f"host build, {args.cc} -O2, best of {batches} x {max(1, args.rounds // batches)} rounds of "
          f"{args.iterations} (median of the batches' medians in brackets), ns; load {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    names = list(results[METHODS[0]])
    whats = {c["case"]: c["what"] for c in results[METHODS[0]][names[0]] + sum(results[METHODS[0]].values(), [])}
    for unit in ("ns", "tsc"):
        if unit == "tsc":
            if all(c["best_tsc"] == 0 for c in results[METHODS[0]][names[0]]):
                break
            print(f"\nthe same in time-stamp-counter cycles (nominal {tsc_mhz()} MHz)")
        print(f"{'case':24s} " + " ".join(f"{'crc ' + str(m):>16s}" for m in METHODS) + "  what")
        for name in names:
            cells = []
            for method in METHODS:
                got = results[method][name]
                best = min(c[f"best_{unit}"] for c in got)
                median = sorted(c[f"median_{unit}"] for c in got)[len(got) // 2]
                cells.append(f"{best:7.0f} ({median:6.0f})")
            print(f"{name:24s} " + " ".join(f"{c:>16s}" for c in cells) + f"  {whats[name]}")

    if shutil.which("arm-none-eabi-gcc") is None:
        print("arm-none-eabi-gcc not found: no target sizes")
        return 0
    print("\nCortex-M3 (arm-none-eabi-gcc -Os), bytes of flash:")
    for method in METHODS:
        obj = tmp / f"crc32-{method}.o"
        run(["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb", "-Os", "-ffunction-sections", "-c",
             f"-DRIG_CRC32_TABLE={method}", f"-I{FIRMWARE / 'src'}", "-o", str(obj), str(FIRMWARE / "src" / "rig_crc32.c")])
        text = run(["arm-none-eabi-size", str(obj)]).splitlines()[1].split()
        print(f"  rig_crc32.o with RIG_CRC32_TABLE={method:<3d}: text {text[0]:>5s}, data {text[1]}, bss {text[2]}")
    target = tmp / "target"
    print("\nimages (bytes; RAM = data + bss, of which the stack reserve; stack = the static bound):")
    for label, board, variables, directory in IMAGES:
        run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={target}", "target", f"BOARD={board}", *variables])
        elf = target / directory / "rig-fw.elf"
        text, data, bss = (int(v) for v in run(["arm-none-eabi-size", str(elf)]).splitlines()[1].split()[:3])
        stack = json.loads(run([sys.executable, str(FIRMWARE / "tools" / "stack_depth.py"), str(target / directory),
                                "--json"]))
        print(f"  {label:28s} flash {text + data:6d}  RAM {data + bss:5d} (stack reserve 2048)  "
              f"stack bound {stack['bound_bytes']:4d}, main path {stack['main']['depth']}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
