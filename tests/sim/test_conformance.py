"""The two device logics behave the same, frame by frame: the Python device and the C core.

The simulated rig can run its device logic in Python (rig/sim/firmware.py) or as the C
firmware core itself (firmware/src, simulator build, through ctypes). Both sit on the one
simulated board (plant, sensors, operator, link, injected faults: rig/sim/board.py), so
what differs is only the state machine; this suite holds the two to the same behaviour.
Each case feeds the same bytes at the same times into both (tests/sim/lockstep.py) and
compares, after every step, the observable state (faults, status, commanded velocity,
telemetry rate, encoder offset, transmit seq, clamp, every receiver counter) and the
board's state (plant state bit for bit, hold, drive outputs), and the bytes each sends,
byte for byte. The streams: vectors.json's device streams, every scenario of the driver
suite (tests/driver/test_driver_suite.py, run on the pair), `rig record`, `rig balance
--lift` with faults, and randomized command streams on a virtual clock (valid commands
with values at and past their limits, simulator commands and faults, garbage and
corrupted frames, gaps long enough for the watchdog), a few seeds here and many with
``-m slow``.

Where real firmware must differ from both: the simulator build answers SimHold, SimRelease
and SimFault (real firmware: Nack(UNSUPPORTED), vectors.json's answers_real_firmware,
checked in tests/firmware/test_c_vectors.py), sets Status.SIMULATED and reports HELD, and
hands Clamp(false) to the simulator (it ends a SimHold). Nothing else of the state
machine depends on the build.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import random
from pathlib import Path

import pytest

import rig.sim.device
from firmware_protocol import codec, framing
from firmware_protocol.messages import (
    Arm,
    ArmMode,
    Clamp,
    ClearFaults,
    Disarm,
    DisarmMode,
    EStop,
    GetCapabilities,
    GetDiagnostics,
    Hello,
    LoadEstimator,
    LoadGain,
    LoadLetDown,
    LoadLimits,
    LoadSwingUp,
    Ping,
    SetVelocity,
    SimFault,
    SimFaultKind,
    SimHold,
    SimRelease,
    StartTelemetry,
    StopTelemetry,
    ZeroEncoder,
)
from rig.cli import main
from rig.configuration import SimConfig
from rig.connect import open_rig
from tests.conftest import require_c_device
from tests.driver import test_driver_suite
from tests.sim.lockstep import Divergence, LockstepDevice

VECTORS = json.loads((Path(codec.__file__).parent / "vectors.json").read_text())


@pytest.fixture(autouse=True)
def c_device():
    require_c_device()


@pytest.fixture
def lockstep(monkeypatch):
    """Every simulated rig opened in this test is a Python/C pair in lockstep."""
    pairs = []

    def make(config=None, firmware=None):
        pair = LockstepDevice(config or SimConfig())
        pairs.append(pair)
        return pair

    monkeypatch.setattr(rig.sim.device, "make_device", make)
    return pairs


# -- vectors.json ----------------------------------------------------------------------


@pytest.mark.parametrize("case", VECTORS["device"], ids=[c["name"] for c in VECTORS["device"]])
def test_vector_streams_give_the_same_frames(case):
    pair = LockstepDevice(dataclasses.replace(SimConfig(), angle_noise_rad=0.0))
    pair.receive(bytes.fromhex(case["stream_hex"]), 0.0)
    for t in (0.00025, 0.0005, 0.001, 0.0105):
        pair.advance_to(t)
        pair.take_output(t)
    assert pair.frames >= len(case["answers"])


def test_a_divergence_is_seen():
    """The comparison itself can fail: a frame, a counter or the plant state that differs."""
    pair = LockstepDevice(SimConfig())
    pair.devices[1].firmware.observe = lambda real=pair.devices[1].firmware.observe: dataclasses.replace(real(), tx_seq=9)
    with pytest.raises(Divergence, match="tx_seq"):
        pair.advance_to(0.001)
    pair = LockstepDevice(SimConfig())
    pair.receive(codec.encode(Ping(), 0), 0.0)
    pair.devices[1].receive(codec.encode(Ping(), 1), 0.0)
    with pytest.raises(Divergence, match="counters|bytes differ"):
        pair.advance_to(0.001)
        pair.take_output(0.001)


# -- the driver suite's scenarios, on the pair ------------------------------------------

SCENARIOS = {name: f for name, f in vars(test_driver_suite).items() if name.startswith("test_") and callable(f)}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_driver_suite_scenario_gives_the_same_frames(name, lockstep):
    scenario = SCENARIOS[name]
    config = SimConfig()
    opened = open_rig(sim=True, sim_config=config)
    opened.kind, opened.firmware, opened.server = "inprocess", "lockstep", None
    arguments = {"any_rig": opened, "sim_config": config}
    try:
        scenario(**{p: arguments[p] for p in inspect.signature(scenario).parameters})
    finally:
        opened.close()
    (pair,) = lockstep
    now = opened.clock.now()
    for i in range(1, 801):  # and on after the host has gone (the watchdog's trip)
        pair.advance_to(now + i * 0.00025)
        pair.take_output(now + i * 0.00025)
    assert pair.steps > 800 and pair.frames > 0


# -- commands on the pair ------------------------------------------------------------------


def test_record_gives_the_same_frames(lockstep, tmp_path, capsys):
    assert main(["record", "--sim", "--duration", "1", "--out", str(tmp_path / "free.mcap"), "--json"]) == 0
    (pair,) = lockstep
    assert pair.frames > 1000 and pair.status_seen & 0x8  # HELD: the recorder held and released the bar


def test_balance_with_faults_gives_the_same_frames(lockstep, tmp_path, capsys):
    code = main(["balance", "--sim", "--lift", "--duration", "2", "--fault", "push@0.3", "--fault", "estop_button@0.6",
                 "--out", str(tmp_path / "b.mcap"), "--json"])
    out = capsys.readouterr().out
    assert code == 1 and json.loads(out)["reason"] == "device_fault", out  # the e-stop button stops the run
    (pair,) = lockstep
    assert pair.frames > 600 and pair.faults_seen == 0x4


# -- randomized command streams ------------------------------------------------------------


def sim_fault(kind: SimFaultKind, value: float) -> SimFault:
    """A SimFault; a link down for good would end the stream, so that one lasts 50 ms (and a
    drive fault for good 0.2 s, so that the cart still reaches its limits in most streams)."""
    if value == 0 and kind in (SimFaultKind.LINK_DOWN, SimFaultKind.DRIVE_FAULT):
        value = 0.05 if kind == SimFaultKind.LINK_DOWN else 0.2
    return SimFault(kind, value)


GAINS_1KHZ = (-5.2, -7.6, -31.0, -5.0, -0.3)
"""About the nominal design's discrete LQR at 1 kHz (its sign pattern and size)."""


