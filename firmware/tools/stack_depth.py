#!/usr/bin/env python3
"""The worst-case stack depth of a Cortex-M image, from the compiler's call graph.

    python firmware/tools/stack_depth.py BUILD/BOARD [--json]

BUILD/BOARD is a target directory of `make target` (for example
firmware/build/stm32f4): the objects its link map names, their call graphs (`-fcallgraph-info=su`, the .ci
files beside the objects, with each function's frame in bytes) and rig-fw.elf. The
depth of a function is its frame plus the deepest of its callees. Calls through a
function pointer (the HAL's, `__indirect_call` in the graphs) are taken to reach any
function whose address the code stores (a relocation to it outside the vector table
and the debug sections) and that is not already on the call path (the stand-in's HAL
functions call the board's through the same kind of pointer; none calls itself), so
the bound holds whichever HAL function is called. Library
functions the graphs do not describe (memcpy, memset from newlib) are read from the
image's disassembly: their pushes and `sub sp`, and what they call.

An exception entry stacks 8 words (32 bytes, plus 4 to align the stack to 8; the
images use no floating-point unit, so there is no extended frame). The ports set no
interrupt priority, so every configurable exception runs at priority 0 and none
preempts another; only NMI and HardFault (fixed higher priorities) can come on top of
one. The bound printed is therefore

    main path + deepest priority-0 handler + its frame + deepest of NMI/HardFault + its frame

except that a fault handler which sets the stack pointer back to the top (the ports'
fault_entry does) adds only its exception frame there, and its own depth counts from the
top: the bound is then the larger of the two.

Recursion or a frame the compiler marks dynamic (alloca, VLAs) is refused: there is no
static bound then. Exit status 1 on either, or on a tool missing.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

EXCEPTION_FRAME = 32 + 4  # basic frame, 8 words, plus the alignment pad
NAMES = {1: "reset", 2: "NMI", 3: "HardFault", 4: "MemManage", 5: "BusFault", 6: "UsageFault", 11: "SVCall",
         12: "DebugMonitor", 14: "PendSV", 15: "SysTick"}
SKIP_SECTIONS = re.compile(r"^\.(vectors|debug|ARM|comment)")


class StackError(Exception):
    pass


def tool(name: str, *argv: str) -> str:
    try:
        done = subprocess.run([f"arm-none-eabi-{name}", *argv], capture_output=True, text=True, check=True)
    except FileNotFoundError:
        raise StackError(f"arm-none-eabi-{name} not found (install binutils-arm-none-eabi)") from None
    except subprocess.CalledProcessError as exc:
        raise StackError(f"arm-none-eabi-{name} {' '.join(argv)}: {exc.stderr.strip()}") from None
    return done.stdout


NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
GRAPH = re.compile(r'graph: \{ title: "([^"]+)"')
FRAME = re.compile(r"\\n(\d+) bytes \(([a-z,]+)\)")


class Graph:
    def __init__(self) -> None:
        self.frame: dict[str, int] = {}  # function title -> bytes
        self.calls: dict[str, set[str]] = {}
        self.address_taken: set[str] = set()
        self.source: dict[str, str] = {}  # function title -> the file defining it
        self.elf_calls: dict[str, set[str]] = {}  # function name -> what its code branches to, from the image
        self.resets_stack: set[str] = set()  # handlers that start from the top of the stack again
        self.linked: set[str] = set()  # every function symbol of the image
        self.not_linked: set[str] = set()  # callees in a call graph that the image does not hold

    def read_callgraph(self, ci: Path) -> str:
        text = ci.read_text()
        source = GRAPH.search(text).group(1)
        for title, label in NODE.findall(text):
            frame = FRAME.search(label)
            if frame is None:
                continue  # a declaration: defined elsewhere, or in the library
            if "dynamic" in frame.group(2) and "bounded" not in frame.group(2):
                raise StackError(f"{title}: a dynamic stack frame ({frame.group(2)}): no static bound")
            self.frame[title] = int(frame.group(1))
            self.source[title] = source
            self.calls.setdefault(title, set())
        for source_name, target in EDGE.findall(text):
            self.calls.setdefault(source_name, set()).add(target)
        return source

    def read_object(self, obj: Path, source: str) -> None:
        """The functions whose address the object stores (function-pointer tables, HAL setup)."""
        functions = {}
        for line in tool("readelf", "-sW", str(obj)).splitlines():
            fields = line.split()
            if len(fields) >= 8 and fields[3] == "FUNC" and fields[6] != "UND":
                functions[fields[7]] = fields[4]  # LOCAL or GLOBAL
        section = None
        for line in tool("objdump", "-r", str(obj)).splitlines():
            header = re.match(r"RELOCATION RECORDS FOR \[(.+)\]:", line)
            if header:
                section = header.group(1)
                continue
            fields = line.split()
            if section is None or SKIP_SECTIONS.match(section) or len(fields) != 3:
                continue
            kind, symbol = fields[1], fields[2].split("+")[0].split("-")[0]
            if kind not in ("R_ARM_ABS32", "R_ARM_THM_MOVW_ABS_NC", "R_ARM_THM_MOVT_ABS"):
                continue
            if functions.get(symbol) == "LOCAL":
                self.address_taken.add(f"{source}:{symbol}")
            elif symbol in functions or not symbol.startswith("."):
                self.address_taken.add(symbol)  # a global function, here or in another object (filtered later)

    def read_library(self, elf: Path) -> None:
        """Frames of the functions no call graph describes, from the image's disassembly."""
        code = {f[7] for f in (line.split() for line in tool("readelf", "-sW", str(elf)).splitlines())
                if len(f) >= 8 and f[3] == "FUNC"}  # not the constants the link script puts in .text
        name = None
        frames: dict[str, int] = {}
        calls: dict[str, set[str]] = {}
        for line in tool("objdump", "-d", "--no-show-raw-insn", str(elf)).splitlines():
            start = re.match(r"^[0-9a-f]+ <([^>]+)>:", line)
            if start:
                name = start.group(1) if start.group(1) in code else None
                if name is not None:
                    frames[name], calls[name] = 0, set()
                continue
            if name is None:
                continue
            push = re.search(r"\t(push|stmdb\s+sp!),?\s*\{([^}]*)\}", line)
            if push:
                frames[name] += 4 * len([r for r in push.group(2).split(",") if r.strip()])
            sub = re.search(r"\tsub(?:\.w)?\s+sp,\s*(?:sp,\s*)?#(\d+)", line)
            if sub:
                frames[name] += int(sub.group(1))
            call = re.search(r"\t(bl|b|b\.w)\s+[0-9a-f]+ <([^>+]+)>", line)
            if call and call.group(2) != name:
                calls[name].add(call.group(2))  # a call, or a tail call to another function
            if re.search(r"\tmov\s+sp,", line):
                self.resets_stack.add(name)
            if re.search(r"\tbl?x\s+r\d", line) and "bx\tlr" not in line:
                if re.search(r"\tblx\s+r\d", line):
                    calls[name].add("__indirect_call")
        self.elf_calls = calls
        self.linked = set(frames)
        for function, frame in frames.items():
            if function not in self.frame:
                self.frame[function] = frame
                self.calls[function] = calls[function]

    def callees(self, title: str) -> set[str]:
        calls = set(self.calls.get(title, ()))
        name = title.split(":")[-1]
        if not calls and self.frame.get(title) == 0 and name in self.elf_calls:
            calls = set(self.elf_calls[name])  # a naked function: its branches, from the image
        if "__indirect_call" in calls:
            # through a function pointer: any stored function, except those already on the path
            # and, from a HAL function itself, its own file's (the stand-in wraps the board's)
            calls.discard("__indirect_call")
            calls |= {t for t in self.address_taken if t in self.frame
                      and not (title in self.address_taken and self.source.get(t) == self.source.get(title))}
        return calls

    def depth(self, title: str, path: tuple[str, ...] = ()) -> tuple[int, list[str]]:
        if title in path:
            raise StackError("recursion: " + " -> ".join(path + (title,)))
        if title not in self.frame:
            if title in self.linked:
                raise StackError(f"{title}: called from {path[-1] if path else '?'}: no frame known for it")
            # not in the image: the compiler noted a library call it then optimised away
            # (a call that is really there would not have linked)
            self.not_linked.add(title)
            return 0, []
        deepest, chain = 0, []
        for callee in sorted(self.callees(title)):
            if callee in path and path and callee in self.address_taken:
                continue  # a HAL function is not called again from within itself
            d, c = self.depth(callee, path + (title,))
            if d > deepest:
                deepest, chain = d, c
        return self.frame[title] + deepest, [title] + chain


