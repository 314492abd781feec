"""Build and load the C firmware core as a shared library for the simulated rig.

The core (firmware/src: CRC, framing, codec, device state machine) in its simulator
build (``-DRIG_FW_SIM=1``) and the simulator's board (firmware/sim/rig_sim.c) are
compiled by the system's C compiler into one shared library, once per version of the
sources: a hash of every source and header and of the flags names the file, kept in
``$RIG_CACHE_DIR/cfirmware`` (else ``$XDG_CACHE_HOME/rig/cfirmware``, else
``~/.cache/rig/cfirmware``, beside the compiled plant of `rig._jit`). The compiler is
``$CC``, else the first of cc, gcc, clang on the PATH. Processes that start together
wait for one build (a file lock); the file appears whole or not at all (written aside,
then renamed); the newest few builds are kept. `load_library` returns the loaded
library (once per process).

Failure modes: `CFirmwareUnavailable` (a RigError, one line) when the sources are not
there (rig installed without its repository), no C compiler is found, the compiler fails
(its output saved beside the library, the first error line in the message), the cache
cannot be written or others can write to it, or the library does not load. Once it has
failed in a process it is not retried there.
"""

from __future__ import annotations

import ctypes
import fcntl
import hashlib
import logging
import os
import platform
import shlex
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from rig._jit import cache_directory as _plant_cache_directory
from rig._jit import distrust
from rig.errors import RigError

_LOG = logging.getLogger(__name__)

FIRMWARE_DIRECTORY = Path(__file__).resolve().parents[2] / "firmware"
"""The repository's firmware/ (the package is used from its checkout: pip install -e .)."""

SOURCES = ("src/rig_crc32.c", "src/rig_frame.c", "src/rig_codec.c", "src/rig_loop.c", "src/rig_device.c", "sim/rig_sim.c")
HEADER_DIRECTORIES = ("src", "sim")
FLAGS = ("-std=c11", "-O2", "-fPIC", "-shared", "-DRIG_FW_SIM=1")
COMPILERS = ("cc", "gcc", "clang")
_KEEP_BUILDS = 4
_BUILD_TIMEOUT_S = 300
_PREFIX = "librigsim-"

_loaded: ctypes.PyDLL | None = None
_failure: str | None = None


class CFirmwareUnavailable(RigError):
    """The C firmware core cannot be built or loaded here (see the message)."""


def cache_directory() -> Path:
    """Where the library is kept: ``cfirmware`` beside the compiled plant's ``aot``."""
    return _plant_cache_directory().parent / "cfirmware"


def compiler() -> list[str] | None:
    """The C compiler's command (``$CC``, else cc, gcc or clang), None if there is none."""
    if os.environ.get("CC"):
        command = shlex.split(os.environ["CC"])
        return command if command and shutil.which(command[0]) else None
    for name in COMPILERS:
        path = shutil.which(name)
        if path:
            return [path]
    return None


def source_files(directory: Path | None = None) -> list[Path]:
    """The files the library is built from (sources and headers), in a fixed order."""
    directory = directory or FIRMWARE_DIRECTORY
    headers = sorted(p for d in HEADER_DIRECTORIES for p in (directory / d).glob("*.h"))
    return [directory / s for s in SOURCES] + headers