def loop_message(rng: random.Random):
    """A controller command: mostly one a host would send (so that the loop runs, balances,
    swings, lets down and stops for every reason), sometimes values at and past the limits."""
    period = 1 / rng.choice([500, 1000, 2000, 4000])
    gamma = rng.choice([0.2, 0.05, 1.0])
    f32 = lambda: rng.choice([0.0, -0.0, 1e-30, 1e30, 3e38, -3e38, rng.uniform(-50, 50), rng.uniform(-1, 1)])  # noqa: E731
    rows = [
        (1.0, period, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, period), (0.0, 0.0, 0.0, 1.0),
    ]
    corrections = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, gamma / period)]
    row = rng.randrange(4)
    sane = rng.random() < 0.8
    choices = [
        lambda: LoadGain(rng.choice([1000, 1000, 500, 2000, 4000, 333, 0]),
                         tuple(g * rng.uniform(0.5, 1.5) for g in GAINS_1KHZ) if sane else tuple(f32() for _ in range(5))),
        lambda: LoadEstimator(row, rows[row], 0.0, corrections[row]) if sane else
        LoadEstimator(row, tuple(f32() for _ in range(4)), f32(), tuple(f32() for _ in range(3))),
        lambda: LoadLimits(rng.choice([0.0, 0.01, 0.3]), rng.choice([0.5, 3.141593, 0.05, 0.0, -0.1, 4.0]),
                           rng.choice([0.0, 0.005, 0.02, 0.06, -0.01]), rng.choice([1.0, 1.5, 1.6, 0.0, 0.2]),
                           rng.choice([0.1, 0.002, 7.0, 0.0]), rng.choice([0.0, 0.05, 0.5, 1.0, 1.001]),
                           rng.choice([1, -1]), rng.choice([gamma, 1.0, 1.5, -0.2, 0.0])),
        lambda: LoadSwingUp(58.86, 0.05, 4.0, 20 / 117.72, 1.04 * 117.72, 20.0, 3.0, rng.choice([1.0, 1.6]), 1.18, 0.2,
                            1.4 * 117.72, 0.25, 3.0, 23.5, rng.choice([15.0, 0.05, 0.0]), rng.choice([3, 1, 0]))
        if sane else LoadSwingUp(*(f32() for _ in range(14)), 1.0, 2),
        lambda: LoadLetDown(0.6, 5.0, 1.0, rng.choice([0.24, 5.0, 50.0]), 0.01, rng.choice([15.0, 0.1]),
                            rng.choice([0.5, 0.0, 0.05])) if sane else LoadLetDown(*(f32() for _ in range(5)), 1.0, 0.5),
        lambda: Arm(rng.choice(list(ArmMode))),
        lambda: Disarm(rng.choice(list(DisarmMode))),
    ]
    if rng.random() < 0.25:  # a whole session, as a host starts one: clear, load everything, arm
        gain = LoadGain(rng.choice([1000, 2000]), tuple(g * rng.uniform(0.8, 1.2) for g in GAINS_1KHZ))
        limits = LoadLimits(0.0, rng.choice([0.5, 3.141593]), rng.choice([0.0, 0.01]), 1.0, rng.choice([0.1, 0.005]),
                            rng.choice([0.0, 0.05, 0.5]), rng.choice([1, -1]), gamma)
        swing = LoadSwingUp(58.86, 0.05, 4.0, 20 / 117.72, 1.04 * 117.72, 20.0, 3.0, 1.0, 1.18, 0.2, 1.4 * 117.72,
                            rng.choice([0.25, 3.0]), rng.choice([3.0, 30.0]), rng.choice([23.5, 200.0]),
                            rng.choice([15.0, 0.05]), rng.choice([3, 1]))
        down = LoadLetDown(0.6, 5.0, 1.0, rng.choice([0.24, 50.0]), rng.choice([0.01, 2.0]), rng.choice([15.0, 0.1]),
                           rng.choice([0.5, 0.02]))
        estimator = [LoadEstimator(i, rows[i], 0.0, corrections[i]) for i in range(4)]
        session = [ClearFaults(), Clamp(False), gain, *estimator, limits, swing, down, Ping(),
                   Arm(rng.choice(list(ArmMode))), SetVelocity(0.1)]
        return session + ([Disarm(DisarmMode.LET_DOWN)] if rng.random() < 0.3 else [])
    return rng.choices(choices, [2, 3, 2, 1, 1, 3, 1])[0]()


