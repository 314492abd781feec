"""Regenerate and extend firmware_protocol/vectors.json (a maintenance tool, not a test).

    python -m tests.firmware_protocol.vectors_update          # rewrite the file, print what changed
    python -m tests.firmware_protocol.vectors_update --check  # exit 1 if it would change

What it does, so that a change of the protocol is one reviewed diff of the vectors:

- ``protocol_version`` becomes the codec's;
- every message vector keeps its name, seq and fields (the inputs) and gets its type
  code, payload and frame again from `firmware_protocol.codec`; the entries of
  `NEW_MESSAGES` are added when their name is missing;
- every corrupted stream is checked (the messages and counters a fresh decoder gives);
  a mismatch is an error to fix by hand, never rewritten;
- every device stream (and those of `NEW_DEVICE`) gets its answers from the simulated
  rig's Python device, the fields compared being those listed before (HelloReply: only
  protocol_version, as the firmware ids differ; new answers: all fields), and the
  real-firmware answers from the spec's differences (section 5.1 step 4: the simulator's
  commands are Nack(UNSUPPORTED) on real firmware; Capabilities without
  Feature.SIMULATED). tests/firmware/test_c_vectors.py then holds the C core's real
  build to those, so a wrong rule here fails there.

Nothing is generated from the C code: the C tests check it against this file.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import struct
import sys
from pathlib import Path

from firmware_protocol import codec, framing
from firmware_protocol.codec import MessageDecoder, encode, encode_payload, message_fields
from firmware_protocol.messages import (
    PROTOCOL_VERSION,
    Arm,
    ArmMode,
    Capabilities,
    Diagnostics,
    Disarm,
    DisarmMode,
    Fault,
    Feature,
    GetCapabilities,
    GetDiagnostics,
    LoadEstimator,
    LoadGain,
    LoadLetDown,
    LoadLimits,
    LoadSwingUp,
    LoopFlag,
    LoopPhase,
    LoopReport,
    LoopStop,
    Nack,
    NackReason,
    Ping,
    ResetCause,
    SimFault,
    SimFaultKind,
    Status,
    Telemetry,
)

PATH = Path(codec.__file__).parent / "vectors.json"
F32_MAX = 3.4028234663852886e38
F32_TINY = 1.401298464324817e-45  # the smallest subnormal

NEW_MESSAGES = [
    ("get_capabilities", 3, GetCapabilities()),
    ("get_diagnostics", 4, GetDiagnostics()),
    ("load_gain", 10, LoadGain(1000, (-9.875, -6.25, 13.75, 2.4375, 0.0625))),
    ("load_gain_f32_extremes", 11, LoadGain(10000, (F32_MAX, -F32_TINY, -0.0, 1.0, -F32_MAX))),
    ("load_estimator_row_0", 12, LoadEstimator(0, (1.0, 0.0009765625, 0.0, 0.0), 0.0, (0.5, 0.0, 0.0))),
    ("load_estimator_row_3", 13, LoadEstimator(3, (0.0, 0.0, 0.0859375, 0.8125), -0.015625, (0.0, 0.0, 46.875))),
    ("load_limits", 14, LoadLimits(-0.05, 0.5, 0.05, 1.0, 0.2, 0.5, -1, 0.1875)),
    ("load_limits_positive_sign", 15, LoadLimits(0.0, 3.141593, 0.0, 1.5, 0.000001, 65.535, 1, 1.0)),
    ("arm", 16, Arm()),
    ("arm_swing_up", 31, Arm(ArmMode.SWING_UP)),
    ("disarm", 17, Disarm()),
    ("disarm_let_down", 32, Disarm(DisarmMode.LET_DOWN)),
    ("load_swing_up", 33, LoadSwingUp(58.875, 0.046875, 4.0, 0.171875, 61.25, 20.0, 3.0, 1.0, 1.1875, 0.1875, 164.75, 0.25,
                                      3.0, 23.5, 15.0, 3)),
    ("load_swing_up_extremes", 34, LoadSwingUp(F32_MAX, -F32_TINY, -0.0, 1.0, -F32_MAX, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                               0.0, 0.0, 0.0, 65.535, 255)),
    ("load_let_down", 35, LoadLetDown(0.625, 5.0, 1.0, 0.234375, 0.009765625, 15.0, 0.5)),
    ("sim_fault_drive_fault", 18, SimFault(SimFaultKind.DRIVE_FAULT, 0.5)),
    ("capabilities_simulated", 19, Capabilities(3, Feature(0x739))),
    ("capabilities_controller", 20, Capabilities(65535, Feature(0x07F6), 2.0, (1000, 2000, 5000, 10000))),
    ("capabilities_eight_rates", 21, Capabilities(0, Feature.NONE, 65.535, (1, 2, 4, 8, 16, 32, 64, 65535))),
    ("diagnostics_power_on", 22, Diagnostics(4, ResetCause.POWER_ON)),
    ("diagnostics_fault_handler", 23, Diagnostics(5, ResetCause.FAULT_HANDLER, 3, 1, 2, 3, 4, 5, 6, 7, 180, 9000, 12, 2016)),
    ("diagnostics_counters_max", 24, Diagnostics(6, ResetCause.MCU_WATCHDOG, 255, *([0xFFFFFFFF] * 11))),
    ("loop_report", 25, LoopReport(1234567, 42, -0.25, 0.012, -0.034, 0.0005, -0.75, 0, LoopPhase.BALANCING, LoopFlag.NONE,
                                   0, LoopStop.NONE)),
    ("loop_report_stopped", 26, LoopReport(2**64 - 1, 2**32 - 1, 0.0, -2147.483648, 2147.483647, -3.141593, 0.0, 65535,
                                           LoopPhase.IDLE, LoopFlag.NONE, 255, LoopStop.ANGLE)),
    ("loop_report_grace", 27, LoopReport(5000, 5, 0.1, 0.0, 0.0, 0.0, 0.0, 2, LoopPhase.BALANCING, LoopFlag.GRACE, 1,
                                         LoopStop.NONE)),
    ("loop_report_swinging", 36, LoopReport(7000, 900, 0.75, -0.1, 0.5, 2.5, -6.0, 0, LoopPhase.SWINGING, LoopFlag.NONE, 2,
                                            LoopStop.ANGLE)),
    ("loop_report_link_lost", 37, LoopReport(8000, 1000, -0.1, 0.0, 0.0, 3.0, 1.0, 0, LoopPhase.LETTING_DOWN,
                                             LoopFlag.GRACE | LoopFlag.LINK_LOST, 1, LoopStop.NONE)),
    ("loop_report_let_down", 38, LoopReport(9000, 1100, 0.0, 0.0, 0.0, -3.0, 0.0, 0, LoopPhase.IDLE, LoopFlag.NONE, 1,
                                            LoopStop.LET_DOWN)),
    ("nack_busy", 28, Nack(9, 0x10, NackReason.BUSY)),
    ("nack_incomplete", 29, Nack(10, 0x23, NackReason.INCOMPLETE)),
    ("telemetry_v2_flags", 30, Telemetry(1000, 0, 0.0, 0.0, 0.0, Status(0xFF), Fault(0x7F))),
]
"""Message vectors added by protocol version 2 (fields exactly on the wire's grids)."""


def _frames(*messages_and_seqs) -> str:
    return "".join(encode(m, s).hex() for m, s in messages_and_seqs)


def _bad_crc(message, seq: int) -> str:
    frame = bytearray(encode(message, seq))
    frame[-2] ^= 0x01  # the last CRC byte
    return frame.hex()


def _raw(payload: bytes) -> str:
    return framing.encode_frame(payload).hex()


NEW_DEVICE = [
    ("get_capabilities", _frames((GetCapabilities(), 3)),
     "Capabilities carries the query's seq and the device's features; a query, not a session"),
    ("get_diagnostics_counts_bad_frames", _bad_crc(Ping(), 5) + _frames((GetDiagnostics(), 6)),
     "a Ping whose CRC is damaged, then the query: Diagnostics says the device dropped one frame (rx_frame_errors)"),
    ("controller_commands_unsupported",
     _frames((LoadGain(1000, (1.0, 2.0, 3.0, 4.0, 5.0)), 20), (LoadEstimator(1, (0.0,) * 4, 0.0, (0.0,) * 3), 21),
             (LoadLimits(0.0, 0.5, 0.05, 1.0, 0.2, 0.5, 1, 0.5), 22), (Arm(), 23), (Disarm(), 24),
             (LoadSwingUp(*([1.0] * 14), 15.0, 3), 25), (LoadLetDown(*([1.0] * 5), 15.0, 0.5), 26),
             (Arm(ArmMode.SWING_UP), 27), (Disarm(DisarmMode.LET_DOWN), 28)),
     "a device without the balance loop: each controller command is known, not implemented: Nack(UNSUPPORTED)"),
    ("controller_command_bad_length", _raw(struct.pack("<BHH4f", 0x20, 30, 1000, 0, 0, 0, 0)),
     "LoadGain one f32 short: the length is checked first"),
    ("controller_command_fields_not_looked_at", _raw(struct.pack("<BHH4fI", 0x20, 31, 1000, 0, 0, 0, 0, 0x7FC00000)) +
     _raw(struct.pack("<BHB8f", 0x21, 32, 9, *([0.0] * 8))),
     "a NaN gain and a row out of range on a device without the loop: UNSUPPORTED (step 4) before the fields (step 5)"),
    ("loop_report_sent_to_device",
     _frames((LoopReport(0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, LoopPhase.IDLE, LoopFlag.NONE, 0, LoopStop.NONE), 40)),
     "a device-to-host type sent to the device: UNKNOWN_TYPE"),
    ("sim_fault_drive_fault", _frames((SimFault(SimFaultKind.DRIVE_FAULT, 0.5), 50)),
     "the simulated drive reports a fault: acked (real firmware: UNSUPPORTED)"),
    ("queries_between_commands", _frames((Ping(), 60), (GetDiagnostics(), 61), (GetCapabilities(), 62), (Ping(), 63)),
     "answers in the order of the commands"),
    ("controller_mode_fields_not_looked_at", _raw(struct.pack("<BHB", 0x23, 70, 7)) + _raw(struct.pack("<BHB", 0x24, 71, 9)),
     "Arm and Disarm with a mode out of range on a device without the loop: UNSUPPORTED (step 4) before the fields"),
]
"""Device streams added by protocol version 2: (name, stream hex, note)."""

ALL_FIELDS_OF = {"Capabilities", "Diagnostics"}


def _convert(entry: dict):
    from tests.firmware_protocol.test_vectors import build

    return build(entry)


def _json_fields(message) -> dict:
    out = {}
    for key, value in message_fields(message).items():
        if isinstance(value, tuple):
            value = list(value)
        elif isinstance(value, bool):
            pass
        elif isinstance(value, int):
            value = int(value)
        out[key] = value
    return out


def message_entry(name: str, seq: int, message) -> dict:
    payload = encode_payload(message, seq)
    return {
        "name": name,
        "seq": seq,
        "type": type(message).__name__,
        "fields": _json_fields(message),
        "type_code": payload[0],
        "payload_hex": payload.hex(),
        "frame_hex": encode(message, seq).hex(),
    }


def device_answers(stream: bytes) -> list[tuple[int, object]]:
    """What the simulated rig's Python device sends within 1 ms of the stream (vectors.json's
    device section: the device just powered up, fed everything at time 0)."""
    from rig.sim.device import SimulatedDevice
    from tests.sim.test_device_vectors import config_of_the_vectors

    device = SimulatedDevice(config_of_the_vectors())
    device.receive(stream, 0.0)
    device.advance_to(0.001)
    return MessageDecoder().feed(device.take_output(0.001))


def _answer(seq: int, message, listed: list[str] | None) -> dict:
    fields = _json_fields(message)
    name = type(message).__name__
    if listed is None:
        listed = ["protocol_version"] if name == "HelloReply" else list(fields)
    return {"seq": seq, "type": name, "fields": {k: fields[k] for k in listed}}


def _real(answer: dict, command_types: dict[int, int]) -> dict:
    """The real firmware's answer where the spec says it differs from the simulator's."""
    fields = answer["fields"]
    if answer["type"] in ("Ack", "Nack") and fields["acked_type"] in codec.SIM_TYPES:
        reason = fields.get("reason")
        if reason not in (NackReason.BAD_LENGTH, NackReason.UNKNOWN_TYPE):
            return {"seq": answer["seq"], "type": "Nack",
                    "fields": {"acked_seq": fields["acked_seq"], "acked_type": fields["acked_type"],
                               "reason": int(NackReason.UNSUPPORTED)}}
    if answer["type"] == "Capabilities":
        changed = dict(fields, features=fields["features"] & ~int(Feature.SIMULATED))
        return dict(answer, fields=changed)
    return answer


def device_case(name: str, stream_hex: str, note: str, old: dict | None) -> dict:
    answers = device_answers(bytes.fromhex(stream_hex))
    listed = [list(a["fields"]) for a in old["answers"]] if old else []
    out = []
    for i, (seq, message) in enumerate(answers):
        keep = listed[i] if i < len(listed) and old["answers"][i]["type"] == type(message).__name__ else None
        out.append(_answer(seq, message, keep))
    case = {"name": name, "stream_hex": stream_hex, "note": note, "answers": out}
    real = [_real(a, {}) for a in out]
    if real != out:
        case["answers_real_firmware"] = real
    return case


def check_corrupted(entry: dict) -> list[str]:
    decoder = MessageDecoder()
    got = decoder.feed(bytes.fromhex(entry["stream_hex"]))
    expected = [_convert(e) for e in entry["expected"]]
    problems = []
    if got != expected:
        problems.append(f"corrupted/{entry['name']}: decodes to {got}, the file says {expected}")
    counters = {k: v for k, v in dataclasses.asdict(decoder.counters).items() if v}
    if counters != entry["counters"]:
        problems.append(f"corrupted/{entry['name']}: counters {counters}, the file says {entry['counters']}")
    return problems


DEVICE_DESCRIPTION = (
    "device: byte streams fed to a device right after power-up (telemetry off, nothing latched, no session, "
    "cart at 0 inside travel limits of -0.4 and 0.4 m, max_velocity_m_s 1.5, telemetry_rates_hz [100, 200, 500, 1000], "
    "features 0x738 = cart velocity, drive enable, drive ready, e-stop input, encoder error input, clamp, plus 0x1 "
    "SIMULATED on the simulated rig; no balance loop), all at once; answers: every frame the device sends within the "
    "next millisecond, in order (for HelloReply only the fields listed are compared); answers_real_firmware: what "
    "real firmware sends instead, where it differs from the simulated rig."
)


def updated(vectors: dict) -> tuple[dict, list[str], list[str]]:
    """(the new vectors, what changed, problems that need a hand)."""
    changes, problems = [], []
    out = dict(vectors)
    if out["protocol_version"] != PROTOCOL_VERSION:
        changes.append(f"protocol_version {out['protocol_version']} -> {PROTOCOL_VERSION}")
        out["protocol_version"] = PROTOCOL_VERSION
    messages = []
    for entry in vectors["messages"]:
        seq, message = _convert(entry)
        new = message_entry(entry["name"], seq, message)
        new["fields"] = entry["fields"]  # as written (null for None, the inputs)
        if any(new[k] != entry.get(k) for k in ("type_code", "payload_hex", "frame_hex")):
            changes.append(f"messages/{entry['name']}: bytes recomputed")
        messages.append({**entry, **{k: new[k] for k in ("type_code", "payload_hex", "frame_hex")}})
    names = {e["name"] for e in messages}
    for name, seq, message in NEW_MESSAGES:
        if name not in names:
            messages.append(message_entry(name, seq, message))
            changes.append(f"messages/{name}: added")
    out["messages"] = messages
    for entry in vectors["corrupted"]:
        problems += check_corrupted(entry)
    cases = []
    old_by_name = {c["name"]: c for c in vectors["device"]}
    for c in vectors["device"]:
        new = device_case(c["name"], c["stream_hex"], c["note"], c)
        if new != c:
            changes.append(f"device/{c['name']}: answers recomputed")
        cases.append(new)
    for name, stream_hex, note in NEW_DEVICE:
        if name not in old_by_name:
            cases.append(device_case(name, stream_hex, note, None))
            changes.append(f"device/{name}: added")
    out["device"] = cases
    if out.get("device_description") != DEVICE_DESCRIPTION:
        out["device_description"] = DEVICE_DESCRIPTION
        changes.append("device_description")
    return out, changes, problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the file would change")
    args = parser.parse_args(argv)
    vectors = json.loads(PATH.read_text())
    new, changes, problems = updated(vectors)
    for line in problems:
        print(f"problem: {line}", file=sys.stderr)
    if problems:
        return 2
    for line in changes:
        print(line)
    if args.check:
        return 1 if changes else 0
    PATH.write_text(json.dumps(new, indent=1) + "\n")
    print(f"{PATH}: {len(new['messages'])} messages, {len(new['corrupted'])} corrupted streams, "
          f"{len(new['device'])} device streams")
    return 0


if __name__ == "__main__":
    sys.exit(main())