def vectors(startup_object: Path, source: str) -> dict[int, str]:
    """Exception number -> handler title, from the relocations of the vector table."""
    handlers = {}
    functions = {}
    for line in tool("readelf", "-sW", str(startup_object)).splitlines():
        fields = line.split()
        if len(fields) >= 8 and fields[3] == "FUNC" and fields[6] != "UND":
            functions[fields[7]] = fields[4]
    section = None
    for line in tool("objdump", "-r", str(startup_object)).splitlines():
        header = re.match(r"RELOCATION RECORDS FOR \[(.+)\]:", line)
        if header:
            section = header.group(1)
            continue
        fields = line.split()
        if section == ".vectors" and len(fields) == 3 and fields[1] == "R_ARM_ABS32":
            number = int(fields[0], 16) // 4
            symbol = fields[2]
            if number == 0:
                continue  # the initial stack pointer
            handlers[number] = f"{source}:{symbol}" if functions.get(symbol) == "LOCAL" else symbol
    return handlers


def analyse(target: Path) -> dict:
    graph = Graph()
    # the objects the image was linked from (the map's LOAD lines; a stale object left in
    # the directory by an older layout is not part of it)
    mapfile = target / "rig-fw.map"
    if not mapfile.exists():
        raise StackError(f"{mapfile}: no link map (build with `make target`)")
    objects = [target / Path(line.split()[1]).relative_to(Path(line.split()[1]).parents[1])
               for line in mapfile.read_text().splitlines() if line.startswith("LOAD ") and line.endswith(".o")]
    startup = None
    for obj in objects:
        ci = obj.with_suffix(".ci")
        if not ci.exists():
            raise StackError(f"{ci}: no call graph (build with -fcallgraph-info=su, as `make target` does)")
        source = graph.read_callgraph(ci)
        graph.read_object(obj, source)
        if obj.name == "startup.o":
            startup = (obj, source)
    elf = target / "rig-fw.elf"
    graph.read_library(elf)
    if startup is None:
        raise StackError(f"{target}: no startup.o (the vector table)")
    handlers = vectors(*startup)
    reset = handlers.get(1)
    main_depth, main_chain = graph.depth(reset)
    entries = {}
    for number, title in sorted(handlers.items()):
        if number == 1 or title in (t for n, t in handlers.items() if n < number):
            continue
        d, chain = graph.depth(title)
        entries[title] = {"exceptions": [NAMES.get(n, f"IRQ{n - 16}") for n, t in handlers.items() if t == title],
                          "depth": d, "chain": chain}
    fixed = {t for n, t in handlers.items() if n in (2, 3)}
    level0 = [e for t, e in entries.items() if t not in fixed]
    high = [e for t, e in entries.items() if t in fixed]
    deepest0 = max(level0, key=lambda e: e["depth"]) if level0 else {"depth": 0, "chain": []}
    deepest_high = max(high, key=lambda e: e["depth"]) if high else {"depth": 0, "chain": []}
    high_title = next((t for t, e in entries.items() if e is deepest_high), None)
    if high_title is not None and high_title.split(":")[-1] in graph.resets_stack:
        # the fault handler starts again from the top of the stack: its frame is still
        # stacked where the fault happened, its own calls are not on top of the rest
        on_top = EXCEPTION_FRAME
        bound = max(main_depth + deepest0["depth"] + EXCEPTION_FRAME + on_top, deepest_high["depth"])
    else:
        bound = main_depth + deepest0["depth"] + EXCEPTION_FRAME + deepest_high["depth"] + EXCEPTION_FRAME
    return {
        "main": {"depth": main_depth, "chain": main_chain},
        "handlers": entries,
        "deepest_priority0_handler": deepest0,
        "deepest_nmi_or_hardfault": deepest_high,
        "bound_bytes": bound,
        "not_linked": sorted(graph.not_linked),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("target", type=Path, help="a `make target` directory, e.g. firmware/build/stm32f4")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    try:
        result = analyse(args.target)
    except StackError as exc:
        print(f"stack_depth: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print(f"main path: {result['main']['depth']} B  ({' -> '.join(c.split(':')[-1] for c in result['main']['chain'])})")
    for title, entry in sorted(result["handlers"].items(), key=lambda kv: -kv[1]["depth"]):
        print(f"  {'/'.join(entry['exceptions'])[:40]:40s} {entry['depth']:5d} B  {title.split(':')[-1]}")
    print(f"bound: {result['bound_bytes']} B (main + deepest priority-0 handler + a fault on top, "
          f"{EXCEPTION_FRAME} B per exception frame)")
    if result["not_linked"]:
        print(f"(calls in the call graphs the image does not hold: {', '.join(result['not_linked'])})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
