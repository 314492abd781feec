"""Fuzz the frame decoder with mutated frames: no corrupted frame may be accepted; run by hand.

    python benchmarks/fuzz_codec.py [--count 1000000] [--seed 1]

Each case takes a valid wire frame of a random valid message (or two, for a splice) and
mutates it: bit flips (1-4 bits anywhere, the delimiter included), byte changes (1-3
bytes set to a different value), COBS code-byte changes (a code byte set to another
value, which moves the implied zeros), truncations, insertions (1-3 random bytes,
0x00 included), deletions (1-3 bytes) and splices (the head of one frame glued to the
tail of another). Unchanged results are drawn again. Each mutated frame is followed,
as on a real line, directly by a clean frame and then by a 0x00 that ends whatever is
left, and fed to one long-lived `FrameDecoder` (the layer that accepts or rejects
frames). The clean follower is lost when the mutation destroyed the delimiter between
them ("next lost"); that is expected and reported, not an error.

What counts. The decoder may return a payload only if (a) it is one of the payloads that
were encoded for this case (the original, or one of the two sources of a splice) and
(b) that payload's complete wire frame, COBS bytes and delimiter, occurs unaltered and
contiguous in the bytes the decoder was given: the frame survived the mutation intact
(e.g. bytes inserted after its delimiter, or a splice that kept all of one frame).
Anything else is a false acceptance: (a) failing means a corrupted frame passed the CRC
as a different message, (b) failing means the decoder accepted bytes that are not the
encoding of what it returned. Because COBS decoding is one-to-one for frames of this
size, a corrupted frame can never decode to the original payload; it either fails or
is a CRC collision, expected about once in 2**32 damaged frames. After each case the
decoder must hold no partial frame (it is in step again), and nothing may raise.

Prints the number of cases per mutation kind, how many were rejected, how many left a
frame intact (and it came out), the false acceptances, the decoder counters and the
throughput; exits with status 1 if any false acceptance or exception occurred.
Stdlib and the package only.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_protocol.codec import encode, encode_payload
from firmware_protocol.framing import FrameDecoder, encode_frame
from firmware_protocol.messages import (
    Ack,
    Clamp,
    ClearFaults,
    EStop,
    Fault,
    Hello,
    HelloReply,
    Nack,
    NackReason,
    Ping,
    SetVelocity,
    SimFault,
    SimFaultKind,
    SimHold,
    SimRelease,
    StartTelemetry,
    Status,
    StopTelemetry,
    Telemetry,
    ZeroEncoder,
)

KINDS = ("flip", "change", "code", "truncate", "insert", "delete", "splice")


def random_message(rng: random.Random):
    """A random valid message, values on the wire grid."""
    i32 = lambda: rng.randint(-(2**31), 2**31 - 1) / 1e6  # noqa: E731
    choice = rng.randrange(16)
    if choice == 0:
        return Hello(rng.randrange(65536))
    if choice == 1:
        return Ping()
    if choice == 2:
        return SetVelocity(rng.choice([i32(), rng.randint(-2_000_000, 2_000_000) / 1e6]))
    if choice == 3:
        return Clamp(rng.random() < 0.5)
    if choice == 4:
        return StartTelemetry(rng.randrange(65536))
    if choice == 5:
        return rng.choice([StopTelemetry(), ZeroEncoder(), ClearFaults(), EStop(), SimRelease()])
    if choice == 6:
        return SimHold(i32())
    if choice == 7:
        return SimFault(rng.choice(list(SimFaultKind)), i32())
    if choice == 8:
        fid = "".join(chr(rng.randint(1, 127)) for _ in range(rng.randint(0, 16)))
        rates = tuple(rng.randrange(65536) for _ in range(rng.randint(0, 8)))
        return HelloReply(rng.randrange(65536), fid, rng.randrange(2**32), i32(), i32(), i32(),
                          rates, rng.randrange(65536) / 1000)
    if choice == 9:
        return Ack(rng.randrange(65536), rng.randrange(256))
    if choice == 10:
        return Nack(rng.randrange(65536), rng.randrange(256), rng.choice(list(NackReason)))
    # telemetry is what the wire mostly carries: give it the remaining share
    return Telemetry(
        rng.choice([rng.randrange(2**64), rng.randrange(10**10)]),
        rng.randint(-(2**31), 2**31 - 1),
        rng.randint(-500_000, 500_000) / 1e6,
        rng.choice([None, rng.randint(-(2**31), 2**31 - 2) / 1e6]),
        rng.randint(-2_000_000, 2_000_000) / 1e6,
        Status(rng.randrange(32)),
        Fault(rng.randrange(16)),
    )


def code_positions(frame: bytes) -> list[int]:
    """Offsets of the COBS code bytes of a valid frame (without its delimiter)."""
    positions, i = [], 0
    while i < len(frame) - 1:
        positions.append(i)
        i += frame[i]
    return positions


def mutate(rng: random.Random, kind: str, frame: bytes, other: bytes) -> bytes:
    b = bytearray(frame)
    n = len(b)
    if kind == "flip":
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(n)] ^= 1 << rng.randrange(8)
    elif kind == "change":
        for _ in range(rng.randint(1, 3)):
            b[rng.randrange(n)] ^= rng.randint(1, 255)
    elif kind == "code":
        pos = rng.choice(code_positions(frame))
        b[pos] = rng.choice([v for v in range(1, n) if v != b[pos]] or [0xFF])
    elif kind == "truncate":
        del b[rng.randrange(n):]
    elif kind == "insert":
        for _ in range(rng.randint(1, 3)):
            b.insert(rng.randrange(len(b) + 1), rng.choice([0, rng.randrange(256)]))
    elif kind == "delete":
        for _ in range(rng.randint(1, 3)):
            if b:
                del b[rng.randrange(len(b))]
    else:  # splice
        return bytes(b[: rng.randrange(n + 1)]) + other[rng.randrange(len(other) + 1):]
    return bytes(b)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=1_000_000, help="mutated frames")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--pool", type=int, default=5000, help="distinct valid frames to mutate")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    pool = []
    for _ in range(args.pool):
        message = random_message(rng)
        seq = rng.randrange(65536)
        pool.append((encode_payload(message, seq), encode(message, seq)))
    follower_payload = encode_payload(Ping(), 1234)
    follower = encode_frame(follower_payload)

    decoder = FrameDecoder()  # payloads out, so acceptances can be checked byte for byte
    feed_frames = decoder.feed
    cases: Counter[str] = Counter()
    rejected: Counter[str] = Counter()
    intact: Counter[str] = Counter()
    false_accept: Counter[str] = Counter()
    follower_lost: Counter[str] = Counter()
    exceptions = 0
    examples: list[str] = []
    mutated_bytes = 0
    start = time.perf_counter()
    for i in range(args.count):
        kind = KINDS[i % len(KINDS)]
        payload, frame = pool[rng.randrange(len(pool))]
        other_payload, other = pool[rng.randrange(len(pool))]
        mutated = frame
        while mutated == frame or (kind == "splice" and mutated == other):
            mutated = mutate(rng, kind, frame, other)
        # as on a line: the next frame follows directly; a 0x00 then ends whatever is left
        stream = mutated + follower
        mutated_bytes += len(mutated)
        cases[kind] += 1
        try:
            out = feed_frames(stream) + feed_frames(b"\x00")
        except Exception as err:  # the decoder must never raise: record and go on
            exceptions += 1
            examples.append(f"{kind}: {mutated.hex()} raised {err!r}")
            decoder.reset()
            continue
        if decoder.pending:
            exceptions += 1
            examples.append(f"{kind}: {mutated.hex()} left the decoder out of step")
            decoder.reset()
        if out and out[-1] == follower_payload:
            out.pop()
        else:
            follower_lost[kind] += 1
        if not out:
            rejected[kind] += 1
            continue
        sent = (payload, other_payload) if kind == "splice" else (payload,)
        for got in out:
            if got in sent and encode_frame(got) in stream:
                intact[kind] += 1
            else:
                false_accept[kind] += 1
                if len(examples) < 10:
                    examples.append(f"{kind}: {frame.hex()} -> {mutated.hex()} accepted {got.hex()}")
    elapsed = time.perf_counter() - start

    print(f"{args.count} mutated frames, seed {args.seed}, pool of {args.pool} valid frames")
    print(f"{'kind':10s} {'cases':>9s} {'rejected':>9s} {'intact':>8s} {'false':>6s} {'next lost':>10s}")
    for kind in KINDS:
        print(f"{kind:10s} {cases[kind]:9d} {rejected[kind]:9d} {intact[kind]:8d} {false_accept[kind]:6d}"
              f" {follower_lost[kind]:10d}")
    total_false = sum(false_accept.values())
    print(f"false acceptances: {total_false}, exceptions: {exceptions}")
    print("decoder counters:", {k: v for k, v in decoder.counters.as_dict().items() if v})
    print(f"{elapsed:.1f} s, {args.count / elapsed:,.0f} frames/s, "
          f"{mutated_bytes / elapsed / 1e6:.2f} MB/s of mutated bytes (mutation + decode + check)")
    for line in examples:
        print("  ", line)
    return 1 if total_false or exceptions else 0


if __name__ == "__main__":
    sys.exit(main())