def build_name(directory: Path | None = None) -> str:
    """The library's file name for this version of the sources and flags."""
    directory = directory or FIRMWARE_DIRECTORY
    digest = hashlib.sha256()
    for path in source_files(directory):
        digest.update(path.relative_to(directory).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    digest.update(" ".join(FLAGS).encode())
    digest.update(platform.machine().encode())
    return f"{_PREFIX}{digest.hexdigest()[:16]}.so"


def load_library() -> ctypes.PyDLL:
    """The C core as a loaded library, built first if this version is not in the cache."""
    global _loaded, _failure
    if _loaded is not None:
        return _loaded
    if _failure is not None:
        raise CFirmwareUnavailable(_failure)
    try:
        _loaded = _load_or_build()
    except CFirmwareUnavailable as exc:
        _failure = str(exc)
        raise
    return _loaded


def _load_or_build() -> ctypes.PyDLL:
    missing = [p for p in (FIRMWARE_DIRECTORY / s for s in SOURCES) if not p.is_file()]
    if missing:
        raise CFirmwareUnavailable(
            f"the C firmware sources are not at {FIRMWARE_DIRECTORY} (no {missing[0].name}): the C device needs "
            "rig used from its repository (pip install -e .); the Python device (firmware: python) needs nothing"
        )
    directory = cache_directory()
    name = build_name()
    path = directory / name
    if not path.is_file():
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CFirmwareUnavailable(f"cannot write the C firmware build to {directory}: {exc.strerror}") from None
        _refuse_untrusted(directory)
        try:
            lock = os.open(directory / (name + ".lock"), os.O_RDONLY | os.O_CREAT, 0o644)
        except OSError as exc:
            raise CFirmwareUnavailable(f"cannot write the C firmware build to {directory}: {exc.strerror}") from None
        try:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not path.is_file():
                _build(directory, name)
        finally:
            os.close(lock)
        _remove_old_builds(directory, keep=name)
    _refuse_untrusted(directory)
    try:
        # PyDLL: the calls are microseconds long, so they keep the GIL (no hand-over to
        # another thread at each of the 4000 polls a second; the callbacks need it anyway)
        return ctypes.PyDLL(str(path))
    except OSError as exc:
        try:
            path.unlink()  # rebuilt next time
        except OSError:
            pass
        raise CFirmwareUnavailable(f"cannot load {path} ({exc}): removed, it is rebuilt on the next run") from None


def _refuse_untrusted(directory: Path) -> None:
    why = distrust(directory)
    if why is not None:
        raise CFirmwareUnavailable(f"not building or loading the C firmware in {directory}: {why}")


def _build(directory: Path, name: str) -> None:
    cc = compiler()
    if cc is None:
        wanted = f"$CC ({os.environ['CC']})" if os.environ.get("CC") else ", ".join(COMPILERS)
        raise CFirmwareUnavailable(
            f"the C device needs a C compiler to build the firmware core, and none of {wanted} is on the PATH: "
            "install gcc (or set CC), or use the Python device (firmware: python)"
        )
    _LOG.warning("rig: compiling the C firmware core for the simulator (once per version; a few seconds)")
    started = time.monotonic()
    sources = [str(FIRMWARE_DIRECTORY / s) for s in SOURCES]
    includes = [f"-I{FIRMWARE_DIRECTORY / d}" for d in HEADER_DIRECTORIES]
    with tempfile.TemporaryDirectory(dir=directory, prefix=name + ".") as scratch:
        built = Path(scratch) / name
        command = [*cc, *FLAGS, *includes, "-o", str(built), *sources]
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=_BUILD_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CFirmwareUnavailable(f"cannot run the C compiler {cc[0]}: {exc}") from None
        if done.returncode != 0:
            log = directory / (name + ".failed")
            try:
                log.write_text(" ".join(command) + "\n" + done.stdout + done.stderr)
            except OSError:
                pass
            output = done.stdout + done.stderr
            first = next((line for line in output.splitlines() if "error" in line), output.strip()[:200]).strip()
            said = first or f"exit status {done.returncode} and no output"
            raise CFirmwareUnavailable(f"the C firmware core did not compile with {cc[0]} ({said}; all of it in {log})")
        with open(built, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(built, directory / name)
    try:
        (directory / (name + ".failed")).unlink()  # an earlier failure's output, no longer true
    except OSError:
        pass
    _LOG.debug("rig: built %s in %.1f s", name, time.monotonic() - started)


def _remove_old_builds(directory: Path, keep: str) -> None:
    """Keep the newest few builds (other checkouts may use them), with their companions."""
    builds = []
    for entry in directory.glob(_PREFIX + "*.so"):
        if entry.name != keep:
            try:
                builds.append((entry.stat().st_mtime, entry))
            except OSError:
                continue
    builds.sort(reverse=True)
    for _mtime, old in builds[_KEEP_BUILDS - 1 :]:
        for leftover in (old, old.with_name(old.name + ".lock"), old.with_name(old.name + ".failed")):
            try:
                leftover.unlink()
            except OSError:
                pass
