"""The C device state machine's own tests (firmware/tests/test_device.c), under ASan + UBSan.

Built by gcc and by clang, each in the simulator build (RIG_FW_SIM=1) and the real
firmware build; the program checks PROTOCOL.md section 5 against a fake board and exits
nonzero on any failed check or sanitizer report.
"""

from __future__ import annotations

import re

import pytest


@pytest.mark.parametrize("variant", ["sim", "real"])
def test_state_machine(host_build, variant):
    done = host_build.run(f"test_device_{variant}")
    assert done.returncode == 0, f"{host_build.cc} {variant}:\n{done.stdout}{done.stderr}"
    checks = int(re.search(r"(\d+) checks, 0 failed", done.stdout).group(1))
    assert checks > 100


@pytest.mark.parametrize("variant", ["sim", "real"])
def test_balance_loop(host_build, variant):
    """firmware/tests/test_loop.c: the fixed point against libm, the loads, Arm, the LQR
    against double precision, the loop's own stops, the link grace, the refusals."""
    done = host_build.run(f"test_loop_{variant}")
    assert done.returncode == 0, f"{host_build.cc} {variant}:\n{done.stdout}{done.stderr}"
    checks = int(re.search(r"(\d+) checks, 0 failed", done.stdout).group(1))
    assert checks > 60


def test_core_is_warning_free_when_optimised(host_build):
    from tests.firmware.conftest import make

    make("warnings", CC=host_build.cc)


def test_the_simulator_library_builds_warning_free_from_the_same_sources(host_build, tmp_path):
    """`make sim-lib` (warnings as errors) and rig/sim/cbuild.py build the same files."""
    import re

    from rig.sim import cbuild
    from tests.firmware.conftest import FIRMWARE, make

    make("sim-lib", CC=host_build.cc, BUILD=str(tmp_path))
    assert (tmp_path / "librigsim.so").is_file()
    core = re.search(r"^CORE_SRC := (.*)$", (FIRMWARE / "Makefile").read_text(), re.M).group(1).split()
    assert list(cbuild.SOURCES) == core + ["sim/rig_sim.c"]
