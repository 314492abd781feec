"""Builds of firmware/ for the tests: host programs per compiler (with sanitizers), the target.

A missing compiler, sanitizer runtime, ARM toolchain or QEMU skips the tests that need
it with a one-line reason, and fails them under CI (CI=true), where `.ci/run` installs
them. A build that fails for any other reason (a warning is an error) fails the test.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"
COMPILERS = ("gcc", "clang")


def require(condition: bool, reason: str) -> None:
    """Skip with ``reason`` outside CI, fail under CI, unless ``condition`` holds."""
    if condition:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (CI must have it: .ci/run installs it)")
    pytest.skip(reason)


def require_tool(name: str, package: str) -> str:
    path = shutil.which(name)
    require(path is not None, f"{name} not found: install {package}")
    return path


def sanitizers_link(cc: str, tmp: Path) -> bool:
    """Whether ``cc`` can build and run a program with ASan + UBSan (its runtime is there)."""
    source = tmp / "probe.c"
    source.write_text("int main(void) { return 0; }\n")
    probe = tmp / "probe"
    built = subprocess.run([cc, "-fsanitize=address,undefined", "-o", str(probe), str(source)], capture_output=True)
    return built.returncode == 0 and subprocess.run([str(probe)], capture_output=True).returncode == 0


def make(*targets: str, **variables: str) -> None:
    """Run make in firmware/; a failure fails the test with the compiler's output."""
    argv = ["make", "-s", "-j2", "-C", str(FIRMWARE), *targets, *(f"{k}={v}" for k, v in variables.items())]
    done = subprocess.run(argv, capture_output=True, text=True)
    if done.returncode != 0:
        pytest.fail(f"{' '.join(argv)} failed:\n{done.stdout}{done.stderr}")


class HostBuild:
    """The host programs of firmware/tests, built by one compiler with ASan + UBSan."""

    def __init__(self, cc: str, directory: Path):
        self.cc = cc
        self.directory = directory

    def program(self, name: str) -> Path:
        return self.directory / name

    def run(self, name: str, *args: str, input: str | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
        """Run a program; a sanitizer report makes it exit nonzero (halt_on_error)."""
        env = dict(os.environ, ASAN_OPTIONS="abort_on_error=0:halt_on_error=1:detect_leaks=1",
                   UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")
        return subprocess.run([str(self.program(name)), *args], input=input, capture_output=True, text=True,
                              timeout=timeout, env=env)


@pytest.fixture(scope="session", params=COMPILERS)
def host_build(request, tmp_path_factory) -> HostBuild:
    cc = request.param
    require_tool("make", "make")
    require_tool(cc, "gcc" if cc == "gcc" else "clang")
    tmp = tmp_path_factory.mktemp(f"firmware-{cc}")
    require(sanitizers_link(cc, tmp), f"{cc} cannot link ASan/UBSan programs: install libclang-rt-dev (clang) or libasan (gcc)")
    make("tests", CC=cc, SAN="1", BUILD=str(tmp / "build"))
    return HostBuild(cc, tmp / "build")
