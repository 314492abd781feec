"""Benchmark: batch identification throughput, the local worker pool against a Dask
cluster, through the same `rig identify FOLDER --json` command.

Writes ``--count`` simulated check recordings (`rig.synthetic`: configs/sim.yaml's plant,
held at 1 rad and let go, ``--seconds`` at ``--rate``, each with its own noise seed) as
CSV into a folder, then times whole `python -m rig.cli identify FOLDER --json` processes,
alternated:

- ``local``: the default local pool (one worker process per core);
- ``dask``: ``--scheduler`` the address of a `distributed.LocalCluster` of two worker
  processes with one thread each, started here beforehand (its start-up is not counted;
  a lab's cluster runs already).

Prints recordings per second for each, the Dask path's cost per recording (the extra
wall time over the local pool, divided by the recordings), and whether the two gave the
same numbers (the JSON with the timing fields removed).

    python benchmarks/bench_batch.py [--count 1000] [--repeat 2] [--seconds 5] [--rate 500]

Needs dask.distributed (pip install 'rig[dask]'). Failure modes: a failing run stops the
benchmark with its stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig import plant  # noqa: E402
from rig.synthetic import hidden_effect_record, record_to_csv  # noqa: E402

TRUE = plant.PlantParameters.for_uniform_bar(0.5, viscous_per_s=0.06151, coulomb_rad_s2=0.04273)


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k != "elapsed_s"}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def run(folder: Path, *extra: str) -> tuple[float, object]:
    command = [sys.executable, "-m", "rig.cli", "identify", str(folder), "--json", *extra]
    started = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        sys.exit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return wall, _strip(json.loads(done.stdout))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=1000, help="recordings (default 1000)")
    parser.add_argument("--repeat", type=int, default=2, help="runs of each path (default 2)")
    parser.add_argument("--seconds", type=float, default=5.0, help="length of each recording after the release, s")
    parser.add_argument("--rate", type=float, default=500.0, help="sample rate, Hz")
    args = parser.parse_args()
    from distributed import LocalCluster

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "recordings"
        folder.mkdir()
        for i in range(args.count):
            record = hidden_effect_record(
                TRUE, duration_s=args.seconds, rate_hz=args.rate, theta0_rad=1.0, noise_rad=2e-4, rest_s=0.5, seed=i
            )
            record_to_csv(record, folder / f"check-{i:04d}.csv")
        print(
            f"{args.count} recordings of {args.seconds:g} s at {args.rate:g} Hz; load average "
            f"{os.getloadavg()[0]:.2f} at the start, {len(os.sched_getaffinity(0))} cores"
        )
        env_note = os.environ.get("OPENBLAS_NUM_THREADS")
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            walls = {"local": [], "dask": []}
            outputs = {}
            for i in range(args.repeat):
                for name in ("local", "dask") if i % 2 == 0 else ("dask", "local"):
                    extra = ("--scheduler", cluster.scheduler_address) if name == "dask" else ()
                    wall, out = run(folder, *extra)
                    walls[name].append(wall)
                    outputs[name] = out
        for name in ("local", "dask"):
            best = min(walls[name])
            print(
                f"{name}: {', '.join(f'{w:.1f}' for w in walls[name])} s wall, best {best:.1f} s = "
                f"{args.count / best:.1f} recordings/s"
            )
        extra = (min(walls["dask"]) - min(walls["local"])) / args.count
        print(f"the Dask path's cost per recording: {extra * 1e3:+.1f} ms of wall time over the local pool")
        print(f"the same numbers on both paths: {outputs['local'] == outputs['dask']}")
        print(f"load average {os.getloadavg()[0]:.2f} at the end (OPENBLAS_NUM_THREADS={env_note})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
