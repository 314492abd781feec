"""Cost of encoding and decoding one telemetry frame (the 1 kHz hot path), run by hand.

    python benchmarks/bench_codec.py [--frames N] [--repeats R]

Prints microseconds per frame (best of R repeats of N frames, which is the figure least
disturbed by other load on the machine, and the median) for: encode (message to wire
bytes), decode (wire bytes through MessageDecoder.feed to a message), and their parts.
Stdlib and the package only.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_protocol.codec import MessageDecoder, decode_payload, encode, encode_payload
from firmware_protocol.framing import FrameDecoder, encode_frame
from firmware_protocol.messages import Fault, SetVelocity, Status, Telemetry

TELEMETRY = Telemetry(
    device_time_us=12_345_678,
    encoder_counts=2048,
    cart_position_m=0.012345,
    cart_velocity_m_s=-0.25,
    commanded_velocity_m_s=0.3,
    status=Status.TELEMETRY_ON | Status.DRIVE_ENABLED,
    faults=Fault.NONE,
)


def measure(fn, frames: int, repeats: int) -> tuple[float, float]:
    """(best, median) microseconds per call."""
    runs = [t / frames * 1e6 for t in timeit.repeat(fn, number=frames, repeat=repeats)]
    return min(runs), statistics.median(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    payload = encode_payload(TELEMETRY, 7)
    frame = encode(TELEMETRY, 7)
    stream = frame * 100
    velocity = SetVelocity(0.123456)
    message_decoder = MessageDecoder()
    frame_decoder = FrameDecoder()
    cases = [
        ("telemetry encode (message -> wire bytes)", lambda: encode(TELEMETRY, 7), 1),
        ("  of which encode_payload (struct)", lambda: encode_payload(TELEMETRY, 7), 1),
        ("  of which encode_frame (CRC + COBS)", lambda: encode_frame(payload), 1),
        ("telemetry decode (MessageDecoder.feed, one frame)", lambda: message_decoder.feed(frame), 1),
        ("  of which FrameDecoder.feed", lambda: frame_decoder.feed(frame), 1),
        ("  of which decode_payload", lambda: decode_payload(payload), 1),
        ("telemetry decode, 100 frames per feed", lambda: message_decoder.feed(stream), 100),
        ("SetVelocity encode", lambda: encode(velocity, 7), 1),
    ]
    print(f"{len(frame)} bytes per telemetry frame on the wire, Python {sys.version.split()[0]}")
    print(f"{'case':52s} {'best us':>8s} {'median us':>10s}")
    for name, fn, per_call in cases:
        calls = max(1, args.frames // per_call)
        best, median = measure(fn, calls, args.repeats)
        print(f"{name:52s} {best / per_call:8.2f} {median / per_call:10.2f}")


if __name__ == "__main__":
    main()
