"""Benchmark: the cost of logging telemetry to MCAP, per sample and as % of a core at 1 kHz.

Two parts:

1. ``encodings``: the same 8-field telemetry message written through `mcap.writer.Writer`
   (zstd, flushed every 500 messages, as the recorder does at 1 kHz) in three schema
   encodings Foxglove plots: ros2msg + CDR (packed with a precompiled ``struct``, the
   `rig.logio` way), jsonschema + JSON (``json.dumps`` of a dict), and protobuf (a message
   class built from a descriptor at run time; skipped when ``google.protobuf`` is not
   importable). Prints write messages per second (best of ``--repeat`` runs), bytes per
   message on disk, and read-back speed (all messages decoded into arrays: one
   ``np.frombuffer`` for CDR, ``json.loads`` / ``ParseFromString`` per message otherwise).
2. ``mcaplog``: the project's own path, `telemetry_values(sample)` + `McapLog.write` on
   real `Sample` objects with a flush every 0.5 s of log time: CPU time per sample, the
   share of one core at 1 kHz (target < 5 %), the slowest single write (a flush with
   zstd compression) and the file size per sample.

3. ``recorder`` (with ``--recorder S``): the whole ``rig record --port`` process against
   the simulated rig on a pty in real time at 1 kHz (driver reader thread, decoding,
   release and decay analysis and logging): the CPU it uses per second of recording,
   from two runs (2 s and 2 + S s after the release) so start-up cancels out.

Run: ``python benchmarks/bench_logging.py [--samples N] [--recorder S] [--json]``. CPU
time is measured with ``time.process_time`` over the whole loop (single thread), so it
is the cost the recorder or balance loop pays, not wall time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import struct
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mcap.writer import CompressionType, Writer

from firmware_protocol.messages import Fault, Status
from rig.interface import Sample
from rig.logio import TELEMETRY_FIELDS, McapLog, telemetry_values
from rig.logio.schema import Layout

RATE_HZ = 1000
FLUSH_EVERY = 500


def make_samples(n: int) -> list[Sample]:
    status = Status.CLAMPED | Status.TELEMETRY_ON | Status.DRIVE_ENABLED
    return [
        Sample(
            device_time_us=1_000_000 + i * 1000,
            angle_rad=math.sin(i * 5.4e-3) * math.exp(-i * 3e-5),
            cart_position_m=0.0,
            cart_velocity_m_s=0.0,
            commanded_velocity_m_s=0.0,
            status=status,
            faults=Fault.NONE,
            received_s=i * 1e-3,
            sequence=i & 0xFFFF,
        )
        for i in range(n)
    ]


def _json_schema() -> bytes:
    types = {"uint64": "integer", "uint32": "integer", "float64": "number"}
    return json.dumps(
        {"type": "object", "properties": {f.name: {"type": types[f.type]} for f in TELEMETRY_FIELDS}}
    ).encode()


def _protobuf():
    try:
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    except ImportError:
        return None
    kinds = {
        "uint64": descriptor_pb2.FieldDescriptorProto.TYPE_UINT64,
        "uint32": descriptor_pb2.FieldDescriptorProto.TYPE_UINT32,
        "float64": descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
    }
    file_proto = descriptor_pb2.FileDescriptorProto(name="rig_telemetry.proto", package="rig", syntax="proto3")
    message = file_proto.message_type.add(name="Telemetry")
    for number, f in enumerate(TELEMETRY_FIELDS, start=1):
        message.field.add(name=f.name, number=number, type=kinds[f.type], label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    descriptor = pool.Add(file_proto)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("rig.Telemetry"))
    schema = descriptor_pb2.FileDescriptorSet(file=[file_proto]).SerializeToString()
    del descriptor
    return cls, schema


def bench_encodings(samples: list[Sample], directory: Path) -> list[dict]:
    names = [f.name for f in TELEMETRY_FIELDS]
    layout = Layout("rig_msgs/msg/Telemetry", TELEMETRY_FIELDS)
    encoders = {
        "ros2msg+cdr": ("ros2msg", "cdr", layout.schema_text.encode(), lambda s: layout.pack(telemetry_values(s))),
        "jsonschema+json": (
            "jsonschema",
            "json",
            _json_schema(),
            lambda s: json.dumps(dict(zip(names, telemetry_values(s)))).encode(),
        ),
    }
    proto = _protobuf()
    if proto is not None:
        cls, schema = proto

        def encode_proto(s, cls=cls):
            return cls(**dict(zip(names, telemetry_values(s)))).SerializeToString()

        encoders["protobuf"] = ("protobuf", "protobuf", schema, encode_proto)
    results = []
    for label, (schema_encoding, message_encoding, schema, encode) in encoders.items():
        path = directory / f"enc-{label}.mcap"
        with open(path, "wb") as stream:
            writer = Writer(stream, compression=CompressionType.ZSTD, enable_data_crcs=True)
            writer.start()
            sid = writer.register_schema("rig.Telemetry", schema_encoding, schema)
            cid = writer.register_channel("/telemetry", message_encoding, sid)
            start = time.process_time()
            for i, s in enumerate(samples):
                t = 1_700_000_000_000_000_000 + s.device_time_us * 1000
                writer.add_message(cid, t, encode(s), t, i + 1)
                if i % FLUSH_EVERY == FLUSH_EVERY - 1:
                    writer.flush()
            writer.finish()
            cpu = time.process_time() - start
        results.append(
            {
                "encoding": label,
                "msg_per_s": len(samples) / cpu,
                "us_per_msg": cpu / len(samples) * 1e6,
                "bytes_per_msg": path.stat().st_size / len(samples),
                "read_msg_per_s": len(samples) / _read_back(path, label, layout, proto),
            }
        )
    if proto is None:
        results.append({"encoding": "protobuf", "skipped": "google.protobuf not importable"})
    return results


def _read_back(path: Path, label: str, layout: Layout, proto) -> float:
    """CPU seconds to read every message of ``path`` and decode it into columns."""
    from mcap.reader import make_reader

    start = time.process_time()
    with open(path, "rb") as stream:
        datas = [m.data for _s, _c, m in make_reader(stream).iter_messages(log_time_order=False)]
    if label == "ros2msg+cdr":
        angle = layout.unpack_many(datas)["angle_rad"]
    elif label == "jsonschema+json":
        angle = [json.loads(d)["angle_rad"] for d in datas]
    else:
        cls = proto[0]
        angle = []
        for d in datas:
            message = cls()
            message.ParseFromString(d)
            angle.append(message.angle_rad)
    if len(angle) != len(datas):
        raise SystemExit("read-back lost messages")
    return time.process_time() - start


def bench_mcaplog(samples: list[Sample], directory: Path) -> dict:
    path = directory / "mcaplog.mcap"
    log = McapLog(path, metadata={"session": {"kind": "benchmark"}}, overwrite=True)
    channel = log.add_channel("/telemetry", "rig_msgs/msg/Telemetry", TELEMETRY_FIELDS)
    base = 1_700_000_000_000_000_000
    worst = 0.0
    start = time.process_time()
    for s in samples:
        before = time.perf_counter()
        log.write(channel, base + s.device_time_us * 1000, telemetry_values(s))
        worst = max(worst, time.perf_counter() - before)
    log.close()
    cpu = time.process_time() - start
    per_sample = cpu / len(samples)
    return {
        "samples": len(samples),
        "us_per_sample": per_sample * 1e6,
        "core_percent_at_1khz": per_sample * RATE_HZ * 100,
        "slowest_write_ms": worst * 1e3,
        "bytes_per_sample": path.stat().st_size / len(samples),
    }


def bench_recorder(extra_s: float, directory: Path) -> dict:
    """Marginal CPU share of `rig record --port` at 1 kHz over a pty (see the module docstring)."""
    import resource
    import subprocess

    from rig.sim.pty_server import PtyServer

    cpu = {}
    for duration in (2.0, 2.0 + extra_s):
        with PtyServer() as server:
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            done = subprocess.run(
                [sys.executable, "-m", "rig.cli", "record", "--port", server.port, "--duration", str(duration),
                 "--out", str(directory / f"rec-{duration}.mcap"), "--json", "--force"],
                capture_output=True,
                text=True,
                cwd=directory,
            )
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode != 0:
            raise SystemExit(f"rig record failed: {done.stderr.strip()}")
        cpu[duration] = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return {"seconds": extra_s, "core_percent": (cpu[2.0 + extra_s] - cpu[2.0]) / extra_s * 100}


def _unpack_check() -> None:
    layout = Layout("check", TELEMETRY_FIELDS)
    if layout.size != 56 or struct.calcsize("<QddddIII") != 52:
        raise SystemExit("unexpected telemetry layout size")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=100_000, help="messages per run (default 100000)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement, best kept (default 3)")
    parser.add_argument("--recorder", type=float, default=0.0, metavar="S", help="also measure rig record --port over S extra seconds")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    _unpack_check()
    samples = make_samples(args.samples)
    with tempfile.TemporaryDirectory(prefix="bench-logging-") as tmp:
        runs = [bench_encodings(samples, Path(tmp)) for _ in range(args.repeat)]
        encodings = [max((run[i] for run in runs), key=lambda r: r.get("msg_per_s", 0)) for i in range(len(runs[0]))]
        logs = [bench_mcaplog(samples, Path(tmp)) for _ in range(args.repeat)]
        result = {"encodings": encodings, "mcaplog": min(logs, key=lambda r: r["us_per_sample"])}
        if args.recorder > 0:
            result["recorder"] = bench_recorder(args.recorder, Path(tmp))
    result["cpu"] = os.cpu_count()
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{args.samples} telemetry messages, zstd, flush every {FLUSH_EVERY} messages")
    for r in result["encodings"]:
        if "skipped" in r:
            print(f"  {r['encoding']:<16} skipped: {r['skipped']}")
        else:
            print(
                f"  {r['encoding']:<16} {r['msg_per_s']:>9.0f} msg/s  {r['us_per_msg']:6.2f} us/msg  "
                f"{r['bytes_per_msg']:5.1f} B/msg on disk  read {r['read_msg_per_s']:>9.0f} msg/s"
            )
    m = result["mcaplog"]
    print(
        f"McapLog: {m['us_per_sample']:.2f} us CPU per sample = {m['core_percent_at_1khz']:.2f} % of one core at 1 kHz "
        f"(target < 5 %); slowest write {m['slowest_write_ms']:.2f} ms (a flush); {m['bytes_per_sample']:.1f} B/sample"
    )
    if "recorder" in result:
        r = result["recorder"]
        print(f"rig record --port (pty, 1 kHz): {r['core_percent']:.1f} % of one core per second recorded, all included")
    return 0 if m["core_percent_at_1khz"] < 5.0 else 1


if __name__ == "__main__":
    sys.exit(main())
