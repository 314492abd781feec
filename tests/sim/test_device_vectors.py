"""The simulated rig answers vectors.json's device streams as PROTOCOL.md section 5 says.

The same streams and answers check the C firmware (tests/firmware), so both devices are
held to one table; this file is the simulated rig's half.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from firmware_protocol import codec
from firmware_protocol.codec import MessageDecoder, message_fields
from rig.configuration import SimConfig
from rig.sim.device import SimulatedDevice

VECTORS = json.loads((Path(codec.__file__).parent / "vectors.json").read_text())


def config_of_the_vectors() -> SimConfig:
    config = dataclasses.replace(SimConfig(), angle_noise_rad=0.0, loop_rates_hz=())  # the streams' device has no loop
    assert (config.travel_min_m, config.travel_max_m, config.max_velocity_m_s) == (-0.4, 0.4, 1.5)
    assert config.telemetry_rates_hz == (100, 200, 500, 1000)
    return config


def answers_to(stream: bytes) -> list[dict]:
    device = SimulatedDevice(config_of_the_vectors())
    device.receive(stream, 0.0)
    device.advance_to(0.001)
    return [
        {"seq": seq, "type": type(message).__name__,
         "fields": {k: list(v) if isinstance(v, tuple) else v for k, v in message_fields(message).items()}}
        for seq, message in MessageDecoder().feed(device.take_output(0.001))
    ]


def compared(got: dict, expected: dict) -> dict:
    return {**got, "fields": {k: got["fields"][k] for k in expected["fields"]}}


@pytest.mark.parametrize("case", VECTORS["device"], ids=[c["name"] for c in VECTORS["device"]])
def test_device_answers_the_vector_streams(case):
    got = answers_to(bytes.fromhex(case["stream_hex"]))
    expected = case["answers"]
    assert len(got) == len(expected), got
    assert [compared(g, e) for g, e in zip(got, expected)] == expected


def test_every_nack_reason_but_cause_present_appears_in_the_device_vectors():
    reasons = {a["fields"]["reason"] for c in VECTORS["device"] for key in ("answers", "answers_real_firmware")
               for a in c.get(key, []) if a["type"] == "Nack"}
    # CAUSE_PRESENT needs a held e-stop button (tests/sim/test_device.py); BUSY and INCOMPLETE a device with the
    # balance loop, which neither simulated device has
    assert reasons == {1, 2, 3, 4, 5}