def random_stream(rng: random.Random, steps: int):
    """(time, bytes) pairs: commands valid and not, simulator faults, garbage and gaps."""
    t = 0.0
    seq = 0
    stream = []
    messages = [
        lambda: Hello(1),
        lambda: Ping(),
        lambda: SetVelocity(rng.choice([0.0, 0.2, -0.3, 1.5, -1.5, 1.500001, 2.0, rng.uniform(-1.6, 1.6)])),
        lambda: Clamp(rng.random() < 0.5),
        lambda: StartTelemetry(rng.choice([100, 200, 500, 1000, 1000, 333, 0])),
        lambda: StopTelemetry(),
        lambda: ZeroEncoder(),
        lambda: ClearFaults(),
        lambda: EStop(),
        lambda: SimHold(rng.uniform(-3.5, 3.5)),
        lambda: SimRelease(),
        lambda: sim_fault(rng.choice(list(SimFaultKind)), rng.choice([0.0, 0.01, 0.05, 0.3, -0.1, rng.uniform(-1, 1)])),
        lambda: rng.choice([GetCapabilities(), GetDiagnostics()]),
        lambda: loop_message(rng),
    ]
    weights = [1, 3, 12, 2, 2, 1, 1, 3, 1, 1, 1, 2, 1, 6]
    for _ in range(steps):
        roll = rng.random()
        if roll < 0.85:
            message = rng.choices(messages, weights)[0]()
            if isinstance(message, list):  # a burst of commands at once
                frame = b""
                for m in message:
                    frame += codec.encode(m, seq)
                    seq = (seq + 1) & 0xFFFF
                stream.append((t, frame))
                t += rng.choice([0.002, 0.01, 0.05])
                continue
            frame = codec.encode(message, seq)
            seq = (seq + 1) & 0xFFFF if rng.random() > 0.02 else rng.randrange(0x10000)
            if rng.random() < 0.05:  # a corrupted frame: a flipped bit, a lost byte
                data = bytearray(frame)
                if rng.random() < 0.5:
                    data[rng.randrange(len(data) - 1)] ^= 1 << rng.randrange(8)
                else:
                    del data[rng.randrange(len(data) - 1)]
                frame = bytes(data)
        elif roll < 0.93:  # a CRC-valid payload that is not a valid command
            code = rng.choice([0x10, 0x11, 0x12, 0x72, 0x70, 0x81, 0x83, 0x05, 0x7F, 0x20, 0x21, 0x22, 0x23, 0x24, 0x25,
                               0x26, 0x03, 0x87])
            frame = framing.encode_frame(bytes([code, seq & 0xFF, seq >> 8]) + rng.randbytes(rng.randrange(0, 9)))
            seq = (seq + 1) & 0xFFFF
        else:
            frame = rng.randbytes(rng.randrange(1, 40))
        stream.append((t, frame))
        t += rng.choices([0.0, 0.00025, 0.001, 0.002, 0.005, rng.uniform(0, 0.01), 0.12], [2, 2, 4, 2, 1, 2, 0.4])[0]
    return stream


