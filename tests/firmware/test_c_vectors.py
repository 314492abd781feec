"""The C codec, receiver and device against firmware_protocol/vectors.json, both ways.

firmware/tests/vectors_tool.c runs the C code (built with ASan + UBSan, by gcc and by
clang); this file feeds it every vector and compares: each message encoded from its
fields gives the vector's payload and frame, each frame decodes to the fields, each
corrupted stream gives the expected messages and counters, each device stream gives
the expected answers (the simulator build and the real-firmware build).
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import pytest

from firmware_protocol import codec

VECTORS = json.loads((Path(codec.__file__).parent / "vectors.json").read_text())
MICRO_FIELDS = {
    "velocity_m_s", "angle_rad", "value", "travel_min_m", "travel_max_m", "max_velocity_m_s",
    "cart_position_m", "cart_velocity_m_s", "commanded_velocity_m_s", "setpoint_m", "angle_limit_rad",
    "travel_margin_m", "velocity_clip_m_s", "innovation_limit_rad", "applied_velocity_m_s", "x_m", "x_dot_m_s",
    "alpha_rad", "alpha_dot_rad_s",
}
MILLI_FIELDS = {"watchdog_s", "link_grace_s", "max_link_grace_s", "timeout_s", "settle_s"}
F32_FIELDS = {"gain", "transition", "correction", "input_gain", "tracking_gain", *codec.SWING_UP_F32, *codec.LET_DOWN_F32}
LIST_FIELDS = {"telemetry_rates_hz", "loop_rates_hz"}


def f32_bits(value: float) -> int:
    """The IEEE 754 binary32 bit pattern of ``value`` (the tool prints f32 fields so)."""
    return struct.unpack("<I", struct.pack("<f", value))[0]
COUNTERS = (
    "frames_ok", "crc_errors", "cobs_errors", "oversized", "too_short", "bytes_discarded", "resyncs",
    "messages_ok", "unknown_type", "bad_length", "bad_value", "sequence_gaps", "sequence_restarts",
)


def raw(name: str, value) -> str:
    """A vectors.json field (SI units) as the integer the wire carries, as the tool prints it."""
    if value is None:
        return str(0x7FFFFFFF)
    if isinstance(value, bool):
        return "1" if value else "0"
    if name in MICRO_FIELDS:
        return str(round(value * 1_000_000))
    if name in MILLI_FIELDS:
        return str(round(value * 1000))
    if name in F32_FIELDS:
        return ",".join(str(f32_bits(v)) for v in value) if isinstance(value, list) else str(f32_bits(value))
    if name == "firmware_id":
        return value.encode("ascii").hex()
    if name in LIST_FIELDS:
        return ",".join(str(r) for r in value)
    return str(int(value))


def expected_message(type_code: int, seq: int, fields: dict) -> tuple:
    """What a "msg" line of the tool must say: the header and the raw fields."""
    return ("ok", str(type_code), str(seq)), {k: raw(k, v) for k, v in fields.items()}


def message_of(line: str) -> tuple:
    words = line.split()
    assert words[0] == "msg", line
    return tuple(words[1:4]), parse_fields(line)


def parse_fields(line: str) -> dict[str, str]:
    return dict(part.split("=", 1) for part in line.split()[4:])


class Tool:
    """All the vector commands run through one process per build variant."""

    def __init__(self, host_build, variant: str):
        self.commands: list[str] = []
        for e in VECTORS["messages"]:
            fields = " ".join(f"{k}={raw(k, v)}" for k, v in e["fields"].items())
            self.commands.append(f"encode {e['type_code']} {e['seq']} {fields}".rstrip())
            self.commands.append(f"decode {e['frame_hex']}")
        for e in VECTORS["corrupted"]:
            self.commands.append(f"decode {e['stream_hex']}")
        for e in VECTORS["device"]:
            self.commands.append(f"device {e['stream_hex']}")
        self.commands.append("crc " + VECTORS["crc32_check"]["input_ascii"].encode().hex())
        done = host_build.run(f"vectors_tool_{variant}", input="\n".join(self.commands) + "\n")
        assert done.returncode == 0, f"vectors_tool_{variant} ({host_build.cc}) failed:\n{done.stderr}"
        self.answers: dict[str, list[str]] = {}
        lines = iter(done.stdout.splitlines())
        for command in self.commands:
            answer = []
            for line in lines:
                if line == "end":
                    break
                answer.append(line)
            self.answers[command] = answer
        assert len(self.answers) == len(self.commands)

    def __call__(self, command: str) -> list[str]:
        return self.answers[command]


@pytest.fixture(scope="module")
def tools(host_build):
    return {variant: Tool(host_build, variant) for variant in ("sim", "real")}


def by_name(entries):
    return pytest.mark.parametrize("entry", entries, ids=[e["name"] for e in entries])


def test_crc_check_value(tools):
    check = VECTORS["crc32_check"]
    assert tools["real"]("crc " + check["input_ascii"].encode().hex()) == [f"crc {check['crc_hex']}"]
    assert f"{zlib.crc32(check['input_ascii'].encode()):08x}" == check["crc_hex"]


@by_name(VECTORS["messages"])
def test_c_encoding_gives_the_vector_bytes(tools, entry):
    fields = " ".join(f"{k}={raw(k, v)}" for k, v in entry["fields"].items())
    command = f"encode {entry['type_code']} {entry['seq']} {fields}".rstrip()
    for tool in tools.values():
        assert tool(command) == [f"payload {entry['payload_hex']} frame {entry['frame_hex']}"]


@by_name(VECTORS["messages"])
def test_c_decoding_gives_the_vector_fields(tools, entry):
    answer = tools["real"](f"decode {entry['frame_hex']}")
    assert message_of(answer[0]) == expected_message(entry["type_code"], entry["seq"], entry["fields"])
    counters = parse_fields("x x x x " + answer[1].removeprefix("counters "))
    assert {k: int(v) for k, v in counters.items() if int(v)} == {"frames_ok": 1, "messages_ok": 1}


TYPE_CODE = {cls.__name__: int(code) for cls, code in codec.TYPE_OF.items()}


def expected_type_code(name: str) -> int:
    return TYPE_CODE[name]


@by_name(VECTORS["corrupted"])
def test_c_receiver_on_corrupted_streams(tools, entry):
    answer = tools["real"](f"decode {entry['stream_hex']}")
    messages = [message_of(line) for line in answer if line.startswith("msg ok")]
    expected = [expected_message(expected_type_code(e["type"]), e["seq"], e["fields"]) for e in entry["expected"]]
    assert messages == expected
    counters = dict(part.split("=") for part in answer[-1].split()[1:])
    assert tuple(counters) == COUNTERS
    assert {k: int(v) for k, v in counters.items() if int(v)} == entry["counters"]


@by_name(VECTORS["device"])
@pytest.mark.parametrize("variant", ["sim", "real"])
def test_c_device_answers(tools, entry, variant):
    answer = tools[variant](f"device {entry['stream_hex']}")
    expected = entry["answers"] if variant == "sim" else entry.get("answers_real_firmware", entry["answers"])
    assert len(answer) == len(expected), answer
    for line, e in zip(answer, expected):
        words = line.split()
        assert words[:4] == ["msg", "ok", str(expected_type_code(e["type"])), str(e["seq"])], line
        got = parse_fields(line)
        assert {k: got[k] for k in e["fields"]} == {k: raw(k, v) for k, v in e["fields"].items()}, line
