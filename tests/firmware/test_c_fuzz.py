"""Fuzzing the C receiver and state machine (firmware/tests/fuzz_device.c) under ASan + UBSan.

The mutation classes of benchmarks/fuzz_codec.py, fed to one long-lived device: no
corrupted frame may be accepted, no rejected byte may change the device or be answered,
no CRC-valid invalid command may change anything but its Nack's seq, and the receiver
must be in step after every case. A short run per build and compiler in the default
suite; 2,000,000 cases each as a slow test (`python -m pytest -m slow tests/firmware`).
"""

from __future__ import annotations

import json

import pytest

KINDS = ("flip", "change", "code", "truncate", "insert", "delete", "splice", "invalid", "valid")


def fuzz(host_build, variant: str, count: int, seed: int, loop: bool = False) -> dict:
    extra = ("--loop",) if loop else ()
    done = host_build.run(f"fuzz_device_{variant}", "--count", str(count), "--seed", str(seed), *extra, timeout=1800)
    assert done.returncode == 0, f"{host_build.cc} {variant}: {done.stdout}{done.stderr}"
    report = json.loads(done.stdout)
    assert report["cases"] == count
    assert report["false_acceptances"] == 0 and report["state_mismatches"] == 0
    assert report["invalid_command_changes"] == 0 and report["out_of_step"] == 0
    assert set(report["kinds"]) == set(KINDS)
    assert all(k["cases"] >= count // len(KINDS) for k in report["kinds"].values())
    # the mutations do reach every check: the CRC, the COBS structure, the message layer
    counters = report["device_counters"]
    assert counters["crc_errors"] and counters["cobs_errors"] and counters["too_short"] and counters["unknown_type"]
    assert report["invalid_commands_checked"] > count // len(KINDS) // 2
    assert report["loop"] == loop and (report["loop_running"] > count // 100 if loop else report["loop_running"] == 0)
    return report


@pytest.mark.parametrize("variant", ["sim", "real"])
def test_fuzz_short(host_build, variant):
    fuzz(host_build, variant, 100_000, seed=1)


@pytest.mark.parametrize("variant", ["sim", "real"])
def test_fuzz_short_with_the_balance_loop(host_build, variant):
    """A device with the loop: its commands carried out (a sane session now and then, so
    that the loop runs, balances, swings and stops among the corrupted frames)."""
    fuzz(host_build, variant, 100_000, seed=3, loop=True)


@pytest.mark.slow
@pytest.mark.parametrize("loop", [False, True])
@pytest.mark.parametrize("variant", ["sim", "real"])
def test_fuzz_two_million(host_build, variant, loop):
    report = fuzz(host_build, variant, 2_000_000, seed=2, loop=loop)
    assert sum(k["rejected"] for k in report["kinds"].values()) > 1_000_000