OUTPUTS = ("set_drive_velocity", "set_quick_stop", "set_clamp", "set_drive_enable")


def fail_outputs(pair: LockstepDevice, output: str, windows: list[tuple[float, float]]) -> None:
    """Make one of the board's outputs report failure (and not act) inside the time windows,
    on both boards alike: the hardware said the write did not happen (PROTOCOL.md 5.8)."""
    for board in pair.devices:
        real = getattr(board, output)

        def failing(value, real=real, board=board):
            if any(a <= board.time_s < b for a, b in windows):
                return False
            return real(value)

        setattr(board, output, failing)


def stall_polls(pair: LockstepDevice, windows: list[tuple[float, float]]) -> None:
    """A main loop that stalls: no poll inside the time windows, on both boards alike. The
    first poll after one reads a single sample and skips the grid points it missed
    (PROTOCOL.md 5.7: never caught up)."""
    for board in pair.devices:
        real = board.firmware.poll

        def stalled(real=real, board=board):
            if not any(a <= board.time_s < b for a, b in windows):
                real()

        board.firmware.poll = stalled


def run_random(seed: int, steps: int) -> LockstepDevice:
    rng = random.Random(seed)
    config = dataclasses.replace(
        SimConfig(), seed=seed, travel_min_m=-0.05, travel_max_m=0.05, latency_s=rng.choice([0.0, 0.0003]),
        cart_position_noise_m=rng.choice([0.0, 2e-6]), start_angle_rad=rng.uniform(-3, 3),
        loop_rates_hz=() if seed % 4 == 3 else (500, 1000, 2000, 4000),  # a device without the loop now and then
    )
    pair = LockstepDevice(config)
    if seed % 5 != 4:  # a drive, quick stop, clamp or enable that fails now and then
        starts = sorted(rng.uniform(0, 1.0) for _ in range(6))
        fail_outputs(pair, OUTPUTS[seed % 4], [(a, a + rng.choice([0.0003, 0.05, 0.2])) for a in starts])
    if seed % 3 != 2:  # main-loop stalls of 1.5-6 ms
        starts = sorted(rng.uniform(0, 1.0) for _ in range(8))
        stall_polls(pair, [(a, a + rng.uniform(0.0015, 0.006)) for a in starts])
    now = 0.0
    for t, frame in random_stream(rng, steps):
        while now < t:  # the in-process link's quantum
            now = min(t, now + 0.00025)
            pair.advance_to(now)
            pair.take_output(now)
        pair.receive(frame, t)
    end = now + 0.2
    while now < end:
        now += 0.00025
        pair.advance_to(now)
        pair.take_output(now)
    return pair


def test_random_command_streams_give_the_same_frames():
    reasons, faults, status, failures, stops, phases = set(), 0, 0, 0, set(), set()
    for seed in range(8):
        pair = run_random(seed, 500)
        assert pair.frames > 200, seed
        reasons |= set(pair.nack_reasons)
        faults |= pair.faults_seen
        status |= pair.status_seen
        stops |= pair.stops_seen
        phases |= pair.phases_seen
        failures += pair.devices[0].firmware.observe().output_failures
    # the streams reached every refusal, every fault and every status bit the simulated rig has
    # (UNSUPPORTED: the controller commands on a device without the loop)
    assert reasons == {1, 2, 3, 4, 5, 6, 7, 8}
    assert faults == 0x5F and status == 0xDF  # no DEVICE_RESET, STAND_IN here
    assert failures > 0  # the failing outputs were written and counted alike
    assert phases == {0, 1, 2, 3} and {1, 2, 3, 5} <= stops, (phases, stops)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(100, 300))
def test_long_random_command_streams_give_the_same_frames(seed):
    pair = run_random(seed, 4000)
    assert pair.frames > 2000
